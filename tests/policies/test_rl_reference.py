"""The shipped learned planners: committed closed-loop references."""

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


@pytest.mark.parametrize(
    ("seed", "outcome", "steps"), [(10077, "collision", 45), (10066, "success", 47)]
)
def test_the_shipped_roundabout_policy_drives_its_reference_episodes(seed, outcome, steps):
    """As in the table's row (docs/closed_loop.json): its shortest collision and success."""
    policy = make_policy("rl-ppo@mp_planner/checkpoints/ppo_roundabout.pt")
    result = run_episode(envs.make("roundabout"), policy, seed)
    assert (result.outcome, result.steps) == (outcome, steps)


@pytest.mark.parametrize(
    ("seed", "outcome", "steps"), [(10080, "collision", 11), (10000, "success", 200)]
)
def test_the_shipped_highway_policy_drives_its_reference_episodes(seed, outcome, steps):
    """As in the table's row (docs/closed_loop.json): its shortest collision, and a success
    (the episode's whole 200 steps)."""
    policy = make_policy("rl-ppo@mp_planner/checkpoints/ppo_highway.pt")
    result = run_episode(envs.make("highway"), policy, seed)
    assert (result.outcome, result.steps) == (outcome, steps)


@pytest.mark.parametrize(
    ("seed", "outcome", "steps"), [(10088, "collision", 21), (10039, "success", 31)]
)
def test_the_shipped_intersection_policy_drives_its_reference_episodes(seed, outcome, steps):
    """As in the table's row (docs/closed_loop.json): its shortest collision and success, with
    the crossing in its observation."""
    policy = make_policy("rl-ppo@mp_planner/checkpoints/ppo_intersection.pt")
    result = run_episode(envs.make("intersection"), policy, seed)
    assert (result.outcome, result.steps) == (outcome, steps)
