"""The start map: Platt scaling of a standing agent's start mass, closed forms and the fit."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch

from mp_planner.calibrate import main
from mp_planner.data.storage import load_dataset
from mp_planner.models.checkpoint import save_checkpoint
from mp_planner.models.network import PredictionNet
from mp_planner.predictors import make_predictor
from mp_planner.start_calibration import (
    fit_platt,
    fit_start_maps,
    recalibrate_starts,
    start_mass,
    start_modes,
    start_step,
)
from tests.conftest import tiny_config


def _sigmoid(x):
    return 1.0 / (1.0 + np.exp(-x))


def test_a_known_platt_map_is_recovered():
    rng = np.random.default_rng(0)
    mass = rng.uniform(0.01, 0.99, 200_000)
    logit = np.log(mass / (1 - mass))
    started = rng.random(mass.size) < _sigmoid(-1.5 + 2.0 * logit)
    fit = fit_platt(mass, started)
    assert fit["intercept"] == pytest.approx(-1.5, abs=0.03)
    assert fit["slope"] == pytest.approx(2.0, abs=0.03)


def test_a_calibrated_mass_fits_the_identity():
    rng = np.random.default_rng(1)
    mass = rng.uniform(0.02, 0.98, 200_000)
    fit = fit_platt(mass, rng.random(mass.size) < mass)
    assert fit["intercept"] == pytest.approx(0.0, abs=0.03)
    assert fit["slope"] == pytest.approx(1.0, abs=0.03)


def test_separable_outcomes_give_a_finite_map_off_zero_and_one():
    # the roundabout's val split: no low-mass standing car started, every high-mass one did
    mass = np.concatenate([np.linspace(0.03, 0.15, 200), np.linspace(0.5, 1.0, 40)])
    started = mass > 0.3
    fit = fit_platt(mass, started)
    low, high = (
        _sigmoid(fit["intercept"] + fit["slope"] * np.log(p / (1 - p))) for p in (0.04, 0.9)
    )
    assert np.isfinite([fit["intercept"], fit["slope"]]).all()
    assert 0.0 < low < 0.02 and 0.9 < high < 1.0


@pytest.mark.parametrize(
    ("mass", "started", "message"),
    [
        (np.full(10, 0.3), np.zeros(10), "both outcomes"),
        (np.linspace(0.1, 0.9, 100), np.linspace(0.1, 0.9, 100) < 0.5, "not positive"),
    ],
)
def test_a_fit_without_a_monotone_map_is_refused(mass, started, message):
    with pytest.raises(ValueError, match=message):
        fit_platt(mass, started)


def test_the_map_moves_only_standing_agents_start_mass_and_keeps_the_simplex():
    probs = np.array([[0.1, 0.2, 0.7], [0.1, 0.2, 0.7], [0.0, 0.5, 0.5], [0.5, 0.5, 0.0]])
    starting = np.array([[True, True, False]] * 4)
    standing = np.array([True, False, True, True])
    out = recalibrate_starts(probs, starting, standing, intercept=-1.0, slope=1.5)
    np.testing.assert_allclose(out.sum(1), 1.0)
    p = 0.3
    expected = _sigmoid(-1.0 + 1.5 * np.log(p / (1 - p)))
    assert start_mass(out, starting)[0] == pytest.approx(expected)
    # inside each side the modes keep their ratios
    assert out[0, 1] / out[0, 0] == pytest.approx(2.0)
    np.testing.assert_allclose(out[1], probs[1])  # moving: untouched
    # the mass of agent 2 (0.5) is mapped too; agent 3's is 1: nothing to move it to
    assert start_mass(out, starting)[2] == pytest.approx(_sigmoid(-1.0))
    np.testing.assert_allclose(out[3], probs[3])
    # the identity map changes nothing
    np.testing.assert_allclose(recalibrate_starts(probs, starting, standing, 0.0, 1.0), probs)


def test_start_modes_are_those_that_moved_more_than_two_metres_by_three_seconds():
    means = np.zeros((1, 3, 30, 2))
    means[0, 1, 14] = [2.5, 0.0]
    means[0, 2, 14] = [1.5, 1.0]  # 1.8 m away
    assert start_step(0.2, 30) == 14
    np.testing.assert_array_equal(start_modes(means, np.zeros((1, 2)), 14), [[False, True, False]])
    with pytest.raises(ValueError, match="3 s of horizon"):
        start_step(0.2, 10)


def test_maps_per_scenario_need_enough_outcomes_and_the_pooled_one_is_the_default():
    rng = np.random.default_rng(2)
    mass = rng.uniform(0.05, 0.95, 3000)
    started = (rng.random(3000) < mass).astype(float)
    scenario = np.where(np.arange(3000) < 2900, 0, 1)  # 100 of scenario 1: too few starts?
    started[2900:] = 0.0
    started[2900:2910] = 1.0
    started[::7] = np.nan  # unknown outcomes are left out
    maps = fit_start_maps(mass, started, scenario, ["a", "b"])
    assert set(maps) == {"a", "default"}
    assert maps["default"]["count"] == int((~np.isnan(started)).sum())
    with pytest.raises(ValueError, match="too few standing agents"):
        fit_start_maps(mass[:30], started[:30], scenario[:30], ["a", "b"])


def test_a_checkpoint_with_a_start_map_predicts_the_mapped_mixture(dataset_dir, tmp_path):
    torch.manual_seed(0)
    net = PredictionNet(tiny_config(horizon=15), torch.randn(4, 15, 2) * 5).eval()
    plain = save_checkpoint(tmp_path / "plain.pt", net)
    fit = {"intercept": -2.0, "slope": 1.0, "count": 100}
    mapped = save_checkpoint(tmp_path / "mapped.pt", net, meta={"start_map": {"default": fit}})
    scene = load_dataset(dataset_dir).scene("train", 5)
    speed = scene.speed.copy()
    speed[1::2, -1] = 0.0  # every other agent stands now
    scene = replace(scene, speed=speed)
    base = make_predictor("multipath", checkpoint=plain).predict(scene)
    out = make_predictor("multipath", checkpoint=mapped).predict(scene)
    raw = make_predictor("multipath", checkpoint=mapped, calibrated_starts=False).predict(scene)
    np.testing.assert_array_equal(raw.probs, base.probs)
    np.testing.assert_array_equal(out.means, base.means)
    rows = [list(scene.track_ids).index(t) for t in base.track_ids]
    starting = start_modes(base.means, scene.current_xy[rows], 14)
    standing = scene.speed[rows, -1] < 0.5
    assert standing.any() and (~standing).any()
    expected = recalibrate_starts(base.probs, starting, standing, -2.0, 1.0)
    np.testing.assert_allclose(out.probs, expected)
    np.testing.assert_allclose(out.probs.sum(1), 1.0)


def test_calibrate_refuses_a_start_map_for_a_horizon_short_of_it(dataset_dir, tmp_path, capsys):
    torch.manual_seed(0)
    config = tiny_config()  # the tiny dataset's T = 5 steps: 1 s
    raw = save_checkpoint(tmp_path / "raw.pt", PredictionNet(config, torch.randn(4, 5, 2)).eval())
    argv = ["--checkpoint", str(raw), "--data", str(dataset_dir), "--out", str(tmp_path / "o.pt")]
    with pytest.raises(SystemExit):
        main([*argv, "--starts", "--no-progress"])
    assert "fewer steps than a start map needs" in capsys.readouterr().err
    assert not (tmp_path / "o.pt").exists()
