"""Closed-loop driving: ``python -m mp_planner.rollout``.

Drives ego policies through the scenario presets for seeded episodes (episode i uses seed
``--seed + i``, so runs repeat) and prints per-scenario safety, progress and comfort with 95 %
confidence intervals; ``--json`` keeps every episode.
"""

from __future__ import annotations

import argparse
import sys
import time
import traceback
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

import envs
from mp_planner.cli import (
    json_object,
    non_negative_int,
    positive_float,
    positive_int,
    scenario_names,
)
from mp_planner.io import write_json_atomic
from mp_planner.metrics import comfort, time_to_collision
from mp_planner.metrics.chance import chance_violations
from mp_planner.metrics.failures import FAILURE_CLASSES, classify, lane_ahead_blocked
from mp_planner.metrics.summary import mean_interval, wilson_interval
from policies import POLICIES, make_policy, parse_policy_spec

OUTCOMES = ("success", "collision", "off_road", "timeout")
TTC_THRESHOLD = 0.95  # [s] the share of steps below it is reported


@dataclass(frozen=True)
class EpisodeResult:
    """One closed-loop episode.

    Attributes:
        scenario, policy, seed: what ran.
        outcome: one of :data:`OUTCOMES`.
        steps: policy steps driven.
        mean_speed_mps: mean ego speed.
        progress_m: metres along the route from start to end.
        min_ttc_s: smallest constant-velocity time to collision over the steps (inf: none;
            null in the JSON, which has no infinity).
        ttc_below_0_95_frac: share of steps with TTC < 0.95 s.
        min_distance_m: smallest centre-to-centre distance to another vehicle.
        jerk_rms: RMS longitudinal jerk, m/s³.
        comfort_violation_frac: share of steps outside nuPlan's comfort limits.
        fallback_rate: share of steps that fell back to the emergency brake (MPC only).
        slack_rate: share of steps whose plan needed the slack re-solve (MPC only): no
            hard-feasible variant, collision rows relaxed.
        chance_violated, chance_total: π-weighted (agent, mode, step) chance constraints that
            the realized traffic violated, and all that could be checked (MPC only; see
            :mod:`mp_planner.metrics.chance`).
        policy_ms: wall time of each ``act`` call: median and 99th percentile.
        plan_ms_median, plan_ms_p99, predict_ms_median: MPC planning and prediction times
            (NaN for policies without them).
        wall_s: wall time of the episode.
        failure: why it failed (:mod:`mp_planner.metrics.failures`; "" for a success);
        collided_with, collision_side: the other vehicle of a collision and where it was.
    """

    scenario: str
    policy: str
    seed: int
    outcome: str
    steps: int
    mean_speed_mps: float
    progress_m: float
    min_ttc_s: float
    ttc_below_0_95_frac: float
    min_distance_m: float
    jerk_rms: float
    comfort_violation_frac: float
    fallback_rate: float
    slack_rate: float
    chance_violated: float
    chance_total: float
    policy_ms_median: float
    policy_ms_p99: float
    plan_ms_median: float
    plan_ms_p99: float
    predict_ms_median: float
    wall_s: float
    failure: str = ""
    collided_with: int = -1
    collision_side: str = ""

    def __post_init__(self) -> None:
        # a record read back from its JSON (EpisodeResult(**e)): null was inf for the "no
        # conflict / nobody near" minima and NaN (not measured) for the rest
        for name in ("min_ttc_s", "min_distance_m"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, float("inf"))
        timings = ("policy_ms_median", "policy_ms_p99", "plan_ms_median", "plan_ms_p99")
        for name in (*timings, "predict_ms_median"):
            if getattr(self, name) is None:
                object.__setattr__(self, name, float("nan"))


def _scene_safety(scene) -> tuple[float, float]:
    """(TTC [s], min centre distance [m]) of the ego against every other vehicle now."""
    if scene.num_agents < 2:
        return float("inf"), float("inf")
    e, others = scene.ego_index, np.arange(scene.num_agents) != scene.ego_index
    xy, heading, speed = scene.current_xy, scene.heading[:, -1], scene.speed[:, -1]
    ttc = time_to_collision(xy[e], heading[e], speed[e], xy[others], heading[others], speed[others])
    return ttc, float(np.linalg.norm(xy[others] - xy[e], axis=-1).min())


