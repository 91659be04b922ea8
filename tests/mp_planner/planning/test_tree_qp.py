"""The in-place tree QP against cvxpy's solution of the same problem, written independently
from the module docstring's formulation (not from the pattern code)."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

import envs
from mp_planner.planning.mpc import MpcConfig
from mp_planner.planning.solvers import portable_piqp
from mp_planner.planning.tree_qp import MIN_PLANNED_SPEED, TreeQp
from policies import make_policy


def _reference(qp: TreeQp, d) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """(states, controls, slack, objective) of the tree QP by cvxpy + Clarabel."""
    v, w, lim = qp.shape.nodes, qp.weights, qp.limits
    parent = qp.parent
    x, u = cp.Variable((v, 4)), cp.Variable((v, 2))
    sc, sl = cp.Variable(v, nonneg=True), cp.Variable(v, nonneg=True)
    cons, cost = [sl <= d.lateral_cap, x[:, 3] >= MIN_PLANNED_SPEED], 0
    a_min, a_max = lim.acceleration_range
    cons += [u[:, 0] >= a_min, u[:, 0] <= a_max, cp.abs(u[:, 1]) <= d.steering_limit]
    for i in range(v):
        prev = d.x0 if parent[i] < 0 else x[parent[i]]
        u_prev = d.u_prev if parent[i] < 0 else u[parent[i]]
        cons.append(x[i] == d.a_mats[i] @ prev + d.b_mats[i] @ u[i] + d.offsets[i])
        cons += [u[i, 0] - u_prev[0] >= -lim.max_jerk * lim.dt]
        cons += [cp.abs(u[i, 1] - u_prev[1]) <= lim.max_steering_rate * lim.dt]
        lateral = d.lane_normal[i] @ x[i, :2] - d.lane_offset[i]
        cons.append(cp.abs(lateral) <= d.lateral_limit + sl[i])
        rows = np.isfinite(d.row_bounds[i])
        if rows.any():
            lhs = d.row_normals[i][rows] @ x[i, :2]
            cons.append(lhs + sc[i] >= d.row_bounds[i][rows])
        om = d.weight[i]
        cost += om * (
            w.lateral * cp.square(lateral)
            + w.heading * cp.square(x[i, 2] - d.heading_ref[i])
            + w.speed * cp.square(x[i, 3] - d.speed_ref[i])
            + w.acceleration * cp.square(u[i, 0])
            + w.steering * cp.square(u[i, 1])
            + w.acceleration_rate * cp.square(u[i, 0] - u_prev[0])
            + w.steering_rate * cp.square(u[i, 1] - u_prev[1])
        )
        cost += w.slack * sc[i] + w.lateral_slack * sl[i]
    problem = cp.Problem(cp.Minimize(cost), cons)
    problem.solve(solver=cp.CLARABEL)
    assert problem.status == "optimal"
    return x.value, u.value, sc.value, float(problem.value)


def _recorded(steps: int = 12):
    """TreeData of the first steps of a seeded intersection episode (mpc-multipath)."""
    policy = make_policy("mpc-multipath+decide=false")  # the tree, three branches
    env = envs.make("intersection", duration=4.0)
    obs, _ = env.reset(seed=20007)
    policy.reset(obs, env.road_map)
    recorded = []
    for _ in range(steps):
        action = policy.act(obs)
        recorded.append(policy.planner.last_data)
        obs, _, term, trunc, _ = env.step(action)
        assert not (term or trunc)
    env.close()
    return policy.planner, recorded


@pytest.fixture(scope="module")
def recorded():
    return _recorded()


def _assert_agrees_with_cvxpy(qp: TreeQp, d):
    """Solves ``d`` in place and checks it against cvxpy's solution; the in-place one."""
    got = qp.solve(d)
    assert got.status == "solved"
    x, u, slack, _ = _reference(qp, d)
    # a branch without a scenario is a copy of branch 0 at weight 1e-3: its optimum is
    # nearly flat, so solvers may differ there; compare the nodes that carry weight
    on = d.weight >= 0.01
    np.testing.assert_allclose(got.states[on, :2], x[on, :2], atol=0.05)
    np.testing.assert_allclose(got.states[on, 3], x[on, 3], atol=0.05)
    np.testing.assert_allclose(got.controls[0], u[0], atol=0.05)
    np.testing.assert_allclose(got.slack[on], slack[on], atol=0.05)
    return got


