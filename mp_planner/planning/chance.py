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
Σ_k π_k P_k, so the per-mode risks must satisfy Σ_k π_k ε_k ≤ ε. Modes are dropped (ε_k = 1)
while their summed probability stays within ``drop_fraction`` · ε — first the modes that
block the nominal plan (``drop_first``: dropping a mode nobody drives through buys nothing),
least likely first, then the least likely of the rest; the rest of the budget is spread so that
every kept mode gets the same ε_k = ε_rest / Σ_kept π_k (capped at 0.5, where the tightening
reaches 0). A mode is never dropped unless its whole probability fits inside the budget, so
the bound holds whichever modes are dropped.
"""

from __future__ import annotations

from dataclasses import dataclass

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
    order = np.lexsort((p, ~first))  # blocking modes first, each group least likely first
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


@dataclass(frozen=True)
class CollisionRows:
    """Linear collision-avoidance rows per planning step: ``normals @ p_t >= bounds``.

    Attributes:
        normals: [N, R, 2] unit normals (zero rows are inactive).
        bounds: [N, R] right-hand sides, metres (-inf-like for inactive rows).
        slack_at_nominal: [N, R] nᵀ p̄_t − bound at the nominal trajectory (negative: violated).
        agent: [N, R] index of the prediction's agent of each row (-1 inactive).
        mode: [N, R] mode of each row (-1 inactive).
        overflow: rows that did not fit in R slots (the least binding are dropped).
        ego_disc, agent_disc: [N, R] disc indices of each row's pair (-1 inactive).
        required: [N, R] clearance r_e + r_o + m_t without the tightening, metres.
        track_id: [N, R] track id of each row's agent (-1 inactive or not known yet).
        weight: [N, R] π of each row's mode (0 inactive or not known yet).
    """

    normals: np.ndarray
    bounds: np.ndarray
    slack_at_nominal: np.ndarray
    agent: np.ndarray
    mode: np.ndarray
    overflow: int
    ego_disc: np.ndarray
    agent_disc: np.ndarray
    required: np.ndarray
    track_id: np.ndarray
    weight: np.ndarray


INACTIVE_BOUND = -1.0e3


def collision_rows(
    means: np.ndarray,
    covariances: np.ndarray,
    risks: np.ndarray,
    agent_heading: np.ndarray,
    nominal_xy: np.ndarray,
    nominal_heading: np.ndarray,
    nominal_velocity: np.ndarray,
    agent_velocity: np.ndarray,
    ego_cover: DiscCover,
    agent_cover: DiscCover,
    max_rows: int,
    base_margin: float = 0.3,
    closing_time: float = 1.0 / 15.0,
) -> CollisionRows:
    """Chance-constraint rows of A agents × K modes × N steps × disc pairs.

    Args:
        means: [A, K, N, 2] predicted positions for the N planning steps, metres.
        covariances: [A, K, N, 2, 2] m².
        risks: [A, K] per-mode risk ε_k; 1 drops the mode.
        agent_heading: [A, K, N] predicted headings, radians.
        nominal_xy: [N, 2] ego positions of the nominal trajectory, metres.
        nominal_heading: [N] radians.
        nominal_velocity: [N, 2] m/s.
        agent_velocity: [A, K, N, 2] m/s.
        ego_cover, agent_cover: footprint discs.
        max_rows: R, rows per step.
        base_margin: metres added to every row.
        closing_time: seconds; closing speed × this is added (highway-env's substep).
    """
    n_steps = means.shape[2]
    normals = np.zeros((n_steps, max_rows, 2))
    bounds = np.full((n_steps, max_rows), INACTIVE_BOUND)
    slack = np.full((n_steps, max_rows), np.inf)
    agent_idx = np.full((n_steps, max_rows), -1)
    mode_idx = np.full((n_steps, max_rows), -1)
    ego_disc = np.full((n_steps, max_rows), -1)
    agent_disc = np.full((n_steps, max_rows), -1)
    required = np.zeros((n_steps, max_rows))

    def result(overflow: int) -> CollisionRows:
        return CollisionRows(
            normals,
            bounds,
            slack,
            agent_idx,
            mode_idx,
            overflow,
            ego_disc,
            agent_disc,
            required,
            np.full((n_steps, max_rows), -1),
            np.zeros((n_steps, max_rows)),
        )

    active = risks < 1.0  # [A, K]
    if not active.any():
        return result(0)
    ego_c = ego_cover.centres(nominal_xy, nominal_heading)  # [N, De, 2]
    ego_off = ego_c - nominal_xy[:, None]  # [N, De, 2]
    agent_c = agent_cover.centres(means, agent_heading)  # [A, K, N, Do, 2]
    # pairs: [A, K, N, De, Do, 2]
    diff = ego_c[None, None, :, :, None, :] - agent_c[:, :, :, None, :, :]
    dist = np.linalg.norm(diff, axis=-1)
    fallback = -np.stack([np.cos(nominal_heading), np.sin(nominal_heading)], axis=-1)
    n = np.where(
        dist[..., None] > 1e-6,
        diff / np.maximum(dist, 1e-6)[..., None],
        fallback[None, None, :, None, None, :],
    )
    closing = np.linalg.norm(nominal_velocity[None, None] - agent_velocity, axis=-1)  # [A,K,N]
    margin = base_margin + closing_time * closing
    eps = np.where(active, risks, 0.5)[:, :, None, None, None]
    cov = covariances[:, :, :, None, None]  # broadcast over disc pairs
    tight = tightening(np.broadcast_to(eps, n.shape[:-1]), n, cov)
    # nᵀ(p_t + off_e) ≥ nᵀ c_o + r_e + r_o + margin + tight
    rhs = (
        np.einsum("...i,...i->...", n, agent_c[:, :, :, None, :, :])
        - np.einsum("...i,...i->...", n, ego_off[None, None, :, :, None, :])
        + ego_cover.radius
        + agent_cover.radius
        + margin[..., None, None]
        + tight
    )
    at_nominal = np.einsum("...i,...i->...", n, nominal_xy[None, None, :, None, None, :]) - rhs
    clearance = np.broadcast_to(
        (ego_cover.radius + agent_cover.radius + margin)[..., None, None], rhs.shape
    )
    d_e, d_o = n.shape[3], n.shape[4]
    pair_e = np.repeat(np.arange(d_e), d_o)  # flattened (De, Do) -> disc indices
    pair_o = np.tile(np.arange(d_o), d_e)
    overflow = 0
    for t in range(n_steps):
        cand_n = n[:, :, t][active].reshape(-1, 2)
        cand_rhs = rhs[:, :, t][active].reshape(-1)
        cand_slack = at_nominal[:, :, t][active].reshape(-1)
        pairs = n.shape[3] * n.shape[4]
        a_of, k_of = np.nonzero(active)
        cand_agent = np.repeat(a_of, pairs)
        cand_mode = np.repeat(k_of, pairs)
        cand_required = clearance[:, :, t][active].reshape(-1)
        cand_pair = np.tile(np.arange(pairs), len(a_of))
        order = np.argsort(cand_slack, kind="stable")[:max_rows]
        overflow += max(len(cand_slack) - max_rows, 0)
        m = len(order)
        ego_disc[t, :m] = pair_e[cand_pair[order]]
        agent_disc[t, :m] = pair_o[cand_pair[order]]
        required[t, :m] = cand_required[order]
        normals[t, :m] = cand_n[order]
        bounds[t, :m] = cand_rhs[order]
        slack[t, :m] = cand_slack[order]
        agent_idx[t, :m] = cand_agent[order]
        mode_idx[t, :m] = cand_mode[order]
    return result(overflow)
