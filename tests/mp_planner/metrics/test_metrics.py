from __future__ import annotations

import numpy as np
import pytest

from mp_planner.metrics import boxes_overlap, comfort, time_to_collision


def test_head_on_ttc_closed_form():
    # centres 50 m apart, closing at 10 + 15 m/s; the 5 m boxes touch at 5 m: (50 - 5) / 25
    ttc = time_to_collision(
        np.array([0.0, 0.0]),
        0.0,
        10.0,
        np.array([[50.0, 0.0]]),
        np.array([np.pi]),
        np.array([15.0]),
    )
    assert ttc == pytest.approx(45.0 / 25.0, abs=0.011)


def test_ttc_parallel_lanes_never_collide_and_overlap_is_zero():
    args = (np.array([0.0, 0.0]), 0.0, 20.0)
    assert time_to_collision(*args, np.array([[10.0, 4.0]]), np.zeros(1), np.array([5.0])) == np.inf
    assert time_to_collision(*args, np.array([[3.0, 0.5]]), np.zeros(1), np.array([5.0])) == 0.0
    assert time_to_collision(*args, np.zeros((0, 2)), np.zeros(0), np.zeros(0)) == np.inf


def test_boxes_overlap_rotated():
    # a box rotated 90 degrees 3.4 m to the side: its half-length 2.5 + 1 > 3.4 overlaps
    assert boxes_overlap(np.zeros(2), 0.0, 5.0, 2.0, np.array([0.0, 3.4]), np.pi / 2, 5.0, 2.0)
    assert not boxes_overlap(np.zeros(2), 0.0, 5.0, 2.0, np.array([0.0, 3.6]), np.pi / 2, 5.0, 2.0)


def test_straight_constant_speed_has_zero_jerk():
    report = comfort(np.full(20, 15.0), np.full(20, 0.3), dt=0.2)
    assert report.jerk_rms == 0.0 and report.violation_frac == 0.0


def test_hard_braking_violates_comfort():
    speed = np.concatenate([np.full(5, 20.0), 20.0 - 5.0 * 0.2 * np.arange(1, 11)])
    report = comfort(speed, np.zeros(len(speed)), dt=0.2)
    assert report.violation_frac > 0.5  # -5 m/s² is beyond nuPlan's -4.05 m/s²
    with pytest.raises(ValueError, match="3 matching"):
        comfort(np.zeros(2), np.zeros(2), dt=0.2)
