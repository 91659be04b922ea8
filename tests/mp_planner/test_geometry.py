from __future__ import annotations

import numpy as np
import pytest

from mp_planner.geometry import (
    arc_length,
    distinct_vertex_mask,
    interpolate_polyline,
    polylines_cross,
    project_to_polyline,
    resample_polyline,
    wrap_angle,
)

L_PATH = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 10.0]])  # east 10 m, then +y 10 m


def test_wrap_angle_range_and_identity():
    a = np.linspace(-20, 20, 401)
    w = wrap_angle(a)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.cos(w), np.cos(a), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(a), atol=1e-12)


def test_arc_length_closed_form():
    np.testing.assert_allclose(arc_length(L_PATH), [0.0, 10.0, 20.0])


def test_projection_closed_form():
    s, d, h = project_to_polyline(L_PATH, np.array([[5.0, 2.0], [12.0, 4.0], [-3.0, -1.0]]))
    np.testing.assert_allclose(s, [5.0, 14.0, -3.0])
    # +y side of an eastward path is positive; +x side of a +y path is negative
    np.testing.assert_allclose(d, [2.0, -2.0, -1.0])
    np.testing.assert_allclose(h, [0.0, np.pi / 2, 0.0])


def test_projection_beyond_end_extends_last_segment():
    s, d, _ = project_to_polyline(L_PATH, np.array([10.0, 25.0]))
    assert s == pytest.approx(35.0) and d == pytest.approx(0.0)


def test_interpolate_roundtrip_with_project():
    s_query = np.array([0.0, 3.3, 10.0, 17.5, 20.0])
    xy, _ = interpolate_polyline(L_PATH, s_query)
    s, d, _ = project_to_polyline(L_PATH, xy)
    np.testing.assert_allclose(s, s_query, atol=1e-9)
    np.testing.assert_allclose(d, 0.0, atol=1e-9)


def test_polylines_cross_only_inside_both_segments():
    horizontal = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert polylines_cross(horizontal, np.array([[5.0, -5.0], [5.0, 5.0]]))
    assert not polylines_cross(horizontal, np.array([[5.0, 1.0], [5.0, 5.0]]))  # stops short
    assert not polylines_cross(horizontal, np.array([[10.0, 0.0], [10.0, 5.0]]))  # joined at an end
    assert not polylines_cross(horizontal, horizontal + np.array([0.0, 1.0]))  # parallel
    bent = np.array([[5.0, -5.0], [5.0, -1.0], [7.0, 3.0]])  # crosses on its second segment
    assert polylines_cross(horizontal, bent) and polylines_cross(bent, horizontal)


def test_resample_keeps_ends_and_spacing():
    pts = resample_polyline(L_PATH, 3.0)
    np.testing.assert_allclose(pts[0], L_PATH[0])
    np.testing.assert_allclose(pts[-1], L_PATH[-1])
    assert np.diff(arc_length(pts)).max() <= 3.0 + 1e-9
    with pytest.raises(ValueError, match="spacing"):
        resample_polyline(L_PATH, 0.0)


def test_repeated_vertices_are_rejected_and_detectable():
    pts = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert distinct_vertex_mask(pts).tolist() == [True, True, False, True]
    with pytest.raises(ValueError, match="repeated"):
        project_to_polyline(pts, np.zeros(2))


def test_agent_frame_round_trips_and_puts_the_heading_on_plus_x():
    from mp_planner.geometry import to_agent_frame, to_world_frame

    rng = np.random.default_rng(0)
    xy = rng.normal(size=(4, 7, 2)) * 10
    origin, heading = rng.normal(size=(4, 2)), rng.uniform(-np.pi, np.pi, size=4)
    local = to_agent_frame(xy, origin, heading)
    np.testing.assert_allclose(to_world_frame(local, origin, heading), xy, atol=1e-9)
    ahead = origin + 3.0 * np.stack([np.cos(heading), np.sin(heading)], axis=-1)
    np.testing.assert_allclose(
        to_agent_frame(ahead[:, None], origin, heading)[:, 0], [[3, 0]] * 4, atol=1e-9
    )
    turned = origin + 2.0 * np.stack([np.cos(heading + np.pi / 2), np.sin(heading + np.pi / 2)], -1)
    np.testing.assert_allclose(
        to_agent_frame(turned[:, None], origin, heading)[:, 0], [[0, 2]] * 4, atol=1e-9
    )


# --- properties (hypothesis) ---
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402
from hypothesis.extra.numpy import arrays  # noqa: E402

from mp_planner.geometry import to_agent_frame, to_world_frame  # noqa: E402

coordinate = st.floats(-1e4, 1e4, allow_nan=False, allow_infinity=False)
points = arrays(np.float64, st.tuples(st.integers(1, 6), st.just(2)), elements=coordinate)


@given(xy=points, ox=coordinate, oy=coordinate, heading=st.floats(-20.0, 20.0))
def test_agent_frame_round_trips_and_is_rigid(xy, ox, oy, heading):
    origin = np.array([ox, oy])
    local = to_agent_frame(xy, origin, np.array(heading))
    np.testing.assert_allclose(to_world_frame(local, origin, np.array(heading)), xy, atol=1e-7)
    np.testing.assert_allclose(  # distances to the origin are kept: a rotation, no flip
        np.linalg.norm(local, axis=-1), np.linalg.norm(xy - origin, axis=-1), atol=1e-7
    )
    ahead = origin + 7.0 * np.array([np.cos(heading), np.sin(heading)])
    np.testing.assert_allclose(
        to_agent_frame(ahead[None], origin, heading), [[7.0, 0.0]], atol=1e-6
    )


