"""``python -m mp_planner.data {build,info,show}``: prediction datasets.

build  gathers episodes with TorchRL collectors and writes a dataset directory;
info   prints a dataset's counts, shapes and balancing histogram;
show   draws one sample: its scene raster's channels with the agent's history and future.
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from mp_planner.cli import (
    Once,
    json_object,
    missing_extra,
    non_negative_int,
    positive_float,
    positive_int,
    scenario_names,
)
from mp_planner.data.storage import SPLITS, DatasetError, load_dataset, read_meta


def _cap(text: str) -> float | None:
    if text.lower() == "off":
        return None
    value = float(text)
    if not 0 < value <= 1:
        raise argparse.ArgumentTypeError(f"must be in (0, 1] or 'off', got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.data",
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    b = sub.add_parser(
        "build",
        help="gather and label episodes",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    b.add_argument(
        "--scenarios",
        type=scenario_names,
        action=Once,
        default="intersection,roundabout,highway,merge",
        help="comma-separated scenario names, or 'all'",
    )
    b.add_argument("--episodes", type=positive_int, default=10, help="episodes per scenario")
    b.add_argument(
        "--workers",
        type=positive_int,
        default=1,
        help="collector workers (MultiSyncCollector when > 1)",
    )
    b.add_argument("--seed", type=non_negative_int, default=0, help="episode i uses seed S + i")
    b.add_argument("--out", required=True, help="dataset directory to write (atomically)")
    b.add_argument("--policy", action=Once, default="idm", help="ego policy driving the episodes")
    b.add_argument(
        "--env-config",
        type=json_object,
        default=None,
        help="highway-env config overrides (JSON object)",
    )
    b.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="episode length, s (default: the scenario's)",
    )
    b.add_argument("--horizon", type=positive_int, default=30, help="T, future steps per sample")
    b.add_argument(
        "--balance-cap",
        type=_cap,
        default=0.05,
        help="largest share of the train split per curvature x distance cell, or 'off'",
    )
    b.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the --workers collectors on this Ray cluster (TorchRL's RayCollector; "
        "needs the 'distributed' extra and this project on every node); same seeds, same data. "
        "Start the nodes with RAY_worker_niceness=0 on machines that run other jobs: Ray's "
        "default nice 15 starves its workers behind any busy process",
    )
    b.add_argument("--overwrite", action="store_true", help="replace an existing --out")
    b.add_argument(
        "--fresh",
        action="store_true",
        help="discard the finished episodes an interrupted build of --out left (a rerun with "
        "the same arguments otherwise resumes from them)",
    )
    b.add_argument("--no-progress", action="store_true", help="hide progress bars")
    i = sub.add_parser("info", help="print a dataset's statistics")
    i.add_argument("dir")
    s = sub.add_parser("show", help="draw one sample as a PNG")
    s.add_argument("dir")
    s.add_argument("--split", default="train", choices=SPLITS)
    s.add_argument("--index", type=non_negative_int, default=0, help="sample index in the split")
    s.add_argument("--png", required=True, help="output image")
    return parser


def _histogram_text(hist: list[list[int]], grid: dict) -> str:
    k, d = grid["curvature_bins"], grid["distance_bins"]
    head = "curvature \\ distance " + " ".join(
        f"{(j + 1) * grid['max_distance'] / d:>6.0f}" for j in range(d)
    )
    lines = [head]
    for row in range(k):
        lo = -grid["max_curvature"] + 2 * grid["max_curvature"] * row / k
        lines.append(f"{lo:>+9.3f}..            " + " ".join(f"{n:>6d}" for n in hist[row]))
    return "\n".join(lines)


def info(path: str) -> str:
    meta = read_meta(path)
    lines = [
        f"dataset {path}: {', '.join(meta['scenarios'])}; {meta['episodes_per_scenario']} episodes "
        f"per scenario, seeds {meta['seeds'][0]}..{meta['seeds'][1]}, policy {meta['policy']}",
        f"dt {meta['dt']} s, history H = {meta['history']}, horizon T = {meta['horizon']}, "
        f"{meta['max_agents']} agent slots",
        f"{'scenario':<14}" + "".join(f"{s + ' ep/scenes/samples':>30}" for s in SPLITS),
    ]
    for scenario, per in meta["counts"].items():
        cells = "".join(
            f"{per[s]['episodes']:>10d}{per[s]['scenes']:>10d}{per[s]['samples']:>10d}"
            for s in SPLITS
        )
        lines.append(f"{scenario:<14}{cells}")
    lines.append(
        "split totals after balancing: "
        + ", ".join(f"{s} {c['samples']} samples" for s, c in meta["split_counts"].items())
    )
    bal = meta["balance"]
    if "train_before" in bal:
        lines.append(
            f"balancing (train, cap {100 * bal['cap']:g} %): "
            f"{bal['train_samples_before']} -> {bal['train_samples_after']} samples"
        )
        lines.append("before:\n" + _histogram_text(bal["train_before"], bal["grid"]))
        lines.append("after:\n" + _histogram_text(bal["train_after"], bal["grid"]))
    else:
        lines.append("balancing: off")
    lines.append(
        f"collection: {meta['samples_per_second']:.0f} samples/s with {meta['workers']} worker(s)"
    )
    return "\n".join(lines)


def show(path: str, split: str, index: int, png: str) -> str:
    """Draws sample ``index`` of ``split``: every raster channel, then the agent's history
    (blue) and ground-truth future (orange) over the drivable area and current boxes."""
    from mp_planner.data.loader import PredictionSamples
    from mp_planner.raster import channel_names
    from mp_planner.viz import new_figure, save_figure

    dataset = load_dataset(path)
    samples = PredictionSamples(dataset, split)
    if not 0 <= index < len(samples):
        raise IndexError(f"--index {index} is outside the {split} split's {len(samples)} samples")
    item = samples[index]
    image = item["raster"].numpy()
    names = channel_names(dataset.meta["history"], samples.config.right_of_way)
    scene = int(samples.samples["scene"][index])
    slot = int(samples.samples["slot"][index])
    scenario = dataset.meta["scenarios"][int(item["scenario"])]
    res = samples.config.resolution
    col, row = float(item["pose"][0]), float(item["pose"][1])
    origin = samples.scenes["agents"][scene, slot, -1, :2]

    def to_px(world: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return col + (world[:, 0] - origin[0]) / res, row + (world[:, 1] - origin[1]) / res

    history = samples.scenes["agents"][scene, slot, :, :2][
        samples.scenes["agents_valid"][scene, slot]
    ]
    future = samples.samples["future"][index][samples.samples["future_valid"][index]]
    cols = 5
    rows = int(np.ceil((len(names) + 1) / cols))
    fig = new_figure(figsize=(3 * cols, 3.1 * rows))
    axes = fig.subplots(rows, cols)
    axes = axes.ravel()
    for c, name in enumerate(names):
        axes[c].imshow(image[c], cmap="gray" if c < 7 else "magma", origin="upper")
        axes[c].set_title(name, fontsize=9)
    ax = axes[len(names)]
    ax.imshow(0.3 * image[0] + image[-1], cmap="gray", origin="upper", vmin=0, vmax=1.3)
    ax.plot(*to_px(history), "o-", color="tab:blue", ms=3, label="history")
    ax.plot(*to_px(future), ".-", color="tab:orange", ms=3, label="future")
    ax.legend(fontsize=7, loc="lower right")
    step = int(samples.scenes["step"][scene])
    seed = int(samples.scenes["episode"][scene])
    ax.set_title(f"{scenario} seed {seed} t={step} slot {slot}", fontsize=9)
    for a in axes:
        a.set_xticks([])
        a.set_yticks([])
    for a in axes[len(names) + 1 :]:
        a.axis("off")
    fig.tight_layout()
    save_figure(fig, png)
    return png


def _check_inputs(parser: argparse.ArgumentParser, args, env_kwargs: dict) -> None:
    """The ray extra, the policy and every scenario's env settings, checked before anything is
    written: a bad one ends in ``parser.error`` (one line, exit status 2)."""
    import envs
    from policies import make_policy

    if args.ray is not None and (missing := missing_extra("ray", "distributed")):
        parser.error(f"--ray: {missing}")
    try:
        make_policy(args.policy)
    except (OSError, ValueError) as err:
        parser.error(f"--policy {args.policy}: {err}")
    for name in args.scenarios:
        try:
            envs.make(name, **env_kwargs).close()
        except ValueError as err:
            parser.error(str(err))


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "build":
        from mp_planner.data.build import build

        scenarios = args.scenarios
        env_kwargs = {}
        if args.env_config:
            env_kwargs["config"] = args.env_config
        if args.duration is not None:
            env_kwargs["duration"] = args.duration
        _check_inputs(parser, args, env_kwargs)
        try:
            build(
                args.out,
                scenarios,
                args.episodes,
                seed=args.seed,
                workers=args.workers,
                policy=args.policy,
                env_kwargs=env_kwargs,
                horizon=args.horizon,
                balance_cap=args.balance_cap,
                overwrite=args.overwrite,
                progress=not args.no_progress,
                ray_address=args.ray,
                fresh=args.fresh,
            )
        except (FileExistsError, ValueError, KeyError) as err:
            parser.error(str(err))
        except KeyboardInterrupt:
            print(
                f"interrupted: nothing written to {args.out}; the finished episodes are kept, "
                "rerun the same command to resume",
                file=sys.stderr,
            )
            return 130
        print(info(args.out))
        return 0
    try:
        if args.command == "info":
            print(info(args.dir))
        else:
            print(f"wrote {show(args.dir, args.split, args.index, args.png)}")
    except (FileNotFoundError, DatasetError, IndexError) as err:
        parser.error(str(err))
    return 0


if __name__ == "__main__":
    sys.exit(main())
