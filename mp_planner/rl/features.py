"""The learned planner's input: a :class:`envs.DrivingEnv` observation as one normalized vector.

What the environment already gives, in the ego's frame (x forward, y left) and scaled so that
every entry is of order one:

- the ego: speed / :data:`SPEED_SCALE`, the route's reference speed / :data:`SPEED_SCALE`;
- the route ahead: every :data:`ROUTE_STRIDE`-th of the observation's route points, (x, y) /
  :data:`DISTANCE_SCALE` — the path and its curvature;
- the yield line: distance along the route / :data:`DISTANCE_SCALE`, clipped to
  [−1, :data:`YIELD_CLIP`], and 1 where the route has one (0: none, distance 0);
- the :data:`NEAREST` nearest other agents (nearest first): present (1 / 0), (x, y) /
  :data:`DISTANCE_SCALE`, velocity (vx, vy) / :data:`SPEED_SCALE`, heading relative to the
  ego (cos, sin), length / 5 m; absent slots are zero.

Shapes: :func:`observation_vector` maps one observation to [:data:`FEATURES`] float32.
"""

from __future__ import annotations

import numpy as np

from mp_planner.geometry import to_agent_frame
from mp_planner.types import NO_YIELD_LINE, POSITION, Feature

SPEED_SCALE = 20.0
"""[m/s] speeds are divided by this."""
DISTANCE_SCALE = 50.0
"""[m] positions and distances are divided by this."""
NEAREST = 8
"""Other agents the vector holds, nearest first."""
ROUTE_STRIDE = 2
"""Every ROUTE_STRIDE-th route point is kept (10 m apart at the env's 5-m spacing)."""
ROUTE_POINTS = 10
"""Route points kept (100 m ahead at the env's spacing)."""
YIELD_CLIP = 2.0
"""The yield distance's upper clip, in units of :data:`DISTANCE_SCALE` (100 m)."""
AGENT_COLUMNS = 8
"""present, x, y, vx, vy, cos Δψ, sin Δψ, length."""
FEATURES = 2 + 2 * ROUTE_POINTS + 2 + NEAREST * AGENT_COLUMNS
"""Length of the vector."""


def observation_vector(observation: dict[str, np.ndarray]) -> np.ndarray:
    """[:data:`FEATURES`] float32 of one DrivingEnv observation (module docstring)."""
    ego = observation["ego"].astype(np.float64)
    origin, heading = ego[POSITION], float(ego[Feature.HEADING])
    route = observation["route"].astype(np.float64)
    points = route[::ROUTE_STRIDE][:ROUTE_POINTS, :2]
    if len(points) < ROUTE_POINTS:  # a short observation route: repeat its last point
        points = np.concatenate([points, np.repeat(points[-1:], ROUTE_POINTS - len(points), 0)])
    yield_distance = float(observation["yield_distance"][0])
    has_line = yield_distance < NO_YIELD_LINE
    head = [
        ego[Feature.SPEED] / SPEED_SCALE,
        route[0, 2] / SPEED_SCALE,
        *(to_agent_frame(points, origin, np.asarray(heading)) / DISTANCE_SCALE).ravel(),
        float(np.clip(yield_distance / DISTANCE_SCALE, -1.0, YIELD_CLIP)) if has_line else 0.0,
        float(has_line),
    ]
    agents = np.zeros((NEAREST, AGENT_COLUMNS))
    valid = observation["agents_valid"][1:, -1].astype(bool)
    now = observation["agents"][1:, -1][valid].astype(np.float64)
    if len(now):
        rel = to_agent_frame(now[:, POSITION], origin, np.asarray(heading))
        order = np.argsort(np.hypot(rel[:, 0], rel[:, 1]), kind="stable")[:NEAREST]
        dpsi = now[order, Feature.HEADING] - heading
        speed = now[order, Feature.SPEED]
        n = len(order)
        agents[:n, 0] = 1.0
        agents[:n, 1:3] = rel[order] / DISTANCE_SCALE
        agents[:n, 3] = speed * np.cos(dpsi) / SPEED_SCALE
        agents[:n, 4] = speed * np.sin(dpsi) / SPEED_SCALE
        agents[:n, 5] = np.cos(dpsi)
        agents[:n, 6] = np.sin(dpsi)
        agents[:n, 7] = now[order, Feature.LENGTH] / 5.0
    return np.concatenate([np.asarray(head), agents.ravel()]).astype(np.float32)
