"""Benchmarks: ``python -m mp_planner.bench [--quick] [--json OUT] [--data DIR --cvae CKPT]``.

Every speed and scale claim of the product, measured in one run on the machine at hand
(medians; ratios side by side in the same run):

- ``env`` (:mod:`.sim`): ms per step of :class:`envs.DrivingEnv` against the bare highway-env
  env of the same config, stepped in lockstep on the same seeds and actions, per scenario;
- ``policy`` (:mod:`.sim`): a whole ego policy step (observe + predict + plan; default
  ``mpc-multipath``) with its predict and plan parts, against the bare highway-env step of the
  same traffic, per scenario;
- ``raster`` (:mod:`.prediction`): ms to rasterize a highway scene with 10 and 20 agents;
- ``prediction`` (:mod:`.prediction`): one MultiPath forward pass per scene (all agents) with
  1, 5, 10, 20, 40 agents, and how the cost scales;
- ``sampling`` (:mod:`.prediction`): how many CVAE samples reach MultiPath's minADE at K = 16
  on the same test samples (needs ``--data`` and ``--cvae``);
- ``planner`` (:mod:`.planner`): the whole of ``plan`` and the QP solve alone (median, p99)
  per scenario for each solver path (PIQP, the default, and OSQP warm-started, both updated in
  place) on the same problems, with failed solves and their agreement;
- ``deciding`` (:mod:`.planner`): the deciding planner (``+decide=true``) drives; its
  ``plan``, occupancy, search and solve ms against the tree (``+decide=false``) and the
  deciding one on OSQP planning the same scenes in its shadow (the ratio of the medians, the
  plans' gap);
- ``collector`` (:mod:`.sim`): TorchRL ``Collector`` frames/s with 1 worker against
  ``MultiSyncCollector`` with 2;
- ``rl`` (:mod:`.sim`): the same for what PPO training collects (the learned planner's env and
  actor, :mod:`mp_planner.rl`), on the ``--collector-scenario``, in training's 2,048-frame
  batches (three timed);
- ``rollouts`` (:mod:`.rollouts`): episodes per second of the same seeded episodes in one
  process, on 2 local workers and as Ray tasks on a local 2-CPU head;
- ``training`` (:mod:`.training`): training steps in process, and with ``--data`` one
  process against ``torchrun`` with two;
- ``width`` (:mod:`.training`): the shipped config at ResNet width 16 and 32 (untrained):
  parameters, training agent samples/s and closed-loop predict ms for 20 agents in range;
- ``memory`` (:mod:`.memory`): peak resident memory of a 100-episode rollout and (with
  ``--data``) of one training epoch, each a child process;
- ``soak`` (:mod:`.soak`): resident memory over 500 short episodes in one process (growth from
  after the first episode to the end; target <= 50 MB). For a clean figure run it alone:
  ``--only soak``.
"""

from __future__ import annotations

import argparse

from tqdm import tqdm

import envs
from mp_planner.bench.memory import rollout_memory
from mp_planner.bench.planner import bench_deciding, bench_solvers
from mp_planner.bench.prediction import (
    INFERENCE_OPTIONS,
    QUICK_INFERENCE_OPTIONS,
    bench_inference,
    bench_prediction,
    bench_raster,
    bench_sampling,
)
from mp_planner.bench.rollouts import bench_rollouts
from mp_planner.bench.sim import bench_collector, bench_env, bench_policy, bench_rl_collector
from mp_planner.bench.soak import soak
from mp_planner.bench.training import bench_training, bench_training_scaling, bench_width
from mp_planner.cli import missing_extra, positive_float, positive_int
from mp_planner.io import write_json_atomic

