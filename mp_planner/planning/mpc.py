"""The chance-constrained MPC ego planner: one QP per step.

By default (``MpcConfig.decide``) it decides the crossing first: the speed search over the
route's s–t occupancy chooses pass-before or yield for every predicted mode
(:mod:`.deciding`), and the QP tracks the decided speeds on one trajectory with rows on the
decided side of each mode. With ``decide=false`` (the table's ablation row), each policy step
the contingency tree planner

1. keeps the predicted modes within reach of the ego (:mod:`.contingency`), classifies which
   of them take the ego's space ahead, and builds the scenario tree: controls shared for the
   first ``commit_steps`` steps, then one branch per scenario (nobody critical takes the
   ego's space / critical agent j does), each weighted by its probability and constrained by
   its own scenario's modes; the shared steps by every mode;
2. linearizes the bicycle model about one nominal per branch (its previous solution shifted
   by a step and laid back on the route; braking for a new branch) and turns each kept mode
   into separating-line rows between oriented boxes (:mod:`.footprint`), tightened by
   Φ⁻¹(1 − ε_k)·√(nᵀΣn) (:mod:`.chance`);
3. solves the whole tree as one always-feasible QP (:mod:`.tree_qp`: exact L1 penalty on the
   collision and lane slack), its matrices updated in place; only a failed solve falls back
   to emergency braking along the route.

The settings are :mod:`.config`'s; the tree's rows are built in :mod:`.rows`, the deciding
planner's (``decide``) in :mod:`.deciding`; the plan it returns is :mod:`.plan`'s.

``branches = 1`` is the single-trajectory ablation: one trajectory that satisfies every kept
mode of every agent over the whole horizon. The problem lives in an ego-centred frame (the
ego at the origin) for conditioning; the returned :class:`Plan` is in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from mp_planner.geometry import curvature_at, curve_speed, interpolate_polyline, wrap_angle
from mp_planner.planning.config import SINGLE, MpcConfig
from mp_planner.planning.contingency import UNUSED_WEIGHT
from mp_planner.planning.deciding import decide, decided_plan_rows, decided_rows
from mp_planner.planning.occupancy import Occupancy
from mp_planner.planning.plan import Plan, PlanRows, PlanTelemetry
from mp_planner.planning.rows import (
    TreeLayout,
    check_prediction,
    kept_agents,
    tree_plan_rows,
    tree_rows,
)
from mp_planner.planning.speed_search import SpeedDecision
from mp_planner.planning.tracking import pure_pursuit_steering
from mp_planner.planning.tree_qp import TreeQp
from mp_planner.planning.tree_records import TreeData, TreeLimits, TreeShape
from mp_planner.planning.vehicle_model import BicycleModel
from mp_planner.prediction import Prediction
from mp_planner.types import Route, Scene

__all__ = ["SINGLE", "MpcConfig", "MpcPlanner", "Plan", "PlanRows", "PlanTelemetry"]
"""The planner and the records it is built from and returns (the settings in :mod:`.config`,
the plan in :mod:`.plan`), importable from here."""

SLACK_TOLERANCE = 1e-3  # [m] summed slack below this counts as a hard-feasible solution


@dataclass(frozen=True)
class _Nominals:
    """Per branch path b: states [B, N + 1, 4] (ego-centred), controls [B, N, 2], arc lengths
    [B, N + 1] on the route and the braking nominal's positions [N + 1, 2]."""

    states: np.ndarray
    controls: np.ndarray
    s: np.ndarray
    brake_xy: np.ndarray


