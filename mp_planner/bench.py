"""Benchmarks: ``python -m mp_planner.bench [--quick] [--json OUT]``.

Prints median figures measured on the machine at hand, side by side in one run:

- ``env``: ms per policy step of :class:`envs.DrivingEnv` against the bare highway-env env of
  the same config, stepped in lockstep on the same seeds and actions (so the ratio is the cost
  of scene extraction and the observation), per scenario;
- ``policy``: ms of a whole ego policy step (observe + predict + plan, e.g. ``mpc-cv``) and
  of the planner's solves alone, against the bare highway-env step of the same traffic (the
  bare env is stepped in lockstep with the policy's actions), per scenario;
- ``raster``: median ms to rasterize one highway scene (the ego and 20 vehicles; road tiles
  cached, as in training);
- ``collector``: TorchRL ``Collector`` frames/s with 1 worker against ``MultiSyncCollector``
  with 2 workers, on the same scenario and a random policy.
"""

from __future__ import annotations

import argparse
import functools
import statistics
import sys
import time

import numpy as np
import torch
from tqdm import tqdm

import envs
from envs.scenarios import sim_config, traffic_profile
from mp_planner.io import write_json_atomic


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
    obs = reset(seed)
    while len(act_s) < steps:
        start = time.perf_counter()
        action = policy.act(obs)
        mid = time.perf_counter()
        bare.step(action)
        end = time.perf_counter()
        act_s.append(mid - start)
        sim_s.append(end - mid)
        plan = getattr(policy, "last_plan", None)
        if plan is not None:
            solve_ms.append(plan.solve_ms)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            seed += 1
            obs = reset(seed)
    policy_ms = 1e3 * statistics.median(act_s)
    sim_ms = 1e3 * statistics.median(sim_s)
    out = {"policy_ms": policy_ms, "highway_env_ms": sim_ms, "ratio": policy_ms / sim_ms}
    if solve_ms:
        out["solve_ms_median"] = float(np.median(solve_ms))
        out["solve_ms_p99"] = float(np.percentile(solve_ms, 99))
    return out


def bench_raster(scenes: int) -> dict[str, float]:
    """Median ms per scene of :class:`mp_planner.raster.Rasterizer` on highway scenes."""
    from mp_planner.raster import Rasterizer

    env = envs.make("highway")
    _, info = env.reset(seed=0)
    raster = Rasterizer(env.road_map)
    pictured = []
    for _ in range(scenes):
        scene = info["scene"]
        raster.render(scene)  # road tiles of this window, cached from here on
        start = time.perf_counter()
        raster.render(scene)
        pictured.append(time.perf_counter() - start)
        _, _, term, trunc, info = env.step(np.zeros(2))
        if term or trunc:
            _, info = env.reset(seed=len(pictured))
    return {"ms_per_scene": 1e3 * statistics.median(pictured), "agents": scene.num_agents}


def _highway_scenes(count: int, seed: int = 0) -> list:
    """``count`` consecutive highway scenes of an idle ego (20 vehicles)."""
    env = envs.make("highway")
    _, info = env.reset(seed=seed)
    scenes = []
    for _ in range(count):
        scenes.append(info["scene"])
        _, _, term, trunc, info = env.step(np.zeros(2))
        if term or trunc:
            _, info = env.reset(seed=seed + len(scenes))
    env.close()
    return scenes


def _first_agents(scene, n: int):
    """The scene with only its first ``n`` agents (the ego first)."""
    from dataclasses import replace

    keep = slice(0, n)
    return replace(
        scene,
        track_ids=scene.track_ids[keep],
        xy=scene.xy[keep],
        heading=scene.heading[keep],
        speed=scene.speed[keep],
        length=scene.length[keep],
        width=scene.width[keep],
        valid=scene.valid[keep],
    )


def bench_prediction(
    checkpoint: str | None, scenes: int, agents: tuple[int, ...] = (1, 5, 10, 20)
) -> dict[str, dict[str, float]]:
    """Median ms of one MultiPath ``predict`` (every other agent of the scene, one forward
    pass) on highway scenes cut to the ego + n agents."""
    from mp_planner.predictors import make_predictor

    predictor = make_predictor("multipath", checkpoint=checkpoint)
    frames = _highway_scenes(scenes)
    out = {}
    for n in agents:
        times = []
        for scene in frames:
            cut = _first_agents(scene, n + 1)
            predictor.predict(cut)  # road tiles of this window cached from here on
            start = time.perf_counter()
            predictor.predict(cut)
            times.append(time.perf_counter() - start)
        ms = 1e3 * statistics.median(times)
        out[str(n)] = {"ms_per_scene": ms, "ms_per_agent": ms / n}
    return out


def bench_training(checkpoint: str | None, steps: int, batch_size: int = 16) -> dict[str, float]:
    """Training steps (forward, backward, AdamW) of the shipped model's config on highway
    windows: agent samples/s and windows/s (the futures are zeros: timing only)."""
    import torch

    from mp_planner.data.windows import collate_windows, cover_windows, window_item
    from mp_planner.models.checkpoint import load_checkpoint
    from mp_planner.predictors.learned import CHECKPOINT_DIR, scene_agents
    from mp_planner.raster import Rasterizer
    from mp_planner.train import compute_loss

    net, _ = load_checkpoint(checkpoint or CHECKPOINT_DIR / "multipath.pt")
    cfg = net.config
    items, raster = [], None
    for scene in _highway_scenes(batch_size * 2):
        raster = raster or Rasterizer(scene.road_map, cfg.raster)
        for centre, members in cover_windows(scene.current_xy, cfg.window_half_extent):
            item = window_item(scene_agents(scene), scene.valid, members, centre, raster)
            item["future"] = np.zeros((len(members), cfg.horizon, 2), np.float32)
            item["future_valid"] = np.ones((len(members), cfg.horizon), bool)
            items.append(item)
    batches = [collate_windows(items[i : i + batch_size]) for i in range(0, len(items), batch_size)]
    batches = [b for b in batches if len(b["raster"]) == batch_size]
    net.train()
    optimizer = torch.optim.AdamW(net.parameters(), lr=1e-4)
    times, agents = [], []
    for i in range(steps + 2):
        batch = batches[i % len(batches)]
        start = time.perf_counter()
        loss = compute_loss(net, batch)["loss"]
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
        if i >= 2:  # the first steps warm up allocators
            times.append(time.perf_counter() - start)
            agents.append(len(batch["future"]))
    return {
        "agent_samples_per_s": float(sum(agents) / sum(times)),
        "windows_per_s": float(batch_size * len(times) / sum(times)),
        "agents_per_window": float(np.mean(agents) / batch_size),
        "batch_windows": batch_size,
    }


