"""The paper's open-loop prediction metrics, per sample, in metres and nats.

Inputs for M samples, K modes, T steps: ``probs`` [M, K], ``means`` [M, K, T, 2],
``covariances`` [M, K, T, 2, 2] (all zero for point predictions), ``future`` [M, T, 2] ground
truth and ``mask`` [M, T] of its valid steps — in any common frame (world or agent: the
metrics are invariant to rotation and translation), except :func:`categories`, which reads an
agent-frame future.

Per sample (:func:`sample_metrics`):

- ``ade`` / ``fde`` — mean / final (last valid step) error of the most likely mode;
- ``min_ade_M`` / ``min_fde_M`` — the same minimized over the top-M modes by π (None-filled
  when K < M: a method with fewer modes cannot fill the cell);
- ``min_msd_M`` — minimum over the top M of the mean squared distance;
- ``miss_5`` — 1 if the top-5 minimum final error exceeds 2 m;
- ``ll`` — log p(future) under the whole mixture divided by 2 × (valid steps), as the paper's
  LL (NaN for point predictions);
- ``in_1sigma`` / ``in_2sigma`` — fraction of valid steps whose ground truth lies inside the
  most likely mode's 1σ / 2σ ellipse (nominal 39.3 % / 86.5 % for a calibrated Gaussian);
- ``step_error`` [T] — the most likely mode's error per step (NaN where masked);
- ``mahalanobis_sq`` [T] — the ground truth's squared Mahalanobis distance under the most
  likely mode per step (NaN where masked or without Σ), what the Σ calibration fits by default;
- ``in_2sigma_nearest`` / ``mahalanobis_sq_nearest`` [T] — the same under the mode nearest to
  the ground truth (least ADE over all K): the spread *given* the mode that happened, which is
  what a planner that constrains every mode with its own Σ relies on (the most likely mode's
  distances also count every wrong mode choice as spread).
"""

from __future__ import annotations

import numpy as np

from mp_planner.prediction import LOG_2PI, logsumexp

MIN_M = (5, 10, 15)
CATEGORIES = ("Stationary", "Slow", "Straight", "SLeft", "Left", "SRight", "Right")
NOMINAL_COVERAGE = {"in_1sigma": 1.0 - np.exp(-0.5), "in_2sigma": 1.0 - np.exp(-2.0)}


