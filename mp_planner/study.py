"""Does open-loop prediction quality predict closed-loop safety? The join of the two.

A results store (:mod:`mp_planner.rollout.store`) holds the closed-loop episodes of every
``mpc-<predictor>`` policy; the open-loop evaluation JSON (``docs/eval_all.json``, written by
``python -m mp_planner.evaluate``) holds each predictor's test-split metrics per scenario.
:func:`summarize_store` reduces the store to one summary per (policy, scenario) — the JSON
that is committed (``docs/results.json``), not the episodes — and :func:`join` pairs each
policy's closed-loop summary with its predictor's open-loop metrics. :func:`rank_correlations`
then asks, within each scenario, whether the predictors that rank better open-loop also rank
better closed-loop: Spearman's ρ across predictors per scenario, averaged over the scenarios
(so that a scenario's difficulty, which moves both, does not count as agreement), with a
bootstrap interval from resampling each scenario's predictors.
"""

from __future__ import annotations

import warnings
from collections import defaultdict
from collections.abc import Iterable
from pathlib import PurePath

import numpy as np

PAPER_METRICS = ("min_ade_5", "ade", "ll", "in_2sigma", "miss_5")
"""Test-split metrics of ``eval_all.json``'s ``per_scenario`` (a single trajectory's minADE_5
is its ADE)."""
PLANNING_METRICS = (
    "conflict_brier",
    "conflict_auc",
    "plan_distance_3s",
    "plan_lag_3s",
    "plan_held_back_3s",
    "plan_pushed_on_3s",
    "plan_contact",
)
"""The planning-aware ones (issue 44): the route conflicts' pooled Brier score and AUC
(:mod:`mp_planner.metrics.conflicts`), and the plan divergence at 3 s — mean distance, mean
lag, the shares of scenes held back and pushed on, the share whose plan met a realized agent
(:mod:`mp_planner.metrics.plan_divergence`) — of the method's ``(raw Σ)`` variant where
``eval_all.json`` has one: the Σ the planner is given."""
OPEN_LOOP_METRICS = PAPER_METRICS + PLANNING_METRICS
CLOSED_LOOP_OUTCOMES = ("collision_rate", "success_rate", "progress_m", "chance_violation_rate")
"""Per (policy, scenario) outcomes of the closed loop."""
DISCRIMINATING = ("intersection", "roundabout")
"""The scenarios that rank the predictors, over which issue 44's targets average ρ: named by
the study's first run (the tree planner, commit e0ff6f9: every predictor but one drove highway
and merge at 0–1 % collisions and 99–100 % success), fixed before the rerun. In the rerun on
the deciding planner highway's rates stay within binomial noise of each other (χ² test of
homogeneity p = 0.62 for both outcomes); merge separates success (63–100 %) but not
collisions (0–5 %)."""


def predictor_of(policy: str) -> str | None:
    """The ``eval_all.json`` method whose predictions policy ``policy`` plans around: ``cv``
    for ``mpc-cv``, the model kind for ``mpc-<kind>`` (its shipped network), and for
    ``mpc-<kind>@CKPT`` the name ``evaluate`` gives that file, ``<kind> (<file stem>)`` (the
    kind alone where the stem is the kind's: ``multipath (multipath_v1)`` for
    ``mpc-multipath@…/multipath_v1.pt``); ``multipath-map`` for the MAP ablation; None for
    policies without a predictor (``idm``, ``mpc-none``, the oracle). Planner options
    (``+KEY=VALUE``, :func:`policies.base.parse_policy_spec`) do not change the predictor."""
    head, _, checkpoint = policy.partition("@")
    name = head.partition("+")[0]
    if not name.startswith("mpc-") or name in ("mpc-none", "mpc-oracle"):
        return None
    kind = name.removeprefix("mpc-")
    if kind.endswith("-single") or kind.startswith("oracle"):
        return None
    stem = PurePath(checkpoint).stem if checkpoint else kind
    return kind if stem == kind else f"{kind} ({stem})"


