"""Prediction-side benchmarks: the rasterizer and one MultiPath forward pass per scene as the
number of agents grows, and how many CVAE samples reach MultiPath's minADE."""

from __future__ import annotations

import statistics
import time

import numpy as np

import envs


def bench_raster(scenes: int, agents: tuple[int, ...] = (10, 20)) -> dict[str, dict[str, float]]:
    """Median ms per scene of :class:`mp_planner.raster.Rasterizer` on highway scenes cut to
    the ego + n vehicles (road tiles cached, as in training and closed loop)."""
    from mp_planner.raster import Rasterizer

    frames = _highway_scenes(scenes)
    raster = Rasterizer(frames[0].road_map)
    return {
        str(n): {"ms_per_scene": _warm_median_ms(raster.render, frames, n), "agents": n}
        for n in agents
    }


def _warm_median_ms(work, frames: list, agents: int) -> float:
    """Median ms of ``work(scene)`` over ``frames`` cut to the ego + ``agents``, each timed on
    its second call (the first fills the road-tile caches, as in training and closed loop)."""
    return _warm_medians_ms({"work": work}, frames, agents)["work"]


def _warm_medians_ms(works: dict, frames: list, agents: int) -> dict[str, float]:
    """:func:`_warm_median_ms` of several ``works`` taking turns on every scene (so that a
    change of the machine's load reaches all of them alike)."""
    times: dict[str, list[float]] = {name: [] for name in works}
    for scene in frames:
        cut = _first_agents(scene, agents + 1)
        for name, work in works.items():
            work(cut)
            start = time.perf_counter()
            work(cut)
            times[name].append(time.perf_counter() - start)
    return {name: 1e3 * statistics.median(t) for name, t in times.items()}


def _highway_scenes(count: int, seed: int = 0, vehicles: int = 20) -> list:
    """``count`` consecutive highway scenes of an idle ego among ``vehicles`` vehicles."""
    env = envs.make("highway", config={"vehicles_count": vehicles})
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
    return scene.with_agents(np.arange(min(n, scene.num_agents)))


def bench_prediction(
    checkpoint: str | None,
    scenes: int,
    agents: tuple[int, ...] = (1, 5, 10, 20, 40),
    compare: str | None = None,
) -> dict[str, object]:
    """Median ms of one MultiPath ``predict`` (every other agent of the scene, one forward
    pass) on highway scenes of 45 vehicles cut to the ego + n agents, and how the cost scales:
    the least-squares line ms = a + b·n (b: marginal ms per agent) and the log-log slope
    between the smallest and the largest n (1: linear); with the mean number of windows
    (CNN passes) per scene.

    ``compare``: a second MultiPath checkpoint timed on the same scenes, the two taking turns
    on every scene (``out["compare"]``: its ms and windows per n, and its time over the
    first's) — for a model whose ``window_cover`` differs, say.
    """
    from mp_planner.predictors import make_predictor

    predictors = {"main": make_predictor("multipath", checkpoint=checkpoint)}
    if compare is not None:
        predictors["compare"] = make_predictor("multipath", checkpoint=compare)
    frames = _highway_scenes(scenes, vehicles=max(agents) + 5)
    rows: dict[str, dict[str, object]] = {name: {} for name in predictors}
    for n in agents:
        ms = _warm_medians_ms({k: p.predict for k, p in predictors.items()}, frames, n)
        for name, predictor in predictors.items():
            windows = [len(predictor.windows(_first_agents(f, n + 1))[1]) for f in frames]
            rows[name][str(n)] = {
                "ms_per_scene": ms[name],
                "ms_per_agent": ms[name] / n,
                "windows": float(np.mean(windows)),
            }
    counts = np.array(agents, dtype=float)
    ms = np.array([rows["main"][str(n)]["ms_per_scene"] for n in agents])
    slope, intercept = np.polyfit(counts, ms, 1)
    out: dict[str, object] = dict(rows["main"])
    out["scaling"] = {
        "fixed_ms": float(intercept),
        "marginal_ms_per_agent": float(slope),
        "log_log_slope": float(np.log(ms[-1] / ms[0]) / np.log(counts[-1] / counts[0])),
    }
    if compare is not None:
        other = rows["compare"]
        out["compare"] = {
            "checkpoint": compare,
            "window_cover": predictors["compare"].config.window_cover,
            "agents": {
                n: {**r, "ratio": r["ms_per_scene"] / rows["main"][n]["ms_per_scene"]}
                for n, r in other.items()
            },
        }
    return out


SAMPLE_COUNTS = (1, 2, 4, 8, 16, 32, 64, 128, 256, 512)


