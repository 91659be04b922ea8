"""``python -m mp_planner.anchors``: fits anchors on a dataset, saves them and reports their fit.

Kept apart from :mod:`mp_planner.anchors`, which the data loader imports: this reads a dataset
through that loader.
"""

from __future__ import annotations

from mp_planner.anchors import (
    METHODS,
    draw,
    fit,
    mean_nearest_distance,
    save_anchors,
    speed_scales,
)


def main(argv: list[str] | None = None) -> int:
    """``python -m mp_planner.anchors --data DIR --k 16 --method kmeans --out anchors.pt``."""
    import argparse

    from mp_planner.cli import non_negative_int, positive_float, positive_int

    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.anchors",
        description="Fit MultiPath anchors on a dataset's complete train futures (agent frame), "
        "save them and report the mean distance (ADE) of a future to its nearest anchor for "
        "K = 8, 16, 32, 64.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--data", required=True, help="dataset directory (python -m mp_planner.data build)"
    )
    parser.add_argument("--k", type=positive_int, default=16, help="anchors to save")
    parser.add_argument("--method", choices=METHODS, default="kmeans")
    parser.add_argument("--seed", type=non_negative_int, default=0)
    parser.add_argument("--out", required=True, help="torch file for the anchors")
    parser.add_argument("--png", default=None, help="picture of the anchors over the futures")
    parser.add_argument(
        "--speed-scale",
        type=positive_float,
        default=None,
        metavar="MIN_SPEED",
        help="fit anchors per unit of speed (futures / max(speed, MIN_SPEED m/s)), as a model "
        "with anchor_speed_scale uses them; the reported ADE is in metres, scaled back",
    )
    args = parser.parse_args(argv)

    from mp_planner.data.loader import PredictionSamples
    from mp_planner.data.storage import DatasetError, load_dataset

    try:
        dataset = load_dataset(args.data)
    except (FileNotFoundError, DatasetError) as err:
        parser.error(str(err))
    names = [name for name in ("train", "val") if name in dataset.splits]
    splits = {name: PredictionSamples(dataset, name) for name in names}
    futures = {name: part.agent_frame_futures() for name, part in splits.items()}
    scales = {
        name: speed_scales(part.current_speeds(), args.speed_scale) if args.speed_scale else None
        for name, part in splits.items()
    }
    train = futures["train"]
    if len(train) == 0:
        parser.error(f"{args.data} has no complete train futures to fit anchors on")
    fitted_on = train if scales["train"] is None else train / scales["train"][:, None, None]
    try:
        anchors = fit(args.method, fitted_on, args.k, args.seed)
    except ValueError as err:
        parser.error(str(err))
    per = f", per unit of speed (>= {args.speed_scale:g} m/s)" if args.speed_scale else ""
    print(
        f"{args.method} anchors{per} on {len(train)} complete train futures; ADE to the nearest "
        "anchor:"
    )
    print(f"{'K':>4}{'train m':>10}{'val m':>10}")
    for k in (8, 16, 32, 64):
        if args.method == "enumerated" or k > len(train):
            continue
        a = anchors if k == args.k else fit(args.method, fitted_on, k, args.seed)
        fit_train = mean_nearest_distance(train, a, scales["train"])
        v = (
            f"{mean_nearest_distance(futures['val'], a, scales['val']):>10.2f}"
            if "val" in futures and len(futures["val"])
            else f"{'-':>10}"
        )
        print(f"{k:>4}{fit_train:>10.2f}{v}")
    save_anchors(
        args.out,
        anchors,
        method=args.method,
        k=len(anchors),
        seed=args.seed,
        dataset=str(args.data),
        horizon=int(anchors.shape[1]),
        dt=float(dataset.meta["dt"]),
        speed_scale=args.speed_scale,
    )
    print(f"wrote {args.out}")
    if args.png:
        title = f"{args.method}, K = {len(anchors)}" + (" (per m/s)" if args.speed_scale else "")
        print(f"wrote {draw(fitted_on, anchors, args.png, title)}")
    return 0
