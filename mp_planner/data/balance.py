"""The paper's dataset balancing: stratified sampling over a curvature × distance grid.

"We partitioned the space of future trajectories via a uniform, 2D grid over constant
curvatures and distances, and performed stratified sampling such that the number of examples
in each partition was capped to be at most 5 % of the resulting dataset" (MultiPath,
Experiments). A future's *distance* is the length of its final displacement, its *curvature*
that of the constant-curvature arc leaving the agent along its heading and passing through the
final point: κ = 2 y / (x² + y²) in the agent frame (1/m; 0 for a stationary future). Masked
futures use their last valid step.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mp_planner.geometry import to_agent_frame


@dataclass(frozen=True)
class BalanceGrid:
    """curvature_bins over [-max_curvature, max_curvature] (1/m; larger |κ| go to the end
    bins) × distance_bins over [0, max_distance] (metres; farther go to the last bin)."""

    curvature_bins: int = 10
    distance_bins: int = 10
    max_curvature: float = 0.2
    max_distance: float = 120.0

    def cells(self, curvature: np.ndarray, distance: np.ndarray) -> np.ndarray:
        """[M] flat cell index of each (κ, distance)."""
        k = (curvature + self.max_curvature) / (2 * self.max_curvature) * self.curvature_bins
        d = distance / self.max_distance * self.distance_bins
        k = np.clip(np.floor(k), 0, self.curvature_bins - 1).astype(int)
        d = np.clip(np.floor(d), 0, self.distance_bins - 1).astype(int)
        return k * self.distance_bins + d

    def histogram(self, cells: np.ndarray) -> list[list[int]]:
        """Counts [curvature_bins][distance_bins] of flat cell indices."""
        counts = np.bincount(cells, minlength=self.curvature_bins * self.distance_bins)
        return counts.reshape(self.curvature_bins, self.distance_bins).tolist()


def future_shape(
    future: np.ndarray, future_valid: np.ndarray, origin: np.ndarray, heading: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(curvature [M] 1/m, distance [M] m) of world futures [M, T, 2] with masks [M, T] of
    agents at ``origin`` [M, 2] with ``heading`` [M]."""
    last = future_valid.shape[1] - 1 - np.argmax(future_valid[:, ::-1], axis=1)
    final = future[np.arange(len(future)), last]  # [M, 2]
    local = to_agent_frame(final[:, None], origin, heading)[:, 0]
    r2 = np.sum(local**2, axis=1)
    curvature = np.where(r2 > 1e-6, 2.0 * local[:, 1] / np.maximum(r2, 1e-6), 0.0)
    return curvature, np.sqrt(r2)


def stratified_selection(cells: np.ndarray, cap: float = 0.05, seed: int = 0) -> np.ndarray:
    """Sorted indices of a subset in which no cell holds more than ``cap`` of the subset.

    Each cell keeps min(n_c, q) of its samples, drawn uniformly with ``seed``, with the
    largest quota q that the cap allows: q <= cap · N(q), N(q) = Σ_c min(n_c, q) the
    subset's size. cap · N(q) − q is concave in q and 0 at q = 0, so the allowed quotas are
    an interval from 0 and bisection finds its end; N grows with q, so the subset is the
    largest such stratified one.

    Raises:
        ValueError: ``cap`` outside (0, 1], or fewer than 1 / cap non-empty cells (no subset
            can then meet the cap).
    """
    if not 0 < cap <= 1:
        raise ValueError(f"cap must be in (0, 1], got {cap}")
    counts = np.bincount(cells)
    filled = counts[counts > 0]
    if len(filled) * cap < 1:
        raise ValueError(
            f"a cap of {100 * cap:g} % per partition needs at least {int(np.ceil(1 / cap))} "
            f"non-empty partitions; these futures fill {len(filled)} (raise the cap, refine "
            "the grid or gather more varied data)"
        )

    def allowed(quota: int) -> bool:
        return quota <= cap * int(np.minimum(filled, quota).sum())

    lo, hi = 0, int(filled.max())  # allowed(lo) always holds
    while lo < hi:
        mid = (lo + hi + 1) // 2
        lo, hi = (mid, hi) if allowed(mid) else (lo, mid - 1)
    per_cell = lo
    rng = np.random.default_rng(seed)
    chosen = []
    for cell in np.flatnonzero(counts):
        members = np.flatnonzero(cells == cell)
        if len(members) > per_cell:
            members = rng.choice(members, per_cell, replace=False)
        chosen.append(members)
    return np.sort(np.concatenate(chosen))
