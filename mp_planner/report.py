"""The README's summary tables, generated from the committed results so that they cannot
drift from them: ``python -m mp_planner.report`` rewrites each generated block of README.md
(between ``<!-- generated: NAME -->`` and ``<!-- end generated -->``) from its JSON;
``--check`` writes nothing and exits 1 naming every stale block (a test runs it).

Blocks: ``closed-loop`` — collision % / success % per policy and scenario of
``docs/closed_loop.json`` (100 seeded episodes each); ``prediction`` — minADE_5 / ADE per
method and scenario of ``docs/eval_all.json`` (the test split); ``bench`` — the planner's and
the predictor's times of ``docs/bench.json``; in ``docs/closed_loop.md``,
``closed-loop-intervals`` (the rates with Wilson intervals and mean speed) and
``closed-loop-planner`` (fallbacks, slack, chance violations, plan times, failure classes) of
``docs/closed_loop.json``; in ``docs/results.md``, the study's blocks; in
``docs/benchmarks.md``, ``benchmarks`` — every section of ``docs/bench.json``, one run.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

from mp_planner.gym_ids import SCENARIO_NAMES
from mp_planner.study import markdown_grid

ROOT = Path(__file__).resolve().parent.parent
SUMMARY_POLICIES = (
    "mpc-multipath",
    "mpc-multipath+decide=false",
    "mpc-multipath-single",
    "mpc-multipath-map",
    *(f"mpc-multipath@mp_planner/checkpoints/multipath_{n}.pt" for n in ("v1", "v3", "sweep")),
    "mpc-cv",
    "mpc-cv-single",
    "mpc-oracle",
    "mpc-none",
    *(f"rl-ppo@mp_planner/checkpoints/ppo_{n}.pt" for n in SCENARIO_NAMES),
    "idm",
)
"""The closed-loop table's rows, in order (policies the JSON lacks are left out): the default
planner, its tree ablation (``+decide=false``) and the tree's single-trajectory ablation, the
likeliest mode alone, the other shipped networks, then the other predictors, the shipped
learned planners and the baselines."""


def closed_loop_block(root: Path = ROOT) -> str:
    """The markdown table of ``docs/closed_loop.json``: collision % / success % (episodes)."""
    groups = json.loads((root / "docs" / "closed_loop.json").read_text())
    by = {(g["policy"], g["scenario"]): g["summary"] for g in groups if g.get("summary")}
    scenarios = [s for s in SCENARIO_NAMES if any(k[1] == s for k in by)]
    policies = [p for p in SUMMARY_POLICIES if any(k[0] == p for k in by)]

    def cell(policy: str, scenario: str) -> str:
        s = by.get((policy, scenario))
        return (
            "-" if s is None else f"{100 * s['collision_rate']:.0f} / {100 * s['success_rate']:.0f}"
        )

    return markdown_grid("collision / success %", policies, scenarios, cell)


PREDICTION_METHODS = (
    "multipath",
    "multipath (multipath_v1)",
    "multipath (multipath_paper_anchors)",
    "multipath (multipath_sweep)",
    "multipath (multipath_v3)",
    "multipath-mu",
    "min-of-k",
    "min-of-k-mu",
    "cvae",
    "regression",
    "regression-mu",
    "linear",
    "cv",
)
"""The prediction table's rows, in order (methods the JSON lacks are left out)."""


def training_cell(training: dict | None) -> str:
    """``steps × windows a step, wall hours`` of an evaluation's ``training`` record ("–" for
    a method without training, or a field the checkpoint predates)."""
    if not training or training.get("steps") is None:
        return "–"
    cell = f"{training['steps'] / 1000:g}k"
    if training.get("batch_size"):
        cell += f" × {training['batch_size']}"
    if training.get("train_seconds"):
        cell += f", {training['train_seconds'] / 3600:.1f} h"
    return cell


