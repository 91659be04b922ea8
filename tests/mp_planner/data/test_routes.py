"""The data ego's rebuilt route on a fork: the lanes it drove, else its destination, else the
lane id and the straightest; the simulator's speeds and yield line."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.data.routes import route_along
from mp_planner.types import Lane, RoadMap


def _straight(key, start, end, speed_limit: float = 20.0) -> Lane:
    a, b = np.asarray(start, float), np.asarray(end, float)
    normal = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    centre = np.stack([a, b])
    return Lane(key, centre, centre - 2 * normal, centre + 2 * normal, (0, 0), 4.0, speed_limit)


# a 50 m approach a -> b, then straight on to c or turning left to d (both 50 m)
FORK = RoadMap(
    "fork",
    (
        _straight(("a", "b", 0), (0.0, 0.0), (50.0, 0.0), speed_limit=8.0),
        _straight(("b", "c", 0), (50.0, 0.0), (100.0, 0.0)),
        _straight(("b", "d", 0), (50.0, 0.0), (50.0 + 30.0, 40.0)),
    ),
)
TURN_PATH = np.array([[45.0, 0.0], [50.0, 0.0], [56.0, 8.0], [62.0, 16.0]])


def test_the_route_follows_the_lanes_the_ego_drove():
    route = route_along(FORK, np.array([40.0, 0.0]), 0.0, TURN_PATH, 10.0, destination="c")
    assert route.lane_keys == (("a", "b", 0), ("b", "d", 0))  # the path outranks the destination
    s, d, _ = route.project(TURN_PATH)
    assert np.abs(d).max() < 1e-9 and np.all(np.diff(s) > 0)


def test_where_the_path_ends_before_the_fork_the_destination_then_the_straightest_decides():
    short = np.array([[41.0, 0.0], [42.0, 0.0]])
    to_d = route_along(FORK, np.array([40.0, 0.0]), 0.0, short, 10.0, destination="d")
    assert to_d.lane_keys[-1] == ("b", "d", 0)
    straight = route_along(FORK, np.array([40.0, 0.0]), 0.0, short, 10.0)
    assert straight.lane_keys[-1] == ("b", "c", 0)
    standing = route_along(FORK, np.array([40.0, 0.0]), 0.0, np.zeros((0, 2)), 10.0)
    assert standing.lane_keys == straight.lane_keys


def test_speeds_are_the_lane_limits_capped_and_the_yield_line_ends_the_lane_into_its_node():
    route = route_along(FORK, np.array([10.0, 0.0]), 0.0, TURN_PATH, 10.0, yield_node="b")
    assert route.yield_arc_length == pytest.approx(50.0)
    assert route.speed_at(np.array([20.0]))[0] == pytest.approx(8.0)  # the lane's own limit
    assert route.speed_at(np.array([route.length]))[0] == pytest.approx(10.0)  # target speed
    assert route_along(FORK, np.array([10.0, 0.0]), 0.0, TURN_PATH, 10.0).yield_arc_length is None


def test_the_route_reaches_min_length_beyond_the_ego_not_beyond_its_lanes_start():
    near_start = route_along(
        FORK, np.array([1.0, 0.0]), 0.0, np.zeros((0, 2)), 10.0, min_length=40.0
    )
    assert near_start.lane_keys == (("a", "b", 0),)
    near_end = route_along(
        FORK, np.array([45.0, 0.0]), 0.0, np.zeros((0, 2)), 10.0, min_length=40.0
    )
    assert len(near_end.lane_keys) == 2


def test_a_target_speed_that_is_not_positive_is_refused():
    with pytest.raises(ValueError, match="target_speed must be a positive number"):
        route_along(FORK, np.array([1.0, 0.0]), 0.0, TURN_PATH, 0.0)
