"""The committed closed-loop table (docs/closed_loop.json, the README's tables) still
describes the code: a few of its episodes — the shortest success, collision and timeout of the
MPC policies it holds, and the shortest success of ``mpc-multipath`` — are driven again and
must end the same way at the same step."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import envs
from mp_planner.rollout import run_episode
from policies import make_policy

TABLE = Path(__file__).parent.parent.parent / "docs" / "closed_loop.json"
CHEAP = ("mpc-cv", "mpc-multipath")  # policies without the oracle's simulator copies
NETWORK = "mpc-multipath"


def _picks() -> list[tuple[str, str, int, str, int]]:
    groups = json.loads(TABLE.read_text())
    episodes = [
        (e, g["policy"])
        for g in groups
        if g["policy"] in CHEAP and g.get("provenance")
        for e in g["per_episode"]
    ]

    def shortest(of: list[tuple[dict, str]]) -> tuple[str, str, int, str, int]:
        e, policy = min(of, key=lambda p: (p[0]["steps"], p[0]["scenario"], p[1], p[0]["seed"]))
        return e["scenario"], policy, e["seed"], e["outcome"], e["steps"]

    picks = []
    for outcome in ("success", "collision", "timeout"):
        of = [p for p in episodes if p[0]["outcome"] == outcome]
        if of:
            picks.append(shortest(of))
    # and one episode through a network's predictions (rasters, the in-range window, the
    # forward pass), which the constant-velocity picks above never touch
    of = [p for p in episodes if p[0]["policy"] == NETWORK and p[0]["outcome"] == "success"]
    if of:
        picks.append(shortest(of))
    return picks


def test_the_table_records_what_produced_it():
    groups = json.loads(TABLE.read_text())
    current = [g for g in groups if g.get("provenance")]
    assert current, "no group of the table records its commit and versions"
    for g in current:
        made_by = g["provenance"]
        assert made_by["commit"] and made_by["highway-env"] and made_by["torch"]
        assert made_by["piqp"] and made_by["cvxpy"]


@pytest.mark.parametrize("scenario, policy, seed, outcome, steps", _picks())
def test_a_committed_episode_ends_as_the_table_says(scenario, policy, seed, outcome, steps):
    agent = make_policy(policy)
    env = envs.make(scenario)
    agent.bind_env(env)
    try:
        result = run_episode(env, agent, seed)
    finally:
        env.close()
    assert (result.outcome, result.steps) == (outcome, steps)
