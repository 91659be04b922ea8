"""The compiled speed lattice: shared ramp prefixes, and the dynamic programme on closed
forms."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.planning.speed_knots import speed_knots
from mp_planner.planning.speed_lattice import _member_ramps, _shared_prefix, profiles
from mp_planner.planning.speed_search import SearchConfig

DT, T = 0.2, 30
CFG = SearchConfig()
NO_LIMIT = speed_knots(np.inf)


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
