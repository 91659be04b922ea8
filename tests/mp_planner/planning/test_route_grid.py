"""The route grid's compiled lookups: the same floats as their array form."""

from __future__ import annotations

import numpy as np
import pytest

import envs
from mp_planner.geometry import interpolate_polyline, project_to_polyline
from mp_planner.planning.route_grid import GRID_AHEAD, GRID_SPACING, route_grid


def _grid_on_arrays(grid, xy):
    """(nearest s, nearest |d|, arc s) of points [Q, 2] with every vertex projected at once
    and the lookups written on arrays, as before they were compiled."""
    ny, nx = grid.s.shape
    jy, jx = np.divmod(np.arange(nx * ny), nx)
    vertices = np.column_stack([grid.origin[0] + GRID_SPACING * jx,
                                grid.origin[1] + GRID_SPACING * jy])  # fmt: skip
    s_v, d_v, _ = project_to_polyline(grid.points, vertices)
    s_grid, d_grid = (s_v + grid.start).reshape(ny, nx), d_v.reshape(ny, nx)
    f = (xy - grid.origin) / GRID_SPACING
    i = np.rint(f).astype(int)
    inside = (i[:, 0] >= 0) & (i[:, 0] < nx) & (i[:, 1] >= 0) & (i[:, 1] < ny)
    ix, iy = np.clip(i[:, 0], 0, nx - 1), np.clip(i[:, 1], 0, ny - 1)
    near_s, near_d = s_grid[iy, ix], np.where(inside, np.abs(d_grid[iy, ix]), np.inf)
    i = np.floor(f).astype(int)
    t = f - i
    ok = (i[:, 0] >= 0) & (i[:, 0] < nx - 1) & (i[:, 1] >= 0) & (i[:, 1] < ny - 1)
    ix, iy = np.clip(i[:, 0], 0, nx - 2), np.clip(i[:, 1], 0, ny - 2)
    s4 = s_grid[np.stack([iy, iy, iy + 1, iy + 1]), np.stack([ix, ix + 1, ix, ix + 1])]
    ok &= s4.max(axis=0) - s4.min(axis=0) < 4.0 * GRID_SPACING
    tx, ty = t[:, 0], t[:, 1]
    arc = (1 - tx) * (s4[0] * (1 - ty) + s4[2] * ty) + tx * (s4[1] * (1 - ty) + s4[3] * ty)
    arc[~ok] = project_to_polyline(grid.points, xy[~ok])[0] + grid.start
    return near_s, near_d, arc


@pytest.mark.parametrize("seed", range(6))
def test_the_compiled_lookups_give_the_same_floats_as_their_array_form(seed):
    """Closed-loop episodes are committed to the last bit, so the lazily projected, compiled
    lookups must equal the eager array form exactly: points around the intersection's left
    turn, some on grid vertices, some off the grid."""
    env = envs.make("intersection")
    _, info = env.reset(seed=0)
    env.close()
    route = info["scene"].route
    rng = np.random.default_rng(seed)
    grid = route_grid(route, 60.0, 140.0)
    xy = interpolate_polyline(route.points, rng.uniform(50.0, 150.0, 300))[0]
    xy = xy + rng.normal(0.0, 8.0, xy.shape)
    xy[:20] = grid.origin + GRID_SPACING * rng.integers(-3, 40, (20, 2))  # on vertices
    xy[20:30] += rng.choice([-1.0, 1.0], (10, 2)) * 200.0  # off the grid
    got = (*grid.nearest(xy), grid.arc(xy))
    for g, w in zip(got, _grid_on_arrays(grid, xy), strict=True):
        np.testing.assert_array_equal(g, w)


def test_the_grid_is_cached_per_route_and_rebuilt_when_its_window_is_left():
    env = envs.make("intersection")
    _, info = env.reset(seed=0)
    env.close()
    route = info["scene"].route
    grid = route_grid(route, 60.0, 140.0)  # from 10 m behind to 150 m ahead (the route's end)
    assert grid.start == 50.0 and grid.end == route.length
    assert route_grid(route, 70.0, 1e3) is grid  # inside its window: the same grid
    behind = route_grid(route, 20.0, 80.0)
    assert behind is not grid and behind.start == 10.0
    assert behind.end == min(80.0 + GRID_AHEAD, route.length)
    assert route_grid(route, 20.0, 80.0) is behind
