"""Rebuilds a :class:`~mp_planner.types.Scene` from a DrivingEnv observation.

Policies see observations only (that is what a TorchRL collector carries), while predictors
and planners work on Scenes; this is the bridge. The Scene holds the observed agents (the
N_max - 1 nearest to the ego) and a route that starts at the ego's projection onto its route.
"""

from __future__ import annotations

import numpy as np

from mp_planner.geometry import distinct_vertex_mask
from mp_planner.types import NO_YIELD_LINE, POSITION, Feature, RoadMap, Route, Scene

Observation = dict[str, np.ndarray]


def route_from_observation(obs: Observation) -> Route:
    """The route ahead of the ego; where it has ended, a 10 m stub from the ego along its
    heading (the observation repeats the route's end point past its end)."""
    points = obs["route"][:, :2].astype(float)
    speeds = obs["route"][:, 2].astype(float)
    keep = distinct_vertex_mask(points)
    points, speeds = points[keep], speeds[keep]
    if len(points) < 2:
        ego = obs["ego"].astype(float)
        heading = np.array([np.cos(ego[2]), np.sin(ego[2])])
        points = np.stack([ego[:2], ego[:2] + 10.0 * heading])
        speeds = np.array([speeds[0], speeds[0]])
    yield_distance = float(obs["yield_distance"][0])
    return Route(
        lane_keys=(),
        points=points,
        reference_speed=speeds,
        yield_arc_length=None if yield_distance >= NO_YIELD_LINE else yield_distance,
    )


def scene_from_observation(
    obs: Observation, road_map: RoadMap, dt: float | None = None, step: int = 0
) -> Scene:
    """A Scene of the observed agents (slot 0, the ego, first); ``dt`` defaults to the road
    map's :class:`~mp_planner.types.Dynamics`.

    Raises:
        ValueError: a non-finite value (naming the step and agent), or a broken invariant.
    """
    if dt is None:
        if road_map.dynamics is None:
            raise ValueError(f"the {road_map.scenario!r} road map has no dynamics: pass dt")
        dt = road_map.dynamics.dt
    used = obs["track_ids"] >= 0
    agents = obs["agents"][used].astype(float)
    valid = obs["agents_valid"][used].astype(bool)
    scene = Scene(
        scenario=road_map.scenario,
        step=step,
        dt=dt,
        track_ids=obs["track_ids"][used].astype(np.int64),
        xy=agents[..., POSITION],
        heading=agents[..., Feature.HEADING],
        speed=agents[..., Feature.SPEED],
        length=agents[:, -1, Feature.LENGTH],
        width=agents[:, -1, Feature.WIDTH],
        valid=valid,
        route=route_from_observation(obs),
        road_map=road_map,
        ego_index=0,
    )
    return scene.validate()
