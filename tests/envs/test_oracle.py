from __future__ import annotations

import numpy as np
import pytest

import envs
from envs.oracle import OraclePredictor
from mp_planner.observation import scene_from_observation


def test_oracle_replays_the_true_future_when_the_ego_follows_its_plan():
    env = envs.make("intersection")
    obs, _ = env.reset(seed=4)
    for _ in range(3):
        obs, *_ = env.step(np.zeros(2))
    oracle = OraclePredictor(env, horizon=5)
    oracle.observe_plan(np.zeros((6, 2)))  # the ego will keep zero acceleration and steering
    scene = scene_from_observation(obs, env.road_map)
    prediction = oracle.predict(scene).validate()
    future = []
    for _ in range(5):
        _, _, _, _, info = env.step(np.zeros(2))
        future.append(
            dict(zip(info["scene"].track_ids.tolist(), info["scene"].current_xy, strict=True))
        )
    checked = 0
    for a, tid in enumerate(prediction.track_ids.tolist()):
        for t in range(5):
            if tid in future[t]:
                np.testing.assert_allclose(prediction.means[a, 0, t], future[t][tid], atol=1e-9)
                checked += 1
    assert checked >= 5 * (len(prediction.track_ids) - 2)  # nearly all still present


def test_the_answer_to_a_plan_is_the_prediction_once_that_plan_is_observed():
    env = envs.make("intersection")
    obs, _ = env.reset(seed=5)
    scene = scene_from_observation(obs, env.road_map)
    oracle = OraclePredictor(env, horizon=6)
    d = env.dynamics
    controls = np.column_stack([np.linspace(-1, 1, 6) * d.max_acceleration, np.zeros(6)])
    under, _ = oracle.answer(scene, controls)
    # observe_plan takes a plan made one step earlier: its first control is the past one
    oracle.observe_plan(np.vstack([np.zeros((1, 2)), controls]))
    np.testing.assert_array_equal(under.means, oracle.predict(scene).means)


@pytest.mark.parametrize(("seed", "expected"), [(0, 12), (1, None)])
def test_the_answers_crash_step_is_the_step_the_real_run_collides_at(seed, expected):
    # throttle, straight ahead: seed 0 hits a car at its 13th step, seed 1 meets nobody in 20
    env = envs.make("intersection")
    obs, _ = env.reset(seed=seed)
    scene = scene_from_observation(obs, env.road_map)
    action = np.array([0.6, 0.0])
    controls = (action * [env.dynamics.max_acceleration, env.dynamics.max_steering])[None]
    assert OraclePredictor(env, horizon=5).answer(scene, controls, 20)[1] == expected
    collided = None
    for k in range(20):
        *_, info = env.step(action)
        if info["outcome"] == "collision":
            collided = k
            break
        assert info["outcome"] == "running"
    assert collided == expected
