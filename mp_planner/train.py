"""Training of the prediction models: ``python -m mp_planner.train --model multipath --data DIR
--out CKPT``.

Offline, batches of scene windows (:mod:`mp_planner.data.windows`) are drawn from a dataset's
train split in a seeded order, each scenario in its quota of every epoch (``--quotas``, equal
shares by default: :mod:`mp_planner.data.quotas`). ``--patience`` stops once validation has
stopped improving and keeps the best model in ``--export``. The learning rate warms up
linearly, then decays with a cosine to zero (as the paper). Every ``--checkpoint-every`` steps
and at the end a checkpoint is written atomically to ``--out`` with the optimizer state, the
step and the RNG state, so that ``--resume`` continues where it stopped and reaches the same
weights as an uninterrupted run with the same seed.

Data-parallel training: ``torchrun --nproc-per-node 2 -m mp_planner.train ...`` (gloo on CPU):
each process takes every world-th batch of the shared permutation, gradients are averaged by
``DistributedDataParallel``, and rank 0 validates and writes the checkpoint.

Online (``--online``), TorchRL collectors drive the scenarios in a background thread and every
finished episode is labelled and its windows are added to a TorchRL ``ReplayBuffer``, which
the trainer samples from while collection goes on (:mod:`mp_planner.online`).
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import sys
import threading
import time
from dataclasses import fields, replace
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from mp_planner.cli import (
    json_object,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
    scenario_names,
)
from mp_planner.data.quotas import parse_quotas, quota_batches
from mp_planner.io import recorded_path
from mp_planner.models import MODEL_KINDS
from mp_planner.models.checkpoint import (
    CheckpointError,
    float32_weights,
    read_checkpoint,
    save_checkpoint,
)
from mp_planner.models.config import ModelConfig
from mp_planner.models.kinds import get_kind
from mp_planner.models.losses import ASSIGNMENTS
from mp_planner.models.network import PredictionNet, count_parameters
from mp_planner.models.outputs import mixture


def lr_at(step: int, total: int, warmup: int, base: float) -> float:
    """Linear warm-up over ``warmup`` steps, then cosine decay to 0 at ``total``."""
    if step < warmup:
        return base * (step + 1) / warmup
    progress = (step - warmup) / max(1, total - warmup)
    return base * 0.5 * (1.0 + math.cos(math.pi * min(1.0, progress)))


def compute_loss(
    net: PredictionNet, batch: dict[str, torch.Tensor], assignment: str = "hard"
) -> dict[str, torch.Tensor]:
    """The loss of the model's kind on a collated batch (:mod:`mp_planner.models.kinds`)."""
    module = net.module if hasattr(net, "module") else net
    return get_kind(module.config.kind).loss(net, batch, assignment)


@torch.no_grad()
def quick_validation(net: PredictionNet, batches) -> dict[str, float]:
    """Loss, ADE and minADE_5 (m) over ``batches`` of validation windows."""
    from mp_planner.metrics.prediction import sample_metrics

    was_training = net.training
    net.eval()
    losses, ade, min_ade = [], [], []
    generator = torch.Generator().manual_seed(0)
    for batch in batches:
        losses.append(float(compute_loss(net, batch)["loss"]) * len(batch["future"]))
        out = mixture(net, batch, generator)
        m = sample_metrics(
            out["probs"].numpy(),
            out["means"].numpy(),
            out["covariances"].numpy(),
            batch["future"].numpy(),
            batch["future_valid"].numpy(),
        )
        ade.append(m["ade"])
        min_ade.append(m["min_ade_5"] if net.config.num_modes >= 5 else m["ade"])
    net.train(was_training)
    n = sum(len(a) for a in ade)
    return {
        "val_loss": sum(losses) / max(n, 1),
        "val_ade": float(np.concatenate(ade).mean()) if n else float("nan"),
        "val_min_ade_5": float(np.concatenate(min_ade).mean()) if n else float("nan"),
    }


def best_validation(history: list[dict]) -> dict | None:
    """The record of ``history`` with the lowest validation minADE_5 (the first of equals)."""
    return min(history, key=lambda r: r["val_min_ade_5"], default=None)


