"""The chance-constrained contingency MPC ego planner: one QP per step over a scenario tree.

Each policy step, the planner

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

``branches = 1`` is the single-trajectory ablation: one trajectory that satisfies every kept
mode of every agent over the whole horizon. The problem lives in an ego-centred frame (the
ego at the origin) for conditioning; the returned :class:`Plan` is in the world frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields, replace

import numpy as np

from mp_planner.geometry import curvature_at, curve_speed, interpolate_polyline, wrap_angle
from mp_planner.planning.chance import tightening
from mp_planner.planning.contingency import (
    MIN_RISK,
    UNUSED_WEIGHT,
    ScenarioTree,
    build_tree,
    mode_geometry,
)
from mp_planner.planning.footprint import agent_boxes, separating_rows, substep_margin
from mp_planner.planning.homotopy import decision_rows
from mp_planner.planning.occupancy import Occupancy, route_occupancy
from mp_planner.planning.speed_search import SearchConfig, SpeedDecision, search
from mp_planner.planning.tracking import pure_pursuit_steering
from mp_planner.planning.tree_qp import (
    SOLVERS,
    TreeData,
    TreeLimits,
    TreeQp,
    TreeShape,
    TreeWeights,
)
from mp_planner.planning.vehicle_model import BicycleModel
from mp_planner.prediction import Prediction
from mp_planner.types import (
    NON_NEGATIVE,
    POSITIVE,
    ArrayRecord,
    Route,
    Scene,
    check_integers,
    check_numbers,
    is_finite_number,
)

SLACK_TOLERANCE = 1e-3  # [m] summed slack below this counts as a hard-feasible solution


@dataclass(frozen=True)
class MpcConfig:
    """Planner settings, frozen once the problem is built.

    Attributes:
        horizon: N, planning steps of ``dt`` (default 15 = 3 s).
        branches: B, scenario branches after the shared steps (1: the single trajectory).
        commit_steps: C, steps whose controls every branch shares (default 3 = 0.6 s: the
            time the ego needs to see which scenario happens — a mode's path separates from
            the others by a metre or more within about half a second at junction speeds —
            and short enough that braking from its end still stops before a conflict).
        max_rows: collision rows per tree node (the least binding beyond it are dropped and
            counted).
        epsilon: per-agent collision-risk budget ε.
        drop_fraction: share of ε that dropped modes may use (conflicting modes first).
        charge_fraction: largest share of ε the contingency charge of one agent may take.
        agent_radius: agents farther than this from the ego now are ignored, metres.
        acceleration_range: (min, max) planned acceleration, m/s², inside nuPlan's comfort
            limits (−4.05…2.40); the emergency brake uses the vehicle's −5.
        max_jerk: |Δa| / dt bound, m/s³ (nuPlan's comfort limit is 8.37).
        max_yaw_rate, max_lateral_acceleration_planned: comfort bounds (rad/s, m/s²; nuPlan:
            0.95 and 4.89) turned into a steering bound per step from the nominal speed v:
            ψ̇ = v sin β / (L/2) ≤ min(ω, A / v) with β = atan(½ tan δ).
        max_steering_rate: |Δδ| / dt bound, rad/s.
        brake_deceleration: deceleration of a new branch's nominal, m/s².
        max_lateral_acceleration: caps the reference speed in curves, m/s².
        lateral_limit: |offset| of the ego centre from the route, metres (exceeding it costs
            the lane slack penalty).
        base_margin: metres added to every collision row.
        follower_distance: agents this far behind the ego (metres, along its heading) that
            drive its way are left out: planning cannot avoid a car from behind.
        weights: cost weights and slack penalties.
        solver: ``"OSQP"`` (warm-started in place) or ``"PIQP"``.
        solver_settings: passed to the solver.
        compact_rows: solve each step's QP on a copy with only as many rows a node as the
            step uses (:class:`~.tree_qp.TreeQp`'s ``compact``): the same problem, fewer
            inactive rows for the solver (timings: docs/benchmarks.md). An interior-point
            solver's iterates depend on the inactive rows too, so switching it moves
            closed-loop episodes at the last bits.
        standing_speed: m/s. A predicted mode slower than this over a step keeps the heading
            the agent has now; faster, its box is laid along the step's displacement. At
            1 m/s standing cars' boxes stay where they stand; the old rule (5 mm/s: 1 mm a
            step, ``+standing_speed=0.005``) took a network's centimetre jitter of a standing
            car for motion, and the box of a car standing beside the ego's lane then turned
            at random across it (the merge deadlock,
            docs/experiments/standing_and_lane_entering_modes.md).
        lane_conflicts: a mode whose mean is in the ego's lane ahead within the horizon
            conflicts (:mod:`.contingency`) however far ahead it is, not only within the
            ego's reach (``false``: the old rule): its rows hold the ego behind it on every
            branch it is on, so a car's small creeping modes that were not counted as
            conflicting held the ego behind a car standing beside its lane on the branch
            where the car stays (the merge deadlock,
            docs/experiments/standing_and_lane_entering_modes.md).
        decide: decide the crossing first, then optimize inside the decision: the speed
            search (:mod:`.speed_search`) over the route's s–t occupancy (:mod:`.occupancy`)
            ``search_steps`` ahead chooses, for every predicted mode, pass-before or yield
            within the per-agent risk budget and the commitment rule (no profile ends standing
            inside a conflict zone); the QP then tracks the decided speeds with rows on the
            decided side of each mode (:mod:`.homotopy`). One trajectory: ``branches`` and
            ``commit_steps`` are set to 1 and the horizon, and the tree's rows are not built.
        search_steps: steps of ``dt`` the search looks ahead (default 30 = 6 s, MultiPath's
            horizon); predictors built for the policy predict at least as many.
    """

    horizon: int = 15
    branches: int = 3
    commit_steps: int = 3
    max_rows: int = 20
    epsilon: float = 0.05
    drop_fraction: float = 0.5
    charge_fraction: float = 0.5
    agent_radius: float = 50.0
    acceleration_range: tuple[float, float] = (-4.0, 2.3)
    max_jerk: float = 8.0
    max_yaw_rate: float = 0.9
    max_lateral_acceleration_planned: float = 4.5
    max_steering_rate: float = 1.0
    brake_deceleration: float = 4.0
    max_lateral_acceleration: float = 3.0
    lateral_limit: float = 0.8
    base_margin: float = 0.3
    follower_distance: float = 3.0
    weights: TreeWeights = field(default_factory=TreeWeights)
    solver: str = "PIQP"
    solver_settings: dict = field(default_factory=dict)
    compact_rows: bool = True
    standing_speed: float = 1.0
    lane_conflicts: bool = True
    decide: bool = False
    search_steps: int = 30

    def __post_init__(self) -> None:
        """Every setting checked for type, range and consistency with the others.

        Raises:
            ValueError: one line naming the setting, its value and what is allowed.
        """
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(f.default, bool) and not isinstance(value, bool | np.bool_):
                raise ValueError(f"{f.name} must be true or false, got {value!r}")
        check_integers(self, _INTEGERS)
        check_numbers(self, _NUMBERS)
        low_high = self.acceleration_range
        if not (
            isinstance(low_high, tuple | list)
            and len(low_high) == 2
            and all(is_finite_number(a) for a in low_high)
            and low_high[0] < 0 < low_high[1]
        ):
            raise ValueError(
                "acceleration_range must be (min, max) in m/s² with min < 0 < max, got "
                f"{low_high!r}"
            )
        if self.solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {self.solver!r}")
        if not isinstance(self.solver_settings, dict):
            raise ValueError(f"solver_settings must be a dict, got {self.solver_settings!r}")
        if not isinstance(self.weights, TreeWeights):
            raise ValueError(f"weights must be a TreeWeights, got {self.weights!r}")
        for f in fields(self.weights):
            value = getattr(self.weights, f.name)
            if not (is_finite_number(value) and value >= 0):
                raise ValueError(f"weights.{f.name} must be a finite number >= 0, got {value!r}")
        defaults = {f.name: f.default for f in fields(self)}
        for name, (other, needed) in _NEEDS.items():
            if getattr(self, name) != defaults[name] and bool(getattr(self, other)) != needed:
                raise ValueError(
                    f"{name}={getattr(self, name)!r} needs {other}={str(needed).lower()}; "
                    f"with {other}={str(not needed).lower()} {name} is unused"
                )
        charged = self.branches > 1
        least = self.epsilon * (1 - self.drop_fraction) * (1 - self.charge_fraction * charged)
        if least < MIN_RISK:
            fractions = "(1 - drop_fraction)" + " * (1 - charge_fraction)" * charged
            raise ValueError(
                f"epsilon * {fractions} = {least:.3g} leaves a kept mode less risk than "
                f"{MIN_RISK:g} (the 3σ relevance test's); raise epsilon (now {self.epsilon!r}) "
                "or lower the fractions"
            )


_INTEGERS = {
    "horizon": 1,
    "branches": 1,
    "commit_steps": 1,
    "max_rows": 1,
    "search_steps": 1,
}
"""MpcConfig's integer settings and their least values (commit_steps beyond the horizon is
the whole horizon shared)."""
_NUMBERS = {
    "epsilon": ("in (0, 1)", lambda v: 0 < v < 1),
    "drop_fraction": ("in [0, 1)", lambda v: 0 <= v < 1),
    "charge_fraction": ("in [0, 1)", lambda v: 0 <= v < 1),
    **dict.fromkeys(
        (
            "agent_radius",
            "max_jerk",
            "max_yaw_rate",
            "max_lateral_acceleration_planned",
            "max_steering_rate",
            "brake_deceleration",
            "max_lateral_acceleration",
        ),
        POSITIVE,
    ),
    **dict.fromkeys(("lateral_limit", "base_margin", "follower_distance"), NON_NEGATIVE),
    "standing_speed": ("a finite speed >= 0 m/s", lambda v: v >= 0),
}
"""MpcConfig's real-valued settings: (what is allowed, the test)."""
_NEEDS = {"search_steps": ("decide", True)}
"""Settings that act only with another one: a value other than the default needs it so."""


