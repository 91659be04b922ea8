"""The chance-constrained MPC ego planner: an LTV-MPC QP built once in cvxpy, solved by OSQP.

Each policy step, the planner

1. builds two nominal trajectories along the route: *go* (the previous plan shifted by a step,
   or the reference at the current speed when there is none) and *brake* (decelerating along
   the route to a stop);
2. for each, linearizes the bicycle model about it, fixes the normals of the chance
   constraints from it (:mod:`mp_planner.planning.chance`) and solves the QP with hard
   constraints; the cheaper feasible solution wins — this decides per step whether to cross
   ahead of traffic or yield, which one linearization cannot switch;
3. if neither is feasible, re-solves the brake variant with L1-penalized slack on the
   collision rows; if that fails too, falls back to emergency braking along the route.

The problem lives in an ego-centred frame (the ego at the origin) for conditioning; the
returned :class:`Plan` is in the world frame.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np

from mp_planner.geometry import curvature_at, curve_speed, interpolate_polyline, wrap_angle
from mp_planner.planning.chance import (
    INACTIVE_BOUND,
    CollisionRows,
    DiscCover,
    allocate_risk,
    collision_rows,
)
from mp_planner.planning.osqp_direct import DirectOsqp
from mp_planner.planning.tracking import pure_pursuit_steering
from mp_planner.planning.vehicle_model import BicycleModel
from mp_planner.prediction import Prediction
from mp_planner.types import ArrayRecord, Route, Scene

SOLVED = ("optimal", "optimal_inaccurate")
SLACK_TOLERANCE = 1e-3  # [m] summed slack below this counts as a hard-feasible solution


@dataclass(frozen=True)
class MpcWeights:
    """Quadratic cost weights (per step) and the L1 slack penalty."""

    lateral: float = 1.0  # [1/m2]
    heading: float = 2.0  # [1/rad2]
    speed: float = 0.5  # [s2/m2]
    acceleration: float = 0.02  # [s4/m2]
    steering: float = 0.5  # [1/rad2]
    acceleration_rate: float = 0.1
    steering_rate: float = 5.0
    slack: float = 1.0e3  # [1/m] on collision rows
    lateral_slack: float = 1.0e4  # [1/m] leaving the lane costs more than a collision row


@dataclass(frozen=True)
class MpcConfig:
    """Planner settings, frozen once the problem is built.

    Attributes:
        horizon: N, planning steps of ``dt`` (default 15 = 3 s).
        max_rows: collision rows per step (agents × modes × disc pairs beyond it are dropped,
            least binding first, and counted).
        epsilon: per-agent collision-risk budget ε.
        drop_fraction: share of ε that dropped modes may use.
        drop_blocking: spend that share on the modes that block the nominal plan first
            (:func:`~mp_planner.planning.chance.allocate_risk`), not only the least likely.
        agent_radius: agents farther than this from the ego now are ignored, metres.
        acceleration_range: (min, max) acceleration of hard-feasible plans, m/s², inside
            nuPlan's comfort limits (−4.05…2.40); slack plans may also brake at the vehicle's
            −5 (ContinuousAction's bound), as does the emergency brake.
        max_jerk: |Δa| / dt bound, m/s³ (nuPlan's comfort limit is 8.37).
        max_yaw_rate, max_lateral_acceleration_planned: comfort bounds (rad/s, m/s²; nuPlan:
            0.95 and 4.89) turned into a steering bound per step from the nominal speed v:
            ψ̇ = v sin β / (L/2) ≤ min(ω, A / v) with β = atan(½ tan δ).
        max_steering_rate: |Δδ| / dt bound, rad/s.
        brake_deceleration: deceleration of the brake nominal, m/s².
        max_lateral_acceleration: caps the reference speed in curves, m/s².
        lateral_limit: |offset| of the ego centre from the route, metres (exceeding it costs
            the slack penalty): keeps the ego on the road instead of swerving around traffic.
        base_margin: metres added to every collision row.
        follower_distance: agents this far behind the ego (metres, along its heading) that
            drive its way are left out: planning cannot avoid a car from behind.
        ego_discs, agent_discs: covering discs per footprint.
        weights: cost weights.
        solver: a cvxpy solver name, or ``"OSQP-direct"`` (:mod:`.osqp_direct`: one OSQP
            instance updated in place, warm-started). CLARABEL by default: through cvxpy,
            OSQP's warm-start update fails here ("Problem data validation") and then reports
            stale solutions; the direct path agrees with Clarabel and is faster on feasible steps
            (about 5 ms a solve), but proving the hard problem infeasible takes OSQP thousands
            of iterations (median 66 ms a policy step at the intersection against Clarabel's
            24 ms). ``osqp`` holds the OSQP settings.
        strategy: ``"hard-first"`` solves each variant's hard problem and the slack problem
            only when none is feasible; ``"exact-penalty"`` solves only the slack problem
            of each variant (an exact L1 penalty: zero slack when the hard one is feasible),
            one solve per variant and never an infeasible one.
    """

    horizon: int = 15
    max_rows: int = 48
    epsilon: float = 0.05
    drop_fraction: float = 0.5
    drop_blocking: bool = True
    agent_radius: float = 50.0
    acceleration_range: tuple[float, float] = (-4.0, 2.3)
    max_jerk: float = 8.0
    max_yaw_rate: float = 0.9
    max_lateral_acceleration_planned: float = 4.5
    max_steering_rate: float = 1.0
    brake_deceleration: float = 4.0
    max_lateral_acceleration: float = 3.0
    lateral_limit: float = 1.5
    base_margin: float = 0.3
    follower_distance: float = 3.0
    ego_discs: int = 2
    agent_discs: int = 2
    weights: MpcWeights = field(default_factory=MpcWeights)
    solver: str = "CLARABEL"
    strategy: str = "hard-first"
    osqp: dict = field(
        default_factory=lambda: {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 10000}
    )


@dataclass(frozen=True, eq=False)
class Plan(ArrayRecord):
    """One solution of the planner, world frame.

    Attributes:
        states: [N + 1, 4] (x [m], y [m], ψ [rad], v [m/s]), the current state first.
        controls: [N, 2] (a [m/s²], δ [rad]).
        status: solver status of the chosen solution, or ``"fallback"``.
        variant: ``"go"``, ``"brake"``, ``"soft"`` (slack allowed) or ``"emergency"``.
        slack_used: summed slack of the collision rows, metres (0 unless ``soft``).
        solve_ms: wall time of all solves this step, milliseconds.
        cost: objective value of the chosen solution (inf for the emergency fallback).
        rows: the chance-constraint rows the chosen solution satisfied (None: no agents).
    """

    states: np.ndarray
    controls: np.ndarray
    status: str
    variant: str
    slack_used: float
    solve_ms: float
    cost: float
    rows: CollisionRows | None = field(default=None, repr=False)

    @property
    def fallback(self) -> bool:
        return self.variant == "emergency"

    def action(self, model: BicycleModel) -> np.ndarray:
        """The first control as a ContinuousAction in [-1, 1]²."""
        a, delta = self.controls[0]
        return np.clip([a / model.max_acceleration, delta / model.max_steering], -1.0, 1.0).astype(
            np.float32
        )


class MpcProblem:
    """The QP, built once with cvxpy Parameters (DPP), re-solved with new parameter values.

    Two problems share every variable and parameter: ``hard`` (collision rows and the lane
    limit as constraints) and ``soft`` (both relaxed by L1-penalized slack). Keeping the slack
    out of the hard problem makes it about a quarter of the size.
    """

    def __init__(self, config: MpcConfig, model: BicycleModel) -> None:
        n, r, w = config.horizon, config.max_rows, config.weights
        self.config, self.model = config, model
        x = cp.Variable((n + 1, 4))
        u = cp.Variable((n, 2))
        slack = cp.Variable(n * r, nonneg=True)
        lateral_slack = cp.Variable(n, nonneg=True)
        self.x0 = cp.Parameter(4)
        self.a_mats = [cp.Parameter((4, 4)) for _ in range(n)]
        self.b_mats = [cp.Parameter((4, 2)) for _ in range(n)]
        self.offsets = [cp.Parameter(4) for _ in range(n)]
        self.ref_normal = cp.Parameter((n, 2))
        self.ref_lateral_offset = cp.Parameter(n)  # n_refᵀ p_ref
        self.ref_heading = cp.Parameter(n)
        self.ref_speed = cp.Parameter(n)
        self.u_prev = cp.Parameter(2)
        self.row_normals = cp.Parameter((n * r, 2))
        self.row_bounds = cp.Parameter(n * r)
        self.lateral_limit = cp.Parameter(n, nonneg=True)
        self.lateral_slack_cap = cp.Parameter(nonneg=True)  # how far past the limit, metres
        self.steering_limit = cp.Parameter(n, nonneg=True)  # comfort |δ| bound per step [rad]

        base = [x[0] == self.x0]
        for k in range(n):
            base.append(x[k + 1] == self.a_mats[k] @ x[k] + self.b_mats[k] @ u[k] + self.offsets[k])
        du_first = u[0] - self.u_prev
        du_rest = u[1:] - u[:-1]
        a_min, a_max = config.acceleration_range
        base += [
            u[:, 0] <= a_max,
            cp.abs(u[:, 1]) <= self.steering_limit,
            x[1:, 3] >= 0.0,
            cp.abs(du_first[0]) <= config.max_jerk * model.dt,
            cp.abs(du_first[1]) <= config.max_steering_rate * model.dt,
            cp.abs(du_rest[:, 0]) <= config.max_jerk * model.dt,
            cp.abs(du_rest[:, 1]) <= config.max_steering_rate * model.dt,
        ]
        select = np.kron(np.eye(n), np.ones((r, 1)))  # row -> its step
        row_lhs = cp.sum(cp.multiply(self.row_normals, select @ x[1:, :2]), axis=1)
        lateral = cp.sum(cp.multiply(self.ref_normal, x[1:, :2]), axis=1) - self.ref_lateral_offset
        cost = (
            w.lateral * cp.sum_squares(lateral)
            + w.heading * cp.sum_squares(x[1:, 2] - self.ref_heading)
            + w.speed * cp.sum_squares(x[1:, 3] - self.ref_speed)
            + w.acceleration * cp.sum_squares(u[:, 0])
            + w.steering * cp.sum_squares(u[:, 1])
            + w.acceleration_rate * (cp.square(du_first[0]) + cp.sum_squares(du_rest[:, 0]))
            + w.steering_rate * (cp.square(du_first[1]) + cp.sum_squares(du_rest[:, 1]))
        )
        self.hard = cp.Problem(
            cp.Minimize(cost),
            [
                *base,
                u[:, 0] >= a_min,
                row_lhs >= self.row_bounds,
                cp.abs(lateral) <= self.lateral_limit,
            ],
        )
        self.soft = cp.Problem(
            cp.Minimize(cost + w.slack * cp.sum(slack) + w.lateral_slack * cp.sum(lateral_slack)),
            [
                *base,
                u[:, 0] >= -model.max_acceleration,  # slack plans may brake as hard as it can
                row_lhs + slack >= self.row_bounds,
                cp.abs(lateral) <= self.lateral_limit + lateral_slack,
                lateral_slack <= self.lateral_slack_cap,
            ],
        )
        for problem in (self.hard, self.soft):
            if not problem.is_dcp(dpp=True):
                raise AssertionError("the MPC problems must be DPP to be re-solved fast")
        self.x, self.u, self.slack, self.lateral_slack = x, u, slack, lateral_slack
        self.direct = {id(p): DirectOsqp(p, config.osqp) for p in (self.hard, self.soft)}

    def solve(self, soft: bool = False) -> tuple[str, float, float]:
        """Solves the hard (or soft) problem with the current parameters.

        Returns:
            (status, objective value, seconds); the variables hold the solution.

        Raises:
            ValueError: a parameter holds a non-finite value (a bug upstream, never hidden).
        """
        problem = self.soft if soft else self.hard
        for param in problem.parameters():
            if not np.all(np.isfinite(param.value)):
                raise ValueError(f"MPC parameter {param.name()} is not finite: {param.value}")
        start = time.perf_counter()
        try:
            if self.config.solver == "OSQP-direct":
                self.direct[id(problem)].solve()
            elif self.config.solver == "OSQP":
                problem.solve(solver=cp.OSQP, warm_start=True, **self.config.osqp)
            else:
                problem.solve(solver=self.config.solver)
            status = problem.status
        except cp.error.SolverError as err:
            status = f"solver_error: {err}"
        if status in SOLVED and not self._plausible():
            status = "rejected: inaccurate solution"  # e.g. optimal_inaccurate with garbage
        value = float(problem.value) if status in SOLVED else float("inf")
        return status, value, time.perf_counter() - start

    def _plausible(self) -> bool:
        """Finite, bounded (|x| <= 1e4 in the ego-centred frame) and dynamically consistent."""
        x, u = self.x.value, self.u.value
        if x is None or u is None or not (np.isfinite(x).all() and np.isfinite(u).all()):
            return False
        if np.abs(x).max() > 1.0e4:
            return False
        for k in range(self.config.horizon):
            pred = self.a_mats[k].value @ x[k] + self.b_mats[k].value @ u[k] + self.offsets[k].value
            if np.abs(pred - x[k + 1]).max() > 1e-2:
                return False
        return True


@dataclass(frozen=True)
class _Nominal:
    """A nominal trajectory in the ego-centred frame: states [N + 1, 4], controls [N, 2].

    ``hold_position`` fixes the constraint normals from the ego's current position instead of
    the nominal's (the yield variant: stay on this side of every agent).
    """

    states: np.ndarray
    controls: np.ndarray
    hold_position: bool = False


class MpcPlanner:
    """Receding-horizon planner around :class:`MpcProblem`.

    Args:
        config: :class:`MpcConfig`.
        model: the vehicle model (highway-env's bicycle at 5 Hz by default).
    """

    def __init__(self, config: MpcConfig | None = None, model: BicycleModel | None = None):
        self.config = config or MpcConfig()
        self.model = model or BicycleModel()
        self.problem = MpcProblem(self.config, self.model)
        self.ego_cover = DiscCover.of_box(5.0, 2.0, self.config.ego_discs)
        self.agent_cover = DiscCover.of_box(5.0, 2.0, self.config.agent_discs)
        self.reset()

    def reset(self) -> None:
        """Forgets the previous plan (a new episode)."""
        self.previous: Plan | None = None
        self.u_applied = np.zeros(2)

    # -- reference ---------------------------------------------------------------------------

    def _speed_profile(self, route: Route, s: np.ndarray) -> np.ndarray:
        """Reference speed [m/s] at arc lengths ``s``: route speed capped in curves."""
        v_route = np.interp(s, route.arc_length, route.reference_speed)
        kappa = curvature_at(route.points, s)
        return np.minimum(v_route, curve_speed(kappa, self.config.max_lateral_acceleration))

    def _along_route(self, route: Route, s0: float, speeds: np.ndarray, origin) -> _Nominal:
        """A nominal that follows the route centreline at ``speeds`` [N + 1]."""
        dt = self.model.dt
        s = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (speeds[1:] + speeds[:-1]) * dt)])
        xy, heading = interpolate_polyline(route.points, s)
        states = np.column_stack([xy - origin, heading, speeds])
        accel = np.diff(speeds) / dt
        return _Nominal(states=states, controls=np.column_stack([accel, np.zeros(len(accel))]))

    def _nominals(self, scene: Scene, x0: np.ndarray) -> dict[str, _Nominal]:
        n, dt = self.config.horizon, self.model.dt
        route, origin = scene.route, x0[:2]
        s0 = float(route.project(x0[:2])[0])
        v0 = float(x0[3])
        nominals = {}
        if self.previous is not None:
            controls = np.vstack([self.previous.controls[1:], self.previous.controls[-1:]])
            start = x0.copy()
            start[:2] = 0.0
            nominals["go"] = _Nominal(self.model.rollout(start, controls), controls)
        else:
            target = float(self._speed_profile(route, np.array([s0]))[0])
            ramp = np.minimum(v0 + 2.0 * dt * np.arange(n + 1), max(target, v0))
            nominals["go"] = self._along_route(route, s0, ramp, origin)
        brake = np.maximum(v0 - self.config.brake_deceleration * dt * np.arange(n + 1), 0.0)
        along = self._along_route(route, s0, brake, origin)
        nominals["brake"] = _Nominal(along.states, along.controls, hold_position=True)
        for nominal in nominals.values():  # heading continuity with the actual state
            nominal.states[:, 2] = x0[2] + np.unwrap(wrap_angle(nominal.states[:, 2] - x0[2]))
            nominal.states[0] = np.array([0.0, 0.0, x0[2], x0[3]])
        return nominals

    # -- parameters --------------------------------------------------------------------------

    def _set_reference(self, scene: Scene, nominal: _Nominal, origin: np.ndarray) -> None:
        route = scene.route
        xy = nominal.states[1:, :2] + origin
        s, _, _ = route.project(xy)
        p_ref, h_ref = interpolate_polyline(route.points, s)
        normal = np.column_stack([-np.sin(h_ref), np.cos(h_ref)])
        prob = self.problem
        prob.ref_normal.value = normal
        prob.ref_lateral_offset.value = np.sum(normal * (p_ref - origin), axis=1)
        psi = nominal.states[1:, 2]
        prob.ref_heading.value = psi + wrap_angle(h_ref - psi)
        prob.ref_speed.value = self._speed_profile(route, s)
        prob.lateral_limit.value = np.full(self.config.horizon, self.config.lateral_limit)
        prob.steering_limit.value = self._steering_limit(nominal.states[:-1, 3])
        # the soft problem may exceed the lane limit only as far as the ego already does
        _, d_now, _ = scene.route.project(nominal.states[0, :2] + origin)
        prob.lateral_slack_cap.value = max(abs(float(d_now)) - self.config.lateral_limit, 0.0) + 0.1

    def _steering_limit(self, speeds: np.ndarray) -> np.ndarray:
        """|δ| [rad] that keeps yaw rate and lateral acceleration comfortable at ``speeds``."""
        cfg, model = self.config, self.model
        v = np.maximum(speeds, 1.0)
        omega = np.minimum(cfg.max_yaw_rate, cfg.max_lateral_acceleration_planned / v)
        beta = np.arcsin(np.minimum(1.0, omega * model.length / (2.0 * v)))
        return np.minimum(np.arctan(2.0 * np.tan(beta)), model.max_steering)

    def _set_dynamics(self, nominal: _Nominal) -> None:
        a_mats, b_mats, offsets = self.model.linearize(nominal.states[:-1], nominal.controls)
        for k in range(self.config.horizon):
            self.problem.a_mats[k].value = a_mats[k]
            self.problem.b_mats[k].value = b_mats[k]
            self.problem.offsets[k].value = offsets[k]

    def _rows(self, prediction: Prediction | None, x0, nominal: _Nominal) -> CollisionRows | None:
        cfg, n = self.config, self.config.horizon
        if prediction is None or prediction.num_agents == 0:
            return None
        if prediction.horizon < n:
            raise ValueError(f"prediction horizon {prediction.horizon} < planning horizon {n}")
        origin = x0[:2]
        means = prediction.means[:, :, :n] - origin
        near = np.linalg.norm(means[:, :, 0], axis=-1).min(axis=1) <= cfg.agent_radius
        # followers: behind the ego and driving its way; it cannot avoid them by planning,
        # and their constant-velocity futures would only freeze it
        forward = np.array([np.cos(x0[2]), np.sin(x0[2])])
        behind = (means[:, :, 0] @ forward < -cfg.follower_distance).all(axis=1)
        # the mixture's expected first-step motion: one creeping or stopping mode among K does
        # not make a follower a threat to plan against
        motion = prediction.means[:, :, min(1, n - 1)] - prediction.means[:, :, 0]
        same_way = np.einsum("ak,akd->ad", prediction.probs, motion) @ forward > 0.0
        near &= ~(behind & same_way)
        if not near.any():
            return None
        means = means[near]
        cov = prediction.covariances[near][:, :, :n]
        probs = prediction.probs[near]
        risks = np.stack([allocate_risk(p, cfg.epsilon, cfg.drop_fraction) for p in probs])
        steps = np.diff(
            np.concatenate([means[:, :, :1], means], axis=2), axis=2
        )  # first step: zero displacement -> heading from the next one
        steps[:, :, 0] = steps[:, :, 1] if n > 1 else steps[:, :, 0]
        heading = np.arctan2(steps[..., 1], steps[..., 0])
        velocity = steps / self.model.dt
        nom = nominal.states[1:].copy()
        if nominal.hold_position:
            nom[:, :2] = 0.0  # the ego-centred frame's origin is the ego now
        nominal_velocity = nom[:, 3:4] * np.column_stack([np.cos(nom[:, 2]), np.sin(nom[:, 2])])

        def rows_for(risks: np.ndarray) -> CollisionRows:
            return collision_rows(
                means,
                cov,
                risks,
                heading,
                nom[:, :2],
                nom[:, 2],
                nominal_velocity,
                velocity,
                self.ego_cover,
                self.agent_cover,
                cfg.max_rows,
                cfg.base_margin,
            )

        rows = rows_for(risks)
        if cfg.drop_blocking and probs.shape[1] > 1:
            # modes whose rows the nominal plan violates are dropped first, budget permitting
            blocking = np.zeros(probs.shape, dtype=bool)
            hit = (rows.agent >= 0) & (rows.slack_at_nominal < 0)
            blocking[rows.agent[hit], rows.mode[hit]] = True
            if blocking.any():
                risks = np.stack(
                    [
                        allocate_risk(p, cfg.epsilon, cfg.drop_fraction, b)
                        for p, b in zip(probs, blocking, strict=True)
                    ]
                )
                rows = rows_for(risks)
        # name each row's agent by track id and weigh it by its mode's probability
        on = rows.agent >= 0
        agent = np.flatnonzero(near)[np.where(on, rows.agent, 0)]
        rows.track_id[on] = prediction.track_ids[agent[on]]
        rows.weight[on] = prediction.probs[agent[on], rows.mode[on]]
        return rows

    def _set_rows(self, rows: CollisionRows | None) -> None:
        n, r = self.config.horizon, self.config.max_rows
        if rows is None:
            self.problem.row_normals.value = np.zeros((n * r, 2))
            self.problem.row_bounds.value = np.full(n * r, INACTIVE_BOUND)
        else:
            self.problem.row_normals.value = rows.normals.reshape(n * r, 2)
            self.problem.row_bounds.value = rows.bounds.reshape(n * r)

    def _slack_used(self) -> float:
        """Summed collision and lane slack of the latest soft solution, metres."""
        return float(np.sum(self.problem.slack.value) + np.sum(self.problem.lateral_slack.value))

    def _configure(
        self, scene: Scene, nominal: _Nominal, rows: CollisionRows | None, origin
    ) -> None:
        """Sets every parameter that depends on the variant's nominal trajectory."""
        self._set_dynamics(nominal)
        self._set_reference(scene, nominal, origin)
        self._set_rows(rows)

    # -- planning ----------------------------------------------------------------------------

    def plan(self, scene: Scene, prediction: Prediction | None) -> Plan:
        """Plans from the scene's ego state, avoiding ``prediction`` (None: no agents)."""
        ego = scene.ego_index
        x0 = np.array([*scene.current_xy[ego], scene.heading[ego, -1], scene.speed[ego, -1]])
        origin = x0[:2].copy()
        prob = self.problem
        prob.x0.value = np.array([0.0, 0.0, x0[2], x0[3]])
        prob.u_prev.value = self.u_applied
        nominals = self._nominals(scene, x0)
        solve_s = 0.0
        best = None
        rows_of: dict[str, CollisionRows | None] = {}
        soft_first = self.config.strategy == "exact-penalty"
        softs = []  # (value, variant, status, x, u, rows, slack) of soft solutions with slack
        for variant, nominal in nominals.items():
            rows_of[variant] = self._rows(prediction, x0, nominal)
            self._configure(scene, nominal, rows_of[variant], origin)
            status, value, secs = prob.solve(soft=soft_first)
            solve_s += secs
            if status not in SOLVED:
                continue
            slack = self._slack_used() if soft_first else 0.0
            solution = (
                value,
                variant,
                status,
                prob.x.value.copy(),
                prob.u.value.copy(),
                rows_of[variant],
                slack,
            )
            if slack > SLACK_TOLERANCE:
                softs.append(solution)
            elif best is None or value < best[2]:
                best = (variant, status, value, *solution[3:])
        if best is None and softs:  # every variant needs slack: the cheapest
            value, _, status, xs, us, rows, slack = min(softs, key=lambda sol: sol[0])
            best = ("soft", status, value, xs, us, rows, slack)
        elif best is None and not soft_first:  # no hard-feasible variant: brake with slack
            rows = rows_of["brake"]
            self._configure(scene, nominals["brake"], rows, origin)
            status, value, secs = prob.solve(soft=True)
            solve_s += secs
            if status in SOLVED:
                best = (
                    "soft",
                    status,
                    value,
                    prob.x.value.copy(),
                    prob.u.value.copy(),
                    rows,
                    self._slack_used(),
                )
        if best is None:
            plan = self._emergency(scene, x0, solve_s)
        else:
            variant, status, cost, xs, us, rows, slack = best
            xs = xs.copy()
            xs[:, :2] += origin
            plan = Plan(xs, us, status, variant, slack, 1e3 * solve_s, cost, rows)
        self.previous = plan if not plan.fallback else None
        self.u_applied = plan.controls[0].copy()
        return plan

    def _emergency(self, scene: Scene, x0: np.ndarray, solve_s: float) -> Plan:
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
            1e3 * solve_s,
            float("inf"),
            None,
        )
