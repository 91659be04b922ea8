"""``cv``: constant velocity, one mode, with an uncertainty that grows with the horizon.

Each agent keeps its current speed and heading: μ_t = p + v t (cos ψ, sin ψ), t = k dt.

Covariance rule: independent errors along and across the agent's heading whose standard
deviations grow linearly with the look-ahead time,

    σ_long(t) = σ0 + r_long t,   σ_lat(t) = σ0 + r_lat t,   Σ_t = R(ψ) diag(σ_long², σ_lat²) R(ψ)ᵀ.

The default rates are calibrated on simulator data (``python -m mp_planner.calibrate``: the
RMS of constant-velocity errors along and across the heading over 6 s, on all four
scenarios with the idm ego, fitted by least squares through σ0); ``sigma_scale=0`` gives Σ = 0.
"""

from __future__ import annotations

import numpy as np

from mp_planner.prediction import Prediction
from mp_planner.predictors.base import Predictor, register_predictor
from mp_planner.types import Scene

# Calibrated by `python -m mp_planner.calibrate` (see the module docstring).
SIGMA0 = 0.1  # [m]
SIGMA_LONG_RATE = 0.6  # [m/s]
SIGMA_LAT_RATE = 0.25  # [m/s]


@register_predictor("cv")
class ConstantVelocityPredictor(Predictor):
    """Constant velocity, K = 1.

    Args:
        horizon: T steps.
        include_ego: predict the ego too.
        sigma0: σ at t = 0, metres.
        sigma_long_rate: growth of σ along the heading, m/s.
        sigma_lat_rate: growth of σ across the heading, m/s.
        sigma_scale: multiplies both σ (0 for a deterministic prediction).
    """

    def __init__(
        self,
        horizon: int = 30,
        include_ego: bool = False,
        sigma0: float = SIGMA0,
        sigma_long_rate: float = SIGMA_LONG_RATE,
        sigma_lat_rate: float = SIGMA_LAT_RATE,
        sigma_scale: float = 1.0,
    ) -> None:
        super().__init__(horizon, include_ego)
        for name, value in (
            ("sigma0", sigma0),
            ("sigma_long_rate", sigma_long_rate),
            ("sigma_lat_rate", sigma_lat_rate),
            ("sigma_scale", sigma_scale),
        ):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value}")
        self.sigma0 = sigma0
        self.sigma_long_rate = sigma_long_rate
        self.sigma_lat_rate = sigma_lat_rate
        self.sigma_scale = sigma_scale

    def covariances(self, heading: np.ndarray, dt: float) -> np.ndarray:
        """Σ [A, T, 2, 2] for agents with ``heading`` [A] radians."""
        t = dt * np.arange(1, self.horizon + 1)
        s_long = self.sigma_scale * (self.sigma0 + self.sigma_long_rate * t)  # [T]
        s_lat = self.sigma_scale * (self.sigma0 + self.sigma_lat_rate * t)
        c, s = np.cos(heading)[:, None], np.sin(heading)[:, None]  # [A, 1]
        cov = np.empty((len(heading), self.horizon, 2, 2))
        cov[..., 0, 0] = c**2 * s_long**2 + s**2 * s_lat**2
        cov[..., 1, 1] = s**2 * s_long**2 + c**2 * s_lat**2
        cov[..., 0, 1] = cov[..., 1, 0] = c * s * (s_long**2 - s_lat**2)
        return cov

    def predict(self, scene: Scene) -> Prediction:
        idx = self.agent_indices(scene)
        xy = scene.current_xy[idx]  # [A, 2]
        vel = scene.current_velocity[idx]  # [A, 2]
        t = scene.dt * np.arange(1, self.horizon + 1)  # [T]
        means = xy[:, None, :] + t[None, :, None] * vel[:, None, :]  # [A, T, 2]
        cov = self.covariances(scene.heading[idx, -1], scene.dt)
        return Prediction(
            track_ids=scene.track_ids[idx],
            probs=np.ones((len(idx), 1)),
            means=means[:, None],
            covariances=cov[:, None],
            dt=scene.dt,
        )