def run_episode(
    env: envs.DrivingEnv, policy, seed: int, frames: list[np.ndarray] | None = None
) -> EpisodeResult:
    """Drives one episode of ``env`` with ``policy`` from ``seed``.

    With ``frames``, a picture of every step is appended to it (see :mod:`mp_planner.viz`).
    """
    start = time.perf_counter()
    obs, info = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    progress0 = info["route_progress"]
    speeds, headings, ttcs, dists, act_ms, blocked = [], [], [], [], [], []
    fallbacks = slacked = 0
    speeds.append(float(obs["ego"][3]))
    headings.append(float(obs["ego"][2]))
    trails: dict[int, list[np.ndarray]] = {}
    plans: list = []  # the plan of each step (None for policies without one)
    plan_ms, predict_ms = [], []
    realized: list[dict[int, tuple[np.ndarray, float]]] = []  # agents after each step
    while True:
        if frames is not None:
            from mp_planner.viz import draw_frame

            scene = info["scene"]
            for tid, xy in zip(scene.track_ids.tolist(), scene.current_xy, strict=True):
                trails.setdefault(tid, []).append(xy)
        t0 = time.perf_counter()
        action = policy.act(obs)
        act_ms.append(1e3 * (time.perf_counter() - t0))
        step = policy.telemetry()
        plan = step.plan
        plan_ms += [step.plan_ms] if np.isfinite(step.plan_ms) else []
        predict_ms += [step.predict_ms] if np.isfinite(step.predict_ms) else []
        fallbacks += plan is not None and plan.variant == "emergency"
        slacked += plan is not None and plan.variant == "soft"
        plans.append(plan)
        if frames is not None:
            frames.append(
                draw_frame(
                    info["scene"],
                    step.prediction,
                    plan,
                    trails,
                    title=f"{env.scenario} / {policy.name}  seed {seed}  "
                    f"t = {info['scene'].time:.1f} s",
                )
            )
        obs, _, terminated, truncated, info = env.step(action)
        speeds.append(float(obs["ego"][3]))
        headings.append(float(obs["ego"][2]))
        scene = info["scene"]
        if policy.plans:  # realized traffic, only needed to check the plans
            realized.append(
                {
                    int(tid): (scene.current_xy[a].copy(), float(scene.heading[a, -1]))
                    for a, tid in enumerate(scene.track_ids)
                }
            )
        ttc, dist = _scene_safety(scene)
        blocked.append(lane_ahead_blocked(scene))
        ttcs.append(ttc)
        dists.append(dist)
        if terminated or truncated:
            break
    steps = len(act_ms)
    chance_violated = chance_total = 0.0
    for k, plan in enumerate(plans):
        if plan is not None:
            v, t = chance_violations(plan, realized[k:])
            chance_violated += v
            chance_total += t
    ride = comfort(np.asarray(speeds), np.asarray(headings), env.dt) if steps >= 2 else None
    failure = classify(info["outcome"], scene, np.asarray(speeds[1:]), np.asarray(blocked))
    plan_ms, predict_ms = plan_ms or [float("nan")], predict_ms or [float("nan")]
    return EpisodeResult(
        scenario=env.scenario,
        policy=policy.name,
        seed=seed,
        outcome=info["outcome"],
        steps=steps,
        mean_speed_mps=float(np.mean(speeds[1:])),
        progress_m=float(info["route_progress"] - progress0),
        min_ttc_s=float(min(ttcs)),
        ttc_below_0_95_frac=float(np.mean(np.asarray(ttcs) < TTC_THRESHOLD)),
        min_distance_m=float(min(dists)),
        jerk_rms=ride.jerk_rms if ride else 0.0,
        comfort_violation_frac=ride.violation_frac if ride else 0.0,
        fallback_rate=fallbacks / steps,
        slack_rate=slacked / steps,
        chance_violated=chance_violated,
        chance_total=chance_total,
        policy_ms_median=float(np.median(act_ms)),
        policy_ms_p99=float(np.percentile(act_ms, 99)),
        plan_ms_median=float(np.median(plan_ms)),
        plan_ms_p99=float(np.percentile(plan_ms, 99)),
        predict_ms_median=float(np.median(predict_ms)),
        wall_s=time.perf_counter() - start,
        failure=failure.failure,
        collided_with=failure.collided_with,
        collision_side=failure.collision_side,
    )


