"""Rollout throughput: the same seeded episodes in this process, on 2 local worker processes
and as Ray tasks on a local 2-CPU head (wall time, pool and cluster start-up included, as a
user's run pays them)."""

from __future__ import annotations

import os
import time


def bench_rollouts(scenario: str, policy: str, episodes: int, duration: float | None) -> dict:
    """Episodes per second of ``episodes`` seeded episodes (seeds 20000…) three ways.

    Returns:
        ``{"serial": {...}, "local_2_workers": {...}, "ray_2_cpus": {...}}``, each with
        ``wall_s`` and ``episodes_per_s``; ``ratio_2_workers`` (local 2 workers over serial)
        and ``ray_over_local`` (Ray over local 2 workers), plus what ran.
    """
    from mp_planner.rollout import rollout

    env_kwargs = {} if duration is None else {"duration": duration}
    tasks = dict(
        scenarios=[scenario],
        policy_names=[policy],
        episodes=episodes,
        seed=20000,
        env_kwargs=env_kwargs,
        progress=False,
    )
    out: dict = {"scenario": scenario, "policy": policy, "episodes": episodes}

    def timed(name: str, **how) -> list:
        start = time.perf_counter()
        results = rollout(**tasks, **how)
        wall = time.perf_counter() - start
        out[name] = {"wall_s": wall, "episodes_per_s": episodes / wall}
        return results

    serial = timed("serial", workers=1)
    local = timed("local_2_workers", workers=2)
    import ray

    os.environ.setdefault("RAY_worker_niceness", "0")  # Ray's default 15 starves behind load
    # a new local instance otherwise writes ~/.ray/auth_token, after which a `ray start`
    # cluster (the tests') refuses this machine's drivers
    os.environ.setdefault("RAY_AUTH_MODE", "disabled")
    start = time.perf_counter()
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        on_ray = rollout(**tasks, ray_address="local")
    finally:
        ray.shutdown()
    wall = time.perf_counter() - start
    out["ray_2_cpus"] = {"wall_s": wall, "episodes_per_s": episodes / wall}
    out["ratio_2_workers"] = (
        out["local_2_workers"]["episodes_per_s"] / (out["serial"]["episodes_per_s"])
    )
    out["ray_over_local"] = (
        out["ray_2_cpus"]["episodes_per_s"] / (out["local_2_workers"]["episodes_per_s"])
    )
    outcomes = [[r.outcome for r in rs] for rs in (serial, local, on_ray)]
    out["same_outcomes"] = outcomes[0] == outcomes[1] == outcomes[2]
    return out
