from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from mp_planner.planning.contingency import ModeGeometry, build_tree, mode_geometry


def _geometry(conflict: np.ndarray) -> ModeGeometry:
    relevant = np.ones_like(conflict, dtype=bool)
    return ModeGeometry(relevant, conflict)


@st.composite
def predictions(draw):
    a = draw(st.integers(1, 6))
    k = draw(st.integers(1, 6))
    raw = np.array(draw(st.lists(st.floats(0.01, 1.0), min_size=a * k, max_size=a * k)))
    probs = raw.reshape(a, k) / raw.reshape(a, k).sum(axis=1, keepdims=True)
    conflict = np.array(draw(st.lists(st.booleans(), min_size=a * k, max_size=a * k)))
    return probs, conflict.reshape(a, k)


@given(
    pred=predictions(),
    branches=st.integers(1, 5),
    epsilon=st.floats(0.01, 0.2),
)
def test_every_agents_mixture_bound_stays_within_epsilon(pred, branches, epsilon):
    probs, conflict = pred
    tree = build_tree(probs, _geometry(conflict), branches, epsilon, drop_fraction=0.5)
    assert np.all(tree.bound(probs) <= epsilon * (1 + 1e-9))
    np.testing.assert_allclose(tree.weight.sum(), 1.0)
    q = np.sum(np.where(conflict, probs, 0.0), axis=1)
    critical = [j for j in tree.critical if j >= 0]
    for g in critical:  # the charge is the union bound over the other critical agents
        assert tree.charge[g] == pytest.approx(q[g] * (q[critical].sum() - q[g]))
    for b in range(branches):
        assert not (tree.member[b] & ~tree.trunk).any()  # a branch never has what the trunk lacks
    # a mode on no branch at all must be dropped or irrelevant: it carries no risk claim
    on_some = tree.member.any(axis=0)
    assert np.all(on_some == tree.trunk)


def test_a_critical_agents_conflicting_modes_live_on_its_branch_only():
    # agent 0: 30 % of its mass crosses the ego's path; agent 1: never; agent 2: 20 %
    probs = np.array([[0.7, 0.3], [0.5, 0.5], [0.8, 0.2]])
    conflict = np.array([[False, True], [False, False], [False, True]])
    tree = build_tree(probs, _geometry(conflict), branches=3, epsilon=0.2, drop_fraction=0.1)
    assert list(tree.critical) == [-1, 0, 2]
    assert not tree.member[0, 0, 1] and tree.member[1, 0, 1] and not tree.member[2, 0, 1]
    assert not tree.member[0, 2, 1] and tree.member[2, 2, 1] and not tree.member[1, 2, 1]
    assert tree.member[:, 1].all()  # the other agent's modes are on every branch
    assert tree.trunk.all()  # and the shared steps carry everything
    np.testing.assert_allclose(tree.weight, np.array([0.7 * 0.8, 0.3 * 0.8, 0.2 * 0.7]) / 0.94)
    np.testing.assert_allclose(tree.charge, [0.3 * 0.2, 0.0, 0.2 * 0.3])


def test_one_branch_is_the_single_trajectory_and_a_too_costly_split_is_refused():
    probs = np.array([[0.6, 0.4], [0.5, 0.5]])
    conflict = np.array([[False, True], [False, True]])
    single = build_tree(probs, _geometry(conflict), branches=1, epsilon=0.05, drop_fraction=0.5)
    assert single.member[0].all() and (single.critical == -1).all()
    # two agents each 40-50 % likely to cross: splitting would charge 0.2 > ε / 2
    tree = build_tree(probs, _geometry(conflict), branches=3, epsilon=0.05, drop_fraction=0.5)
    assert (tree.critical >= 0).sum() == 1 and tree.charge.max() == 0.0


def _on_the_route(means, cov, ego_speed, band, **options) -> ModeGeometry:
    """:func:`mode_geometry` of 5 × 2 m cars and a 5 × 2 m ego at the origin of a straight
    route along +x (route coordinates = the means), dt 0.2 s, 2.3 m/s², margin 0.3 m."""
    a, k, n = means.shape[:3]
    return mode_geometry(
        means,
        cov,
        np.full(a, np.hypot(2.5, 1.0)),
        np.full(a, 1.0),
        route_s=means[..., 0],
        route_d=means[..., 1],
        ego_s=0.0,
        ego_speed=ego_speed,
        ego_radius=np.hypot(2.5, 1.0),
        ego_half_length=2.5,
        ego_half_width=1.0,
        band=band,
        max_acceleration=2.3,
        dt=0.2,
        margin=np.full((a, k, n), 0.3),
        **options,
    )


def test_far_modes_are_irrelevant_and_modes_ahead_in_the_lane_conflict():
    n = 15
    t = 0.2 * np.arange(1, n + 1)
    ahead = np.stack([20.0 + 0 * t, 0 * t], axis=-1)  # standing 20 m ahead on the route
    far = np.stack([0 * t + 200.0, 0 * t + 200.0], axis=-1)
    beside = np.stack([10.0 - 8 * t, 0 * t + 6.0], axis=-1)  # oncoming, two lanes over
    means = np.stack([ahead, far, beside])[:, None]  # [3, 1, N, 2]
    cov = np.zeros((3, 1, n, 2, 2))
    geometry = _on_the_route(means, cov, ego_speed=10.0, band=1.6)
    np.testing.assert_array_equal(geometry.relevant[:, 0], [True, False, True])
    np.testing.assert_array_equal(geometry.conflict[:, 0], [True, False, False])


def test_lane_ahead_makes_a_mode_beyond_reach_conflict():
    # the ego stands; a car 12 m ahead beside its lane creeps on at 2 m/s into the lane at 2 s,
    # always farther than the ego's reach (1.15 t² + 2.5 + 2.69 m); σ = 1 m keeps it relevant
    n = 15
    t = 0.2 * np.arange(1, n + 1)
    creeping = np.stack([12.0 + 2.0 * t, np.where(t >= 2.0 - 1e-9, 0.5, 3.5)], axis=-1)
    standing = np.stack([12.0 + 0 * t, 0 * t + 3.5], axis=-1)
    means = np.stack([creeping, standing])[None]  # [1, 2, N, 2]: one car, two modes
    cov = np.broadcast_to(np.eye(2), (1, 2, n, 2, 2))
    plain = _on_the_route(means, cov, ego_speed=0.0, band=0.9)
    assert plain.relevant.all() and not plain.conflict.any()
    lane_ahead = (means[..., 0] > 0.0) & (np.abs(means[..., 1]) <= 0.8 + 1.0 + 1.0)
    with_lane = _on_the_route(means, cov, ego_speed=0.0, band=0.9, lane_ahead=lane_ahead)
    np.testing.assert_array_equal(with_lane.conflict[0], [True, False])
    np.testing.assert_array_equal(with_lane.relevant, np.ones((1, 2), dtype=bool))