SINGLE = {"branches": 1, "commit_steps": 15}
"""The single-trajectory ablation's overrides of :class:`MpcConfig`."""


@dataclass(frozen=True, eq=False)
class PlanRows(ArrayRecord):
    """The collision rows a plan satisfies, each (agent, mode, step) once, on the branch the
    ego would follow if that mode happens: ``normal ᵀ p_ego ≥ bound``.

    Attributes (M rows):
        normal: [M, 2] unit normals from the agent towards the ego (ego-centred frame = world
            directions).
        bound: [M] right-hand side in the frame centred on ``Plan.states[0]``, metres.
        margin: [M] base + substep margin in it, metres (no tightening).
        step: [M] planning step 1..N; branch: [M] branch whose path carries the row.
        track_id, mode: [M] the agent's track id and its mode; weight: [M] π of the mode.
        agent_half: [M, 2] the agent's half length and width, metres.
        ego_half: [2] the ego's half length and width, metres.
    """

    normal: np.ndarray
    bound: np.ndarray
    margin: np.ndarray
    step: np.ndarray
    branch: np.ndarray
    track_id: np.ndarray
    mode: np.ndarray
    weight: np.ndarray
    agent_half: np.ndarray
    ego_half: np.ndarray


@dataclass(frozen=True)
class PlanTelemetry:
    """What one step's planning did: counts and the scenario tree's shape.

    Attributes:
        agents, modes: agents and (agent, mode) pairs predicted within ``agent_radius``.
        irrelevant_modes: of those, modes beyond the ego's reach (no rows).
        conflicting_modes: relevant modes entering the ego's band ahead.
        rows: active collision rows in the QP; overflow: rows beyond ``max_rows`` a node.
        critical: [B] track id of each branch's critical agent (−1 none).
        risk_bound: largest per-agent bound Σ_k π_k ε_k + c_j (≤ ε).
        solver_status: the QP solver's status word.
    """

    agents: int = 0
    modes: int = 0
    irrelevant_modes: int = 0
    conflicting_modes: int = 0
    rows: int = 0
    overflow: int = 0
    critical: tuple[int, ...] = ()
    risk_bound: float = 0.0
    solver_status: str = ""


