from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.planning.footprint import (
    separating_rows,
    substep_margin,
    support,
)

SUBSTEP = 1.0 / 15.0  # [s] the presets' simulation step

EGO = (2.5, 1.0)  # half length, half width of a 5 x 2 m car


def _row(ego_xy, ego_psi, agent_xy, agent_psi, agent_half=(2.5, 1.0)):
    return separating_rows(
        np.asarray(ego_xy, float),
        np.asarray(ego_psi, float),
        EGO,
        np.asarray(agent_xy, float),
        np.asarray(agent_psi, float),
        np.asarray(agent_half, float),
    )


@pytest.mark.parametrize(
    "ego_xy, agent_psi, expected_normal",
    [
        ((5.0, 0.0), 0.0, (1.0, 0.0)),  # bumper to bumper along x: 2.5 + 2.5
        ((0.0, 2.0), 0.0, (0.0, 1.0)),  # side by side: 1 + 1
        ((0.0, 3.5), np.pi / 2, (0.0, 1.0)),  # a crossing car (length along y): 1 + 2.5
    ],
)
def test_the_row_is_tight_exactly_when_the_boxes_touch(ego_xy, agent_psi, expected_normal):
    normal, reach, gap = _row(ego_xy, 0.0, (0.0, 0.0), agent_psi)
    np.testing.assert_allclose(normal, expected_normal, atol=1e-12)
    assert gap == pytest.approx(0.0, abs=1e-12)  # touching: nᵀ(p − c) = reach exactly
    assert normal @ np.asarray(ego_xy) == pytest.approx(reach)
    # a centimetre apart the row holds with that slack, a centimetre closer it is violated
    apart = np.asarray(ego_xy) + 0.01 * np.asarray(expected_normal)
    closer = np.asarray(ego_xy) - 0.01 * np.asarray(expected_normal)
    assert _row(apart, 0.0, (0.0, 0.0), agent_psi)[2] == pytest.approx(0.01)
    assert _row(closer, 0.0, (0.0, 0.0), agent_psi)[2] == pytest.approx(-0.01)


def test_own_dimensions_not_a_constant_footprint():
    # a 12 x 2.5 m truck beside the ego: side by side the reach is the two half widths
    _, reach, _ = _row((0.0, 3.0), 0.0, (0.0, 0.0), 0.0, agent_half=(6.0, 1.25))
    assert reach == pytest.approx(1.0 + 1.25)
    # a truck whose end is 4 m ahead of the ego's centre: its half length counts
    normal, reach, gap = _row((-8.5, 0.0), 0.0, (0.0, 0.0), 0.0, agent_half=(6.0, 1.25))
    np.testing.assert_allclose(normal, (-1.0, 0.0))
    assert reach == pytest.approx(2.5 + 6.0) and gap == pytest.approx(0.0)


def test_two_cars_in_adjacent_lanes_four_metres_apart_do_not_conflict():
    # the disc cover needed 4.2 m between lane centres; boxes need 2 m
    _, _, gap = _row((0.0, 4.0), 0.0, (1.0, 0.0), np.pi)
    assert gap == pytest.approx(2.0)


def test_substep_margin_counts_only_the_closing_speed_along_the_normal():
    normal = np.array([0.0, 1.0])  # the agent is beside the ego (ego on +y side)
    # passing side by side in opposite directions at 10 m/s each: nothing closes laterally
    assert substep_margin(normal, np.array([10.0, 0.0]), np.array([-10.0, 0.0]), SUBSTEP) == 0.0
    # drifting towards each other at 3 m/s laterally
    got = substep_margin(normal, np.array([10.0, -1.0]), np.array([-10.0, 2.0]), SUBSTEP)
    assert got == pytest.approx(3.0 * SUBSTEP)
    assert substep_margin(normal, np.array([0.0, 2.0]), np.zeros(2), SUBSTEP) == 0.0  # opening


boxes = st.tuples(
    st.floats(-20, 20), st.floats(-20, 20), st.floats(-4, 4), st.floats(0.5, 6), st.floats(0.3, 2)
)


def _overlap(a, b) -> bool:
    """Brute force: does a grid of points of box a fall inside box b (or vice versa)?"""

    def inside(points, box):
        x, y, psi, hl, hw = box
        d = points - np.array([x, y])
        u = d @ np.array([np.cos(psi), np.sin(psi)])
        v = d @ np.array([-np.sin(psi), np.cos(psi)])
        return ((np.abs(u) <= hl) & (np.abs(v) <= hw)).any()

    def grid(box):
        x, y, psi, hl, hw = box
        s = np.linspace(-1, 1, 41)
        uu, vv = np.meshgrid(hl * s, hw * s)
        pts = np.stack([uu.ravel(), vv.ravel()], axis=-1)
        c, sn = np.cos(psi), np.sin(psi)
        return pts @ np.array([[c, sn], [-sn, c]]) + np.array([x, y])

    return inside(grid(a), b) or inside(grid(b), a)


@given(a=boxes, b=boxes)
def test_a_positive_gap_means_the_boxes_are_apart(a, b):
    normal, reach, gap = separating_rows(
        np.array(a[:2]),
        np.array(a[2]),
        (a[3], a[4]),
        np.array(b[:2]),
        np.array(b[2]),
        np.array([b[3], b[4]]),
    )
    assert np.linalg.norm(normal) == pytest.approx(1.0)
    assert reach == pytest.approx(
        support(normal, a[2], a[3], a[4]) + support(normal, b[2], b[3], b[4])
    )
    if gap > 1e-6:
        assert not _overlap(a, b)
    if gap < -0.2:  # a clear overlap along every axis (the grid resolves 5 % of a side)
        assert _overlap(a, b)
