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
    a, unit, seg_len, cum = polyline_segments(polyline)
    s, d, best = _project_points(np.ascontiguousarray(pts.reshape(-1, 2)), a, unit, seg_len, cum)
    heading = np.arctan2(unit[best, 1], unit[best, 0])
    shape = pts.shape[:-1]
    return s.reshape(shape), d.reshape(shape), heading.reshape(shape)


def polyline_segments(polyline: np.ndarray):
    """(start [S, 2], unit direction [S, 2], length [S], arc length at the vertices [S + 1])
    of a polyline's S segments, contiguous: what the compiled projection reads."""
    polyline = np.asarray(polyline, dtype=float)
    seg = np.diff(polyline, axis=0)  # [S, 2]
    seg_len = np.linalg.norm(seg, axis=-1)  # [S]
    if len(seg) == 0 or not (seg_len > 0).all():
        raise ValueError("polyline needs >= 2 vertices and no repeated consecutive vertex")
    unit = seg / seg_len[:, None]
    return np.ascontiguousarray(polyline[:-1]), unit, seg_len, arc_length(polyline)


@njit(cache=True, inline="always")
def _clip(x, high):
    """numpy.clip(x, 0, high) as its ufunc does it: NaN stays, −0 clips to +0."""
    low = x if np.isnan(x) or x > 0.0 else 0.0
    return low if np.isnan(low) or low < high else high


@njit(cache=True, error_model="numpy")
def project_point(px, py, a, unit, seg_len, cum):
    """(s, d, segment) of point (px, py) on the polyline of :func:`polyline_segments`, as
    :func:`project_to_polyline` defines them: the nearest segment (the first of equals, a NaN
    distance wins as in numpy's argmin), the point's coordinate along it clipped to it except
    on the extensions before the first and past the last. Each value is the same float as
    the vectorized numpy expressions this replaced: the projection a + clip(along)·unit, the
    squared distance dx² + dy², s = cum[j] + offset, d = u_x·r_y − u_y·r_x."""
    s_count = a.shape[0]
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
    rx, ry = px - a[pick, 0], py - a[pick, 1]
    along = rx * unit[pick, 0] + ry * unit[pick, 1]
    offset = _clip(along, seg_len[pick])
    if pick == 0 and (px - a[0, 0]) * unit[0, 0] + (py - a[0, 1]) * unit[0, 1] < 0:
        offset = along  # nearest the start and behind it: extend back
    last = s_count - 1
    if pick == last:
        beyond = (px - a[last, 0]) * unit[last, 0] + (py - a[last, 1]) * unit[last, 1]
        if beyond > seg_len[last]:
            offset = along  # past the end: extend on
    d = unit[pick, 0] * ry - unit[pick, 1] * rx
    return cum[pick] + offset, d, pick


@njit(cache=True, error_model="numpy")
def _project_points(points, a, unit, seg_len, cum):
    """:func:`project_point` of each of ``points`` [Q, 2]: s [Q], d [Q], segment [Q]."""
    count = points.shape[0]
    s, d, best = np.empty(count), np.empty(count), np.zeros(count, np.int64)
    for q in range(count):
        s[q], d[q], best[q] = project_point(points[q, 0], points[q, 1], a, unit, seg_len, cum)
    return s, d, best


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
    cum = np.ascontiguousarray(cum, dtype=float)
    if not _increasing(cum):  # drop each vertex that repeats the one before it
        keep = np.concatenate([[True], np.diff(cum) > 0])
        polyline, cum = polyline[keep], cum[keep]
    if len(polyline) < 2:
        raise ValueError(f"a polyline needs two distinct vertices to interpolate, got {polyline}")
    s_arr = np.asarray(s, dtype=float)
    xy, heading = _interpolate(
        np.ascontiguousarray(polyline),
        cum,
        np.ascontiguousarray(s_arr).reshape(-1),
    )
    return xy.reshape(*s_arr.shape, 2), heading.reshape(s_arr.shape)[()]


@njit(cache=True)
def _increasing(cum):
    """Does every vertex's arc length exceed the one before it (no repeated vertex)?"""
    for i in range(cum.shape[0] - 1):  # noqa: SIM110 (a loop numba compiles; it stops early)
        if not cum[i + 1] > cum[i]:
            return False
    return True


@njit(cache=True, error_model="numpy")
def _interpolate(polyline, cum, s):
    """:func:`interpolate_polyline` on distinct vertices, s [Q] -> xy [Q, 2], heading [Q]: each
    value the same float as the vectorized numpy it replaced (clip to [0, cum[-1]], the
    segment searchsorted(side="right") − 1 clipped to the last, a NaN arc length on the last
    segment as numpy's sort puts it, xy = a + frac·(b − a), heading = arctan2 of b − a)."""
    count, last = s.shape[0], polyline.shape[0] - 2
    xy, heading = np.empty((count, 2)), np.empty(count)
    for q in range(count):
        sq = _clip(s[q], cum[-1])
        if np.isnan(sq):
            i = last
        else:
            lo, hi = 0, cum.shape[0]  # the first index whose cum exceeds sq
            while lo < hi:
                mid = (lo + hi) // 2
                if cum[mid] <= sq:
                    lo = mid + 1
                else:
                    hi = mid
            i = min(max(lo - 1, 0), last)
        seg_x = polyline[i + 1, 0] - polyline[i, 0]
        seg_y = polyline[i + 1, 1] - polyline[i, 1]
        frac = (sq - cum[i]) / (cum[i + 1] - cum[i])
        xy[q, 0] = polyline[i, 0] + frac * seg_x
        xy[q, 1] = polyline[i, 1] + frac * seg_y
        heading[q] = np.arctan2(seg_y, seg_x)
    return xy, heading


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
