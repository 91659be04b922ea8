"""Open-loop evaluation: ``python -m mp_planner.evaluate --data DIR --checkpoint A.pt --linear
--predictor cv --json OUT``.

Every method is reached through the predictor registry (checkpoints load as their kind's
predictor), scene by scene of the split, with every sample agent predicted in one call per
scene — exactly what the planner sees. Metrics (:mod:`mp_planner.metrics.prediction`) are
reported per scenario, as the mean over scenarios (pooled figures are dominated by highway,
≈ 80 % of samples), pooled, by the paper's seven ground-truth categories, and per time step;
beside them, when cars move (:mod:`mp_planner.metrics.starts`) and the route conflicts a
planner needs foreseen (:mod:`mp_planner.metrics.conflicts`), and how far the planner's own
plan moves with the prediction (:mod:`mp_planner.metrics.plan_divergence`).
Cells a method cannot fill (LL without Σ, minADE_M with fewer than M modes) are ``null`` in
the JSON and ``-`` in the table.
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from mp_planner.cli import comma_names, metre_pair, non_negative_int, positive_int
from mp_planner.data.routes import route_along
from mp_planner.data.windows import samples_by_scene
from mp_planner.geometry import to_agent_frame
from mp_planner.io import recorded_path, write_json_atomic
from mp_planner.metrics.conflicts import THRESHOLDS, conflict_scores, conflict_windows, window_steps
from mp_planner.metrics.plan_divergence import (
    TIMES,
    divergence_scores,
    realized_prediction,
    scene_gaps,
)
from mp_planner.metrics.prediction import (
    CATEGORIES,
    NOMINAL_COVERAGE,
    SCALAR_KEYS,
    categories,
    sample_metrics,
    summarize,
)
from mp_planner.metrics.starts import motion_metrics, motion_report
from mp_planner.planning.config import MpcConfig
from mp_planner.planning.mpc import MpcPlanner
from mp_planner.predictors.base import Predictor
from mp_planner.start_calibration import start_index, start_mass, start_modes
from mp_planner.types import POSITION, Feature, RoadMap

PLAN_SCENES = 100
"""Scenes per scenario the planner-centric metric plans in by default (two plans each)."""
TABLE_KEYS = ("ll", "ade", "fde", "min_ade_5", "min_fde_5", "miss_5", "in_1sigma", "in_2sigma")


@dataclass(frozen=True)
class SplitArrays:
    """A split's (``dataset.split(name)``) arrays as numpy, M samples and S scenes.

    Attributes:
        scene, slot: [M] each sample's scene index and agent slot (0: the data ego).
        future: [M, T, 2] float64 world metres; future_valid: [M, T].
        agents: [S, A, H + 1, F] the scenes' agent features; track_ids: [S, A];
        scenario: [S] index into the dataset's scenarios.
    """

    scene: np.ndarray
    slot: np.ndarray
    future: np.ndarray
    future_valid: np.ndarray
    agents: np.ndarray
    track_ids: np.ndarray
    scenario: np.ndarray

    @classmethod
    def of(cls, data) -> SplitArrays:
        return cls(
            scene=data.samples["scene"].numpy(),
            slot=data.samples["slot"].numpy(),
            future=data.samples["future"].numpy().astype(np.float64),
            future_valid=data.samples["future_valid"].numpy(),
            agents=data.scenes["agents"].numpy(),
            track_ids=data.scenes["track_ids"].numpy(),
            scenario=data.scenes["scenario"].numpy(),
        )


def prediction_rows(prediction, track_ids: np.ndarray, context: str) -> np.ndarray:
    """[N] the rows of ``prediction`` that hold ``track_ids`` [N]; RuntimeError naming the
    tracks it has no prediction for (``context``: the predictor and scene)."""
    row_of = {int(t): r for r, t in enumerate(prediction.track_ids)}
    if missing := [int(t) for t in track_ids if int(t) not in row_of]:
        raise RuntimeError(f"{context}: no prediction for tracks {missing}")
    return np.array([row_of[int(t)] for t in track_ids], dtype=int)


def sample_groups(data, max_scenes: int | None = None) -> list[np.ndarray]:
    """The sample indices of each scene of a split (``dataset.split(name)``) that has samples;
    with ``max_scenes``, only the first N such scenes of every scenario (quick runs)."""
    scene_of = data.samples["scene"].numpy()
    groups = samples_by_scene(scene_of)
    if max_scenes is None:
        return groups
    scenario_of = data.scenes["scenario"].numpy()
    kept, seen = [], {}
    for group in groups:
        scenario = int(scenario_of[scene_of[group[0]]])
        if seen.get(scenario, 0) < max_scenes:
            seen[scenario] = seen.get(scenario, 0) + 1
            kept.append(group)
    return kept


def on_priority_approach(road_map: RoadMap, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """[M] True where an agent at ``xy`` [M, 2], ``heading`` [M] is closest to one of the road's
    :attr:`~mp_planner.types.RoadMap.priority_approaches` (all False on roads without)."""
    keys = set(road_map.priority_approaches)
    if not keys:
        return np.zeros(len(xy), dtype=bool)
    return np.array(
        [road_map.closest_lane(p, float(h)).key in keys for p, h in zip(xy, heading, strict=True)]
    )


def evaluate_predictor(
    predictor: Predictor,
    dataset,
    split: str = "test",
    max_scenes: int | None = None,
    progress: bool = True,
    desc: str = "",
) -> dict[str, np.ndarray]:
    """Per-sample metrics of ``predictor`` on ``split``
    (:func:`~mp_planner.metrics.prediction.sample_metrics` and
    :func:`~mp_planner.metrics.starts.motion_metrics`), plus ``scenario`` and ``category``
    [M], ``sample`` [M] (indices into the split's samples) and, where the horizon reaches
    :data:`~mp_planner.start_calibration.START_TIME`, ``start_mass`` [M] (the mass of the
    modes whose mean has moved more than 2 m by then: what the start map maps).

    Args:
        max_scenes: per scenario, evaluate only the first N scenes with samples (quick runs).
    """
    data = dataset.split(split)
    arrays = SplitArrays.of(data)
    scene_of, slot_of = arrays.scene, arrays.slot
    futures, masks = arrays.future, arrays.future_valid
    agents, track_ids, scenario_of = arrays.agents, arrays.track_ids, arrays.scenario
    groups = sample_groups(data, max_scenes)
    dt = float(dataset.meta["dt"])
    mass_step = start_index(dt)  # the start modes' step, where the horizon reaches it
    has_mass = mass_step < futures.shape[1]
    windows = window_steps(futures.shape[1], dt)
    parts: list[dict[str, np.ndarray]] = []
    for group in tqdm(groups, desc=desc or "evaluate", disable=not progress):
        index = int(scene_of[group[0]])
        scene = dataset.scene(split, index)
        pred = predictor.predict(scene).validate(
            context=f"{predictor.name} on {split} scene {index}"
        )
        ids = track_ids[index, slot_of[group]]
        rows = prediction_rows(pred, ids, f"{type(predictor).__name__} on {split} scene {index}")
        future, mask = futures[group], masks[group]
        m = sample_metrics(pred.probs[rows], pred.means[rows], pred.covariances[rows], future, mask)
        now = agents[index, slot_of[group], -1]
        origin = now[:, POSITION].astype(np.float64)
        heading = now[:, Feature.HEADING].astype(np.float64)
        m["category"] = categories(to_agent_frame(future, origin, heading), mask)
        m |= motion_metrics(
            pred.probs[rows],
            pred.means[rows],
            pred.covariances[rows],
            future,
            mask,
            origin,
            now[:, Feature.SPEED].astype(np.float64),
            dt,
            on_priority_approach(scene.road_map, origin, heading),
        )
        if has_mass:
            starting = start_modes(pred.means[rows], origin, mass_step)
            m["start_mass"] = start_mass(pred.probs[rows], starting)
        m |= _route_conflicts(pred, rows, future, mask, slot_of[group], origin, windows)
        m["scenario"] = np.full(len(group), scenario_of[index])
        m["sample"] = group
        parts.append(m)
    if not parts:
        raise ValueError(f"the {split} split has no samples to evaluate")
    return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}


def _route_conflicts(pred, rows, future, mask, slots, origin, windows) -> dict[str, np.ndarray]:
    """``conflict_predicted`` and ``conflict_observed`` [G, W] of one scene's samples against
    its ego's realized corridor (:func:`~mp_planner.metrics.conflicts.conflict_windows`; the
    ego's own row and a scene without the ego's sample are NaN)."""
    count = int(windows.max()) + 1
    predicted = np.full((len(rows), count), np.nan)
    observed = np.full((len(rows), count), np.nan)
    ego = np.flatnonzero(slots == 0)
    if len(ego):
        e = ego[0]
        path = np.vstack([origin[e], future[e][mask[e]]])
        others = slots != 0
        predicted[others], observed[others] = conflict_windows(
            pred.probs[rows[others]],
            pred.means[rows[others]],
            future[others],
            mask[others],
            path,
            windows,
        )
    return {"conflict_predicted": predicted, "conflict_observed": observed}


def plan_scenes(data, per_scenario: int) -> np.ndarray:
    """The fixed scenes of a split (``dataset.split(name)``) that the planner-centric metric
    plans in: per scenario, ``per_scenario`` of the scenes that hold the ego's sample with a
    valid future step, evenly spaced over them (they are consecutive steps of episodes), in
    scene order. The same for every predictor: they depend on the data only."""
    scene_of = data.samples["scene"].numpy()
    ego = (data.samples["slot"].numpy() == 0) & data.samples["future_valid"].numpy().any(1)
    with_ego = np.unique(scene_of[ego])
    scenario_of = data.scenes["scenario"].numpy()[with_ego]
    picked = []
    for scenario in np.unique(scenario_of):
        pool = with_ego[scenario_of == scenario]
        take = np.unique(np.linspace(0, len(pool) - 1, min(per_scenario, len(pool))).round())
        picked.append(pool[take.astype(int)])
    return np.sort(np.concatenate(picked)) if picked else np.zeros(0, dtype=int)


def plan_horizon_gap(dataset, config: MpcConfig | None = None) -> str | None:
    """Why the planner-centric metric cannot run on ``dataset`` (its horizon is shorter than
    the planner's, ``config``'s or the default's), or None."""
    need, have = (config or MpcConfig()).horizon, int(dataset.meta["horizon"])
    if have < need:
        return (
            f"the planner plans {need} steps and needs predictions as long; the data's "
            f"horizon is {have} steps"
        )
    return None


def evaluate_plans(
    predictor: Predictor,
    dataset,
    split: str = "test",
    per_scenario: int = PLAN_SCENES,
    progress: bool = True,
    desc: str = "",
    config: MpcConfig | None = None,
) -> dict[str, np.ndarray]:
    """The planner-centric metric (:mod:`mp_planner.metrics.plan_divergence`) of ``predictor``
    in the :func:`plan_scenes` of ``split``: ``scenario`` and ``scene`` [S], ``distance`` and
    ``lag`` [S, len(TIMES)] metres, ``contact`` and ``contact_knowing`` [S] bool
    (:func:`~mp_planner.metrics.plan_divergence.scene_gaps`). In each scene the planner
    plans on the data ego's rebuilt route (:func:`~mp_planner.data.routes.route_along`)
    against the predicted and the realized futures of the agents with samples (the ego's own
    left out); ``config``: the planner's settings (None: the default)."""
    import envs

    data = dataset.split(split)
    arrays = SplitArrays.of(data)
    scene_of, slot_of = arrays.scene, arrays.slot
    futures, masks = arrays.future, arrays.future_valid
    track_ids, scenario_of = arrays.track_ids, arrays.scenario
    dt = float(dataset.meta["dt"])
    planner = MpcPlanner(config)
    if abs(planner.model.dt - dt) > 1e-9:
        raise ValueError(f"the planner steps {planner.model.dt:g} s, the data {dt:g} s")
    if (short := plan_horizon_gap(dataset, config)) is not None:
        raise ValueError(short)
    groups = {int(scene_of[g[0]]): g for g in samples_by_scene(scene_of)}
    out: dict[str, list] = {
        "scenario": [],
        "scene": [],
        "distance": [],
        "lag": [],
        "contact": [],
        "contact_knowing": [],
    }
    for index in tqdm(plan_scenes(data, per_scenario), desc=desc or "plans", disable=not progress):
        group = groups[int(index)]
        scene = dataset.scene(split, int(index))
        ego = group[slot_of[group] == 0][0]
        spec = envs.get_spec(scene.scenario)
        route = route_along(
            scene.road_map,
            scene.current_xy[0],
            float(scene.heading[0, -1]),
            futures[ego][masks[ego]],
            spec.target_speed,
            spec.yield_node,
            spec.destination,
        )
        scene = replace(scene, route=route)
        others = group[(slot_of[group] != 0) & masks[group].any(1)]
        ids = track_ids[index, slot_of[others]]
        pred = predictor.predict(scene).validate(context=f"{predictor.name} on scene {index}")
        rows = prediction_rows(pred, ids, f"{predictor.name} on {split} scene {index}")
        pred = replace(
            pred,
            track_ids=pred.track_ids[rows],
            probs=pred.probs[rows],
            means=pred.means[rows],
            covariances=pred.covariances[rows],
        )
        truth = realized_prediction(ids, futures[others], masks[others], dt, pred.horizon)
        gaps = scene_gaps(planner, scene, pred, truth)
        for key, value in zip(out, (scenario_of[index], index, *gaps), strict=True):
            out[key].append(value)
    return {k: np.asarray(v) for k, v in out.items()}


def plan_report(per_scene: dict[str, np.ndarray], scenarios: list[str]) -> dict:
    """:func:`~mp_planner.metrics.plan_divergence.divergence_scores` per scenario with scenes."""
    out = {}
    for i, name in enumerate(scenarios):
        sel = per_scene["scenario"] == i
        if sel.any():
            out[name] = divergence_scores(
                *(per_scene[k][sel] for k in ("distance", "lag", "contact", "contact_knowing"))
            )
    return out


def conflict_report(per_sample: dict[str, np.ndarray]) -> dict:
    """Route-conflict scores (:func:`~mp_planner.metrics.conflicts.conflict_scores`) pooled over
    the windows and per window, of the samples given."""
    predicted, observed = per_sample["conflict_predicted"], per_sample["conflict_observed"]
    return {
        "pooled": conflict_scores(predicted, observed),
        "windows": [
            conflict_scores(predicted[:, w], observed[:, w]) for w in range(predicted.shape[1])
        ],
    }


def report(per_sample: dict[str, np.ndarray], scenarios: list[str]) -> dict:
    """Summaries per scenario, their mean, pooled, per category, error per step, and per
    scenario when cars move (:func:`~mp_planner.metrics.starts.motion_report`)."""
    out: dict = {
        "per_scenario": {},
        "categories": {},
        "step_error": {},
        "motion": {},
        "conflicts": {},
    }
    present = []
    for i, name in enumerate(scenarios):
        sel = per_sample["scenario"] == i
        if not sel.any():
            continue
        present.append(name)
        out["per_scenario"][name] = summarize({k: v[sel] for k, v in per_sample.items()})
        out["step_error"][name] = np.nanmean(per_sample["step_error"][sel], axis=0).tolist()
        out["motion"][name] = motion_report({k: v[sel] for k, v in per_sample.items()})
        out["conflicts"][name] = conflict_report({k: v[sel] for k, v in per_sample.items()})
    mean = {}
    for key in SCALAR_KEYS:
        vals = [out["per_scenario"][s][key] for s in present]
        mean[key] = None if any(v is None for v in vals) else float(np.mean(vals))
    mean["count"] = int(sum(out["per_scenario"][s]["count"] for s in present))
    out["mean_over_scenarios"] = mean
    out["pooled"] = summarize(per_sample)
    for c, name in enumerate(CATEGORIES):
        sel = per_sample["category"] == c
        by_scenario = {}
        for i, sc in enumerate(scenarios):
            both = sel & (per_sample["scenario"] == i)
            if both.any():
                by_scenario[sc] = summarize({k: v[both] for k, v in per_sample.items()})
        out["categories"][name] = {
            "pooled": summarize({k: v[sel] for k, v in per_sample.items()}) if sel.any() else None,
            "per_scenario": by_scenario,
        }
    return out


def _cell(value: float | None, key: str) -> str:
    if value is None:
        return "-"
    if key.startswith("in_") or key == "miss_5":
        return f"{100 * value:.1f}%"
    return f"{value:.2f}"


def format_table(
    results: dict[str, dict], where: str = "mean_over_scenarios", keys=TABLE_KEYS
) -> str:
    """A text table of every method: rows = methods, columns = ``keys`` (of
    :data:`TABLE_KEYS`)."""
    width = max([22] + [len(name) + 2 for name in results])
    head = f"{'method':<{width}}" + "".join(f"{k:>11}" for k in keys)
    lines = [head]
    for name, res in results.items():
        row = (
            res[where] if where in ("mean_over_scenarios", "pooled") else res["per_scenario"][where]
        )
        lines.append(f"{name:<{width}}" + "".join(f"{_cell(row[k], k):>11}" for k in keys))
    return "\n".join(lines)


def markdown_table(results: dict[str, dict], scenarios: list[str], keys=TABLE_KEYS) -> str:
    """A markdown table: one row per (scenario or mean, method), columns ``keys``."""
    lines = [
        "| scenario | method | " + " | ".join(keys) + " |",
        "|---|---|" + "---|" * len(keys),
    ]
    for where in [*scenarios, "mean_over_scenarios"]:
        for name, res in results.items():
            if where == "mean_over_scenarios":
                row, label = res[where], "mean of scenarios"
            elif where in res["per_scenario"]:
                row, label = res["per_scenario"][where], where
            else:
                continue
            cells = " | ".join(_cell(row[k], k) for k in keys)
            lines.append(f"| {label} | {name} | {cells} |")
    return "\n".join(lines)


def format_category_table(results: dict[str, dict], key: str = "min_ade_5") -> str:
    """``key`` per ground-truth category (pooled over scenarios), with the sample counts."""
    width = max([22] + [len(name) + 2 for name in results])
    lines = [f"{key + ' by category':<{width}}" + "".join(f"{c:>11}" for c in CATEGORIES)]
    for name, res in results.items():
        cells = []
        for c in CATEGORIES:
            pooled = res["categories"][c]["pooled"]
            cells.append(_cell(pooled[key] if pooled else None, key))
        lines.append(f"{name:<{width}}" + "".join(f"{v:>11}" for v in cells))
    first = next(iter(results.values()))["categories"]
    counts = [first[c]["pooled"]["count"] if first[c]["pooled"] else 0 for c in CATEGORIES]
    lines.append(f"{'samples':<{width}}" + "".join(f"{n:>11}" for n in counts))
    return "\n".join(lines)


def format_motion_table(results: dict[str, dict]) -> str:
    """When cars move, per method and scenario: the standing agents' start forecasts (count,
    Brier score at 1 / 2 / 3 s, the largest reliability gap at 3 s, and that of the start
    modes' mass) and the priority road's
    predicted slowing share against the observed (``-`` where a method's results predate
    these fields or a scenario has no such agents)."""
    width = max([22] + [len(name) + 2 for name in results])
    head = [
        "scenario",
        "standing",
        "brier 1s",
        "brier 2s",
        "brier 3s",
        "gap 3s",
        "mass gap",
        "slow pred",
        "slow seen",
    ]
    lines = [f"{'starts / slowing':<{width}}" + "".join(f"{h:>11}" for h in head)]
    for name, res in results.items():
        for scenario, motion in res.get("motion", {}).items():
            starts, slowing = motion["starts"], motion["priority_slowing"]
            count = next(iter(starts.values()))["count"] if starts else 0
            cells = [scenario, str(count)]
            cells += [
                _cell(starts[t]["brier"], t) if t in starts else "-" for t in ("1s", "2s", "3s")
            ]
            cells.append(_cell(starts["3s"]["largest_gap"], "gap") if "3s" in starts else "-")
            mass = motion.get("start_mass_3s")
            cells.append(_cell(mass["largest_gap"], "gap") if mass else "-")
            for key in ("predicted", "observed"):
                cells.append(f"{100 * slowing[key]:.1f}%" if slowing else "-")
            lines.append(f"{name:<{width}}" + "".join(f"{c:>11}" for c in cells))
    return "\n".join(lines)


def format_conflict_table(results: dict[str, dict]) -> str:
    """Route conflicts per method and scenario, pooled over the horizon's windows: the
    (agent, window) pairs scored, the share that met the ego's corridor, the Brier score, the
    AUC, and at even odds and at the planner's budget the false-alarm and miss rates (``-``
    where a method's results predate these fields)."""
    width = max([22] + [len(name) + 2 for name in results])
    taus = [f"{t:g}" for t in THRESHOLDS]
    head = ["scenario", "pairs", "met", "brier", "auc"]
    head += [f"{kind}@{t}" for t in taus for kind in ("f.alarm", "miss")]
    lines = [f"{'route conflicts':<{width}}" + "".join(f"{h:>14}" for h in head)]
    for name, res in results.items():
        for scenario, scores in res.get("conflicts", {}).items():
            pooled = scores["pooled"]
            cells = [scenario, str(pooled["count"])]
            for key in ("base_rate", "brier", "auc"):
                value = pooled.get(key)
                cells.append("-" if value is None else f"{value:.3f}")
            for t in taus:
                for kind in ("false_alarm", "miss"):
                    value = pooled.get(f"{kind}@{t}")
                    cells.append("-" if value is None else f"{100 * value:.1f}%")
            lines.append(f"{name:<{width}}" + "".join(f"{c:>14}" for c in cells))
    return "\n".join(lines)


def format_divergence_table(results: dict[str, dict]) -> str:
    """The planner-centric metric per method and scenario (``-`` where a method's results
    have none): scenes planned in, at each of the metric's times the mean distance between
    the plans given the prediction and given the realized futures, and at the last the mean
    lag, the shares of scenes held back and pushed on, and the shares of contacts (the plan
    given the prediction's, where the one that knew had none; the one that knew)."""
    width = max([22] + [len(name) + 2 for name in results])
    head = ["scenario", "scenes", *(f"dist {t:g}s" for t in TIMES)]
    head += [f"lag {TIMES[-1]:g}s", "held back", "pushed on", "contact", "knowing"]
    lines = [f"{'plan divergence':<{width}}" + "".join(f"{h:>11}" for h in head)]
    for name, res in results.items():
        for scenario, scores in (res.get("plan_divergence") or {}).items():
            if not scores.get("count"):
                continue
            cells = [scenario, str(scores["count"])]
            cells += [f"{d:.2f}" for d in scores["distance_mean"]]
            cells.append(f"{scores['lag_mean'][-1]:+.2f}")
            cells += [f"{100 * scores[k][-1]:.0f}%" for k in ("held_back", "pushed_on")]
            cells += [
                f"{100 * scores[k]:.0f}%" if k in scores else "-"
                for k in ("contact", "contact_knowing")
            ]
            lines.append(f"{name:<{width}}" + "".join(f"{c:>11}" for c in cells))
    return "\n".join(lines)


def plot_start_reliability(results: dict[str, dict], path: Path) -> Path:
    """The standing agents' reliability diagram at 3 s, a panel per scenario, a line per
    method (bins with at least 20 outcomes)."""
    from mp_planner.viz import new_figure, save_figure

    scenarios = sorted({sc for res in results.values() for sc in res.get("motion", {})})
    fig = new_figure(figsize=(3.6 * len(scenarios), 3.4))
    axes = fig.subplots(1, len(scenarios), squeeze=False)[0]
    for ax, sc in zip(axes, scenarios, strict=True):
        ax.plot([0, 1], [0, 1], ":", color="grey", lw=1)
        for name, res in results.items():
            if sc not in res.get("motion", {}):
                continue
            starts = res["motion"][sc]["starts"]
            if "3s" not in starts:
                continue
            bins = [b for b in starts["3s"]["bins"] if b["count"] >= 20]
            ax.plot(
                [b["predicted"] for b in bins],
                [b["observed"] for b in bins],
                "o-",
                ms=3,
                label=name,
            )
        ax.set_title(f"{sc}: standing agents, 3 s")
        ax.set_xlabel("predicted P(moves > 2 m)")
        ax.set_ylabel("observed frequency")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
    if axes[0].get_legend_handles_labels()[0]:  # no method had 20 standing agents in a bin
        axes[0].legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path)


