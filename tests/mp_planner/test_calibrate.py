"""The Σ-scale calibration of trained networks: closed form, and reproduced on a small set."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from mp_planner.calibrate import calibrate_checkpoint, fit_sigma_scale, main
from mp_planner.data.storage import load_dataset
from mp_planner.evaluate import evaluate_predictor
from mp_planner.models.checkpoint import read_checkpoint, save_checkpoint
from mp_planner.models.network import PredictionNet
from mp_planner.predictors import make_predictor
from tests.conftest import tiny_config


def test_a_known_overconfidence_factor_is_recovered():
    # ground truth drawn from c · Σ while the model says Σ: d² = c · χ²₂, so s = c
    rng = np.random.default_rng(0)
    c = np.array([0.5, 2.0, 3.0])
    scenario = np.repeat(np.arange(3), 40_000)
    d2 = c[scenario, None] * (rng.standard_normal((120_000, 2, 2)) ** 2).sum(-1)
    scales = fit_sigma_scale(d2, scenario, ["a", "b", "c"])
    np.testing.assert_allclose([scales[n] for n in "abc"], c, rtol=0.03)
    assert scales["default"] == pytest.approx(np.exp(np.log([scales[n] for n in "abc"]).mean()))
    d2[::2, 0] = np.nan  # masked steps are left out
    assert fit_sigma_scale(d2, scenario, ["a", "b", "c"])["b"] == pytest.approx(2.0, rel=0.03)


def test_no_finite_distances_is_a_clear_error():
    with pytest.raises(ValueError, match="no finite Mahalanobis"):
        fit_sigma_scale(np.full((3, 4), np.nan), np.zeros(3, int), ["merge"])


def test_the_fitted_scale_reproduces_the_nominal_coverage(dataset_dir, tmp_path, capsys):
    torch.manual_seed(0)
    config = tiny_config()
    raw = save_checkpoint(
        tmp_path / "raw.pt", PredictionNet(config, torch.randn(4, config.horizon, 2) * 5).eval()
    )
    out = tmp_path / "calibrated.pt"
    argv = ["--checkpoint", str(raw), "--data", str(dataset_dir), "--split", "val", "--no-progress"]
    assert main([*argv, "--out", str(out)]) == 0
    assert "merge" in capsys.readouterr().out
    scale = read_checkpoint(out)["meta"]["sigma_scale"]
    assert set(scale) == {"merge", "default"} and scale["merge"] > 0
    # on the set it was fitted on, 86.5 % of the waypoints now lie inside the 2σ ellipse
    dataset = load_dataset(dataset_dir)
    calibrated = make_predictor("multipath", checkpoint=out, include_ego=True)
    d2 = evaluate_predictor(calibrated, dataset, "val", progress=False)["mahalanobis_sq"]
    d2 = d2[np.isfinite(d2)]
    assert np.mean(d2 <= 4.0) == pytest.approx(1 - np.exp(-2.0), abs=2.0 / np.sqrt(len(d2)))
    # the raw Σ stays reachable, and fitting again reproduces the same value
    uncalibrated = make_predictor("multipath", checkpoint=out, calibrated=False)
    assert uncalibrated.sigma_scale == {}
    assert main([*argv, "--out", str(tmp_path / "again.pt")]) == 0
    assert read_checkpoint(tmp_path / "again.pt")["meta"]["sigma_scale"] == scale
    # evaluate --raw-sigma tabulates both: the same means, other ellipses
    from mp_planner.evaluate import main as evaluate_main

    table = tmp_path / "both.json"
    common = ["--data", str(dataset_dir), "--checkpoint", str(out), "--no-progress"]
    assert evaluate_main([*common, "--raw-sigma", "--json", str(table)]) == 0
    rows = json.loads(table.read_text())["methods"]
    cal, raw_row = rows["multipath (calibrated)"], rows["multipath (calibrated) (raw Σ)"]
    assert cal["pooled"]["ade"] == raw_row["pooled"]["ade"]
    assert cal["pooled"]["in_2sigma"] != raw_row["pooled"]["in_2sigma"]


def test_a_float16_checkpoint_stays_float16_with_the_same_weights(dataset_dir, tmp_path):
    torch.manual_seed(0)
    config = tiny_config()
    net = PredictionNet(config, torch.randn(4, config.horizon, 2) * 5).eval()
    half = save_checkpoint(tmp_path / "half.pt", net, half=True)
    out = tmp_path / "calibrated.pt"
    calibrate_checkpoint(str(half), str(dataset_dir), str(out), progress=False)
    before, after = read_checkpoint(half), read_checkpoint(out)
    assert after["weights_dtype"] == "float16"
    assert after["weights_sha256"] == before["weights_sha256"]
    assert after["meta"]["sigma_scale"]


def test_the_nearest_mode_fit_reproduces_the_nominal_coverage_of_the_nearest_mode(
    dataset_dir, tmp_path
):
    torch.manual_seed(0)
    config = tiny_config()
    raw = save_checkpoint(
        tmp_path / "raw.pt", PredictionNet(config, torch.randn(4, config.horizon, 2) * 5).eval()
    )
    out = tmp_path / "nearest.pt"
    calibrate_checkpoint(str(raw), str(dataset_dir), str(out), progress=False, given="nearest")
    assert read_checkpoint(out)["meta"]["sigma_scale_fit"]["given"] == "nearest"
    calibrated = make_predictor("multipath", checkpoint=out, include_ego=True)
    dataset = load_dataset(dataset_dir)
    per_sample = evaluate_predictor(calibrated, dataset, "val", progress=False)
    d2 = per_sample["mahalanobis_sq_nearest"]
    d2 = d2[np.isfinite(d2)]
    assert np.mean(d2 <= 4.0) == pytest.approx(1 - np.exp(-2.0), abs=2.0 / np.sqrt(len(d2)))
    with pytest.raises(ValueError, match="given must be one of"):
        calibrate_checkpoint(str(raw), str(dataset_dir), str(tmp_path / "x.pt"), given="best")


def test_a_model_without_covariance_is_refused(dataset_dir, tmp_path, capsys):
    config = tiny_config(kind="regression-mu", num_modes=1)
    path = save_checkpoint(tmp_path / "mu.pt", PredictionNet(config).eval())
    argv = ["--checkpoint", str(path), "--data", str(dataset_dir), "--out", str(tmp_path / "o.pt")]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2 and "no covariance" in capsys.readouterr().err
