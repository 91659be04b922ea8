"""What the planner returns each step: the :class:`Plan`, the collision rows it satisfies
(:class:`PlanRows`, read by the chance metric) and the step's counts (:class:`PlanTelemetry`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mp_planner.planning.vehicle_model import BicycleModel
from mp_planner.types import ArrayRecord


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
        occupancy_ms, search_ms: wall time of the deciding planner's occupancy (with the
            regions' margins) and speed search (0 for the tree), milliseconds.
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
    occupancy_ms: float = 0.0
    search_ms: float = 0.0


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
