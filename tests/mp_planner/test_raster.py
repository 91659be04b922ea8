from __future__ import annotations

import numpy as np
import pytest

from mp_planner.raster import (
    CHANNELS,
    ROAD_CHANNELS,
    RasterConfig,
    Rasterizer,
    channel_names,
    draw_boxes,
)
from mp_planner.types import Lane, RoadMap
from tests.mp_planner.planning.synthetic import straight_scene

RES = 0.5


def _road() -> RoadMap:
    """One lane along +x, 4 m wide: solid line at y = -2, striped at y = +2, 20 m/s."""
    x = np.array([0.0, 200.0])
    lane = Lane(
        key=("a", "b", 0),
        centerline=np.column_stack([x, [0.0, 0.0]]),
        left_boundary=np.column_stack([x, [-2.0, -2.0]]),
        right_boundary=np.column_stack([x, [2.0, 2.0]]),
        line_types=(2, 1),
        width=4.0,
        speed_limit=20.0,
    )
    return RoadMap("test", (lane,))


def _row(y: float, row0: int) -> int:
    return int(np.floor(y / RES)) - row0


def test_channel_list_is_documented_order():
    assert CHANNELS[:3] == ("drivable", "centerline_dx", "centerline_dy")
    assert CHANNELS[-1] == "agents_t0" and CHANNELS[7] == "agents_t-5"
    assert len(channel_names(2)) == 7 + 3
    assert channel_names(2, right_of_way=True)[7:9] == ("lane_priority", "yield_line")


def test_road_channels_are_where_the_docs_say():
    raster = Rasterizer(_road(), RasterConfig(size=64, resolution=RES))
    row0, col0 = raster.window(np.array([50.0, 0.0]))
    road = raster.road_layers(row0, col0)
    col = 32
    drivable_rows = np.flatnonzero(road[0][:, col])
    assert drivable_rows.tolist() == list(range(_row(-2.0, row0), _row(2.0, row0)))  # 8 rows
    assert road[1, _row(0.0, row0), col] == pytest.approx(1.0)  # travel direction +x
    assert road[2, _row(0.0, row0), col] == pytest.approx(0.0)
    assert road[3, _row(-2.0, row0), col] == 1.0 and road[3, _row(2.0, row0), col] == 0.0
    assert road[4, _row(2.0, row0), col] == 1.0 and road[4, _row(-2.0, row0), col] == 0.0
    assert set(np.unique(road[6][:, col])) == {0.0, 20.0}
    edge = road[5][:, col]
    assert edge.max() == pytest.approx(2.0) and edge[_row(-1.75, row0)] == pytest.approx(0.5)
    assert edge[_row(3.0, row0)] == 0.0  # off the road


def _straight(key, start, end, priority) -> Lane:
    """A 4 m lane from ``start`` to ``end``."""
    a, b = np.asarray(start, float), np.asarray(end, float)
    normal = np.array([-(b - a)[1], (b - a)[0]]) / np.linalg.norm(b - a)
    centre = np.stack([a, b])
    return Lane(key, centre, centre - 2 * normal, centre + 2 * normal, (0, 0), 4.0, 10.0,
                priority=priority)  # fmt: skip


def _crossing(minor: int | None = 1) -> RoadMap:
    """A major road along x (priority 3) and a minor approach from -y that ends 5 m short of
    it at node j, then crosses it (priority ``minor``)."""
    return RoadMap(
        "crossing",
        (
            _straight(("w", "e", 0), (0.0, 0.0), (100.0, 0.0), 3),
            _straight(("s", "j", 0), (50.0, -50.0), (50.0, -5.0), minor),
            _straight(("j", "n", 0), (50.0, -5.0), (50.0, 50.0), minor),
        ),
    )


def test_the_approach_into_a_road_of_higher_priority_ends_at_a_yield_line():
    assert _crossing().yield_lanes == (("s", "j", 0),)
    assert _crossing(minor=3).yield_lanes == ()  # equal priority: nobody yields by lane
    assert _crossing(minor=None).yield_lanes == ()  # unknown


