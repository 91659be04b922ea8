"""Speed knots: numpy's interpolation to the bit, and the knots' validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.planning.speed_knots import interp_at, knot_index, speed_knots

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
        got = interp_at(x, knot_index(x, xs_, per_metre), xs_, ys_, slopes)
        want = np.interp(x, xs, ys)
        assert got == want or (np.isnan(got) and np.isnan(want)), (x, got, want)
        # what the stages skip the search for: never below the least speed by 1e-9, and
        # equal speeds give that speed exactly
        assert want >= low - 1e-9 and (not flat or want == ys[0])


def test_a_constant_is_one_knot():
    xs, ys, slopes, per_metre, low, flat = speed_knots(12.5)
    assert low == 12.5 and flat
    for x in (-3.0, 0.0, 40.0):
        assert interp_at(x, knot_index(x, xs, per_metre), xs, ys, slopes) == 12.5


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
