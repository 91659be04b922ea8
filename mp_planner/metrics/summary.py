"""Aggregates per-episode results into rates and means with 95 % confidence intervals."""

from __future__ import annotations

import numpy as np

Z95 = 1.959964  # standard normal quantile of 0.975


def wilson_interval(successes: int, n: int) -> tuple[float, float]:
    """95 % Wilson score interval of a binomial rate."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = successes / n
    denom = 1 + Z95**2 / n
    centre = (p + Z95**2 / (2 * n)) / denom
    half = Z95 * np.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n)) / denom
    return (float(max(centre - half, 0.0)), float(min(centre + half, 1.0)))


def mean_interval(values: np.ndarray) -> tuple[float, float, float]:
    """(mean, low, high): the mean and its 95 % normal-approximation interval (finite values)."""
    v = np.asarray(values, dtype=float)
    v = v[np.isfinite(v)]
    if len(v) == 0:
        return (float("nan"),) * 3
    mean = float(v.mean())
    half = Z95 * float(v.std(ddof=1)) / np.sqrt(len(v)) if len(v) > 1 else 0.0
    return (mean, mean - half, mean + half)
