from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mp_planner.data.balance import BalanceGrid, future_shape, stratified_selection


def test_future_shape_of_a_straight_and_a_circular_future():
    t = np.arange(1, 31) * 0.2
    straight = np.column_stack([10 * t, 0 * t])
    radius = 20.0
    angle = 10 * t / radius
    arc = np.column_stack([radius * np.sin(angle), radius * (1 - np.cos(angle))])
    futures = np.stack([straight, arc]) + np.array([5.0, -3.0])  # agents at (5, -3), heading 0
    kappa, dist = future_shape(
        futures, np.ones((2, 30), bool), np.array([[5.0, -3.0]] * 2), np.zeros(2)
    )
    np.testing.assert_allclose(kappa, [0.0, 1 / radius], atol=1e-9)
    np.testing.assert_allclose(dist[0], 60.0)


@settings(max_examples=40, deadline=None)
@given(
    counts=st.lists(st.integers(0, 400), min_size=20, max_size=60),
    cap=st.sampled_from([0.05, 0.1, 0.25]),
)
def test_balancing_never_exceeds_its_cap(counts, cap):
    cells = np.repeat(np.arange(len(counts)), counts)
    if np.count_nonzero(counts) * cap < 1:
        with pytest.raises(ValueError, match="non-empty partitions"):
            stratified_selection(cells, cap)
        return
    chosen = stratified_selection(cells, cap, seed=1)
    assert len(np.unique(chosen)) == len(chosen)
    kept = np.bincount(cells[chosen], minlength=len(counts))
    assert kept.max() <= cap * len(chosen) + 1e-9
    assert (kept <= np.asarray(counts)).all()


def test_balancing_keeps_everything_when_already_balanced():
    cells = np.repeat(np.arange(20), 7)
    assert len(stratified_selection(cells, 0.05)) == len(cells)


def test_grid_cells_and_histogram():
    grid = BalanceGrid(curvature_bins=2, distance_bins=3, max_curvature=0.1, max_distance=30.0)
    cells = grid.cells(np.array([-0.5, 0.05, 0.0]), np.array([5.0, 25.0, 1000.0]))
    assert cells.tolist() == [0, 5, 5]
    assert grid.histogram(cells) == [[1, 0, 0], [0, 0, 2]]