class StopRequest:
    """Turns the first Ctrl-C (SIGINT) into a request to stop at the next step boundary, where
    the checkpoint is consistent (weights, optimizer, step and RNG of one and the same step); a
    second Ctrl-C interrupts at once (no checkpoint: the last periodic one stays). Restores
    the previous handler on exit.

    Args:
        enabled: False leaves SIGINT alone (under torchrun, where ranks would stop at
            different steps; also off outside the main thread, which cannot set handlers).
    """

    def __init__(self, enabled: bool = True) -> None:
        self.enabled = enabled and threading.current_thread() is threading.main_thread()
        self.requested = False
        self._previous = None

    def _handle(self, signum, frame) -> None:
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True
        tqdm.write("Ctrl-C: stopping after this step (press again to quit without a checkpoint)")

    def __enter__(self) -> StopRequest:
        if self.enabled:
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def __exit__(self, *exc) -> None:
        if self.enabled:
            signal.signal(signal.SIGINT, self._previous)


def _ignore_sigint(worker_id: int) -> None:
    """DataLoader worker init: a terminal's Ctrl-C reaches the whole process group; the
    workers leave it to the main process (which stops at a step boundary)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def epoch_batches(num_items: int, batch_size: int, seed: int, epoch: int) -> list[list[int]]:
    """The seeded batches of one epoch (the last partial batch is dropped)."""
    perm = torch.randperm(
        num_items, generator=torch.Generator().manual_seed(seed * 100_003 + epoch)
    )
    usable = (num_items // batch_size) * batch_size
    return perm[:usable].reshape(-1, batch_size).tolist()


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.train",
        description="Train a prediction model (MultiPath or a baseline) on a dataset built by "
        "`python -m mp_planner.data build`, or online inside TorchRL collectors (--online). "
        "Writes a checkpoint (config, anchors, weights, optimizer state) to --out.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--model", choices=MODEL_KINDS, default="multipath")
    parser.add_argument("--data", help="dataset directory (offline training; validation data)")
    parser.add_argument("--out", required=True, help="checkpoint file to write")
    parser.add_argument("--resume", action="store_true", help="continue from --out")
    parser.add_argument(
        "--init",
        default=None,
        metavar="CKPT",
        help="start from this checkpoint's weights and model config (fine-tuning: a fresh "
        "optimizer and schedule)",
    )
    parser.add_argument(
        "--export",
        default=None,
        help="also write the final model without optimizer state here (what ships)",
    )
    parser.add_argument(
        "--num-modes", type=positive_int, default=None, help="K (default: 16; 1 for regression)"
    )
    parser.add_argument(
        "--anchors",
        default=None,
        help="anchors file (python -m mp_planner.anchors); default: k-means on "
        "the train split's futures",
    )
    parser.add_argument(
        "--steps",
        type=positive_int,
        default=None,
        help="optimizer steps (default: --epochs over the train split)",
    )
    parser.add_argument("--epochs", type=positive_int, default=2)
    parser.add_argument(
        "--stop-at",
        type=positive_int,
        default=None,
        help="leave after this step with a resumable checkpoint (jobs with a time limit); "
        "--resume continues the same schedule",
    )
    parser.add_argument(
        "--quotas",
        default="equal",
        help="each scenario's share of the training windows: 'equal', 'data' (the train "
        "split's own mix) or weights such as 'highway=2,merge=2,intersection=1,roundabout=1'",
    )
    parser.add_argument(
        "--patience",
        type=positive_int,
        default=None,
        help="stop once validation minADE_5 has not improved for this many validations; "
        "--export then holds the best model (written at each improvement)",
    )
    parser.add_argument("--batch-size", type=positive_int, default=16, help="windows per batch")
    parser.add_argument(
        "--window-jitter",
        type=non_negative_float,
        default=0.0,
        metavar="METRES",
        help="move each training window's raster centre by a seeded offset within ± this "
        "(augmentation: the highway's windows otherwise always sit on lane centres)",
    )
    parser.add_argument("--lr", type=positive_float, default=1e-3)
    parser.add_argument("--warmup", type=non_negative_int, default=200, help="LR warm-up steps")
    parser.add_argument("--weight-decay", type=non_negative_float, default=1e-4)
    parser.add_argument("--assignment", choices=ASSIGNMENTS, default="hard")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--checkpoint-every", type=positive_int, default=500)
    parser.add_argument("--val-every", type=positive_int, default=500)
    parser.add_argument("--val-windows", type=positive_int, default=256)
    parser.add_argument(
        "--loader-workers",
        type=non_negative_int,
        default=1,
        help="DataLoader worker processes drawing rasters",
    )
    parser.add_argument(
        "--no-heading-normalization",
        action="store_true",
        help="ablation: crops and outputs stay world-aligned",
    )
    parser.add_argument(
        "--no-road-context", action="store_true", help="ablation: the road channels are zeroed"
    )
    parser.add_argument(
        "--config",
        type=json_object,
        default={},
        help="other ModelConfig fields as JSON, e.g. '{\"width\": 16}'",
    )
    online = parser.add_argument_group("online training inside TorchRL collectors")
    online.add_argument("--online", action="store_true")
    online.add_argument(
        "--scenarios",
        type=scenario_names,
        default="intersection,roundabout,highway,merge",
        help="comma-separated scenario names, or 'all'",
    )
    online.add_argument(
        "--frames",
        type=positive_int,
        default=20_000,
        help="environment frames to collect per scenario",
    )
    online.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="collector workers per scenario (MultiSyncCollector when > 1)",
    )
    online.add_argument(
        "--buffer", type=positive_int, default=20_000, help="replay buffer capacity, windows"
    )
    online.add_argument(
        "--min-buffer",
        type=positive_int,
        default=64,
        help="windows collected before the first step",
    )
    parser.add_argument("--no-progress", action="store_true")
    return parser


def make_config(args, horizon: int, history: int) -> ModelConfig:
    """The ModelConfig of the command line (``--config`` JSON over the defaults).

    Raises:
        ValueError: an unknown ``--config`` key or a bad value, named.
    """
    k = args.num_modes or get_kind(args.model).default_modes
    extra = dict(args.config)
    known = {f.name for f in fields(ModelConfig)}
    if set(extra) - known:
        raise ValueError(
            f"unknown --config key(s) {sorted(set(extra) - known)}; known: {sorted(known)}"
        )
    if isinstance(extra.get("raster"), dict):
        from mp_planner.raster import RasterConfig

        try:
            extra["raster"] = RasterConfig(**extra["raster"])
        except (TypeError, ValueError) as err:
            raise ValueError(f"--config raster: {err}") from None
    try:
        config = ModelConfig(
            kind=args.model,
            num_modes=k,
            horizon=horizon,
            history=history,
            heading_normalization=not args.no_heading_normalization,
            road_context=not args.no_road_context,
        )
        return replace(config, **extra) if extra else config
    except (TypeError, ValueError) as err:
        raise ValueError(f"--config: {err}") from None


def _distributed() -> tuple[int, int]:
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world > 1:
        import torch.distributed as dist

        if not dist.is_initialized():
            dist.init_process_group("gloo")
        return dist.get_rank(), world
    return 0, 1


def _start_checkpoint(args, parser, flag: str, path) -> dict:
    """The checkpoint a run starts from (``--resume``'s or ``--init``'s), read and checked
    against ``--model`` and ``--num-modes``; argparse's exit naming ``flag`` otherwise."""
    if not Path(path).exists():
        parser.error(f"{flag}: no checkpoint at {path}")
    try:
        payload = read_checkpoint(path)
    except CheckpointError as err:
        parser.error(f"{flag}: {err}")
    config = payload["config"]
    if config.kind != args.model:
        parser.error(f"{flag}: {path} holds a {config.kind} model, not {args.model}")
    if args.num_modes is not None and args.num_modes != config.num_modes:
        parser.error(
            f"{flag}: {path} has K = {config.num_modes} modes, not --num-modes {args.num_modes}"
        )
    return payload


