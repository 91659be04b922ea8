"""Training: a tiny model overfits, the CLI trains, checkpoints, resumes and evaluates."""

import json
import os
import re
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
import torch

from mp_planner.data.storage import load_dataset
from mp_planner.data.windows import SceneWindows, collate_windows
from mp_planner.models.checkpoint import load_checkpoint, save_checkpoint
from mp_planner.models.network import PredictionNet
from mp_planner.models.outputs import mixture
from mp_planner.train import compute_loss, lr_at
from mp_planner.train import main as train_main
from tests.conftest import TINY_MODEL, tiny_config


def test_lr_warms_up_then_decays_to_zero():
    assert lr_at(0, 100, 10, 1.0) == pytest.approx(0.1)
    assert lr_at(9, 100, 10, 1.0) == pytest.approx(1.0)
    assert lr_at(55, 100, 10, 1.0) == pytest.approx(0.5)
    assert lr_at(100, 100, 10, 1.0) == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("kind", ["multipath"])
def test_a_tiny_model_overfits_a_handful_of_samples(dataset_dir, kind):
    torch.manual_seed(0)
    ds = load_dataset(dataset_dir)
    config = tiny_config(kind=kind, num_modes=1 if kind.startswith("regression") else 4)
    windows = SceneWindows(ds, "train", config.raster, config.window_half_extent)
    batch = collate_windows([windows[i] for i in range(4)])
    anchors = None
    if config.uses_anchors:
        anchors = torch.from_numpy(windows.output_frame_futures()[:4].copy())
    net = PredictionNet(config, anchors)
    optimizer = torch.optim.Adam(net.parameters(), lr=3e-3)

    def error() -> float:
        net.eval()
        out = mixture(net, batch, torch.Generator().manual_seed(0))
        err = (out["means"] - batch["future"][:, None]).norm(dim=-1).mean(-1).min(-1).values
        net.train()
        return float(err.mean())

    before = error()
    threads = torch.get_num_threads()
    torch.set_num_threads(1)  # beside another test on 2 cores, two threads ran it 5× slower
    try:
        for _ in range(500):
            loss = compute_loss(net, batch)["loss"]
            optimizer.zero_grad()
            loss.backward()
            torch.nn.utils.clip_grad_norm_(net.parameters(), 10.0)
            optimizer.step()
    finally:
        torch.set_num_threads(threads)
    after = error()
    assert after < 0.2 * before and after < 0.15, (before, after)


def _train(dataset_dir, out, *extra):
    args = ["--data", str(dataset_dir), "--out", str(out), "--num-modes", "4"]
    args += ["--config", json.dumps(TINY_MODEL), "--batch-size", "4", "--warmup", "2"]
    args += ["--loader-workers", "0", "--no-progress", "--val-every", "3", *extra]
    assert train_main(args) == 0


@pytest.mark.parametrize("jitter", [(), ("--window-jitter", "1.5")], ids=["plain", "jittered"])
def test_resume_reaches_the_weights_of_an_uninterrupted_run(dataset_dir, tmp_path, jitter):
    _train(dataset_dir, tmp_path / "full.pt", "--steps", "6", *jitter)
    full, meta = load_checkpoint(tmp_path / "full.pt")
    assert meta["steps"] == 6 and len(meta["validation"]) == 2
    # the same run stopped after step 4 of 6 (mid-cosine), then resumed
    _train(dataset_dir, tmp_path / "resumed.pt", "--steps", "6", "--stop-at", "4", *jitter)
    first = load_checkpoint(tmp_path / "resumed.pt")[1]
    assert first["steps"] == 4 and first["train_seconds"] > 0.0
    _train(dataset_dir, tmp_path / "resumed.pt", "--steps", "6", "--resume", *jitter)
    resumed, meta_r = load_checkpoint(tmp_path / "resumed.pt")
    assert meta_r["steps"] == 6
    # the wall time of both parts: the second adds its own to the first's
    assert meta_r["train_seconds"] > first["train_seconds"]
    assert meta["train_seconds"] > 0.0 and meta["threads"] >= 1
    for key, value in full.state_dict().items():
        assert torch.allclose(resumed.state_dict()[key].float(), value.float(), atol=1e-6), key


