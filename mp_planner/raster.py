"""The top-down scene raster MultiPath reads: road layers and agent boxes, world-aligned.

A raster is ``[C, size, size]`` float32, centred on a point (default: the ego) and aligned
with the world axes: column j grows with world x, row i with world y (highway-env's screen
layout), ``resolution`` metres per pixel. The crop centre is snapped to the pixel grid (at most
half a pixel off) so that road layers, which are rendered once per scenario, and the agent
boxes drawn per scene share one grid.

Channels (:data:`CHANNELS`, in order):

0. ``drivable`` — 1 on a lane's surface;
1. ``centerline_dx``, 2. ``centerline_dy`` — on lane centerlines, the unit travel direction;
3. ``boundary_solid`` — continuous lane lines; 4. ``boundary_dashed`` — striped lane lines;
5. ``road_edge_distance`` — metres from the pixel to the nearest non-drivable pixel, clipped
   at :attr:`RasterConfig.max_edge_distance` (0 off the road);
6. ``speed_limit`` — the lane's speed limit, m/s (the largest where lanes overlap);

and, with :attr:`RasterConfig.right_of_way` (:data:`RIGHT_OF_WAY_CHANNELS`):

7. ``lane_priority`` — on lane centerlines, the lane's highway-env priority (the higher where
   centerlines cross; of two conflicting vehicles the simulator holds the one of lower);
8. ``yield_line`` — 1 across the end of each of :attr:`RoadMap.yield_lanes`;

then R … R + H (R the road channels' count). ``agents_t-H`` … ``agents_t0`` — every valid
agent's oriented box at each history step, oldest first (H + 1 channels; the ego is drawn like
any agent).

Road layers are rendered lazily in square tiles of the global grid and cached, so a 10 km
highway costs only the tiles its scenes touch.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from matplotlib.path import Path
from scipy.ndimage import distance_transform_edt

from mp_planner.geometry import arc_length, interpolate_polyline
from mp_planner.types import Lane, RoadMap, Scene

ROAD_CHANNELS = (
    "drivable",
    "centerline_dx",
    "centerline_dy",
    "boundary_solid",
    "boundary_dashed",
    "road_edge_distance",
    "speed_limit",
)
RIGHT_OF_WAY_CHANNELS = ("lane_priority", "yield_line")
STRIPED, CONTINUOUS, CONTINUOUS_LINE = 1, 2, 3  # highway-env LineType values


def road_channels(right_of_way: bool = False) -> tuple[str, ...]:
    """Names of the road channels (with the right-of-way channels or without)."""
    return ROAD_CHANNELS + (RIGHT_OF_WAY_CHANNELS if right_of_way else ())


def channel_names(history: int, right_of_way: bool = False) -> tuple[str, ...]:
    """Names of the raster's channels for ``history`` past steps (H + 1 agent channels)."""
    agents = (*(f"agents_t-{h}" for h in range(history, 0, -1)), "agents_t0")
    return road_channels(right_of_way) + agents


CHANNELS = channel_names(5)


@dataclass(frozen=True)
class RasterConfig:
    """size: pixels per side; resolution: metres per pixel; tile: road tile side, pixels;
    max_edge_distance: clip of the road-edge distance channel, metres; right_of_way: draw
    :data:`RIGHT_OF_WAY_CHANNELS` too (off: the 7 road channels models before them read)."""

    size: int = 128
    resolution: float = 0.5
    tile: int = 256
    max_edge_distance: float = 10.0
    right_of_way: bool = False

    def __post_init__(self) -> None:
        if self.size < 2 or self.size % 2:
            raise ValueError(f"size must be an even number of pixels >= 2, got {self.size}")
        if not self.resolution > 0:
            raise ValueError(f"resolution must be > 0 m/px, got {self.resolution}")
        if self.tile < 16:
            raise ValueError(f"tile must be >= 16 px, got {self.tile}")


