"""The learned planner's observation vector: closed forms and invariances."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.rl.features import (
    AGENT_COLUMNS,
    DISTANCE_SCALE,
    FEATURES,
    NEAREST,
    ROUTE_POINTS,
    SPEED_SCALE,
    YIELD_CLIP,
    observation_vector,
)
from mp_planner.types import NO_YIELD_LINE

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
    return {
        "ego": agents[0, -1].copy(),
        "agents": agents,
        "agents_valid": valid,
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
