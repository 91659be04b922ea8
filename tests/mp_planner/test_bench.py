from __future__ import annotations

import json

import numpy as np
import pytest

from mp_planner import bench
from mp_planner.bench.planner import SOLVER_PATHS
from mp_planner.bench.prediction import _min_ade_curve, samples_to_match


@pytest.mark.slow  # 83 s on the quiet machine: with it the default suite passed 10 minutes
def test_bench_quick_writes_every_figure(tmp_path):
    out = tmp_path / "bench.json"
    sections = [
        "env",
        "policy",
        "raster",
        "planner",
        "deciding",
        "collector",
        "rl",
        "rollouts",
        "memory",
        "soak",
    ]
    args = ["--quick", "--json", str(out), "--no-progress", "--only", *sections]
    assert bench.main(args) == 0
    report = json.loads(out.read_text())
    scenarios = {"highway", "intersection", "roundabout", "merge"}
    assert set(report["env"]) == scenarios
    for figures in report["env"].values():
        assert figures["driving_env_ms"] > 0 and figures["highway_env_ms"] > 0
    collector = report["collector"]["intersection"]
    assert collector["collector_1_worker_frames_per_s"] > 0
    assert collector["multisync_2_workers_frames_per_s"] > 0
    ppo = report["rl"]["intersection"]
    assert ppo["collector_1_worker_frames_per_s"] > 0 and ppo["ratio"] > 0
    assert set(report["raster"]) == {"10", "20"}
    assert set(report["policy"]) == scenarios
    for figures in report["policy"].values():
        assert figures["policy_ms"] > 0 and figures["ratio"] > 0
        assert figures["predict_ms_median"] > 0 and figures["plan_ms_median"] > 0
    assert set(report["planner"]) == scenarios
    for paths in report["planner"].values():
        assert set(paths) == set(SOLVER_PATHS)
        for solver, r in paths.items():
            assert 0 < r["solve_ms_median"] <= r["solve_ms_p99"]
            assert r["solve_ms_median"] < r["plan_ms_median"]  # plan = rows + tree + solve
            assert 0 <= r["failed_steps"] <= r["steps"]
            if solver != "PIQP":
                gap = r["position_gap_m_median"]
                assert gap is None or gap >= 0.0
    assert set(report["deciding"]) == scenarios
    for paths in report["deciding"].values():
        assert paths["tree (+decide=false)"]["plan_over_tree"] == 1.0
        assert all(r["steps"] == 10 for r in paths.values())
    rollouts = report["rollouts"]
    assert rollouts["episodes"] == 4 and rollouts["same_outcomes"] is True
    for how in ("serial", "local_2_workers", "ray_2_cpus"):
        assert rollouts[how]["episodes_per_s"] == pytest.approx(4 / rollouts[how]["wall_s"])
    assert rollouts["ratio_2_workers"] > 0 and rollouts["ray_over_local"] > 0
    assert report["memory"]["rollout"]["episodes"] == 2
    assert report["memory"]["rollout"]["peak_rss_mb"] > 100  # torch alone is more
    assert "training_skipped" in report["memory"]
    soaked = report["soak"]
    assert soaked["episodes"] == 5 and len(soaked["rss_mb"]) == 5
    assert soaked["rss_start_mb"] == soaked["rss_mb"][0] > 100
    assert sum(soaked["outcomes"].values()) == 5


def _soak_growth(episodes: int, policy: str, duration: float) -> dict:
    from mp_planner.bench.soak import soak

    result = soak(episodes, "intersection", policy, duration, progress=False)
    assert len(result["rss_mb"]) == episodes and sum(result["outcomes"].values()) == episodes
    assert result["growth_mb"] == pytest.approx(result["rss_end_mb"] - result["rss_start_mb"])
    return result


def test_a_short_soak_keeps_resident_memory_flat():
    """40 one-second episodes of mpc-cv in this process: growth within the 500-episode
    budget of 50 MB (a leak above 1.25 MB an episode fails it)."""
    result = _soak_growth(40, "mpc-cv", 1.0)
    assert result["growth_mb"] <= 50.0, result["rss_mb"]


@pytest.mark.slow
def test_a_500_episode_soak_grows_resident_memory_by_at_most_50_mb():
    result = _soak_growth(500, "mpc-multipath", 2.0)
    assert result["growth_mb"] <= 50.0, result["rss_mb"][::50]


