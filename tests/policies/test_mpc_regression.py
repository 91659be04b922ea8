"""Seeded short closed-loop runs against committed references (do-mpc style): mpc-cv and
mpc-multipath with the shipped checkpoint, intersection.

Regenerate the references after an intended behaviour change with
``MP_PLANNER_REGENERATE=1 .venv/bin/python -m pytest tests/policies/test_mpc_regression.py``
and say why in the commit.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest

import envs
from policies import make_policy

DATA = Path(__file__).parent.parent / "data"
RUNS = {
    "mpc-cv": (DATA / "mpc_cv_intersection_seed3.json", 3, 15),
    "mpc-multipath": (DATA / "mpc_multipath_intersection_seed3_{isa}.json", 3, 20),
}
"""Reference file, seed, steps. ``{isa}``: one reference per torch CPU kernel path
(``torch.backends.cpu.get_cpu_capability()``, lower case): the network's predictions differ in
their last bits between the AVX2 and AVX-512 kernels, and the closed loop carries that to
0.5 m of the ego's position within 20 steps (measured: the AVX-512 reference against an AVX2
AMD EPYC). ``mpc-cv`` runs no network and shares one reference."""


def _reference(template: Path) -> Path:
    import torch

    return Path(str(template).format(isa=torch.backends.cpu.get_cpu_capability().lower()))


def _run(name: str, seed: int, steps: int) -> dict[str, list]:
    policy = make_policy(name)
    env = envs.make("intersection")
    obs, _ = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    states, variants, critical, weights = [], [], [], []
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        plan = policy.last_plan
        states.append(obs["ego"][:4].astype(float).tolist())
        variants.append(plan.variant)
        critical.append(list(plan.telemetry.critical))
        branch_weights = [] if plan.branch_weights is None else plan.branch_weights.tolist()
        weights.append([round(w, 4) for w in branch_weights])
        assert not (term or trunc)
    env.close()
    return {"ego_states": states, "variants": variants, "critical": critical, "weights": weights}


@pytest.mark.parametrize("name", sorted(RUNS))
def test_closed_loop_matches_the_committed_reference(name):
    template, seed, steps = RUNS[name]
    path = _reference(template)
    run = _run(name, seed, steps)
    if os.environ.get("MP_PLANNER_REGENERATE"):
        path.write_text(json.dumps(run, indent=1) + "\n")
    if not path.exists():
        pytest.skip(f"no reference for this CPU's torch kernels: {path.name} (regenerate, above)")
    reference = json.loads(path.read_text())
    got, want = np.array(run["ego_states"]), np.array(reference["ego_states"])
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=0.05)  # x, y [m]
    np.testing.assert_allclose(got[:, 2], want[:, 2], atol=0.01)  # heading [rad]
    np.testing.assert_allclose(got[:, 3], want[:, 3], atol=0.05)  # speed [m/s]
    # the branch choices: which agent got a branch of its own, and the branch weights
    assert run["critical"] == reference["critical"]
    for got_w, want_w in zip(run["weights"], reference["weights"], strict=True):
        np.testing.assert_allclose(got_w, want_w, atol=0.02)  # [] on an emergency step