@dataclass(frozen=True)
class EpisodeFailure:
    """An episode that raised instead of finishing: what ran and the error.

    Attributes:
        scenario, policy, seed: what ran (``seed`` reproduces it).
        error: ``"ExceptionType: message"``.
        traceback: the formatted traceback, from the process that ran the episode.
    """

    scenario: str
    policy: str
    seed: int
    error: str
    traceback: str


class RolloutError(RuntimeError):
    """Episodes of a :func:`rollout` failed (raised after every other episode finished)."""

    def __init__(self, failures: list[EpisodeFailure]) -> None:
        self.failures = failures
        lines = [f"{f.scenario} {f.policy} seed {f.seed}: {f.error}" for f in failures]
        super().__init__(f"{len(failures)} episode(s) failed:\n" + "\n".join(lines))


class RolloutInterrupted(KeyboardInterrupt):
    """Ctrl-C stopped a :func:`rollout`; ``results`` and ``failures`` hold what finished (in
    task order), the episodes under way were dropped."""

    def __init__(self, results: list[EpisodeResult], failures: list[EpisodeFailure]) -> None:
        super().__init__(f"interrupted after {len(results) + len(failures)} finished episode(s)")
        self.results, self.failures = results, failures


def summarize(results: list[EpisodeResult]) -> dict[str, object]:
    """Rates with Wilson 95 % intervals, and means / medians of the per-episode figures."""
    n = len(results)
    out: dict[str, object] = {"episodes": n}
    for outcome, key in (
        ("collision", "collision_rate"),
        ("off_road", "offroad_rate"),
        ("success", "success_rate"),
        ("timeout", "timeout_rate"),
    ):
        k = sum(r.outcome == outcome for r in results)
        out[key] = k / n
        out[f"{key}_ci95"] = wilson_interval(k, n)

    def column(name: str) -> np.ndarray:
        return np.array([getattr(r, name) for r in results], dtype=float)

    for name in (
        "mean_speed_mps",
        "progress_m",
        "ttc_below_0_95_frac",
        "jerk_rms",
        "comfort_violation_frac",
        "fallback_rate",
        "slack_rate",
    ):
        mean, lo, hi = mean_interval(column(name))
        out[name], out[f"{name}_ci95"] = mean, (lo, hi)
    out["failures"] = {c: sum(r.failure == c for r in results) for c in FAILURE_CLASSES}
    total = column("chance_total").sum()
    out["chance_violation_rate"] = float(column("chance_violated").sum() / total) if total else None
    out["min_ttc_s"] = float(np.median(column("min_ttc_s")))  # median of per-episode minima
    out["min_distance_m"] = float(np.median(column("min_distance_m")))
    for name in ("plan_ms_median", "predict_ms_median", "policy_ms_median"):
        out[name] = float(np.nanmedian(column(name))) if np.isfinite(column(name)).any() else None
    for name in ("plan_ms_p99", "policy_ms_p99"):
        out[name] = float(np.nanmax(column(name))) if np.isfinite(column(name)).any() else None
    return out


def _policy_and_env(scenario: str, policy_name: str, env_kwargs: dict):
    """A new policy and the env it drives (its ego driver), bound to each other."""
    policy = make_policy(policy_name)
    env = envs.make(scenario, ego_driver=policy.ego_driver, **env_kwargs)
    policy.bind_env(env)
    return policy, env