@pytest.mark.slow
def test_the_compiled_network_predicts_what_the_eager_one_does(tmp_path):
    import torch

    from mp_planner.models.checkpoint import save_checkpoint
    from mp_planner.models.network import PredictionNet
    from tests.conftest import tiny_config

    mp = save_checkpoint(
        tmp_path / "mp.pt", PredictionNet(tiny_config(horizon=30), torch.zeros(4, 30, 2))
    )
    result = bench.prediction.bench_inference(str(mp), 2, options=("fp32", "compiled"))
    compiled = result["options"]["compiled"]
    assert compiled["compile_seconds"] > 0 and compiled["ms_per_scene"] > 0
    assert compiled["max_mean_diff_m"] < 1e-3 and compiled["max_prob_diff"] < 1e-4


def test_the_prediction_bench_times_a_second_checkpoint_beside_the_first(tmp_path):
    import torch

    from mp_planner.models.checkpoint import save_checkpoint
    from mp_planner.models.network import PredictionNet
    from tests.conftest import tiny_config

    def model(path, cover):
        net = PredictionNet(tiny_config(horizon=30, window_cover=cover), torch.zeros(4, 30, 2))
        return str(save_checkpoint(tmp_path / path, net))

    out = bench.prediction.bench_prediction(
        model("centred.pt", "centred"), 2, agents=(1, 20), compare=model("sweep.pt", "sweep")
    )
    compare = out["compare"]
    assert compare["window_cover"] == "sweep" and set(compare["agents"]) == {"1", "20"}
    assert out["1"]["windows"] == compare["agents"]["1"]["windows"] == 1  # the ego's own
    # spread highway traffic: edge-to-edge windows never take more rasters than the greedy cover
    assert 1 <= compare["agents"]["20"]["windows"] <= out["20"]["windows"]
    assert out["20"]["windows"] > 1  # the scenes do spread beyond one raster
    for r in compare["agents"].values():
        assert r["ms_per_scene"] > 0 and r["ratio"] > 0


def test_prediction_sampling_and_training_benches_on_a_dataset(tmp_path, dataset_dir):
    import torch

    from mp_planner.models.checkpoint import save_checkpoint
    from mp_planner.models.network import PredictionNet
    from tests.conftest import tiny_config

    mp = save_checkpoint(
        tmp_path / "mp.pt", PredictionNet(tiny_config(horizon=30), torch.zeros(4, 30, 2))
    )
    mp5 = save_checkpoint(tmp_path / "mp5.pt", PredictionNet(tiny_config(), torch.zeros(4, 5, 2)))
    cvae = save_checkpoint(tmp_path / "cvae.pt", PredictionNet(tiny_config(kind="cvae")))
    out = tmp_path / "bench.json"
    common = ["--quick", "--json", str(out), "--no-progress"]
    assert bench.main([*common, "--checkpoint", str(mp), "--only", "prediction"]) == 0
    report = json.loads(out.read_text())
    in_range = report["prediction"].pop("in_range")
    assert set(report["prediction"]) == {"1", "5", "10", "20", "40", "scaling"}
    assert all(r["ms_per_scene"] > 0 for k, r in report["prediction"].items() if k != "scaling")
    options = in_range["options"]
    assert set(options) == set(bench.prediction.QUICK_INFERENCE_OPTIONS)
    assert in_range["agents"] == 20
    assert options["fp32"]["max_mean_diff_m"] == 0 and options["fp32"]["ratio_to_fp32"] == 1
    assert all(o["ms_per_scene"] > 0 and o["max_mean_diff_m"] < 1.0 for o in options.values())
    assert bench.main([*common, "--checkpoint", str(mp), "--only", "width"]) == 0
    widths, made_by = (json.loads(out.read_text())[key] for key in ("width", "provenance"))
    # one run, one record of what made it: every section of the JSON shares it
    assert made_by["command"].startswith("python -m mp_planner.bench --quick --json OUT")
    assert made_by["torch"] and made_by["torch_cpu"] and made_by["date"][:2] == "20"
    assert set(widths) == {"16", "32"}
    assert widths["32"]["parameters"] > widths["16"]["parameters"]
    assert all(r["train_agent_samples_per_s"] > 0 for r in widths.values())
    assert all(r["predict_ms_20_in_range"] > 0 for r in widths.values())
    args = ["--data", str(dataset_dir), "--cvae", str(cvae), "--checkpoint", str(mp5)]
    assert bench.main([*common, *args, "--epoch", "--only", "sampling", "training"]) == 0
    report = json.loads(out.read_text())
    sampling = report["sampling"]
    assert sampling["samples"] > 0 and sampling["multipath_modes"] == 4
    # either the count that matches MultiPath or the largest count tried as a lower bound
    assert (sampling["cvae_samples_needed"] is None) == (sampling["ratio_above"] is not None)
    counts = sorted(int(c) for c in sampling["cvae_curve"])
    assert counts == list(bench.prediction.SAMPLE_COUNTS)
    curve = [sampling["cvae_curve"][str(c)] for c in counts]
    assert np.all(np.diff(curve) <= 1e-12)  # more samples never raise the minimum
    training = report["training"]
    assert training["1_process"]["agent_samples_per_s"] > 0
    assert training["2_process"]["agent_samples_per_s"] > 0
    assert training["ratio"] > 0 and training["in_process"]["agent_samples_per_s"] > 0
    assert report["memory"]["training_steps"]["peak_rss_mb"] > 100  # torch alone is more
    assert report["memory"]["training_epoch"]["peak_rss_mb"] > 100