SECTIONS = (
    "env",
    "policy",
    "raster",
    "prediction",
    "sampling",
    "planner",
    "deciding",
    "collector",
    "rl",
    "rollouts",
    "training",
    "width",
    "memory",
    "soak",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m mp_planner.bench",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--quick", action="store_true", help="few steps: a smoke run (~3 min)")
    parser.add_argument("--json", default=None, help="write the figures to this file")
    parser.add_argument("--collector-scenario", default="intersection", choices=envs.SCENARIOS)
    parser.add_argument(
        "--policy",
        default="mpc-multipath",
        help="ego policy of the policy, planner and memory benches",
    )
    parser.add_argument(
        "--checkpoint",
        default=None,
        help="MultiPath checkpoint of the prediction benches (default: shipped)",
    )
    parser.add_argument(
        "--compare-checkpoint",
        default=None,
        metavar="CKPT",
        help="a second MultiPath checkpoint whose all-agents predict the prediction section "
        "times beside --checkpoint's, the two taking turns on every scene",
    )
    parser.add_argument(
        "--data",
        default=None,
        help="dataset directory: the sampling section's test split and the training runs "
        "(without it those are skipped)",
    )
    parser.add_argument(
        "--cvae", default=None, help="CVAE checkpoint of the sampling section (needs --data)"
    )
    parser.add_argument(
        "--only", nargs="*", default=None, choices=SECTIONS, help="run only these sections"
    )
    parser.add_argument(
        "--epoch",
        action="store_true",
        help="training: also one whole epoch of --data in one process (its peak memory)",
    )
    parser.add_argument(
        "--memory-episodes",
        type=positive_int,
        default=100,
        help="episodes of the memory section's rollout (intersection, one process)",
    )
    parser.add_argument(
        "--memory-duration",
        type=positive_float,
        default=None,
        help="seconds per episode of that rollout (default: the scenario's 20 s)",
    )
    parser.add_argument(
        "--rollout-episodes",
        type=positive_int,
        default=20,
        help="episodes of the rollouts section (intersection, --policy, each way; the "
        "workers' start-up counts, as in a user's run)",
    )
    parser.add_argument(
        "--soak-episodes",
        type=positive_int,
        default=500,
        help="episodes of the soak section (intersection, --policy, one process)",
    )
    parser.add_argument(
        "--soak-duration",
        type=positive_float,
        default=2.0,
        help="seconds per soak episode (short episodes: many resets, where leaks show)",
    )
    parser.add_argument("--no-progress", action="store_true", help="hide the progress bars")
    return parser


def _row(cells, widths) -> str:
    pairs = enumerate(zip(cells, widths, strict=True))
    return "".join(f"{c:>{w}}" if i else f"{c:<{w}}" for i, (c, w) in pairs)


def _fmt(value, spec: str = ".1f") -> str:
    return "-" if value is None else format(value, spec)