def _episode_task(
    scenario: str, policy_name: str, seed: int, env_kwargs: dict, frames=None
) -> EpisodeResult:
    policy, env = _policy_and_env(scenario, policy_name, env_kwargs)
    try:
        return run_episode(env, policy, seed, frames)
    finally:
        env.close()


def _failure(task: tuple[str, str, int], err: BaseException) -> EpisodeFailure:
    scenario, name, seed = task
    text = "".join(traceback.format_exception(err))
    return EpisodeFailure(scenario, name, seed, f"{type(err).__name__}: {err}", text)


def _guarded_task(
    scenario: str, policy_name: str, seed: int, env_kwargs: dict
) -> EpisodeResult | EpisodeFailure:
    """:func:`_episode_task` in a worker process; an exception comes back as a failure record
    with the worker's own traceback."""
    try:
        return _episode_task(scenario, policy_name, seed, env_kwargs)
    except Exception as err:
        return _failure((scenario, policy_name, seed), err)


def serial_episodes(
    tasks: list[tuple[str, str, int]], env_kwargs: dict | None = None
) -> Iterator[EpisodeResult | EpisodeFailure]:
    """Drives ``tasks`` (scenario, policy, seed) one after another in this process, yielding
    each episode's result (or failure, after which its policy and env are rebuilt). One
    policy and env serve consecutive tasks of the same scenario and policy, as a long run
    would use them."""
    env_kwargs = env_kwargs or {}
    cache: dict[tuple[str, str], tuple] = {}

    def drop() -> None:
        for _, old_env in cache.values():
            old_env.close()
        cache.clear()

    try:
        for scenario, name, seed in tasks:
            try:
                if (scenario, name) not in cache:
                    drop()
                    cache[(scenario, name)] = _policy_and_env(scenario, name, env_kwargs)
                policy, env = cache[(scenario, name)]
                yield run_episode(env, policy, seed)
            except Exception as err:
                drop()
                yield _failure((scenario, name, seed), err)
    finally:
        drop()


def _run_in_pool(tasks, env_kwargs: dict, workers: int, record) -> bool:
    """Runs ``tasks`` on ``workers`` processes, calling ``record(task, outcome)`` as each
    finishes; returns whether Ctrl-C interrupted (a terminal's reaches the workers too: their
    episodes under way end with KeyboardInterrupt and are dropped)."""
    interrupted = False

    def outcome_of(future):
        nonlocal interrupted
        try:
            return future.result()
        except KeyboardInterrupt:  # the worker's episode was interrupted: dropped
            interrupted = True
            return None
        except Exception as err:  # the worker process itself died (BrokenProcessPool)
            return _failure(futures[future], err)

    with ProcessPoolExecutor(max_workers=workers, initializer=_one_thread) as pool:
        futures = {pool.submit(_guarded_task, *t, env_kwargs): t for t in tasks}
        waiting = set(futures)
        try:
            for future in as_completed(futures):
                waiting.discard(future)
                if (outcome := outcome_of(future)) is not None:
                    record(futures[future], outcome)
        except KeyboardInterrupt:
            interrupted = True
            running = [f for f in waiting if not f.cancel()]
            tqdm.write(
                f"Ctrl-C: {len(waiting) - len(running)} episodes cancelled; of the "
                f"{len(running)} already handed to the workers, the interrupted are dropped"
            )
            for future in as_completed(running):  # queued ones still run to the end
                if (outcome := outcome_of(future)) is not None:
                    record(futures[future], outcome)
    return interrupted


def _one_thread() -> None:
    """Worker initializer: one torch thread per process, so W workers use W cores."""
    import torch

    torch.set_num_threads(1)


