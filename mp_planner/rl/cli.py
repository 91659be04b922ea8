"""``python -m mp_planner.rl train`` trains the learned planner (PPO) on one scenario;
``python -m mp_planner.rl export RUN.pt OUT.pt`` keeps what driving needs;
``python -m mp_planner.rl plot LOG.csv ... --out curves.png`` draws its training curves.

Example: ``python -m mp_planner.rl train --scenario merge --out runs/ppo-merge.pt`` (then
``python -m mp_planner.rollout --scenario merge --policy rl-ppo@runs/ppo-merge.pt``). Every
iteration rewrites the checkpoint and appends a row to the CSV log beside it; Ctrl-C keeps the
last finished iteration, and ``--resume`` continues from it (``--frames`` may raise the
budget).
"""

from __future__ import annotations

import argparse
import sys

from mp_planner.cli import non_negative_float, non_negative_int, positive_float, positive_int


def build_parser() -> argparse.ArgumentParser:
    from envs import SCENARIOS
    from mp_planner.rl.env import ACTIONS, RewardConfig
    from mp_planner.rl.features import OBSERVATIONS
    from mp_planner.rl.train import PpoConfig

    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.rl",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    sub = parser.add_subparsers(dest="command", required=True)
    train = sub.add_parser(
        "train",
        help="train PPO on one scenario",
        description=__doc__,
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    train.add_argument("--scenario", required=True, choices=SCENARIOS)
    train.add_argument("--out", required=True, help="checkpoint to write (.pt); the log: .csv")
    train.add_argument("--log", default=None, help="CSV log (default: the checkpoint's .csv)")
    train.add_argument("--resume", action="store_true", help="continue the checkpoint at --out")
    train.add_argument(
        "--init",
        default=None,
        metavar="RUN.pt",
        help="start a new run from another training checkpoint's actor and critic (same "
        "action), for example one trained under a lighter collision penalty",
    )
    train.add_argument("--workers", type=positive_int, default=1, help="collector processes")
    train.add_argument(
        "--seed",
        type=non_negative_int,
        default=100_000,
        help="worker w runs episode seeds SEED + w + W·k (keep it clear of evaluation seeds)",
    )
    train.add_argument(
        "--action",
        choices=ACTIONS,
        default="acceleration",
        help="acceleration: steering follows the route; raw: [acceleration, steering]",
    )
    train.add_argument(
        "--observation",
        choices=OBSERVATIONS,
        default="nearest",
        help="nearest: the ego, the route, the yield line and the 8 nearest cars; crossing: "
        "that and the route's s-t occupancy under constant velocity (6 s)",
    )
    defaults = PpoConfig()
    train.add_argument(
        "--frames", type=positive_int, default=defaults.frames, help="environment steps in all"
    )
    train.add_argument("--frames-per-batch", type=positive_int, default=defaults.frames_per_batch)
    train.add_argument("--epochs", type=positive_int, default=defaults.epochs)
    train.add_argument("--minibatch", type=positive_int, default=defaults.minibatch)
    train.add_argument("--lr", type=positive_float, default=defaults.lr)
    train.add_argument("--entropy", type=non_negative_float, default=defaults.entropy)
    weights = RewardConfig()
    for name in ("progress", "comfort", "success", "collision"):
        train.add_argument(
            f"--reward-{name}",
            type=non_negative_float,
            default=getattr(weights, name),
            help=f"reward weight: {name}",
        )
    train.add_argument(
        "--eval-every",
        type=non_negative_int,
        default=10,
        help="iterations between evaluations of the saved checkpoint (0: only after the last)",
    )
    train.add_argument(
        "--eval-episodes",
        type=non_negative_int,
        default=20,
        help="deterministic episodes an evaluation drives, seeds 20000 on (0: none)",
    )
    train.add_argument("--no-progress", action="store_true", help="no progress bar")
    export = sub.add_parser(
        "export",
        help="the driving part of a training checkpoint (to ship)",
        description="Writes the actor (and what shaped it, and the log) without the critic, "
        "the optimizer and the RNG: the file rl-ppo@PATH drives, a few dozen kB.",
    )
    export.add_argument("source", help="training checkpoint")
    export.add_argument("out", help="file to write")
    export.add_argument("--half", action="store_true", help="float16 weights (upcast when loaded)")
    plot = sub.add_parser(
        "plot",
        help="training curves of CSV logs",
        description="Return, success and collision rate against environment steps, a line per "
        "log (labelled by its file name), each smoothed over --window iterations weighted by "
        "the episodes that ended in them.",
    )
    plot.add_argument("logs", nargs="+", help="CSV logs written by train")
    plot.add_argument("--out", required=True, help="PNG to write")
    plot.add_argument("--window", type=positive_int, default=10, help="iterations smoothed over")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "export":
        from mp_planner.models.checkpoint import CheckpointError
        from mp_planner.rl.agent import export_checkpoint

        try:
            path = export_checkpoint(args.source, args.out, args.half)
        except (OSError, CheckpointError, ValueError) as err:
            parser.error(str(err))
        print(f"wrote {path} ({path.stat().st_size / 1e3:.0f} kB)")
        return 0
    if args.command == "plot":
        from mp_planner.rl.curves import plot_curves

        try:
            path = plot_curves({_label(p): p for p in args.logs}, args.out, args.window)
        except (OSError, ValueError) as err:
            parser.error(str(err))
        print(f"wrote {path}")
        return 0
    from mp_planner.models.checkpoint import CheckpointError
    from mp_planner.rl.env import RewardConfig
    from mp_planner.rl.train import PpoConfig, train

    try:
        config = PpoConfig(
            frames=args.frames,
            frames_per_batch=args.frames_per_batch,
            epochs=args.epochs,
            minibatch=args.minibatch,
            lr=args.lr,
            entropy=args.entropy,
        )
        reward = RewardConfig(
            progress=args.reward_progress,
            comfort=args.reward_comfort,
            success=args.reward_success,
            collision=args.reward_collision,
        )
    except ValueError as err:
        parser.error(str(err))
    try:
        state = train(
            args.scenario,
            args.out,
            config,
            workers=args.workers,
            seed=args.seed,
            action=args.action,
            reward=reward,
            observation=args.observation,
            resume=args.resume,
            init=args.init,
            log=args.log,
            progress=not args.no_progress,
            eval_every=args.eval_every,
            eval_episodes=args.eval_episodes,
        )
    except (FileExistsError, FileNotFoundError, CheckpointError, ValueError) as err:
        parser.error(str(err))
    except KeyboardInterrupt:
        print(f"interrupted: {args.out} holds the last finished iteration", file=sys.stderr)
        return 130
    print(
        f"{args.out}: {state['frames']} frames, {sum(state['episodes'])} episodes, "
        f"{state['train_seconds']:.0f} s"
    )
    return 0


def _label(path: str) -> str:
    from pathlib import Path

    return Path(path).stem