def prediction_block(root: Path = ROOT) -> str:
    """The markdown table of ``docs/eval_all.json``: minADE_5 / ADE (metres) per scenario,
    ADE alone for single-trajectory methods, and each method's training (steps × batch, wall
    time)."""
    methods = json.loads((root / "docs" / "eval_all.json").read_text())["methods"]
    scenarios = [s for s in SCENARIO_NAMES if any(s in m["per_scenario"] for m in methods.values())]
    lines = [
        "| minADE_5 / ADE, m | " + " | ".join(scenarios) + " | training |",
        "|---" * (len(scenarios) + 2) + "|",
    ]
    for name in PREDICTION_METHODS:
        if name not in methods:
            continue
        cells = []
        for scenario in scenarios:
            r = methods[name]["per_scenario"].get(scenario)
            if r is None:
                cells.append("-")
            elif r.get("min_ade_5") is None:
                cells.append(f"{r['ade']:.2f}")
            else:
                cells.append(f"{r['min_ade_5']:.2f} / {r['ade']:.2f}")
        cells.append(training_cell(methods[name].get("training")))
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bench_block(root: Path = ROOT) -> str:
    """Two markdown tables of ``docs/bench.json``: the default planner's plan and solve times
    per scenario, and one predict call's time per agent count."""
    bench = json.loads((root / "docs" / "bench.json").read_text())
    made_by = bench["provenance"]
    planner = bench["planner"]
    scenarios = [s for s in SCENARIO_NAMES if s in planner]
    lines = [
        "| planner (PIQP), ms | " + " | ".join(scenarios) + " |",
        "|---" * (len(scenarios) + 1) + "|",
        "| plan median / p99 | "
        + " | ".join(
            f"{planner[s]['PIQP']['plan_ms_median']:.1f} / {planner[s]['PIQP']['plan_ms_p99']:.0f}"
            for s in scenarios
        )
        + " |",
        "| solve median | "
        + " | ".join(f"{planner[s]['PIQP']['solve_ms_median']:.2f}" for s in scenarios)
        + " |",
        "",
    ]
    prediction = bench["prediction"]
    counts = sorted((k for k in prediction if k.isdigit()), key=int)
    lines += [
        "| MultiPath predict, agents | " + " | ".join(counts) + " |",
        "|---" * (len(counts) + 1) + "|",
        "| ms a scene | "
        + " | ".join(f"{prediction[c]['ms_per_scene']:.1f}" for c in counts)
        + " |",
    ]
    compare = prediction.get("compare")
    if compare:  # a second checkpoint timed beside the shipped one (bench --compare-checkpoint)
        rows = compare["agents"]
        lines.append(
            f"| ms a scene, `{Path(compare['checkpoint']).name}` ({compare['window_cover']} "
            "cover) | "
            + " | ".join(f"{rows[c]['ms_per_scene']:.1f}" if c in rows else "–" for c in counts)
            + " |"
        )
    options = prediction.get("in_range", {}).get("options", {})
    # what the predictors run (the folded channels-last copy), else the module as trained
    shipped = "folded_bn_channels_last" if "folded_bn_channels_last" in options else "fp32"
    if shipped in options:
        lines += [
            "",
            f"Closed-loop predict (only the {prediction['in_range']['agents']} agents within "
            f"{prediction['in_range']['radius_m']:g} m, one raster, as the MPC policy calls it): "
            f"{options[shipped]['ms_per_scene']:.1f} ms median.",
        ]
    lines += ["", _made_by(made_by)]
    return "\n".join(lines)


def _made_by(made_by: dict) -> str:
    threads = made_by["torch_threads"]
    return (
        f"Every figure of `docs/bench.json` is of one run: commit {made_by['commit'][:7]}, "
        f"{made_by['date']}, {made_by['cpu']} (torch {made_by['torch_cpu']}, "
        f"{threads} torch thread{'s' if threads != 1 else ''} in the process; every predict "
        f"runs on one), `{made_by['command']}`."
    )


