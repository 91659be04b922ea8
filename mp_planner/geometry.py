"""Planar geometry on polylines and angles.

All functions work in one Cartesian frame (the world frame of :mod:`mp_planner.types`: highway-env's
x, y in metres, heading in radians measured from +x towards +y). A polyline is an array
``[P, 2]`` of vertices with P >= 2 and no repeated consecutive vertex.
"""

from __future__ import annotations

import numpy as np
from numba import njit


def wrap_angle(angle: np.ndarray | float) -> np.ndarray | float:
    """Wraps angles to [-pi, pi).

    Args:
        angle: any shape, radians.
    """
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def arc_length(polyline: np.ndarray) -> np.ndarray:
    """Cumulative arc length at each vertex.

    Args:
        polyline: [P, 2] vertices, metres.

    Returns:
        [P] metres, starting at 0.
    """
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=-1)
    return np.concatenate([[0.0], np.cumsum(seg)])


def polylines_cross(a: np.ndarray, b: np.ndarray, tol: float = 1e-6) -> bool:
    """Do polylines ``a`` [P, 2] and ``b`` [Q, 2] cross: a segment of one meets a segment of
    the other at a point interior to both (more than ``tol`` of its length from either end),
    so paths that only share an end vertex, as lanes joined at a node do, do not."""
    p, r = a[:-1, None, :], np.diff(a, axis=0)[:, None, :]  # [P-1, 1, 2]
    q, u = b[None, :-1, :], np.diff(b, axis=0)[None, :, :]  # [1, Q-1, 2]
    denom = r[..., 0] * u[..., 1] - r[..., 1] * u[..., 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * u[..., 1] - qp[..., 1] * u[..., 0]) / denom  # along a's segment
        w = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / denom  # along b's segment
    inside = (t > tol) & (t < 1 - tol) & (w > tol) & (w < 1 - tol)
    return bool((inside & (np.abs(denom) > 0)).any())


def distinct_vertex_mask(polyline: np.ndarray, tol: float = 1e-6) -> np.ndarray:
    """[P] bool, False for each vertex within ``tol`` metres of the one before it."""
    keep = np.ones(len(polyline), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(polyline, axis=0), axis=-1) > tol
    return keep