def _min_ade_curve(means, future, mask, counts) -> np.ndarray:
    """[len(counts)] minADE over the first c of K trajectories [M, K, T, 2], per sample mean."""
    err = np.linalg.norm(means - future[:, None], axis=-1)  # [M, K, T]
    w = mask[:, None].astype(float)
    ade = (err * w).sum(-1) / np.maximum(mask.sum(-1), 1)[:, None]  # [M, K]
    return np.array([ade[:, :c].min(1).mean() for c in counts])


def samples_to_match(counts, curve, target: float) -> float | None:
    """The sample count at which a falling minADE ``curve`` [len(counts)] first reaches
    ``target``: linear interpolation in log(count) between the neighbouring counts; None if it
    never does."""
    curve = np.asarray(curve, float)
    below = np.flatnonzero(curve <= target)
    if not len(below):
        return None
    i = int(below[0])
    if i == 0:
        return float(counts[0])
    x0, x1 = np.log(counts[i - 1]), np.log(counts[i])
    y0, y1 = curve[i - 1], curve[i]
    return float(np.exp(x0 + (target - y0) * (x1 - x0) / (y1 - y0)))


def bench_sampling(
    data: str,
    multipath: str | None,
    cvae: str,
    max_scenes: int,
    counts: tuple[int, ...] = SAMPLE_COUNTS,
    split: str = "test",
    progress: bool = False,
) -> dict[str, object]:
    """How many CVAE samples reach MultiPath's minADE_K (all K = 16 modes) on the same test
    samples (the first ``max_scenes`` scenes with samples of every scenario).

    The CVAE draws max(counts) samples per agent once; minADE over its first c samples is an
    honest c-sample draw (they are i.i.d.). Returns the curve, MultiPath's minADE_K and the
    ratio (samples needed / K), by linear interpolation in log c; None where the curve never
    reaches MultiPath within max(counts).
    """
    from tqdm import tqdm

    from mp_planner.data.storage import load_dataset
    from mp_planner.evaluate import SplitArrays, prediction_rows, sample_groups
    from mp_planner.predictors import make_predictor

    dataset = load_dataset(data)
    mp = make_predictor("multipath", checkpoint=multipath, include_ego=True)
    sampler = make_predictor("cvae", checkpoint=cvae, samples=max(counts), include_ego=True)
    part = dataset.split(split)
    arrays = SplitArrays.of(part)
    scene_of, slot_of = arrays.scene, arrays.slot
    futures, masks = arrays.future, arrays.future_valid
    track_ids = arrays.track_ids
    kept = sample_groups(part, max_scenes)
    mp_curve, cvae_curve, weights = [], [], []
    for group in tqdm(kept, desc="multipath vs cvae samples", disable=not progress):
        index = int(scene_of[group[0]])
        scene = dataset.scene(split, index)
        ids = track_ids[index, slot_of[group]]
        future, mask = futures[group], masks[group]
        for predictor, curve, c in ((mp, mp_curve, None), (sampler, cvae_curve, counts)):
            pred = predictor.predict(scene)
            means = pred.means[prediction_rows(pred, ids, f"{predictor.name} on scene {index}")]
            k = means.shape[1]
            curve.append(_min_ade_curve(means, future, mask, c or (k,)))
        weights.append(len(group))
    if not weights:
        raise ValueError(f"the {split} split of {data} has no samples")
    w = np.asarray(weights, float) / sum(weights)
    mp_min_ade = float(np.sum(w * np.array(mp_curve)[:, 0]))
    curve = (w[:, None] * np.array(cvae_curve)).sum(0)
    k = mp.config.num_modes
    needed = samples_to_match(counts, curve, mp_min_ade)
    return {
        "samples": int(sum(weights)),
        "multipath_modes": k,
        "multipath_min_ade": mp_min_ade,
        "cvae_curve": {str(c): float(v) for c, v in zip(counts, curve, strict=True)},
        "cvae_samples_needed": needed,
        "ratio": None if needed is None else needed / k,
        # not reached: at least this many samples, this many times MultiPath's K
        "cvae_samples_needed_above": None if needed is not None else max(counts),
        "ratio_above": None if needed is not None else max(counts) / k,
    }


def _in_range(scene, agents: int, radius: float):
    """The ego and its ``agents`` nearest agents, their offsets from the ego scaled down
    uniformly so that all of them lie within ``radius`` metres (a dense in-range scene for
    timing; highway traffic is too sparse for 20 agents within a planner's 50 m)."""
    from dataclasses import replace

    offset = scene.current_xy - scene.current_xy[scene.ego_index]
    order = np.argsort(np.hypot(offset[:, 0], offset[:, 1]), kind="stable")[: agents + 1]
    cut = scene.with_agents(order)  # the ego is its own nearest agent: row 0
    ego = cut.current_xy[[0]][:, None]
    reach = float(np.hypot(*(cut.current_xy - cut.current_xy[0]).T).max())
    shrink = min(1.0, 0.95 * radius / max(reach, 1e-9))
    return replace(cut, xy=ego + (cut.xy - ego) * shrink)


