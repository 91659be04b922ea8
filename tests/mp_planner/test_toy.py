from __future__ import annotations

import json

import numpy as np
import pytest

from mp_planner import toy


def test_samples_leave_the_common_start_on_their_branch_with_the_true_weights():
    s = toy.sample(6000, seed=3)
    assert s.futures.shape == (6000, toy.HORIZON, 2)
    np.testing.assert_allclose(np.bincount(s.branch) / 6000, toy.TRUE_PROBS, atol=0.02)
    first = np.linalg.norm(s.futures[:, 0], axis=-1)  # one step from the origin at 10 m/s
    assert np.abs(np.median(first) - toy.SPEED * toy.DT) < 0.1
    lateral, along = toy._residuals(s.futures)
    own = lateral[s.branch, np.arange(6000)]  # [M, T] lateral offset from its own path
    expected = toy.lateral_offset(s.omega, s.phase, toy.times())
    np.testing.assert_allclose((own - expected).std(), toy.NOISE_SIGMA, rtol=0.05)
    np.testing.assert_allclose(along[s.branch, np.arange(6000)].std(), toy.NOISE_SIGMA, rtol=0.05)


def test_offset_moments_match_the_closed_form():
    mean, var = toy.offset_moments(128, 128)
    t = toy.times()
    np.testing.assert_allclose(mean, 0.0, atol=1e-12)
    np.testing.assert_allclose(var, 1.0 - np.sin(2 * t) / (2 * t), atol=1e-4)


def test_bayes_density_agrees_with_monte_carlo_over_the_controls():
    s = toy.sample(4, seed=5)
    quad = toy.bayes_log_density(s.futures, 256, 256)
    rng = np.random.default_rng(0)
    n = 400_000
    omega = rng.uniform(*toy.OMEGA_RANGE, n)
    phase = rng.uniform(-np.pi, np.pi, n)
    paths, normals = toy.centre_paths()
    d = toy.lateral_offset(omega, phase, toy.times())  # [n, T]
    for i, y in enumerate(s.futures):
        terms = []
        for b in range(3):
            mean = paths[b][None] + d[..., None] * normals[b][None]  # [n, T, 2]
            sq = np.sum((y[None] - mean) ** 2, axis=(1, 2))
            log_n = -0.5 * sq / toy.NOISE_SIGMA**2 - 2 * toy.HORIZON * np.log(
                np.sqrt(2 * np.pi) * toy.NOISE_SIGMA
            )
            peak = log_n.max()
            terms.append(np.log(toy.TRUE_PROBS[b]) + peak + np.log(np.mean(np.exp(log_n - peak))))
        mc = np.logaddexp.reduce(terms)
        assert quad[i] == pytest.approx(mc, abs=0.1)  # nats over 30 dimensions


def test_the_generator_beats_its_per_step_gaussian_approximation():
    s = toy.sample(800, seed=7)
    bayes = toy.bayes_log_density(s.futures, 128, 128) / (2 * toy.HORIZON)
    gauss = toy.mixture_ll(*toy.per_step_gaussian_mixture(128, 128), s.futures)
    assert bayes.mean() > gauss.mean() + 0.3  # the control noise lives on a 2-D manifold


def test_mode_use_and_min_ade_closed_form():
    futures = np.zeros((10, toy.HORIZON, 2))
    futures[:7, :, 0] = 1.0
    means = np.zeros((3, toy.HORIZON, 2))
    means[0, :, 0] = 1.0
    means[2, :, 0] = 50.0
    assert toy.mode_use(means, futures) == 2
    probs = np.array([0.1, 0.2, 0.7])  # the 2 most likely: modes 2 and 1
    assert toy.min_ade(means, probs, futures, 2) == pytest.approx(0.7 * 1.0)


@pytest.mark.slow  # 78 s on the quiet machine: with it the default suite passed 10 minutes
def test_quick_run_writes_the_results_and_the_figure(tmp_path):
    out, png = tmp_path / "toy.json", tmp_path / "toy.png"
    assert toy.main(["--quick", "--json", str(out), "--png", str(png), "--no-progress"]) == 0
    results = json.loads(out.read_text())
    assert set(results["methods"]) == {"multipath", "regression", "min-of-k", "cvae"}
    ref = results["reference"]
    assert ref["bayes"]["ll"] > ref["per_step_gaussian"]["ll"]
    assert ref["bayes"]["quadrature_error"] < 1e-3
    probs = np.array(results["methods"]["multipath"]["probs"])
    assert probs.sum() == pytest.approx(1.0, abs=1e-5)
    np.testing.assert_allclose(probs, toy.TRUE_PROBS, atol=0.05)
    for name, m in results["methods"].items():
        assert np.isfinite(m["ll"]) and m["ll"] < ref["bayes"]["ll"] + 3 * m["ll_mc_error"], name
    uses = results["methods"]["min-of-k"]["modes_used_per_seed"]
    assert len(uses) == toy.ToyRun.quick().min_of_k_seeds and all(1 <= u <= 5 for u in uses)
    assert png.stat().st_size > 10_000
