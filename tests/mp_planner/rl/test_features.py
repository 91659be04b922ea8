"""The learned planner's observation vector: closed forms and invariances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.observation import scene_from_observation
from mp_planner.prediction import Prediction
from mp_planner.rl.features import (
    AGENT_COLUMNS,
    CROSSING_S_BINS,
    CROSSING_S_EDGES,
    CROSSING_T_BINS,
    DISTANCE_SCALE,
    FEATURES,
    NEAREST,
    ROUTE_POINTS,
    SPEED_SCALE,
    YIELD_CLIP,
    ObservationEncoder,
    feature_count,
    observation_vector,
)
from mp_planner.rl.features import crossing_grid as features_grid
from mp_planner.types import NO_YIELD_LINE, Dynamics, RoadMap

HEAD = 2 + 2 * ROUTE_POINTS + 2  # entries before the agents


def observation(ego, others=(), yield_distance=NO_YIELD_LINE, route_heading=None):
    """A DrivingEnv-shaped observation: ego (x, y, heading, speed), others the same; a
    straight route from the ego along ``route_heading`` (default: its heading), 5 m apart."""
    x, y, h, _ = ego
    rh = h if route_heading is None else route_heading
    s = 5.0 * np.arange(20)
    route = np.stack([x + s * np.cos(rh), y + s * np.sin(rh), np.full(20, 10.0)], 1)
    agents = np.zeros((32, 6, 6), np.float32)
    valid = np.zeros((32, 6), np.int8)
    for i, a in enumerate([ego, *others]):
        agents[i, :] = [*a, 5.0, 2.0]
        valid[i] = 1
    track_ids = np.full(32, -1, np.int64)
    track_ids[: 1 + len(others)] = np.arange(1 + len(others))
    return {
        "ego": agents[0, -1].copy(),
        "agents": agents,
        "agents_valid": valid,
        "track_ids": track_ids,
        "route": route.astype(np.float32),
        "yield_distance": np.array([yield_distance], np.float32),
    }


def agent_rows(vector):
    return vector[HEAD:].reshape(NEAREST, AGENT_COLUMNS)


def test_one_car_ahead_in_the_ego_frame():
    vec = observation_vector(observation((0, 0, 0, 10), [(20, 3, np.pi / 2, 5)]))
    assert vec.shape == (FEATURES,) and vec.dtype == np.float32
    assert vec[0] == pytest.approx(10 / SPEED_SCALE) and vec[1] == pytest.approx(10 / SPEED_SCALE)
    route = vec[2 : 2 + 2 * ROUTE_POINTS].reshape(ROUTE_POINTS, 2)
    np.testing.assert_allclose(
        route[:, 0], 10.0 * np.arange(ROUTE_POINTS) / DISTANCE_SCALE, atol=1e-6
    )
    np.testing.assert_allclose(route[:, 1], 0.0, atol=1e-6)
    assert vec[HEAD - 2 : HEAD].tolist() == [0.0, 0.0]  # no yield line
    row = agent_rows(vec)[0]
    np.testing.assert_allclose(
        row, [1, 20 / DISTANCE_SCALE, 3 / DISTANCE_SCALE, 0, 5 / SPEED_SCALE, 0, 1, 1], atol=1e-6
    )
    assert not agent_rows(vec)[1:].any()  # absent slots are zero


def test_nearest_first_and_only_the_nearest_kept():
    others = [(float(d), 0.0, 0.0, 0.0) for d in range(30, 0, -3)]  # 10 cars, farthest first
    rows = agent_rows(observation_vector(observation((0, 0, 0, 0), others)))
    kept = rows[:, 1] * DISTANCE_SCALE
    np.testing.assert_allclose(kept, [3, 6, 9, 12, 15, 18, 21, 24], atol=1e-5)


def test_yield_line_distance_and_clip():
    near = observation_vector(observation((0, 0, 0, 5), yield_distance=25.0))
    far = observation_vector(observation((0, 0, 0, 5), yield_distance=500.0))
    past = observation_vector(observation((0, 0, 0, 5), yield_distance=-80.0))
    assert near[HEAD - 2 : HEAD].tolist() == pytest.approx([25 / DISTANCE_SCALE, 1.0])
    assert far[HEAD - 2] == pytest.approx(YIELD_CLIP) and past[HEAD - 2] == pytest.approx(-1.0)


@given(
    st.floats(-200, 200),
    st.floats(-200, 200),
    st.floats(-np.pi, np.pi),
    st.floats(-np.pi, np.pi),
)
def test_the_vector_is_invariant_to_moving_the_whole_scene(dx, dy, turn, car_heading):
    def scene(dx, dy, turn):
        c, s = np.cos(turn), np.sin(turn)

        def move(x, y, h, v):
            return (c * x - s * y + dx, s * x + c * y + dy, h + turn, v)

        others = [move(12, -4, car_heading, 7), move(-30, 2, 0.3, 3)]
        return observation(move(0, 0, 0.1, 9), others, yield_distance=40.0)

    np.testing.assert_allclose(
        observation_vector(scene(dx, dy, turn)), observation_vector(scene(0, 0, 0)), atol=1e-4
    )


ROAD = RoadMap("test", (), dynamics=Dynamics(0.2, 3, 5.0, np.pi / 4))


def crossing_grid(obs, kind="crossing"):
    encoder = ObservationEncoder(kind)
    encoder.reset(obs, ROAD)
    return encoder.grid(obs)


def test_a_crossing_car_occupies_the_cells_of_its_pass_in_closed_form():
    # the ego stands at the origin, its route along +x; a 5 x 2 m car crosses it at x = 20 from
    # y = -30 at 10 m/s: the boxes overlap for ego-centre s in 20 +- (2.5 + 1) m = [16.5, 23.5]
    # (s bins [15, 20) and [20, 25): 4 and 5) while |y| <= 2.5 + 1, t in [2.65, 3.35] s (steps
    # 14-16 at 0.2 s, 1-based: time bins 4 and 5 of 0.6 s)
    grid = crossing_grid(observation((0, 0, 0, 0), [(20, -30, np.pi / 2, 10)]))
    assert grid.shape == (CROSSING_S_BINS, CROSSING_T_BINS) and grid.dtype == np.float32
    expected = np.zeros_like(grid)
    expected[4:6, 4:6] = 1.0
    np.testing.assert_array_equal(grid, expected)


def test_the_crossing_grid_is_empty_without_a_car_on_the_route():
    far_side = [(20, -30, 0.0, 10)]  # drives parallel to the route, 30 m to its right
    assert not crossing_grid(observation((0, 0, 0, 5), far_side)).any()
    assert not crossing_grid(observation((0, 0, 0, 5))).any()


def test_a_leader_occupies_the_arc_lengths_it_drives_through():
    # a car 30 m ahead at 8 m/s: the boxes overlap for ego-centre s in 30 + 8 t +- 5 (the two
    # half lengths), so time bin b (steps 3b + 1 .. 3b + 3) spans [25 + 8 t_first, 35 + 8 t_last]
    grid = crossing_grid(observation((0, 0, 0, 8), [(30, 0, 0.0, 8)]))
    bins = np.arange(CROSSING_T_BINS)
    low, high = 25 + 8 * 0.2 * (3 * bins + 1), 35 + 8 * 0.2 * (3 * bins + 3)
    edges = CROSSING_S_EDGES
    expected = (low[None] < edges[1:, None]) & (high[None] > edges[:-1, None])
    np.testing.assert_array_equal(grid, expected.astype(np.float32))
    assert grid[:, 0].tolist()[5:8] == [0, 1, 1] and not grid[:, -1].any()  # past 55 m at 6 s


def test_the_crossing_vector_is_the_nearest_vector_and_the_grid():
    obs = observation((0, 0, 0, 0), [(20, -30, np.pi / 2, 10)])
    encoder = ObservationEncoder("crossing")
    with pytest.raises(RuntimeError, match="before reset"):
        encoder(obs)
    encoder.reset(obs, ROAD)
    vec = encoder(obs)
    assert vec.shape == (feature_count("crossing"),) and vec.dtype == np.float32
    np.testing.assert_array_equal(vec[:FEATURES], observation_vector(obs))
    np.testing.assert_array_equal(vec[FEATURES:], crossing_grid(obs).ravel())
    plain = ObservationEncoder("nearest")
    plain.reset(obs, ROAD)
    np.testing.assert_array_equal(plain(obs), observation_vector(obs))
    with pytest.raises(ValueError, match="nearest, crossing"):
        feature_count("grid")


def test_several_modes_and_cars_combine_as_probabilities():
    """crossing_grid on a hand-made two-mode prediction: a cell one mode of probability 0.3
    occupies holds 0.3; where two cars' modes of 0.3 and 0.5 overlap, 1 - 0.7 * 0.5."""
    obs = observation((0, 0, 0, 0), [(20, -30, np.pi / 2, 10), (23, -30, np.pi / 2, 10)])
    scene = scene_from_observation(obs, ROAD)
    base = ObservationEncoder("crossing").predictor.predict(scene)
    away = base.means.copy()
    away[:, 0, :, 1] -= 100.0  # the other mode: 100 m off, never on the route
    prediction = Prediction(
        track_ids=base.track_ids,
        probs=np.array([[0.3, 0.7], [0.5, 0.5]]),
        means=np.concatenate([base.means, away], axis=1),
        covariances=np.concatenate([base.covariances] * 2, axis=1),
        dt=base.dt,
    )

    def only(a):
        return Prediction(
            track_ids=prediction.track_ids[a : a + 1],
            probs=prediction.probs[a : a + 1],
            means=prediction.means[a : a + 1],
            covariances=prediction.covariances[a : a + 1],
            dt=prediction.dt,
        )

    grid = features_grid(scene, prediction, 5.0)
    one = {a: features_grid(scene, only(a), 5.0) for a in (0, 1)}
    both = (one[0] > 0) & (one[1] > 0)
    assert set(np.unique(one[0])) == {0.0, np.float32(0.3)}
    assert set(np.unique(one[1])) == {0.0, np.float32(0.5)}
    np.testing.assert_allclose(grid, 1 - (1 - one[0]) * (1 - one[1]), atol=1e-6)
    assert both.any() and np.allclose(grid[both], 1 - 0.7 * 0.5)
