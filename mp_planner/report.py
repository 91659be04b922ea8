"""The README's summary tables, generated from the committed results so that they cannot
drift from them: ``python -m mp_planner.report`` rewrites each generated block of README.md
(between ``<!-- generated: NAME -->`` and ``<!-- end generated -->``) from its JSON;
``--check`` writes nothing and exits 1 naming every stale block (a test runs it).

Blocks: ``closed-loop`` — collision % / success % per policy and scenario of
``docs/closed_loop.json`` (100 seeded episodes each); ``prediction`` — minADE_5 / ADE per
method and scenario of ``docs/eval_all.json`` (the test split); ``bench`` — the planner's and
the predictor's times of ``docs/bench.json``.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path

from mp_planner.gym_ids import SCENARIO_NAMES

ROOT = Path(__file__).resolve().parent.parent
SUMMARY_POLICIES = ("mpc-multipath", "mpc-cv", "mpc-oracle", "mpc-none", "idm")
"""The closed-loop table's rows, in order (policies the JSON lacks are left out)."""


def closed_loop_block(root: Path = ROOT) -> str:
    """The markdown table of ``docs/closed_loop.json``: collision % / success % (episodes)."""
    groups = json.loads((root / "docs" / "closed_loop.json").read_text())
    by = {(g["policy"], g["scenario"]): g["summary"] for g in groups if g.get("summary")}
    scenarios = [s for s in SCENARIO_NAMES if any(k[1] == s for k in by)]
    lines = [
        "| collision / success % | " + " | ".join(scenarios) + " |",
        "|---" * (len(scenarios) + 1) + "|",
    ]
    for policy in SUMMARY_POLICIES:
        if not any(k[0] == policy for k in by):
            continue
        cells = []
        for scenario in scenarios:
            s = by.get((policy, scenario))
            cells.append(
                "-"
                if s is None
                else f"{100 * s['collision_rate']:.0f} / {100 * s['success_rate']:.0f}"
            )
        lines.append(f"| `{policy}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


PREDICTION_METHODS = (
    "multipath",
    "min-of-k",
    "min-of-k-mu",
    "cvae",
    "regression",
    "regression-mu",
    "linear",
    "cv",
)
"""The prediction table's rows, in order (methods the JSON lacks are left out)."""


def prediction_block(root: Path = ROOT) -> str:
    """The markdown table of ``docs/eval_all.json``: minADE_5 / ADE (metres) per scenario,
    ADE alone for single-trajectory methods."""
    methods = json.loads((root / "docs" / "eval_all.json").read_text())["methods"]
    scenarios = [s for s in SCENARIO_NAMES if any(s in m["per_scenario"] for m in methods.values())]
    lines = [
        "| minADE_5 / ADE, m | " + " | ".join(scenarios) + " |",
        "|---" * (len(scenarios) + 1) + "|",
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
        lines.append(f"| `{name}` | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def bench_block(root: Path = ROOT) -> str:
    """Two markdown tables of ``docs/bench.json``: the default planner's plan and solve times
    per scenario, and one predict call's time per agent count."""
    bench = json.loads((root / "docs" / "bench.json").read_text())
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
    return "\n".join(lines)


BLOCKS = {"closed-loop": closed_loop_block, "prediction": prediction_block, "bench": bench_block}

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
        description="Rewrite the README's generated summary tables from docs/*.json "
        "(--check: only say which are stale, exit 1 if any).",
    )
    parser.add_argument("--readme", type=Path, default=ROOT / "README.md")
    parser.add_argument("--check", action="store_true")
    args = parser.parse_args(argv)
    text = args.readme.read_text()
    new, changed = render(text, args.readme.resolve().parent)
    if args.check:
        for name in changed:
            print(f"{args.readme}: block {name!r} is stale; run python -m mp_planner.report")
        return 1 if changed else 0
    if changed:
        from mp_planner.io import atomic_path

        with atomic_path(args.readme) as tmp:
            tmp.write_text(new)
    print(f"{args.readme}: {', '.join(changed) or 'nothing'} rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