def test_ctrl_c_writes_a_checkpoint_and_resume_reaches_the_uninterrupted_weights(
    dataset_dir, tmp_path
):
    """A real SIGINT to the trainer's process group (as a terminal's Ctrl-C, reaching the
    DataLoader worker too) once its first periodic checkpoint exists. The uninterrupted run
    and the resumed one load in-process (a worker's start-up costs about 15 s here): the
    batches do not depend on the loader's worker count."""
    steps = ["--steps", "40", "--checkpoint-every", "2"]
    _train(dataset_dir, tmp_path / "full.pt", *steps)
    out = tmp_path / "interrupted.pt"
    args = ["--data", str(dataset_dir), "--out", str(out), "--num-modes", "4"]
    args += ["--config", json.dumps(TINY_MODEL), "--batch-size", "4", "--warmup", "2"]
    args += ["--no-progress", "--val-every", "3", "--loader-workers", "1", *steps]
    proc = subprocess.Popen(
        [sys.executable, "-m", "mp_planner.train", *args],
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    deadline = time.monotonic() + 120
    while not out.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    stopped = int(re.search(r"interrupted at step (\d+)", err).group(1))
    assert 2 <= stopped < 40 and load_checkpoint(out)[1]["steps"] == stopped
    _train(dataset_dir, out, *steps, "--resume")
    full, resumed = load_checkpoint(tmp_path / "full.pt")[0], load_checkpoint(out)[0]
    for key, value in full.state_dict().items():
        assert torch.allclose(resumed.state_dict()[key].float(), value.float(), atol=1e-6), key


def test_resume_without_a_checkpoint_is_a_clear_error(dataset_dir, tmp_path, capsys):
    with pytest.raises(SystemExit) as err:
        train_main(["--data", str(dataset_dir), "--out", str(tmp_path / "no.pt"), "--resume"])
    assert err.value.code == 2
    assert "no checkpoint at" in capsys.readouterr().err


def test_evaluate_cli_reports_every_method(dataset_dir, tmp_path):
    from mp_planner.evaluate import main as evaluate_main

    _train(dataset_dir, tmp_path / "mp.pt", "--steps", "2")
    out = tmp_path / "eval.json"
    code = evaluate_main(
        [
            "--data",
            str(dataset_dir),
            "--checkpoint",
            str(tmp_path / "mp.pt"),
            "--linear",
            "--predictor",
            "cv",
            "--json",
            str(out),
            "--png-dir",
            str(tmp_path),
            "--no-progress",
            "--markdown",
            str(tmp_path / "table.md"),
            "--raw-sigma",
        ]
    )
    assert code == 0 and (tmp_path / "step_error.png").stat().st_size > 0
    assert (tmp_path / "start_reliability.png").stat().st_size > 0
    table = (tmp_path / "table.md").read_text().splitlines()
    assert len(table) == 2 + 3 * 2  # header, rule, 3 methods on merge and on the mean
    results = json.loads(out.read_text())["methods"]
    assert set(results) == {"multipath (mp)", "linear", "cv"}
    assert results["multipath (mp)"]["predictor"] == "multipath"
    # outside the working directory and the repository: a name and a content hash
    assert results["multipath (mp)"]["checkpoint"].startswith("mp.pt (sha256 ")
    assert results["cv"]["predictor"] == "cv" and results["cv"]["checkpoint"] is None
    assert results["multipath (mp)"]["training"]["steps"] == 2 and results["cv"]["training"] is None
    assert "multipath (mp) (raw Σ)" not in results  # no fitted scale: nothing to compare
    mp = results["multipath (mp)"]["per_scenario"]["merge"]
    assert mp["ll"] is not None and mp["min_ade_5"] is None  # K = 4 < 5: the cell stays empty
    assert results["linear"]["per_scenario"]["merge"]["ll"] is None  # no Σ, no likelihood
    counts = {name: r["pooled"]["count"] for name, r in results.items()}
    assert len(set(counts.values())) == 1 and counts["cv"] > 0  # every method saw every sample
    step = results["cv"]["step_error"]["merge"]
    assert len(step) == 5 and np.all(np.diff(step) > 0)  # cv error grows with the look-ahead
    # T = 5 steps (1 s) reaches the 1 s start only; merge has no priority road
    motion = results["cv"]["motion"]["merge"]
    assert list(motion["starts"]) == ["1s"] and motion["priority_slowing"] is None
    starts = motion["starts"]["1s"]
    assert sum(b["count"] for b in starts["bins"]) == starts["count"]


def test_evaluations_run_apart_are_tabulated_together(dataset_dir, tmp_path, capsys):
    from mp_planner.evaluate import main as evaluate_main

    common = ["--data", str(dataset_dir), "--no-progress"]
    first, second = tmp_path / "cv.json", tmp_path / "both.json"
    assert evaluate_main([*common, "--predictor", "cv", "--json", str(first)]) == 0
    # the tiny data's 1 s horizon is too short to plan in: said, and left out
    assert "plan divergence left out: the planner plans 15 steps" in capsys.readouterr().err
    args = [*common, "--linear", "--include", str(first), "--json", str(second)]
    assert evaluate_main([*args, "--markdown", str(tmp_path / "t.md")]) == 0
    together = json.loads(second.read_text())["methods"]
    alone = json.loads(first.read_text())["methods"]
    assert list(together) == ["cv", "linear"] and together["cv"] == alone["cv"]
    assert "| merge | cv |" in (tmp_path / "t.md").read_text()
    capsys.readouterr()
    other = tmp_path / "other.json"  # the same method on another dataset: other samples
    alone["cv"]["pooled"]["count"] += 1
    other.write_text(json.dumps({**json.loads(first.read_text()), "methods": alone}))
    for argv, message in (
        ([*common, "--linear", "--include", str(other)], "evaluated on different samples"),
        ([*common, "--predictor", "cv", "--include", str(first)], "method 'cv' is already"),
        ([*common, "--linear", "--max-scenes", "1", "--include", str(first)], "max_scenes None"),
        ([*common, "--linear", "--include", str(tmp_path / "none.json")], "not a readable"),
    ):
        with pytest.raises(SystemExit) as err:
            evaluate_main(argv)
        assert err.value.code == 2 and message in capsys.readouterr().err, argv


def test_online_training_runs_steps_from_a_collector(dataset_dir, tmp_path):
    _train(
        dataset_dir,
        tmp_path / "online.pt",
        "--online",
        "--scenarios",
        "merge",
        "--frames",
        "10",
        "--steps",
        "3",
        "--min-buffer",
        "4",
    )
    _, meta = load_checkpoint(tmp_path / "online.pt")
    assert meta["online"] is True and meta["steps"] == 3


def test_torchrun_trains_with_two_processes(dataset_dir, tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    torchrun = str(Path(sys.executable).parent / "torchrun")
    out = tmp_path / "ddp.pt"
    cmd = [
        torchrun,
        "--standalone",
        "--nproc-per-node",
        "2",
        "-m",
        "mp_planner.train",
        "--data",
        str(dataset_dir),
        "--out",
        str(out),
        "--num-modes",
        "4",
        "--config",
        json.dumps(TINY_MODEL),
        "--batch-size",
        "2",
        "--steps",
        "3",
        "--loader-workers",
        "0",
        "--no-progress",
    ]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:]
    _, meta = load_checkpoint(out)
    assert meta["world_size"] == 2 and meta["steps"] == 3


def test_export_writes_the_final_weights_without_optimizer_state(dataset_dir, tmp_path):
    from mp_planner.models.checkpoint import read_checkpoint

    _train(dataset_dir, tmp_path / "run.pt", "--steps", "2", "--export", str(tmp_path / "ship.pt"))
    run, ship = read_checkpoint(tmp_path / "run.pt"), read_checkpoint(tmp_path / "ship.pt")
    assert "training_state" in run and "training_state" not in ship
    assert ship["meta"] == run["meta"] and ship["meta"]["steps"] == 2
    for key, value in run["state_dict"].items():
        assert torch.equal(ship["state_dict"][key], value), key


def test_patience_stops_after_validations_without_improvement_and_exports_the_best(
    dataset_dir, tmp_path, monkeypatch
):
    import mp_planner.train as train

    scripted = iter([1.0, 0.8, 0.9, 0.85, 0.7, 0.6])  # best at the 2nd validation (step 6)
    monkeypatch.setattr(
        train,
        "quick_validation",
        lambda net, batches: {"val_loss": 0.0, "val_ade": 0.0, "val_min_ade_5": next(scripted)},
    )
    ship = tmp_path / "best.pt"
    _train(
        dataset_dir, tmp_path / "run.pt", "--steps", "30", "--patience", "2", "--export", str(ship)
    )
    run, best = load_checkpoint(tmp_path / "run.pt"), load_checkpoint(ship)
    assert run[1]["steps"] == 12  # stopped at the 4th validation, 2 after the best
    assert best[1]["steps"] == 6 and [r["step"] for r in best[1]["validation"]] == [3, 6]
    assert any(not torch.equal(best[0].state_dict()[k], v) for k, v in run[0].state_dict().items())


def test_resume_with_other_quotas_is_refused(dataset_dir, tmp_path, capsys):
    _train(dataset_dir, tmp_path / "run.pt", "--steps", "2", "--quotas", "data")
    with pytest.raises(SystemExit) as err:
        _train(dataset_dir, tmp_path / "run.pt", "--steps", "4", "--resume")
    assert err.value.code == 2
    assert "was trained with --quotas 'data'" in capsys.readouterr().err


def test_init_fine_tunes_from_a_model_with_a_fresh_schedule_and_jittered_windows(
    dataset_dir, tmp_path, capsys
):
    _train(dataset_dir, tmp_path / "base.pt", "--steps", "3")
    base, _ = load_checkpoint(tmp_path / "base.pt")
    tuned_args = ("--steps", "2", "--init", str(tmp_path / "base.pt"), "--window-jitter", "2.0")
    # --init keeps the model's config and anchors: the shared helper's --config is refused
    with pytest.raises(SystemExit) as err:
        _train(dataset_dir, tmp_path / "tuned.pt", *tuned_args)
    assert err.value.code == 2 and "keeps its own config and anchors" in capsys.readouterr().err
    args = ["--data", str(dataset_dir), "--out", str(tmp_path / "tuned.pt"), "--batch-size", "4"]
    args += ["--loader-workers", "0", "--no-progress", "--val-every", "3", "--warmup", "1"]
    assert train_main([*args, *tuned_args]) == 0
    tuned, meta = load_checkpoint(tmp_path / "tuned.pt")
    assert meta["steps"] == 2 and meta["total_steps"] == 2  # its own schedule, from step 0
    assert meta["init"].startswith("base.pt (sha256 ") and meta["window_jitter"] == 2.0
    assert tuned.config == base.config
    assert torch.equal(tuned.state_dict()["head.anchors"], base.state_dict()["head.anchors"])
    moved = [k for k, v in base.state_dict().items() if not torch.equal(tuned.state_dict()[k], v)]
    assert moved  # trained on from the base's weights
    # a resumed run must keep its jitter, and --init does not mix with --resume
    with pytest.raises(SystemExit):
        train_main([*args, "--steps", "4", "--resume"])
    assert "was trained with --window-jitter 2.0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train_main([*args, *tuned_args, "--resume"])
    assert "pick one" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train_main([*args, "--steps", "2", "--init", str(tmp_path / "none.pt")])
    assert "--init: no checkpoint at" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # an ablation flag would be silently ignored
        train_main([*args, *tuned_args, "--no-road-context"])
    assert "(drop --no-road-context)" in capsys.readouterr().err
    with pytest.raises(SystemExit):  # a resumed run keeps its seed: the offsets come from it
        train_main([*args, "--steps", "4", "--resume", "--window-jitter", "2.0", "--seed", "1"])
    assert "was trained with --seed 0" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        train_main([*args, *tuned_args[:-1], "24"])  # the tiny model's half side is 24 m
    assert "--window-jitter 24.0 m: must be smaller than the window half side, 24.0 m" in (
        capsys.readouterr().err
    )
    with pytest.raises(SystemExit):
        train_main([*args, "--online", "--steps", "2", "--window-jitter", "1"])
    assert "--online has none to move" in capsys.readouterr().err


def test_init_from_a_model_of_another_history_is_refused(dataset_dir, tmp_path, capsys):
    short = PredictionNet(tiny_config(history=3), torch.randn(4, 5, 2))
    path = save_checkpoint(tmp_path / "h3.pt", short)
    args = ["--data", str(dataset_dir), "--out", str(tmp_path / "run.pt"), "--steps", "2"]
    with pytest.raises(SystemExit):
        train_main([*args, "--init", str(path), "--no-progress", "--loader-workers", "0"])
    assert "the model reads H = 3 past steps, the data has 5" in capsys.readouterr().err


def test_bad_quotas_name_the_scenarios_that_have_windows(dataset_dir, tmp_path, capsys):
    with pytest.raises(SystemExit):
        _train(dataset_dir, tmp_path / "run.pt", "--steps", "2", "--quotas", "highway=1")
    assert "scenarios with train windows: merge" in capsys.readouterr().err
