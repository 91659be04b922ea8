"""``linear``: the paper's Linear baseline — a least-squares line through the past positions.

Per agent and coordinate, x(τ) = a + b τ is fitted to the valid history steps (τ = −H dt … 0)
and extrapolated to τ = dt … T dt. An agent seen at one step only keeps its current velocity.
Deterministic: K = 1 and Σ = 0 (no likelihood).
"""

from __future__ import annotations

import numpy as np

from mp_planner.prediction import Prediction
from mp_planner.predictors.base import Predictor, register_predictor
from mp_planner.types import Scene


def linear_fit_extrapolate(
    xy: np.ndarray, valid: np.ndarray, dt: float, horizon: int, velocity: np.ndarray
) -> np.ndarray:
    """[A, H+1, 2] positions (oldest first), [A, H+1] validity -> [A, T, 2] extrapolation.

    ``velocity`` [A, 2] is used for agents with a single valid step.
    """
    h1 = xy.shape[1]
    tau = dt * (np.arange(h1) - (h1 - 1))  # [H+1], 0 at the current step
    w = valid.astype(float)
    n = w.sum(axis=1)  # [A]
    t_mean = (w * tau).sum(axis=1) / np.maximum(n, 1)
    p_mean = (w[..., None] * xy).sum(axis=1) / np.maximum(n, 1)[:, None]
    dtau = (tau[None] - t_mean[:, None]) * w  # [A, H+1]
    var = (dtau**2).sum(axis=1)
    cov = (dtau[..., None] * (xy - p_mean[:, None])).sum(axis=1)  # [A, 2]
    slope = np.where(var[:, None] > 1e-12, cov / np.maximum(var, 1e-12)[:, None], velocity)
    now = np.where(var[:, None] > 1e-12, p_mean + slope * (0.0 - t_mean)[:, None], xy[:, -1])
    future_tau = dt * np.arange(1, horizon + 1)
    return now[:, None] + future_tau[None, :, None] * slope[:, None]


@register_predictor("linear")
class LinearPredictor(Predictor):
    """The paper's Linear baseline (no training)."""

    def predict(self, scene: Scene) -> Prediction:
        idx = self.agent_indices(scene)
        means = linear_fit_extrapolate(
            scene.xy[idx], scene.valid[idx], scene.dt, self.horizon, scene.current_velocity[idx]
        )
        return Prediction.deterministic(scene.track_ids[idx], means, scene.dt)
