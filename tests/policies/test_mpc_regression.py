"""Seeded short closed-loop runs against committed references (do-mpc style): mpc-cv and
mpc-multipath with the shipped checkpoint (the deciding planner, the default), and
mpc-multipath on the contingency tree (``+decide=false``, the table's ablation row),
intersection.

Regenerate the references after an intended behaviour change with
``MP_PLANNER_REGENERATE=1 .venv/bin/python -m pytest tests/policies/test_mpc_regression.py``
and say why in the commit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import envs
from policies import make_policy

DATA = Path(__file__).parent.parent / "data"
RUNS = {
    "mpc-cv": (DATA / "mpc_cv_intersection_seed3.json", 3, 15),
    "mpc-multipath": (DATA / "mpc_multipath_intersection_seed5.json", 5, 20),
    "mpc-multipath+decide=false": (DATA / "mpc_multipath_tree_intersection_seed5.json", 5, 20),
}
"""Reference file, seed, steps: one reference for every x86-64 CPU. The network's predictions
differ in their last bits between torch's kernel paths (AVX2, AVX-512, the scalar default,
MKL's and oneDNN's own dispatch), and the closed loop can carry that to another branch choice
where a step sits on a tie: seed 3 did (8 cm and another critical agent within 20 steps under
OTHER_KERNELS), seeds 1, 2 and 4-8 moved by under 0.1 mm (seed 0 by 2 mm). Seed 5 (slows,
speeds up again, three branches on 18 of 20 steps) is the network's reference, and
:func:`test_the_network_reference_holds_on_other_kernels` keeps it off such a tie."""

OTHER_KERNELS = {"ATEN_CPU_CAPABILITY": "default", "ONEDNN_MAX_CPU_ISA": "SSE41"}
OTHER_KERNELS["MKL_CBWR"] = "COMPATIBLE"
"""Environment that sends the forward pass down other kernels than any machine's own: torch's
scalar code, oneDNN's SSE4.1 convolutions and MKL's compatible GEMM (each read at import)."""


def _run(name: str, seed: int, steps: int) -> dict[str, list]:
    policy = make_policy(name)
    env = envs.make("intersection")
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    states, variants, critical, weights, rows = [], [], [], [], []
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        plan = policy.last_plan
        states.append(obs["ego"][:4].astype(float).tolist())
        variants.append(plan.variant)
        critical.append(list(plan.telemetry.critical))
        branch_weights = [] if plan.branch_weights is None else plan.branch_weights.tolist()
        weights.append([round(w, 4) for w in branch_weights])
        rows.append(plan.telemetry.rows)  # the deciding planner's: the decided sides' rows
        assert not (term or trunc)
    env.close()
    return {
        "ego_states": states,
        "variants": variants,
        "critical": critical,
        "weights": weights,
        "rows": rows,
    }


def _assert_matches(run: dict, reference: dict) -> None:
    got, want = np.array(run["ego_states"]), np.array(reference["ego_states"])
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=0.05)  # x, y [m]
    np.testing.assert_allclose(got[:, 2], want[:, 2], atol=0.01)  # heading [rad]
    np.testing.assert_allclose(got[:, 3], want[:, 3], atol=0.05)  # speed [m/s]
    # the branch choices: which agent got a branch of its own, and the branch weights
    assert run["critical"] == reference["critical"]
    assert run["rows"] == reference["rows"]  # which regions the decision puts the ego beside
    for got_w, want_w in zip(run["weights"], reference["weights"], strict=True):
        np.testing.assert_allclose(got_w, want_w, atol=0.02)  # [] on an emergency step


@pytest.mark.parametrize("name", sorted(RUNS))
def test_closed_loop_matches_the_committed_reference(name):
    path, seed, steps = RUNS[name]
    run = _run(name, seed, steps)
    if os.environ.get("MP_PLANNER_REGENERATE"):
        path.write_text(json.dumps(run, indent=1) + "\n")
    _assert_matches(run, json.loads(path.read_text()))


def test_the_network_reference_holds_on_other_kernels(tmp_path):
    """The network's reference run, driven again in a process whose torch computes along
    other kernels (OTHER_KERNELS), matches the committed reference as closely as the test
    above asks: a CPU's last-bit differences do not reach the branch choices."""
    path, seed, steps = RUNS["mpc-multipath"]
    out = tmp_path / "run.json"
    code = (
        "import json, torch\n"
        "from tests.policies.test_mpc_regression import _run\n"
        f"run = _run('mpc-multipath', {seed}, {steps})\n"
        f"open({str(out)!r}, 'w').write(json.dumps(run))\n"
        "print(torch.backends.cpu.get_cpu_capability())\n"
    )
    root = Path(__file__).resolve().parent.parent.parent
    done = subprocess.run(
        [sys.executable, "-c", code],
        cwd=root,
        env={**os.environ, **OTHER_KERNELS},
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split()[-1] == "DEFAULT"  # the process did take the scalar kernels
    _assert_matches(json.loads(out.read_text()), json.loads(path.read_text()))
