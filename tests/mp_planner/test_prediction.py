from __future__ import annotations

import numpy as np
import pytest

from mp_planner.prediction import Prediction, logsumexp


def _prediction(a=2, k=3, t=4, sigma=1.0, seed=0) -> Prediction:
    rng = np.random.default_rng(seed)
    probs = rng.dirichlet(np.ones(k), size=a)
    means = rng.normal(size=(a, k, t, 2))
    cov = np.broadcast_to(sigma**2 * np.eye(2), (a, k, t, 2, 2)).copy()
    return Prediction(np.arange(a), probs, means, cov).validate()


def test_log_prob_single_isotropic_gaussian_closed_form():
    sigma, d = 2.0, np.array([1.0, -3.0])
    pred = Prediction(
        np.array([7]),
        np.ones((1, 1)),
        np.zeros((1, 1, 1, 2)),
        (sigma**2 * np.eye(2))[None, None, None],
    )
    expected = -np.log(2 * np.pi * sigma**2) - d @ d / (2 * sigma**2)
    assert pred.log_prob(d[None, None])[0] == pytest.approx(expected)


def test_log_prob_of_duplicated_modes_equals_one_mode():
    pred = _prediction(a=1, k=1)
    doubled = Prediction(
        pred.track_ids,
        np.array([[0.25, 0.75]]),
        np.repeat(pred.means, 2, axis=1),
        np.repeat(pred.covariances, 2, axis=1),
    )
    traj = np.random.default_rng(1).normal(size=(1, 4, 2))
    assert doubled.log_prob(traj) == pytest.approx(pred.log_prob(traj))


def test_log_prob_mask_and_jitter():
    pred = _prediction()
    traj = pred.means[:, 0]
    mask = np.zeros((2, 4), dtype=bool)
    np.testing.assert_allclose(pred.log_prob(traj, mask), 0.0, atol=1e-12)  # log Σ π = 0
    zero_cov = Prediction(pred.track_ids, pred.probs, pred.means, 0 * pred.covariances)
    with pytest.raises(ValueError, match="singular"):
        zero_cov.log_prob(traj)
    assert np.isfinite(zero_cov.log_prob(traj, jitter=1e-2)).all()


def test_top_orders_by_probability_without_renormalizing():
    pred = _prediction(k=4)
    top = pred.top(2)
    assert top.num_modes == 2
    assert np.all(top.probs[:, 0] >= top.probs[:, 1])
    for a in range(2):
        best = np.argmax(pred.probs[a])
        np.testing.assert_array_equal(top.means[a, 0], pred.means[a, best])
    assert np.all(top.probs.sum(axis=1) <= 1.0)
    with pytest.raises(ValueError, match="k must be"):
        pred.top(5)


def test_most_likely_keeps_the_map_mode_without_uncertainty():
    pred = _prediction(k=4)
    best = pred.most_likely().validate()
    assert best.num_modes == 1
    np.testing.assert_array_equal(best.probs, 1.0)
    np.testing.assert_array_equal(best.covariances, 0.0)
    for a in range(pred.num_agents):
        np.testing.assert_array_equal(best.means[a, 0], pred.means[a, np.argmax(pred.probs[a])])
    np.testing.assert_array_equal(best.track_ids, pred.track_ids)


@pytest.mark.parametrize(
    "field, index, value, message",
    [
        ("probs", (0, 0), 5.0, "sum to"),
        ("means", (1, 0, 2, 0), np.nan, "not finite"),
        ("covariances", (0, 1, 1, 0, 1), 0.5, "not symmetric"),
        ("covariances", (0, 1, 1, 0, 0), -1.0, "positive semi-definite"),
    ],
)
def test_validate_names_the_broken_invariant(field, index, value, message):
    pred = _prediction()
    arr = getattr(pred, field).copy()
    arr[index] = value
    broken = Prediction(**{**pred.__dict__, field: arr})
    with pytest.raises(ValueError, match=message):
        broken.validate()


def test_logsumexp_is_stable():
    x = np.array([[1000.0, 1000.0], [-np.inf, -np.inf]])
    out = logsumexp(x, axis=1)
    assert out[0] == pytest.approx(1000.0 + np.log(2.0))
    assert out[1] == -np.inf


def test_occupancy_matches_monte_carlo_mass_and_sums_to_one():
    from mp_planner.prediction import Prediction

    rng = np.random.default_rng(0)
    cov = np.array([[4.0, 1.5], [1.5, 2.0]])
    pred = Prediction(
        track_ids=np.array([7]),
        probs=np.array([[0.7, 0.3]]),
        means=np.array([[[[0.0, 0.0]], [[8.0, -3.0]]]]),
        covariances=np.stack([cov, 0.5 * cov])[None, :, None],
    )
    h = 1.0
    xs, ys = np.arange(-15, 25) + 0.5, np.arange(-15, 15) + 0.5
    grid = pred.occupancy(0, xs, ys)
    assert grid.shape == (1, len(ys), len(xs))
    assert grid.sum() == pytest.approx(1.0, abs=1e-3)
    n = 400_000
    mode = rng.random(n) < 0.7
    draws = np.where(
        mode[:, None],
        rng.multivariate_normal([0, 0], cov, n),
        rng.multivariate_normal([8, -3], 0.5 * cov, n),
    )
    hist, _, _ = np.histogram2d(draws[:, 1], draws[:, 0], bins=[ys - h / 2, xs - h / 2])
    # histogram2d with these edges drops the last row/column of cells
    assert np.abs(grid[0, :-1, :-1] - hist / n).max() < 0.004


def test_occupancy_of_a_point_prediction_sits_in_its_cell():
    from mp_planner.prediction import Prediction

    pred = Prediction(
        track_ids=np.array([1]),
        probs=np.ones((1, 1)),
        means=np.array([[[[2.2, -0.7]]]]),
        covariances=np.zeros((1, 1, 1, 2, 2)),
    )
    grid = pred.occupancy(0, np.arange(-5, 6, 1.0), np.arange(-5, 6, 1.0))
    row, col = np.unravel_index(np.argmax(grid[0]), grid[0].shape)
    assert (np.arange(-5, 6)[col], np.arange(-5, 6)[row]) == (2, -1)
    assert grid.sum() == pytest.approx(1.0, abs=0.02)  # the documented point-mass accuracy
    with pytest.raises(ValueError, match="t must be in"):
        pred.occupancy(1, np.arange(3.0), np.arange(3.0))
