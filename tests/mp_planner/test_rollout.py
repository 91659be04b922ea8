from __future__ import annotations

import json

import pytest

from mp_planner import rollout


def test_rollout_cli_writes_results(tmp_path, capsys):
    out = tmp_path / "r.json"
    assert (
        rollout.main(
            ["--scenario", "merge", "--episodes", "2", "--json", str(out), "--no-progress"]
        )
        == 0
    )
    data = json.loads(out.read_text())
    assert [e["seed"] for e in data["episodes"]] == [10000, 10001]
    summary = data["summary"]["merge"]
    rates = sum(summary[f"{o}_rate"] for o in rollout.OUTCOMES)
    assert rates == pytest.approx(1.0)
    assert "merge" in capsys.readouterr().out


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--scenario", "moon"], "unknown scenario 'moon'"),
        (["--episodes", "-3"], "must be >= 1"),
        (["--env-config", "{bad"], "not valid JSON"),
        (["--scenario", "merge", "--env-config", '{"lanes": 3}'], "lanes"),
        (["--policy", "autopilot"], "autopilot"),
    ],
)
def test_rollout_cli_bad_input_exits_2(argv, message, capsys):
    with pytest.raises(SystemExit) as exc:
        rollout.main([*argv, "--no-progress"])
    assert exc.value.code == 2
    assert message in capsys.readouterr().err