def test_right_of_way_channels_are_where_the_docs_say():
    config = RasterConfig(size=64, resolution=RES, right_of_way=True)
    raster = Rasterizer(_crossing(), config)
    assert raster.channels[-2:] == ("lane_priority", "yield_line")
    row0, col0 = raster.window(np.array([50.0, 0.0]))
    road = raster.road_layers(row0, col0)
    assert road.shape == (9, 64, 64)
    priority, line = road[7], road[8]
    col_x = lambda x: int(np.floor(x / RES)) - col0  # noqa: E731
    assert priority[_row(0.0, row0), col_x(40.0)] == 3.0  # the major road's centerline
    assert priority[_row(-10.0, row0), col_x(50.0)] == 1.0  # the approach's
    assert priority[_row(0.0, row0), col_x(50.0)] == 3.0  # the higher wins at the crossing
    assert priority[_row(-10.0, row0), col_x(45.0)] == 0.0  # off every centerline
    rows, cols = np.nonzero(line)
    assert set(rows) == {_row(-5.0, row0)}  # across the approach's end, 4 m wide
    assert cols.min() == col_x(48.0) and cols.max() == col_x(52.0)
    plain = Rasterizer(_crossing(), RasterConfig(size=64, resolution=RES))
    np.testing.assert_array_equal(plain.road_layers(row0, col0), road[: len(ROAD_CHANNELS)])


def test_right_of_way_needs_every_lanes_priority():
    with pytest.raises(ValueError, match=r"no priority for lane \('a', 'b', 0\)"):
        Rasterizer(_road(), RasterConfig(size=64, resolution=RES, right_of_way=True))


def test_tiles_do_not_show():
    small = Rasterizer(_road(), RasterConfig(size=64, resolution=RES, tile=16))
    big = Rasterizer(_road(), RasterConfig(size=64, resolution=RES, tile=512))
    for centre in ([3.0, 1.0], [77.3, -4.2]):
        window = small.window(np.array(centre))
        np.testing.assert_array_equal(small.road_layers(*window), big.road_layers(*window))


@pytest.mark.parametrize("heading, rows, cols", [(0.0, 4, 10), (np.pi / 2, 10, 4)])
def test_a_box_at_a_known_pose_covers_the_expected_pixels(heading, rows, cols):
    config = RasterConfig(size=64, resolution=RES)
    centre = np.array([10.0, 20.0])  # on a pixel corner: the 5 x 2 m box covers whole pixels
    row0, col0 = int(20.0 / RES) - 32, int(10.0 / RES) - 32
    out = draw_boxes(
        centre[None, None],
        np.array([[heading]]),
        np.array([5.0]),
        np.array([2.0]),
        np.ones((1, 1), bool),
        row0,
        col0,
        config,
    )[0]
    r, c = np.nonzero(out)
    assert out.sum() == rows * cols
    assert (r.max() - r.min() + 1, c.max() - c.min() + 1) == (rows, cols)
    assert r.mean() + 0.5 == pytest.approx(32.0) and c.mean() + 0.5 == pytest.approx(32.0)


def test_scene_render_puts_each_history_step_in_its_channel():
    scene = straight_scene(speed=10.0)
    xy = scene.xy.copy()
    xy[0, :, 0] = 50.0 + 2.0 * np.arange(6)  # the ego moves 2 m per step
    scene = scene.__class__(**{**scene.__dict__, "xy": xy})
    raster = Rasterizer(_road(), RasterConfig(size=64, resolution=RES))
    image = raster.render(scene)
    assert image.shape == (len(CHANNELS), 64, 64)
    _, col0 = raster.window(scene.current_xy[0])
    for step in range(6):
        cols = np.flatnonzero(image[7 + step].any(axis=0))
        centre_x = (col0 + cols.mean() + 0.5) * RES
        assert centre_x == pytest.approx(xy[0, step, 0], abs=RES)
    assert image[-1, 32, 32] == 1.0  # the ego now, at the raster centre


def test_bad_config_names_the_value():
    with pytest.raises(ValueError, match="size must be an even"):
        RasterConfig(size=127)
    with pytest.raises(ValueError, match="resolution must be > 0"):
        RasterConfig(resolution=0.0)


