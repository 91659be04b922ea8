"""The planner's settings: :class:`MpcConfig`, every field checked where it is built (type,
range and consistency with the others), and the single-trajectory ablation's overrides."""

from __future__ import annotations

from dataclasses import dataclass, field, fields

import numpy as np

from mp_planner.planning.contingency import MIN_RISK
from mp_planner.planning.solvers import SOLVERS
from mp_planner.planning.tree_records import TreeWeights
from mp_planner.types import NON_NEGATIVE, POSITIVE, check_integers, check_numbers, is_finite_number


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
        decide: decide the crossing first, then optimize inside the decision (the default):
            the speed search (:mod:`.speed_search`) over the route's s–t occupancy
            (:mod:`.occupancy`) ``search_steps`` ahead chooses, for every predicted mode,
            pass-before or yield within the per-agent risk budget and the commitment rule (no
            profile ends standing inside a conflict zone); the QP then tracks the decided
            speeds with rows on the decided side of each mode (:mod:`.homotopy`). One
            trajectory: the tree's ``branches`` and ``commit_steps`` act only with
            ``decide=false``, the contingency tree over the modes with rows from separating
            axes at the nominal (the planner before 2026-12-24, the table's ablation row).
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
    decide: bool = True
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
_NEEDS = {
    "search_steps": ("decide", True),
    **dict.fromkeys(
        ("branches", "commit_steps", "drop_fraction", "charge_fraction", "lane_conflicts"),
        ("decide", False),
    ),
}
"""Settings that act only with another one: a value other than the default needs it so."""


SINGLE = {"decide": False, "branches": 1, "commit_steps": 15}
"""The single-trajectory ablation's overrides of :class:`MpcConfig`: the tree planner with one
branch for every mode."""