def project_to_polyline(
    polyline: np.ndarray, points: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Projects points onto the closest segment of a polyline.

    The closest point of the polyline itself is taken; where that is the first (last) vertex
    and the point lies before the start (past the end), it projects onto the extension of the
    first (last) segment, so ``s`` may be negative or exceed the length. (An extension never
    wins over a segment of the polyline: a path that comes back near its start keeps its own
    arc length there.)

    Args:
        polyline: [P, 2] vertices, metres.
        points: [..., 2] metres.

    Returns:
        s: [...] arc length of the projection, metres.
        d: [...] signed lateral offset, metres; positive on the +90 degree side of the path
            direction (towards increasing heading).
        heading: [...] direction of the segment projected onto, radians.
    """
    pts = np.asarray(points, dtype=float)
    flat = pts.reshape(-1, 2)
    a = polyline[:-1]  # [S, 2]
    seg = np.diff(polyline, axis=0)  # [S, 2]
    seg_len = np.linalg.norm(seg, axis=-1)  # [S]
    if len(seg) == 0 or not (seg_len > 0).all():
        raise ValueError("polyline needs >= 2 vertices and no repeated consecutive vertex")
    unit = seg / seg_len[:, None]
    best, along_best, along_c_best, along_first, along_last, rx_best, ry_best = _nearest(
        np.ascontiguousarray(flat), np.ascontiguousarray(a), np.ascontiguousarray(unit), seg_len
    )
    offset = along_c_best
    before = (best == 0) & (along_first < 0)  # nearest the start and behind it: extend back
    past = (best == len(seg) - 1) & (along_last > seg_len[-1])  # past the end: extend on
    offset = np.where(before | past, along_best, offset)
    cum = arc_length(polyline)
    s = cum[best] + offset
    u = unit[best]
    d = u[:, 0] * ry_best - u[:, 1] * rx_best
    heading = np.arctan2(u[:, 1], u[:, 0])
    shape = pts.shape[:-1]
    return s.reshape(shape), d.reshape(shape), heading.reshape(shape)


@njit(cache=True, inline="always")
def _clip(x, high):
    """numpy.clip(x, 0, high) as its ufunc does it: NaN stays, −0 clips to +0."""
    low = x if np.isnan(x) or x > 0.0 else 0.0
    return low if np.isnan(low) or low < high else high


@njit(cache=True, error_model="numpy")
def _nearest(points, a, unit, seg_len):
    """Per point of ``points`` [Q, 2], its nearest segment (start ``a`` [S, 2], direction
    ``unit`` [S, 2], length ``seg_len`` [S]; the first of equals, a NaN distance wins as in
    numpy's argmin) and at it: the point's coordinate along the segment, clipped to it, the
    coordinate along the first and the last segment, and the offset from the segment's start
    (x, y). Each value is the same float as numpy's [Q, S] expressions give: the point's
    projection a + clip(along)·unit, its squared distance dx² + dy²."""
    q_count, s_count = points.shape[0], a.shape[0]
    best = np.zeros(q_count, np.int64)
    along_best, along_c_best = np.empty(q_count), np.empty(q_count)
    along_first, along_last = np.empty(q_count), np.empty(q_count)
    rx_best, ry_best = np.empty(q_count), np.empty(q_count)
    for q in range(q_count):
        px, py = points[q, 0], points[q, 1]
        low, pick = np.inf, 0
        for j in range(s_count):
            rx, ry = px - a[j, 0], py - a[j, 1]
            along = rx * unit[j, 0] + ry * unit[j, 1]
            clipped = _clip(along, seg_len[j])
            dx = px - (a[j, 0] + clipped * unit[j, 0])
            dy = py - (a[j, 1] + clipped * unit[j, 1])
            dist = dx * dx + dy * dy
            if np.isnan(dist):
                pick = j
                break
            if dist < low:
                low, pick = dist, j
        for j, out in ((0, along_first), (s_count - 1, along_last)):
            out[q] = (px - a[j, 0]) * unit[j, 0] + (py - a[j, 1]) * unit[j, 1]
        rx, ry = px - a[pick, 0], py - a[pick, 1]
        along = rx * unit[pick, 0] + ry * unit[pick, 1]
        best[q], along_best[q], rx_best[q], ry_best[q] = pick, along, rx, ry
        along_c_best[q] = _clip(along, seg_len[pick])
    return best, along_best, along_c_best, along_first, along_last, rx_best, ry_best


def interpolate_polyline(
    polyline: np.ndarray, s: np.ndarray | float, cum: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Position and direction at arc lengths ``s`` (clamped to the polyline).

    Args:
        polyline: [P, 2] vertices, metres.
        s: [...] arc lengths, metres.
        cum: [P] the polyline's :func:`arc_length`, where the caller keeps it (a route's).

    Returns:
        xy: [..., 2] metres; heading: [...] radians.

    Repeated vertices are skipped (a zero-length segment has no direction).

    Raises:
        ValueError: fewer than two distinct vertices.
    """
    polyline = np.asarray(polyline, dtype=float)
    cum = arc_length(polyline) if cum is None else cum
    moves = np.diff(cum) > 0
    if not moves.all():  # drop each vertex that repeats the one before it
        keep = np.concatenate([[True], moves])
        polyline, cum = polyline[keep], cum[keep]
    if len(polyline) < 2:
        raise ValueError(f"a polyline needs two distinct vertices to interpolate, got {polyline}")
    s_arr = np.clip(np.asarray(s, dtype=float), 0.0, cum[-1])
    idx = np.clip(np.searchsorted(cum, s_arr, side="right") - 1, 0, len(polyline) - 2)
    seg = polyline[idx + 1] - polyline[idx]
    seg_len = cum[idx + 1] - cum[idx]
    frac = (s_arr - cum[idx]) / seg_len
    xy = polyline[idx] + frac[..., None] * seg
    return xy, np.arctan2(seg[..., 1], seg[..., 0])


def resample_polyline(polyline: np.ndarray, spacing: float) -> np.ndarray:
    """Resamples a polyline at (at most) ``spacing`` metres, keeping both end points.

    Args:
        polyline: [P, 2] vertices, metres.
        spacing: metres, > 0.

    Returns:
        [Q, 2] vertices, Q >= 2.
    """
    if spacing <= 0:
        raise ValueError(f"spacing must be > 0 m, got {spacing}")
    total = arc_length(polyline)[-1]
    n = max(int(np.ceil(total / spacing)), 1)
    xy, _ = interpolate_polyline(polyline, np.linspace(0.0, total, n + 1))
    return xy


def curvature_at(
    polyline: np.ndarray,
    s: np.ndarray | float,
    ds: float = 5.0,
    signed: bool = False,
    cum: np.ndarray | None = None,
) -> np.ndarray:
    """Curvature [1/m] at arc lengths ``s``: the heading change over the next ``ds`` metres.

    Unsigned by default (speed caps); ``signed=True`` keeps the turn's sign (positive towards
    increasing heading), as steering needs. ``cum``: as :func:`interpolate_polyline`'s.
    """
    _, h0 = interpolate_polyline(polyline, s, cum)
    _, h1 = interpolate_polyline(polyline, np.asarray(s) + ds, cum)
    kappa = wrap_angle(h1 - h0) / ds
    return kappa if signed else np.abs(kappa)


def curve_speed(kappa: np.ndarray | float, max_lateral_acceleration: float) -> np.ndarray:
    """Speed [m/s] at which curvature ``kappa`` [1/m] gives the lateral acceleration limit."""
    return np.sqrt(max_lateral_acceleration / np.maximum(kappa, 1e-6))


def to_agent_frame(xy: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """World points into an agent's canonical frame (the paper's M_u).

    Translated to ``origin`` and rotated by −``heading``: +x along the agent's heading, +y
    towards increasing heading (a pure rotation: no axis is flipped).

    Args:
        xy: [..., P, 2] world points, metres.
        origin: [..., 2] the agent's position.
        heading: [...] the agent's heading, radians.

    Returns:
        [..., P, 2] agent-frame points.
    """
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    d = np.asarray(xy) - np.asarray(origin)[..., None, :]
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def to_world_frame(xy: np.ndarray, origin: np.ndarray, heading: np.ndarray) -> np.ndarray:
    """The inverse of :func:`to_agent_frame`: [..., P, 2] agent-frame points into the world."""
    c, s = np.cos(heading)[..., None], np.sin(heading)[..., None]
    xy = np.asarray(xy)
    world = np.stack([c * xy[..., 0] - s * xy[..., 1], s * xy[..., 0] + c * xy[..., 1]], axis=-1)
    return world + np.asarray(origin)[..., None, :]
