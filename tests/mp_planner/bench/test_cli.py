"""The bench without the 'distributed' extra: the section that needs Ray is skipped with one
line naming the extra, not stopped with ModuleNotFoundError."""

from __future__ import annotations

import json
import sys

from mp_planner.bench.cli import main


def test_the_ray_section_is_skipped_naming_the_extra(monkeypatch, tmp_path, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    out = tmp_path / "bench.json"
    assert main(["--quick", "--only", "rollouts", "--no-progress", "--json", str(out)]) == 0
    skipped = [line for line in capsys.readouterr().out.splitlines() if "skipped" in line]
    assert skipped == [
        "rollouts: skipped (Ray: the 'distributed' extra is not installed (no module named "
        "'ray'): pip install -e '.[distributed]')"
    ]
    assert "distributed" in json.loads(out.read_text())["rollouts"]["skipped"]
