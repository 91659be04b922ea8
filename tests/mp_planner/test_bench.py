from __future__ import annotations

import json

from mp_planner import bench


def test_bench_quick_writes_every_figure(tmp_path):
    out = tmp_path / "bench.json"
    sections = ["env", "policy", "raster", "collector"]
    assert bench.main(["--quick", "--json", str(out), "--only", *sections]) == 0
    report = json.loads(out.read_text())
    assert set(report["env"]) == {"highway", "intersection", "roundabout", "merge"}
    for figures in report["env"].values():
        assert figures["driving_env_ms"] > 0 and figures["highway_env_ms"] > 0
    collector = report["collector"]["intersection"]
    assert collector["collector_1_worker_frames_per_s"] > 0
    assert collector["multisync_2_workers_frames_per_s"] > 0
    assert report["raster"]["highway"]["ms_per_scene"] > 0
    assert report["raster"]["highway"]["agents"] >= 20
    assert set(report["policy"]) == set(report["env"])
    for figures in report["policy"].values():
        assert figures["policy_ms"] > 0 and figures["ratio"] > 0
        assert 0 < figures["solve_ms_median"] <= figures["solve_ms_p99"]


def test_prediction_and_training_benches_of_a_checkpoint(tmp_path):
    import torch

    from mp_planner.models.checkpoint import save_checkpoint
    from mp_planner.models.network import PredictionNet
    from tests.conftest import tiny_config

    config = tiny_config(horizon=30)
    path = save_checkpoint(tmp_path / "mp.pt", PredictionNet(config, torch.zeros(4, 30, 2)))
    out = tmp_path / "bench.json"
    args = ["--quick", "--json", str(out), "--checkpoint", str(path)]
    assert bench.main([*args, "--only", "prediction", "training"]) == 0
    report = json.loads(out.read_text())
    assert set(report["prediction"]) == {"1", "5", "10", "20"}
    assert all(r["ms_per_scene"] > 0 for r in report["prediction"].values())
    assert report["training"]["agent_samples_per_s"] > 0
