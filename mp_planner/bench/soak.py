"""Soak: many episodes in one process, watching resident memory for leaks.

Every episode runs through :func:`mp_planner.rollout.serial_episodes` (one policy and env
reused across episodes, as a long single-process run uses them); after each, the garbage
collector runs and the process's resident set (``/proc/self/statm``) is read. The first
episode warms caches (imports, rasterizer tiles, solver set-up), so growth is counted from
after it to the end.
"""

from __future__ import annotations

import gc
import os
import time

import numpy as np
from tqdm import tqdm

from mp_planner.rollout import EpisodeFailure, serial_episodes


def resident_mb() -> float:
    """This process's resident set size now, MB (2^20 bytes)."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def soak(
    episodes: int,
    scenario: str = "intersection",
    policy: str = "mpc-multipath",
    duration: float | None = 2.0,
    seed: int = 50_000,
    progress: bool = True,
) -> dict:
    """Drives ``episodes`` seeded episodes (seeds ``seed`` …) in this process.

    Returns:
        ``rss_before_mb`` (before the first episode), ``rss_start_mb`` (after it),
        ``rss_end_mb``, ``growth_mb`` (end − start), ``slope_mb_per_100`` (least-squares slope
        over the second half of the run), ``rss_mb`` every episode, the outcome counts and
        ``wall_s``.

    Raises:
        RuntimeError: an episode failed (its seed and error).
    """
    if episodes < 2:
        raise ValueError(f"a soak needs >= 2 episodes (the first warms up), got {episodes}")
    env_kwargs = {} if duration is None else {"duration": duration}
    tasks = [(scenario, policy, seed + i) for i in range(episodes)]
    gc.collect()
    before = resident_mb()
    rss: list[float] = []
    outcomes: dict[str, int] = {}
    start = time.perf_counter()
    bar = tqdm(total=episodes, desc=f"soak {policy}", unit="episode", disable=not progress)
    for result in serial_episodes(tasks, env_kwargs):
        if isinstance(result, EpisodeFailure):
            raise RuntimeError(f"soak episode seed {result.seed} failed: {result.error}")
        outcomes[result.outcome] = outcomes.get(result.outcome, 0) + 1
        gc.collect()
        rss.append(resident_mb())
        bar.set_postfix(rss_mb=f"{rss[-1]:.0f}")
        bar.update()
    bar.close()
    half = np.arange(episodes // 2, episodes)
    slope = float(np.polyfit(half, np.asarray(rss)[half], 1)[0]) if len(half) >= 2 else 0.0
    return {
        "episodes": episodes,
        "scenario": scenario,
        "policy": policy,
        "duration_s": duration,
        "rss_before_mb": before,
        "rss_start_mb": rss[0],
        "rss_end_mb": rss[-1],
        "growth_mb": rss[-1] - rss[0],
        "slope_mb_per_100": 100.0 * slope,
        "target_growth_mb": 50.0,
        "outcomes": outcomes,
        "rss_mb": rss,
        "wall_s": time.perf_counter() - start,
    }
