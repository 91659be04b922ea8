"""``cv``: constant velocity, one mode, with an uncertainty that grows with the horizon.

Each agent keeps its current speed and heading: μ_t = p + v t (cos ψ, sin ψ), t = k dt.

Covariance rule: independent errors along and across the agent's heading whose standard
deviations grow linearly with the look-ahead time,

    σ_long(t) = σ0 + r_long t,   σ_lat(t) = σ0 + r_lat t,   Σ_t = R(ψ) diag(σ_long², σ_lat²) R(ψ)ᵀ.

The rates are calibrated per scenario on simulator data by ``python -m mp_planner.calibrate
--episodes 10`` (seeds 30000-30009, idm ego, T = 30; output in ``docs/cv_calibration.json``):
the RMS of constant-velocity errors along and across the heading at each step, fitted by least
squares. A scene of another road uses the fit to the mean over the four scenarios.
``sigma_scale=0`` gives Σ = 0.
"""

from __future__ import annotations

import numpy as np

from mp_planner.prediction import Prediction
from mp_planner.predictors.base import Predictor, register_predictor
from mp_planner.types import Scene

SIGMA_RULES: dict[str, tuple[float, float, float]] = {
    # scenario: (σ0 [m], r_long [m/s], r_lat [m/s]) from docs/cv_calibration.json
    "highway": (0.0, 0.482, 0.420),
    "intersection": (0.0, 1.641, 1.702),
    "roundabout": (0.0, 9.172, 7.493),
    "merge": (0.0, 3.045, 1.085),
}
DEFAULT_SIGMA_RULE = (0.0, 3.585, 2.675)  # mean over the four scenarios


@register_predictor("cv")
class ConstantVelocityPredictor(Predictor):
    """Constant velocity, K = 1.

    Args:
        horizon: T steps.
        include_ego: predict the ego too.
        sigma_rule: (σ0 [m], r_long [m/s], r_lat [m/s]) for every scene; None picks the
            scene's scenario from :data:`SIGMA_RULES` (else :data:`DEFAULT_SIGMA_RULE`).
        sigma_scale: multiplies both σ (0 for a deterministic prediction).
    """

    def __init__(
        self,
        horizon: int = 30,
        include_ego: bool = False,
        sigma_rule: tuple[float, float, float] | None = None,
        sigma_scale: float = 1.0,
    ) -> None:
        super().__init__(horizon, include_ego)
        if sigma_rule is not None and (len(sigma_rule) != 3 or min(sigma_rule) < 0):
            raise ValueError(
                f"sigma_rule must be 3 values >= 0 (σ0, r_long, r_lat), got {sigma_rule}"
            )
        if not sigma_scale >= 0:
            raise ValueError(f"sigma_scale must be >= 0, got {sigma_scale}")
        self.sigma_rule = sigma_rule
        self.sigma_scale = sigma_scale

    def rule_for(self, scenario: str) -> tuple[float, float, float]:
        """(σ0, r_long, r_lat) used for scenes of ``scenario``."""
        if self.sigma_rule is not None:
            return self.sigma_rule
        return SIGMA_RULES.get(scenario, DEFAULT_SIGMA_RULE)

    def covariances(self, heading: np.ndarray, dt: float, scenario: str = "") -> np.ndarray:
        """Σ [A, T, 2, 2] for agents with ``heading`` [A] radians."""
        sigma0, r_long, r_lat = self.rule_for(scenario)
        t = dt * np.arange(1, self.horizon + 1)
        s_long = self.sigma_scale * (sigma0 + r_long * t)  # [T]
        s_lat = self.sigma_scale * (sigma0 + r_lat * t)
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
        cov = self.covariances(scene.heading[idx, -1], scene.dt, scene.scenario)
        return Prediction(
            track_ids=scene.track_ids[idx],
            probs=np.ones((len(idx), 1)),
            means=means[:, None],
            covariances=cov[:, None],
            dt=scene.dt,
        )
