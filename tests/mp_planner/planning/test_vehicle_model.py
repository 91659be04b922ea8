from __future__ import annotations

import numpy as np
import pytest
from highway_env.road.road import Road, RoadNetwork
from highway_env.vehicle.kinematics import Vehicle

from mp_planner.planning.vehicle_model import BicycleModel

MODEL = BicycleModel()


def test_matches_highway_env_vehicle_step_over_one_second():
    rng = np.random.default_rng(0)
    road = Road(RoadNetwork.straight_road_network(2))
    for _ in range(5):
        x0 = np.array([10.0, 2.0, rng.uniform(-0.5, 0.5), rng.uniform(0.0, 20.0)])
        controls = np.column_stack([rng.uniform(-5, 5, 5), rng.uniform(-np.pi / 4, np.pi / 4, 5)])
        vehicle = Vehicle(road, x0[:2].copy(), heading=x0[2], speed=x0[3])
        for a, delta in controls:  # 5 policy steps of 3 simulation steps: 1 s
            vehicle.act({"acceleration": a, "steering": delta})
            for _ in range(3):
                vehicle.step(1 / 15)
        expected = np.array([*vehicle.position, vehicle.heading, vehicle.speed])
        np.testing.assert_allclose(MODEL.rollout(x0, controls)[-1], expected, atol=1e-9)


def test_straight_constant_speed_closed_form():
    # 20 m/s for 2 s is 40 m
    states = MODEL.rollout(np.array([0.0, 0.0, 0.0, 20.0]), np.zeros((10, 2)))
    np.testing.assert_allclose(states[-1], [40.0, 0.0, 0.0, 20.0])


def test_linearization_is_exact_at_the_point_and_first_order_nearby():
    rng = np.random.default_rng(1)
    x = np.column_stack(
        [rng.normal(size=(8, 2)) * 10, rng.uniform(-3, 3, 8), rng.uniform(0, 15, 8)]
    )
    u = np.column_stack([rng.uniform(-5, 5, 8), rng.uniform(-0.7, 0.7, 8)])
    a_mat, b_mat, c = MODEL.linearize(x, u)
    lin = lambda xx, uu: np.einsum("nij,nj->ni", a_mat, xx) + np.einsum("nij,nj->ni", b_mat, uu) + c  # noqa: E731
    np.testing.assert_allclose(lin(x, u), MODEL.step(x, u), atol=1e-10)
    errors = []
    for eps in (1e-2, 1e-3):
        dx, du = eps * rng.normal(size=x.shape), eps * rng.normal(size=u.shape)
        errors.append(np.abs(lin(x + dx, u + du) - MODEL.step(x + dx, u + du)).max())
    assert errors[1] < errors[0] / 30  # second-order remainder: shrinks ~100x for 10x smaller


@pytest.mark.parametrize("delta", [-0.5, 0.0, 0.3])
def test_jacobian_matches_finite_differences(delta):
    x = np.array([[1.0, 2.0, 0.4, 8.0]])
    u = np.array([[1.5, delta]])
    a_mat, b_mat, _ = MODEL.linearize(x, u)
    eps = 1e-6
    for i in range(4):
        e = np.zeros(4)
        e[i] = eps
        fd = (MODEL.step(x + e, u) - MODEL.step(x - e, u)) / (2 * eps)
        np.testing.assert_allclose(a_mat[0, :, i], fd[0], atol=1e-6)
    for j in range(2):
        e = np.zeros(2)
        e[j] = eps
        fd = (MODEL.step(x, u + e) - MODEL.step(x, u - e)) / (2 * eps)
        np.testing.assert_allclose(b_mat[0, :, j], fd[0], atol=1e-6)
