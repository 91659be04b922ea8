import numpy as np

from mp_planner.predictors.linear import linear_fit_extrapolate


def test_constant_velocity_history_extrapolates_exactly():
    dt, h1, t = 0.2, 6, 4
    v = np.array([3.0, -1.0])
    tau = dt * (np.arange(h1) - (h1 - 1))
    xy = np.array([10.0, 5.0]) + tau[:, None] * v  # [H+1, 2]
    out = linear_fit_extrapolate(xy[None], np.ones((1, h1), bool), dt, t, np.zeros((1, 2)))
    want = np.array([10.0, 5.0]) + dt * np.arange(1, t + 1)[:, None] * v
    assert np.allclose(out[0], want)


def test_least_squares_through_noisy_points_and_invalid_steps():
    dt = 0.2
    xy = np.array([[[0.0, 0.0], [99.0, 99.0], [1.0, 0.2], [2.0, -0.2]]])  # step 1 invalid
    valid = np.array([[True, False, True, True]])
    out = linear_fit_extrapolate(xy, valid, dt, 1, np.zeros((1, 2)))
    tau = np.array([-0.6, -0.2, 0.0])
    for d in range(2):
        slope, icpt = np.polyfit(tau, xy[0, valid[0], d], 1)
        assert np.isclose(out[0, 0, d], icpt + slope * dt)


def test_a_single_valid_step_keeps_the_current_velocity():
    xy = np.zeros((1, 3, 2))
    xy[0, -1] = [4.0, 4.0]
    out = linear_fit_extrapolate(
        xy, np.array([[False, False, True]]), 0.5, 2, np.array([[2.0, 0.0]])
    )
    assert np.allclose(out[0], [[5.0, 4.0], [6.0, 4.0]])