class MpcPlanner:
    """Receding-horizon contingency planner around :class:`~.tree_qp.TreeQp`.

    Args:
        config: :class:`MpcConfig`.
        model: the vehicle model until a scene says otherwise (highway-env's bicycle at the
            presets' 5 Hz by default): a scene whose :class:`~mp_planner.types.Dynamics` or
            ego length differ makes the planner rebuild its model and QP for them.
    """

    def __init__(self, config: MpcConfig | None = None, model: BicycleModel | None = None):
        self.config = config or MpcConfig()
        self._build(model or BicycleModel())

    def _build(self, model: BicycleModel) -> None:
        """The QP and tree bookkeeping for ``model`` (its dt enters the rate limits)."""
        cfg = self.config
        self.model = model
        if cfg.decide:  # the decision replaces the tree's scenarios: one trajectory
            branches, commit = 1, cfg.horizon
        else:
            branches, commit = cfg.branches, min(cfg.commit_steps, cfg.horizon)
        self.shape = TreeShape(cfg.horizon, commit, branches, cfg.max_rows)
        self.qp = TreeQp(
            self.shape,
            cfg.weights,
            TreeLimits(cfg.acceleration_range, cfg.max_jerk, cfg.max_steering_rate, self.model.dt),
            cfg.solver,
            cfg.solver_settings,
            compact=cfg.compact_rows,
        )
        self._paths = np.stack([self.shape.path(b) for b in range(self.shape.branches)])  # [B, N]
        node_branch = np.full(self.shape.nodes, -1)  # −1: trunk
        for b in range(self.shape.branches):
            own = self._paths[b][commit:]
            node_branch[own] = b
        self._layout = TreeLayout(node_branch, self.shape.steps())
        self.reset()

    def reset(self) -> None:
        """Forgets the previous plan and the solver's state (a new episode: it plans exactly
        as a new planner would)."""
        self.previous: Plan | None = None
        self.u_applied = np.zeros(2)
        self.last_decision: SpeedDecision | None = None
        self.last_occupancy: Occupancy | None = None
        self.last_margins: np.ndarray | None = None
        self.qp.reset()

    # -- nominals and reference --------------------------------------------------------------

    def _speed_profile(self, route: Route, s: np.ndarray) -> np.ndarray:
        """Reference speed [m/s] at arc lengths ``s``: route speed capped in curves."""
        v_route = route.speed_at(s)
        kappa = curvature_at(route.points, s, cum=route.arc_length)
        return np.minimum(v_route, curve_speed(kappa, self.config.max_lateral_acceleration))

    def _nominals(
        self, route: Route, x0: np.ndarray, s0: float, decided: np.ndarray | None = None
    ) -> _Nominals:
        """One nominal per branch path, laid on the route at that path's speeds (``decided``
        [N + 1]: the speed search's, for every path)."""
        cfg, model, n = self.config, self.model, self.config.horizon
        dt, v0 = model.dt, float(x0[3])
        ramp = np.arange(n + 1)
        brake = np.maximum(v0 - cfg.brake_deceleration * dt * ramp, 0.0)
        prev = self.previous
        speeds = np.empty((self.shape.branches, n + 1))
        for b in range(self.shape.branches):
            if decided is not None:
                speeds[b] = decided
            elif prev is not None and prev.branch_states is not None:
                v = prev.branch_states[b, 1:, 3]
                speeds[b] = np.concatenate([[v0], v[1:], v[-1:]])
            elif b == 0:
                target = float(self._speed_profile(route, np.array([s0]))[0])
                speeds[b] = np.minimum(v0 + 2.0 * dt * ramp, max(target, v0))
            else:
                speeds[b] = brake
        speeds = np.maximum(speeds, 0.0)
        s = s0 + np.concatenate(
            [
                np.zeros((self.shape.branches, 1)),
                np.cumsum(0.5 * (speeds[:, 1:] + speeds[:, :-1]) * dt, 1),
            ],
            axis=1,
        )
        xy, heading = interpolate_polyline(route.points, s, route.arc_length)
        heading = x0[2] + np.unwrap(wrap_angle(heading - x0[2]), axis=1)
        states = np.concatenate([xy - x0[:2], heading[..., None], speeds[..., None]], axis=-1)
        states[:, 0] = [0.0, 0.0, x0[2], x0[3]]
        # steer with the turn
        kappa = curvature_at(route.points, s[:, :-1], signed=True, cum=route.arc_length)
        beta = np.arcsin(np.clip(kappa * model.length / 2.0, -1.0, 1.0))
        steer = np.clip(np.arctan(2.0 * np.tan(beta)), -model.max_steering, model.max_steering)
        controls = np.stack([np.diff(speeds, axis=1) / dt, steer], axis=-1)
        s_brake = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (brake[1:] + brake[:-1]) * dt)])
        brake_xy, _ = interpolate_polyline(route.points, s_brake, route.arc_length)
        return _Nominals(states, controls, s, brake_xy - x0[:2])

    def _steering_limit(self, speeds: np.ndarray) -> np.ndarray:
        """|δ| [rad] that keeps yaw rate and lateral acceleration comfortable at ``speeds``."""
        cfg, model = self.config, self.model
        v = np.maximum(speeds, 1.0)
        omega = np.minimum(cfg.max_yaw_rate, cfg.max_lateral_acceleration_planned / v)
        beta = np.arcsin(np.minimum(1.0, omega * model.length / (2.0 * v)))
        return np.minimum(np.arctan(2.0 * np.tan(beta)), model.max_steering)

    def _node_values(self, nominals: _Nominals) -> tuple[np.ndarray, ...]:
        """Per node: the nominal state [V, 4], the edge's linearization point (state, control)
        and the arc length [V], each taken from the node's own branch path (trunk: branch 0's,
        whose nodes every path shares)."""
        branch = np.maximum(self._layout.branch, 0)
        step = self._layout.step
        return (
            nominals.states[branch, step],
            nominals.states[branch, step - 1],
            nominals.controls[branch, step - 1],
            nominals.s[branch, step],
        )

    # -- planning ----------------------------------------------------------------------------

    def plan(self, scene: Scene, prediction: Prediction | None) -> Plan:
        """Plans from the scene's ego state, avoiding ``prediction`` (None: no agents)."""
        ego = scene.ego_index
        if scene.dynamics is not None and not self.model.matches(scene.dynamics, scene.length[ego]):
            self._build(BicycleModel.from_dynamics(scene.dynamics, scene.length[ego]))
        cfg, model = self.config, self.model
        x0 = np.array([*scene.current_xy[ego], scene.heading[ego, -1], scene.speed[ego, -1]])
        ego_half = (float(scene.length[ego]) / 2.0, float(scene.width[ego]) / 2.0)
        route = scene.route
        s0, d0, h0 = route.project(x0[:2])
        s0 = float(s0)
        decided = None
        if prediction is not None and prediction.num_agents:
            check_prediction(prediction, cfg.horizon, model.dt)
        if cfg.decide and prediction is not None and prediction.num_agents:
            decided, occupancy, decision, margins, stage_ms = decide(
                scene,
                prediction,
                x0,
                s0,
                ego_half,
                self.u_applied[0],
                route.speed_at,
                cfg,
                model,
            )
            self.last_occupancy, self.last_decision = occupancy, decision
            self.last_margins = margins
        nominals = self._nominals(route, x0, s0, decided)
        node_state, lin_state, lin_control, node_s = self._node_values(nominals)
        # slack may take the centre past the lane limit only as far as the ego already is, plus
        # the drift it cannot stop at once (its sideways speed for 3 steps): enough that the
        # QP stays feasible, too little to swerve out of the lane around traffic
        drift = 3 * model.dt * abs(float(x0[3]) * np.sin(wrap_angle(float(x0[2]) - float(h0))))
        lateral_cap = max(abs(float(d0)) - cfg.lateral_limit, 0.0) + 0.1 + drift

        agents = None if cfg.decide else kept_agents(scene, prediction, x0, cfg, model.dt)
        v_count, r_count = self.shape.nodes, cfg.max_rows
        telemetry = PlanTelemetry()
        tree = None
        if decided is not None:
            normals, bounds, telemetry = decided_rows(
                occupancy,
                decision,
                margins,
                route,
                x0,
                s0,
                self._layout.step,
                node_state,
                cfg,
            )
            telemetry = replace(telemetry, occupancy_ms=stage_ms[0], search_ms=stage_ms[1])
        elif agents is not None:
            tree, normals, bounds, telemetry, detail = tree_rows(
                agents,
                prediction,
                route,
                x0,
                s0,
                lateral_cap,
                ego_half,
                node_state,
                nominals.brake_xy,
                self._layout,
                cfg,
                model,
            )
        else:
            normals = np.zeros((v_count, r_count, 2))
            bounds = np.full((v_count, r_count), -np.inf)
        weights = tree.weight if tree is not None else self._default_weights()
        node_weight = np.zeros(v_count)
        for b in range(self.shape.branches):
            node_weight[self._paths[b]] += weights[b]

        a_mats, b_mats, offsets = model.linearize(lin_state, lin_control)
        steering_limit = self._steering_limit(lin_state[:, 3])
        lim0 = float(steering_limit[0])
        # the linearization points are ego-centred already; x₀ = (0, 0, ψ, v)
        p_ref, h_ref = interpolate_polyline(route.points, node_s, route.arc_length)
        lane_normal = np.column_stack([-np.sin(h_ref), np.cos(h_ref)])
        psi = node_state[:, 2]
        data = TreeData(
            x0=np.array([0.0, 0.0, x0[2], x0[3]]),
            a_mats=a_mats,
            b_mats=b_mats,
            offsets=offsets,
            weight=node_weight,
            lane_normal=lane_normal,
            lane_offset=np.sum(lane_normal * (p_ref - x0[:2]), axis=1),
            heading_ref=psi + wrap_angle(h_ref - psi),
            speed_ref=self._speed_profile(route, node_s)
            if decided is None
            else decided[self._layout.step],
            steering_limit=steering_limit,
            row_normals=normals,
            row_bounds=bounds,
            # the last control, inside this step's steering bound (an emergency brake or a
            # faster nominal can leave it outside, and the rate bound would then be infeasible)
            u_prev=np.array([self.u_applied[0], np.clip(self.u_applied[1], -lim0, lim0)]),
            lateral_limit=cfg.lateral_limit,
            lateral_cap=lateral_cap,
        )
        solution = self.qp.solve(data)
        self.last_data = data  # the QP of this step, for benchmarks and reference checks
        telemetry = _with_status(telemetry, solution.status)
        if not solution.status.startswith("solved") or not self._plausible(data, solution):
            plan = self._emergency(scene, x0, 1e3 * solution.seconds, telemetry)
        else:
            best = int(np.argmax(weights))
            states = np.stack(
                [
                    np.vstack([data.x0, solution.states[self._paths[b]]])
                    for b in range(self.shape.branches)
                ]
            )
            states[:, :, :2] += x0[:2]
            controls = np.stack(
                [solution.controls[self._paths[b]] for b in range(self.shape.branches)]
            )
            on_path = np.union1d(self._paths[best], np.arange(self.shape.commit))
            slack_path = _slack(solution, on_path)
            rows = None
            if tree is not None and len(detail["pair"]):
                rows = tree_plan_rows(
                    detail, agents, tree, prediction, best, ego_half, self._layout
                )
            elif decided is not None:
                rows = decided_plan_rows(
                    scene,
                    prediction,
                    states[best],
                    ego_half,
                    occupancy,
                    decision,
                    margins,
                    cfg,
                    model.dt,
                )
            plan = Plan(
                states=states[best],
                controls=controls[best],
                status=solution.status,
                variant="soft" if slack_path > SLACK_TOLERANCE else "plan",
                slack_used=_slack(solution, np.arange(v_count)),
                solve_ms=1e3 * solution.seconds,
                cost=solution.cost,
                rows=rows,
                branch_states=states,
                branch_controls=controls,
                branch_weights=weights,
                commit_steps=self.shape.commit,
                telemetry=telemetry,
            )
        self.previous = plan if not plan.fallback else None
        self.u_applied = plan.controls[0].copy()
        return plan

    def _default_weights(self) -> np.ndarray:
        w = np.full(self.shape.branches, UNUSED_WEIGHT)
        w[0] = 1.0
        return w / w.sum()

    def _plausible(self, data: TreeData, solution) -> bool:
        """Finite, bounded (|x| <= 1e4 in the ego-centred frame) and dynamically consistent."""
        x, u = solution.states, solution.controls
        if not (np.isfinite(x).all() and np.isfinite(u).all()) or np.abs(x).max() > 1.0e4:
            return False
        parent = self.qp.parent
        prev = np.where((parent >= 0)[:, None], x[np.maximum(parent, 0)], data.x0[None])
        pred = (
            np.einsum("vij,vj->vi", data.a_mats, prev)
            + np.einsum("vij,vj->vi", data.b_mats, u)
            + data.offsets
        )
        return bool(np.abs(pred - x).max() <= 1e-2)

    def _emergency(self, scene: Scene, x0: np.ndarray, solve_ms: float, telemetry) -> Plan:
        """Full braking (never into reverse) while steering along the route."""
        model, n = self.model, self.config.horizon
        states, controls = [x0], []
        for _ in range(n):
            x = states[-1]
            a = max(-model.max_acceleration, -x[3] / model.dt)
            delta = pure_pursuit_steering(scene.route.points, x[:2], x[2], x[3])
            limit = float(self._steering_limit(np.array([x[3]]))[0])
            u = np.array([a, np.clip(delta, -limit, limit)])
            controls.append(u)
            states.append(model.step(x, u))
        return Plan(
            np.stack(states),
            np.stack(controls),
            "fallback",
            "emergency",
            0.0,
            solve_ms,
            float("inf"),
            None,
            telemetry=telemetry,
        )


def _with_status(telemetry: PlanTelemetry, status: str) -> PlanTelemetry:
    return replace(telemetry, solver_status=status)


def _slack(solution, nodes: np.ndarray) -> float:
    """Collision and lane slack summed over ``nodes``, metres."""
    return float(solution.slack[nodes].sum() + solution.lateral_slack[nodes].sum())