def format_report(report: dict, policy: str) -> str:
    """The printed tables of every section that ran."""
    lines: list[str] = []
    if report.get("env"):
        w = (13, 15, 16, 7)
        lines += [_row(("scenario", "DrivingEnv ms", "highway-env ms", "ratio"), w)]
        for name, r in report["env"].items():
            lines.append(
                _row(
                    (
                        name,
                        f"{r['driving_env_ms']:.2f}",
                        f"{r['highway_env_ms']:.2f}",
                        f"{r['ratio']:.2f}",
                    ),
                    w,
                )
            )
        lines.append("")
    if report.get("policy"):
        w = (13, 16, 12, 10, 16, 7)
        lines.append(
            _row(
                ("scenario", f"{policy} ms", "predict ms", "plan ms", "highway-env ms", "ratio"), w
            )
        )
        for name, r in report["policy"].items():
            lines.append(
                _row(
                    (
                        name,
                        f"{r['policy_ms']:.1f}",
                        _fmt(r.get("predict_ms_median")),
                        _fmt(r.get("plan_ms_median")),
                        f"{r['highway_env_ms']:.2f}",
                        f"{r['ratio']:.2f}",
                    ),
                    w,
                )
            )
        lines.append("")
    for n, r in report.get("raster", {}).items():
        lines.append(f"raster, {n:>2} agents: {r['ms_per_scene']:.2f} ms per highway scene")
    prediction = report.get("prediction", {})
    for n, r in prediction.items():
        if n not in ("scaling", "in_range", "compare"):
            lines.append(
                f"multipath predict, {n:>2} agents: {r['ms_per_scene']:.1f} ms per scene "
                f"({r['ms_per_agent']:.2f} ms per agent, {r['windows']:.1f} windows)"
            )
    if "compare" in prediction:
        c = prediction["compare"]
        lines.append(f"  beside it, {c['checkpoint']} ({c['window_cover']} cover):")
        for n, r in c["agents"].items():
            lines.append(
                f"    {n:>2} agents: {r['ms_per_scene']:.1f} ms ({r['windows']:.1f} windows), "
                f"× {r['ratio']:.2f}"
            )
    if "scaling" in prediction:
        s = prediction["scaling"]
        lines.append(
            f"  cost ≈ {s['fixed_ms']:.1f} ms + {s['marginal_ms_per_agent']:.2f} ms per agent; "
            f"log-log slope {s['log_log_slope']:.2f}"
        )
    if "in_range" in prediction:
        r = prediction["in_range"]
        lines.append(
            f"closed-loop predict, {r['agents']} agents within {r['radius_m']:g} m (one raster):"
        )
        for name, o in r["options"].items():
            ratio = _fmt(o["ratio_to_fp32"], ".2f")
            lines.append(
                f"  {name:<24}{o['ms_per_scene']:>7.1f} ms  × {ratio} of fp32; max |Δμ| "
                f"{o['max_mean_diff_m']:.1e} m, max |Δπ| {o['max_prob_diff']:.1e}"
                + (f"; compiled in {o['compile_seconds']:.0f} s" if "compile_seconds" in o else "")
            )
    for width, r in report.get("width", {}).items():
        lines.append(
            f"width {width:>3}: {r['parameters']:,} parameters, "
            f"{r['train_agent_samples_per_s']:.0f} training agent samples/s, closed-loop "
            f"predict {r['predict_ms_20_in_range']:.1f} ms (20 agents in range)"
        )
    sampling = report.get("sampling")
    if sampling and "skipped" not in sampling:
        curve = ", ".join(f"{c}: {v:.2f}" for c, v in sampling["cvae_curve"].items())
        lines.append(
            f"\nMultiPath minADE_{sampling['multipath_modes']} "
            f"{sampling['multipath_min_ade']:.2f} m on {sampling['samples']} test samples; "
            f"CVAE minADE by samples: {curve}"
        )
        if sampling["cvae_samples_needed"] is None:
            lines.append(
                f"CVAE samples to match: more than {sampling['cvae_samples_needed_above']} "
                f"(> {sampling['ratio_above']:.0f} × MultiPath's trajectories)"
            )
        else:
            lines.append(
                f"CVAE samples to match: {sampling['cvae_samples_needed']:.1f} "
                f"({sampling['ratio']:.1f} × MultiPath's trajectories)"
            )
    elif sampling:
        lines.append(f"\nsampling: skipped ({sampling['skipped']})")
    if report.get("planner"):
        w = (13, 15, 10, 9, 11, 10, 8, 10)
        lines.append("")
        head = ("scenario", "solver path", "plan ms", "plan p99", "solve ms", "solve p99", "failed")
        lines.append(_row((*head, "gap m p99"), w))
        for name, paths in report["planner"].items():
            for solver, r in paths.items():
                lines.append(
                    _row(
                        (
                            name,
                            solver,
                            f"{r['plan_ms_median']:.1f}",
                            f"{r['plan_ms_p99']:.1f}",
                            f"{r['solve_ms_median']:.2f}",
                            f"{r['solve_ms_p99']:.1f}",
                            f"{r['failed_steps']}",
                            _fmt(r.get("position_gap_m_p99"), ".3f"),
                        ),
                        w,
                    )
                )
    if report.get("deciding"):
        w = (13, 21, 9, 9, 8, 8, 9, 7, 7, 10)
        head = ("scenario", "deciding", "plan ms", "plan p99", "occ ms", "search", "solve ms")
        lines.extend(["", _row((*head, "failed", "× tree", "gap m p99"), w)])
        for name, paths in report["deciding"].items():
            for path, r in paths.items():
                cells = (
                    name,
                    path,
                    f"{r['plan_ms_median']:.1f}",
                    f"{r['plan_ms_p99']:.1f}",
                    _fmt(r.get("occupancy_ms_median"), ".1f"),
                    _fmt(r.get("search_ms_median"), ".1f"),
                    f"{r['solve_ms_median']:.2f}",
                    f"{r['failed_steps']}",
                    f"{r['plan_over_tree']:.2f}",
                    _fmt(r.get("position_gap_m_p99"), ".3f"),
                )
                lines.append(_row(cells, w))
    for name, r in report.get("collector", {}).items():
        lines.append(
            f"\ncollector on {name}: 1 worker {r['collector_1_worker_frames_per_s']:.0f} frames/s, "
            f"MultiSync 2 workers {r['multisync_2_workers_frames_per_s']:.0f} frames/s, "
            f"ratio {r['ratio']:.2f}"
        )
    for name, r in report.get("rl", {}).items():
        lines.append(
            f"\nPPO collection on {name}: 1 worker {r['collector_1_worker_frames_per_s']:.0f} "
            f"frames/s, MultiSync 2 workers {r['multisync_2_workers_frames_per_s']:.0f} frames/s, "
            f"ratio {r['ratio']:.2f}"
        )
    rollouts = report.get("rollouts")
    if rollouts and "skipped" in rollouts:
        lines.append(f"\nrollouts: skipped ({rollouts['skipped']})")
    elif rollouts:
        lines.append(
            f"\nrollouts, {rollouts['episodes']} {rollouts['policy']} {rollouts['scenario']} "
            f"episodes: in process {rollouts['serial']['episodes_per_s']:.3f}/s, 2 workers "
            f"{rollouts['local_2_workers']['episodes_per_s']:.3f}/s (× "
            f"{rollouts['ratio_2_workers']:.2f}), Ray on 2 CPUs "
            f"{rollouts['ray_2_cpus']['episodes_per_s']:.3f}/s (× {rollouts['ray_over_local']:.2f}"
            f" of local); same outcomes: {rollouts['same_outcomes']}"
        )
    training = report.get("training", {})
    if "in_process" in training:
        r = training["in_process"]
        lines.append(
            f"multipath training step: {r['agent_samples_per_s']:.0f} agent samples/s in process "
            f"(batch {r['batch_windows']} windows)"
        )
    if "ratio" in training:
        one, two = training["1_process"], training["2_process"]
        lines.append(
            f"training from data: 1 process {one['agent_samples_per_s']:.0f}, torchrun 2 processes "
            f"{two['agent_samples_per_s']:.0f} agent samples/s, ratio {training['ratio']:.2f}"
        )
    elif "skipped" in training:
        lines.append(f"training from data: skipped ({training['skipped']})")
    memory = report.get("memory", {})
    if "rollout" in memory:
        r = memory["rollout"]
        lines.append(
            f"\npeak RSS: {r['peak_rss_mb']:.0f} MB for a {r['episodes']}-episode rollout "
            + (f"of {r['duration_s']:g} s episodes " if r.get("duration_s") else "")
            + f"({r['wall_s']:.0f} s)"
        )
    if "training_steps" in memory:
        r = memory["training_steps"]
        lines.append(
            f"peak RSS: {r['peak_rss_mb']:.0f} MB for {r['steps']} training steps "
            f"({r['wall_s']:.0f} s)"
        )
    if "training_epoch" in memory:
        r = memory["training_epoch"]
        lines.append(
            f"peak RSS: {r['peak_rss_mb']:.0f} MB for one training epoch ({r['wall_s']:.0f} s)"
        )
    soaked = report.get("soak")
    if soaked:
        lines.append(
            f"\nsoak: {soaked['episodes']} {soaked['policy']} episodes of "
            f"{soaked['duration_s']:g} s in one process ({soaked['wall_s']:.0f} s): RSS "
            f"{soaked['rss_start_mb']:.0f} MB after the first, {soaked['rss_end_mb']:.0f} MB at "
            f"the end, growth {soaked['growth_mb']:+.1f} MB (target <= 50), "
            f"{soaked['slope_mb_per_100']:+.1f} MB per 100 episodes over the second half"
        )
    return "\n".join(lines)


