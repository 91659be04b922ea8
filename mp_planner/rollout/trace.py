"""A step-by-step record of one episode, for finding out why it ended as it did.

``python -m mp_planner.rollout --trace FILE`` drives the first episode (first scenario and
policy, ``--seed``) once more and writes one :class:`TraceStep` per policy step: the ego's
state and action, what the planner made of the step (variant, slack, critical agents) and,
for every predicted agent, where it stands and its likeliest modes a short time ahead. Each
agent's realized future is in the later steps' records (same track id), so a prediction can
be set against what happened without rerunning anything.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from mp_planner.io import write_json_atomic
from mp_planner.types import Scene

LOOKAHEAD_S = (0.4, 1.0)
"""Seconds ahead at which each traced mode's mean is recorded."""


@dataclass(frozen=True)
class TracedMode:
    """One predicted mode: its probability and its mean [x, y] (m, world frame) at each of
    :data:`LOOKAHEAD_S` (None past the prediction's horizon)."""

    probability: float
    means: list[list[float] | None]


@dataclass(frozen=True)
class TracedAgent:
    """A predicted agent at this step: track id, position [x, y] (m), speed (m/s) and its
    likeliest modes, most likely first."""

    track_id: int
    xy: list[float]
    speed: float
    modes: list[TracedMode]


@dataclass(frozen=True)
class TraceStep:
    """One policy step of an episode.

    Attributes:
        step: 0-based policy step; time_s: the scene's time, seconds.
        ego: [x (m), y (m), heading (rad), speed (m/s)] before the action.
        action: the ContinuousAction applied, [acceleration, steering] in [-1, 1].
        variant: the plan's ``"plan"`` / ``"soft"`` / ``"emergency"`` (None: no planner).
        slack_m: the plan's summed collision and lane slack, metres (None: no planner).
        critical: track ids of the branches' critical agents (−1: none).
        agents: every predicted agent (empty: the policy predicts nothing).
    """

    step: int
    time_s: float
    ego: list[float]
    action: list[float]
    variant: str | None
    slack_m: float | None
    critical: list[int]
    agents: list[TracedAgent]


def trace_step(step: int, scene: Scene, action: np.ndarray, telemetry, top: int = 3) -> TraceStep:
    """The record of one step from the scene the policy saw, its action and its
    :class:`~policies.base.StepTelemetry`; ``top`` modes per agent."""
    ego = scene.ego_index
    plan, prediction = telemetry.plan, telemetry.prediction
    row_of = {int(t): i for i, t in enumerate(scene.track_ids)}
    agents = []
    if prediction is not None:
        ahead = [round(s / prediction.dt) - 1 for s in LOOKAHEAD_S]
        for a, tid in enumerate(prediction.track_ids.tolist()):
            row = row_of.get(int(tid))
            order = np.argsort(-prediction.probs[a])[:top]
            modes = [
                TracedMode(
                    float(prediction.probs[a, k]),
                    [
                        prediction.means[a, k, t].round(2).tolist()
                        if 0 <= t < prediction.horizon
                        else None
                        for t in ahead
                    ],
                )
                for k in order
            ]
            agents.append(
                TracedAgent(
                    int(tid),
                    scene.current_xy[row].round(2).tolist() if row is not None else [],
                    float(scene.speed[row, -1]) if row is not None else float("nan"),
                    modes,
                )
            )
    return TraceStep(
        step=step,
        time_s=float(scene.time),
        ego=[
            *scene.current_xy[ego].tolist(),
            float(scene.heading[ego, -1]),
            float(scene.speed[ego, -1]),
        ],
        action=np.asarray(action, dtype=float).tolist(),
        variant=None if plan is None else plan.variant,
        slack_m=None if plan is None else float(plan.slack_used),
        critical=[] if plan is None else [int(c) for c in plan.telemetry.critical],
        agents=agents,
    )


def write_trace(steps: list[TraceStep], path: str, about: dict) -> None:
    """Writes ``{"episode": about, "steps": [...]}`` to ``path`` atomically (NaN → null)."""
    write_json_atomic(path, {"episode": about, "steps": [asdict(s) for s in steps]})
