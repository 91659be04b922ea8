"""Covariance calibration: the constant-velocity rule, and a Σ scale for trained networks.

**Network Σ scale** — ``python -m mp_planner.calibrate --checkpoint CKPT --data DIR --out OUT``
predicts the ``--split`` (default ``val``) of a dataset with the raw network and fits, per
scenario, the scale s of every Σ that puts 86.5 % of the ground-truth waypoints inside the
most likely mode's 2σ ellipse (the nominal share of a 2-D Gaussian): with d² the squared
Mahalanobis distances, s = quantile(d², 0.865) / 4, since scaling Σ by s divides every d² by s.
Other roads take the geometric mean of the scenarios' scales (``"default"``). With ``--given
nearest`` the distances are taken under the mode nearest to the ground truth instead: the
spread given the mode that happened, which is what the planner assumes of every mode's Σ (the
most likely mode's distances also count each wrong choice of mode as spread, and widen every
mode's Σ for it). ``OUT`` is the
checkpoint with ``meta["sigma_scale"]``; its predictor applies the scale of the scene's
scenario (``make_predictor(kind, calibrated=False)`` gives the raw Σ). With ``--starts`` it
also fits, on the same split, the map of the standing agents' start mass
(:mod:`mp_planner.start_calibration`) into ``meta["start_map"]``.

**Constant velocity** — ``python -m mp_planner.calibrate [--episodes N] [--seed S]
[--horizon T]`` drives the idm ego through every scenario, predicts every other agent at every
step with constant velocity, and measures the errors along and across each agent's heading at
each look-ahead step (only where the agent is still present T steps later). The RMS errors per
step are fitted by least squares with σ_long(t) = σ0 + r_long t and σ_lat(t) = σ0 + r_lat t,
per scenario (errors differ by an order of magnitude between highway and roundabout) and for
the mean over scenarios (the fallback for other roads).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np
from tqdm import tqdm

import envs
from mp_planner.cli import non_negative_int, positive_int
from mp_planner.io import recorded_path, write_json_atomic
from mp_planner.metrics.starts import START_SECONDS
from mp_planner.start_calibration import START_TIME, fit_start_maps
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


def fit_sigma_scale(
    mahalanobis_sq: np.ndarray, scenario: np.ndarray, names: list[str], coverage: float = 0.865
) -> dict[str, float]:
    """Σ scale per scenario that puts ``coverage`` of the waypoints inside the 2σ ellipse.

    Args:
        mahalanobis_sq: [M, T] squared Mahalanobis distances (NaN: masked step).
        scenario: [M] scenario index of each sample into ``names``.
        names: scenario names.
        coverage: target share inside the 2σ ellipse (default the nominal 1 − e⁻² = 86.5 %).

    Returns:
        ``{name: s}`` for every scenario with samples, plus ``"default"`` (their geometric mean).
    """
    if not 0 < coverage < 1:
        raise ValueError(f"coverage must lie in (0, 1), got {coverage}")
    scales = {}
    for i, name in enumerate(names):
        d2 = mahalanobis_sq[scenario == i]
        d2 = d2[np.isfinite(d2)]
        if len(d2):
            scales[name] = float(np.quantile(d2, coverage) / 4.0)
    if not scales:
        raise ValueError("no finite Mahalanobis distances to fit: does the model predict Σ?")
    scales["default"] = float(np.exp(np.mean(np.log(list(scales.values())))))
    return scales


START_COLUMN = START_SECONDS.index(START_TIME)
"""The column of ``start_observed`` at the start map's time."""

GIVEN = ("likeliest", "nearest")
"""Which mode's Mahalanobis distances the network Σ scale is fitted to."""


