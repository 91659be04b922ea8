"""The learned planner's action mapping, reward and gymnasium wrapper."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from mp_planner.planning.tracking import pure_pursuit_steering
from mp_planner.rl.env import (
    RewardConfig,
    RlEnv,
    env_action,
    step_reward,
)
from mp_planner.rl.features import FEATURES
from mp_planner.types import Dynamics
from policies.idm import IdmParams
from tests.mp_planner.rl.test_features import observation

DYN = Dynamics(dt=0.2, substeps=3, max_acceleration=5.0, max_steering=np.pi / 4)


def test_acceleration_is_a_share_of_the_range_and_steering_follows_the_route():
    obs = observation((0, 0, 0.0, 8.0), route_heading=0.2)  # the route bends away to the left
    act = env_action("acceleration", [0.5], obs, DYN)
    expected = pure_pursuit_steering(
        obs["route"][:, :2].astype(float),
        np.zeros(2),
        0.0,
        8.0,
        length=5.0,
        lookahead_time=IdmParams().lookahead_time,  # the same controller as idm's
        min_lookahead=IdmParams().min_lookahead,
    )
    assert act[0] == pytest.approx(0.5)
    assert act[1] == pytest.approx(expected / DYN.max_steering) and act[1] > 0


def test_braking_stops_at_standstill_and_raw_passes_through():
    slow = observation((0, 0, 0, 0.5))
    # full braking would reverse a 0.5 m/s ego within the step: −0.5 / 0.2 = −2.5 m/s²
    assert env_action("acceleration", [-1.0], slow, DYN)[0] == pytest.approx(-2.5 / 5.0)
    fast = observation((0, 0, 0, 10.0))
    np.testing.assert_allclose(env_action("raw", [0.3, -0.4], fast, DYN), [0.3, -0.4], atol=1e-6)
    np.testing.assert_allclose(env_action("raw", [3.0, -9.0], fast, DYN), [1.0, -1.0])  # clipped


def test_an_action_of_the_wrong_size_or_kind_is_refused():
    obs = observation((0, 0, 0, 5))
    with pytest.raises(ValueError, match="has 1 values"):
        env_action("acceleration", [0.1, 0.2], obs, DYN)
    with pytest.raises(ValueError, match="unknown action 'brake'"):
        env_action("brake", [0.1], obs, DYN)


def test_reward_closed_forms():
    w = RewardConfig(progress=1.0, comfort=0.1, success=10.0, collision=20.0)
    pace = 10.0 * DYN.dt  # 2 m a step at 10 m/s
    assert step_reward(w, pace, 10.0, 0.0, DYN, "running") == pytest.approx(1.0)
    assert step_reward(w, pace, 10.0, 5.0, DYN, "running") == pytest.approx(0.9)
    assert step_reward(w, 0.0, 10.0, 0.0, DYN, "success") == pytest.approx(10.0)
    assert step_reward(w, 0.0, 10.0, 0.0, DYN, "collision") == pytest.approx(-20.0)
    assert step_reward(w, 0.0, 10.0, 0.0, DYN, "off_road") == pytest.approx(-20.0)
    with pytest.raises(ValueError, match="comfort must be finite and >= 0"):
        RewardConfig(comfort=-1.0)


def test_the_wrapper_observes_a_vector_and_rewards_progress():
    env = RlEnv(envs.make("merge", duration=2.0))
    obs, info = env.reset(seed=20000)
    assert obs.shape == (FEATURES,) and env.action_space.shape == (1,)
    assert set(info) == {"success", "crashed", "route_progress"}
    total, start = 0.0, float(info["route_progress"])
    done = False
    while not done:
        obs, reward, terminated, truncated, info = env.step(np.array([0.0], np.float32))
        total += reward
        done = terminated or truncated
    progressed = float(info["route_progress"]) - start
    reference = float(env.unwrapped.route.reference_speed[0])
    # cruising without a collision: the reward is the progress at the reference pace
    assert not info["crashed"]
    assert total == pytest.approx(progressed / (reference * env.dynamics.dt), rel=0.05)
