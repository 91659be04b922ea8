"""A seeded short closed-loop run of mpc-cv against a committed reference (do-mpc style).

Regenerate the reference after an intended behaviour change with
``MP_PLANNER_REGENERATE=1 .venv/bin/python -m pytest tests/policies/test_mpc_regression.py``
and say why in the commit.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

import envs
from policies import make_policy

REFERENCE = Path(__file__).parent.parent / "data" / "mpc_cv_intersection_seed3.json"
STEPS = 15


def _run() -> dict[str, list]:
    policy = make_policy("mpc-cv")
    env = envs.make("intersection")
    obs, _ = env.reset(seed=3)
    policy.reset(obs, env.road_map)
    states, variants = [], []
    for _ in range(STEPS):
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        states.append(obs["ego"][:4].astype(float).tolist())
        variants.append(policy.last_plan.variant)
        assert not (term or trunc)
    return {"ego_states": states, "variants": variants}


def test_mpc_cv_matches_the_committed_reference():
    run = _run()
    if os.environ.get("MP_PLANNER_REGENERATE"):
        REFERENCE.write_text(json.dumps(run, indent=1) + "\n")
    reference = json.loads(REFERENCE.read_text())
    got, want = np.array(run["ego_states"]), np.array(reference["ego_states"])
    np.testing.assert_allclose(got[:, :2], want[:, :2], atol=0.05)  # x, y [m]
    np.testing.assert_allclose(got[:, 2], want[:, 2], atol=0.01)  # heading [rad]
    np.testing.assert_allclose(got[:, 3], want[:, 3], atol=0.05)  # speed [m/s]
    # the chosen variants are kept in the file for reading; near-equal costs may flip them
