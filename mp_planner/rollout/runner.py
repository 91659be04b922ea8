"""Many seeded episodes: in this process or on a pool of worker processes, an episode that
raises reported with its seed while the others finish, Ctrl-C keeping what finished."""

from __future__ import annotations

import traceback
from collections.abc import Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from typing import TYPE_CHECKING

from tqdm import tqdm

import envs
from mp_planner.rollout.episode import EpisodeFailure, EpisodeResult, run_episode
from policies import make_policy, parse_policy_spec

if TYPE_CHECKING:
    from mp_planner.rollout.store import ResultStore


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
    scenario: str, policy_name: str, seed: int, env_kwargs: dict, frames=None, trace=None
) -> EpisodeResult:
    """One episode with a new policy and env (closed afterwards); ``frames`` and ``trace``
    as in :func:`~.episode.run_episode`."""
    policy, env = _policy_and_env(scenario, policy_name, env_kwargs)
    try:
        return run_episode(env, policy, seed, frames, trace)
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
                yield run_episode(env, policy, seed)
            except Exception as err:
                drop()
                yield _failure((scenario, name, seed), err)
    finally:
        drop()


def _run_in_pool(tasks, env_kwargs: dict, workers: int, record) -> bool:
    """Runs ``tasks`` on ``workers`` processes, calling ``record(task, outcome)`` as each
    finishes; returns whether Ctrl-C interrupted (a terminal's reaches the workers too: their
    episodes under way end with KeyboardInterrupt and are dropped).

    A worker process that dies (killed, out of memory, a crash in C) breaks the pool, and
    with it every episode not yet finished: those run again on a fresh pool. An episode
    caught in two broken pools is recorded as failed, so one that kills its worker every
    time ends; the episode running beside it may fail with it (a rerun with ``--results``
    completes both)."""
    interrupted = False
    strikes: dict[tuple, int] = {}
    pending = list(tasks)
    broken: list[tuple] = []

    def outcome_of(future, task):
        nonlocal interrupted
        try:
            return future.result()
        except KeyboardInterrupt:  # the worker's episode was interrupted: dropped
            interrupted = True
        except BrokenProcessPool:  # a worker died: rerun on a fresh pool
            broken.append(task)
        except Exception as err:  # the task could not be sent or returned
            return _failure(task, err)
        return None

    while pending and not interrupted:
        broken.clear()
        with ProcessPoolExecutor(max_workers=workers, initializer=_one_thread) as pool:
            futures = {pool.submit(_guarded_task, *t, env_kwargs): t for t in pending}
            waiting = set(futures)
            try:
                for future in as_completed(futures):
                    waiting.discard(future)
                    if (outcome := outcome_of(future, futures[future])) is not None:
                        record(futures[future], outcome)
            except KeyboardInterrupt:
                interrupted = True
                running = [f for f in waiting if not f.cancel()]
                tqdm.write(
                    f"Ctrl-C: {len(waiting) - len(running)} episodes cancelled; of the "
                    f"{len(running)} already handed to the workers, the interrupted are dropped"
                )
                for future in as_completed(running):  # queued ones still run to the end
                    if (outcome := outcome_of(future, futures[future])) is not None:
                        record(futures[future], outcome)
        pending = []
        for task in list(broken):
            strikes[task] = strikes.get(task, 0) + 1
            if strikes[task] < 2:
                pending.append(task)
            else:
                died = BrokenProcessPool("its worker process died in two pools in a row")
                record(task, _failure(task, died))
        if pending and not interrupted:
            tqdm.write(
                f"a worker process died: the {len(pending)} episodes not finished run again "
                "on a fresh pool"
            )
    return interrupted


def _ray_task(
    scenario: str, policy_name: str, seed: int, env_kwargs: dict
) -> EpisodeResult | EpisodeFailure:
    """:func:`_guarded_task` as a Ray task: one torch thread, as in a local worker, so a
    seeded episode is the same on either."""
    _one_thread()
    return _guarded_task(scenario, policy_name, seed, env_kwargs)


