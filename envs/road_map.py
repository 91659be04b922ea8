"""Static lane geometry and the ego's route, read from highway-env's road network."""

from __future__ import annotations

import itertools
import json

import numpy as np
from highway_env.road.lane import StraightLane
from highway_env.road.road import RoadNetwork

from mp_planner.types import Dynamics, Lane, LaneKey, RoadMap, Route

CURVED_SPACING = 1.0  # [m] polyline spacing on curved lanes
STRAIGHT_SPACING = 25.0  # [m] on straight lanes (exact at any spacing; keeps highway small)


def _sample_lane(lane, key: LaneKey) -> Lane:
    spacing = STRAIGHT_SPACING if isinstance(lane, StraightLane) else CURVED_SPACING
    n = max(int(np.ceil(lane.length / spacing)), 1)
    s = np.linspace(0.0, lane.length, n + 1)
    half = np.array([lane.width_at(si) / 2 for si in s])
    center = np.array([lane.position(si, 0.0) for si in s])
    left = np.array([lane.position(si, -h) for si, h in zip(s, half, strict=True)])
    right = np.array([lane.position(si, h) for si, h in zip(s, half, strict=True)])
    return Lane(
        key=key,
        centerline=center,
        left_boundary=left,
        right_boundary=right,
        line_types=(int(lane.line_types[0]), int(lane.line_types[1])),
        width=float(lane.width_at(0.0)),
        speed_limit=float(lane.speed_limit),
        forbidden=bool(lane.forbidden),
        priority=int(lane.priority),
    )


def extract_road_map(
    network: RoadNetwork, scenario: str, allow_lane_changes: bool, dynamics: Dynamics | None = None
) -> RoadMap:
    """Samples every lane of ``network`` into a :class:`RoadMap` (with the env's ``dynamics``)."""
    lanes = []
    for start, ends in network.graph.items():
        for end, lane_list in ends.items():
            for lane_id, lane in enumerate(lane_list):
                lanes.append(_sample_lane(lane, (start, end, lane_id)))
    return RoadMap(
        scenario=scenario,
        lanes=tuple(lanes),
        allow_lane_changes=allow_lane_changes,
        dynamics=dynamics,
    )


_CACHE: dict[tuple[str, str], RoadMap] = {}


def road_map_for(
    network: RoadNetwork,
    scenario: str,
    config: dict,
    allow_lane_changes: bool,
    dynamics: Dynamics | None = None,
) -> RoadMap:
    """The scenario's road map, extracted once per (scenario, config) and cached.

    Every scenario builds the same road at every reset for a given config (the road depends
    on the config only, not on the seed), so the cache is keyed by the config.
    """
    key = (scenario, json.dumps(config, sort_keys=True, default=str), dynamics)
    road_map = _CACHE.get(key)
    if road_map is None:
        road_map = extract_road_map(network, scenario, allow_lane_changes, dynamics)
        _CACHE[key] = road_map
    return road_map


def build_route(
    network: RoadNetwork,
    road_map: RoadMap,
    lane_index: LaneKey,
    destination: str,
    target_speed: float,
    yield_node: str | None = None,
) -> Route:
    """The route from the ego's lane ``lane_index`` to node ``destination``.

    Lanes follow the road network's shortest path; on each segment the lane id of the
    previous one is kept where it exists (else the nearest existing id). The yield line is
    the end of the route lane that leads into ``yield_node``.

    Raises:
        ValueError: no path from the ego's lane to ``destination``.
    """
    start = tuple(lane_index)
    keys: list[LaneKey] = [start]
    if start[1] != destination:
        path = network.shortest_path(start[1], destination)
        if not path:
            raise ValueError(f"no route from lane {start} to node {destination!r}")
        for a, b in itertools.pairwise(path):
            n_lanes = len(network.graph[a][b])
            keys.append((a, b, min(keys[-1][2], n_lanes - 1)))
    return Route.along([road_map.lane(key) for key in keys], target_speed, yield_node)
