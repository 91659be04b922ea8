from __future__ import annotations

import numpy as np
import pytest

from mp_planner.geometry import (
    arc_length,
    distinct_vertex_mask,
    interpolate_polyline,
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
