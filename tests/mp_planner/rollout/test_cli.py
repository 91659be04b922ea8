"""Bad input to ``python -m mp_planner.rollout``, as a new user types it: every planner option
string, env config and policy or scenario list either runs or exits 2 with one error line
naming the value (argparse's ``parser.error``), never a traceback and nothing written."""

from __future__ import annotations

import contextlib
import io
import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mp_planner.data.__main__ import main as data_main
from mp_planner.rollout.cli import main
from tests.envs.test_config_checks import configs
from tests.policies.test_policy_spec import option_specs

PROG = "python -m mp_planner.rollout: error: "


def _run(argv: list[str]) -> tuple[int, str]:
    """main(argv) in this process: (exit status, stderr)."""
    err, out = io.StringIO(), io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        try:
            code = main(argv)
        except SystemExit as stop:
            code = stop.code
    return code, err.getvalue()


def _assert_one_error_line(code: int, stderr: str, prog: str = PROG) -> str:
    assert code == 2, stderr
    assert "Traceback" not in stderr
    errors = [line for line in stderr.splitlines() if "error:" in line]
    assert len(errors) == 1 and stderr.rstrip().splitlines()[-1] == errors[0], stderr
    assert errors[0].startswith(prog)
    return errors[0]


@st.composite
def command_lines(draw) -> list[str]:
    """Mostly one change at a time from a command that runs: a policy spec with options, an
    env config, a repeat in a list or a flag given twice."""
    scenario, config = draw(configs())
    plain = st.sampled_from(["mpc-cv", "mpc-none", "idm"])
    policies = [draw(plain | option_specs())]
    if draw(st.integers(0, 3)) == 0:
        policies.append(draw(st.sampled_from([policies[0], "idm", "mpc-none"])))
    scenarios = draw(st.sampled_from([scenario] * 8 + [f"{scenario},{scenario}", "all"]))
    argv = ["--scenario", scenarios, "--policy", ",".join(policies)]
    if config and draw(st.booleans()):
        argv += ["--env-config", json.dumps(config)]
    argv += draw(st.sampled_from([[]] * 10 + [["--policy", "idm"], ["--scenario", scenario]]))
    return argv


@settings(max_examples=60)
@given(argv=command_lines())
def test_every_command_line_runs_or_exits_2_with_one_line(argv):
    with tempfile.TemporaryDirectory() as root:
        results = Path(root) / "results"
        tail = ["--episodes", "1", "--duration", "0.2", "--no-progress", "--results"]
        code, stderr = _run([*argv, *tail, str(results)])
        if code == 2:
            _assert_one_error_line(code, stderr)
            assert not results.exists()  # nothing half-written
        else:
            assert code == 0 and "Traceback" not in stderr, stderr


@pytest.mark.parametrize(
    "argv, line",
    [
        (
            ["--policy", "mpc-cv+epsilon=2"],
            PROG + "argument --policy: epsilon must be in (0, 1), got 2.0 (in policy "
            "'mpc-cv+epsilon=2')",
        ),
        (
            ["--policy", "idm", "--env-config", '{"policy_frequency": 0}'],
            PROG + "highway-env config policy_frequency=0 for scenario 'intersection': must be "
            "an integer >= 1",
        ),
    ],
)
def test_the_issue_examples_end_in_one_line_in_a_real_process(argv, line, tmp_path):
    run = subprocess.run(
        [sys.executable, "-m", "mp_planner.rollout", *argv, "--results", str(tmp_path / "r")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert _assert_one_error_line(run.returncode, run.stderr) == line
    assert not (tmp_path / "r").exists()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--policy", "mpc-cv,mpc-cv"], "policy 'mpc-cv' is given twice in 'mpc-cv,mpc-cv'"),
        (["--policy", "mpc-cv+epsilon=0.1,mpc-cv+epsilon=0.10"], "is given twice"),
        (["--policy", "idm", "--policy", "mpc-cv"], "argument --policy: given twice"),
        (["--scenario", "merge,merge"], "scenario 'merge' is given twice in 'merge,merge'"),
        (["--scenario", "merge", "--scenario", "highway"], "argument --scenario: given twice"),
        (["--checkpoint", "a.pt", "--checkpoint", "b.pt"], "argument --checkpoint: given twice"),
        (
            ["--checkpoint", *["mp_planner/checkpoints/multipath.pt"] * 2],
            "policy 'mpc-multipath@mp_planner/checkpoints/multipath.pt' is given twice",
        ),
    ],
)
def test_repeats_in_the_policy_and_scenario_lists_are_refused(argv, message):
    code, stderr = _run([*argv, "--episodes", "1", "--duration", "0.2", "--no-progress"])
    assert message in _assert_one_error_line(code, stderr)


def test_ray_not_installed_is_named_with_its_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` raises ImportError
    extra = (
        "the 'distributed' extra is not installed (no module named 'ray'): "
        "pip install -e '.[distributed]'"
    )
    code, stderr = _run(["--ray", "auto", "--policy", "idm", "--results", str(tmp_path / "r")])
    assert _assert_one_error_line(code, stderr) == f"{PROG}--ray: {extra}"
    assert not (tmp_path / "r").exists()
    err = io.StringIO()
    with contextlib.redirect_stderr(err), pytest.raises(SystemExit) as stop:
        data_main(["build", "--out", str(tmp_path / "d"), "--ray", "auto", "--no-progress"])
    line = _assert_one_error_line(stop.value.code, err.getvalue(), "python -m mp_planner.data")
    assert line.endswith(f"--ray: {extra}")
    assert not list(tmp_path.glob("*d*"))
