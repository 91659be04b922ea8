"""The cvxpy formulation of the tree QP (DPP, parameters set each step) against the in-place
TreeQp on QPs recorded from planner steps: PIQP through cvxpy solves the same problem; OSQP
through cvxpy is measured, to a looser bound."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

import envs
from mp_planner.planning.tree_qp import TreeQp
from mp_planner.planning.tree_qp_cvxpy import TreeQpCvxpy, packed
from policies import make_policy

POSITION_TOLERANCE = 0.05  # [m] PIQP through cvxpy against TreeQp's PIQP, nodes with weight
OSQP_POSITION_BOUND = 1.0  # [m] OSQP (ADMM at TreeQp's 1e-4) on the same nodes: measured, loose


@pytest.fixture(scope="module")
def recorded():
    """(planner, [TreeData]) of every QP the planner solved in the first steps of a seeded
    intersection episode (mpc-multipath), recorded at its ``qp.solve``."""
    policy = make_policy("mpc-multipath")
    env = envs.make("intersection", duration=4.0)
    obs, _ = env.reset(seed=20007)
    policy.reset(obs, env.road_map)
    problems = []
    solve = policy.planner.qp.solve

    def recording(data):
        problems.append(data)
        return solve(data)

    policy.planner.qp.solve = recording
    for _ in range(10):
        obs, _, term, trunc, _ = env.step(policy.act(obs))
        assert not (term or trunc)
    env.close()
    assert any(np.isfinite(d.row_bounds).any() for d in problems)  # agents were in the rows
    return policy.planner, problems


def _pair(planner, solver="PIQP", settings=None, **options):
    args = (planner.shape, planner.qp.weights, planner.qp.limits)
    return TreeQp(*args, "PIQP", **options), TreeQpCvxpy(*args, solver, settings, **options)


def _gap(a, b, d) -> float:
    """Largest position distance [m] over the nodes that carry weight (a branch without a
    scenario copies branch 0 at weight 1e-3: its optimum is nearly flat)."""
    on = d.weight >= 0.01
    return float(np.linalg.norm(a.states[on, :2] - b.states[on, :2], axis=1).max())


@pytest.mark.parametrize("overlap, compact", [(False, False), (True, False), (False, True)])
def test_piqp_through_cvxpy_solves_the_same_problem(recorded, overlap, compact):
    planner, problems = recorded
    ref, qp = _pair(planner, overlap=overlap, compact=compact)
    for d in problems:  # one instance each, updated from problem to problem
        a, b = ref.solve(d), qp.solve(d)
        assert a.status == b.status == "solved"
        on = d.weight >= 0.01
        assert _gap(a, b, d) < POSITION_TOLERANCE
        np.testing.assert_allclose(b.states[on, 3], a.states[on, 3], atol=0.05)
        np.testing.assert_allclose(b.controls[0], a.controls[0], atol=0.05)
        np.testing.assert_allclose(b.slack[on], a.slack[on], atol=0.05)
        np.testing.assert_allclose(b.overlap_slack[on], a.overlap_slack[on], atol=0.05)
        assert b.cost == pytest.approx(a.cost, rel=1e-4, abs=1e-3)  # TreeQp's objective
        assert 0.0 < qp.last_solver_seconds < b.seconds
    assert all(built.problem.is_dpp() for built in qp._problems.values())
    if compact:  # the steps used few rows: solved on a smaller problem
        assert min(rows for rows, _ in qp._problems) < planner.shape.rows


def test_rows_with_a_speed_coefficient_and_two_tiers_agree(recorded):
    """A wall past the end of every branch that the ego must also stop before (a speed
    coefficient, ``speed_rows``), in both tiers."""
    planner, problems = recorded
    ref, qp = _pair(planner, overlap=True, speed_rows=True)
    ends = planner._paths[:, -1]
    for d in problems[::3]:
        forward = np.array([np.cos(d.x0[2]), np.sin(d.x0[2])])
        normals, bounds, floors = d.row_normals.copy(), d.row_bounds.copy(), d.row_floors.copy()
        speeds = np.zeros(bounds.shape)
        normals[ends, -1] = -forward
        bounds[ends, -1] = floors[ends, -1] = -(forward @ d.x0[:2] + 2.0 + d.x0[3] * 3.0)
        speeds[ends, -1] = -max(d.x0[3], 1.0) / 4.0
        walled = replace(
            d, row_normals=normals, row_bounds=bounds, row_floors=floors, row_speed=speeds
        )
        a, b = ref.solve(walled), qp.solve(walled)
        assert a.status == b.status == "solved"
        assert _gap(a, b, walled) < POSITION_TOLERANCE
        np.testing.assert_allclose(b.states[ends, 3], a.states[ends, 3], atol=0.05)
    plain = TreeQpCvxpy(planner.shape, planner.qp.weights, planner.qp.limits)
    with pytest.raises(ValueError, match="speed_rows"):
        plain.solve(walled)


def test_osqp_through_cvxpy_is_near_piqps_plan(recorded):
    planner, problems = recorded
    ref, qp = _pair(planner, "OSQP")
    gaps = []
    for d in problems:
        a, b = ref.solve(d), qp.solve(d)
        if b.status.startswith("solved"):
            gaps.append(_gap(a, b, d))
    print(f"OSQP via cvxpy: gap to PIQP median {np.median(gaps):.3f} m, max {max(gaps):.3f} m")
    assert len(gaps) >= len(problems) - 2  # ADMM may stop at its iteration cap
    assert max(gaps) < OSQP_POSITION_BOUND


def test_packing_keeps_the_active_rows(recorded):
    _, problems = recorded
    d = problems[-1]
    out, rows = packed(d, overlap=False, rows=d.row_bounds.shape[1])
    active = np.isfinite(d.row_bounds).sum(axis=1)
    assert rows >= active.max()
    assert (np.isfinite(out.row_bounds).sum(axis=1) == active).all()
    assert np.sort(out.row_bounds[np.isfinite(out.row_bounds)]) == pytest.approx(
        np.sort(d.row_bounds[np.isfinite(d.row_bounds)])
    )
