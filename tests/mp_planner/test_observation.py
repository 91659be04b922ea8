from __future__ import annotations

import numpy as np
import pytest

import envs
from mp_planner.observation import scene_from_observation


def test_scene_from_observation_matches_the_env_scene():
    env = envs.make("intersection")
    obs, info = env.reset(seed=2)
    for _ in range(6):
        obs, *_, info = env.step(np.array([0.2, 0.0]))
    full = info["scene"]
    rebuilt = scene_from_observation(obs, env.road_map, step=full.step).validate()
    assert rebuilt.ego_track_id == full.ego_track_id
    index = {tid: a for a, tid in enumerate(full.track_ids)}
    for a, tid in enumerate(rebuilt.track_ids):
        b = index[tid]
        np.testing.assert_allclose(
            rebuilt.xy[a][rebuilt.valid[a]], full.xy[b][full.valid[b]], atol=1e-3
        )  # float32 observation
        np.testing.assert_array_equal(rebuilt.valid[a], full.valid[b])
    s, d, _ = rebuilt.route.project(rebuilt.current_xy[0])
    assert abs(float(s)) < 1e-3 and abs(float(d)) < 1e-3  # the route starts at the ego
    expected_yield = full.route.yield_arc_length - float(full.route.project(full.current_xy[0])[0])
    assert rebuilt.route.yield_arc_length == np.float32(expected_yield)


def test_route_past_its_end_becomes_a_stub_from_the_ego():
    from mp_planner.observation import route_from_observation

    obs = {
        "route": np.tile([[50.0, 0.0, 10.0]], (20, 1)),  # every point is the route's end
        "ego": np.array([60.0, 1.0, 0.0, 5.0, 5.0, 2.0]),
        "yield_distance": np.array([1.0e4]),
    }
    route = route_from_observation(obs)
    np.testing.assert_allclose(route.points, [[60.0, 1.0], [70.0, 1.0]])
    assert route.yield_arc_length is None


def test_a_non_finite_observation_raises_naming_the_step_and_agent():
    env = envs.make("merge")
    obs, _ = env.reset(seed=1)
    other = int(np.flatnonzero(obs["track_ids"] >= 0)[1])
    obs["agents"][other, -1, 3] = np.nan  # the speed of the second observed vehicle, now
    tid = int(obs["track_ids"][other])
    with pytest.raises(ValueError, match=rf"merge step 7: agent {tid} has a non-finite speed nan"):
        scene_from_observation(obs, env.road_map, step=7)
    obs["agents"][other, -1, 3] = 10.0
    obs["agents"][other, 0, 0] = np.inf  # an old position of a valid track
    if obs["agents_valid"][other, 0]:
        with pytest.raises(ValueError, match=rf"agent {tid} has a non-finite xy .*history index 0"):
            scene_from_observation(obs, env.road_map, step=7)
