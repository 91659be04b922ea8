"""highway-env config values the presets pass on: every value is checked for type and range
where the env is built (``sim_config``), one line naming the key, the value and what is
allowed; whatever passes builds the env and drives it."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import envs
from envs.scenarios import SCENARIO_SPECS, sim_config


def test_the_presets_pass_their_own_checks():
    for spec in SCENARIO_SPECS.values():
        sim_config(spec, None)


@pytest.mark.parametrize(
    "scenario, overrides, message",
    [
        (
            "intersection",
            {"policy_frequency": 0},
            "highway-env config policy_frequency=0 for scenario 'intersection': must be an "
            "integer >= 1",
        ),
        ("merge", {"simulation_frequency": 16}, "must be a multiple of policy_frequency=5"),
        ("highway", {"vehicles_count": -1}, "vehicles_count=-1 for scenario 'highway'"),
        ("highway", {"vehicles_count": True}, "vehicles_count=true"),
        ("highway", {"vehicles_count": 2.5}, "must be an integer >= 0"),
        ("highway", {"lanes_count": 0}, "lanes_count=0"),
        ("highway", {"initial_lane_id": 4}, "a lane index below lanes_count=4"),
        ("intersection", {"spawn_probability": 1.5}, "must be a probability in [0, 1]"),
        ("intersection", {"destination": "o9"}, 'null or one of "o1", "o2", "o3"'),
        ("roundabout", {"incoming_vehicle_destination": 3}, "an exit index 0, 1 or 2"),
        ("highway", {"controlled_vehicles": 2}, "must be 1 (DrivingEnv drives one ego)"),
        ("merge", {"collision_reward": float("nan")}, "collision_reward=NaN"),
        ("highway", {"normalize_reward": 1}, "normalize_reward=1"),
        ("merge", {"manual_control": True}, "must be false"),
        ("intersection", {"duration": 5}, "duration cannot be set for scenario 'intersection'"),
        ("merge", {"observation": {"type": "Kinematics"}}, "builds its own observation"),
        ("merge", {"other_vehicles_type": "math.pi"}, "the import path of an IDMVehicle class"),
        ("highway", {"reward_speed_range": [30, 20]}, "low < high"),
        ("highway", {"action": {"type": "DiscreteMetaAction"}}, 'action.type="DiscreteMetaAction"'),
        (
            "highway",
            {"action": {"type": "ContinuousAction", "acceleration_range": [-5, 3]}},
            "action.acceleration_range=[-5, 3]",
        ),
        ("highway", {"action": {"type": "ContinuousAction", "x": 1}}, "unknown highway-env action"),
        ("highway", {"action": {"clip": True}}, '"type": "ContinuousAction"'),
        ("highway", {"moon": 1}, "unknown highway-env config key(s) ['moon']"),
    ],
)
def test_a_bad_value_is_named_with_what_is_allowed(scenario, overrides, message):
    with pytest.raises(ValueError) as err:
        sim_config(SCENARIO_SPECS[scenario], overrides)
    assert message in str(err.value) and "\n" not in str(err.value)


JUNK = st.one_of(
    st.integers(-2, 3),
    st.sampled_from([0.0, 2.5, -1.0, float("nan"), float("inf")]),
    st.booleans(),
    st.none(),
    st.sampled_from(["", "x.Y", [1, 0], [1, 2, 3], {}]),
)
TYPED = {  # mostly allowed values, their edges among them
    "policy_frequency": st.sampled_from([1, 5, 15]),
    "simulation_frequency": st.sampled_from([5, 15, 30]),
    "vehicles_count": st.integers(0, 12),
    "lanes_count": st.integers(1, 5),
    "initial_lane_id": st.none() | st.integers(0, 3),
    "vehicles_density": st.sampled_from([0.5, 1, 2]),
    "ego_spacing": st.sampled_from([1, 2.5]),
    "spawn_probability": st.sampled_from([0, 0.3, 1]),
    "initial_vehicle_count": st.integers(0, 12),
    "destination": st.sampled_from([None, "o1", "o2", "o3"]),
    "incoming_vehicle_destination": st.sampled_from([None, 0, 2]),
    "collision_reward": st.sampled_from([-1, 0, 2.5]),
    "normalize_reward": st.booleans(),
    "reward_speed_range": st.sampled_from([[20, 30], [0, 1]]),
    "other_vehicles_type": st.sampled_from(
        ["highway_env.vehicle.behavior.IDMVehicle", "highway_env.vehicle.behavior.LinearVehicle"]
    ),
    "controlled_vehicles": st.just(1),
    "centering_position": st.sampled_from([[0.5, 0.5], [0, 1]]),
}


@st.composite
def configs(draw) -> tuple[str, dict]:
    scenario = draw(st.sampled_from(envs.SCENARIOS))
    known = SCENARIO_SPECS[scenario].sim_class.default_config()
    keys = [k for k in TYPED if k in known] + ["moon"]
    overrides = {}
    for key in draw(st.lists(st.sampled_from(keys), max_size=3, unique=True)):
        valid = TYPED.get(key, JUNK)
        overrides[key] = draw(st.one_of(valid, valid, valid, JUNK))
    return scenario, overrides


@settings(max_examples=60)
@given(case=configs())
def test_every_config_builds_and_drives_or_names_the_value(case):
    scenario, overrides = case
    try:
        env = envs.make(scenario, config=overrides, duration=0.4)
    except ValueError as err:
        assert str(err) and "\n" not in str(err)
        return
    try:  # what passed the checks drives: a reset and two steps
        env.reset(seed=0)
        for _ in range(2):
            _, _, terminated, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
            if terminated or truncated:
                break
    finally:
        env.close()