def _resumed(args, parser) -> dict | None:
    """The checkpoint ``--resume`` continues, checked against the command line (None without
    ``--resume``)."""
    if not args.resume:
        return None
    payload = _start_checkpoint(args, parser, "--resume", args.out)
    saved = payload["config"].to_dict()
    for key, value in args.config.items():  # a resumed model keeps its own config
        have = saved.get(key)
        if isinstance(value, dict) and isinstance(have, dict):  # e.g. some raster fields
            have = {k: have.get(k) for k in value}
        if key in saved and have != value:
            parser.error(f"--resume: {args.out} has {key} = {have!r}, not {value!r}")
    saved_quotas = payload["meta"].get("quotas", "data")  # older runs: the data's mix
    if saved_quotas != args.quotas:
        parser.error(f"--resume: {args.out} was trained with --quotas {saved_quotas!r}")
    saved_jitter = payload["meta"].get("window_jitter", 0.0)
    if saved_jitter != args.window_jitter:
        parser.error(f"--resume: {args.out} was trained with --window-jitter {saved_jitter}")
    saved_seed = payload["meta"].get("seed", args.seed)  # the windows' offsets and order
    if saved_seed != args.seed:
        parser.error(f"--resume: {args.out} was trained with --seed {saved_seed}")
    if payload.get("training_state") is None:
        parser.error(f"--resume: {args.out} holds no training state (a final export?)")
    return payload


