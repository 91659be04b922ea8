"""The data ego's route, rebuilt: dataset scenes record no route, so planning in one (the
planner-centric metric of :mod:`mp_planner.metrics.plan_divergence`) lays a route along the
road map's lanes where the ego went.

The route starts on the lane nearest the ego (within 90° of its heading) and follows lane
successors; at a fork it takes the successor nearest to the part of the ego's realized path
beyond the lanes chosen so far, and where the path does not reach the fork, the one keeping
the one nearer the scenario's destination, then the one keeping the lane id, then the
straightest. Speeds and the yield line are those of the simulator's
own route (:func:`envs.road_map.build_route`): each lane's speed limit capped by the
scenario's target speed, the yield line at the end of the lane into ``yield_node``.
"""

from __future__ import annotations

import numpy as np

from mp_planner.geometry import arc_length, distinct_vertex_mask, project_to_polyline, wrap_angle
from mp_planner.types import Lane, RoadMap, Route

ROUTE_LENGTH = 120.0
"""[m] the rebuilt route reaches at least this far beyond the ego, where the road goes on:
more than the planner reaches in its 6 s at the scenarios' speeds."""


def _end_heading(lane: Lane) -> float:
    d = lane.centerline[-1] - lane.centerline[-2]
    return float(np.arctan2(d[1], d[0]))


def _path_distance(lane: Lane, points: np.ndarray) -> float:
    """Mean distance [m] of ``points`` [P, 2] (P ≥ 1) from the lane's centerline, counting the
    distance beyond either end."""
    s, d, _ = project_to_polyline(lane.centerline, points)
    outside = np.maximum(np.maximum(-s, s - lane.length), 0.0)
    return float(np.mean(np.hypot(d, outside)))


def _hops(road_map: RoadMap, destination: str | None) -> dict[str, int]:
    """Lanes to drive from each node of the road map to ``destination`` (nodes that cannot
    reach it are absent; empty without a destination)."""
    if destination is None:
        return {}
    into: dict[str, set[str]] = {}
    for lane in road_map.lanes:
        into.setdefault(lane.key[1], set()).add(lane.key[0])
    hops, frontier = {destination: 0}, [destination]
    while frontier:
        node = frontier.pop(0)
        for prev in sorted(into.get(node, ())):
            if prev not in hops:
                hops[prev] = hops[node] + 1
                frontier.append(prev)
    return hops


def _successor(road_map: RoadMap, lane: Lane, beyond: np.ndarray, hops: dict[str, int]):
    nexts = road_map.next_lanes(lane.key)
    if len(nexts) <= 1:
        return nexts[0] if nexts else None
    if len(beyond):
        return min(nexts, key=lambda ln: _path_distance(ln, beyond))
    turn = _end_heading(lane)
    return min(
        nexts,
        key=lambda ln: (
            hops.get(ln.key[1], len(road_map.lanes)),
            ln.key[2] != lane.key[2],
            abs(float(wrap_angle(_end_heading(ln) - turn))),
        ),
    )


def route_along(
    road_map: RoadMap,
    xy: np.ndarray,
    heading: float,
    path: np.ndarray,
    target_speed: float,
    yield_node: str | None = None,
    destination: str | None = None,
    min_length: float = ROUTE_LENGTH,
) -> Route:
    """The route through the lanes the ego drove (module docstring).

    Args:
        xy: [2] the ego's position now, metres; heading: radians.
        path: [P, 2] where it went next (its valid future positions; may be empty).
        target_speed: m/s, caps each lane's speed limit.
        yield_node: the road-network node whose entry is the yield line (None: no line).
        destination: the node the route heads for at a fork the path does not reach (None:
            keep the lane id, then go straightest).
        min_length: metres of lanes to cover beyond the ego, where successors exist.
    """
    if not (np.isfinite(target_speed) and target_speed > 0):
        raise ValueError(f"target_speed must be a positive number of m/s, got {target_speed!r}")
    path = np.asarray(path, dtype=float).reshape(-1, 2)
    lane = road_map.closest_lane(np.asarray(xy, dtype=float), float(heading))
    lanes, points = [lane], np.asarray(lane.centerline, dtype=float)
    hops = _hops(road_map, destination)
    s0 = float(project_to_polyline(points, np.asarray(xy, dtype=float))[0])
    while (length := float(arc_length(points)[-1])) - s0 < min_length:
        beyond = path
        if len(path):  # the part of the path past the lanes chosen so far
            s, _, _ = project_to_polyline(points, path)
            beyond = path[s >= length - 1e-6]
        nxt = _successor(road_map, lane, beyond, hops)
        if nxt is None or nxt.key in {ln.key for ln in lanes}:
            break
        lane = nxt
        lanes.append(lane)
        points = np.concatenate([points, lane.centerline])
        points = points[distinct_vertex_mask(points)]
    return Route.along(lanes, target_speed, yield_node)
