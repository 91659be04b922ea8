"""Oriented-box footprints and the separating-line rows the MPC keeps between them.

Two rectangles (centres p, c; headings ψ_e, ψ_o; half extents (l, w)) are disjoint iff a
separating axis exists among the four edge normals ±d_e, ±d_e⊥, ±d_o, ±d_o⊥ (the separating
axis theorem). Along a unit normal n the boxes are separated by

    g(n) = nᵀ(p − c) − h_e(n) − h_o(n),   h(n) = l |nᵀd| + w |nᵀd⊥|   (support half-width)

and the largest g over the eight candidate normals is zero exactly when the boxes touch,
positive when they are apart, negative when they overlap. The planner fixes n (and both
headings) at the nominal trajectory, so ``nᵀ p ≥ nᵀ c + h_e(n) + h_o(n) + margin`` is linear in
the ego position p; it is tight exactly when the boxes touch (for the axis chosen there).

The margin covers highway-env's crash test, which fires when the boxes would overlap within
one simulation substep h (1/15 s in the presets): closing speed *along the row's normal* × h,
not the whole relative speed (two cars passing side by side close nothing along the lateral
normal).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mp_planner.types import Scene

DEFAULT_SIZE = (5.0, 2.0)
"""Length and width, metres, of a predicted track the scene does not hold."""


def agent_boxes(scene: Scene, track_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each track's row in ``scene`` [A] (−1: not there), its half length and width [A, 2]
    (:data:`DEFAULT_SIZE` where the scene lacks it) and its present heading [A] (0 there)."""
    row_of = {int(t): i for i, t in enumerate(scene.track_ids)}
    rows = np.array([row_of.get(int(t), -1) for t in track_ids], dtype=int)
    known, at = rows >= 0, np.maximum(rows, 0)
    size = np.column_stack([scene.length, scene.width])[at]
    half = np.where(known[:, None], size, DEFAULT_SIZE) / 2.0
    return rows, half, np.where(known, scene.heading[at, -1], 0.0)


def axes(heading: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unit direction d [..., 2] and its left normal d⊥ [..., 2] of boxes with ``heading``."""
    c, s = np.cos(heading), np.sin(heading)
    return np.stack([c, s], axis=-1), np.stack([-s, c], axis=-1)


def support(normal: np.ndarray, heading: np.ndarray, half_length, half_width) -> np.ndarray:
    """h(n) = l |nᵀd| + w |nᵀd⊥|: how far a box reaches from its centre along ``normal``.

    Args:
        normal: [..., 2] unit vectors.
        heading: [...] box headings, radians (broadcast against ``normal``'s leading axes).
        half_length, half_width: metres, broadcastable to ``heading``.
    """
    d, d_perp = axes(np.asarray(heading, dtype=float))
    return half_length * np.abs(np.sum(normal * d, axis=-1)) + half_width * np.abs(
        np.sum(normal * d_perp, axis=-1)
    )


def separating_rows(
    ego_xy: np.ndarray,
    ego_heading: np.ndarray,
    ego_half: tuple[float, float],
    agent_xy: np.ndarray,
    agent_heading: np.ndarray,
    agent_half: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The best separating axis of each (ego box, agent box) pair, at the given poses.

    Args:
        ego_xy: [..., 2] ego centres, metres; ego_heading: [...] radians.
        ego_half: (half length, half width) of the ego, metres.
        agent_xy: [..., 2] agent centres; agent_heading: [...] radians.
        agent_half: [..., 2] (half length, half width) of each agent, metres.

    Returns:
        normal: [..., 2] unit normal pointing from the agent towards the ego;
        reach: [...] h_e(n) + h_o(n), metres;
        gap: [...] g(n) = nᵀ(p − c) − reach, metres (< 0: the boxes overlap).
    """
    ego_xy, agent_xy = np.asarray(ego_xy, float), np.asarray(agent_xy, float)
    d_e, p_e = axes(np.asarray(ego_heading, float))
    d_o, p_o = axes(np.asarray(agent_heading, float))
    shape = np.broadcast_shapes(ego_xy.shape, agent_xy.shape, d_e.shape, d_o.shape)
    lead = shape[:-1]
    cands = np.stack(
        [np.broadcast_to(x, (*lead, 2)) for x in (d_e, p_e, d_o, p_o)], axis=-2
    )  # [..., 4, 2]
    cands = np.concatenate([cands, -cands], axis=-2)  # [..., 8, 2]
    e_heading = np.asarray(ego_heading, float)[..., None]
    o_heading = np.asarray(agent_heading, float)[..., None]
    reach = support(cands, e_heading, ego_half[0], ego_half[1]) + support(
        cands, o_heading, agent_half[..., None, 0], agent_half[..., None, 1]
    )
    rel = ego_xy - agent_xy  # [..., 2]
    gap = np.einsum("...ki,...i->...k", cands, rel) - reach  # [..., 8]
    best = np.argmax(gap, axis=-1)
    take = best[..., None]
    normal = np.take_along_axis(cands, take[..., None], axis=-2)[..., 0, :]
    return (
        normal,
        np.take_along_axis(reach, take, axis=-1)[..., 0],
        np.take_along_axis(gap, take, axis=-1)[..., 0],
    )


def _opening_rate(normal, ego_velocity, agent_velocity) -> np.ndarray:
    """[...] how fast the gap along ``normal`` (agent towards ego) grows, m/s (< 0: closing)."""
    return np.sum(normal * (np.asarray(ego_velocity) - np.asarray(agent_velocity)), axis=-1)


def substep_margin(
    normal: np.ndarray, ego_velocity: np.ndarray, agent_velocity: np.ndarray, substep: float
):
    """Closing speed along ``normal`` × one simulation substep, metres (0 when opening).

    Args:
        normal: [..., 2] from agent to ego; velocities [..., 2] m/s.
        substep: the simulation step h over which the crash test looks ahead, seconds.
    """
    return substep * np.maximum(-_opening_rate(normal, ego_velocity, agent_velocity), 0.0)
