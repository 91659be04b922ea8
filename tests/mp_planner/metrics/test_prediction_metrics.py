import numpy as np
import pytest
from scipy.stats import multivariate_normal

from mp_planner.metrics.prediction import (
    CATEGORIES,
    NOMINAL_COVERAGE,
    categories,
    mixture_log_prob,
    sample_metrics,
    summarize,
)


def _straight(m, t, speed=1.0):
    steps = np.arange(1, t + 1) * speed
    return np.stack([np.stack([steps, np.zeros(t)], -1)] * m)


def test_min_ade_of_a_set_containing_the_ground_truth_is_zero():
    future = _straight(3, 4)
    means = np.stack([future + 5.0, future + 1.0, future, future - 2.0, future + 3.0], axis=1)
    probs = np.array([[0.4, 0.3, 0.1, 0.1, 0.1]] * 3)
    out = sample_metrics(probs, means, np.zeros((3, 5, 4, 2, 2)), future, np.ones((3, 4), bool))
    assert np.allclose(out["min_ade_5"], 0.0) and np.allclose(out["min_fde_5"], 0.0)
    assert np.allclose(out["ade"], 5 * np.sqrt(2))  # the most likely mode is off by (5, 5)
    assert np.allclose(out["miss_5"], 0.0)
    assert np.isnan(out["min_ade_10"]).all()  # five modes cannot fill minADE_10
    assert np.isnan(out["ll"]).all()  # point predictions have no likelihood


def test_mixture_ll_is_the_logsumexp_of_its_parts():
    rng = np.random.default_rng(0)
    t = 3
    means = rng.normal(size=(1, 2, t, 2))
    cov = np.broadcast_to(np.array([[1.0, 0.3], [0.3, 2.0]]), (1, 2, t, 2, 2)).copy()
    probs = np.array([[0.7, 0.3]])
    future = rng.normal(size=(1, t, 2))
    parts = [
        np.log(probs[0, k])
        + sum(
            multivariate_normal(means[0, k, s], cov[0, k, s]).logpdf(future[0, s]) for s in range(t)
        )
        for k in range(2)
    ]
    want = np.logaddexp(*parts)
    got = mixture_log_prob(probs, means, cov, future, np.ones((1, t), bool))
    assert got[0] == pytest.approx(want, abs=1e-9)
    out = sample_metrics(probs, means, cov, future, np.ones((1, t), bool))
    assert out["ll"][0] == pytest.approx(want / (2 * t), abs=1e-9)  # per dimension, as the paper


def test_calibration_of_a_correct_gaussian_is_nominal():
    rng = np.random.default_rng(1)
    m, t = 4000, 2
    cov = np.array([[2.0, 0.8], [0.8, 1.0]])
    future = rng.multivariate_normal([0, 0], cov, size=(m, t))
    out = sample_metrics(
        np.ones((m, 1)),
        np.zeros((m, 1, t, 2)),
        np.broadcast_to(cov, (m, 1, t, 2, 2)),
        future,
        np.ones((m, t), bool),
    )
    assert np.mean(out["in_1sigma"]) == pytest.approx(NOMINAL_COVERAGE["in_1sigma"], abs=0.02)
    assert np.mean(out["in_2sigma"]) == pytest.approx(NOMINAL_COVERAGE["in_2sigma"], abs=0.02)


def test_the_nearest_modes_distance_ignores_a_wrong_choice_of_mode():
    # the truth follows the unlikely mode exactly (inside its ellipse) and is 10 m from the
    # likely one: under the likeliest mode it is an outlier, under the nearest one it is not
    future = _straight(1, 3)
    means = np.stack([future + np.array([0.0, 10.0]), future + np.array([0.0, 1.0])], axis=1)
    cov = np.broadcast_to(np.diag([1.0, 4.0]), (1, 2, 3, 2, 2))
    out = sample_metrics(np.array([[0.8, 0.2]]), means, cov, future, np.ones((1, 3), bool))
    assert np.allclose(out["mahalanobis_sq"], 100.0 / 4.0)
    assert np.allclose(out["mahalanobis_sq_nearest"], 1.0 / 4.0)
    assert out["in_2sigma"][0] == 0.0 and out["in_2sigma_nearest"][0] == 1.0


def test_masked_steps_are_ignored_and_fde_is_the_last_valid_step():
    future = _straight(1, 3)
    means = future[:, None].copy()
    means[0, 0, 2] += 100.0  # wrong only at the masked step
    mask = np.array([[True, True, False]])
    out = sample_metrics(np.ones((1, 1)), means, np.zeros((1, 1, 3, 2, 2)), future, mask)
    assert out["ade"][0] == 0.0 and out["fde"][0] == 0.0
    assert np.isnan(out["step_error"][0, 2])


