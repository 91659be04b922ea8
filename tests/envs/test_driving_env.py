from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from highway_env.vehicle.behavior import IDMVehicle
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import envs
from envs.scenarios import IDM_DEFAULTS
from mp_planner.types import POSITION, Dynamics, Feature

ZERO = np.zeros(2, dtype=np.float32)


# positions and the route are in metres of an unbounded plane: the agents and route boxes are
# infinite by design, which gymnasium's checker reports as advice
@pytest.mark.filterwarnings("ignore:.*A Box observation space (minimum|maximum) value is")
@pytest.mark.parametrize("scenario", envs.SCENARIOS)
def test_gymnasium_check_env(scenario):
    env = gym.make(envs.ENV_IDS[scenario])
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


# stable-baselines3's checker takes the [N, H+1, 6] agents array for an image and the 2-D
# arrays for unflattened vectors: advice for its CNN / MLP policies, not API errors (an SB3
# user wraps the env in gymnasium's FlattenObservation, which it accepts without a word)
SB3_POLICY_ADVICE = (
    "observation agents is an image but its `dtype`",
    "observation space agents is an image but the upper and lower bounds",
    "Treating image space as channels-last",
    "minimal resolution for an image",
    "observation agents_valid has an unconventional shape",
    "observation route has an unconventional shape",
)


@pytest.mark.parametrize("scenario", envs.SCENARIOS)
def test_stable_baselines3_check_env(scenario):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(envs.make(scenario), warn=True)
    unexplained = [
        str(w.message) for w in caught if not any(a in str(w.message) for a in SB3_POLICY_ADVICE)
    ]
    assert unexplained == []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        sb3_check_env(gym.wrappers.FlattenObservation(envs.make(scenario)), warn=True)
    assert [str(w.message) for w in caught] == []


def test_registration_is_idempotent():
    envs.register_envs()
    envs.register_envs()
    assert set(envs.ENV_IDS.values()) <= set(gym.registry)


@pytest.mark.parametrize("scenario", ["intersection", "highway"])
def test_track_ids_persist_and_history_matches_past_positions(scenario):
    env = envs.make(scenario)
    _, info = env.reset(seed=3)
    past_positions: list[dict[int, np.ndarray]] = []
    ever_seen: set[int] = set()
    for _ in range(15):
        scene = info["scene"].validate()
        ids = scene.track_ids.tolist()
        assert len(set(ids)) == len(ids)
        now = dict(zip(ids, scene.current_xy, strict=True))
        # a vehicle's history equals the positions it had on earlier steps
        for a, tid in enumerate(ids):
            for lag in range(1, scene.history_length + 1):
                j = scene.history_length - lag
                if lag <= len(past_positions) and tid in past_positions[-lag]:
                    assert scene.valid[a, j]
                    np.testing.assert_allclose(scene.xy[a, j], past_positions[-lag][tid])
                else:
                    assert not scene.valid[a, j]
        # an id that disappeared never comes back
        previous = set(past_positions[-1]) if past_positions else set()
        assert not ((set(ids) - previous) & ever_seen)
        ever_seen |= set(ids)
        past_positions.append(now)
        _, _, term, trunc, info = env.step(ZERO)
        if term or trunc:
            break
    assert scene.ego_track_id == info["scene"].ego_track_id


def _trajectory(scenario: str, seed: int, steps: int = 20) -> np.ndarray:
    env = envs.make(scenario)
    obs, _ = env.reset(seed=seed)
    frames = [obs["agents"]]
    for _ in range(steps):
        obs, _, term, trunc, _ = env.step(np.array([0.1, 0.0]))
        frames.append(obs["agents"])
        if term or trunc:
            break
    return np.stack(frames)


@pytest.mark.parametrize("scenario", envs.SCENARIOS)
def test_same_seed_same_observations_different_seed_differs(scenario):
    a, b, c = _trajectory(scenario, 7), _trajectory(scenario, 7), _trajectory(scenario, 8)
    np.testing.assert_array_equal(a, b)
    assert a.shape != c.shape or not np.array_equal(a, c)


_FRESH_PROCESS = """
import numpy as np, envs
env = envs.make("highway")
obs, _ = env.reset(seed=5)
out = [obs["agents"]]
for _ in range(20):
    obs, *_ = env.step(np.array([0.1, 0.0]))
    out.append(obs["agents"])
np.save(__import__("sys").argv[1], np.stack(out))
"""


