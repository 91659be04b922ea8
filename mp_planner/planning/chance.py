"""Chance constraints from a Gaussian-mixture prediction: risk allocation and tightening.

For a separating line with unit normal n between the ego's box and an agent's box at step t,
mode k (:mod:`mp_planner.planning.footprint`: h_e + h_o is how far the two boxes reach along
n), the collision-avoidance constraint with probability at least 1 − ε_k under N(μ_kt, Σ_kt)
is the half-space

    nᵀ (p_e,t − μ_kt) ≥ h_e(n) + h_o(n) + m_t + Φ⁻¹(1 − ε_k) · sqrt(nᵀ Σ_kt n),

linear in the ego position p_e,t (n and the headings fixed at the nominal trajectory).

Risk allocation (per agent, over its K modes): the mixture's collision probability is
Σ_k π_k P_k, so the per-mode risks must satisfy Σ_k π_k ε_k ≤ ε. Modes are dropped (ε_k = 1)
while their summed probability stays within ``drop_fraction`` · ε — first the modes that
block the nominal plan (``drop_first``: dropping a mode nobody drives through buys nothing),
least likely first, then the least likely of the rest; the rest of the budget is spread so
that every kept mode gets the same ε_k = ε_rest / Σ_kept π_k (capped at 0.5, where the
tightening reaches 0). A mode is never dropped unless its whole probability fits inside the
budget, so the bound holds whichever modes are dropped.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtri


def normal_quantile(p: np.ndarray | float) -> np.ndarray:
    """Φ⁻¹(p) of the standard normal, elementwise, for p in (0, 1)."""
    arr = np.asarray(p, dtype=float)
    if np.any((arr <= 0) | (arr >= 1)):
        raise ValueError(f"quantile probabilities must lie in (0, 1), got {arr}")
    return ndtri(arr)


def allocate_risk(
    probs: np.ndarray,
    epsilon: float,
    drop_fraction: float = 0.5,
    drop_first: np.ndarray | None = None,
) -> np.ndarray:
    """Per-mode risks ε_k [K] of one agent with Σ_k π_k ε_k ≤ ε (see the module docstring).

    Args:
        probs: [K] mode probabilities π (summing to 1).
        epsilon: total collision-risk budget in (0, 1).
        drop_fraction: share of the budget that dropped modes may use, in [0, 1).
        drop_first: [K] bool, modes to drop before any other (those blocking the plan).

    Returns:
        [K] risks; 1.0 marks a dropped mode (no constraint).
    """
    if not 0 < epsilon < 1:
        raise ValueError(f"epsilon must lie in (0, 1), got {epsilon}")
    if not 0 <= drop_fraction < 1:
        raise ValueError(f"drop_fraction must lie in [0, 1), got {drop_fraction}")
    p = np.asarray(probs, dtype=float)
    risks = np.empty_like(p)
    dropped = np.zeros(len(p), dtype=bool)
    used = 0.0
    first = np.zeros(len(p), dtype=bool) if drop_first is None else np.asarray(drop_first, bool)
    order = np.lexsort((p, ~first))  # blocking modes first, each group by π
    for k in order:
        if dropped.sum() == len(p) - 1:
            break
        if used + p[k] <= drop_fraction * epsilon:  # a mode that does not fit is kept
            dropped[k] = True
            used += p[k]
    kept_mass = p[~dropped].sum()
    risks[dropped] = 1.0
    risks[~dropped] = min((epsilon - used) / kept_mass, 0.5) if kept_mass > 0 else 0.5
    return risks


def tightening(risk: np.ndarray, normal: np.ndarray, cov: np.ndarray) -> np.ndarray:
    """Φ⁻¹(1 − ε) · sqrt(nᵀ Σ n), metres.

    Args:
        risk: [...] per-constraint risk ε in (0, 0.5].
        normal: [..., 2] unit normals.
        cov: [..., 2, 2] position covariances, m².
    """
    spread = np.einsum("...i,...ij,...j->...", normal, cov, normal)
    return normal_quantile(1.0 - np.asarray(risk)) * np.sqrt(np.maximum(spread, 0.0))
