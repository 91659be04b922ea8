"""``chance_violation_rate``: how often realized traffic broke the planner's chance constraints.

Each row of a plan's :class:`~mp_planner.planning.plan.PlanRows` asks that the planned ego box
stay on its side of a separating line with an agent's box, ``margin`` metres clear, without
the tightening: nᵀ(p_e − c_o) ≥ h_e(n) + h_o(n) + margin. With the agent's *realized* position
and heading at that step in place of the predicted ones (and the ego's planned pose on the
row's branch), a row is violated when that fails. Rows are grouped by (agent, mode, step) and
weighted by the mode's probability π, so that the rate compares with the budget ε.
"""

from __future__ import annotations

import numpy as np

from mp_planner.planning.footprint import support
from mp_planner.planning.mpc import Plan

TOLERANCE = 1e-3  # [m] a plan on the boundary of its constraint (solver accuracy) holds it


def chance_violations(
    plan: Plan, realized: list[dict[int, tuple[np.ndarray, float]]]
) -> tuple[float, float]:
    """(violated weight, total weight) of one plan's chance constraints.

    Args:
        plan: a plan with ``rows`` and ``branch_states`` (world frame).
        realized: for steps 1..N after the plan, track id -> (xy [2], heading) of the agents
            present then; steps past the episode's end may be missing.
    """
    rows = plan.rows
    if rows is None or plan.branch_states is None:
        return 0.0, 0.0
    groups: dict[tuple[int, int, int], tuple[float, bool]] = {}
    for i in range(len(rows.step)):
        t = int(rows.step[i])
        tid = int(rows.track_id[i])
        if t > len(realized) or tid not in realized[t - 1]:
            continue
        xy, heading = realized[t - 1][tid]
        ego = plan.branch_states[int(rows.branch[i]), t]
        n = rows.normal[i]
        reach = support(n, ego[2], *rows.ego_half) + support(n, heading, *rows.agent_half[i])
        gap = float(n @ (ego[:2] - np.asarray(xy))) - reach - rows.margin[i]
        key = (tid, int(rows.mode[i]), t)
        weight, bad = groups.get(key, (float(rows.weight[i]), False))
        groups[key] = (weight, bad or gap < -TOLERANCE)
    total = sum(w for w, _ in groups.values())
    violated = sum(w for w, bad in groups.values() if bad)
    return violated, total