@given(angle=st.floats(-1e4, 1e4))
def test_wrap_angle_lands_in_range_and_keeps_the_direction(angle):
    w = float(wrap_angle(angle))
    assert -np.pi <= w < np.pi
    assert np.cos(w) == pytest.approx(np.cos(angle), abs=1e-9)
    assert np.sin(w) == pytest.approx(np.sin(angle), abs=1e-9)


polylines = arrays(
    np.float64, st.tuples(st.integers(2, 8), st.just(2)), elements=st.floats(-100, 100)
)


@given(polyline=polylines, fraction=st.floats(0.0, 1.0), repeat=st.integers(0, 8))
def test_interpolation_is_finite_even_with_coincident_vertices(polyline, fraction, repeat):
    at = min(repeat, len(polyline) - 1)
    doubled = np.insert(polyline, at, polyline[at], axis=0)  # a repeated vertex, anywhere
    cum = arc_length(doubled)
    assert np.all(np.diff(cum) >= 0) and cum[-1] == pytest.approx(arc_length(polyline)[-1])
    if cum[-1] < 1e-6:
        return  # every vertex the same point: no path
    xy, heading = interpolate_polyline(doubled, fraction * cum[-1])
    assert np.isfinite(xy).all() and np.isfinite(heading)
    np.testing.assert_allclose(xy, interpolate_polyline(polyline, fraction * cum[-1])[0], atol=1e-6)


@given(polyline=polylines, fraction=st.floats(0.0, 1.0))
def test_a_point_on_a_polyline_projects_to_its_own_arc_length(polyline, fraction):
    polyline = polyline[distinct_vertex_mask(polyline)]
    cum = arc_length(polyline)
    if len(polyline) < 2 or cum[-1] < 1e-3:
        return
    point, _ = interpolate_polyline(polyline, fraction * cum[-1])
    s_hat, d, _ = project_to_polyline(polyline, point)
    np.testing.assert_allclose(interpolate_polyline(polyline, s_hat)[0], point, atol=1e-6)
    assert abs(float(d)) < 1e-6


def test_a_path_that_doubles_back_keeps_its_own_arc_length_over_an_extension():
    # east 1 m, back west 2 m: (-1, 0) is the end (s = 3), and also on the first segment's
    # backward extension (s = -1); the polyline's own point wins
    path = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.0], [-1.0, 0.0]])
    s, d, heading = project_to_polyline(path, np.array([-1.0, 0.0]))
    assert float(s) == pytest.approx(3.0) and abs(float(d)) < 1e-12
    assert float(heading) == pytest.approx(np.pi)
    s, _, _ = project_to_polyline(path, np.array([-3.0, 0.5]))  # past the end: extended on
    assert float(s) == pytest.approx(5.0)
    s, _, _ = project_to_polyline(L_PATH, np.array([-4.0, 0.0]))  # before the start: back
    assert float(s) == pytest.approx(-4.0)


def _project_on_boxes(polyline, points):
    """The projection written on [Q, S, 2] arrays, as it was before it went per coordinate."""
    flat = points.reshape(-1, 2)
    a, seg = polyline[:-1], np.diff(polyline, axis=0)
    seg_len = np.linalg.norm(seg, axis=-1)
    unit = seg / seg_len[:, None]
    rel = flat[:, None, :] - a[None, :, :]
    along = np.einsum("qsk,sk->qs", rel, unit)
    along_c = np.clip(along, 0.0, seg_len)
    closest = a[None] + along_c[..., None] * unit[None]
    best = np.argmin(np.sum((flat[:, None, :] - closest) ** 2, axis=-1), axis=1)
    q = np.arange(len(flat))
    extend = ((best == 0) & (along[q, 0] < 0)) | (
        (best == len(seg) - 1) & (along[q, -1] > seg_len[-1])
    )
    s = arc_length(polyline)[best] + np.where(extend, along[q, best], along_c[q, best])
    u, r = unit[best], rel[q, best]
    return s, u[:, 0] * r[:, 1] - u[:, 1] * r[:, 0], np.arctan2(u[:, 1], u[:, 0])


@pytest.mark.parametrize("seed", range(20))
def test_projection_gives_the_same_floats_as_the_box_arrays(seed):
    """Closed-loop episodes are committed to the last bit (docs/closed_loop.json), so the
    compiled projection must equal the [Q, S, 2] form exactly, not to a tolerance: on odd
    seeds the points and vertices lie on a metre grid (equal distances to two segments, a
    point on a vertex, zeros)."""
    rng = np.random.default_rng(seed)
    polyline = np.cumsum(rng.normal(0.0, 5.0, (int(rng.integers(2, 60)), 2)), axis=0)
    points = rng.normal(0.0, 30.0, (int(rng.integers(1, 400)), 2)) + polyline.mean(axis=0)
    if seed % 2:
        polyline, points = np.round(polyline), np.round(points)
        polyline = polyline[distinct_vertex_mask(polyline)]
        points[0] = polyline[0]
    for got, want in zip(
        project_to_polyline(polyline, points), _project_on_boxes(polyline, points), strict=True
    ):
        np.testing.assert_array_equal(got, want)
