"""The QP's collision rows from the speed search's decision: its homotopy, not a linearization.

For every region of the s–t occupancy (:mod:`.occupancy`) that the decision (:mod:`.speed_search`)
yields to, each node of the QP at a step where the region occupies the route gets the row
"the ego's centre stays behind s_in − margin"; for every region it passes, "the centre is past
s_out + margin". Each row is the half-plane bounded by the route's normal line at that arc
length, τᵀ(p − q) ≤ 0 (behind) or ≥ 0 (past), q the route point and τ its tangent: exact on a
straight route, and on a curve the line through q across the lane. A region the decision enters
(its risk accepted within the budget) gets no row. Rows are ``nᵀ p ≥ bound`` in the frame
centred on the ego's present position, as :class:`~.tree_qp.TreeData` takes them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.geometry import interpolate_polyline
from mp_planner.planning.occupancy import Occupancy
from mp_planner.planning.speed_search import SpeedDecision
from mp_planner.types import Route


@dataclass(frozen=True)
class DecisionRows:
    """Rows per node: normals [V, R, 2], bounds [V, R] (−inf: inactive), the active count and
    how many rows beyond R a node were dropped (the least binding at the nominal)."""

    normals: np.ndarray
    bounds: np.ndarray
    active: int
    overflow: int


def decision_rows(
    occupancy: Occupancy,
    decision: SpeedDecision,
    route: Route,
    origin: np.ndarray,
    s0: float,
    node_step: np.ndarray,
    node_xy: np.ndarray,
    max_rows: int,
    margin: float | np.ndarray,
) -> DecisionRows:
    """The rows of the decided side of every region at every node.

    Args:
        occupancy, decision: the search's input and output (regions M, steps T ≥ the nodes').
        route: the ego's route; origin: [2] the ego's present position (the rows' frame),
            world metres; s0: its present arc length, m.
        node_step: [V] planning step of each node, 1..N (step t is occupancy column t − 1).
        node_xy: [V, 2] the nodes' nominal positions in the rows' frame, m (which rows of a
            node are kept when more than ``max_rows`` would be: the most binding there).
        max_rows: R, rows a node.
        margin: metres beyond each region's end (the substep margin and the base margin):
            one, or [M, 1] per region.
    """
    v_count = len(node_step)
    normals = np.zeros((v_count, max_rows, 2))
    bounds = np.full((v_count, max_rows), -np.inf)
    sided = decision.yielded | decision.passed
    columns = node_step - 1
    lo = occupancy.s_in[:, columns] - margin  # [M, V]
    hi = occupancy.s_out[:, columns] + margin
    region, node = np.nonzero(sided[:, None] & np.isfinite(lo) & np.isfinite(hi))
    if len(region) == 0:
        return DecisionRows(normals, bounds, 0, 0)
    behind = decision.yielded[region]
    target = np.where(behind, lo[region, node], hi[region, node])
    q, heading = interpolate_polyline(route.points, s0 + target, route.arc_length)
    tangent = np.column_stack([np.cos(heading), np.sin(heading)])
    normal = np.where(behind[:, None], -tangent, tangent)
    bound = np.einsum("pi,pi->p", normal, q - origin)
    slack = np.einsum("pi,pi->p", normal, node_xy[node]) - bound
    order = np.lexsort((slack, node))  # each node's rows, most binding first
    sorted_node = node[order]
    rank = np.arange(len(order)) - np.searchsorted(sorted_node, sorted_node, side="left")
    keep, slot = order[rank < max_rows], rank[rank < max_rows]
    normals[node[keep], slot] = normal[keep]
    bounds[node[keep], slot] = bound[keep]
    return DecisionRows(normals, bounds, len(keep), len(order) - len(keep))
