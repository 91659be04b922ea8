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


# --- properties (hypothesis): zero speed, coincident agents, any orientation ---
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from mp_planner.metrics.summary import mean_interval, wilson_interval  # noqa: E402

coord = st.floats(-1e3, 1e3, allow_nan=False)
heading = st.floats(-7.0, 7.0)
speed = st.floats(0.0, 40.0)


@given(x=coord, y=coord, h=heading, v=speed, h2=heading, v2=speed)
def test_coincident_agents_have_zero_ttc_whatever_they_do(x, y, h, v, h2, v2):
    xy = np.array([x, y])
    assert time_to_collision(xy, h, v, xy[None], np.array([h2]), np.array([v2])) == 0.0


@given(x=coord, y=coord, h=heading, h2=heading, dx=st.floats(12.0, 500.0), angle=heading)
def test_two_standing_cars_apart_never_collide(x, y, h, h2, dx, angle):
    other = np.array([x, y]) + dx * np.array([np.cos(angle), np.sin(angle)])
    assert time_to_collision(
        np.array([x, y]), h, 0.0, other[None], np.array([h2]), np.zeros(1)
    ) == float("inf")


@given(x=coord, y=coord, h=heading, x2=coord, y2=coord, h2=heading)
def test_box_overlap_is_symmetric(x, y, h, x2, y2, h2):
    a = boxes_overlap(np.array([x, y]), h, 5.0, 2.0, np.array([x2, y2]), h2, 4.0, 1.8)
    b = boxes_overlap(np.array([x2, y2]), h2, 4.0, 1.8, np.array([x, y]), h, 5.0, 2.0)
    assert bool(a) == bool(b)


@given(
    x=st.floats(-100.0, 100.0),
    y=st.floats(-100.0, 100.0),
    h=heading,
    v=st.floats(0.5, 30.0),
    gap=st.floats(6.0, 100.0),
)
def test_following_a_standing_car_collides_when_the_gap_closes(x, y, h, v, gap):
    direction = np.array([np.cos(h), np.sin(h)])
    ahead = np.array([x, y]) + gap * direction
    ttc = time_to_collision(np.array([x, y]), h, v, ahead[None], np.array([h]), np.zeros(1))
    expected = (gap - 5.0) / v  # the boxes touch when the centres are one length apart
    assert (
        ttc == float("inf") if expected > 10.0 + 1e-6 else ttc == pytest.approx(expected, abs=0.02)
    )


@given(n=st.integers(1, 10_000), share=st.floats(0.0, 1.0))
def test_wilson_interval_holds_the_rate_and_stays_in_0_1(n, share):
    k = round(share * n)
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n + 1e-12 and k / n - 1e-12 <= hi <= 1.0


@given(st.lists(st.floats(-1e6, 1e6), min_size=1, max_size=50))
def test_mean_interval_contains_the_mean(values):
    mean, lo, hi = mean_interval(np.array(values))
    assert lo <= mean + 1e-9 and mean <= hi + 1e-9
    assert mean == pytest.approx(np.mean(values), rel=1e-9, abs=1e-6)
