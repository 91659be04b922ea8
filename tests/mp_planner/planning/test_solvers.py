"""The QP solvers: OSQP's lighter first solve of an exact penalty, on closed forms."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from mp_planner.planning.solvers import OsqpSolver

TIGHT = {"eps_abs": 1e-8, "eps_rel": 1e-8, "max_iter": 100_000}


def _penalized(curvature: float, linear: float, cap: float, weight: float, unused: bool):
    """min ½ P x² + q x + w s  s.t.  x − s ≤ cap, s ≥ 0 (and, with ``unused``, a placeholder
    row 0 ≥ −1e3); variables z = (x, s). The arguments of ``OsqpSolver.solve``."""
    p_mat = sp.csc_matrix(np.array([[curvature, 0.0], [0.0, 0.0]]))
    q = np.array([linear, weight])
    rows = [[1.0, -1.0]] + ([[0.0, 0.0]] if unused else [])
    g_mat = sp.csc_matrix(np.array(rows))
    lower = np.array([-np.inf] + ([-1e3] if unused else []))
    upper = np.array([cap] + ([np.inf] if unused else []))
    a_eq, b_eq = sp.csc_matrix((0, 2)), np.zeros(0)
    return p_mat, q, a_eq, b_eq, g_mat, lower, upper, np.array([-np.inf, 0.0]), np.full(2, np.inf)


@pytest.mark.parametrize("unused", [False, True])
def test_a_penalty_the_lighter_solve_does_not_use_is_its_answer(unused):
    # ½ x² − 3x + 1000 s, x ≤ 1 + s: the bound's multiplier is 2, below the lighter weight (3)
    args = _penalized(1.0, -3.0, 1.0, 1000.0, unused)
    z, status, cost = OsqpSolver(TIGHT, penalty=np.array([1]), unused_below=-1e3).solve(*args)
    assert status == "solved"
    np.testing.assert_allclose(z, [1.0, 0.0], atol=1e-6)
    assert cost == pytest.approx(0.5 - 3.0, abs=1e-6)
    plain, _, plain_cost = OsqpSolver(TIGHT).solve(*args)
    np.testing.assert_allclose(z, plain, atol=1e-6)
    assert cost == pytest.approx(plain_cost, abs=1e-6)


def test_a_penalty_the_lighter_solve_uses_is_solved_again_with_the_true_weight():
    # 50 x² − 50 x + 1000 s, x ≤ −1 + s: the bound's multiplier is 150; the lighter weight (50,
    # the largest other coefficient) would buy the bound off (x = 0, s = 1: 50 x² + 50 s with
    # s = x + 1), the true weight keeps it (x = −1, s = 0, cost 50 + 50 = 100)
    args = _penalized(100.0, -50.0, -1.0, 1000.0, unused=False)
    lighter = list(args)
    lighter[1] = np.array([-50.0, 50.0])
    z_light, _, _ = OsqpSolver(TIGHT).solve(*lighter)
    np.testing.assert_allclose(z_light, [0.0, 1.0], atol=1e-6)
    z, status, cost = OsqpSolver(TIGHT, penalty=np.array([1])).solve(*args)
    assert status == "solved"
    np.testing.assert_allclose(z, [-1.0, 0.0], atol=1e-6)
    assert cost == pytest.approx(100.0, abs=1e-5)


def test_penalties_no_larger_than_the_rest_are_solved_as_given():
    args = _penalized(1.0, -3.0, 1.0, 2.5, unused=False)  # 2.5 > the multiplier 2: s = 0
    solver = OsqpSolver(TIGHT, penalty=np.array([1]))
    assert solver._lighter(args[1]) is args[1]
    z, _, _ = solver.solve(*args)
    np.testing.assert_allclose(z, [1.0, 0.0], atol=1e-6)
