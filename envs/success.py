"""Per-scenario success rules.

- intersection: highway-env's own ``has_arrived`` (on an exit lane, >= 25 m along it), on the
  exit of the ego's route (highway-env's rule alone also counts the wrong exit).
- roundabout: the ego has reached its exit lane (``nx -> nxs``, or the road after it).
- merge: the ego has passed the end of the merge lane (``b -> c``, lane 2), x > 310 m.
- highway: the ego survived the whole duration at a mean speed of at least 15 m/s, so that
  standing still is no success. This one is only decided at the time limit.

An episode with a collision or that left the road is never a success.
"""

from __future__ import annotations

import numpy as np

HIGHWAY_MIN_MEAN_SPEED = 15.0  # [m/s]
ROUNDABOUT_EXIT_EDGES = (("nx", "nxs"), ("nxs", "nxr"))
MERGE_LANE = ("b", "c", 2)


def goal_reached(rule: str, sim, ego, destination: str) -> bool:
    """Whether the ego has reached its goal now (rules decided before the time limit).

    Args:
        rule: the scenario's success rule.
        sim: the highway-env environment.
        ego: the ego vehicle.
        destination: the road-network node the ego's route leads to.
    """
    if rule == "intersection":
        return bool(sim.has_arrived(ego)) and ego.lane_index[1] == destination
    if rule == "roundabout":
        return tuple(ego.lane_index[:2]) in ROUNDABOUT_EXIT_EDGES
    if rule == "merge":
        merge_end_x = sim.road.network.get_lane(MERGE_LANE).end[0]
        return bool(ego.position[0] > merge_end_x)
    if rule == "highway":
        return False
    raise ValueError(f"unknown success rule {rule!r}")


def success_at_time_limit(rule: str, ego_speeds: list[float]) -> bool:
    """Whether reaching the time limit without a collision counts as a success."""
    if rule == "highway":
        return bool(ego_speeds) and float(np.mean(ego_speeds)) >= HIGHWAY_MIN_MEAN_SPEED
    return False