def categories(future: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The paper's ground-truth categories [M] (indices into :data:`CATEGORIES`) from the
    final valid waypoint of an agent-frame future [M, T, 2]: Stationary (< 4 m), Slow (4–8 m),
    then by its angle: Straight (within ±5°), slight turns (5–30°), turns (> 30°).

    Left is −y of the agent frame: highway-env's y axis points down, so a left turn as drawn
    on its screen (and as a driver sees it) decreases the heading.
    """
    last = _last_valid(mask)
    final = future[np.arange(len(future)), last]  # [M, 2]
    dist = np.hypot(final[:, 0], final[:, 1])
    left_deg = np.degrees(np.arctan2(-final[:, 1], final[:, 0]))
    cat = np.full(len(future), 2)
    cat[(left_deg > 5) & (left_deg <= 30)] = 3
    cat[left_deg > 30] = 4
    cat[(left_deg < -5) & (left_deg >= -30)] = 5
    cat[left_deg < -30] = 6
    cat[dist < 8.0] = 1
    cat[dist < 4.0] = 0
    return cat


def _last_valid(mask: np.ndarray) -> np.ndarray:
    t = mask.shape[1]
    return t - 1 - np.argmax(mask[:, ::-1], axis=1)


def mixture_log_prob(probs, means, covariances, future, mask) -> np.ndarray:
    """log p(future) [M] of the whole mixture over the valid steps, nats."""
    cov = covariances
    det = cov[..., 0, 0] * cov[..., 1, 1] - cov[..., 0, 1] * cov[..., 1, 0]  # [M, K, T]
    q = _mahalanobis_sq(cov, future[:, None] - means)
    step_ll = -0.5 * (q + np.log(det) + 2 * LOG_2PI)
    per_mode = np.where(mask[:, None], step_ll, 0.0).sum(-1)
    with np.errstate(divide="ignore"):
        return logsumexp(np.log(probs) + per_mode, axis=1)


def sample_metrics(probs, means, covariances, future, mask) -> dict[str, np.ndarray]:
    """Per-sample metrics (see the module docstring); every value is an array over M."""
    m, k = means.shape[:2]
    order = np.argsort(-probs, axis=1, kind="stable")
    rows = np.arange(m)[:, None]
    ranked = means[rows, order]  # [M, K, T, 2], most likely first
    err = np.linalg.norm(ranked - future[:, None], axis=-1)  # [M, K, T]
    w = mask[:, None].astype(float)
    n = np.maximum(mask.sum(axis=1), 1)
    ade_k = (err * w).sum(-1) / n[:, None]  # [M, K]
    msd_k = (err**2 * w).sum(-1) / n[:, None]
    last = _last_valid(mask)
    fde_k = err[np.arange(m), :, last]  # [M, K]
    out = {
        "ade": ade_k[:, 0],
        "fde": fde_k[:, 0],
        "step_error": np.where(mask, err[:, 0], np.nan),
    }
    for top in MIN_M:
        fill = top <= k
        out[f"min_ade_{top}"] = ade_k[:, :top].min(1) if fill else np.full(m, np.nan)
        out[f"min_fde_{top}"] = fde_k[:, :top].min(1) if fill else np.full(m, np.nan)
    out["min_msd_12"] = msd_k[:, :12].min(1) if k >= 12 else np.full(m, np.nan)
    out["miss_5"] = (fde_k[:, :5].min(1) > 2.0).astype(float) if k >= 5 else np.full(m, np.nan)
    det = covariances[..., 0, 0] * covariances[..., 1, 1] - covariances[..., 0, 1] ** 2
    if (det > 0).all():
        out["ll"] = mixture_log_prob(probs, means, covariances, future, mask) / (2.0 * n)
        sample = rows[:, 0]
        likeliest, nearest = order[:, 0], order[sample, ade_k.argmin(1)]
        q = _mahalanobis_sq(covariances[sample, likeliest], future - means[sample, likeliest])
        q_near = _mahalanobis_sq(covariances[sample, nearest], future - means[sample, nearest])
        out["in_1sigma"] = ((q <= 1.0) & mask).sum(1) / n
        out["in_2sigma"] = ((q <= 4.0) & mask).sum(1) / n
        out["in_2sigma_nearest"] = ((q_near <= 4.0) & mask).sum(1) / n
        out["mahalanobis_sq"] = np.where(mask, q, np.nan)
        out["mahalanobis_sq_nearest"] = np.where(mask, q_near, np.nan)
    else:
        for key in ("ll", "in_1sigma", "in_2sigma", "in_2sigma_nearest"):
            out[key] = np.full(m, np.nan)
        out["mahalanobis_sq"] = np.full(mask.shape, np.nan)
        out["mahalanobis_sq_nearest"] = np.full(mask.shape, np.nan)
    return out


def _mahalanobis_sq(cov: np.ndarray, diff: np.ndarray) -> np.ndarray:
    """diffᵀ Σ⁻¹ diff [...] for Σ [..., 2, 2] and diff [..., 2] (closed-form 2 × 2 inverse)."""
    det = cov[..., 0, 0] * cov[..., 1, 1] - cov[..., 0, 1] * cov[..., 1, 0]
    return (
        cov[..., 1, 1] * diff[..., 0] ** 2
        - 2 * cov[..., 0, 1] * diff[..., 0] * diff[..., 1]
        + cov[..., 0, 0] * diff[..., 1] ** 2
    ) / det


SCALAR_KEYS = (
    "ll",
    "ade",
    "fde",
    *(f"min_ade_{m}" for m in MIN_M),
    "min_fde_5",
    "min_msd_12",
    "miss_5",
    "in_1sigma",
    "in_2sigma",
    "in_2sigma_nearest",
)


def summarize(per_sample: dict[str, np.ndarray]) -> dict[str, float | None]:
    """Means of the scalar metrics (None where a method cannot fill a cell) and ``count``."""
    out: dict[str, float | None] = {"count": len(per_sample["ade"])}
    for key in SCALAR_KEYS:
        values = per_sample[key]
        out[key] = None if len(values) == 0 or np.isnan(values).all() else float(np.mean(values))
    return out
