"""A route's Frenet grid: arc length s and offset d at the vertices of a 2 m grid around it.

The occupancy asks, for thousands of box corners and mode means a step, where they lie along
the ego's route. Projecting each onto the route's polyline costs a pass over its segments; the
grid projects a vertex once, when a lookup first needs it, and reads s bilinearly between
four vertices (exactly, by projection, off the grid and across a curve's medial axis, where s
jumps). One grid is cached per route and rebuilt ahead when the arc lengths asked for leave
its window. The lookups run compiled (numba) and give the same floats as their array form.
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass

import numpy as np
from numba import njit

from mp_planner.geometry import (
    distinct_vertex_mask,
    interpolate_polyline,
    polyline_segments,
    project_point,
)
from mp_planner.types import Route

GRID_SPACING = 2.0  # m between the Frenet grid's vertices
GRID_PAD = 50.0  # m the grid reaches beyond its window's bounding box (wider reach: exact)
GRID_AHEAD = 150.0  # m a rebuilt grid covers beyond the arc lengths asked for


@dataclass(frozen=True, eq=False)
class RouteGrid:
    """Route arc length ``s`` and offset ``d`` [ny, nx] at grid vertices ``origin`` +
    spacing · (ix, iy), projected onto the route's window ``points`` [P, 2] (from ``start``;
    ``segments``: its :func:`~mp_planner.geometry.polyline_segments`). NaN at a vertex not
    projected yet: the boxes of one step touch a few hundred of the grid's thousands of
    vertices."""

    points: np.ndarray
    start: float
    end: float
    origin: np.ndarray
    s: np.ndarray
    d: np.ndarray
    segments: tuple

    @property
    def cum(self) -> np.ndarray:
        """[P] the window's own arc length at its vertices, m."""
        return self.segments[3]

    def nearest(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(s, |d|) [...] of the nearest vertex to each point [..., 2]; |d| = inf off the grid."""
        flat = np.ascontiguousarray(xy, dtype=float).reshape(-1, 2)
        s, d = _grid_nearest(flat, self.origin, self.s, self.d, *self.segments, self.start)
        return s.reshape(xy.shape[:-1]), d.reshape(xy.shape[:-1])

    def arc(self, xy: np.ndarray) -> np.ndarray:
        """Route arc length s [...] of points [..., 2]: bilinear inside the grid, exact off it
        (and across the medial axis of a curve, where s jumps)."""
        flat = np.ascontiguousarray(xy, dtype=float).reshape(-1, 2)
        s = _grid_arc(flat, self.origin, self.s, self.d, *self.segments, self.start)
        return s.reshape(xy.shape[:-1])


@njit(cache=True, inline="always")
def _vertex(iy, ix, origin, s_grid, d_grid, a, unit, seg_len, cum, start):
    """s at vertex (iy, ix), projecting it first if it is not yet."""
    if np.isnan(s_grid[iy, ix]):
        x, y = origin[0] + GRID_SPACING * ix, origin[1] + GRID_SPACING * iy
        s, d, _ = project_point(x, y, a, unit, seg_len, cum)
        s_grid[iy, ix], d_grid[iy, ix] = s + start, d
    return s_grid[iy, ix]


@njit(cache=True, error_model="numpy")
def _grid_nearest(xy, origin, s_grid, d_grid, a, unit, seg_len, cum, start):
    """:meth:`RouteGrid.nearest` of points [Q, 2]: s [Q], |d| [Q]."""
    ny, nx = s_grid.shape
    s, d = np.empty(xy.shape[0]), np.empty(xy.shape[0])
    for q in range(xy.shape[0]):
        ix = int(np.rint((xy[q, 0] - origin[0]) / GRID_SPACING))
        iy = int(np.rint((xy[q, 1] - origin[1]) / GRID_SPACING))
        inside = 0 <= ix < nx and 0 <= iy < ny
        ix, iy = min(max(ix, 0), nx - 1), min(max(iy, 0), ny - 1)
        s[q] = _vertex(iy, ix, origin, s_grid, d_grid, a, unit, seg_len, cum, start)
        d[q] = abs(d_grid[iy, ix]) if inside else np.inf
    return s, d


@njit(cache=True, error_model="numpy")
def _grid_arc(xy, origin, s_grid, d_grid, a, unit, seg_len, cum, start):
    """:meth:`RouteGrid.arc` of points [Q, 2]: s [Q]."""
    ny, nx = s_grid.shape[0] - 1, s_grid.shape[1] - 1
    out = np.empty(xy.shape[0])
    for q in range(xy.shape[0]):
        fx = (xy[q, 0] - origin[0]) / GRID_SPACING
        fy = (xy[q, 1] - origin[1]) / GRID_SPACING
        ix, iy = int(np.floor(fx)), int(np.floor(fy))
        tx, ty = fx - ix, fy - iy
        ok = 0 <= ix < nx and 0 <= iy < ny
        ix, iy = min(max(ix, 0), nx - 1), min(max(iy, 0), ny - 1)
        s00 = _vertex(iy, ix, origin, s_grid, d_grid, a, unit, seg_len, cum, start)
        s01 = _vertex(iy, ix + 1, origin, s_grid, d_grid, a, unit, seg_len, cum, start)
        s10 = _vertex(iy + 1, ix, origin, s_grid, d_grid, a, unit, seg_len, cum, start)
        s11 = _vertex(iy + 1, ix + 1, origin, s_grid, d_grid, a, unit, seg_len, cum, start)
        span = max(max(s00, s01), max(s10, s11)) - min(min(s00, s01), min(s10, s11))
        if ok and span < 4.0 * GRID_SPACING:
            out[q] = (1 - tx) * (s00 * (1 - ty) + s10 * ty) + tx * (s01 * (1 - ty) + s11 * ty)
        else:  # off the grid, or across the medial axis of a curve: exact
            out[q] = project_point(xy[q, 0], xy[q, 1], a, unit, seg_len, cum)[0] + start
    return out


_CACHE: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def route_grid(route: Route, lo: float, hi: float) -> RouteGrid:
    """The route's Frenet grid covering arc lengths [lo, hi], cached per route."""
    lo, hi = max(lo, 0.0), min(hi, route.length)
    grid = _CACHE.get(route)
    if grid is not None and grid.start <= lo and hi <= grid.end:
        return grid
    lo, hi = max(lo - 10.0, 0.0), min(hi + GRID_AHEAD, route.length)
    inner = route.points[(route.arc_length > lo) & (route.arc_length < hi)]
    ends, _ = interpolate_polyline(route.points, np.array([lo, hi]), route.arc_length)
    points = np.concatenate([ends[:1], inner, ends[1:]])
    points = points[distinct_vertex_mask(points)]
    origin = points.min(axis=0) - GRID_PAD
    nx, ny = np.ceil((points.max(axis=0) + GRID_PAD - origin) / GRID_SPACING).astype(int) + 1
    unknown = np.full((ny, nx), np.nan)
    segments = polyline_segments(points)
    grid = RouteGrid(points, lo, hi, origin, unknown, unknown.copy(), segments)
    _CACHE[route] = grid
    return grid