def test_scenarios_do_not_leak_into_each_other(tmp_path):
    """Highway stepped in turn with intersection equals highway in a fresh process."""
    ref_path = tmp_path / "ref.npy"
    subprocess.run([sys.executable, "-c", _FRESH_PROCESS, str(ref_path)], check=True)
    reference = np.load(ref_path)

    inter, rnd = envs.make("intersection"), envs.make("highway")
    inter.reset(seed=1)
    obs, _ = rnd.reset(seed=5)
    out = [obs["agents"]]
    for _ in range(20):
        inter.step(ZERO)
        obs, *_ = rnd.step(np.array([0.1, 0.0]))
        out.append(obs["agents"])
    np.testing.assert_array_equal(np.stack(out), reference)
    for name, value in IDM_DEFAULTS.items():  # the process state is as it was
        assert getattr(IDMVehicle, name) == value


def test_unknown_scenario_and_config_key_are_named():
    with pytest.raises(ValueError, match=r"'nowhere'.*highway"):
        envs.make("nowhere")
    with pytest.raises(ValueError, match="vehicle_count"):
        envs.make("highway", config={"vehicle_count": 10})


def test_config_override_reaches_highway_env():
    env = envs.make("highway", config={"vehicles_count": 5})
    _, info = env.reset(seed=0)
    assert info["scene"].num_agents == 6  # the ego and 5 others


def test_the_env_states_its_timing_and_action_scale_and_every_scene_carries_them():
    env = envs.make("highway", config={"policy_frequency": 10, "simulation_frequency": 30})
    preset_action = {"max_acceleration": 5.0, "max_steering": np.pi / 4}
    assert env.dynamics == Dynamics(dt=0.1, substeps=3, **preset_action)
    assert env.max_steps == 400  # 40 s at 10 Hz
    obs, info = env.reset(seed=0)
    scene = info["scene"]
    assert scene.dynamics == env.dynamics and scene.dt == 0.1
    assert env.road_map.dynamics == env.dynamics
    # the observation's columns are the Feature names
    np.testing.assert_allclose(obs["ego"][Feature.SPEED], scene.speed[0, -1], rtol=1e-6)
    np.testing.assert_allclose(obs["ego"][POSITION], scene.current_xy[0], rtol=1e-6)
    multiple = "simulation_frequency=20 for scenario 'merge': must be a multiple of policy_freq"
    with pytest.raises(ValueError, match=multiple):
        envs.make("merge", config={"policy_frequency": 3, "simulation_frequency": 20})


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="ego_driver"):
        envs.make("merge", ego_driver="autopilot")
    with pytest.raises(ValueError, match="duration"):
        envs.make("merge", duration=-1)
    env = envs.make("merge")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(ZERO)
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="2 values"):
        env.step(np.zeros(3))


def test_duration_truncates_at_exact_step_count():
    env = envs.make("highway", duration=2.0)
    env.reset(seed=0)
    steps = 0
    while True:
        _, _, term, trunc, info = env.step(ZERO)
        steps += 1
        if term or trunc:
            break
    assert steps == 10 and trunc and not term
    assert info["outcome"] == "success"  # 25 m/s on an empty lane for 2 s: mean >= 15 m/s


def test_stopped_highway_ego_is_no_success():
    env = envs.make("highway", duration=4.0, config={"vehicles_count": 1})
    env.reset(seed=0)
    while True:  # full braking from 25 m/s: 24, 23, ..., 5 m/s, a mean of 14.5 m/s
        _, _, term, trunc, info = env.step(np.array([-1.0, 0.0]))
        if term or trunc:
            break
    assert info["outcome"] == "timeout" and not info["success"]


def test_straight_ahead_at_intersection_is_not_arrival():
    """Going straight reaches highway-env's has_arrived, but not the route's exit (o1)."""
    env = envs.make("intersection", config={"initial_vehicle_count": 0, "spawn_probability": 0})
    env.reset(seed=0)
    arrived_by_highway_env = False
    while True:
        _, _, term, trunc, info = env.step(np.array([0.0, 0.0]))
        arrived_by_highway_env |= bool(env.sim.has_arrived(env.sim.vehicle))
        if term or trunc:
            break
    assert arrived_by_highway_env
    assert info["outcome"] == "off_road"  # it drives on past the end of the wrong exit


