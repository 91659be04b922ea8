"""Simulator-side benchmarks: the env step (DrivingEnv against bare highway-env, in lockstep),
a whole policy step against the bare step of the same traffic, and TorchRL collection."""

from __future__ import annotations

import functools
import gc
import statistics
import time

import numpy as np
import torch

import envs
from envs.scenarios import sim_config, traffic_profile


class _BareSim:
    """The bare highway-env env of a scenario's config, reset and stepped under the
    scenario's traffic profile, to run in lockstep beside a DrivingEnv."""

    def __init__(self, scenario: str) -> None:
        self.spec = envs.get_spec(scenario)
        with traffic_profile(self.spec.traffic):
            self.env = self.spec.sim_class(config=sim_config(self.spec, None))

    def reset(self, seed: int) -> None:
        with traffic_profile(self.spec.traffic):
            self.env.reset(seed=seed)

    def step(self, action: np.ndarray) -> None:
        with traffic_profile(self.spec.traffic):
            self.env.step(action)


def bench_env(scenario: str, steps: int) -> dict[str, float]:
    """Median ms per step of DrivingEnv and of bare highway-env, in lockstep.

    Both run the same config, seeds and (zero) actions, so they simulate the very same
    traffic; both are reset with the next seed whenever the DrivingEnv episode ends. The ratio
    is therefore the cost of scene extraction and the observation alone.
    """
    action = np.zeros(2)
    env, bare = envs.make(scenario), _BareSim(scenario)

    def reset(seed: int) -> None:
        env.reset(seed=seed)
        bare.reset(seed)

    wrapped, raw, seed = [], [], 0
    reset(seed)
    while len(wrapped) < steps:
        start = time.perf_counter()
        _, _, term, trunc, _ = env.step(action)
        mid = time.perf_counter()
        bare.step(action)
        end = time.perf_counter()
        wrapped.append(mid - start)
        raw.append(end - mid)
        if term or trunc:
            seed += 1
            reset(seed)
    wrapped_ms = 1e3 * statistics.median(wrapped)
    raw_ms = 1e3 * statistics.median(raw)
    return {
        "driving_env_ms": wrapped_ms,
        "highway_env_ms": raw_ms,
        "driving_env_steps_per_s": 1e3 / wrapped_ms,
        "highway_env_steps_per_s": 1e3 / raw_ms,
        "ratio": wrapped_ms / raw_ms,
    }


def bench_policy(scenario: str, policy_name: str, steps: int) -> dict[str, float]:
    """Policy step and solve times against the bare simulator step, in lockstep.

    The DrivingEnv is driven by the policy; the bare highway-env env of the same config and
    seed gets the same actions, so both simulate the same traffic. Episodes restart with the
    next seed.
    """
    from policies import make_policy

    env, bare = envs.make(scenario), _BareSim(scenario)
    policy = make_policy(policy_name)
    policy.bind_env(env)

    def reset(seed: int):
        obs, _ = env.reset(seed=seed)
        bare.reset(seed)
        policy.reset(obs, env.road_map)
        return obs

    act_s, sim_s, solve_ms, seed = [], [], [], 0
    parts: dict[str, list[float]] = {"predict_ms": [], "plan_ms": []}
    obs = reset(seed)
    while len(act_s) < steps:
        start = time.perf_counter()
        action = policy.act(obs)
        mid = time.perf_counter()
        bare.step(action)
        end = time.perf_counter()
        act_s.append(mid - start)
        sim_s.append(end - mid)
        step = policy.telemetry()
        if step.plan is not None:
            solve_ms.append(step.plan.solve_ms)
        for part, values in parts.items():
            if np.isfinite(getattr(step, part)):
                values.append(getattr(step, part))
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            seed += 1
            obs = reset(seed)
    policy_ms = 1e3 * statistics.median(act_s)
    sim_ms = 1e3 * statistics.median(sim_s)
    out = {"policy_ms": policy_ms, "highway_env_ms": sim_ms, "ratio": policy_ms / sim_ms}
    for part, values in parts.items():  # what dominates a step (MPC policies time both)
        if values:
            out[f"{part}_median"] = float(np.median(values))
    if solve_ms:
        out["solve_ms_median"] = float(np.median(solve_ms))
        out["solve_ms_p99"] = float(np.percentile(solve_ms, 99))
    return out


def _random_policy(td):
    td.set("action", torch.rand(2) * 2 - 1)
    return td


def bench_collector(
    scenario: str, frames: int, make=None, policy=None, per_batch: int | None = None
) -> dict[str, float]:
    """Frames/s of Collector (1 worker) and MultiSyncCollector (2 workers) over ``frames``
    timed frames in batches of ``per_batch`` (default: a fifth of them), after one untimed
    batch: of the envs that ``make(worker, workers)`` builds (default: the scenario's TorchRL
    env) driven by ``policy`` (default: uniform random actions). A maker that seeds its
    episodes gives the two workers the one worker's seeds between them (as PPO training does),
    so both configurations drive the same episodes: a step's cost varies several fold between
    episodes."""
    from torchrl.collectors import Collector, MultiSyncCollector

    make = make or (lambda worker, workers: functools.partial(envs.make_torchrl, scenario))
    policy = policy or _random_policy
    per_batch = per_batch or max(frames // 5, 10)
    results = {}
    for label, build in (
        (
            "collector_1_worker",
            lambda: Collector(
                make(0, 1), policy, frames_per_batch=per_batch, total_frames=frames + per_batch
            ),
        ),
        (
            "multisync_2_workers",
            lambda: MultiSyncCollector(
                [make(0, 2), make(1, 2)],
                policy,
                frames_per_batch=per_batch,
                total_frames=frames + per_batch,
            ),
        ),
    ):
        collector = build()
        it = iter(collector)
        next(it)  # warm-up batch: worker start and first resets are not timed
        start = time.perf_counter()
        count = sum(batch.numel() for batch in it)
        results[f"{label}_frames_per_s"] = count / (time.perf_counter() - start)
        collector.shutdown()
        # torchrl 0.14's multi-process collector leaves its weight-sync scheme to the scheme's
        # __del__, which puts a stop message on a multiprocessing queue: run at interpreter
        # exit, that starts a feeder thread, which never starts then, and the process hangs
        # after writing its report (``--only rl``); collected here, it runs now
        del it, collector
        gc.collect()
    results["ratio"] = (
        results["multisync_2_workers_frames_per_s"] / results["collector_1_worker_frames_per_s"]
    )
    results["frames_per_batch"] = per_batch
    return results


def bench_rl_collector(scenario: str, frames: int, per_batch: int) -> dict[str, float]:
    """:func:`bench_collector` of what PPO training collects: the learned planner's env
    (:func:`mp_planner.rl.train.make_env`, default action, observation and reward) driven by a
    fresh actor, in batches of ``per_batch`` frames (training's: ``PpoConfig.frames_per_batch``;
    two workers wait for each other at the end of every batch, so the batch is part of what is
    measured)."""
    from dataclasses import asdict

    from mp_planner.rl.agent import make_actor
    from mp_planner.rl.env import RewardConfig
    from mp_planner.rl.train import make_env, worker_seeds

    reward = asdict(RewardConfig())

    def make(worker: int, workers: int):
        seeds = worker_seeds(100_000, worker, workers, 0)[:1000]
        return functools.partial(make_env, scenario, seeds, "acceleration", reward, "nearest")

    return bench_collector(
        scenario, frames, make=make, policy=make_actor("acceleration"), per_batch=per_batch
    )
