"""Many seeded episodes: in this process or on a pool of worker processes, an episode that
raises reported with its seed while the others finish, Ctrl-C keeping what finished."""

from __future__ import annotations

import traceback
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass

from tqdm import tqdm

import envs
from mp_planner.rollout import episode
from mp_planner.rollout.episode import EpisodeResult
from policies import make_policy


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


def _policy_and_env(scenario: str, policy_name: str, env_kwargs: dict):
    """A new policy and the env it drives (its ego driver), bound to each other."""
    policy = make_policy(policy_name)
    env = envs.make(scenario, ego_driver=policy.ego_driver, **env_kwargs)
    policy.bind_env(env)
    return policy, env


def episode_task(
    scenario: str, policy_name: str, seed: int, env_kwargs: dict, frames=None
) -> EpisodeResult:
    """One episode with a new policy and env (closed afterwards); ``frames`` as in
    :func:`~.episode.run_episode`."""
    policy, env = _policy_and_env(scenario, policy_name, env_kwargs)
    try:
        return episode.run_episode(env, policy, seed, frames)
    finally:
        env.close()


def _failure(task: tuple[str, str, int], err: BaseException) -> EpisodeFailure:
    scenario, name, seed = task
    text = "".join(traceback.format_exception(err))
    return EpisodeFailure(scenario, name, seed, f"{type(err).__name__}: {err}", text)


def _guarded_task(
    scenario: str, policy_name: str, seed: int, env_kwargs: dict
) -> EpisodeResult | EpisodeFailure:
    """:func:`episode_task` in a worker process; an exception comes back as a failure record
    with the worker's own traceback."""
    try:
        return episode_task(scenario, policy_name, seed, env_kwargs)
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
                yield episode.run_episode(env, policy, seed)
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