def plot_step_error(results: dict[str, dict], path: Path, dt: float) -> Path:
    from matplotlib import colormaps

    from mp_planner.viz import new_figure, save_figure

    scenarios = list(next(iter(results.values()))["step_error"])
    legend_in = 2.5  # [in] the column the legend takes beside the plots
    width = 4 * len(scenarios) + legend_in
    fig = new_figure(figsize=(width, 3.2))
    axes = fig.subplots(1, len(scenarios), squeeze=False)
    # a colour each (tab20: the default cycle repeats after 10, and the table has more
    # methods), dashed for the fixed baselines so that the learned ones stand out
    palette = colormaps["tab20"]
    for ax, sc in zip(axes[0], scenarios, strict=True):
        for i, (name, res) in enumerate(results.items()):
            err = res["step_error"][sc]
            style = "--" if name in ("cv", "linear") else "-"
            color = palette(i % palette.N)
            ax.plot(dt * np.arange(1, len(err) + 1), err, style, color=color, label=name)
        ax.set_title(sc)
        ax.set_xlabel("look-ahead (s)")
        ax.set_ylabel("error of the most likely mode (m)")
        ax.grid(alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.tight_layout(rect=(0, 0, 1 - legend_in / width, 1))
    fig.legend(handles, labels, loc="center right", fontsize=7)
    return save_figure(fig, path)


def training_record(meta: dict | None) -> dict | None:
    """What a checkpoint's meta says of its training: optimizer steps, windows a step and
    wall-clock seconds (None where the checkpoint predates the field); None for a method
    without a checkpoint."""
    if meta is None:
        return None
    return {
        "steps": meta.get("steps"),
        "batch_size": meta.get("batch_size"),
        "train_seconds": meta.get("train_seconds"),
    }


def include_results(
    paths: list[str],
    results: dict[str, dict],
    split: str,
    max_scenes: int | None,
    plan: dict | None = None,
) -> dict[str, dict]:
    """``results`` after the methods of earlier ``--json`` files (in the order given).

    Raises:
        ValueError: a file is missing or not an evaluation, was made on another split,
            ``--max-scenes``, or ``plan`` settings (``plan_scenes``, ``plan_options``: where
            the file records them), or on other samples (another pooled sample count:
            another dataset), or names a method already present.
    """
    import json

    merged = {}
    for path in paths:
        try:
            earlier = json.loads(Path(path).read_text())
        except (OSError, json.JSONDecodeError) as err:
            raise ValueError(f"--include {path}: not a readable evaluation JSON ({err})") from err
        if not isinstance(earlier, dict) or not isinstance(earlier.get("methods"), dict):
            raise ValueError(f"--include {path}: no 'methods' (not an evaluate --json file)")
        for key, wanted in (("split", split), ("max_scenes", max_scenes)):
            if earlier.get(key) != wanted:
                raise ValueError(
                    f"--include {path}: {key} {earlier.get(key)!r}, this run's is {wanted!r}"
                )
        for key, wanted in (plan or {}).items():
            if key in earlier and earlier[key] != wanted:
                raise ValueError(
                    f"--include {path}: {key} {earlier[key]!r}, this run's is {wanted!r}"
                )
        for name, result in earlier["methods"].items():
            if name in merged or name in results:
                raise ValueError(f"--include {path}: method {name!r} is already in the table")
            merged[name] = result
    everything = {**merged, **results}
    counts = {name: r["pooled"]["count"] for name, r in everything.items()}
    if len(set(counts.values())) > 1:
        raise ValueError(
            f"--include: the methods were evaluated on different samples (pooled counts "
            f"{counts}): another dataset or split"
        )
    return everything


def _planner_options(text: str) -> dict:
    """The MpcConfig options of ``+KEY=VALUE...`` (a policy spec's, checked as one)."""
    from policies.base import parse_policy_spec

    if text and not text.startswith("+"):
        raise argparse.ArgumentTypeError(f"{text!r}: write +KEY=VALUE[+KEY=VALUE...]")
    try:
        return dict(parse_policy_spec(f"mpc-none{text}").options)
    except ValueError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def _metric_names(text: str) -> tuple[str, ...]:
    return tuple(comma_names(text, TABLE_KEYS, "metric"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.evaluate",
        description="The paper's prediction metrics on a dataset's test split for checkpoints, "
        "the Linear baseline and any registered predictor, per scenario, per category and per "
        "step.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument("--data", required=True, help="dataset directory")
    parser.add_argument("--checkpoint", nargs="*", default=[], help="checkpoints to evaluate")
    parser.add_argument(
        "--raw-sigma",
        action="store_true",
        help="also evaluate each checkpoint that carries a fitted Σ scale without it "
        "(the raw Σ the planner uses), as '<name> (raw Σ)'",
    )
    parser.add_argument(
        "--raster-shift",
        type=metre_pair,
        default=(0.0, 0.0),
        metavar="X,Y",
        help="move every window's raster of each checkpoint by X,Y metres (the agents and the "
        "road stay): how much the predictions depend on where the agents fall on the pixel "
        "grid; the methods are named '<name> @ X,Y m'",
    )
    parser.add_argument("--linear", action="store_true", help="add the Linear baseline")
    parser.add_argument(
        "--predictor", nargs="*", default=[], help="registered predictors by name (e.g. cv)"
    )
    parser.add_argument("--split", default="test", choices=("train", "val", "test"))
    parser.add_argument(
        "--max-scenes",
        type=positive_int,
        default=None,
        help="per scenario, only the first N scenes (quick runs)",
    )
    parser.add_argument(
        "--plan-scenes",
        type=non_negative_int,
        default=PLAN_SCENES,
        metavar="N",
        help="per scenario, the scenes the planner-centric metric plans in (two plans each, "
        "on the data ego's rebuilt route); 0 leaves it out",
    )
    parser.add_argument(
        "--plan-options",
        type=_planner_options,
        default={},
        metavar="+KEY=VALUE...",
        help="the planner's settings for the plan divergence, as a policy spec's options "
        "(e.g. '+decide=false' for the tree planner; default: the default planner)",
    )
    parser.add_argument(
        "--metrics",
        type=_metric_names,
        default=",".join(TABLE_KEYS),
        help="comma-separated columns of the printed and markdown tables (the JSON keeps all)",
    )
    parser.add_argument(
        "--include",
        nargs="*",
        default=[],
        metavar="JSON",
        help="earlier --json results of the same split to tabulate beside these (methods "
        "evaluated apart, e.g. side by side in two processes); a method name in two is refused",
    )
    parser.add_argument("--json", default=None, help="write the results here")
    parser.add_argument(
        "--png-dir",
        default=None,
        help="write the error-per-step plot and the standing agents' start reliability here",
    )
    parser.add_argument("--markdown", default=None, help="write the results table (markdown)")
    parser.add_argument("--no-progress", action="store_true")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from mp_planner.data.storage import DatasetError, load_dataset
    from mp_planner.models.checkpoint import CheckpointError, checkpoint_kind
    from mp_planner.predictors import PREDICTORS, make_predictor

    try:
        dataset = load_dataset(args.data)
    except (FileNotFoundError, DatasetError) as err:
        parser.error(str(err))
    horizon = int(dataset.meta["horizon"])
    methods: dict[str, Predictor] = {}
    for path in args.checkpoint:
        try:
            kind = checkpoint_kind(path)
            predictor = PREDICTORS[kind](
                checkpoint=path, horizon=horizon, include_ego=True, raster_shift=args.raster_shift
            )
        except (FileNotFoundError, CheckpointError) as err:
            parser.error(str(err))
        except ValueError as err:  # the predictor's own check of its arguments, named in err
            parser.error(f"{path}: {err}")
        if predictor.config.history != dataset.meta["history"]:
            parser.error(
                f"{path} reads H = {predictor.config.history} past steps, "
                f"{args.data} has H = {dataset.meta['history']}"
            )
        stem = Path(path).stem
        name = kind if stem == kind else f"{kind} ({stem})"
        if any(args.raster_shift):
            name += " @ {:g},{:g} m".format(*args.raster_shift)
        methods[name] = predictor
        if args.raw_sigma and predictor.sigma_scale:
            methods[f"{name} (raw Σ)"] = PREDICTORS[kind](
                checkpoint=path,
                horizon=horizon,
                include_ego=True,
                calibrated=False,
                raster_shift=args.raster_shift,
            )
    names = (["linear"] if args.linear else []) + list(args.predictor)
    for name in names:
        try:
            methods[name] = make_predictor(name, horizon=horizon, include_ego=True)
        except (ValueError, FileNotFoundError) as err:
            parser.error(str(err))
    if not methods and not args.include:
        parser.error("nothing to evaluate: pass --checkpoint, --linear, --predictor or --include")
    scenarios = list(dataset.meta["scenarios"])
    plan_config = MpcConfig(**args.plan_options)
    if args.plan_scenes and (short := plan_horizon_gap(dataset, plan_config)):
        print(f"plan divergence left out: {short}", file=sys.stderr)
        args.plan_scenes = 0
    results = {}
    for name, predictor in methods.items():
        per_sample = evaluate_predictor(
            predictor, dataset, args.split, args.max_scenes, not args.no_progress, desc=name
        )
        results[name] = report(per_sample, scenarios)
        if args.plan_scenes:
            per_scene = evaluate_plans(
                predictor,
                dataset,
                args.split,
                args.plan_scenes,
                not args.no_progress,
                desc=f"{name}: plans",
                config=plan_config,
            )
            results[name]["plan_divergence"] = plan_report(per_scene, scenarios)
        results[name]["predictor"] = predictor.name  # the registry name
        checkpoint = getattr(predictor, "checkpoint", None)
        results[name]["checkpoint"] = recorded_path(checkpoint) if checkpoint else None
        results[name]["training"] = training_record(getattr(predictor, "meta", None))
    try:
        results = include_results(
            args.include,
            results,
            args.split,
            args.max_scenes,
            {"plan_scenes": args.plan_scenes, "plan_options": args.plan_options},
        )
    except ValueError as err:
        parser.error(str(err))
    for where in [*scenarios, "mean_over_scenarios"]:
        if where in scenarios and where not in next(iter(results.values()))["per_scenario"]:
            continue
        print(f"\n{where} ({args.split} split)")
        print(format_table(results, where, args.metrics))
    print()
    print(format_category_table(results, "ade"))
    print(format_category_table(results, "min_ade_5"))
    print()
    print(format_motion_table(results))
    print()
    print(format_conflict_table(results))
    print()
    print(format_divergence_table(results))
    print(
        f"\ncalibration nominal: 1σ {NOMINAL_COVERAGE['in_1sigma']:.1%}, "
        f"2σ {NOMINAL_COVERAGE['in_2sigma']:.1%}"
    )
    if args.json:
        write_json_atomic(
            args.json,
            {
                "data": recorded_path(args.data),
                "split": args.split,
                "max_scenes": args.max_scenes,
                "plan_scenes": args.plan_scenes,
                "plan_options": args.plan_options,
                "methods": results,
            },
        )
        print(f"wrote {args.json}")
    if args.markdown:
        from mp_planner.io import atomic_path

        with atomic_path(args.markdown) as tmp:
            tmp.write_text(markdown_table(results, scenarios, args.metrics) + "\n")
        print(f"wrote {args.markdown}")
    if args.png_dir:
        png = Path(args.png_dir) / "step_error.png"
        print(f"wrote {plot_step_error(results, png, float(dataset.meta['dt']))}")
        png = Path(args.png_dir) / "start_reliability.png"
        print(f"wrote {plot_start_reliability(results, png)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
