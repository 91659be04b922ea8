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
