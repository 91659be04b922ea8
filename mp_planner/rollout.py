"""Closed-loop driving: ``python -m mp_planner.rollout``.

Drives an ego policy through the scenario presets for a number of seeded episodes and prints
what happened: per-scenario collision, success, time-out and off-road rates, mean ego speed,
and the simulator's speed. Episode ``i`` of a run uses seed ``--seed + i``, so runs repeat.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass

import numpy as np
from tqdm import tqdm

import envs
from mp_planner.io import write_json_atomic
from policies import POLICIES, make_policy

OUTCOMES = ("success", "collision", "off_road", "timeout")


@dataclass(frozen=True)
class EpisodeResult:
    """One closed-loop episode.

    Attributes:
        scenario: scenario name.
        policy: policy name.
        seed: the episode's seed.
        outcome: one of :data:`OUTCOMES`.
        steps: policy steps driven.
        mean_speed: mean ego speed over the steps, m/s.
        route_progress: metres along the route at the end.
        wall_s: seconds of wall time (env + policy).
    """

    scenario: str
    policy: str
    seed: int
    outcome: str
    steps: int
    mean_speed: float
    route_progress: float
    wall_s: float


def run_episode(env: envs.DrivingEnv, policy, seed: int) -> EpisodeResult:
    """Drives one episode of ``env`` with ``policy`` from ``seed``."""
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    speeds = []
    while True:
        obs, _, terminated, truncated, info = env.step(policy.act(obs))
        speeds.append(float(obs["ego"][3]))
        if terminated or truncated:
            break
    return EpisodeResult(
        scenario=env.scenario,
        policy=policy.name,
        seed=seed,
        outcome=info["outcome"],
        steps=len(speeds),
        mean_speed=float(np.mean(speeds)),
        route_progress=info["route_progress"],
        wall_s=time.perf_counter() - start,
    )


def summarize(results: list[EpisodeResult]) -> dict[str, float]:
    """Rates (fractions) of each outcome, mean speed and steps per second of ``results``."""
    n = len(results)
    summary = {f"{o}_rate": sum(r.outcome == o for r in results) / n for o in OUTCOMES}
    summary["episodes"] = n
    summary["mean_speed"] = float(np.mean([r.mean_speed for r in results]))
    summary["steps_per_s"] = sum(r.steps for r in results) / sum(r.wall_s for r in results)
    return summary


def rollout(
    scenarios: list[str],
    policy_name: str,
    episodes: int,
    seed: int,
    env_kwargs: dict | None = None,
    progress: bool = True,
) -> list[EpisodeResult]:
    """Runs ``episodes`` seeded episodes of ``policy_name`` on each scenario."""
    results = []
    bar = tqdm(total=episodes * len(scenarios), disable=not progress, unit="episode")
    for name in scenarios:
        policy = make_policy(policy_name)
        env = envs.make(name, ego_driver=policy.ego_driver, **(env_kwargs or {}))
        for i in range(episodes):
            results.append(run_episode(env, policy, seed + i))
            bar.set_postfix_str(f"{name} seed {seed + i}: {results[-1].outcome}")
            bar.update()
        env.close()
    bar.close()
    return results


def format_table(results: list[EpisodeResult]) -> str:
    """A per-scenario table of :func:`summarize`."""
    head = f"{'scenario':<13}{'episodes':>9}{'collision':>11}{'success':>9}{'timeout':>9}"
    head += f"{'off-road':>10}{'speed m/s':>11}{'steps/s':>9}"
    lines = [head, "-" * len(head)]
    for name in dict.fromkeys(r.scenario for r in results):
        s = summarize([r for r in results if r.scenario == name])
        lines.append(
            f"{name:<13}{s['episodes']:>9d}{s['collision_rate']:>10.0%} {s['success_rate']:>8.0%}"
            f"{s['timeout_rate']:>9.0%}{s['off_road_rate']:>10.0%}{s['mean_speed']:>11.1f}"
            f"{s['steps_per_s']:>9.0f}"
        )
    return "\n".join(lines)


def _scenarios(text: str) -> list[str]:
    names = list(envs.SCENARIOS) if text == "all" else [t.strip() for t in text.split(",")]
    for name in names:
        if name not in envs.SCENARIOS:
            raise argparse.ArgumentTypeError(
                f"unknown scenario {name!r}; choose from {', '.join(envs.SCENARIOS)} or 'all'"
            )
    return names


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _json_object(text: str) -> dict:
    try:
        value = json.loads(text)
    except json.JSONDecodeError as err:
        raise argparse.ArgumentTypeError(f"not valid JSON ({err}): {text!r}") from None
    if not isinstance(value, dict):
        raise argparse.ArgumentTypeError(f"expected a JSON object, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    scenario_help = "; ".join(f"{n}: {s.summary}" for n, s in envs.SCENARIO_SPECS.items())
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.rollout",
        description=__doc__.split("\n\n")[1],
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--scenario",
        type=_scenarios,
        default="all",
        help=f"comma-separated scenario names or 'all' ({scenario_help})",
    )
    parser.add_argument("--policy", default="idm", choices=sorted(POLICIES), help="ego policy")
    parser.add_argument("--episodes", type=_positive_int, default=2, help="episodes per scenario")
    parser.add_argument("--seed", type=int, default=10000, help="seed of the first episode")
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="episode length in seconds (default: each scenario's own)",
    )
    parser.add_argument(
        "--env-config",
        type=_json_object,
        default=None,
        help="highway-env config overrides as a JSON object, e.g. '{\"vehicles_count\": 30}'",
    )
    parser.add_argument("--json", default=None, help="write per-episode results to this file")
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    scenarios = args.scenario if isinstance(args.scenario, list) else _scenarios(args.scenario)
    env_kwargs: dict = {}
    if args.duration is not None:
        if not args.duration > 0:
            parser.error(f"--duration must be > 0 s, got {args.duration}")
        env_kwargs["duration"] = args.duration
    if args.env_config:
        env_kwargs["config"] = args.env_config
    try:
        results = rollout(
            scenarios,
            args.policy,
            args.episodes,
            args.seed,
            env_kwargs,
            progress=not args.no_progress,
        )
    except ValueError as err:  # e.g. an unknown highway-env config key
        parser.error(str(err))
    print(f"policy {args.policy}, seeds {args.seed}..{args.seed + args.episodes - 1}")
    print(format_table(results))
    if args.json:
        summary = {
            name: summarize([r for r in results if r.scenario == name]) for name in scenarios
        }
        write_json_atomic(args.json, {"summary": summary, "episodes": [asdict(r) for r in results]})
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