def _random_policy(td):
    td.set("action", torch.rand(2) * 2 - 1)
    return td


def bench_collector(scenario: str, frames: int) -> dict[str, float]:
    """Frames/s of Collector (1 worker) and MultiSyncCollector (2 workers)."""
    from torchrl.collectors import Collector, MultiSyncCollector

    make = functools.partial(envs.make_torchrl, scenario)
    per_batch = max(frames // 5, 10)
    results = {}
    for label, build in (
        (
            "collector_1_worker",
            lambda: Collector(
                make, _random_policy, frames_per_batch=per_batch, total_frames=frames + per_batch
            ),
        ),
        (
            "multisync_2_workers",
            lambda: MultiSyncCollector(
                [make, make],
                _random_policy,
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
    results["ratio"] = (
        results["multisync_2_workers_frames_per_s"] / results["collector_1_worker_frames_per_s"]
    )
    return results


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mp_planner.bench", description=__doc__)
    parser.add_argument("--quick", action="store_true", help="few steps: a smoke run")
    parser.add_argument("--json", default=None, help="write the figures to this file")
    parser.add_argument("--collector-scenario", default="intersection", choices=envs.SCENARIOS)
    parser.add_argument("--policy", default="mpc-cv", help="ego policy of the policy bench")
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="MultiPath checkpoint of the prediction benches (default: shipped)",
    )
    parser.add_argument(
        "--only",
        nargs="*",
        default=None,
        choices=("env", "policy", "raster", "prediction", "training", "collector"),
        help="run only these sections",
    )
    args = parser.parse_args(argv)
    steps = 30 if args.quick else 400
    frames = 100 if args.quick else 2000
    sections = args.only or ["env", "policy", "raster", "prediction", "training", "collector"]
    report: dict[str, dict] = {name: {} for name in sections}
    if "env" in sections:
        for name in tqdm(envs.SCENARIOS, desc="env step"):
            report["env"][name] = bench_env(name, steps)
    if "policy" in sections:
        for name in tqdm(envs.SCENARIOS, desc=f"{args.policy} step"):
            report["policy"][name] = bench_policy(name, args.policy, steps // 2)
    if "raster" in sections:
        report["raster"]["highway"] = bench_raster(steps // 2)
    if "prediction" in sections:
        report["prediction"] = bench_prediction(args.checkpoint, 10 if args.quick else 100)
    if "training" in sections:
        report["training"] = bench_training(args.checkpoint, 3 if args.quick else 30)
    if "collector" in sections:
        report["collector"][args.collector_scenario] = bench_collector(
            args.collector_scenario, frames
        )

    if report.get("env"):
        print(f"{'scenario':<13}{'DrivingEnv ms':>14}{'highway-env ms':>16}{'ratio':>7}")
    for name, r in report.get("env", {}).items():
        print(
            f"{name:<13}{r['driving_env_ms']:>14.2f}{r['highway_env_ms']:>16.2f}{r['ratio']:>7.2f}"
        )
    if report.get("policy"):
        print(
            f"\n{'scenario':<13}{args.policy + ' step ms':>18}{'solve ms median':>17}"
            f"{'solve ms p99':>14}{'highway-env ms':>16}{'ratio':>7}"
        )
    for name, r in report.get("policy", {}).items():
        solve = (
            f"{r['solve_ms_median']:>17.1f}{r['solve_ms_p99']:>14.1f}"
            if "solve_ms_p99" in r
            else f"{'-':>17}{'-':>14}"
        )
        print(
            f"{name:<13}{r['policy_ms']:>18.1f}{solve}{r['highway_env_ms']:>16.2f}"
            f"{r['ratio']:>7.2f}"
        )
    if "highway" in report.get("raster", {}):
        r = report["raster"]["highway"]
        print(f"\nraster: {r['ms_per_scene']:.2f} ms per highway scene ({r['agents']} agents)")
    for n, r in report.get("prediction", {}).items():
        print(
            f"multipath predict, {n:>2} agents: {r['ms_per_scene']:.1f} ms per scene "
            f"({r['ms_per_agent']:.2f} ms per agent)"
        )
    if report.get("training"):
        r = report["training"]
        print(
            f"multipath training: {r['agent_samples_per_s']:.0f} agent samples/s, "
            f"{r['windows_per_s']:.1f} windows/s (batch {r['batch_windows']} windows)"
        )
    for name, r in report.get("collector", {}).items():
        print(
            f"collector on {name}: 1 worker {r['collector_1_worker_frames_per_s']:.0f} frames/s, "
            f"MultiSync 2 workers {r['multisync_2_workers_frames_per_s']:.0f} frames/s, "
            f"ratio {r['ratio']:.2f}"
        )
    if args.json:
        write_json_atomic(args.json, report)
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