def test_route_and_road_map_are_consistent():
    env = envs.make("intersection")
    _, info = env.reset(seed=0)
    scene = info["scene"]
    assert scene.route.lane_keys[0] == ("o0", "ir0", 0)
    assert scene.route.lane_keys[-1][1] == "o1"
    _, d, _ = scene.route.project(scene.current_xy[0])
    assert abs(float(d)) < 1e-6  # the ego starts on its route's centerline
    assert envs.make("intersection").reset(seed=1)[1]["scene"].road_map is scene.road_map


def test_road_map_lanes_carry_the_simulators_right_of_way():
    env = envs.make("intersection")
    env.reset(seed=0)
    network = env.sim.road.network
    for lane in env.road_map.lanes:
        assert lane.priority == network.get_lane(lane.key).priority
    priority = {lane.key: lane.priority for lane in env.road_map.lanes}
    # highway-env's intersection: the horizontal road (o1, o3) has the right of way
    assert priority[("o1", "ir1", 0)] == 3 and priority[("o0", "ir0", 0)] == 1
    # the vertical approaches yield to it; its own left turns (2) leave no line on it
    assert env.road_map.yield_lanes == (("o0", "ir0", 0), ("o2", "ir2", 0))
    assert env.road_map.priority_approaches == (("o1", "ir1", 0), ("o3", "ir3", 0))


def test_highway_env_idm_ego_driver_drives_itself():
    env = envs.make("merge", ego_driver="highway-env-idm")
    env.reset(seed=0)
    x0 = env.sim.vehicle.position[0]
    for _ in range(10):
        env.step(ZERO)
    assert type(env.sim.vehicle) is IDMVehicle
    assert env.sim.vehicle.position[0] > x0 + 30.0


def test_route_progress_counts_along_the_start_route():
    env = envs.make("merge")
    _, info = env.reset(seed=0)
    start = info["route_progress"]
    for _ in range(50):  # 30 m/s on lane a->b, past node b at x = 230 m
        _, _, term, trunc, info = env.step(np.zeros(2))
        if term or trunc:
            break
    x = info["scene"].current_xy[0, 0]
    assert info["route_progress"] - start == pytest.approx(x - 30.0, abs=0.5)


def test_a_non_finite_simulator_state_raises_naming_the_step_and_agent():
    env = envs.make("highway")
    env.reset(seed=0)
    env.step(np.zeros(2))
    tid = env.tracks.track_id(env.sim.road.vehicles[1])
    real = env.tracks.histories

    def corrupted(ids):  # what a broken simulator state would leave in the tracks
        states, valid = real(ids)
        states[ids.index(tid), -1, 3] = np.nan
        return states, valid

    env.tracks.histories = corrupted
    with pytest.raises(ValueError, match=rf"highway step 2: agent {tid} has a non-finite speed"):
        env.step(np.zeros(2))


@pytest.mark.parametrize("scenario", envs.SCENARIOS)
def test_a_deep_copied_or_pickled_env_steps_exactly_like_the_original(scenario):
    import copy
    import pickle

    env = envs.make(scenario)
    env.reset(seed=3)
    for _ in range(3):
        before, *_ = env.step(ZERO)
    twins = [copy.deepcopy(env), pickle.loads(pickle.dumps(env))]
    rng = np.random.default_rng(0)
    for _ in range(12):
        action = rng.uniform(-0.3, 0.3, 2).astype(np.float32)
        obs, _, term, trunc, _ = env.step(action)
        for twin in twins:
            twin_obs, _, twin_term, twin_trunc, _ = twin.step(action)
            assert (twin_term, twin_trunc) == (term, trunc)
            for key, value in obs.items():
                np.testing.assert_array_equal(twin_obs[key], value, err_msg=key)
        if term or trunc:
            break
    assert obs["track_ids"][0] == before["track_ids"][0]  # the ego (slot 0) keeps its track


def test_render_draws_the_real_frame_under_the_dummy_video_driver():
    import os

    code = (
        "import hashlib, envs\n"
        "env = envs.make('merge', render_mode='rgb_array'); env.reset(seed=0)\n"
        "frame = env.render(); print(frame.shape, int(frame.max()), "
        "hashlib.sha256(frame.tobytes()).hexdigest())\n"
    )
    frames = []
    for driver in ("dummy", None):
        env = {k: v for k, v in os.environ.items() if k != "SDL_VIDEODRIVER"}
        env.update({"SDL_VIDEODRIVER": driver} if driver else {})
        run = subprocess.run(
            [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=300
        )
        assert run.returncode == 0, run.stderr
        frames.append(run.stdout.strip())
    assert frames[0] == frames[1] and " 255 " in frames[0]  # not black: the same frame