class Rasterizer:
    """Draws scenes of one road map.

    Args:
        road_map: the scenario's static road.
        config: raster size and resolution.
    """

    def __init__(self, road_map: RoadMap, config: RasterConfig | None = None) -> None:
        self.road_map = road_map
        self.config = config or RasterConfig()
        if self.config.right_of_way:
            unknown = [ln.key for ln in road_map.lanes if ln.priority is None]
            if unknown:
                raise ValueError(
                    f"the {road_map.scenario} road map has no priority for lane {unknown[0]} "
                    f"(and {len(unknown) - 1} more): a raster with right_of_way needs them; "
                    "rebuild the dataset (python -m mp_planner.data build) to store them"
                )
        self.channels = road_channels(self.config.right_of_way)
        self._tile = lru_cache(maxsize=64)(self._render_tile)

    def __getstate__(self) -> dict:  # the tile cache stays behind (DataLoader workers pickle)
        return {"road_map": self.road_map, "config": self.config}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["road_map"], state["config"])

    # -- road layers -------------------------------------------------------------------------

    def _render_tile(self, ti: int, tj: int) -> np.ndarray:
        """Road layers [R, tile, tile] of global tile (ti, tj): rows ti·tile…, cols tj·tile…"""
        cfg, res = self.config, self.config.resolution
        pad = int(np.ceil(cfg.max_edge_distance / res)) + 1  # context for the edge distance
        n = cfg.tile + 2 * pad
        row0, col0 = ti * cfg.tile - pad, tj * cfg.tile - pad
        layers = np.zeros((len(self.channels), n, n), dtype=np.float32)
        x0, y0 = col0 * res, row0 * res  # world corner of the padded tile
        cols, rows = np.meshgrid(np.arange(n), np.arange(n))
        centres = np.column_stack(
            [(x0 + (cols.ravel() + 0.5) * res), y0 + (rows.ravel() + 0.5) * res]
        )
        extent = (x0, y0, x0 + n * res, y0 + n * res)
        for lane in self.road_map.lanes:
            polygon = _lane_polygon(lane, extent)
            if polygon is None:
                continue
            inside = Path(polygon).contains_points(centres).reshape(n, n)
            layers[0][inside] = 1.0
            layers[6][inside] = np.maximum(layers[6][inside], lane.speed_limit)
            self._draw_polyline(layers[1:3], lane.centerline, row0, col0, extent, direction=True)
            for boundary, kind in zip(
                (lane.left_boundary, lane.right_boundary), lane.line_types, strict=True
            ):
                channel = {STRIPED: 4, CONTINUOUS: 3, CONTINUOUS_LINE: 3}.get(int(kind))
                if channel is not None:
                    self._draw_polyline(layers[channel : channel + 1], boundary, row0, col0, extent)
        edge = distance_transform_edt(layers[0] > 0) * res
        layers[5] = np.minimum(edge, cfg.max_edge_distance)
        if cfg.right_of_way:
            self._draw_right_of_way(layers[len(ROAD_CHANNELS) :], row0, col0, extent)
        return layers[:, pad:-pad, pad:-pad].copy()

    def _draw_right_of_way(
        self, out: np.ndarray, row0: int, col0: int, extent: tuple[float, float, float, float]
    ) -> None:
        """``lane_priority`` and ``yield_line`` into ``out`` [2, n, n]; lanes of higher
        priority are drawn last, so they win where centerlines cross."""
        for lane in sorted(self.road_map.lanes, key=lambda ln: ln.priority):
            self._draw_polyline(out[0:1], lane.centerline, row0, col0, extent, value=lane.priority)
        for key in self.road_map.yield_lanes:
            lane = self.road_map.lane(key)
            line = np.stack([lane.left_boundary[-1], lane.right_boundary[-1]])
            self._draw_polyline(out[1:2], line, row0, col0, extent)

    def _draw_polyline(
        self,
        out: np.ndarray,
        polyline: np.ndarray,
        row0: int,
        col0: int,
        extent: tuple[float, float, float, float],
        direction: bool = False,
        value: float = 1.0,
    ) -> None:
        """Marks the pixels of ``polyline`` in ``out`` [1, n, n] with ``value`` (or its unit
        direction in ``out`` [2, n, n]), sampled every quarter pixel on the segments that reach
        ``extent`` (x0, y0, x1, y1)."""
        res = self.config.resolution
        a, b = polyline[:-1], polyline[1:]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        near = (hi[:, 0] >= extent[0]) & (lo[:, 0] <= extent[2])
        near &= (hi[:, 1] >= extent[1]) & (lo[:, 1] <= extent[3])
        if not near.any():
            return
        s_vertex = arc_length(polyline)
        step = 0.25 * res
        s = np.concatenate(
            [np.arange(s_vertex[i], s_vertex[i + 1], step) for i in np.flatnonzero(near)]
            + [s_vertex[np.flatnonzero(near) + 1]]
        )
        xy, heading = interpolate_polyline(polyline, s)
        r = np.floor(xy[:, 1] / res).astype(int) - row0
        c = np.floor(xy[:, 0] / res).astype(int) - col0
        n = out.shape[-1]
        keep = (r >= 0) & (r < n) & (c >= 0) & (c < n)
        if direction:
            out[0, r[keep], c[keep]] = np.cos(heading[keep])
            out[1, r[keep], c[keep]] = np.sin(heading[keep])
        else:
            out[0, r[keep], c[keep]] = value

    def road_layers(self, row0: int, col0: int) -> np.ndarray:
        """Road layers [R, size, size] of the global pixel window starting at (row0, col0)."""
        size, tile = self.config.size, self.config.tile
        out = np.zeros((len(self.channels), size, size), dtype=np.float32)
        for ti in range(row0 // tile, (row0 + size - 1) // tile + 1):
            for tj in range(col0 // tile, (col0 + size - 1) // tile + 1):
                block = self._tile(ti, tj)
                r_lo, r_hi = max(row0, ti * tile), min(row0 + size, (ti + 1) * tile)
                c_lo, c_hi = max(col0, tj * tile), min(col0 + size, (tj + 1) * tile)
                out[:, r_lo - row0 : r_hi - row0, c_lo - col0 : c_hi - col0] = block[
                    :, r_lo - ti * tile : r_hi - ti * tile, c_lo - tj * tile : c_hi - tj * tile
                ]
        return out

    # -- scenes ------------------------------------------------------------------------------

    def window(self, centre: np.ndarray) -> tuple[int, int]:
        """Global (row0, col0) of the raster centred on world point ``centre`` [2]."""
        res, half = self.config.resolution, self.config.size // 2
        return int(np.rint(centre[1] / res)) - half, int(np.rint(centre[0] / res)) - half

    def render(self, scene: Scene, centre: np.ndarray | None = None) -> np.ndarray:
        """The raster [R + H + 1, size, size] of ``scene`` centred on ``centre`` (world, m;
        default: the ego's current position)."""
        if centre is None:
            centre = scene.current_xy[scene.ego_index]
        return self.render_arrays(
            scene.xy, scene.heading, scene.length, scene.width, scene.valid, centre
        )

    def render_arrays(
        self,
        xy: np.ndarray,
        heading: np.ndarray,
        length: np.ndarray,
        width: np.ndarray,
        valid: np.ndarray,
        centre: np.ndarray,
    ) -> np.ndarray:
        """The raster of agents given as arrays (see :func:`draw_boxes`), centred on
        ``centre`` [2] (world, metres)."""
        row0, col0 = self.window(np.asarray(centre, dtype=float))
        road = self.road_layers(row0, col0)
        agents = draw_boxes(xy, heading, length, width, valid, row0, col0, self.config)
        return np.concatenate([road, agents])


def _lane_polygon(lane: Lane, extent: tuple[float, float, float, float]) -> np.ndarray | None:
    """The lane surface between its boundaries, cut to the vertices whose segments reach
    ``extent`` (x0, y0, x1, y1), as a closed polygon [P, 2]; None when it misses the extent."""
    left, right = lane.left_boundary, lane.right_boundary
    if len(left) != len(right):  # boundaries not sampled alike: the whole lane
        return np.concatenate([left, right[::-1]])
    pts = np.stack([left[:-1], left[1:], right[:-1], right[1:]])  # [4, P-1, 2] per segment
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    near = (hi[:, 0] >= extent[0]) & (lo[:, 0] <= extent[2])
    near &= (hi[:, 1] >= extent[1]) & (lo[:, 1] <= extent[3])
    if not near.any():
        return None
    idx = np.flatnonzero(near)
    first, last = idx[0], idx[-1] + 1  # vertices first..last span every near segment
    return np.concatenate([left[first : last + 1], right[first : last + 1][::-1]])


def draw_boxes(
    xy: np.ndarray,
    heading: np.ndarray,
    length: np.ndarray,
    width: np.ndarray,
    valid: np.ndarray,
    row0: int,
    col0: int,
    config: RasterConfig,
) -> np.ndarray:
    """Oriented boxes of A agents at S steps on the window at (row0, col0): [S, size, size].

    Args:
        xy: [A, S, 2] centres, metres; heading: [A, S] radians; length, width: [A] metres;
        valid: [A, S] which boxes to draw.

    A pixel is inside a box when its centre is. Vectorized over agents, steps and pixels: each
    box tests a fixed window of pixels around its centre.
    """
    res, size = config.resolution, config.size
    a_idx, s_idx = np.nonzero(valid)
    out = np.zeros((xy.shape[1], size, size), dtype=np.float32)
    if len(a_idx) == 0:
        return out
    half_diag = 0.5 * float(np.hypot(np.max(length), np.max(width)))
    w = int(np.ceil(2 * half_diag / res)) + 2
    centre = xy[a_idx, s_idx]  # [B, 2]
    c_c = np.floor(centre[:, 0] / res).astype(int) - col0 - w // 2
    r_c = np.floor(centre[:, 1] / res).astype(int) - row0 - w // 2
    offsets = np.arange(w)
    rows = r_c[:, None, None] + offsets[None, :, None]  # [B, w, 1]
    cols = c_c[:, None, None] + offsets[None, None, :]  # [B, 1, w]
    px = (col0 + cols + 0.5) * res - centre[:, 0, None, None]
    py = (row0 + rows + 0.5) * res - centre[:, 1, None, None]
    c, s = (
        np.cos(heading[a_idx, s_idx])[:, None, None],
        np.sin(heading[a_idx, s_idx])[:, None, None],
    )
    along, across = c * px + s * py, -s * px + c * py
    inside = (np.abs(along) <= 0.5 * length[a_idx, None, None]) & (
        np.abs(across) <= 0.5 * width[a_idx, None, None]
    )
    rows, cols = np.broadcast_to(rows, inside.shape), np.broadcast_to(cols, inside.shape)
    inside &= (rows >= 0) & (rows < size) & (cols >= 0) & (cols < size)
    steps = np.broadcast_to(s_idx[:, None, None], inside.shape)
    out[steps[inside], rows[inside], cols[inside]] = 1.0
    return out