def open_loop_metrics(methods: dict, predictor: str, scenario: str) -> dict[str, float | None]:
    """:data:`OPEN_LOOP_METRICS` of ``predictor`` on ``scenario`` from ``eval_all.json``'s
    ``methods``; ``multipath-map`` is MultiPath's most likely mode alone (its ADE, as a single
    trajectory; no Σ, so no LL or coverage; none of the planning-aware metrics, which
    evaluate does not compute for it). None where the JSON has no figure."""
    out = dict.fromkeys(OPEN_LOOP_METRICS)
    if predictor == "multipath-map":
        row = methods.get("multipath", {}).get("per_scenario", {}).get(scenario)
        if row is not None:
            out["min_ade_5"] = out["ade"] = row["ade"]
        return out
    method = methods.get(predictor, {})
    row = method.get("per_scenario", {}).get(scenario)
    if row is not None:
        out |= {m: row.get(m) for m in PAPER_METRICS}
        if out["min_ade_5"] is None:
            out["min_ade_5"] = row.get("ade")
    pooled = method.get("conflicts", {}).get(scenario, {}).get("pooled", {})
    out["conflict_brier"], out["conflict_auc"] = pooled.get("brier"), pooled.get("auc")
    planned = methods.get(f"{predictor} (raw Σ)", method).get("plan_divergence") or {}
    divergence = planned.get(scenario, {})
    if divergence.get("count"):
        out["plan_distance_3s"] = divergence["distance_mean"][-1]
        out["plan_lag_3s"] = divergence["lag_mean"][-1]
        out["plan_held_back_3s"] = divergence["held_back"][-1]
        out["plan_pushed_on_3s"] = divergence["pushed_on"][-1]
        out["plan_contact"] = divergence.get("contact")
    return out


def summarize_store(records: Iterable[dict]) -> list[dict]:
    """One group per (policy, scenario) of the store's records, as the rollout's JSON groups:
    ``policy``, ``scenario``, ``episodes``, ``seeds`` (first, last), ``summary``
    (:func:`~mp_planner.rollout.summary.summarize`), ``code`` (the code versions that wrote
    them) and ``provenance`` (of the newest record). Several records of one (policy,
    scenario, seed) — other code versions or configs — are refused: a summary mixes only
    one run of each episode."""
    from mp_planner.rollout.episode import EpisodeResult
    from mp_planner.rollout.summary import summarize

    by: dict[tuple[str, str], dict[int, tuple[EpisodeResult, dict]]] = defaultdict(dict)
    for record in records:
        key, result = record["key"], EpisodeResult(**record["result"])
        group = by[(key["policy"], key["scenario"])]
        if key["seed"] in group:
            other = group[key["seed"]][1]["key"]
            raise ValueError(
                f"the store holds {key['policy']} {key['scenario']} seed {key['seed']} twice "
                f"(code {other['code']} and {key['code']}, configs {other['env_config']} and "
                f"{key['env_config']}): summarize one run, e.g. a store per code version"
            )
        group[key["seed"]] = (result, record)
    groups = []
    for (policy, scenario), episodes in sorted(by.items()):
        seeds = sorted(episodes)
        results = [episodes[s][0] for s in seeds]
        groups.append(
            {
                "policy": policy,
                "scenario": scenario,
                "episodes": len(results),
                "seeds": [seeds[0], seeds[-1]],
                "summary": summarize(results),
                "code": sorted({episodes[s][1]["key"]["code"] for s in seeds}),
                "provenance": episodes[seeds[-1]][1]["provenance"],
            }
        )
    return groups


def rollout_groups(groups: Iterable[dict]) -> list[dict]:
    """The groups of a rollout's JSON (``python -m mp_planner.rollout --json``: one per policy
    and scenario, with its episodes) as :func:`summarize_store`'s, to carry into a study
    (:func:`study`'s ``keep``): the seeds from its first seed and episode count, its ``code``
    the commit of its provenance (a rollout JSON keeps no source digest). A group that
    interrupted, failed an episode or holds none is refused: the study counts whole runs."""
    out = []
    for g in groups:
        name = f"{g.get('policy')} on {g.get('scenario')}"
        if g.get("interrupted") or g.get("failed") or not g.get("episodes"):
            raise ValueError(
                f"the rollout group {name} is not a whole run (interrupted, failed episodes or "
                "none): carry only complete groups"
            )
        seeds = sorted(e["seed"] for e in g["per_episode"])
        if seeds != list(range(g["seed"], g["seed"] + g["episodes"])):
            raise ValueError(f"the rollout group {name}'s episodes are not seeds {g['seed']} on")
        out.append(
            {
                "policy": g["policy"],
                "scenario": g["scenario"],
                "episodes": g["episodes"],
                "seeds": [seeds[0], seeds[-1]],
                "summary": g["summary"],
                "code": [f"commit-{g['provenance']['commit'][:12]}"],
                "provenance": g["provenance"],
            }
        )
    return out


