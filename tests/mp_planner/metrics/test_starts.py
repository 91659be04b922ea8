"""Standing cars' starts and priority cars' slowing, on closed forms."""

from __future__ import annotations

import numpy as np
import pytest

from mp_planner.metrics.starts import (
    largest_gap,
    motion_metrics,
    motion_report,
    observed_slowing,
    observed_start,
    reliability,
    slowing_share,
    start_probability,
)
from mp_planner.start_calibration import start_mass, start_modes

T = 15


def _line(speed: float, dt: float = 0.2) -> np.ndarray:
    """[T, 2] a path along +x at ``speed`` m/s from the origin."""
    return np.column_stack([speed * dt * np.arange(1, T + 1), np.zeros(T)])


def test_point_modes_count_their_mass_once_they_are_past_the_radius():
    means = np.stack([_line(0.0), _line(5.0)])[None]  # [1, 2, T, 2]: stays, goes 1 m a step
    probs = np.array([[0.7, 0.3]])
    p = start_probability(probs, means, np.zeros((1, 2, T, 2, 2)), np.zeros((1, 2)), (0, 1, 4))
    np.testing.assert_allclose(p, [[0.0, 0.0, 0.3]])  # 1 m, 2 m (not more than 2), 5 m


@pytest.mark.parametrize("sigma", [1.0, 2.0])
def test_a_centred_gaussian_leaves_the_radius_as_rayleigh_says(sigma):
    cov = np.broadcast_to(np.eye(2) * sigma**2, (1, 1, T, 2, 2))
    p = start_probability(np.ones((1, 1)), np.zeros((1, 1, T, 2)), cov, np.zeros((1, 2)), (9,))
    assert p[0, 0] == pytest.approx(np.exp(-(2.0**2) / (2 * sigma**2)), abs=0.06)


def test_a_correlated_gaussian_is_drawn_with_its_own_shape():
    """Σ long along x and thin across: a mode 1.5 m to the side is out with probability ≈
    P(|N(0, 3²)| > √(4 − 1.5²)) · … ≈ the Monte Carlo of the same Σ by numpy."""
    cov = np.array([[9.0, 0.0], [0.0, 0.01]])
    rot = np.array([[np.cos(0.5), -np.sin(0.5)], [np.sin(0.5), np.cos(0.5)]])
    cov = rot @ cov @ rot.T
    mean = np.array([0.0, 1.5])
    ref = np.random.default_rng(1).multivariate_normal(mean, cov, 200_000)
    expected = (np.linalg.norm(ref, axis=1) > 2.0).mean()
    p = start_probability(
        np.ones((1, 1)),
        np.broadcast_to(mean, (1, 1, T, 2)),
        np.broadcast_to(cov, (1, 1, T, 2, 2)),
        np.zeros((1, 2)),
        (0,),
    )
    assert p[0, 0] == pytest.approx(expected, abs=0.06)


def test_observed_start_is_the_distance_now_and_nan_where_masked():
    future = np.stack([_line(0.0), _line(5.0)])  # stands; goes 1 m a step
    mask = np.ones((2, T), bool)
    mask[1, 9:] = False
    out = observed_start(future, mask, np.zeros((2, 2)), (4, 14))
    np.testing.assert_array_equal(out[0], [0.0, 0.0])
    assert out[1, 0] == 1.0 and np.isnan(out[1, 1])


def test_slowing_counts_the_modes_that_fall_below_half_the_speed():
    braking = _line(10.0).copy()
    braking[5:] = braking[4]  # stops after 1 s
    means = np.stack([_line(10.0), braking])[None]
    share = slowing_share(np.array([[0.6, 0.4]]), means, np.zeros((1, 2)), np.array([10.0]), 0.2, T)
    assert share[0] == pytest.approx(0.4)
    assert (
        slowing_share(np.array([[0.6, 0.4]]), means, np.zeros((1, 2)), np.array([10.0]), 0.2, 5)[0]
        == 0.0
    )
    mask = np.ones((2, T), bool)
    seen = observed_slowing(
        np.stack([_line(10.0), braking]), mask, np.zeros((2, 2)), np.full(2, 10.0), 0.2, T
    )
    np.testing.assert_array_equal(seen, [0.0, 1.0])
    mask[0, 3] = False
    assert np.isnan(
        observed_slowing(_line(10.0)[None], mask[:1], np.zeros((1, 2)), np.full(1, 10.0), 0.2, T)[0]
    )


def test_a_calibrated_forecast_matches_its_frequency_in_every_bin():
    rng = np.random.default_rng(0)
    p = rng.uniform(size=20_000)
    o = (rng.uniform(size=p.size) < p).astype(float)
    diagram = reliability(p, o)
    assert largest_gap(diagram) < 0.03
    assert diagram["brier"] == pytest.approx(np.mean(p * (1 - p)), abs=0.01)
    sure = reliability(np.array([0.0, 1.0, 1.0, 0.3]), np.array([0.0, 1.0, 1.0, np.nan]))
    assert sure["brier"] == 0.0 and sure["count"] == 3
    overconfident = reliability(np.full(100, 0.95), np.r_[np.ones(50), np.zeros(50)])
    assert largest_gap(overconfident) == pytest.approx(0.45)
    assert largest_gap(overconfident, min_count=101) is None
    assert reliability(np.array([0.5]), np.array([np.nan]))["brier"] is None


def test_the_report_reads_the_standing_agents_and_the_moving_priority_agents_only():
    """Three agents: one stands and stays (predicted to stay), one stands and starts
    (predicted to stay: a miss), one drives at 10 m/s on the priority road and keeps going
    (predicted to brake with π = 0.25)."""
    stay, go = _line(0.0), _line(5.0)
    braking = _line(10.0).copy()
    braking[3:] = braking[2]
    future = np.stack([stay, go, _line(10.0)])
    means = np.stack(
        [np.stack([stay, stay]), np.stack([stay, stay]), np.stack([_line(10.0), braking])]
    )
    probs = np.array([[0.5, 0.5], [0.5, 0.5], [0.75, 0.25]])
    out = motion_metrics(
        probs,
        means,
        np.zeros((3, 2, T, 2, 2)),
        future,
        np.ones((3, T), bool),
        np.zeros((3, 2)),
        np.array([0.0, 0.1, 10.0]),
        0.2,
        np.array([False, False, True]),
    )
    report = motion_report(out)
    assert list(report["starts"]) == ["1s", "2s", "3s"]
    three = report["starts"]["3s"]
    assert three["count"] == 2 and three["brier"] == pytest.approx(0.5)  # (0 − 0)², (0 − 1)²
    assert report["priority_slowing"] == {"count": 1, "predicted": 0.25, "observed": 0.0}
    assert report["start_mass_3s"] is None  # evaluate adds the start modes' mass
    out["start_mass"] = start_mass(probs, start_modes(means, np.zeros((3, 2)), 14))
    mass = motion_report(out)["start_mass_3s"]
    assert mass["count"] == 2 and mass["brier"] == pytest.approx(0.5)
