"""Time to collision under constant velocity between oriented boxes."""

from __future__ import annotations

import numpy as np


def _corners(xy: np.ndarray, heading: np.ndarray, length: np.ndarray, width: np.ndarray):
    """Corners [..., 4, 2] of boxes centred at ``xy`` [..., 2]."""
    c, s = np.cos(heading), np.sin(heading)
    fwd = np.stack([c, s], axis=-1) * (length / 2)[..., None]
    left = np.stack([-s, c], axis=-1) * (width / 2)[..., None]
    signs = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]], dtype=float)
    return xy[..., None, :] + signs[:, :1] * fwd[..., None, :] + signs[:, 1:] * left[..., None, :]


def boxes_overlap(
    xy_a: np.ndarray, heading_a, length_a, width_a, xy_b: np.ndarray, heading_b, length_b, width_b
) -> np.ndarray:
    """Whether oriented boxes a and b overlap (separating axis test), elementwise over [...]."""
    ca = _corners(
        np.asarray(xy_a, float),
        np.asarray(heading_a, float),
        np.asarray(length_a, float),
        np.asarray(width_a, float),
    )
    cb = _corners(
        np.asarray(xy_b, float),
        np.asarray(heading_b, float),
        np.asarray(length_b, float),
        np.asarray(width_b, float),
    )
    overlap = np.ones(np.broadcast_shapes(ca.shape[:-2], cb.shape[:-2]), dtype=bool)
    for heading in (np.asarray(heading_a, float), np.asarray(heading_b, float)):
        for angle in (heading, heading + np.pi / 2):
            axis = np.stack([np.cos(angle), np.sin(angle)], axis=-1)[..., None, :]
            pa = np.sum(ca * axis, axis=-1)
            pb = np.sum(cb * axis, axis=-1)
            separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
            overlap &= ~separated
    return overlap


def time_to_collision(
    ego_xy: np.ndarray,
    ego_heading: float,
    ego_speed: float,
    others_xy: np.ndarray,
    others_heading: np.ndarray,
    others_speed: np.ndarray,
    length: float = 5.0,
    width: float = 2.0,
    horizon: float = 10.0,
    resolution: float = 0.01,
) -> float:
    """Seconds until the ego's box first overlaps another's, all at constant velocity.

    Boxes move along their headings at their speeds. Sampled every 0.1 s up to ``horizon``,
    then refined by bisection to ``resolution`` seconds.

    Args:
        ego_xy: [2] metres; ego_heading: rad; ego_speed: m/s.
        others_xy: [M, 2]; others_heading: [M]; others_speed: [M].
        length, width: of every box, metres.

    Returns:
        TTC in seconds; 0 when already overlapping; ``inf`` when no overlap within ``horizon``.
    """
    others_xy = np.asarray(others_xy, float).reshape(-1, 2)
    if len(others_xy) == 0:
        return float("inf")
    ego_v = ego_speed * np.array([np.cos(ego_heading), np.sin(ego_heading)])
    oth_v = np.asarray(others_speed, float)[:, None] * np.stack(
        [np.cos(others_heading), np.sin(others_heading)], axis=-1
    )

    def hit(t: np.ndarray) -> np.ndarray:  # t [S] -> [S] any overlap
        e = np.asarray(ego_xy, float) + t[:, None] * ego_v  # [S, 2]
        o = others_xy[None] + t[:, None, None] * oth_v[None]  # [S, M, 2]
        return boxes_overlap(
            e[:, None],
            ego_heading,
            length,
            width,
            o,
            np.asarray(others_heading)[None],
            length,
            width,
        ).any(axis=1)

    times = np.arange(0.0, horizon + 1e-9, 0.1)
    hits = hit(times)
    if not hits.any():
        return float("inf")
    k = int(np.argmax(hits))
    if k == 0:
        return 0.0
    lo, hi = times[k - 1], times[k]
    while hi - lo > resolution:
        mid = 0.5 * (lo + hi)
        if hit(np.array([mid]))[0]:
            hi = mid
        else:
            lo = mid
    return float(hi)
