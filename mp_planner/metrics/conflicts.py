"""Route conflicts: does a predictor foresee which agents take the ego's path, and when?

For every other agent of a scene and every window of the horizon (1 s each), the predicted
probability that it occupies the data ego's corridor — the ego's realized path over the
horizon, widened by ``CORRIDOR_HALF_WIDTH`` each side — against whether its true future did.
The probability is the mass of the modes whose mean enters the corridor at a step of the
window: what the deciding planner's per-agent budget counts of a mode that meets the route
(:mod:`mp_planner.planning.speed_search`), without its Σ. Scores per window and pooled: the
Brier score, the AUC (the probability that a conflict that happened was given more than one
that did not), and at a threshold the rate of foreseen conflicts that did not happen (false
alarms among p ≥ τ) and of conflicts that were not foreseen (misses among the observed).

The corridor is where the ego went, not where it could have gone: an ego that waits has a
short one, so a crossing car it waited for is no conflict of its 6 s. The data hold no route.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import rankdata

from mp_planner.geometry import arc_length, distinct_vertex_mask, project_to_polyline

CORRIDOR_HALF_WIDTH = 2.5
"""[m] half width of the ego's corridor about its path's centre line: a lane's half width
(1.75–2 m on highway-env's roads) and half a car's width beyond it, so an agent whose centre
is inside is on the ego's lane, beside its body."""
WINDOW_SECONDS = 1.0
"""[s] length of each window of the horizon."""
THRESHOLDS = (0.5, 0.025)
"""Probabilities at which a conflict counts as foreseen: even odds, and the deciding
planner's per-agent budget ε / 2 (a mode above it is an obstacle)."""


def window_steps(horizon: int, dt: float) -> np.ndarray:
    """[T] window index of each future step (step t + 1 is column t), windows of
    :data:`WINDOW_SECONDS`; the last window may be shorter."""
    per = max(round(WINDOW_SECONDS / dt), 1)
    return np.arange(horizon) // per


def in_corridor(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """[...] whether each point ([..., 2], metres) lies within :data:`CORRIDOR_HALF_WIDTH` of
    the ego's path ([P, 2], its present position first), between its ends; a path that never
    moves is its one point, with the half width as radius."""
    path = path[distinct_vertex_mask(path, tol=1e-3)]
    if len(path) < 2:
        return np.linalg.norm(points - path[0], axis=-1) <= CORRIDOR_HALF_WIDTH
    s, d, _ = project_to_polyline(path, points)
    length = float(arc_length(path)[-1])
    return (np.abs(d) <= CORRIDOR_HALF_WIDTH) & (s >= 0.0) & (s <= length)


def conflict_windows(
    probs: np.ndarray,
    means: np.ndarray,
    future: np.ndarray,
    mask: np.ndarray,
    path: np.ndarray,
    windows: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Predicted and observed conflicts of M agents in W windows.

    Args:
        probs: [M, K] mode probabilities; means: [M, K, T, 2] world metres.
        future: [M, T, 2] the agents' true futures; mask: [M, T] their valid steps.
        path: [P, 2] the ego's realized path (its present position first).
        windows: [T] window index of each step (:func:`window_steps`).

    Returns:
        predicted: [M, W] Σ_k π_k · [mode k's mean enters the corridor in the window].
        observed: [M, W] 1.0 where the true future entered, 0.0 where it did not, NaN where
        the window has no valid step.
    """
    count = int(windows.max()) + 1
    onehot = windows[:, None] == np.arange(count)  # [T, W]
    mode_in = in_corridor(means, path)  # [M, K, T]
    mode_hits = (mode_in[..., None] & onehot).any(axis=2)  # [M, K, W]
    predicted = np.einsum("mk,mkw->mw", probs, mode_hits.astype(float))
    true_in = in_corridor(future, path) & mask  # [M, T]
    hit = (true_in[..., None] & onehot).any(axis=1)  # [M, W]
    seen = (mask[..., None] & onehot).any(axis=1)
    observed = np.where(seen, hit.astype(float), np.nan)
    return predicted, observed


def auc(score: np.ndarray, label: np.ndarray) -> float | None:
    """Area under the ROC curve: P(score of a positive > score of a negative), ties counting
    half (the Mann–Whitney statistic from average ranks); None without both classes."""
    label = label.astype(bool)
    positives, negatives = int(label.sum()), int((~label).sum())
    if positives == 0 or negatives == 0:
        return None
    ranks = rankdata(score)  # ties get their average rank
    u = ranks[label].sum() - positives * (positives + 1) / 2.0
    return float(u / (positives * negatives))


def conflict_scores(predicted: np.ndarray, observed: np.ndarray) -> dict:
    """Scores of paired predictions and outcomes (any shape; NaN outcomes left out): ``count``,
    ``base_rate`` (share that happened), ``brier``, ``auc``, and per threshold τ of
    :data:`THRESHOLDS` ``false_alarm@τ`` (of p ≥ τ, the share that did not happen; None when
    none) and ``miss@τ`` (of those that happened, the share with p < τ; None when none)."""
    keep = np.isfinite(observed)
    p, y = predicted[keep].astype(float), observed[keep] > 0.5
    out: dict = {"count": int(keep.sum())}
    if not keep.any():
        return out | {"base_rate": None, "brier": None, "auc": None}
    out |= {
        "base_rate": float(y.mean()),
        "brier": float(np.mean((p - y) ** 2)),
        "auc": auc(p, y),
    }
    for tau in THRESHOLDS:
        foreseen = p >= tau
        out[f"false_alarm@{tau:g}"] = float(np.mean(~y[foreseen])) if foreseen.any() else None
        out[f"miss@{tau:g}"] = float(np.mean(~foreseen[y])) if y.any() else None
    return out
