from __future__ import annotations

import numpy as np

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
