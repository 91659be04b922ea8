"""The compiled speed lattice: numpy's interpolation to the bit, shared ramp prefixes, and the
dynamic programme on closed forms."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.planning.speed_lattice import (
    _interp_at,
    _knot_index,
    _member_ramps,
    _shared_prefix,
    profiles,
    speed_knots,
)
from mp_planner.planning.speed_search import SearchConfig

DT, T = 0.2, 30
CFG = SearchConfig()
NO_LIMIT = speed_knots(np.inf)

finite = st.floats(-50.0, 50.0, allow_nan=False, allow_infinity=False)


@given(
    st.lists(finite, min_size=1, max_size=12),
    st.lists(finite, min_size=12, max_size=12),
    st.lists(finite, min_size=1, max_size=20),
)
def test_interpolation_is_numpys_to_the_bit(knots, values, points):
    """Any sorted knots (repeated ones too) and any point, on a knot or beyond the ends."""
    xs = np.sort(np.asarray(knots))
    ys = np.asarray(values[: xs.size])
    xs_, ys_, slopes, per_metre, low, flat = speed_knots((xs, ys))
    assert low == ys.min() and flat == bool(np.all(ys == ys[0]))
    for x in [*points, *xs, xs[0] - 1.0, xs[-1] + 1.0]:
        got = _interp_at(x, _knot_index(x, xs_, per_metre), xs_, ys_, slopes)
        want = np.interp(x, xs, ys)
        assert got == want or (np.isnan(got) and np.isnan(want)), (x, got, want)
        # what the stages skip the search for: never below the least speed by 1e-9, and
        # equal speeds give that speed exactly
        assert want >= low - 1e-9 and (not flat or want == ys[0])


def test_a_constant_is_one_knot():
    xs, ys, slopes, per_metre, low, flat = speed_knots(12.5)
    assert low == 12.5 and flat
    for x in (-3.0, 0.0, 40.0):
        assert _interp_at(x, _knot_index(x, xs, per_metre), xs, ys, slopes) == 12.5


@pytest.mark.parametrize(
    "bad",
    [
        (np.array([1.0, 0.0]), np.array([1.0, 1.0])),
        (np.zeros(2), np.zeros(3)),
        np.zeros(3),  # one row: neither a constant nor (s, v)
    ],
)
def test_unsorted_or_unequal_knots_are_refused(bad):
    with pytest.raises(ValueError, match="knots"):
        speed_knots(bad)


def test_knots_as_a_pair_or_as_a_two_row_array_are_the_same():
    xs, ys = np.array([0.0, 10.0, 30.0]), np.array([5.0, 8.0, 8.0])
    pair, rows = speed_knots((xs, ys)), speed_knots(np.stack([xs, ys]))
    for a, b in zip(pair, rows, strict=True):
        np.testing.assert_array_equal(a, b)


def test_shared_prefixes_point_to_the_first_target_with_the_same_ramp_so_far():
    ramps = _member_ramps(CFG.accelerations, CFG.max_jerk * DT + 1e-9, 3)
    share = _shared_prefix(ramps)
    for f in range(ramps.shape[0]):
        for j in range(ramps.shape[1]):
            for q in range(ramps.shape[2]):
                prefix = ramps[f, j, : q + 1]
                same = [p for p in range(j) if np.array_equal(ramps[f, p, : q + 1], prefix)]
                assert share[f, j, q] == (same[0] if same else -1)
    # from standing (a = 0) the two hardest brakings begin alike: -1 then -2.5
    rest = CFG.accelerations.index(0.0)
    assert share[rest, 1, 0] == 0 and share[rest, 1, 1] == 0 and share[rest, 1, 2] == -1


def _free(steps: int = T):
    empty = np.zeros((0, steps))
    return empty, empty, np.zeros(0), (np.empty(0), np.empty(0))


def test_on_a_free_road_at_the_reference_speed_the_profile_holds_it():
    """No region, v0 = v_ref: holding a = 0 costs nothing, and s = v0 · t exactly."""
    (s, v, cost), _ = profiles(*_free(), 10.0, 0.0, speed_knots(10.0), NO_LIMIT, DT, CFG, None)
    assert cost == 0.0
    np.testing.assert_array_equal(v, np.full(T + 1, 10.0))
    np.testing.assert_allclose(s, 10.0 * DT * np.arange(T + 1), atol=1e-9)


def test_the_braking_profile_ramps_to_the_hardest_deceleration_and_stops():
    (_, _, _), (s, v, _) = profiles(*_free(), 10.0, 0.0, speed_knots(10.0), NO_LIMIT, DT, CFG, None)
    a = np.diff(v) / DT
    moving = v[1:] > 0
    assert np.all(np.diff(a[moving]) <= 1e-9)  # ever harder until the hardest
    assert a[moving].min() == pytest.approx(CFG.accelerations[0])
    assert v[-1] == 0.0 and np.all(np.diff(s) >= 0)


def test_a_stage_shorter_than_the_others_ends_the_horizon():
    """T = 31 steps of 3-step stages: the last stage is one step, and the profile has T + 1
    samples that obey the trapezoid rule."""
    (s, v, _), _ = profiles(*_free(31), 8.0, 0.0, speed_knots(12.0), NO_LIMIT, DT, CFG, None)
    assert s.shape == v.shape == (32,)
    np.testing.assert_allclose(np.diff(s), (v[:-1] + v[1:]) / 2 * DT, atol=1e-12)