# --- properties (hypothesis): random boxes, coincident agents, boxes off the window ---
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

PROP = RasterConfig(size=64, resolution=RES)  # a 32 m window at (row0, col0) = (0, 0)


def _box(x, y, heading, length, width):
    return (
        np.array([[[x, y]]]),
        np.array([[heading]]),
        np.array([length]),
        np.array([width]),
        np.ones((1, 1), bool),
    )


inside = st.floats(10.0, 22.0)  # centres that keep any box below on the 32 m window
lengths, widths = st.floats(1.0, 8.0), st.floats(0.5, 3.0)


@given(x=inside, y=inside, heading=st.floats(-7.0, 7.0), length=lengths, width=widths)
def test_a_box_covers_its_area_in_pixels(x, y, heading, length, width):
    image = draw_boxes(*_box(x, y, heading, length, width), 0, 0, PROP)[0]
    area_px = length * width / RES**2
    perimeter_px = 2 * (length + width) / RES
    assert abs(image.sum() - area_px) <= perimeter_px + 4  # pixel centres inside the box
    assert set(np.unique(image)) <= {0.0, 1.0}


def _on_edge(x, y, heading, length, width, tol=1e-6):
    """[64, 64] pixels whose centre lies on the box's outline (within ``tol`` m): where
    rounding may put a pixel on either side."""
    centres = (np.arange(64) + 0.5) * RES
    px, py = centres[None, :] - x, centres[:, None] - y
    c, s = np.cos(heading), np.sin(heading)
    along, across = np.abs(c * px + s * py), np.abs(-s * px + c * py)
    return (np.abs(along - length / 2) < tol) | (np.abs(across - width / 2) < tol)


@given(x=inside, y=inside, heading=st.floats(-7.0, 7.0), length=lengths, width=widths)
def test_box_rasters_are_symmetric_under_a_half_turn_and_idempotent(x, y, heading, length, width):
    one = draw_boxes(*_box(x, y, heading, length, width), 0, 0, PROP)
    turned = draw_boxes(*_box(x, y, heading + np.pi, length, width), 0, 0, PROP)
    differ = one[0] != turned[0]
    assert not (differ & ~_on_edge(x, y, heading, length, width)).any()
    xy, h, ln, wd, valid = _box(x, y, heading, length, width)
    twice = draw_boxes(
        *(np.concatenate([v, v]) for v in (xy, h, ln, wd, valid)), 0, 0, PROP
    )  # two coincident agents draw exactly what one does
    np.testing.assert_array_equal(twice, one)


@given(
    x=inside,
    y=inside,
    heading=st.floats(-7.0, 7.0),
    shift_x=st.integers(-8, 8),
    shift_y=st.integers(-8, 8),
)
def test_moving_a_box_by_whole_pixels_moves_its_raster(x, y, heading, shift_x, shift_y):
    x2, y2 = x + shift_x * RES, y + shift_y * RES
    base = draw_boxes(*_box(x, y, heading, 4.0, 2.0), 0, 0, PROP)[0]
    moved = draw_boxes(*_box(x2, y2, heading, 4.0, 2.0), 0, 0, PROP)[0]
    differ = np.roll(base, (shift_y, shift_x), axis=(0, 1)) != moved
    assert not (differ & ~_on_edge(x2, y2, heading, 4.0, 2.0, tol=1e-5)).any()


@given(
    x=st.floats(-1e4, 1e4),
    y=st.floats(-1e4, 1e4),
    heading=st.floats(-7.0, 7.0),
    length=lengths,
    width=widths,
)
def test_boxes_anywhere_draw_inside_the_window_or_nothing(x, y, heading, length, width):
    image = draw_boxes(*_box(x, y, heading, length, width), 0, 0, PROP)
    far = min(x, y) > 32.0 + length or max(x, y) < -length
    assert image.shape == (1, 64, 64) and (not far or image.sum() == 0)
    xy, h, ln, wd, valid = _box(x, y, heading, length, width)
    assert draw_boxes(xy, h, ln, wd, ~valid, 0, 0, PROP).sum() == 0  # invalid: not drawn
