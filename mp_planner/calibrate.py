"""Calibrates the constant-velocity predictor's covariance rule on simulator data.

``python -m mp_planner.calibrate [--episodes N] [--seed S] [--horizon T]`` drives the idm ego
through every scenario, predicts every other agent at every step with constant velocity, and
measures the errors along and across each agent's heading at each look-ahead step (only where
the agent is still present T steps later). The RMS errors per step are fitted by least
squares with σ_long(t) = σ0 + r_long t and σ_lat(t) = σ0 + r_lat t, per scenario (errors differ
by an order of magnitude between highway and roundabout) and for the mean over scenarios
(the fallback for other roads).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from tqdm import tqdm

import envs
from mp_planner.io import write_json_atomic
from policies import make_policy


def cv_errors(scenario: str, episodes: int, seed: int, horizon: int) -> np.ndarray:
    """Constant-velocity errors [S, T, 2] (along, across the heading), metres."""
    env = envs.make(scenario)
    errors = []
    for i in range(episodes):
        policy = make_policy("idm")
        obs, info = env.reset(seed=seed + i)
        policy.reset(obs, env.road_map)
        scenes = [info["scene"]]
        done = False
        while not done:
            obs, _, term, trunc, info = env.step(policy.act(obs))
            scenes.append(info["scene"])
            done = term or trunc
        positions = [dict(zip(s.track_ids.tolist(), s.current_xy, strict=True)) for s in scenes]
        t = scenes[0].dt * np.arange(1, horizon + 1)
        for k, scene in enumerate(scenes[: len(scenes) - horizon]):
            for a in range(scene.num_agents):
                if a == scene.ego_index:
                    continue
                tid = int(scene.track_ids[a])
                future = [positions[k + j].get(tid) for j in range(1, horizon + 1)]
                if any(p is None for p in future):
                    continue
                h, v = scene.heading[a, -1], scene.speed[a, -1]
                direction = np.array([np.cos(h), np.sin(h)])
                pred = scene.current_xy[a] + t[:, None] * v * direction
                diff = np.stack(future) - pred
                along = diff @ direction
                across = diff @ np.array([-direction[1], direction[0]])
                errors.append(np.stack([along, across], axis=-1))
    return np.asarray(errors)


def fit(rms: np.ndarray, dt: float) -> dict[str, float]:
    """Least-squares σ0, r_long, r_lat from per-step RMS errors [T, 2]."""
    t = dt * np.arange(1, len(rms) + 1)
    ones, zeros = np.ones_like(t), np.zeros_like(t)
    design = np.block(
        [[ones[:, None], t[:, None], zeros[:, None]], [ones[:, None], zeros[:, None], t[:, None]]]
    )
    target = np.concatenate([rms[:, 0], rms[:, 1]])
    (sigma0, r_long, r_lat), *_ = np.linalg.lstsq(design, target, rcond=None)
    return {
        "sigma0": float(max(sigma0, 0.0)),
        "sigma_long_rate": float(r_long),
        "sigma_lat_rate": float(r_lat),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m mp_planner.calibrate", description=__doc__)
    parser.add_argument("--episodes", type=int, default=10, help="episodes per scenario")
    parser.add_argument("--seed", type=int, default=30000, help="seed of the first episode")
    parser.add_argument("--horizon", type=int, default=30, help="T, look-ahead steps")
    parser.add_argument("--json", default=None, help="write the fit and per-step RMS here")
    args = parser.parse_args(argv)
    if args.episodes < 1 or args.horizon < 1:
        parser.error("--episodes and --horizon must be >= 1")
    per_scenario = {}
    for name in tqdm(envs.SCENARIOS, desc="scenarios"):
        err = cv_errors(name, args.episodes, args.seed, args.horizon)
        per_scenario[name] = {"samples": len(err), "rms": np.sqrt(np.mean(err**2, axis=0)).tolist()}
    rms = np.mean([np.asarray(v["rms"]) for v in per_scenario.values()], axis=0)
    result = {"mean_over_scenarios": fit(rms, envs.DT)}
    marks = sorted({min(k, args.horizon) - 1 for k in (5, 15, args.horizon)})
    for name, v in per_scenario.items():
        r = np.asarray(v["rms"])
        result[name] = fit(r, envs.DT)
        at = ", ".join(f"{(k + 1) * envs.DT:.0f} s {r[k, 0]:.2f}/{r[k, 1]:.2f}" for k in marks)
        print(f"{name:<13}{v['samples']:>7} samples; RMS along/across at {at} m")
    for name, f in result.items():
        print(f"fit {name}: " + ", ".join(f"{k} = {val:.3f}" for k, val in f.items()))
    if args.json:
        report = {"fit": result, "per_scenario": per_scenario, "episodes": args.episodes}
        write_json_atomic(args.json, {**report, "seed": args.seed, "horizon": args.horizon})
    return 0


if __name__ == "__main__":
    sys.exit(main())