def rollout(
    scenarios: list[str],
    policy_names: list[str],
    episodes: int,
    seed: int,
    env_kwargs: dict | None = None,
    workers: int = 1,
    progress: bool = True,
    failures: list[EpisodeFailure] | None = None,
) -> list[EpisodeResult]:
    """Runs ``episodes`` seeded episodes of every policy on every scenario.

    With ``workers`` > 1 the episodes are spread over that many processes. An episode that
    raises (or whose worker process dies) does not stop the others: it is reported on the
    progress bar and appended to ``failures``; without that list, a :class:`RolloutError`
    naming every failed seed is raised once all other episodes finished. Ctrl-C cancels the
    episodes not yet started, drops those under way and raises :class:`RolloutInterrupted`
    holding every finished one.

    Returns:
        the finished episodes, in task order (scenario, policy, seed).
    """
    env_kwargs = env_kwargs or {}
    tasks = [(s, p, seed + i) for s in scenarios for p in policy_names for i in range(episodes)]
    bar = tqdm(total=len(tasks), disable=not progress, unit="episode")
    results: list[EpisodeResult] = []
    failed: list[EpisodeFailure] = []

    def record(task: tuple[str, str, int], outcome: EpisodeResult | EpisodeFailure) -> None:
        scenario, name, s = task
        if isinstance(outcome, EpisodeFailure):
            failed.append(outcome)
            tqdm.write(f"episode {scenario} {name} seed {s} FAILED: {outcome.error}")
            bar.set_postfix_str(f"{scenario} {name} seed {s}: FAILED ({len(failed)} so far)")
        else:
            results.append(outcome)
            bar.set_postfix_str(f"{scenario} {name} seed {s}: {outcome.outcome}")
        bar.update()

    interrupted = False
    try:
        if workers <= 1:
            for task, outcome in zip(tasks, serial_episodes(tasks, env_kwargs), strict=True):
                record(task, outcome)
        else:
            interrupted = _run_in_pool(tasks, env_kwargs, workers, record)
    except KeyboardInterrupt:
        interrupted = True
    bar.close()
    order = {t: i for i, t in enumerate(tasks)}
    results.sort(key=lambda r: order[(r.scenario, r.policy, r.seed)])
    failed.sort(key=lambda f: order[(f.scenario, f.policy, f.seed)])
    if interrupted:
        raise RolloutInterrupted(results, failed)
    if failures is None and failed:
        raise RolloutError(failed)
    if failures is not None:
        failures.extend(failed)
    return results


def provenance() -> dict[str, object]:
    """What produced a table: the git commit (``dirty`` if the tree had changes), the versions
    that change closed-loop behaviour, and torch's CPU kernels (``torch_cpu``: AVX2, AVX512,
    ...; they round differently, which can change a seeded episode's outcome)."""
    import subprocess
    from importlib.metadata import PackageNotFoundError, version

    root = Path(__file__).resolve().parent.parent
    try:
        commit = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, check=True
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=root,
                capture_output=True,
                text=True,
                check=True,
            ).stdout.strip()
        )
    except (OSError, subprocess.CalledProcessError):  # not a git checkout (an installed wheel)
        commit, dirty = None, None
    versions = {}
    for name in ("highway-env", "gymnasium", "torch", "numpy", "cvxpy", "piqp", "osqp"):
        try:
            versions[name] = version(name)
        except PackageNotFoundError:
            versions[name] = None
    import torch

    return {
        "commit": commit,
        "dirty": dirty,
        "python": sys.version.split()[0],
        **versions,
        "torch_cpu": torch.backends.cpu.get_cpu_capability(),
    }


def _fmt_rate(s: dict, key: str) -> str:
    lo, hi = s[f"{key}_ci95"]
    return f"{100 * s[key]:.0f} [{100 * lo:.0f}-{100 * hi:.0f}]"