@pytest.mark.parametrize(
    "solver, compact, kkt",
    [
        ("PIQP", False, None),
        ("PIQP", False, "sparse_ldlt"),  # PIQP's own default factorization
        ("OSQP", False, None),
        ("PIQP", True, None),
    ],
)
def test_the_in_place_qp_agrees_with_cvxpy_on_recorded_problems(recorded, solver, compact, kkt):
    planner, problems = recorded
    settings = {"eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 100000} if solver == "OSQP" else {}
    if kkt is not None:
        settings["kkt_solver"] = kkt
    weights, limits = planner.qp.weights, planner.qp.limits
    qp = TreeQp(planner.shape, weights, limits, solver, settings, compact=compact)
    assert any(np.isfinite(d.row_bounds).any() for d in problems)  # agents were in the rows
    for d in problems[::3]:  # one solver instance, updated in place from problem to problem
        _assert_agrees_with_cvxpy(qp, d)


def test_a_compact_qp_solves_the_same_problem_on_as_few_rows_as_the_step_uses(recorded):
    """Each recorded step on the full pattern and on the compact one: the same plan, and the
    compact one solved the steps whose nodes use few rows on a smaller copy."""
    from dataclasses import replace

    planner, problems = recorded
    full = TreeQp(planner.shape, planner.qp.weights, planner.qp.limits, "PIQP")
    compact = TreeQp(planner.shape, planner.qp.weights, planner.qp.limits, "PIQP", compact=True)
    # one step with an active row in the last slot only: packing must move it to the front
    d = problems[-1]
    normals, bounds = np.zeros_like(d.row_normals), np.full(d.row_bounds.shape, -np.inf)
    normals[:, -1] = -np.array([np.cos(d.x0[2]), np.sin(d.x0[2])])
    bounds[:, -1] = -(d.x0[3] * 1.5 + 2.0)  # a wall the ego reaches within the horizon
    walled = replace(d, row_normals=normals, row_bounds=bounds)
    for d in [*problems, walled]:
        a, b = full.solve(d), compact.solve(d)
        assert a.status == b.status == "solved"
        on = d.weight >= 0.01
        np.testing.assert_allclose(b.states[on], a.states[on], atol=2e-3)
        np.testing.assert_allclose(b.controls[on], a.controls[on], atol=2e-3)
        np.testing.assert_allclose(b.slack[on], a.slack[on], atol=2e-3)
    assert compact._smaller and min(compact._smaller) < planner.shape.rows
    # the wall (the last step's) binds: the plan runs up to it, so the packed row was kept
    reach = float((a.states[:, :2] @ -normals[0, -1]).max())
    assert abs(reach - (-bounds[0, -1])) < 0.5


def test_a_branch_that_is_infeasible_alone_does_not_make_the_step_infeasible(recorded):
    planner, problems = recorded
    cfg = planner.config
    d = problems[-1]
    qp = TreeQp(planner.shape, planner.qp.weights, planner.qp.limits, "PIQP")
    clean = qp.solve(d)
    # a wall 1 m ahead of the ego on every node of the last branch only: no plan can meet it
    last = planner._paths[cfg.branches - 1][planner.shape.commit :]
    normals, bounds = d.row_normals.copy(), d.row_bounds.copy()
    heading = d.x0[2]
    forward = np.array([np.cos(heading), np.sin(heading)])
    normals[last, 0] = -forward  # −forwardᵀ p ≥ 1  ⇔  forwardᵀ p ≤ −1: behind the start
    bounds[last, 0] = 1.0
    from dataclasses import replace

    walled = qp.solve(replace(d, row_normals=normals, row_bounds=bounds))
    assert walled.status == "solved"  # exact penalty: the QP never becomes infeasible
    assert walled.slack[last].max() > 0.5  # the walled branch pays slack ...
    trunk = np.arange(planner.shape.commit)
    assert walled.slack[trunk].max() < 1e-3  # ... the shared steps do not
    assert np.isfinite(walled.controls[0]).all() and np.isfinite(clean.controls[0]).all()


def test_the_tree_has_one_fixed_sparsity_pattern():
    planner_cfg = MpcConfig(decide=False)
    from mp_planner.planning.mpc import MpcPlanner

    planner = MpcPlanner(planner_cfg)
    qp = planner.qp
    v = planner.shape.nodes
    assert v == planner_cfg.commit_steps + planner_cfg.branches * (
        planner_cfg.horizon - planner_cfg.commit_steps
    )
    # every node's parent is one step earlier on the same path
    steps = planner.shape.steps()
    parent = qp.parent
    assert (steps[parent[parent >= 0]] == steps[parent >= 0] - 1).all()
    # R collision rows a node, two lane and two rate rows; 8 variables a node
    assert qp.ineq_pattern.shape == (v * planner_cfg.max_rows + 4 * v, 8 * v)


def test_piqp_runs_its_portable_build_whatever_the_cpu(recorded):
    # the AVX2 / AVX-512 builds round differently and changed seeded closed-loop outcomes
    planner, problems = recorded
    qp = TreeQp(planner.shape, planner.qp.weights, planner.qp.limits, "PIQP")
    assert qp.solve(problems[0]).status == "solved"
    assert type(qp._piqp.solver) is portable_piqp().SparseSolver


def test_piqp_factors_as_configured_and_refuses_an_unknown_kkt_solver(recorded):
    planner, problems = recorded
    shape, weights, limits = planner.shape, planner.qp.weights, planner.qp.limits
    qp = TreeQp(shape, weights, limits, "PIQP", {"kkt_solver": "sparse_ldlt"})
    assert qp.solve(problems[0]).status == "solved"
    assert qp._piqp.solver.settings.kkt_solver == portable_piqp().KKTSolver.sparse_ldlt
    default = TreeQp(shape, weights, limits, "PIQP")
    default.solve(problems[0])
    assert default._piqp.solver.settings.kkt_solver == portable_piqp().KKTSolver.sparse_ldlt_cond
    with pytest.raises(ValueError, match=r"'sparse_lu'.*sparse_ldlt_cond"):
        TreeQp(shape, weights, limits, "PIQP", {"kkt_solver": "sparse_lu"})