@dataclass(frozen=True, eq=False)
class Plan(ArrayRecord):
    """One solution of the planner, world frame.

    Attributes:
        states: [N + 1, 4] (x [m], y [m], ψ [rad], v [m/s]) along the most likely branch,
            the current state first.
        controls: [N, 2] (a [m/s²], δ [rad]) along it; the first is the one applied.
        status: ``"solved"``, or the solver's word for why not (then ``"fallback"``).
        variant: ``"plan"`` (no slack on the shared steps or the likeliest branch),
            ``"soft"`` (slack there: no hard-feasible plan) or ``"emergency"``.
        slack_used: summed collision and lane slack over the whole tree, metres.
        solve_ms: wall time of the QP (update and solve), milliseconds.
        cost: objective value (inf for the emergency fallback).
        rows: the collision rows of the plan (None: no agent had any).
        branch_states: [B, N + 1, 4] every branch's states; branch_weights: [B].
        commit_steps: C.
        telemetry: counts of this step (:class:`PlanTelemetry`).
    """

    states: np.ndarray
    controls: np.ndarray
    status: str
    variant: str
    slack_used: float
    solve_ms: float
    cost: float
    rows: PlanRows | None = field(default=None, repr=False)
    branch_states: np.ndarray | None = field(default=None, repr=False)
    branch_controls: np.ndarray | None = field(default=None, repr=False)
    branch_weights: np.ndarray | None = None
    commit_steps: int = 0
    telemetry: PlanTelemetry = field(default_factory=PlanTelemetry)

    @property
    def fallback(self) -> bool:
        return self.variant == "emergency"

    def action(self, model: BicycleModel) -> np.ndarray:
        """The first control as a ContinuousAction in [-1, 1]², never braking into reverse."""
        a, delta = self.controls[0]
        a = max(a, -max(float(self.states[0, 3]), 0.0) / model.dt)
        return np.clip([a / model.max_acceleration, delta / model.max_steering], -1.0, 1.0).astype(
            np.float32
        )