def join(groups: list[dict], methods: dict) -> list[dict]:
    """Rows (policy, predictor, scenario, episodes, the closed-loop outcomes, the open-loop
    metrics) for every group whose policy has a predictor and drives the default planner: a
    policy with planner options (``mpc-multipath+decide=false``, the tree) is another
    planner's row, kept in the groups and left out of the join, which ranks predictors on
    one planner."""
    rows = []
    for g in groups:
        predictor = predictor_of(g["policy"])
        if predictor is None or "+" in g["policy"].partition("@")[0]:
            continue
        s = g["summary"]
        row = {
            "policy": g["policy"],
            "predictor": predictor,
            "scenario": g["scenario"],
            "episodes": g["episodes"],
        }
        row.update({o: s.get(o) for o in CLOSED_LOOP_OUTCOMES})
        row.update(open_loop_metrics(methods, predictor, g["scenario"]))
        rows.append(row)
    return rows


def _spearman_rows(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Spearman's ρ of each row pair of ``x``, ``y`` [R, P]: Pearson's correlation of the
    ranks (ties get their mean rank); NaN for a row where either side is constant."""
    from scipy.stats import rankdata

    rx, ry = rankdata(x, axis=1), rankdata(y, axis=1)
    rx, ry = rx - rx.mean(1, keepdims=True), ry - ry.mean(1, keepdims=True)
    den = np.sqrt((rx**2).sum(1) * (ry**2).sum(1))
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (rx * ry).sum(1) / np.where(den > 0, den, 1.0), np.nan)


def rank_correlations(
    rows: list[dict],
    boot: int = 1000,
    seed: int = 0,
    min_predictors: int = 4,
    scenarios: Iterable[str] | None = None,
) -> dict[str, dict[str, dict]]:
    """Spearman's ρ between each open-loop metric and each closed-loop outcome.

    Over the rows' scenarios, or those of ``scenarios`` among them. Per scenario, ρ across
    the predictors that have both figures there (at least ``min_predictors`` of them); the
    estimate is the mean over those scenarios. The 95 %
    interval comes from ``boot`` bootstrap draws, each resampling every scenario's predictors
    with replacement (a draw's scenario with fewer than 3 distinct predictors, or a constant
    side, is left out of that draw's mean).

    Returns:
        ``{metric: {outcome: {"rho", "lo", "hi", "scenarios", "predictors", "per_scenario"}}}``
        (``rho`` None when no scenario has enough predictors or every usable one is constant;
        ``per_scenario``: each used scenario's own ρ).
    """
    rng = np.random.default_rng(seed)
    wanted = None if scenarios is None else set(scenarios)
    scenarios = sorted({r["scenario"] for r in rows if wanted is None or r["scenario"] in wanted})
    out: dict[str, dict[str, dict]] = {}
    for metric in OPEN_LOOP_METRICS:
        out[metric] = {}
        for outcome in CLOSED_LOOP_OUTCOMES:
            estimates, draws, used, counted = [], [], [], set()
            for scenario in scenarios:
                pairs = np.array(
                    [
                        (r[metric], r[outcome])
                        for r in rows
                        if r["scenario"] == scenario
                        and r[metric] is not None
                        and r[outcome] is not None
                    ],
                    dtype=float,
                ).reshape(-1, 2)
                n = len(pairs)
                if n < min_predictors:
                    continue
                rho = _spearman_rows(pairs[None, :, 0], pairs[None, :, 1])[0]
                if not np.isfinite(rho):
                    continue
                pick = rng.integers(0, n, (boot, n))
                drawn = _spearman_rows(pairs[pick, 0], pairs[pick, 1])
                picked = np.sort(pick, axis=1)
                distinct = 1 + (np.diff(picked, axis=1) != 0).sum(1)
                draws.append(np.where(distinct >= 3, drawn, np.nan))
                estimates.append(rho)
                used.append(scenario)
                counted |= {r["predictor"] for r in rows if r["scenario"] == scenario}
            if not estimates:
                out[metric][outcome] = {
                    "rho": None,
                    "lo": None,
                    "hi": None,
                    "scenarios": [],
                    "predictors": 0,
                    "per_scenario": {},
                }
                continue
            with np.errstate(invalid="ignore"), warnings.catch_warnings():
                warnings.simplefilter("ignore", RuntimeWarning)  # a draw with no scenario
                means = np.nanmean(np.stack(draws), axis=0)
            means = means[np.isfinite(means)]
            out[metric][outcome] = {
                "rho": float(np.mean(estimates)),
                "lo": float(np.quantile(means, 0.025)) if len(means) else None,
                "hi": float(np.quantile(means, 0.975)) if len(means) else None,
                "scenarios": used,
                "predictors": len(counted),
                "per_scenario": {sc: float(r) for sc, r in zip(used, estimates, strict=True)},
            }
    return out


def study(
    records: Iterable[dict], methods: dict, boot: int = 1000, keep: Iterable[dict] = ()
) -> dict:
    """The committed summary of a store: ``groups`` (:func:`summarize_store`), ``join``,
    ``correlations`` (:func:`rank_correlations` over every scenario) and ``discriminating``
    (over :data:`DISCRIMINATING`).

    ``keep``: groups of an earlier summary (its ``groups``) to carry over where the store has
    no group of the same (policy, scenario) — a study run in pieces, one store a piece (a
    machine's scratch disk need not keep a store), adds up in the committed summary. Each
    group keeps its own ``code`` and ``provenance``.
    """
    fresh = summarize_store(records)
    held = {(g["policy"], g["scenario"]) for g in fresh}
    carried = [g for g in keep if (g["policy"], g["scenario"]) not in held]
    groups = sorted(carried + fresh, key=lambda g: (g["policy"], g["scenario"]))
    rows = join(groups, methods)
    return {
        "groups": groups,
        "join": rows,
        "correlations": rank_correlations(rows, boot),
        "discriminating": rank_correlations(rows, boot, scenarios=DISCRIMINATING),
    }


# -- markdown ---------------------------------------------------------------------------------


def _rate(s: dict, key: str) -> str:
    lo, hi = s[f"{key}_ci95"]
    return f"{100 * s[key]:.0f} [{100 * lo:.0f}–{100 * hi:.0f}]"


def _scenarios(groups: list[dict]) -> list[str]:
    from mp_planner.gym_ids import SCENARIO_NAMES

    return [s for s in SCENARIO_NAMES if any(g["scenario"] == s for g in groups)]


def markdown_grid(corner: str, rows: list[str], columns: list[str], cell) -> str:
    """A markdown table: ``corner`` then ``columns`` as the header, one line per row name
    (in backticks) with ``cell(row, column)`` in each column."""
    lines = [f"| {corner} | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
    for row in rows:
        lines.append(f"| `{row}` | " + " | ".join(cell(row, c) for c in columns) + " |")
    return "\n".join(lines)


def closed_loop_markdown(groups: list[dict], speed: bool = False) -> str:
    """Collision % / success % with Wilson 95 % intervals (n) per policy and scenario; with
    ``speed``, the mean speed (m/s) after them."""
    by = {(g["policy"], g["scenario"]): g for g in groups}

    def cell(policy: str, scenario: str) -> str:
        g = by.get((policy, scenario))
        if g is None:
            return "–"
        s = g["summary"]
        rates = f"{_rate(s, 'collision_rate')} / {_rate(s, 'success_rate')}"
        if speed:
            rates += f", {s['mean_speed_mps']:.1f}"
        return f"{rates} (n = {g['episodes']})"

    policies = list(dict.fromkeys(g["policy"] for g in groups))
    return markdown_grid("policy", policies, _scenarios(groups), cell)


def failures_markdown(groups: list[dict]) -> str:
    """The failure classes of every (policy, scenario) with any."""
    lines = ["| policy | scenario | failures |", "|---|---|---|"]
    for g in groups:
        lines.append(f"| `{g['policy']}` | {g['scenario']} | {_named(g['summary']['failures'])} |")
    return "\n".join(lines)


def _named(failures: dict[str, int]) -> str:
    """``class count, …`` of the classes that occurred, or ``–``."""
    return ", ".join(f"{c} {n}" for c, n in failures.items() if n) or "–"


def planner_markdown(groups: list[dict]) -> str:
    """Per (policy, scenario): emergency fallbacks and slack (% of steps), realized chance
    violations (%), planning time a step (median of the episodes' medians / largest p99, ms),
    the failure classes and the commit that produced the group."""
    lines = [
        "| policy | scenario | fallback % steps | slack % steps | chance viol. % "
        "| plan ms median / p99 | failures | commit |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for g in groups:
        s = g["summary"]
        chance = s.get("chance_violation_rate")
        plan = (
            "–"
            if s.get("plan_ms_median") is None
            else f"{s['plan_ms_median']:.1f} / {s['plan_ms_p99']:.0f}"
        )
        chance_pct = _num(None if chance is None else 100 * chance, ".1f")
        commit = (g.get("provenance") or {}).get("commit", "")[:7] or "–"
        lines.append(
            f"| `{g['policy']}` | {g['scenario']} | {100 * s['fallback_rate']:.2f} "
            f"| {100 * s['slack_rate']:.0f} | {chance_pct} | {plan} "
            f"| {_named(s.get('failures', {}))} "
            f"| {commit} |"
        )
    return "\n".join(lines)


def _num(value, spec: str) -> str:
    return "–" if value is None else format(value, spec)


def join_markdown(rows: list[dict]) -> str:
    """Open-loop metrics beside closed-loop outcomes, per predictor and scenario."""
    lines = [
        "| predictor | scenario | minADE_5 m | ADE m | LL | 2σ % | miss % | collision % "
        "| success % | progress m | chance viol. % |",
        "|---" * 11 + "|",
    ]

    def pct(v):
        return _num(None if v is None else 100 * v, ".1f")

    for r in sorted(rows, key=lambda r: (r["scenario"], r["predictor"])):
        lines.append(
            f"| `{r['predictor']}` | {r['scenario']} | {_num(r['min_ade_5'], '.2f')} | "
            f"{_num(r['ade'], '.2f')} | {_num(r['ll'], '.2f')} | {pct(r['in_2sigma'])} | "
            f"{pct(r['miss_5'])} | {pct(r['collision_rate'])} | {pct(r['success_rate'])} | "
            f"{_num(r['progress_m'], '.0f')} | {pct(r['chance_violation_rate'])} |"
        )
    return "\n".join(lines)


def summary_markdown(rows: list[dict]) -> str:
    """The README's summary of the study: per predictor (rows, best mean displacement over
    the scenarios first; named by policy where two policies plan around one predictor, e.g.
    another checkpoint) and scenario, "collision % / success % · minADE_5 m" (ADE where there
    is none)."""
    scenarios = sorted({r["scenario"] for r in rows})
    policies = sorted({r["policy"] for r in rows})
    predictor = {r["policy"]: r["predictor"] for r in rows}
    names = [predictor[p] for p in policies]
    label = {p: predictor[p] if names.count(predictor[p]) == 1 else p for p in policies}
    by = {(label[r["policy"]], r["scenario"]): r for r in rows}

    def displacement(r: dict | None):
        return None if r is None else (r["min_ade_5"] if r["min_ade_5"] is not None else r["ade"])

    def order(name: str):
        found = [d for sc in scenarios if (d := displacement(by.get((name, sc)))) is not None]
        return (not found, float(np.mean(found)) if found else 0.0, name)

    def pct(v) -> str:
        return _num(None if v is None else 100 * v, ".0f")

    def cell(name: str, scenario: str) -> str:
        r = by.get((name, scenario))
        if r is None:
            return "–"
        return (
            f"{pct(r['collision_rate'])} / {pct(r['success_rate'])} · "
            f"{_num(displacement(r), '.2f')}"
        )

    return markdown_grid("predictor", sorted(label.values(), key=order), scenarios, cell)


def correlation_markdown(correlations: dict) -> str:
    """ρ [95 % interval] per open-loop metric (rows) and closed-loop outcome (columns)."""
    outcomes = list(CLOSED_LOOP_OUTCOMES)
    lines = ["| ρ | " + " | ".join(outcomes) + " |", "|---" * (len(outcomes) + 1) + "|"]
    for metric, by_outcome in correlations.items():
        cells = []
        for o in outcomes:
            c = by_outcome[o]
            if c["rho"] is None:
                cells.append("–")
            elif c["lo"] is None:
                cells.append(f"{c['rho']:+.2f}")
            else:
                cells.append(f"{c['rho']:+.2f} [{c['lo']:+.2f}, {c['hi']:+.2f}]")
        lines.append(f"| {metric} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def scenario_correlation_markdown(
    correlations: dict, outcomes: tuple[str, ...] = ("collision_rate", "success_rate")
) -> str:
    """Each scenario's own ρ (columns) per open-loop metric and closed-loop outcome (rows):
    where the mean over scenarios hides which scenario ranks the predictors."""
    scenarios = sorted(
        {
            sc
            for by in correlations.values()
            for o in outcomes
            for sc in by[o].get("per_scenario", {})
        }
    )

    def cell(row: str, scenario: str) -> str:
        metric, outcome = row.split(" → ")
        rho = correlations[metric][outcome].get("per_scenario", {}).get(scenario)
        return "–" if rho is None else f"{rho:+.2f}"

    rows = [f"{m} → {o}" for o in outcomes for m in correlations]
    return markdown_grid("ρ", rows, scenarios, cell)


# -- figures ----------------------------------------------------------------------------------


def plot_tradeoff(groups: list[dict], path) -> None:
    """Per scenario, each policy as a point of collision rate against success rate with their
    Wilson 95 % intervals: the safety–progress trade at a glance (the top left is best)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = _scenarios(groups)
    policies = list(dict.fromkeys(g["policy"] for g in groups))
    colors = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(policies), 2)))
    fig, axes = plt.subplots(1, len(scenarios), figsize=(4.2 * len(scenarios), 4.4), squeeze=False)
    for ax, scenario in zip(axes[0], scenarios, strict=True):
        for g in groups:
            if g["scenario"] != scenario:
                continue
            s, color = g["summary"], colors[policies.index(g["policy"])]
            x, y = 100 * s["collision_rate"], 100 * s["success_rate"]
            (xlo, xhi), (ylo, yhi) = s["collision_rate_ci95"], s["success_rate_ci95"]
            ax.errorbar(
                x,
                y,
                xerr=[[x - 100 * xlo], [100 * xhi - x]],
                yerr=[[y - 100 * ylo], [100 * yhi - y]],
                fmt="o",
                color=color,
                capsize=2,
                label=g["policy"],
            )
        ax.set(title=scenario, xlabel="collision %", xlim=(-3, 103), ylim=(-3, 103))
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("success %")
    handles, labels = [], []
    for ax in axes[0]:
        for h, label in zip(*ax.get_legend_handles_labels(), strict=True):
            if label not in labels:
                handles.append(h)
                labels.append(label)
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 6), fontsize=8)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_correlations(correlations: dict, path) -> None:
    """Heat map of ρ (metrics × outcomes), each cell annotated with ρ and its interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    metrics, outcomes = list(correlations), list(CLOSED_LOOP_OUTCOMES)
    rho = np.array(
        [
            [
                np.nan if correlations[m][o]["rho"] is None else correlations[m][o]["rho"]
                for o in outcomes
            ]
            for m in metrics
        ]
    )
    fig, ax = plt.subplots(figsize=(2.3 * len(outcomes) + 2.0, 0.8 * len(metrics) + 1.6))
    # aspect "auto": cells as wide as their interval's text, not square
    image = ax.imshow(rho, cmap="RdBu_r", vmin=-1, vmax=1, aspect="auto")
    for i, m in enumerate(metrics):
        for j, o in enumerate(outcomes):
            c = correlations[m][o]
            ax.text(
                j,
                i - 0.12,
                "–" if c["rho"] is None else f"{c['rho']:+.2f}",
                ha="center",
                va="center",
                fontsize=10,
            )
            if c["lo"] is not None:
                ax.text(
                    j,
                    i + 0.22,
                    f"[{c['lo']:+.2f}, {c['hi']:+.2f}]",
                    ha="center",
                    va="center",
                    fontsize=7,
                )
    ax.set_xticks(range(len(outcomes)), outcomes, rotation=20, ha="right")
    ax.set_yticks(range(len(metrics)), metrics)
    ax.set_title("Spearman ρ across predictors, mean over scenarios")
    fig.colorbar(image, ax=ax, shrink=0.8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