def test_categories_follow_the_papers_thresholds():
    # final waypoints in the agent frame; left is -y (highway-env's y axis points down)
    finals = {
        "Stationary": (3.0, 0.0),
        "Slow": (6.0, 0.0),
        "Straight": (30.0, 1.0),
        "SLeft": (30.0, -30.0 * np.tan(np.radians(15))),
        "Left": (10.0, -20.0),
        "SRight": (30.0, 30.0 * np.tan(np.radians(15))),
        "Right": (10.0, 20.0),
    }
    future = np.zeros((len(finals), 2, 2))
    future[:, 1] = np.array(list(finals.values()))
    got = categories(future, np.ones((len(finals), 2), bool))
    assert [CATEGORIES[c] for c in got] == list(finals)


def test_summarize_marks_unfillable_cells_as_none():
    future = _straight(2, 3)
    out = sample_metrics(
        np.ones((2, 1)), future[:, None], np.zeros((2, 1, 3, 2, 2)), future, np.ones((2, 3), bool)
    )
    s = summarize(out)
    assert s["count"] == 2 and s["ade"] == 0.0
    assert s["ll"] is None and s["min_ade_5"] is None and s["in_2sigma"] is None


# --- properties (hypothesis) ---
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402

position = st.floats(-50.0, 50.0, allow_nan=False)


@st.composite
def mixtures(draw, k_max=6, t=4):
    """(probs [1, K], means [1, K, T, 2], covariances [1, K, T, 2, 2], future [1, T, 2],
    mask [1, T]) with positive definite Σ and at least one valid step."""
    k = draw(st.integers(1, k_max))
    weights = draw(arrays(np.float64, k, elements=st.floats(0.01, 1.0)))
    means = draw(arrays(np.float64, (1, k, t, 2), elements=position))
    future = draw(arrays(np.float64, (1, t, 2), elements=position))
    sig = draw(arrays(np.float64, (1, k, t, 2), elements=st.floats(0.1, 5.0)))
    rho = draw(arrays(np.float64, (1, k, t), elements=st.floats(-0.9, 0.9)))
    cov = np.empty((1, k, t, 2, 2))
    cov[..., 0, 0], cov[..., 1, 1] = sig[..., 0] ** 2, sig[..., 1] ** 2
    cov[..., 0, 1] = cov[..., 1, 0] = rho * sig[..., 0] * sig[..., 1]
    mask = draw(arrays(bool, (1, t))) | (np.arange(t) == draw(st.integers(0, t - 1)))
    return (weights / weights.sum())[None], means, cov, future, mask


@given(mixtures(k_max=6))
def test_min_ade_never_exceeds_the_most_likely_modes_ade(mixture):
    from mp_planner.metrics.prediction import MIN_M

    m = sample_metrics(*mixture)
    assert m["ade"][0] >= 0 and m["fde"][0] >= 0
    k = mixture[0].shape[1]
    previous = m["ade"][0]  # min over the top 1 mode
    for top in (n for n in MIN_M if n <= k):  # more modes can only lower the minimum
        assert m[f"min_ade_{top}"][0] <= previous + 1e-9
        previous = m[f"min_ade_{top}"][0]


@given(mixtures(), st.floats(-3.0, 3.0), position, position)
def test_metrics_do_not_change_under_a_rigid_motion_of_the_scene(mixture, angle, dx, dy):
    probs, means, cov, future, mask = mixture
    r = np.array([[np.cos(angle), -np.sin(angle)], [np.sin(angle), np.cos(angle)]])
    shift = np.array([dx, dy])
    moved = (probs, means @ r.T + shift, r @ cov @ r.T, future @ r.T + shift, mask)
    a, b = sample_metrics(*mixture), sample_metrics(*moved)
    for key in ("ade", "fde", "ll", "in_2sigma"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-6, atol=1e-6, err_msg=key)


@given(mixtures(), arrays(np.float64, (1, 4, 2), elements=position))
def test_masked_steps_do_not_count(mixture, other):
    probs, means, cov, future, mask = mixture
    changed = np.where(mask[..., None], future, other)  # only the masked steps change
    a, b = sample_metrics(*mixture), sample_metrics(probs, means, cov, changed, mask)
    for key in ("ade", "fde", "ll"):
        np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=1e-9, err_msg=key)


@given(mixtures(k_max=1))
def test_a_mixture_of_copies_has_the_likelihood_of_one_mode(mixture):
    probs, means, cov, future, mask = mixture
    copies = 3
    ll_one = mixture_log_prob(probs, means, cov, future, mask)
    ll_many = mixture_log_prob(
        np.full((1, copies), 1.0 / copies),
        np.repeat(means, copies, axis=1),
        np.repeat(cov, copies, axis=1),
        future,
        mask,
    )
    np.testing.assert_allclose(ll_one, ll_many, rtol=1e-9, atol=1e-9)


@given(mixtures())
def test_a_perfect_prediction_has_zero_error(mixture):
    probs, means, cov, future, mask = mixture
    means = means.copy()
    means[0, int(np.argmax(probs))] = future[0]
    m = sample_metrics(probs, means, cov, future, mask)
    assert m["ade"][0] == 0.0 and m["fde"][0] == 0.0 and m["in_1sigma"][0] == 1.0