@dataclass(frozen=True)
class _Nominals:
    """Per branch path b: states [B, N + 1, 4] (ego-centred), controls [B, N, 2], arc lengths
    [B, N + 1] on the route and the braking nominal's positions [N + 1, 2]."""

    states: np.ndarray
    controls: np.ndarray
    s: np.ndarray
    brake_xy: np.ndarray


@dataclass(frozen=True)
class _Agents:
    """The predicted agents the rows are built from (ego-centred), M = A·K flattened modes."""

    index: np.ndarray  # [A] into the prediction
    means: np.ndarray  # [A, K, N, 2]
    cov: np.ndarray  # [A, K, N, 2, 2]
    heading: np.ndarray  # [A, K, N]
    velocity: np.ndarray  # [A, K, N, 2]
    half: np.ndarray  # [A, 2]


class MpcPlanner:
    """Receding-horizon contingency planner around :class:`~.tree_qp.TreeQp`.

    Args:
        config: :class:`MpcConfig`.
        model: the vehicle model until a scene says otherwise (highway-env's bicycle at the
            presets' 5 Hz by default): a scene whose :class:`~mp_planner.types.Dynamics` or
            ego length differ makes the planner rebuild its model and QP for them.
    """

    def __init__(self, config: MpcConfig | None = None, model: BicycleModel | None = None):
        config = config or MpcConfig()
        if config.decide:  # the decision replaces the tree's scenarios: one trajectory
            config = replace(config, branches=1, commit_steps=config.horizon)
        self.config = config
        self._build(model or BicycleModel())

    def _build(self, model: BicycleModel) -> None:
        """The QP and tree bookkeeping for ``model`` (its dt enters the rate limits)."""
        cfg = self.config
        self.model = model
        commit = min(cfg.commit_steps, cfg.horizon)
        self.shape = TreeShape(cfg.horizon, commit, cfg.branches, cfg.max_rows)
        self.qp = TreeQp(
            self.shape,
            cfg.weights,
            TreeLimits(cfg.acceleration_range, cfg.max_jerk, cfg.max_steering_rate, self.model.dt),
            cfg.solver,
            cfg.solver_settings,
            compact=cfg.compact_rows,
        )
        self._paths = np.stack([self.shape.path(b) for b in range(cfg.branches)])  # [B, N]
        self._node_branch = np.full(self.shape.nodes, -1)  # −1: trunk
        self._node_step = self.shape.steps()
        for b in range(cfg.branches):
            own = self._paths[b][commit:]
            self._node_branch[own] = b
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
        v_route = np.interp(s, route.arc_length, route.reference_speed)
        kappa = curvature_at(route.points, s)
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
        speeds = np.empty((cfg.branches, n + 1))
        for b in range(cfg.branches):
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
                np.zeros((cfg.branches, 1)),
                np.cumsum(0.5 * (speeds[:, 1:] + speeds[:, :-1]) * dt, 1),
            ],
            axis=1,
        )
        xy, heading = interpolate_polyline(route.points, s)
        heading = x0[2] + np.unwrap(wrap_angle(heading - x0[2]), axis=1)
        states = np.concatenate([xy - x0[:2], heading[..., None], speeds[..., None]], axis=-1)
        states[:, 0] = [0.0, 0.0, x0[2], x0[3]]
        kappa = curvature_at(route.points, s[:, :-1], signed=True)  # steer with the turn
        beta = np.arcsin(np.clip(kappa * model.length / 2.0, -1.0, 1.0))
        steer = np.clip(np.arctan(2.0 * np.tan(beta)), -model.max_steering, model.max_steering)
        controls = np.stack([np.diff(speeds, axis=1) / dt, steer], axis=-1)
        s_brake = s0 + np.concatenate([[0.0], np.cumsum(0.5 * (brake[1:] + brake[:-1]) * dt)])
        brake_xy, _ = interpolate_polyline(route.points, s_brake)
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
        branch = np.maximum(self._node_branch, 0)
        step = self._node_step
        return (
            nominals.states[branch, step],
            nominals.states[branch, step - 1],
            nominals.controls[branch, step - 1],
            nominals.s[branch, step],
        )

    # -- agents and rows ---------------------------------------------------------------------

    def _agents(self, scene: Scene, prediction: Prediction | None, x0) -> _Agents | None:
        cfg, n = self.config, self.config.horizon
        if prediction is None or prediction.num_agents == 0:
            return None
        if prediction.horizon < n:
            raise ValueError(f"prediction horizon {prediction.horizon} < planning horizon {n}")
        if not np.isclose(prediction.dt, self.model.dt):
            raise ValueError(
                f"prediction step {prediction.dt} s differs from the planner's {self.model.dt} s"
            )
        means = prediction.means[:, :, :n] - x0[:2]
        near = np.linalg.norm(means[:, :, 0], axis=-1).min(axis=1) <= cfg.agent_radius
        # followers: behind the ego and driving its way; it cannot avoid them by planning
        forward = np.array([np.cos(x0[2]), np.sin(x0[2])])
        behind = (means[:, :, 0] @ forward < -cfg.follower_distance).all(axis=1)
        # each predicted track's box and present heading (a default box where the scene lacks it)
        _, halves, headings_now = agent_boxes(scene, prediction.track_ids)
        motion = prediction.means[:, :, min(1, n - 1)] - prediction.means[:, :, 0]
        same_way = np.einsum("ak,akd->ad", prediction.probs, motion) @ forward > 0.0
        near &= ~(behind & same_way)
        if not near.any():
            return None
        index = np.flatnonzero(near)
        means = means[index]
        steps = np.diff(np.concatenate([means[:, :, :1], means], axis=2), axis=2)
        if n > 1:
            steps[:, :, 0] = steps[:, :, 1]
        moving = np.linalg.norm(steps, axis=-1) > cfg.standing_speed * self.model.dt
        heading = np.arctan2(steps[..., 1], steps[..., 0])
        # a standing mode keeps the heading the agent has now
        heading = np.where(moving, heading, headings_now[index][:, None, None])
        return _Agents(
            index=index,
            means=means,
            cov=prediction.covariances[index][:, :, :n],
            heading=heading,
            velocity=steps / self.model.dt,
            half=halves[index],
        )

    def _rows(
        self,
        agents: _Agents,
        tree: ScenarioTree,
        node_state: np.ndarray,
        nominals: _Nominals,
        ego_half: tuple[float, float],
        in_lane_ahead: np.ndarray,
    ):
        """Rows per node [V, R] (normals, bounds), the counts (dropped, active) and the record
        of the active ones.

        Only the (node, agent, mode, step) tuples that constrain a node are built: every node
        against its modes at its own step. Each node keeps the R most binding of them
        (smallest slack at its nominal)."""
        cfg = self.config
        v_count, r_count = self.shape.nodes, cfg.max_rows
        k_count = tree.risks.shape[1]
        branch = self._node_branch
        # which (agent, mode) constrains which node: trunk nodes every kept relevant mode
        mask = np.where(
            (branch < 0)[:, None, None], tree.trunk[None], tree.member[np.maximum(branch, 0)]
        )  # [V, A, K]
        node, agent, mode = np.nonzero(mask)
        t = self._node_step[node] - 1  # 0-based prediction step of each pair
        p_nom = node_state[node, :2]
        psi_e = node_state[node, 2]
        speed = node_state[node, 3]
        if len(node) == 0:
            empty = np.zeros(0, dtype=int)
            detail = {
                "node": empty,
                "pair": empty,
                "normal": np.zeros((0, 2)),
                "bound": np.zeros(0),
                "margin": np.zeros(0),
            }
            return (
                np.zeros((v_count, r_count, 2)),
                np.full((v_count, r_count), -np.inf),
                (0, 0),
                detail,
            )
        c = agents.means[agent, mode, t]  # [P, 2]
        psi_o = agents.heading[agent, mode, t]
        half = agents.half[agent]
        normal, reach, gap = separating_rows(p_nom, psi_e, ego_half, c, psi_o, half)
        # a nominal that runs into the agent picks its side badly, and one that jumps past a
        # car ahead in the ego's lane would plan to drive through it: take the braking
        # nominal's axis there (stay on this side of the agent, as a yielding driver does)
        redo = (gap < 0.0) | in_lane_ahead[agent, mode, t]
        if redo.any():
            n_b, reach_b, gap_b = separating_rows(
                nominals.brake_xy[t[redo]],
                psi_e[redo],
                ego_half,
                c[redo],
                psi_o[redo],
                half[redo],
            )
            use = (gap[redo] < 0.0) & (gap_b > gap[redo]) | in_lane_ahead[agent, mode, t][redo]
            idx = np.flatnonzero(redo)[use]
            normal[idx], reach[idx] = n_b[use], reach_b[use]
        ego_vel = speed[:, None] * np.column_stack([np.cos(psi_e), np.sin(psi_e)])
        agent_vel = agents.velocity[agent, mode, t]
        risk = np.minimum(tree.risks[agent, mode], 0.5)

        margin = cfg.base_margin + substep_margin(normal, ego_vel, agent_vel, self.model.h)
        tight = tightening(risk, normal, agents.cov[agent, mode, t])
        bound = np.einsum("pi,pi->p", normal, c) + reach + margin + tight
        slack_nom = np.einsum("pi,pi->p", normal, p_nom) - bound
        # the R most binding pairs of each node: sort by (node, slack), rank within the node
        order = np.lexsort((slack_nom, node))
        sorted_node = node[order]
        first = np.searchsorted(sorted_node, sorted_node, side="left")
        rank = np.arange(len(order)) - first
        keep = order[rank < r_count]
        slot = rank[rank < r_count]
        normals = np.zeros((v_count, r_count, 2))
        bounds = np.full((v_count, r_count), -np.inf)
        normals[node[keep], slot] = normal[keep]
        bounds[node[keep], slot] = bound[keep]
        detail = {
            "node": node[keep],
            "pair": agent[keep] * k_count + mode[keep],
            "normal": normal[keep],
            "bound": bound[keep],
            "margin": margin[keep],
        }
        return normals, bounds, (len(node) - len(keep), len(keep)), detail

    def _plan_rows(
        self, detail, agents: _Agents, tree: ScenarioTree, prediction, best: int, ego_half
    ) -> PlanRows:
        """Each (agent, mode, step) once, on the branch the ego follows if that mode happens:
        the critical agent's branch for its conflicting modes, else the likeliest branch."""
        k_count = tree.risks.shape[1]
        agent, mode = np.divmod(detail["pair"], k_count)
        node = detail["node"]
        branch = self._node_branch[node]
        own = np.full(tree.risks.shape, best)
        for g, j in enumerate(tree.critical):
            if j >= 0:
                own[j, tree.member[g, j] & ~tree.member[0, j]] = g
        want = own[agent, mode]
        keep = (branch < 0) | (branch == want)  # trunk rows belong to every branch
        agent, mode, node = agent[keep], mode[keep], node[keep]
        pidx = agents.index[agent]
        return PlanRows(
            normal=detail["normal"][keep],
            bound=detail["bound"][keep],
            margin=detail["margin"][keep],
            step=self._node_step[node],
            branch=np.where(self._node_branch[node] < 0, want[keep], self._node_branch[node]),
            track_id=prediction.track_ids[pidx],
            mode=mode,
            weight=prediction.probs[pidx, mode],
            agent_half=agents.half[agent],
            ego_half=np.asarray(ego_half, dtype=float),
        )

    def _decided_plan_rows(
        self, scene: Scene, prediction: Prediction, states: np.ndarray, ego_half
    ) -> PlanRows | None:
        """The rows the deciding plan keeps, as the chance metric reads them: for every region
        the decision passes or yields and every planning step it occupies, the separating axis
        of the planned ego box (``states`` [N + 1, 4], world) and the mode's mean box, with the
        region's margin; None when there is none."""
        occupancy, decision = self.last_occupancy, self.last_decision
        n = self.config.horizon
        sided = decision.passed | decision.yielded
        occupied = np.isfinite(occupancy.s_in[:, :n]) & sided[:, None]
        region, column = np.nonzero(occupied)
        if len(region) == 0:
            return None
        agent, mode, step = occupancy.agent[region], occupancy.mode[region], column + 1
        means = prediction.means[agent, mode]  # [P, L, 2]
        xy = means[np.arange(len(region)), column]
        before = means[np.arange(len(region)), np.maximum(column - 1, 0)]
        after = means[np.arange(len(region)), np.maximum(column, 1)]
        motion = np.where((column > 0)[:, None], xy - before, after - means[:, 0])
        _, half, now = agent_boxes(scene, prediction.track_ids[agent])
        moving = np.hypot(*motion.T) > self.config.standing_speed * self.model.dt
        heading = np.where(moving, np.arctan2(motion[:, 1], motion[:, 0]), now)
        ego = states[step]
        normal, reach, _ = separating_rows(ego[:, :2], ego[:, 2], ego_half, xy, heading, half)
        margin = self.last_margins[region]
        return PlanRows(
            normal=normal,
            bound=np.einsum("pi,pi->p", normal, xy - states[0, :2]) + reach + margin,
            margin=margin,
            step=step,
            branch=np.zeros(len(region), dtype=int),
            track_id=prediction.track_ids[agent],
            mode=mode,
            weight=occupancy.prob[region],
            agent_half=half,
            ego_half=np.asarray(ego_half, dtype=float),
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
        if cfg.decide and prediction is not None and prediction.num_agents:
            decided = self._decide(scene, prediction, x0, s0, ego_half)
        nominals = self._nominals(route, x0, s0, decided)
        node_state, lin_state, lin_control, node_s = self._node_values(nominals)
        # slack may take the centre past the lane limit only as far as the ego already is, plus
        # the drift it cannot stop at once (its sideways speed for 3 steps): enough that the
        # QP stays feasible, too little to swerve out of the lane around traffic
        drift = 3 * model.dt * abs(float(x0[3]) * np.sin(wrap_angle(float(x0[2]) - float(h0))))
        lateral_cap = max(abs(float(d0)) - cfg.lateral_limit, 0.0) + 0.1 + drift

        agents = None if cfg.decide else self._agents(scene, prediction, x0)
        v_count, r_count = self.shape.nodes, cfg.max_rows
        telemetry = PlanTelemetry()
        tree = None
        if decided is not None:
            normals, bounds, telemetry = self._decided_rows(route, x0, s0, node_state)
        elif agents is not None:
            tree, normals, bounds, telemetry, detail = self._collision(
                agents,
                route,
                x0,
                s0,
                lateral_cap,
                ego_half,
                nominals,
                node_state,
                prediction,
            )
        else:
            normals = np.zeros((v_count, r_count, 2))
            bounds = np.full((v_count, r_count), -np.inf)
        weights = tree.weight if tree is not None else self._default_weights()
        node_weight = np.zeros(v_count)
        for b in range(cfg.branches):
            node_weight[self._paths[b]] += weights[b]

        a_mats, b_mats, offsets = model.linearize(lin_state, lin_control)
        steering_limit = self._steering_limit(lin_state[:, 3])
        lim0 = float(steering_limit[0])
        # the linearization points are ego-centred already; x₀ = (0, 0, ψ, v)
        p_ref, h_ref = interpolate_polyline(route.points, node_s)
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
            else decided[self._node_step],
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
                [np.vstack([data.x0, solution.states[self._paths[b]]]) for b in range(cfg.branches)]
            )
            states[:, :, :2] += x0[:2]
            controls = np.stack([solution.controls[self._paths[b]] for b in range(cfg.branches)])
            on_path = np.union1d(self._paths[best], np.arange(self.shape.commit))
            slack_path = _slack(solution, on_path)
            rows = None
            if tree is not None and len(detail["pair"]):
                rows = self._plan_rows(detail, agents, tree, prediction, best, ego_half)
            elif decided is not None:
                rows = self._decided_plan_rows(scene, prediction, states[best], ego_half)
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

    def _decide(self, scene: Scene, prediction: Prediction, x0, s0: float, ego_half) -> np.ndarray:
        """The speed search over the route's occupancy (``decide``), each region widened by
        its margin (``_decision_margins``): the decided speeds [N + 1], m/s; the occupancy,
        the margins and the decision are kept (``last_occupancy``, ``last_margins``,
        ``last_decision``) for the rows and telemetry."""
        cfg = self.config
        share = SearchConfig.entered_share
        occupancy = route_occupancy(
            scene,
            prediction,
            scene.route,
            s0,
            epsilon_mode=cfg.epsilon * (1.0 - share),  # Σ_k π_k ε_k + Σ_entered π ≤ ε
            steps=cfg.search_steps,
            agent_radius=cfg.agent_radius,
            standing_speed=cfg.standing_speed,
            follower_distance=cfg.follower_distance,
            max_acceleration=cfg.acceleration_range[1],
            sigma_steps=cfg.horizon,
        )
        margins = self._decision_margins(occupancy, float(x0[3]))
        line = scene.route.yield_arc_length
        # the reference speed as knots a metre apart over what the ego can reach: the search
        # interpolates them (the curvature at every candidate would cost more than it)
        reach = float(x0[3]) * cfg.search_steps * self.model.dt
        reach += 0.5 * cfg.acceleration_range[1] * (cfg.search_steps * self.model.dt) ** 2
        knots = np.arange(0.0, reach + 2.0, 1.0)
        curve = curve_speed(
            curvature_at(scene.route.points, s0 + knots), cfg.max_lateral_acceleration
        )
        decision = search(
            occupancy,
            float(x0[3]),
            float(self.u_applied[0]),
            (knots, self._speed_profile(scene.route, s0 + knots)),
            SearchConfig(
                max_jerk=cfg.max_jerk,
                margin=0.0,
                epsilon=cfg.epsilon,
                entered_share=share,
            ),
            yield_arc_length=None if line is None else float(line) - ego_half[0] - s0,
            speed_limit=(knots, curve),
            margins=margins,
        )
        self.last_occupancy, self.last_decision = occupancy, decision
        self.last_margins = margins
        speeds = np.interp(
            np.arange(cfg.horizon + 1), np.arange(len(decision.v)), decision.v
        )  # a search shorter than the horizon holds its last speed
        speeds[0] = float(x0[3])
        return speeds

    def _decision_margins(self, occupancy: Occupancy, v0: float) -> np.ndarray:
        """Metres beyond each region's ends [M]: the base margin and highway-env's substep
        margin at the closing speed along the route of the ego at its reachable speed v_max
        and the region. A crossing's motion is across the route, which the occupancy does not
        see: it closes at v_max + the agent at the same (the worst case); a region moving
        along the route (a leader, a car joining it) at its own speed v_m there: v_max − v_m.
        Traced at the merge (seed 20016, 28406d5): one worst-case margin for all, 4.1 m at
        20 m/s, made braking behind a car cutting in as unclean as driving into it."""
        cfg, model = self.config, self.model
        v_max = v0 + cfg.acceleration_range[1] * model.dt * cfg.horizon
        step = np.diff(0.5 * (occupancy.s_in + occupancy.s_out), axis=1)  # [M, T − 1]
        seen = np.isfinite(step)
        along = np.where(seen, step, 0.0).sum(1) / np.maximum(seen.sum(1), 1) / model.dt
        closing = np.where(occupancy.crossing, 2.0 * v_max, np.maximum(v_max - along, 0.0))
        return cfg.base_margin + model.h * closing

    def _decided_rows(self, route: Route, x0: np.ndarray, s0: float, node_state: np.ndarray):
        """Rows [V, R, 2], bounds [V, R] on the decided side of every region of this step's
        decision (``_decide``), its margin beyond it, and the step's telemetry."""
        cfg = self.config
        occupancy, decision = self.last_occupancy, self.last_decision
        rows = decision_rows(
            occupancy,
            decision,
            route,
            x0[:2],
            s0,
            self._node_step,
            node_state[:, :2],
            cfg.max_rows,
            self.last_margins[:, None],
        )
        risk = float(decision.risk.max()) if len(decision.risk) else 0.0
        telemetry = PlanTelemetry(
            agents=len(np.unique(occupancy.agent)),
            modes=occupancy.num_regions,
            conflicting_modes=int(occupancy.crossing.sum()),
            rows=rows.active,
            overflow=rows.overflow,
            risk_bound=cfg.epsilon * (1.0 - SearchConfig.entered_share) + risk,
        )
        return rows.normals, rows.bounds, telemetry

    def _default_weights(self) -> np.ndarray:
        w = np.full(self.config.branches, UNUSED_WEIGHT)
        w[0] = 1.0
        return w / w.sum()

    def _collision(self, agents, route, x0, s0, lateral_cap, ego_half, nominals, node_state, pred):
        cfg, model = self.config, self.model
        a_count, k_count = agents.means.shape[:2]
        n = cfg.horizon
        rs, rd, _ = route.project(agents.means + x0[:2])  # [A, K, N]
        agent_radius = np.hypot(agents.half[:, 0], agents.half[:, 1])
        speed_o = np.linalg.norm(agents.velocity, axis=-1)
        v_max = float(x0[3]) + cfg.acceleration_range[1] * model.dt * n
        margin_bound = cfg.base_margin + model.h * (v_max + speed_o)
        in_lane_ahead = (rs > s0) & (
            np.abs(rd) <= cfg.lateral_limit + ego_half[1] + agents.half[:, None, None, 1]
        )  # [A, K, N] the rows' "stay behind it" case
        geometry = mode_geometry(
            agents.means,
            agents.cov,
            agent_radius,
            agents.half[:, 1],
            rs,
            rd,
            s0,
            float(x0[3]),
            float(np.hypot(*ego_half)),
            ego_half[0],
            ego_half[1],
            cfg.lateral_limit + lateral_cap,
            cfg.acceleration_range[1],
            model.dt,
            margin_bound,
            lane_ahead=in_lane_ahead if cfg.lane_conflicts else None,
        )
        probs = pred.probs[agents.index]
        tree = build_tree(
            probs,
            geometry,
            cfg.branches,
            cfg.epsilon,
            cfg.drop_fraction,
            cfg.charge_fraction,
        )
        normals, bounds, counts, detail = self._rows(
            agents, tree, node_state, nominals, ego_half, in_lane_ahead
        )
        overflow, active = counts
        crit = tuple(int(pred.track_ids[agents.index[j]]) if j >= 0 else -1 for j in tree.critical)
        telemetry = PlanTelemetry(
            agents=a_count,
            modes=a_count * k_count,
            irrelevant_modes=int((~geometry.relevant).sum()),
            conflicting_modes=int(geometry.conflict.sum()),
            rows=active,
            overflow=overflow,
            critical=crit,
            risk_bound=float(tree.bound(probs).max()),
        )
        return tree, normals, bounds, telemetry, detail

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