def _provenance(argv: list[str] | None) -> dict:
    """What made this run, for every section of its JSON alike: the commit and versions
    (:func:`mp_planner.rollout.summary.provenance`, taken before any section runs), the
    command line (``--json OUT``: the file's own path is no part of it), the date and torch's
    thread count."""
    import datetime
    import shlex
    import sys

    import torch

    from mp_planner.rollout.summary import provenance

    words = list(sys.argv[1:] if argv is None else argv)
    for i, word in enumerate(words[:-1]):  # where the JSON went is no property of the run
        if word == "--json":
            words[i + 1] = "OUT"
    return {
        **provenance(),
        "command": shlex.join(["python", "-m", "mp_planner.bench", *words]),
        "date": datetime.date.today().isoformat(),
        "torch_threads": torch.get_num_threads(),
    }


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.cvae and not args.data:
        parser.error("--cvae needs --data DIR (the test split it is measured on)")
    from policies import parse_policy_spec

    try:
        parse_policy_spec(args.policy)
    except ValueError as err:
        parser.error(f"--policy: {err}")
    quick = args.quick
    sections = args.only or list(SECTIONS)
    made_by = _provenance(argv)
    show = not args.no_progress
    report: dict[str, dict] = {name: {} for name in sections}
    steps = 30 if quick else 400
    if "env" in sections:
        for name in tqdm(envs.SCENARIOS, desc="env step", disable=not show):
            report["env"][name] = bench_env(name, steps)
    if "policy" in sections:
        for name in tqdm(envs.SCENARIOS, desc=f"{args.policy} step", disable=not show):
            report["policy"][name] = bench_policy(name, args.policy, steps // 2)
    if "raster" in sections:
        report["raster"] = bench_raster(10 if quick else 200)
    if "prediction" in sections:
        report["prediction"] = bench_prediction(
            args.checkpoint, 5 if quick else 100, compare=args.compare_checkpoint
        )
        report["prediction"]["in_range"] = bench_inference(
            args.checkpoint,
            2 if quick else 100,
            options=QUICK_INFERENCE_OPTIONS if quick else INFERENCE_OPTIONS,
        )
    if "sampling" in sections:
        if args.data and args.cvae:
            report["sampling"] = bench_sampling(
                args.data, args.checkpoint, args.cvae, 2 if quick else 100, progress=show
            )
        else:
            report["sampling"] = {"skipped": "needs --data DIR and --cvae CKPT"}
    if "planner" in sections:
        for name in tqdm(envs.SCENARIOS, desc="solver paths", disable=not show):
            report["planner"][name] = bench_solvers(name, 10 if quick else 150, args.policy)
    if "deciding" in sections:
        for name in tqdm(envs.SCENARIOS, desc="deciding planner", disable=not show):
            report["deciding"][name] = bench_deciding(name, 10 if quick else 150, args.policy)
    if "collector" in sections:
        report["collector"][args.collector_scenario] = bench_collector(
            args.collector_scenario, 100 if quick else 2000
        )
    if "rl" in sections:
        from mp_planner.rl.train import PpoConfig

        batch = 50 if quick else PpoConfig().frames_per_batch  # training's batch
        report["rl"][args.collector_scenario] = bench_rl_collector(
            args.collector_scenario, 2 * batch if quick else 3 * batch, batch
        )
    if "rollouts" in sections and (missing := missing_extra("ray", "distributed")):
        report["rollouts"] = {"skipped": f"Ray: {missing}"}
    elif "rollouts" in sections:
        episodes, duration = (4, 4.0) if quick else (args.rollout_episodes, None)
        report["rollouts"] = bench_rollouts("intersection", args.policy, episodes, duration)
    if "width" in sections:
        report["width"] = bench_width(args.checkpoint, 3 if quick else 30, 2 if quick else 50)
    if "training" in sections:
        report["training"]["in_process"] = bench_training(args.checkpoint, 3 if quick else 30)
    if "training" in sections:
        if args.data:  # the memory section shows the training runs' peak memory
            scaling = bench_training_scaling(args.data, 5 if quick else 100, args.epoch)
            memory = report.setdefault("memory", {})
            memory["training_steps"] = {
                key: scaling["1_process"][key] for key in ("steps", "peak_rss_mb", "wall_s")
            }
            if "epoch" in scaling:
                memory["training_epoch"] = scaling.pop("epoch")
            report["training"].update(scaling)
        else:
            report["training"]["skipped"] = "training from data needs --data DIR"
    if "memory" in sections:
        episodes, duration = (2, 2.0) if quick else (args.memory_episodes, args.memory_duration)
        report["memory"]["rollout"] = rollout_memory(
            episodes, "intersection", args.policy, duration
        )
        if "training_steps" not in report["memory"]:
            report["memory"]["training_skipped"] = "needs --data DIR and the training section"
    if "soak" in sections:  # last: the other sections' garbage is collected before it
        episodes = 5 if quick else args.soak_episodes
        report["soak"] = soak(
            episodes, "intersection", args.policy, args.soak_duration, progress=show
        )
    print(format_report(report, args.policy))
    if args.json:
        write_json_atomic(args.json, {**report, "provenance": made_by})
        print(f"wrote {args.json}")
    return 0