def _table_by_path(section: dict, head: str, cells) -> list[str]:
    """A markdown table of a bench section keyed scenario → path → figures, after a blank
    line: ``head`` its header row (scenario and path first), ``cells(figures)`` the rest of a
    row with its closing bar."""
    lines = ["", head, "|---" * (head.count("|") - 1) + "|"]
    for s in (s for s in SCENARIO_NAMES if s in section):
        lines += [f"| {s} | {path} | {cells(r)}" for path, r in section[s].items()]
    return lines


def benchmarks_block(root: Path = ROOT) -> str:
    """Every section of ``docs/bench.json`` as markdown, for ``docs/benchmarks.md``: the env
    and policy steps, the planner's solver paths, prediction, throughput, memory; sections the
    run skipped say so (a skipped section shows no older figure as current)."""
    bench = json.loads((root / "docs" / "bench.json").read_text())
    scen = [s for s in SCENARIO_NAMES if s in bench.get("policy", {})]
    lines = [_made_by(bench["provenance"]), ""]
    env, policy = bench.get("env", {}), bench.get("policy", {})
    lines += [
        "| scenario | policy step ms | predict ms | plan ms | solve ms median / p99 "
        "| bare highway-env step ms | step / bare | DrivingEnv / bare step ms |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for s in scen:
        r, e = policy[s], env.get(s, {})
        bare = f"{e['driving_env_ms']:.1f} / {e['highway_env_ms']:.1f}" if e else "–"
        lines.append(
            f"| {s} | {r['policy_ms']:.1f} | {r['predict_ms_median']:.1f} | "
            f"{r['plan_ms_median']:.1f} | {r['solve_ms_median']:.2f} / {r['solve_ms_p99']:.1f} | "
            f"{r['highway_env_ms']:.1f} | {r['ratio']:.2f} | {bare} |"
        )

    def gap(r: dict) -> str:
        return "–" if r.get("position_gap_m_p99") is None else f"{r['position_gap_m_p99']:.3f}"

    lines += _table_by_path(
        bench.get("planner", {}),
        "| scenario | solver path | plan ms median / p99 | solve ms median / p99 | failed steps "
        "| gap p99 m | agents (max) |",
        lambda r: (
            f"{r['plan_ms_median']:.1f} / {r['plan_ms_p99']:.1f} | "
            f"{r['solve_ms_median']:.2f} / {r['solve_ms_p99']:.1f} | {r['failed_steps']} | "
            f"{gap(r)} | {r['agents_max']} |"
        ),
    )
    if bench.get("deciding"):
        lines += _table_by_path(
            bench["deciding"],
            "| scenario | deciding planner's path | plan ms median / p99 | occupancy / search ms "
            "| solve ms median | × the tree's plan | gap p99 m |",
            lambda r: (
                f"{r['plan_ms_median']:.1f} / {r['plan_ms_p99']:.1f} | "
                + (
                    "–"
                    if "search_ms_median" not in r
                    else f"{r['occupancy_ms_median']:.1f} / {r['search_ms_median']:.1f}"
                )
                + f" | {r['solve_ms_median']:.2f} | {r['plan_over_tree']:.2f} | {gap(r)} |"
            ),
        )
    prediction = bench.get("prediction", {})
    counts = sorted((k for k in prediction if k.isdigit()), key=int)
    lines += [
        "",
        "| MultiPath, every agent of a scene | " + " | ".join(counts) + " |",
        "|---" * (len(counts) + 1) + "|",
        "| ms a scene / windows | "
        + " | ".join(
            f"{prediction[c]['ms_per_scene']:.1f} / {prediction[c]['windows']:.1f}" for c in counts
        )
        + " |",
    ]
    in_range = prediction.get("in_range", {})
    if in_range:
        lines += [
            "",
            f"| closed-loop predict, {in_range['agents']} agents within {in_range['radius_m']:g} m "
            "| ms median | × fp32 | max abs. Δ mean, m | max abs. Δ π |",
            "|---|---|---|---|---|",
        ]
        for name, r in in_range["options"].items():
            lines.append(
                f"| {name} | {r['ms_per_scene']:.1f} | {r['ratio_to_fp32']:.2f} | "
                f"{r['max_mean_diff_m']:.1e} | {r['max_prob_diff']:.1e} |"
            )
    lines += ["", "| measure | figure |", "|---|---|"]
    raster = bench.get("raster", {})
    if raster:
        lines.append(
            "| raster, highway scene (10 / 20 agents) | "
            + " / ".join(f"{raster[k]['ms_per_scene']:.2f}" for k in sorted(raster, key=int))
            + " ms |"
        )
    for name, c in bench.get("collector", {}).items():
        lines.append(
            f"| TorchRL collection on {name}, frames/s: `Collector` / `MultiSyncCollector` (2) | "
            f"{c['collector_1_worker_frames_per_s']:.0f} / "
            f"{c['multisync_2_workers_frames_per_s']:.0f} (× {c['ratio']:.2f}) |"
        )
    for name, c in bench.get("rl", {}).items():
        batch = f", {c['frames_per_batch']:,}-frame batches" if "frames_per_batch" in c else ""
        lines.append(
            f"| PPO collection on {name} (the learned planner's env and actor{batch}), frames/s: "
            f"`Collector` / `MultiSyncCollector` (2) | "
            f"{c['collector_1_worker_frames_per_s']:.0f} / "
            f"{c['multisync_2_workers_frames_per_s']:.0f} (× {c['ratio']:.2f}) |"
        )
    roll = bench.get("rollouts", {})
    if "skipped" in roll:
        lines.append(f"| rollouts | skipped: {roll['skipped']} |")
    elif roll:
        lines.append(
            f"| {roll['episodes']} `{roll['policy']}` {roll['scenario']} episodes, episodes/s: "
            f"one process / 2 workers / Ray on 2 CPUs | {roll['serial']['episodes_per_s']:.3f} / "
            f"{roll['local_2_workers']['episodes_per_s']:.3f} (× {roll['ratio_2_workers']:.2f}) "
            f"/ {roll['ray_2_cpus']['episodes_per_s']:.3f} (× {roll['ray_over_local']:.2f} of "
            f"local; same outcomes: {roll['same_outcomes']}) |"
        )
    training = bench.get("training", {})
    if "in_process" in training:
        lines.append(
            "| training, agent samples/s in process (batch "
            f"{training['in_process']['batch_windows']} windows) | "
            f"{training['in_process']['agent_samples_per_s']:.0f} |"
        )
    if "skipped" in training:
        lines.append(f"| training from data (one process against `torchrun`) | skipped: "
                     f"{training['skipped']} |")  # fmt: skip
    for width, r in sorted(bench.get("width", {}).items(), key=lambda kv: int(kv[0])):
        lines.append(
            f"| width {width}: parameters, training agent samples/s, predict ms (20 in range) | "
            f"{r['parameters']:,} / {r['train_agent_samples_per_s']:.0f} / "
            f"{r['predict_ms_20_in_range']:.1f} |"
        )
    memory = bench.get("memory", {}).get("rollout")
    if memory:
        lines.append(
            f"| peak resident memory, {memory['episodes']} `mpc-multipath` episodes of "
            f"{memory['duration_s']:g} s | {memory['peak_rss_mb']:.0f} MB "
            f"({memory['wall_s']:.0f} s) |"
        )
    soak = bench.get("soak")
    if soak:
        lines.append(
            f"| soak, {soak['episodes']} episodes of {soak['duration_s']:g} s in one process | "
            f"{soak['rss_before_mb']:.0f} → {soak['rss_end_mb']:.0f} MB "
            f"({soak['growth_mb']:+.1f} MB) |"
        )
    sampling = bench.get("sampling", {})
    if "skipped" in sampling:
        lines.append(f"| CVAE samples for MultiPath's minADE | skipped: {sampling['skipped']} |")
    return "\n".join(lines)


def _results(root: Path) -> dict:
    return json.loads((root / "docs" / "results.json").read_text())


def results_blocks() -> dict:
    """The blocks of ``docs/results.md``, each from ``docs/results.json`` (the study)."""
    from mp_planner import study

    return {
        "results-closed-loop": lambda root: study.closed_loop_markdown(_results(root)["groups"]),
        "results-failures": lambda root: study.failures_markdown(_results(root)["groups"]),
        "results-join": lambda root: study.join_markdown(_results(root)["join"]),
        "results-correlation": lambda root: study.correlation_markdown(
            _results(root)["correlations"]
        ),
        "results-correlation-discriminating": lambda root: study.correlation_markdown(
            _results(root)["discriminating"]
        ),
        "results-correlation-scenarios": lambda root: study.scenario_correlation_markdown(
            _results(root)["correlations"]
        ),
        "results-summary": lambda root: study.summary_markdown(_results(root)["join"]),
    }


def closed_loop_doc_blocks() -> dict:
    """The blocks of ``docs/closed_loop.md``, each from ``docs/closed_loop.json``."""
    from mp_planner import study

    def groups(root: Path) -> list[dict]:
        return json.loads((root / "docs" / "closed_loop.json").read_text())

    return {
        "closed-loop-intervals": lambda root: study.closed_loop_markdown(groups(root), speed=True),
        "closed-loop-planner": lambda root: study.planner_markdown(groups(root)),
    }


BLOCKS = {
    "closed-loop": closed_loop_block,
    **closed_loop_doc_blocks(),
    "prediction": prediction_block,
    "bench": bench_block,
    "benchmarks": benchmarks_block,
    **results_blocks(),
}
DOCUMENTS = ("README.md", "docs/closed_loop.md", "docs/results.md", "docs/benchmarks.md")
"""The files with generated blocks (those that exist)."""


def write_study(
    store: Path | None,
    evaluation: Path,
    root: Path = ROOT,
    add: bool = False,
    carry: tuple[Path, ...] = (),
) -> Path:
    """Summarizes the results store ``store`` (None: none, the study is what ``carry`` gives)
    against the open-loop ``evaluation`` JSON into
    ``docs/results.json`` with its two figures (``docs/results_tradeoff.png``,
    ``docs/results_correlation.png``); returns the JSON's path. With ``add``, the groups of the
    existing ``docs/results.json`` that the store does not hold are kept (:func:`study.study`'s
    ``keep``); ``carry``: rollout JSON files (``python -m mp_planner.rollout --json``, e.g.
    ``docs/closed_loop.json``) whose groups are kept so as well, before ``add``'s."""
    from mp_planner import study
    from mp_planner.io import atomic_path, write_json_atomic
    from mp_planner.rollout.store import ResultStore

    records = []
    if store is not None:
        records = list(ResultStore(store).records())
        if not records:
            raise ValueError(f"results store {store} holds no episodes")
    elif not carry:
        raise ValueError("a study needs a results store or rollout JSON files to carry")
    docs = root / "docs"
    keep = []
    if add:
        if not (docs / "results.json").is_file():
            raise ValueError(f"--add: there is no {docs / 'results.json'} to add the store to")
        keep = json.loads((docs / "results.json").read_text())["groups"]
    for path in carry:
        carried = study.rollout_groups(json.loads(Path(path).read_text()))
        held = {(g["policy"], g["scenario"]) for g in carried}
        keep = carried + [g for g in keep if (g["policy"], g["scenario"]) not in held]
    methods = json.loads(evaluation.read_text())["methods"]
    summary = study.study(records, methods, keep=keep)
    summary["evaluation"] = os.path.relpath(evaluation.resolve(), root.resolve())
    for name, plot, data in (
        ("results_tradeoff.png", study.plot_tradeoff, summary["groups"]),
        ("results_correlation.png", study.plot_correlations, summary["correlations"]),
    ):
        with atomic_path(docs / name) as tmp:
            plot(data, tmp.with_suffix(".png"))
            tmp.with_suffix(".png").replace(tmp)
    return write_json_atomic(docs / "results.json", summary)


_BLOCK = re.compile(
    r"(?P<head><!-- generated: (?P<name>[\w-]+) -->\n)(?P<body>.*?)(?P<end><!-- end generated -->)",
    re.S,
)


def render(text: str, root: Path = ROOT) -> tuple[str, list[str]]:
    """(``text`` with every generated block rewritten, the names of the blocks that changed).

    Raises:
        ValueError: a block names no known generator.
    """
    changed: list[str] = []

    def fill(match: re.Match) -> str:
        name = match["name"]
        if name not in BLOCKS:
            raise ValueError(f"unknown generated block {name!r}; known: {', '.join(BLOCKS)}")
        body = BLOCKS[name](root) + "\n"
        if body != match["body"]:
            changed.append(name)
        return match["head"] + body + match["end"]

    return _BLOCK.sub(fill, text), changed


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.report",
        description="Rewrite the generated tables of README.md, docs/closed_loop.md and "
        "docs/results.md from "
        "docs/*.json (--check: only say which are stale, exit 1 if any). With --results DIR "
        "and/or --carry JSON..., first summarize that results store (python -m "
        "mp_planner.rollout --results DIR) and those rollout JSON files against the open-loop "
        "evaluation into docs/results.json and its figures.",
    )
    parser.add_argument("--root", type=Path, default=ROOT, help="the project's root")
    parser.add_argument("--results", type=Path, default=None, metavar="DIR", help="results store")
    parser.add_argument(
        "--eval",
        type=Path,
        default=None,
        help="open-loop evaluation JSON of the predictors (default: ROOT/docs/eval_all.json)",
    )
    parser.add_argument(
        "--add",
        action="store_true",
        help="with --results: keep the groups of the committed docs/results.json that the "
        "store does not hold (a study run in pieces, one store a piece; the store's groups "
        "replace those of the same policy and scenario)",
    )
    parser.add_argument(
        "--carry",
        type=Path,
        nargs="+",
        default=(),
        metavar="JSON",
        help="summarize the groups of these rollout JSON files (python -m mp_planner.rollout "
        "--json, e.g. docs/closed_loop.json and docs/study_runs/*.json) into the study too, "
        "where --results' store has none of the same policy and scenario (without --results: "
        "the study of these files alone)",
    )
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    if args.add and args.results is None:
        parser.error("--add adds a results store to docs/results.json: give --results DIR")
    for path in args.carry:
        if not path.is_file():
            parser.error(f"--carry {path}: no such file")
    root = args.root
    if args.results is not None or args.carry:
        if args.check:
            parser.error("--check reads the committed JSON; it takes no --results or --carry")
        evaluation = args.eval or root / "docs" / "eval_all.json"
        if args.results is not None and not args.results.is_dir():
            parser.error(f"--results {args.results}: no such results store")
        if not evaluation.is_file():
            parser.error(f"--eval {evaluation}: no such file")
        try:
            wrote = write_study(args.results, evaluation, root, args.add, tuple(args.carry))
            print(f"wrote {wrote}")
        except ValueError as err:
            parser.error(str(err))
    stale = 0
    for name in DOCUMENTS:
        path = root / name
        if not path.is_file():
            continue
        new, changed = render(path.read_text(), root)
        if args.check:
            for block in changed:
                print(f"{path}: block {block!r} is stale; run python -m mp_planner.report")
            stale += len(changed)
            continue
        if changed:
            from mp_planner.io import atomic_path

            with atomic_path(path) as tmp:
                tmp.write_text(new)
        print(f"{path}: {', '.join(changed) or 'nothing'} rewritten")
    return 1 if stale else 0


if __name__ == "__main__":
    sys.exit(main())
