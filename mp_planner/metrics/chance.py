"""``chance_violation_rate``: how often realized traffic broke the planner's chance constraints.

Each row of a plan's :class:`~mp_planner.planning.chance.CollisionRows` asks that the planned
ego disc stay ``required`` metres (footprint cover plus margin, without the tightening) on
its side of an agent's disc: nᵀ(c_e − c_o) ≥ required. With the agent's *realized* position
and heading at that step in place of the predicted ones, a row is violated when that fails.
Rows are grouped by (agent, mode, step) — violated if any of its disc pairs is — and weighted
by the mode's probability π, so that the rate compares with the budget ε.
"""

from __future__ import annotations

import numpy as np

from mp_planner.planning.chance import DiscCover
from mp_planner.planning.mpc import Plan

TOLERANCE = 1e-3  # [m] a plan on the boundary of its constraint (solver accuracy) holds it


def chance_violations(
    plan: Plan,
    realized: list[dict[int, tuple[np.ndarray, float]]],
    ego_cover: DiscCover,
    agent_cover: DiscCover,
) -> tuple[float, float]:
    """(violated weight, total weight) of one plan's chance constraints.

    Args:
        plan: a plan with ``rows`` (world-frame states; rows in the frame centred on
            ``plan.states[0]``).
        realized: for steps 1..N after the plan, track id -> (xy [2], heading) of the agents
            present then; steps past the episode's end may be missing.
        ego_cover, agent_cover: the footprints the planner used.
    """
    rows = plan.rows
    if rows is None:
        return 0.0, 0.0
    violated_w, total_w = 0.0, 0.0
    for t in range(min(len(realized), rows.normals.shape[0])):
        groups: dict[tuple[int, int], tuple[float, bool]] = {}
        ego_state = plan.states[t + 1]
        ego_discs = ego_cover.centres(ego_state[:2], np.asarray(ego_state[2]))
        for r in np.flatnonzero(rows.track_id[t] >= 0):
            tid = int(rows.track_id[t, r])
            if tid not in realized[t]:
                continue
            xy, heading = realized[t][tid]
            agent_disc = agent_cover.centres(np.asarray(xy), np.asarray(heading))
            gap = rows.normals[t, r] @ (
                ego_discs[rows.ego_disc[t, r]] - agent_disc[rows.agent_disc[t, r]]
            )
            key = (tid, int(rows.mode[t, r]))
            weight, bad = groups.get(key, (float(rows.weight[t, r]), False))
            groups[key] = (weight, bad or gap < rows.required[t, r] - TOLERANCE)
        for weight, bad in groups.values():
            total_w += weight
            violated_w += weight * bad
    return violated_w, total_w
