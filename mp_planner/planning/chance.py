"""Chance constraints from a Gaussian-mixture prediction: footprints, risk allocation,
tightening, and the linear rows the MPC takes.

For the ego's covering disc e and an agent's disc o at step t, mode k, with the unit normal
n fixed from a nominal ego trajectory (pointing from the agent's disc to the ego's), the
collision-avoidance constraint with probability at least 1 − ε_k under N(μ_kt, Σ_kt) is the
half-space

    nᵀ (c_e,t − μ_o,kt) ≥ r_e + r_o + m_t + Φ⁻¹(1 − ε_k) · sqrt(nᵀ Σ_kt n),

which stays linear in the ego position. m_t adds closing speed / 15 m, since highway-env
flags a crash when boxes would overlap within one 1/15 s substep.

Risk allocation (per agent, over its K modes): the mixture's collision probability is
Σ_k π_k P_k, so the per-mode risks must satisfy Σ_k π_k ε_k ≤ ε. The least likely modes are
dropped (ε_k = 1) while their summed probability stays within ``drop_fraction`` · ε; the rest
of the budget is spread so that every kept mode gets the same ε_k = ε_rest / Σ_kept π_k
(capped at 0.5, where the tightening reaches 0). A mode is never dropped unless its whole
probability fits inside the budget.
"""

from __future__ import annotations

from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

_NORMAL = NormalDist()


def normal_quantile(p: np.ndarray | float) -> np.ndarray:
    """Φ⁻¹(p) of the standard normal, elementwise, for p in (0, 1)."""
    arr = np.asarray(p, dtype=float)
    if np.any((arr <= 0) | (arr >= 1)):
        raise ValueError(f"quantile probabilities must lie in (0, 1), got {arr}")
    return np.vectorize(_NORMAL.inv_cdf, otypes=[float])(arr)


def allocate_risk(probs: np.ndarray, epsilon: float, drop_fraction: float = 0.5) -> np.ndarray:
    """Per-mode risks ε_k [K] of one agent with Σ_k π_k ε_k ≤ ε (see the module docstring).

    Args:
        probs: [K] mode probabilities π (summing to 1).
        epsilon: total collision-risk budget in (0, 1).
        drop_fraction: share of the budget that dropped modes may use, in [0, 1).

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
    for k in np.argsort(p, kind="stable"):
        if used + p[k] > drop_fraction * epsilon or dropped.sum() == len(p) - 1:
            break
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


@dataclass(frozen=True)
class DiscCover:
    """Discs along a box's length that together contain it.

    Attributes:
        offsets: [D] disc centres along the heading from the box centre, metres.
        radius: metres.
    """

    offsets: np.ndarray
    radius: float

    @staticmethod
    def of_box(length: float, width: float, count: int = 2) -> DiscCover:
        """``count`` equal discs covering a ``length`` × ``width`` box (metres)."""
        if count < 1:
            raise ValueError(f"count must be >= 1, got {count}")
        piece = length / count
        offsets = -length / 2 + piece / 2 + piece * np.arange(count)
        return DiscCover(offsets=offsets, radius=float(np.hypot(piece / 2, width / 2)))

    def centres(self, xy: np.ndarray, heading: np.ndarray) -> np.ndarray:
        """Disc centres [..., D, 2] of boxes at ``xy`` [..., 2] with ``heading`` [...]."""
        direction = np.stack([np.cos(heading), np.sin(heading)], axis=-1)  # [..., 2]
        return xy[..., None, :] + self.offsets[:, None] * direction[..., None, :]
