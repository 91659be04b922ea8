"""Training throughput: in-process steps of the shipped config, one process against
``torchrun`` with two, and what a wider scene CNN costs."""

from __future__ import annotations

import re
import sys
import tempfile
import time

import numpy as np

from mp_planner.bench.memory import run_job
from mp_planner.bench.prediction import _highway_scenes


def bench_training(checkpoint: str | None, steps: int, batch_size: int = 16) -> dict[str, float]:
    """Training steps (forward, backward, AdamW) of the shipped model's config on highway
    windows: agent samples/s and windows/s (the futures are zeros: timing only)."""
    import torch

    from mp_planner.data.windows import collate_windows, cover_windows, window_item
    from mp_planner.models.checkpoint import load_checkpoint
    from mp_planner.predictors.learned import CHECKPOINT_DIR, scene_agents
    from mp_planner.raster import Rasterizer
    from mp_planner.train import compute_loss

    net, _ = load_checkpoint(checkpoint or CHECKPOINT_DIR / "multipath.pt")
    cfg = net.config
    items, raster = [], None
    for scene in _highway_scenes(batch_size * 2):
        raster = raster or Rasterizer(scene.road_map, cfg.raster)
        for centre, members in cover_windows(
            scene.current_xy, cfg.window_half_extent, method=cfg.window_cover
        ):
            item = window_item(scene_agents(scene), scene.valid, members, centre, raster)
            item["future"] = np.zeros((len(members), cfg.horizon, 2), np.float32)
            item["future_valid"] = np.ones((len(members), cfg.horizon), bool)
            items.append(item)
    batches = [collate_windows(items[i : i + batch_size]) for i in range(0, len(items), batch_size)]
    batches = [b for b in batches if len(b["raster"]) == batch_size]
    net.train()
    optimizer = torch.optim.AdamW(net.parameters(), lr=1e-4)
    times, agents = [], []
    for i in range(steps + 2):
        batch = batches[i % len(batches)]
        start = time.perf_counter()
        loss = compute_loss(net, batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if i >= 2:  # the first steps warm up allocators
            times.append(time.perf_counter() - start)
            agents.append(len(batch["future"]))
    return {
        "agent_samples_per_s": float(sum(agents) / sum(times)),
        "windows_per_s": float(batch_size * len(times) / sum(times)),
        "agents_per_window": float(np.mean(agents) / batch_size),
        "batch_windows": batch_size,
    }


_RATE = re.compile(r"([0-9.]+) agent samples/s over (\d+) process")


def _train_args(data: str, out: str, steps: int | None) -> list[str]:
    """``mp_planner.train`` arguments: the shipped model's width, validation and checkpoints
    out of the way; ``steps`` optimizer steps, or one epoch."""
    length = ["--steps", str(steps)] if steps else ["--epochs", "1"]
    return [
        "--data",
        data,
        "--out",
        out,
        *length,
        "--batch-size",
        "16",
        "--config",
        '{"width": 16}',
        "--val-every",
        "1000000",
        "--checkpoint-every",
        "1000000",
        "--loader-workers",
        "0",
        "--no-progress",
    ]


def bench_training_scaling(data: str, steps: int, epoch: bool = False) -> dict[str, object]:
    """Training agent samples/s of one process against ``torchrun`` with two (same per-process
    batch of 16 windows, ``steps`` optimizer steps each; torchrun gives each process one
    thread), as the trainer reports them, with the single process's peak resident memory; with
    ``epoch``, also one whole epoch in one process."""
    torchrun = [sys.executable, "-m", "torch.distributed.run", "--nproc-per-node", "2"]
    out: dict[str, object] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for processes, launcher in ((1, None), (2, torchrun)):
            run = run_job(
                "mp_planner.train", _train_args(data, f"{tmp}/p{processes}.pt", steps), launcher
            )
            match = _RATE.search(run["output"])
            if match is None:
                raise RuntimeError(f"no throughput line in the trainer's output:\n{run['output']}")
            out[f"{processes}_process"] = {
                "agent_samples_per_s": float(match.group(1)),
                "steps": steps,
                "wall_s": run["wall_s"],
                **({"peak_rss_mb": run["peak_rss_mb"]} if "peak_rss_mb" in run else {}),
            }
        if epoch:
            run = run_job("mp_planner.train", _train_args(data, f"{tmp}/epoch.pt", None))
            out["epoch"] = {"peak_rss_mb": run["peak_rss_mb"], "wall_s": run["wall_s"]}
    out["ratio"] = out["2_process"]["agent_samples_per_s"] / out["1_process"]["agent_samples_per_s"]
    return out


def bench_width(
    checkpoint: str | None, steps: int, scenes: int, widths: tuple[int, ...] = (16, 32)
) -> dict[str, dict[str, float]]:
    """What a wider scene CNN costs on this CPU: for each ResNet width, the shipped model's
    config and anchors at that width (untrained: timing only), its parameter count, training
    agent samples/s (:func:`bench_training`) and closed-loop predict ms for 20 agents in range
    (:func:`~mp_planner.bench.prediction.bench_inference`, fp32, one thread)."""
    from dataclasses import replace

    from mp_planner.bench.prediction import bench_inference
    from mp_planner.models.checkpoint import load_checkpoint, save_checkpoint
    from mp_planner.models.network import PredictionNet, count_parameters
    from mp_planner.predictors.learned import CHECKPOINT_DIR

    shipped, _ = load_checkpoint(checkpoint or CHECKPOINT_DIR / "multipath.pt")
    anchors = getattr(shipped.head, "anchors", None)
    out = {}
    with tempfile.TemporaryDirectory() as tmp:
        for width in widths:
            net = PredictionNet(replace(shipped.config, width=width), anchors)
            path = save_checkpoint(f"{tmp}/w{width}.pt", net)
            predict = bench_inference(str(path), scenes, options=("fp32",))
            out[str(width)] = {
                "parameters": count_parameters(net),
                "train_agent_samples_per_s": bench_training(str(path), steps)[
                    "agent_samples_per_s"
                ],
                "predict_ms_20_in_range": predict["options"]["fp32"]["ms_per_scene"],
            }
    return out