def calibrate_checkpoint(
    checkpoint: str,
    data: str,
    out: str,
    split: str = "val",
    max_scenes: int | None = None,
    progress: bool = True,
    given: str = "likeliest",
    starts: bool = False,
) -> dict:
    """Fits :func:`fit_sigma_scale` for ``checkpoint`` on ``split`` of ``data``; writes ``out``.

    Args:
        given: ``"likeliest"`` (the most likely mode's distances) or ``"nearest"`` (the
            nearest mode's; see the module docstring).
        starts: also fit the start map (:func:`~mp_planner.start_calibration.fit_start_maps`)
            on the network's own π.

    Returns:
        ``{"sigma_scale": {...}, "in_2sigma_raw": {...}}`` (per scenario, on ``split``), and
        ``"start_map"`` with ``starts``.
    """
    from mp_planner.data.storage import load_dataset
    from mp_planner.evaluate import evaluate_predictor
    from mp_planner.models.checkpoint import checkpoint_kind, read_checkpoint, save_checkpoint
    from mp_planner.predictors import PREDICTORS

    if given not in GIVEN:
        raise ValueError(f"given must be one of {GIVEN}, got {given!r}")
    kind = checkpoint_kind(checkpoint)
    dataset = load_dataset(data)
    predictor = PREDICTORS[kind](
        checkpoint=checkpoint,
        horizon=int(dataset.meta["horizon"]),
        include_ego=True,
        calibrated=False,
        calibrated_starts=False,
    )
    if not predictor.config.has_covariance:
        raise ValueError(f"{kind} predicts no covariance: there is no Σ to calibrate")
    names = list(dataset.meta["scenarios"])
    per_sample = evaluate_predictor(
        predictor, dataset, split, max_scenes, progress, desc=f"{kind} on {split}"
    )
    suffix = "_nearest" if given == "nearest" else ""
    scales = fit_sigma_scale(per_sample["mahalanobis_sq" + suffix], per_sample["scenario"], names)
    raw = {
        name: float(np.mean(per_sample["in_2sigma" + suffix][per_sample["scenario"] == i]))
        for i, name in enumerate(names)
        if name in scales
    }
    meta = {
        **predictor.meta,
        "sigma_scale": scales,
        "sigma_scale_fit": {
            "data": recorded_path(data),
            "split": split,
            "given": given,
            "in_2sigma_raw": raw,
        },
    }
    fitted = {"sigma_scale": scales, "in_2sigma_raw": raw}
    meta.pop("start_map", None)  # the file holds what this call fitted
    if starts:
        if "start_mass" not in per_sample:
            raise ValueError(f"{checkpoint} predicts fewer steps than a start map needs")
        standing = per_sample["standing"]
        maps = fit_start_maps(
            per_sample["start_mass"][standing],
            per_sample["start_observed"][standing, START_COLUMN],
            per_sample["scenario"][standing],
            names,
        )
        meta["start_map"] = maps
        fitted["start_map"] = maps
    # a shipped float16 file stays float16: its weights are those values, upcast when loaded
    half = read_checkpoint(checkpoint)["weights_dtype"] == "float16"
    save_checkpoint(out, predictor.net, meta, half=half)
    return fitted


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.calibrate",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--checkpoint", default=None, help="fit the Σ scale of this network (else: the cv rule)"
    )
    parser.add_argument("--data", default=None, help="dataset directory (with --checkpoint)")
    parser.add_argument("--split", default="val", choices=("train", "val", "test"))
    parser.add_argument("--out", default=None, help="calibrated checkpoint to write")
    parser.add_argument(
        "--max-scenes",
        type=positive_int,
        default=None,
        help="per scenario, fit on the first N scenes",
    )
    parser.add_argument(
        "--given",
        choices=GIVEN,
        default="likeliest",
        help="fit to the distances under the most likely mode (default) or the nearest one",
    )
    parser.add_argument(
        "--starts",
        action="store_true",
        help="also fit the map of the standing agents' start mass (mp_planner.start_calibration)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    parser.add_argument("--episodes", type=positive_int, default=10, help="episodes per scenario")
    parser.add_argument(
        "--seed", type=non_negative_int, default=30000, help="seed of the first episode"
    )
    parser.add_argument("--horizon", type=positive_int, default=30, help="T, look-ahead steps")
    parser.add_argument("--json", default=None, help="write the fit and per-step RMS here")
    args = parser.parse_args(argv)
    if args.checkpoint is not None:
        if args.data is None or args.out is None:
            parser.error("--checkpoint needs --data DIR and --out PATH")
        try:
            fit = calibrate_checkpoint(
                args.checkpoint,
                args.data,
                args.out,
                args.split,
                args.max_scenes,
                not args.no_progress,
                args.given,
                args.starts,
            )
        except (FileNotFoundError, ValueError) as err:  # CheckpointError is a ValueError
            parser.error(str(err))
        for name, s in fit["sigma_scale"].items():
            raw = fit["in_2sigma_raw"].get(name)
            seen = "" if raw is None else f" (raw 2σ coverage {100 * raw:.1f} %)"
            print(f"{name:<13} Σ × {s:.3f}{seen}")
        for name, m in fit.get("start_map", {}).items():
            print(
                f"{name:<13} start mass: logit p' = {m['intercept']:+.3f} "
                f"{m['slope']:+.3f} · logit p ({m['count']} standing agents)"
            )
        print(f"wrote {args.out}")
        return 0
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
