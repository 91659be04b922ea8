from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import envs
from policies import POLICIES, make_policy
from policies.idm import IdmParams, idm_acceleration

P = IdmParams()


def test_idm_free_road_closed_form():
    assert idm_acceleration(P, 0.0, 20.0, None, 0.0) == pytest.approx(P.comfort_acc)
    assert idm_acceleration(P, 20.0, 20.0, None, 0.0) == pytest.approx(0.0)
    assert idm_acceleration(P, 10.0, 20.0, None, 0.0) == pytest.approx(3.0 * (1 - 0.5**4))


def test_idm_equilibrium_gap_gives_zero_acceleration():
    v, v0 = 10.0, 20.0
    free = 1 - (v / v0) ** P.delta
    gap = (P.min_gap + v * P.time_headway) / np.sqrt(free)  # IDM equilibrium, dv = 0
    assert idm_acceleration(P, v, v0, gap, v) == pytest.approx(0.0, abs=1e-9)
    assert idm_acceleration(P, v, v0, gap / 2, v) < -P.comfort_acc


def test_unknown_policy_is_named():
    with pytest.raises(ValueError, match=r"'autopilot'.*idm"):
        make_policy("autopilot")
    assert {"idm", "highway-env-idm", "stand-still"} <= set(POLICIES)


def _drive(scenario: str, policy_name: str, seed: int):
    policy = make_policy(policy_name)
    env = envs.make(scenario, ego_driver=policy.ego_driver)
    obs, info = env.reset(seed=seed)
    policy.reset(obs, env.road_map)
    while True:
        action = policy.act(obs)
        assert action.shape == (2,) and np.all(np.abs(action) <= 1.0)
        obs, _, term, trunc, info = env.step(action)
        if term or trunc:
            return info


@pytest.mark.parametrize("scenario", ["merge", "roundabout"])
def test_idm_finishes_scenario(scenario):
    info = _drive(scenario, "idm", seed=10000)
    assert info["outcome"] == "success"


def test_idm_keeps_lane_on_highway():
    policy = make_policy("idm")
    env = envs.make("highway", duration=10.0, config={"vehicles_count": 0})
    obs, _ = env.reset(seed=1)
    policy.reset(obs, env.road_map)
    lane_y = obs["ego"][1]
    while True:
        obs, _, term, trunc, info = env.step(policy.act(obs))
        if term or trunc:
            break
    assert info["outcome"] == "success"
    assert abs(obs["ego"][1] - lane_y) < 0.2  # no reason to leave an empty lane
    assert obs["ego"][3] == pytest.approx(25.0, abs=1.0)  # the highway target speed


def test_stand_still_stops_without_reversing():
    policy = make_policy("stand-still")
    env = envs.make("merge", duration=8.0)  # 30 m/s at -5 m/s2 takes 6 s
    obs, _ = env.reset(seed=0)
    policy.reset(obs, env.road_map)
    speeds = []
    while True:
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        speeds.append(float(obs["ego"][3]))
        if term or trunc:
            break
    assert min(speeds) >= -1e-9 and speeds[-1] == pytest.approx(0.0, abs=1e-6)  # float round-off


@pytest.mark.parametrize("name", ["idm", "stand-still"])
def test_a_road_map_without_the_simulators_dynamics_is_refused_by_name(name):
    env = envs.make("merge")
    obs, _ = env.reset(seed=0)
    bare = replace(env.road_map, dynamics=None)  # as a map read from a dataset
    with pytest.raises(ValueError, match=rf"{name} needs the simulator's dynamics.*'merge'"):
        make_policy(name).reset(obs, bare)