def _quota_shares(args, parser, train_set) -> dict[int, float] | None:
    """Scenario index -> share of each epoch's windows (None: the data's own mix)."""
    window_scenarios = train_set.window_scenarios
    present = [n for i, n in enumerate(train_set.scenarios) if (window_scenarios == i).any()]
    try:
        quotas = parse_quotas(args.quotas, present)
    except ValueError as err:
        parser.error(f"--quotas: {err} (scenarios with train windows: {', '.join(present)})")
    if quotas is None:
        return None
    return {train_set.scenarios.index(n): q for n, q in quotas.items()}


def _initial(args, parser) -> dict | None:
    """The checkpoint ``--init`` starts from, checked against the command line (None
    without ``--init``)."""
    if args.init is None:
        return None
    payload = _start_checkpoint(args, parser, "--init", args.init)
    shaping = {
        "--config": bool(args.config),
        "--anchors": bool(args.anchors),
        "--no-heading-normalization": args.no_heading_normalization,
        "--no-road-context": args.no_road_context,
    }
    given = [flag for flag, on in shaping.items() if on]
    if given:
        parser.error(
            f"--init: the model keeps its own config and anchors (drop {', '.join(given)})"
        )
    return payload


def _initial_anchors(args, parser, config, train_set, start_weights) -> torch.Tensor | None:
    """The anchors [K, T, 2] the model starts with: those of the resumed or ``--init``
    checkpoint, ``--anchors``, or k-means on the train split (per unit of speed for
    speed-scaled anchors)."""
    if not config.uses_anchors:
        return None
    if start_weights is not None:
        return start_weights["head.anchors"]
    if args.anchors:
        from mp_planner.anchors import load_anchors

        try:
            values, info = load_anchors(args.anchors)
        except (FileNotFoundError, ValueError) as err:
            parser.error(f"--anchors: {err}")
        per_speed = config.anchor_min_speed if config.anchor_speed_scale else None
        if info.get("speed_scale") != per_speed:
            parser.error(
                f"--anchors {args.anchors} were fitted with --speed-scale "
                f"{info.get('speed_scale')}, the model needs {per_speed} (its "
                "anchor_speed_scale and anchor_min_speed)"
            )
        if values.shape[:2] != (config.num_modes, config.horizon):
            parser.error(
                f"--anchors {args.anchors} holds K, T = {values.shape[:2]}, the model needs "
                f"{(config.num_modes, config.horizon)} (--num-modes, the data's horizon)"
            )
        return torch.from_numpy(np.asarray(values)).float()
    from mp_planner.anchors import kmeans, speed_scales

    if train_set is None:
        parser.error("online training of multipath needs --anchors or --data to fit them")
    futures = train_set.output_frame_futures()
    if config.anchor_speed_scale:  # anchors per unit of speed: fit the futures / s
        scales = speed_scales(train_set.current_speeds(), config.anchor_min_speed)
        futures = futures / scales[:, None, None]
    if len(futures) < config.num_modes:
        parser.error(f"{len(futures)} complete train futures, fewer than K = {config.num_modes}")
    return torch.from_numpy(kmeans(futures, config.num_modes, seed=args.seed)).float()


