"""The README's generated tables agree with the committed results."""

from __future__ import annotations

import json

import pytest

from mp_planner import report


def test_the_readme_tables_are_what_the_committed_json_gives():
    assert report.main(["--check"]) == 0


def test_a_stale_or_unknown_block_is_found(tmp_path, capsys):
    (tmp_path / "docs").mkdir()
    groups = [
        {
            "policy": "idm",
            "scenario": "merge",
            "summary": {"collision_rate": 0.0, "success_rate": 1.0},
        },
        {
            "policy": "mpc-cv",
            "scenario": "merge",
            "summary": {"collision_rate": 0.1, "success_rate": 0.5},
        },
    ]
    (tmp_path / "docs" / "closed_loop.json").write_text(json.dumps(groups))
    readme = tmp_path / "README.md"
    readme.write_text("intro\n<!-- generated: closed-loop -->\nold\n<!-- end generated -->\nrest\n")
    assert report.main(["--readme", str(readme), "--check"]) == 1
    assert "block 'closed-loop' is stale" in capsys.readouterr().out
    assert report.main(["--readme", str(readme)]) == 0
    text = readme.read_text()
    assert "| `mpc-cv` | 10 / 50 |" in text and "| `idm` | 0 / 100 |" in text
    assert text.startswith("intro\n") and text.endswith("<!-- end generated -->\nrest\n")
    assert report.main(["--readme", str(readme), "--check"]) == 0
    readme.write_text("<!-- generated: nonsense -->\n<!-- end generated -->\n")
    with pytest.raises(ValueError, match="unknown generated block 'nonsense'"):
        report.main(["--readme", str(readme), "--check"])


def test_the_prediction_and_bench_blocks_are_drawn_from_their_json(tmp_path):
    (tmp_path / "docs").mkdir()
    methods = {
        "multipath": {"per_scenario": {"merge": {"min_ade_5": 0.5, "ade": 1.25}}},
        "linear": {"per_scenario": {"merge": {"min_ade_5": None, "ade": 2.0}}},
    }
    (tmp_path / "docs" / "eval_all.json").write_text(json.dumps({"methods": methods}))
    assert report.prediction_block(tmp_path).splitlines() == [
        "| minADE_5 / ADE, m | merge |",
        "|---|---|",
        "| `multipath` | 0.50 / 1.25 |",
        "| `linear` | 2.00 |",
    ]
    piqp = {"plan_ms_median": 5.25, "plan_ms_p99": 9.6, "solve_ms_median": 2.5}
    bench = {
        "planner": {"merge": {"PIQP": piqp, "OSQP": {}}},
        "prediction": {"10": {"ms_per_scene": 16.5}, "5": {"ms_per_scene": 12.25}, "scaling": {}},
    }
    (tmp_path / "docs" / "bench.json").write_text(json.dumps(bench))
    lines = report.bench_block(tmp_path).splitlines()
    assert "| plan median / p99 | 5.2 / 10 |" in lines and "| solve median | 2.50 |" in lines
    assert "| MultiPath predict, agents | 5 | 10 |" in lines  # ordered by count, not as text
    assert "| ms a scene | 12.2 | 16.5 |" in lines