INFERENCE_OPTIONS = (
    "fp32",
    "channels_last",
    "folded_bn",
    "folded_bn_channels_last",
    "two_threads",
    "bf16",
    "compiled",
)
QUICK_INFERENCE_OPTIONS = tuple(o for o in INFERENCE_OPTIONS if o != "compiled")
"""``--quick`` leaves out ``torch.compile``: compiling costs a minute or more on two cores."""


def bench_inference(
    checkpoint: str | None, scenes: int, agents: int = 20, options=INFERENCE_OPTIONS
) -> dict[str, object]:
    """Closed-loop prediction as the MPC policy calls it: only the agents within the
    planner's radius (``MpcConfig.agent_radius``), one ego-centred raster, one pass, on
    dense highway scenes of the ego + ``agents`` in range (:func:`_in_range`), median ms per
    ``predict`` for each inference option, side by side on the same scenes, with each
    option's largest deviation from fp32 (metres of a mean, probability):

    - ``fp32``: the module as trained (inference mode, one torch thread);
    - ``channels_last``: weights and inputs in NHWC memory layout;
    - ``folded_bn``: batch norms folded into the convolutions (:func:`fold_batch_norms`);
    - ``folded_bn_channels_last``: both, what the predictors run
      (:func:`~mp_planner.models.network.inference_copy`);
    - ``two_threads``: two torch threads instead of one;
    - ``bf16``: bfloat16 autocast;
    - ``compiled``: ``torch.compile`` (inductor, dynamic shapes); its first call, which
      compiles, is timed apart (``compile_seconds``).
    """
    import contextlib
    import copy

    import torch

    from mp_planner.models.network import fold_batch_norms
    from mp_planner.planning.mpc import MpcConfig
    from mp_planner.predictors import make_predictor

    radius = MpcConfig().agent_radius
    frames = [_in_range(s, agents, radius) for s in _highway_scenes(scenes, vehicles=agents + 25)]
    predictors = {}
    for name in options:
        predictor = make_predictor(
            "multipath",
            checkpoint=checkpoint,
            calibrated=False,
            threads=2 if name == "two_threads" else 1,
        )
        predictor.radius = radius
        net = (
            fold_batch_norms(predictor.net) if "folded_bn" in name else copy.deepcopy(predictor.net)
        )
        if "channels_last" in name:
            net = net.to(memory_format=torch.channels_last)
        predictor.inference_net = net  # each option on its own copy of the trained module
        predictors[name] = predictor
    compile_seconds = None
    if "compiled" in predictors:
        compiled = predictors["compiled"]
        compiled.inference_net = torch.compile(compiled.inference_net, dynamic=True)
        start = time.perf_counter()
        predictors["compiled"].predict(frames[0])
        compile_seconds = time.perf_counter() - start

    def run(name, scene):
        autocast = (
            torch.autocast("cpu", dtype=torch.bfloat16)
            if name == "bf16"
            else contextlib.nullcontext()
        )
        with autocast:
            return predictors[name].predict(scene)

    # the options take turns on every scene (warm call, then the timed one), so that a
    # change in the machine's load reaches all of them alike
    times = {name: [] for name in options}
    deviation = {name: [0.0, 0.0] for name in options}
    base = make_predictor("multipath", checkpoint=checkpoint, calibrated=False)
    base.radius = radius
    base.inference_net = base.net  # the reference: the module as trained
    for scene in frames:
        reference = base.predict(scene)
        for name in options:
            run(name, scene)
            start = time.perf_counter()
            got = run(name, scene)
            times[name].append(time.perf_counter() - start)
            deviation[name][0] = max(
                deviation[name][0], float(np.abs(got.means - reference.means).max())
            )
            deviation[name][1] = max(
                deviation[name][1], float(np.abs(got.probs - reference.probs).max())
            )
    out: dict[str, object] = {"agents": agents, "radius_m": radius, "options": {}}
    for name in options:
        out["options"][name] = {
            "ms_per_scene": 1e3 * statistics.median(times[name]),
            "max_mean_diff_m": deviation[name][0],
            "max_prob_diff": deviation[name][1],
        }
    if compile_seconds is not None:
        out["options"]["compiled"]["compile_seconds"] = compile_seconds
    fp32 = out["options"].get("fp32", {}).get("ms_per_scene")
    for r in out["options"].values():
        r["ratio_to_fp32"] = None if not fp32 else r["ms_per_scene"] / fp32
    return out