class Trainer:
    """One training run: :meth:`setup` (data, model, optimizer, the resumed state), then
    :meth:`run` — :meth:`step` per batch, :meth:`validate` and :meth:`checkpoint` on their
    schedules. Exits with argparse's message (code 2) on a bad command line or data."""

    def __init__(self, args, parser) -> None:
        self.args, self.parser = args, parser

    def setup(self) -> Trainer:
        args, parser = self.args, self.parser
        if not args.online and not args.data:
            parser.error("offline training needs --data DIR (or pass --online)")
        if args.init and args.resume:
            parser.error("--init starts a new run from a model, --resume continues one: pick one")
        if args.online and args.window_jitter:
            parser.error("--window-jitter moves the windows of --data; --online has none to move")
        self.rank, self.world = _distributed()
        torch.manual_seed(args.seed)
        np.random.seed(args.seed)

        from mp_planner.data.storage import DatasetError, load_dataset
        from mp_planner.data.windows import SceneWindows, collate_windows

        self.dataset = None
        if args.data:
            try:
                self.dataset = load_dataset(args.data)
            except (FileNotFoundError, DatasetError) as err:
                parser.error(str(err))
        horizon = self.dataset.meta["horizon"] if self.dataset else 30
        history = self.dataset.meta["history"] if self.dataset else 5
        resumed = _resumed(args, parser)
        initial = _initial(args, parser)
        if resumed is not None:
            config = resumed["config"]
        elif initial is not None:
            config = initial["config"]
        else:
            try:
                config = make_config(args, horizon, history)
            except ValueError as err:
                parser.error(str(err))
        if self.dataset and config.horizon != horizon:
            parser.error(f"model horizon {config.horizon} differs from the data's T = {horizon}")
        if self.dataset and config.history != history:
            parser.error(f"the model reads H = {config.history} past steps, the data has {history}")
        if not 0.0 <= args.window_jitter < config.window_half_extent:
            parser.error(
                f"--window-jitter {args.window_jitter} m: must be smaller than the window half "
                f"side, {config.window_half_extent} m"
            )
        self.config = config

        self.train_set = val_set = None
        if self.dataset:
            windows = (config.raster, config.window_half_extent, config.heading_normalization)
            self.train_set = SceneWindows(
                self.dataset,
                "train",
                *windows,
                jitter=args.window_jitter,
                seed=args.seed,
                cover=config.window_cover,
            )
            if "val" in self.dataset.splits and len(self.dataset.split("val").samples):
                val_set = SceneWindows(self.dataset, "val", *windows, cover=config.window_cover)
        self.shares = _quota_shares(args, parser, self.train_set) if self.train_set else None
        # each window's scenario, for the quota plan of every epoch (computed once)
        self.window_scenarios = self.train_set.window_scenarios if self.train_set else None

        start = resumed or initial
        start_weights = float32_weights(start) if start is not None else None
        anchors = _initial_anchors(args, parser, config, self.train_set, start_weights)
        self.net = PredictionNet(config, anchors)
        if start_weights is not None:
            self.net.load_state_dict(start_weights)
        self.model = self.net
        if self.world > 1:
            self.model = torch.nn.parallel.DistributedDataParallel(self.net)
        self.optimizer = torch.optim.AdamW(
            self.net.parameters(), lr=args.lr, weight_decay=args.weight_decay
        )

        self.source = None
        if args.online:
            from mp_planner.online import OnlineWindows

            self.source = OnlineWindows(
                scenarios=args.scenarios,
                frames=args.frames,
                workers=args.workers,
                config=config,
                capacity=args.buffer,
                seed=args.seed,
                progress=not args.no_progress and self.rank == 0,
            )
            self.total = args.steps or 1000
            self.batches_per_epoch = self.total
        else:
            if self.train_set is None or len(self.train_set) < args.batch_size * self.world:
                parser.error(
                    f"the train split has {len(self.train_set)} windows, fewer than one batch "
                    "per process"
                )
            self.batches_per_epoch = len(self.train_set) // (args.batch_size * self.world)
            self.total = args.steps or args.epochs * self.batches_per_epoch

        self.step_count, self.history = 0, []
        # wall seconds of the run so far, summed over its resumes (None: it began before the
        # checkpoints recorded them); the clock of this process starts in run()
        self.seconds_before: float | None = 0.0
        self.run_started: float | None = None
        self.run_ended: float | None = None  # set once training stops: every file agrees
        if resumed is not None:
            state = resumed["training_state"]
            self.optimizer.load_state_dict(state["optimizer"])
            self.step_count = int(state["step"])
            self.total = int(state["total"])
            torch.set_rng_state(state["torch_rng"])
            self.history = list(resumed["meta"].get("validation", []))
            self.seconds_before = resumed["meta"].get("train_seconds")

        self.val_batches = []
        if val_set is not None:
            n = min(args.val_windows, len(val_set))
            idx = np.linspace(0, len(val_set) - 1, n).astype(int)
            self.val_batches = [
                collate_windows([val_set[i] for i in chunk])
                for chunk in np.array_split(idx, max(1, len(idx) // args.batch_size))
            ]
        return self

    def meta(self) -> dict:
        """What a checkpoint records of the run."""
        args, dataset = self.args, self.dataset
        return {
            "model": self.config.kind,
            "data": recorded_path(args.data) if args.data else None,
            "data_meta": {
                k: dataset.meta[k]
                for k in ("counts", "seed", "episodes", "dt")
                if dataset and k in dataset.meta
            },
            "steps": self.step_count,
            "total_steps": self.total,
            "batch_size": args.batch_size,
            "world_size": self.world,
            "lr": args.lr,
            "seed": args.seed,
            "online": bool(args.online),
            "assignment": args.assignment,
            "quotas": args.quotas,
            "window_jitter": args.window_jitter,
            "init": recorded_path(args.init) if args.init else None,
            "validation": self.history,
            "train_seconds": self.train_seconds(),
            "threads": torch.get_num_threads(),
            "parameters": count_parameters(self.net),
            "versions": {"torch": torch.__version__},
        }

    def train_seconds(self) -> float | None:
        """Wall seconds spent training (steps and validations) over every resume, or None
        when an earlier part of the run did not record its own."""
        if self.seconds_before is None:
            return None
        now = self.run_ended if self.run_ended is not None else time.perf_counter()
        running = 0.0 if self.run_started is None else now - self.run_started
        return round(self.seconds_before + running, 1)

    def checkpoint(self) -> None:
        """Weights, optimizer, step and RNG of this step to ``--out`` (rank 0 only)."""
        if self.rank != 0:
            return
        training_state = {
            "optimizer": self.optimizer.state_dict(),
            "step": self.step_count,
            "total": self.total,
            "torch_rng": torch.get_rng_state(),
        }
        save_checkpoint(self.args.out, self.net, self.meta(), training_state)

    def batches(self):
        """Training batches from the current step on: the online buffer's, or each epoch's
        seeded plan (quotas or one permutation), this rank's share."""
        if self.source is not None:
            yield from self.source.batches(self.args.batch_size, self.args.min_buffer)
            return
        from torch.utils.data import DataLoader

        from mp_planner.data.windows import collate_windows

        args, per_epoch = self.args, self.batches_per_epoch
        s = self.step_count
        while True:
            epoch, within = divmod(s, per_epoch)
            if self.shares is None:
                plan = epoch_batches(len(self.train_set), args.batch_size, args.seed, epoch)
            else:
                plan = quota_batches(
                    self.window_scenarios,
                    self.shares,
                    args.batch_size,
                    per_epoch * self.world,
                    args.seed,
                    epoch,
                )
            plan = plan[self.rank :: self.world][:per_epoch][within:]
            self.train_set.set_epoch(epoch)  # the jittered windows of this epoch
            loader = DataLoader(
                self.train_set,
                batch_sampler=plan,
                collate_fn=collate_windows,
                num_workers=args.loader_workers,
                generator=torch.Generator().manual_seed(args.seed),  # leaves the global RNG alone
                worker_init_fn=_ignore_sigint if args.loader_workers else None,
            )
            yield from loader
            s = (epoch + 1) * per_epoch

    def step(self, batch: dict[str, torch.Tensor]) -> float:
        """One optimizer step on ``batch`` at the schedule's learning rate; the loss."""
        args = self.args
        for group in self.optimizer.param_groups:
            group["lr"] = lr_at(self.step_count, self.total, args.warmup, args.lr)
        parts = compute_loss(self.model, batch, args.assignment)
        self.optimizer.zero_grad(set_to_none=True)
        parts["loss"].backward()
        torch.nn.utils.clip_grad_norm_(self.net.parameters(), 10.0)
        self.optimizer.step()
        self.step_count += 1
        return float(parts["loss"].detach())

    def validate(self) -> bool:
        """Validates now (rank 0), exports an improvement under ``--patience``; whether
        patience has run out."""
        args = self.args
        record = {"step": self.step_count, **quick_validation(self.net, self.val_batches)}
        self.history.append(record)
        tqdm.write(
            f"step {self.step_count}: val loss {record['val_loss']:.3f}, "
            f"ADE {record['val_ade']:.2f} m, minADE_5 {record['val_min_ade_5']:.2f} m"
        )
        if args.patience is None:
            return False
        best = best_validation(self.history)
        if best is record and args.export:
            save_checkpoint(args.export, self.net, self.meta())
        if len(self.history) - 1 - self.history.index(best) < args.patience:
            return False
        kept = f"{args.export} holds" if args.export else "it was"
        tqdm.write(
            f"no better validation minADE_5 for {args.patience} validations: stopping; the "
            f"best model ({kept} step {best['step']}'s)"
        )
        return True

    def run(self) -> int:
        """Trains to ``total`` (or ``--stop-at``, Ctrl-C, patience); the exit code."""
        args, rank, world = self.args, self.rank, self.world
        bar = tqdm(
            total=self.total,
            initial=self.step_count,
            desc=f"train {self.config.kind}",
            disable=args.no_progress or rank != 0,
        )
        self.model.train()
        samples, t0 = 0, time.perf_counter()
        self.run_started = t0
        stop = StopRequest(enabled=world == 1)
        patience_out = False
        try:
            with stop:
                for batch in self.batches():
                    if (
                        stop.requested
                        or self.step_count >= self.total
                        or (args.stop_at is not None and self.step_count >= args.stop_at)
                    ):
                        break
                    loss = self.step(batch)
                    samples += len(batch["future"])
                    rate = samples * world / (time.perf_counter() - t0)
                    bar.set_postfix(loss=f"{loss:.3f}", samples_s=f"{rate:.0f}")
                    bar.update()
                    due = self.step_count % args.val_every == 0 or self.step_count == self.total
                    if self.val_batches and rank == 0 and due:
                        patience_out = self.validate()
                    if self.step_count % args.checkpoint_every == 0 or patience_out:
                        self.checkpoint()
                    if stop.requested or patience_out:
                        break
        except KeyboardInterrupt:  # a second Ctrl-C, or any under torchrun: mid-step, not saved
            bar.close()
            print(
                f"interrupted during step {self.step_count + 1}: no checkpoint written (it "
                f"would mix two steps); the last periodic one in {args.out} continues with "
                "--resume",
                file=sys.stderr,
            )
            return 130
        finally:
            self.run_ended = time.perf_counter()
            if self.source is not None:
                self.source.close()
        if stop.requested and self.step_count < self.total:
            self.checkpoint()
            bar.close()
            print(
                f"interrupted at step {self.step_count}: checkpoint written to {args.out}; "
                "continue with --resume",
                file=sys.stderr,
            )
            return 130
        bar.close()
        elapsed = time.perf_counter() - t0
        if not patience_out:
            self.checkpoint()
        if rank == 0 and args.export and args.patience is None:
            save_checkpoint(args.export, self.net, self.meta())
            print(f"exported {args.export} (no optimizer state)")
        elif rank == 0 and args.export:
            best = best_validation(self.history)
            print(f"{args.export} holds the best validation's model (step {best['step']})")
        if rank == 0:
            print(
                f"trained {self.config.kind} for {self.step_count} steps: "
                f"{samples * world / max(elapsed, 1e-9):.0f} agent samples/s over {world} "
                f"process(es); wrote {args.out}"
            )
        if world > 1:
            import torch.distributed as dist

            dist.destroy_process_group()
        return 0


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    return Trainer(parser.parse_args(argv), parser).setup().run()


if __name__ == "__main__":
    sys.exit(main())
