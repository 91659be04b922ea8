from __future__ import annotations

import numpy as np

from mp_planner.metrics.failures import classify, collision_partner, lane_ahead_blocked
from mp_planner.types import RoadMap, Route, Scene


def _scene(others: list[tuple[float, float, float, float]]) -> Scene:
    """The ego at the origin heading +x on a straight route; others as (x, y, ψ, v)."""
    a = 1 + len(others)
    xy = np.zeros((a, 1, 2))
    heading, speed = np.zeros((a, 1)), np.zeros((a, 1))
    for i, (x, y, psi, v) in enumerate(others, start=1):
        xy[i, 0], heading[i, 0], speed[i, 0] = (x, y), psi, v
    route = Route((), np.array([[-50.0, 0.0], [200.0, 0.0]]), np.array([10.0, 10.0]))
    return Scene(
        "test",
        0,
        0.2,
        np.arange(a),
        xy,
        heading,
        speed,
        np.full(a, 5.0),
        np.full(a, 2.0),
        np.ones((a, 1), bool),
        route,
        RoadMap("test", ()),
    )


def test_the_lane_ahead_is_blocked_only_by_a_standing_car_in_it():
    assert lane_ahead_blocked(_scene([(12.0, 0.0, 0.0, 0.0)]))
    assert not lane_ahead_blocked(_scene([(12.0, 0.0, 0.0, 8.0)]))  # moving
    assert not lane_ahead_blocked(_scene([(12.0, 4.0, 0.0, 0.0)]))  # next lane
    assert not lane_ahead_blocked(_scene([(-12.0, 0.0, 0.0, 0.0)]))  # behind


def test_collision_partner_and_side():
    scene = _scene([(30.0, 0.0, 0.0, 5.0), (0.0, -2.1, 0.0, 5.0)])
    assert collision_partner(scene) == (2, "left")  # −y is the driver's left on screen
    assert collision_partner(_scene([(-5.1, 0.0, 0.0, 5.0)])) == (1, "rear")


def test_classes():
    scene = _scene([(5.1, 0.0, 0.0, 0.0)])
    moving = classify("collision", scene, np.array([5.0, 4.0]), np.array([False, False]))
    assert moving.failure == "collision-ego-moving" and moving.collided_with == 1
    assert moving.collision_side == "front"
    standing = classify("collision", scene, np.array([0.1]), np.array([False]))
    assert standing.failure == "collision-ego-standing"
    speeds, blocked = np.array([5.0, 0.1, 0.0]), np.array([False, True, True])
    assert classify("timeout", scene, speeds, blocked).failure == "timeout-blocked"
    blocked[2] = False
    assert classify("timeout", scene, speeds, blocked).failure == "timeout-gap-not-taken"
    assert classify("timeout", scene, np.array([3.0]), np.array([False])).failure == "timeout-slow"
    assert classify("success", scene, speeds, blocked).failure == ""
    assert classify("off_road", scene, speeds, blocked).failure == "off-road"
