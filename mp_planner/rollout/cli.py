"""Closed-loop driving: ``python -m mp_planner.rollout``.

Drives ego policies through the scenario presets for seeded episodes (episode i uses seed
``--seed + i``, so runs repeat) and prints per-scenario safety, progress and comfort with 95 %
confidence intervals; ``--json`` keeps every episode, ``--results DIR`` stores each one as it
finishes and a rerun runs only the missing ones.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

import envs
from mp_planner.cli import (
    Once,
    json_object,
    missing_extra,
    non_negative_int,
    positive_float,
    positive_int,
    scenario_names,
)
from mp_planner.io import write_json_atomic
from mp_planner.rollout.episode import EpisodeFailure
from mp_planner.rollout.runner import RolloutInterrupted, episode_task, rollout
from mp_planner.rollout.store import ResultStore
from mp_planner.rollout.summary import format_table, groups_of
from policies import POLICIES, make_policy, parse_policy_spec


def _policies(text: str) -> list[str]:
    """Comma-separated ``NAME[+KEY=VALUE...][@CHECKPOINT]`` specs, each checked and written
    canonically (options sorted), so that the same settings key the same stored episodes; a
    spec given twice is an error."""
    specs = []
    for spec in (t.strip() for t in text.split(",")):
        try:
            parsed = parse_policy_spec(spec)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
        if parsed.checkpoint is not None and not Path(parsed.checkpoint).is_file():
            raise argparse.ArgumentTypeError(
                f"no checkpoint file {parsed.checkpoint!r} (in {spec!r})"
            )
        if str(parsed) in specs:
            raise argparse.ArgumentTypeError(f"policy {str(parsed)!r} is given twice in {text!r}")
        specs.append(str(parsed))
    return specs


def checkpoint_policy(path: str) -> str:
    """The policy spec ``mpc-<kind>@PATH`` that drives with the checkpoint at ``path``."""
    from mp_planner.models.checkpoint import checkpoint_kind

    return f"mpc-{checkpoint_kind(path)}@{path}"


def build_parser() -> argparse.ArgumentParser:
    scenario_help = "; ".join(f"{n}: {s.summary}" for n, s in envs.SCENARIO_SPECS.items())
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.rollout",
        description=__doc__.split("\n\n")[1],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        epilog="Exit status: 0 every episode finished; 1 some raised (each is reported with its "
        "seed as it happens, the others run on; --json lists them under 'failed'); 2 bad "
        "input; 130 Ctrl-C (the episodes not started are cancelled, those under way dropped, "
        "the finished ones still printed and written).",
    )
    parser.add_argument(
        "--scenario",
        type=scenario_names,
        action=Once,
        default="intersection",
        help=f"comma-separated scenario names or 'all' ({scenario_help})",
    )
    parser.add_argument(
        "--policy",
        type=_policies,
        action=Once,
        default="mpc-multipath",
        help="ego policy (see --list-policies); network policies take NAME@CHECKPOINT; MPC "
        "policies take planner options, scalar fields of MpcConfig, as NAME+KEY=VALUE "
        "(e.g. mpc-cv+horizon=20+compact_rows=false)",
    )
    parser.add_argument(
        "--compare",
        type=_policies,
        action=Once,
        default=None,
        help="comma-separated policies to run on the same seeds (overrides --policy)",
    )
    parser.add_argument(
        "--checkpoint",
        nargs="+",
        action=Once,
        default=[],
        metavar="PATH",
        help="also drive the MPC with each of these prediction checkpoints (policy "
        "mpc-<kind>@PATH, kind read from the checkpoint)",
    )
    parser.add_argument("--list-policies", action="store_true", help="list policies and exit")
    parser.add_argument("--episodes", type=positive_int, default=10, help="episodes per scenario")
    parser.add_argument(
        "--seed", type=non_negative_int, default=10000, help="seed of the first episode"
    )
    parser.add_argument("--workers", type=positive_int, default=1, help="processes")
    parser.add_argument(
        "--duration",
        type=positive_float,
        default=None,
        help="episode length in seconds (default: each scenario's own)",
    )
    parser.add_argument(
        "--env-config",
        type=json_object,
        default=None,
        help="highway-env config overrides as a JSON object, e.g. '{\"vehicles_count\": 30}'",
    )
    parser.add_argument(
        "--json",
        default=None,
        help="write summaries and episodes here: a list with one group per (scenario, policy)",
    )
    parser.add_argument(
        "--gif",
        default=None,
        help="draw the first episode (first scenario and policy) as a GIF: vehicles, "
        "predicted modes with 1σ/2σ ellipses, the ego's plan, realized paths",
    )
    parser.add_argument(
        "--gif-every",
        type=positive_int,
        default=1,
        help="keep every n-th step in the GIF (smaller file, same playback speed)",
    )
    parser.add_argument(
        "--trace",
        default=None,
        metavar="FILE",
        help="write the first episode (first scenario and policy) step by step to this JSON "
        "file: the ego's state and action, the plan's variant, slack and critical agents, "
        "and every predicted agent's position and likeliest modes 0.4 s and 1 s ahead",
    )
    parser.add_argument(
        "--results",
        default=None,
        metavar="DIR",
        help="results store: every finished episode is written there at once, and the "
        "episodes it already holds (same policy, checkpoint, scenario, seed, env config, "
        "duration and code version) are read instead of run, so rerunning an interrupted "
        "command completes it",
    )
    parser.add_argument(
        "--ray",
        default=None,
        metavar="ADDRESS",
        help="run the episodes as Ray tasks on the cluster at ADDRESS (e.g. 'auto' or "
        "'HOST:6379'; the 'distributed' extra) instead of --workers local processes",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list_policies:
        names = {n: n + ("[@CKPT]" if POLICIES[n].takes_checkpoint else "") for n in POLICIES}
        width = max(map(len, names.values())) + 2
        for name, shown in names.items():
            doc = (POLICIES[name].__doc__ or "").strip().splitlines()
            print(f"{shown:<{width}}{doc[0] if doc else ''}")
        return 0
    if args.ray is not None and (missing := missing_extra("ray", "distributed")):
        parser.error(f"--ray: {missing}")
    scenarios = args.scenario  # argparse runs `type` on string defaults too: always a list
    policies = list(args.compare or args.policy)
    for path in args.checkpoint:
        try:
            spec = checkpoint_policy(path)
        except (OSError, ValueError) as err:  # CheckpointError is a ValueError
            parser.error(f"--checkpoint {path}: {err}")
        if spec in policies:
            parser.error(f"--checkpoint {path}: policy {spec!r} is given twice")
        policies.append(spec)
    for spec in policies:  # a missing default checkpoint fails here, before any episode
        try:
            make_policy(spec)
        except (OSError, ValueError) as err:
            parser.error(f"policy {spec}: {err}")
    env_kwargs: dict = {}
    if args.duration is not None:
        env_kwargs["duration"] = args.duration
    if args.env_config:
        env_kwargs["config"] = args.env_config
    for name in scenarios:  # bad config keys fail here, before any episode runs
        try:
            envs.make(name, **env_kwargs).close()
        except ValueError as err:
            parser.error(str(err))
    if args.gif or args.trace:  # the first episode once, drawn and/or traced
        frames: list[np.ndarray] | None = [] if args.gif else None
        steps: list | None = [] if args.trace else None
        traced = episode_task(scenarios[0], policies[0], args.seed, env_kwargs, frames, steps)
    if args.gif:
        from mp_planner.viz import save_gif

        path = save_gif(frames, args.gif, fps=1.0 / envs.DT, every=args.gif_every)
        print(f"wrote {path} ({len(frames)} steps, every {args.gif_every} kept)")
    if args.trace:
        from mp_planner.rollout.trace import write_trace

        about = {"scenario": scenarios[0], "policy": policies[0], "seed": args.seed}
        about |= {"outcome": traced.outcome, "steps": traced.steps, "failure": traced.failure}
        write_trace(steps, args.trace, about)
        print(f"wrote {args.trace} ({traced.outcome} at step {traced.steps})")
    store = None
    if args.results is not None:
        try:
            store = ResultStore(args.results)
            store.keys([(s, p, args.seed) for s in scenarios for p in policies], env_kwargs)
        except (OSError, ValueError) as err:
            parser.error(f"--results {args.results}: {err}")
    failures: list[EpisodeFailure] = []
    interrupted = False
    try:
        results = rollout(
            scenarios,
            policies,
            args.episodes,
            args.seed,
            env_kwargs,
            workers=args.workers,
            progress=not args.no_progress,
            failures=failures,
            store=store,
            ray_address=args.ray,
        )
    except RolloutInterrupted as stop:
        interrupted, results, failures = True, stop.results, stop.failures
        total = len(scenarios) * len(policies) * args.episodes
        print(
            f"interrupted: {len(results) + len(failures)} of {total} episodes finished; "
            "their results follow",
            file=sys.stderr,
        )
    groups = groups_of(scenarios, policies, args.seed, results, failures, interrupted)
    print(f"seeds {args.seed}..{args.seed + args.episodes - 1}; rates with 95 % intervals")
    print(format_table([g for g in groups if g["summary"] is not None]))
    for g in groups:
        counts = (g["summary"] or {}).get("failures", {})
        named = ", ".join(f"{c} {n}" for c, n in counts.items() if n)
        if named:
            print(f"failures {g['scenario']} {g['policy']}: {named}")
    if args.json:
        write_json_atomic(args.json, groups)  # always a list, one group per (scenario, policy)
        print(f"wrote {args.json}")
    if failures:
        print(f"\n{len(failures)} episode(s) FAILED (not in the table):", file=sys.stderr)
        for f in failures:
            print(f"  {f.scenario} {f.policy} seed {f.seed}: {f.error}", file=sys.stderr)
        print(f"traceback of the first:\n{failures[0].traceback}", file=sys.stderr)
    return 130 if interrupted else 1 if failures else 0
