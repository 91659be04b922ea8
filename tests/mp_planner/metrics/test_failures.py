from __future__ import annotations

import numpy as np

from mp_planner.metrics.failures import (
    classify,
    collision_partner,
    lane_ahead_blocked,
    past_yield_line,
)
from mp_planner.types import RoadMap, Route, Scene


def _scene(others: list[tuple[float, float, float, float]], yield_at: float | None = None) -> Scene:
    """The ego at the origin heading +x on a straight route (its yield line ``yield_at``
    metres of arc length from the route's start at x = −50); others as (x, y, ψ, v)."""
    a = 1 + len(others)
    xy = np.zeros((a, 1, 2))
    heading, speed = np.zeros((a, 1)), np.zeros((a, 1))
    for i, (x, y, psi, v) in enumerate(others, start=1):
        xy[i, 0], heading[i, 0], speed[i, 0] = (x, y), psi, v
    route = Route((), np.array([[-50.0, 0.0], [200.0, 0.0]]), np.array([10.0, 10.0]), yield_at)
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


def test_past_the_yield_line_means_the_ego_front_is_two_metres_over_it():
    # the ego's centre is at arc length 50 and it is 5 m long: its front at 52.5
    assert past_yield_line(_scene([], yield_at=50.4))
    assert not past_yield_line(_scene([], yield_at=50.6))  # a nose 1.9 m over: at the line
    assert not past_yield_line(_scene([]))  # no yield line on the route


def test_a_wait_past_the_yield_line_is_a_junction_deadlock_whatever_the_lane_ahead():
    scene = _scene([(12.0, 0.0, 0.0, 0.0)])
    speeds, blocked = np.array([5.0, 0.1, 0.0]), np.array([True, True, True])
    inside = np.array([True, False, False])  # past the line only while still moving
    assert classify("timeout", scene, speeds, blocked, inside).failure == "timeout-blocked"
    inside[2] = True
    assert classify("timeout", scene, speeds, blocked, inside).failure == "timeout-in-junction"
    assert classify("collision", scene, speeds, blocked, inside).failure.startswith("collision")