def format_table(groups: list[dict]) -> str:
    """A table with one row per (scenario, policy) group of the JSON report."""
    width = max([17] + [len(g["policy"]) + 2 for g in groups])
    head = (
        f"{'scenario':<13}{'policy':<{width}}{'n':>4}  {'collision %':<14}{'success %':<14}"
        f"{'speed':>6}{'progress':>9}{'minTTC':>7}{'fallback':>9}{'slack':>7}{'chance':>8}"
        f"{'plan ms':>8}"
    )
    lines = [head, "-" * len(head)]
    for g in groups:
        s = g["summary"]
        plan = "-" if s["plan_ms_median"] is None else f"{s['plan_ms_median']:.1f}"
        rate = s["chance_violation_rate"]
        chance = "-" if rate is None else f"{100 * rate:.1f}%"
        lines.append(
            f"{g['scenario']:<13}{g['policy']:<{width}}{s['episodes']:>4}  "
            f"{_fmt_rate(s, 'collision_rate'):<14}{_fmt_rate(s, 'success_rate'):<14}"
            f"{s['mean_speed_mps']:>6.1f}{s['progress_m']:>9.0f}{s['min_ttc_s']:>7.1f}"
            f"{100 * s['fallback_rate']:>8.1f}%{100 * s['slack_rate']:>6.1f}%{chance:>8}{plan:>8}"
        )
    return "\n".join(lines)


def _policies(text: str) -> list[str]:
    """Comma-separated ``NAME`` or ``NAME@CHECKPOINT`` specs, each checked."""
    specs = [t.strip() for t in text.split(",")]
    for spec in specs:
        try:
            _, checkpoint = parse_policy_spec(spec)
        except ValueError as err:
            raise argparse.ArgumentTypeError(str(err)) from None
        if checkpoint is not None and not Path(checkpoint).is_file():
            raise argparse.ArgumentTypeError(f"no checkpoint file {checkpoint!r} (in {spec!r})")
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
        default="intersection",
        help=f"comma-separated scenario names or 'all' ({scenario_help})",
    )
    parser.add_argument(
        "--policy",
        type=_policies,
        default="mpc-multipath",
        help="ego policy (see --list-policies); network policies take NAME@CHECKPOINT",
    )
    parser.add_argument(
        "--compare",
        type=_policies,
        default=None,
        help="comma-separated policies to run on the same seeds (overrides --policy)",
    )
    parser.add_argument(
        "--checkpoint",
        nargs="+",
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
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.list_policies:
        for name in POLICIES:
            doc = (POLICIES[name].__doc__ or "").strip().splitlines()
            at = "[@CKPT]" if POLICIES[name].takes_checkpoint else ""
            print(f"{name + at:<26}{doc[0] if doc else ''}")
        return 0
    scenarios = args.scenario  # argparse runs `type` on string defaults too: always a list
    policies = list(args.compare or args.policy)
    for path in args.checkpoint:
        try:
            policies.append(checkpoint_policy(path))
        except (FileNotFoundError, ValueError) as err:  # CheckpointError is a ValueError
            parser.error(f"--checkpoint {path}: {err}")
    for spec in policies:  # a missing default checkpoint fails here, before any episode
        try:
            make_policy(spec)
        except (FileNotFoundError, ValueError) as err:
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
    if args.gif:
        from mp_planner.viz import save_gif

        frames: list[np.ndarray] = []
        _episode_task(scenarios[0], policies[0], args.seed, env_kwargs, frames)
        path = save_gif(frames, args.gif, fps=1.0 / envs.DT, every=args.gif_every)
        print(f"wrote {path} ({len(frames)} steps, every {args.gif_every} kept)")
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
        )
    except RolloutInterrupted as stop:
        interrupted, results, failures = True, stop.results, stop.failures
        total = len(scenarios) * len(policies) * args.episodes
        print(
            f"interrupted: {len(results) + len(failures)} of {total} episodes finished; "
            "their results follow",
            file=sys.stderr,
        )
    groups = []
    made_by = provenance()
    for scenario in scenarios:
        for policy in policies:
            rows = [r for r in results if r.scenario == scenario and r.policy == policy]
            failed = [f for f in failures if f.scenario == scenario and f.policy == policy]
            groups.append(
                {
                    "scenario": scenario,
                    "policy": policy,
                    "episodes": len(rows),
                    "seed": args.seed,
                    "summary": summarize(rows) if rows else None,
                    "per_episode": [asdict(r) for r in rows],
                    "failed": [asdict(f) for f in failed],
                    "interrupted": interrupted,
                    "provenance": made_by,
                }
            )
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


if __name__ == "__main__":
    sys.exit(main())