def _run_on_ray(tasks, env_kwargs: dict, address: str, record) -> bool:
    """Runs ``tasks`` as Ray tasks (one CPU each) on the cluster at ``address``, calling
    ``record`` as each finishes; Ray reruns a task whose worker died (twice at most), after
    which it is recorded as failed. Returns whether Ctrl-C interrupted (the tasks not
    finished are cancelled)."""
    import ray

    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    remote = ray.remote(num_cpus=1, max_retries=2)(_ray_task)
    refs = {remote.remote(*t, env_kwargs): t for t in tasks}
    waiting = list(refs)
    try:
        while waiting:
            done, waiting = ray.wait(waiting, num_returns=1)
            for ref in done:
                try:
                    outcome = ray.get(ref)
                except ray.exceptions.RayError as err:  # its worker died more than twice
                    outcome = _failure(refs[ref], err)
                record(refs[ref], outcome)
    except KeyboardInterrupt:
        for ref in waiting:
            ray.cancel(ref, force=True)
        tqdm.write(f"Ctrl-C: {len(waiting)} Ray tasks not finished were cancelled")
        return True
    return False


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
    store: ResultStore | None = None,
    ray_address: str | None = None,
) -> list[EpisodeResult]:
    """Runs ``episodes`` seeded episodes of every policy on every scenario.

    With ``workers`` > 1 the episodes are spread over that many processes; with
    ``ray_address`` they are Ray tasks on that cluster instead (``workers`` is then the
    cluster's business). With a ``store`` (:mod:`.store`), the episodes it holds are read
    from it and not run, and every episode that finishes is written to it at once. An episode that
    raises (or whose worker process dies) does not stop the others: it is reported on the
    progress bar and appended to ``failures``; without that list, a :class:`RolloutError`
    naming every failed seed is raised once all other episodes finished. Ctrl-C cancels the
    episodes not yet started, drops those under way and raises :class:`RolloutInterrupted`
    holding every finished one.

    Each policy spec is written canonically first (:class:`~policies.base.PolicySpec`:
    options sorted, booleans lowercased), so that the same settings give the same episode
    records and store keys however a caller orders them.

    Returns:
        the finished episodes, in task order (scenario, policy, seed).

    Raises:
        ValueError: a policy spec does not parse (:func:`~policies.base.parse_policy_spec`).
    """
    env_kwargs = env_kwargs or {}
    policy_names = [str(parse_policy_spec(p)) for p in policy_names]
    tasks = [(s, p, seed + i) for s in scenarios for p in policy_names for i in range(episodes)]
    all_tasks = tasks
    results: list[EpisodeResult] = []
    failed: list[EpisodeFailure] = []
    keys = store.keys(tasks, env_kwargs) if store is not None else {}
    if store is not None:
        stored = {t: store.get(k) for t, k in keys.items()}
        results = [r for r in stored.values() if r is not None]
        tasks = [t for t in tasks if stored[t] is None]
        if progress or results:
            tqdm.write(
                f"{store.root}: {len(results)} of {len(all_tasks)} episodes already stored; "
                f"running the other {len(tasks)}"
            )
    bar = tqdm(total=len(tasks), disable=not progress, unit="episode")

    def record(task: tuple[str, str, int], outcome: EpisodeResult | EpisodeFailure) -> None:
        scenario, name, s = task
        if isinstance(outcome, EpisodeFailure):
            failed.append(outcome)
            tqdm.write(f"episode {scenario} {name} seed {s} FAILED: {outcome.error}")
            bar.set_postfix_str(f"{scenario} {name} seed {s}: FAILED ({len(failed)} so far)")
        else:
            if store is not None:
                store.put(keys[task], outcome)
            results.append(outcome)
            bar.set_postfix_str(f"{scenario} {name} seed {s}: {outcome.outcome}")
        bar.update()

    interrupted = False
    try:
        if ray_address is not None:
            interrupted = _run_on_ray(tasks, env_kwargs, ray_address, record)
        elif workers <= 1:
            for task, outcome in zip(tasks, serial_episodes(tasks, env_kwargs), strict=True):
                record(task, outcome)
        else:
            interrupted = _run_in_pool(tasks, env_kwargs, workers, record)
    except KeyboardInterrupt:
        interrupted = True
    bar.close()
    order = {t: i for i, t in enumerate(all_tasks)}
    results.sort(key=lambda r: order[(r.scenario, r.policy, r.seed)])
    failed.sort(key=lambda f: order[(f.scenario, f.policy, f.seed)])
    if interrupted:
        raise RolloutInterrupted(results, failed)
    if failures is None and failed:
        raise RolloutError(failed)
    if failures is not None:
        failures.extend(failed)
    return results