def test_min_ade_curve_and_samples_to_match_closed_form():
    future = np.zeros((1, 3, 2))
    mask = np.ones((1, 3), bool)
    means = np.zeros((1, 4, 3, 2))
    means[0, :, :, 0] = np.array([4.0, 3.0, 1.0, 2.0])[:, None]  # ADE of each trajectory
    np.testing.assert_allclose(_min_ade_curve(means, future, mask, (1, 2, 3, 4)), [4, 3, 1, 1])
    counts = (1, 2, 4, 8)
    assert samples_to_match(counts, [4.0, 3.0, 2.0, 1.0], 5.0) == 1.0
    assert samples_to_match(counts, [4.0, 3.0, 2.0, 1.0], 2.5) == pytest.approx(np.sqrt(8))
    assert samples_to_match(counts, [4.0, 3.0, 2.0, 1.5], 1.0) is None


def test_cvae_alone_draws_a_chosen_number_of_samples(tmp_path):
    import torch

    from mp_planner.models.checkpoint import save_checkpoint
    from mp_planner.models.network import PredictionNet
    from mp_planner.predictors import make_predictor
    from tests.conftest import tiny_config

    mp = save_checkpoint(tmp_path / "mp.pt", PredictionNet(tiny_config(), torch.zeros(4, 5, 2)))
    with pytest.raises(ValueError, match="only a cvae"):
        make_predictor("multipath", checkpoint=mp, samples=8)


def test_the_deciding_bench_times_its_stages_beside_the_tree():
    from mp_planner.bench.planner import bench_deciding

    rows = bench_deciding("intersection", 4, "mpc-cv")
    assert set(rows) == {"deciding, PIQP", "tree (+decide=false)", "deciding, OSQP"}
    for name, r in rows.items():
        assert r["steps"] == 4 and 0 <= r["failed_steps"] <= 4
        assert 0 < r["solve_ms_median"] < r["plan_ms_median"] <= r["plan_ms_p99"]
        deciding = name != "tree (+decide=false)"
        # the occupancy and the search are parts of a deciding plan, and only of one
        assert ("search_ms_median" in r) == deciding
        if deciding:
            assert r["occupancy_ms_median"] + r["search_ms_median"] < r["plan_ms_median"]
    assert rows["tree (+decide=false)"]["plan_over_tree"] == 1.0
    # the same decision solved by OSQP: the gap to PIQP's plan is measured on every step
    assert rows["deciding, OSQP"]["position_gap_m_median"] >= 0.0


@pytest.mark.slow  # about 50 s: two collectors of the learned planner's env
def test_the_rl_section_alone_exits_after_writing_its_report(tmp_path):
    """A process whose last work was a multi-process collector exits: torchrl 0.14's
    weight-sync scheme, left to its ``__del__`` at interpreter exit, hung it (the report
    written, the process alive until killed)."""
    import subprocess
    import sys

    out = tmp_path / "rl.json"
    args = ["--quick", "--only", "rl", "--json", str(out), "--no-progress"]
    done = subprocess.run(
        [sys.executable, "-m", "mp_planner.bench", *args], timeout=300, capture_output=True
    )
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    assert json.loads(out.read_text())["rl"]["intersection"]["ratio"] > 0
