"""The shipped learned planner on merge: a committed closed-loop reference."""

from __future__ import annotations

import pytest

import envs
from mp_planner.rollout.episode import run_episode
from policies import make_policy

SHIPPED = "rl-ppo@mp_planner/checkpoints/ppo_merge.pt"


@pytest.mark.parametrize(("seed", "steps"), [(10000, 72), (10002, 65)])
def test_the_shipped_merge_policy_drives_its_reference_episodes(seed, steps):
    """As in its 100-episode evaluation (docs/learned_planner.md): success at the same step."""
    result = run_episode(envs.make("merge"), make_policy(SHIPPED), seed)
    assert (result.outcome, result.steps) == ("success", steps)
