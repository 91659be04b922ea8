"""The contingency MPC's QP: a scenario tree of the linearized bicycle, built once with a fixed
sparsity pattern, its values updated in place each step, solved by OSQP or PIQP.

Tree. Steps 1..C (the commitment) are shared: one state node and one control per step. From
step C on, each of B branches has its own states and controls up to N. Node v holds the state
at one step of one branch (the C trunk nodes first, then branch 0's N − C, branch 1's, ...);
the control that leads *into* node v has the same index v (edge v), so V = C + B (N − C)
nodes and as many edges. With B = 1 the tree is one trajectory (the single-trajectory
ablation).

Variables z = [X (V × 4: x, y, ψ, v), U (V × 2: a, δ), s_col (V), s_lat (V)];
the current state x₀ is data. Cost ½ zᵀPz + qᵀz; constraints

    dynamics   X_v − A_v X_parent(v) − B_v U_v = c_v                (x₀ folded into c)
    collision  n_vrᵀ (x, y)_v + s_col,v ≥ b_vr,   r = 1..R   (R fixed rows a node)
    lane       |n_vᵀ(x, y)_v − o_v| ≤ L + s_lat,v
    rates      a_v − a_parent ≥ −j dt,  |δ_v − δ_parent| ≤ δ̇ dt       (u_prev at the root)
    bounds     a ∈ [a_min, a_max],  |δ_v| ≤ δ_max,v,  v ≥ 0,  s_col ≥ 0,  0 ≤ s_lat ≤ cap

The jerk bound limits how fast braking sets in, not how fast it is released: with both sides,
a stop (a jumps back to 0 as v reaches 0) made v ≥ 0 infeasible; acceleration ramps are
limited by the cost's rate term (comfort is measured per episode).

Slack enters linearly: an exact L1 penalty, so the QP is always feasible and, once the weight
exceeds the constraints' multipliers, its solution is the hard problem's whenever that one
is feasible. One slack per node (not per row) keeps the problem small; it bounds the worst
row of the node (an L∞ penalty over the node's rows, exact for the same reason).

The pattern (which entries of P and of the constraint matrix may be non-zero) never changes:
inactive collision rows keep their entries with value 0 and bound −∞. Each step fills one
value array per matrix in a fixed order (:class:`_Pattern`) and the solver is updated in place
(OSQP warm-started from its last solution).

Compact rows (``compact=True``). An inactive row still costs an interior-point solver a slack,
a multiplier and a row of its KKT system, and most steps use few of the R rows a node has (a
highway step with three agents: 3 of 20). Such a QP packs each node's active rows first and
solves the same problem on a copy of the QP built with the smallest of
:data:`ROW_CAPACITIES` rows a node that holds them, each copy built once and updated in place
like this one. The dropped rows were inactive, so the problem is the same (the solution
agrees to the solver's tolerance; a test checks it).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from mp_planner.planning.solvers import SOLVERS, OsqpSolver, PiqpSolver, piqp_settings
from mp_planner.planning.tree_records import (
    TreeData,
    TreeLimits,
    TreeShape,
    TreeSolution,
    TreeWeights,
)

INF = np.inf
MIN_PLANNED_SPEED = 0.0  # [m/s] the plan never reverses
INACTIVE_BOUND = -1.0e3  # [m] bound of an unused collision row (0 + s ≥ −1e3 always holds)
ROW_CAPACITIES = (4, 8, 12)
"""Rows a node of the smaller QPs that a ``compact`` QP solves on (its own R beyond them)."""


class _Pattern:
    """A sparse matrix whose entries are listed once as (row, col) and filled by value arrays
    in that order each time; repeated (row, col) pairs are summed."""

    def __init__(self, shape: tuple[int, int], rows: np.ndarray, cols: np.ndarray) -> None:
        self.shape = shape
        keys = cols.astype(np.int64) * shape[0] + rows.astype(np.int64)  # column-major order
        unique, self.inverse = np.unique(keys, return_inverse=True)
        self.nnz = len(unique)
        self.count = len(rows)
        u_rows, u_cols = unique % shape[0], unique // shape[0]
        self.matrix = sp.csc_matrix(
            (np.zeros(self.nnz), (u_rows, u_cols)), shape=shape
        )  # sorted, no duplicates: data order == unique order
        self.matrix.indices = self.matrix.indices.astype(np.int32)
        self.matrix.indptr = self.matrix.indptr.astype(np.int32)
        if self.matrix.nnz != self.nnz:
            raise AssertionError("pattern lost entries while building")

    def fill(self, values: np.ndarray) -> sp.csc_matrix:
        """The matrix with ``values`` [count] (in listing order) as its entries."""
        if values.shape != (self.count,):
            raise ValueError(f"expected {self.count} values, got {values.shape}")
        self.matrix.data = np.bincount(self.inverse, weights=values, minlength=self.nnz)
        return self.matrix


class TreeQp:
    """The QP of the module docstring with a fixed pattern, updated in place each step.

    Args:
        shape: tree sizes.
        weights: cost weights; limits: hard bounds.
        solver: one of :data:`SOLVERS`.
        settings: solver settings (OSQP: eps_abs, eps_rel, max_iter, ...; PIQP: over
            :data:`PIQP_DEFAULTS`, ``kkt_solver`` by name).
        compact: solve each step on the smallest copy of this QP whose rows a node hold the
            step's active rows (see the module docstring).
    """

    def __init__(
        self,
        shape: TreeShape,
        weights: TreeWeights,
        limits: TreeLimits,
        solver: str = "PIQP",
        settings: dict | None = None,
        compact: bool = False,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"unknown QP solver {solver!r}; choose from {SOLVERS}")
        self.shape, self.weights, self.limits, self.solver_name = shape, weights, limits, solver
        self.settings = dict(settings or {})
        # PIQP's settings resolved here (an unknown kkt_solver is refused before any solve);
        # OSQP takes the settings only as the solver, not as PIQP's second chance
        self._piqp = PiqpSolver(piqp_settings(self.settings) if solver == "PIQP" else {})
        self.compact = compact
        self._smaller: dict[int, TreeQp] = {}  # rows a node -> the copy solved on (compact)
        v, r = shape.nodes, shape.rows
        self.parent = shape.parents()
        self.n_var = 8 * v
        self.ix = np.arange(4 * v).reshape(v, 4)  # state variables of node v
        self.iu = 4 * v + np.arange(2 * v).reshape(v, 2)  # control of edge v
        self.isc = 6 * v + np.arange(v)  # collision slack of node v
        self.isl = 7 * v + np.arange(v)  # lane slack of node v
        self._osqp = OsqpSolver(
            self.settings if solver == "OSQP" else {},
            penalty=np.concatenate([self.isc, self.isl]),
            unused_below=INACTIVE_BOUND,
        )
        self._build_cost_pattern()
        self._build_constraint_pattern(v, r)
        self.reset()

    def reset(self) -> None:
        """Drops the solvers' state (PIQP's set-up problem, OSQP's warm start): the next solve
        starts from scratch, as in a new process. Their last bits depend on that state, and a
        closed-loop episode on its last bits."""
        self._piqp.reset()
        self._osqp.reset()  # the solver, or PIQP's second chance
        self.last: TreeSolution | None = None
        for smaller in self._smaller.values():
            smaller.reset()

    # -- patterns ----------------------------------------------------------------------------

    def _build_cost_pattern(self) -> None:
        ix, iu, has_parent = self.ix, self.iu, self.parent >= 0
        pp = self.parent[has_parent]
        rows, cols = [], []
        # node blocks: (x, y) 2 × 2 upper triangle, ψ, v; edge: a, δ and the rate couplings
        for i, j in ((0, 0), (0, 1), (1, 1), (2, 2), (3, 3)):
            rows.append(ix[:, i])
            cols.append(ix[:, j])
        for i in (0, 1):
            rows.append(iu[:, i])
            cols.append(iu[:, i])
            rows.append(iu[pp, i])  # parent's control on its own diagonal (rate term)
            cols.append(iu[pp, i])
            lo, hi = (
                np.minimum(iu[pp, i], iu[has_parent, i]),
                np.maximum(iu[pp, i], iu[has_parent, i]),
            )
            rows.append(lo)
            cols.append(hi)
        self.p_pattern = _Pattern(
            (self.n_var, self.n_var), np.concatenate(rows), np.concatenate(cols)
        )

    def _build_constraint_pattern(self, v: int, r: int) -> None:
        """Equalities (dynamics) then inequalities (rows, lane, rates); box bounds apart."""
        ix, iu, parent = self.ix, self.iu, self.parent
        rows, cols = [], []
        # dynamics: 4 rows per edge; X_v (identity), −A (if parent), −B
        dyn = np.arange(4 * v).reshape(v, 4)
        rows.append(dyn.ravel())
        cols.append(ix.ravel())
        child = np.flatnonzero(parent >= 0)
        r_a = np.repeat(dyn[child], 4, axis=1)  # [c, 16] row of each A entry
        c_a = np.tile(ix[parent[child]], (1, 4))
        rows.append(r_a.ravel())
        cols.append(c_a.ravel())
        rows.append(np.repeat(dyn, 2, axis=1).ravel())
        cols.append(np.tile(iu, (1, 4)).ravel())
        self.n_eq = 4 * v
        self.eq_pattern = _Pattern(
            (self.n_eq, self.n_var), np.concatenate(rows), np.concatenate(cols)
        )
        self._dyn_child = child
        # inequalities
        rows, cols = [], []
        col_rows = np.arange(v * r).reshape(v, r)
        rows += [col_rows.ravel()] * 3
        cols += [np.repeat(ix[:, 0], r), np.repeat(ix[:, 1], r), np.repeat(self.isc, r)]
        base = v * r
        lane_hi = base + np.arange(v)  # nᵀp − s_lat ≤ o + L
        lane_lo = base + v + np.arange(v)  # nᵀp + s_lat ≥ o − L
        rows += [lane_hi, lane_hi, lane_hi, lane_lo, lane_lo, lane_lo]
        cols += [ix[:, 0], ix[:, 1], self.isl, ix[:, 0], ix[:, 1], self.isl]
        base += 2 * v
        rate = base + np.arange(2 * v).reshape(v, 2)  # a and δ rate of edge v
        for i in (0, 1):
            rows += [rate[:, i], rate[child, i]]
            cols += [iu[:, i], iu[parent[child], i]]
        self.n_ineq = base + 2 * v
        self.ineq_pattern = _Pattern(
            (self.n_ineq, self.n_var), np.concatenate(rows), np.concatenate(cols)
        )

    # -- values ------------------------------------------------------------------------------

    def _cost(self, d: TreeData) -> tuple[np.ndarray, np.ndarray]:
        w, om = self.weights, d.weight
        has_parent = self.parent >= 0
        n = d.lane_normal
        two = 2.0 * om
        vals = [
            two * w.lateral * n[:, 0] ** 2,
            two * w.lateral * n[:, 0] * n[:, 1],
            two * w.lateral * n[:, 1] ** 2,
            two * w.heading * np.ones_like(om),
            two * w.speed * np.ones_like(om),
        ]
        q = np.zeros(self.n_var)
        q[self.ix[:, 0]] = -two * w.lateral * d.lane_offset * n[:, 0]
        q[self.ix[:, 1]] = -two * w.lateral * d.lane_offset * n[:, 1]
        q[self.ix[:, 2]] = -two * w.heading * d.heading_ref
        q[self.ix[:, 3]] = -two * w.speed * d.speed_ref
        for i, (mag, rate) in enumerate(
            ((w.acceleration, w.acceleration_rate), (w.steering, w.steering_rate))
        ):
            # own magnitude + rate to the parent edge (or u_prev at the root): om (u − u_p)²
            vals.append(two * (mag + rate))
            vals.append(two[has_parent] * rate)  # parent's diagonal share of the rate term
            vals.append(-two[has_parent] * rate)
            root = ~has_parent
            q[self.iu[root, i]] += -two[root] * rate * d.u_prev[i]
        # not scaled by the node's probability: the penalty stays exact on every branch, so an
        # unlikely branch cannot buy its way through its rows (it did: the ego crept into the
        # junction on the likely branch and stood in the way when the unlikely one happened)
        q[self.isc] = w.slack
        q[self.isl] = w.lateral_slack
        return np.concatenate(vals), q

    def _constraints(self, d: TreeData):
        sh, lim = self.shape, self.limits
        v, r = sh.nodes, sh.rows
        parent, child = self.parent, self._dyn_child
        b_eq = d.offsets.copy()
        root = parent < 0
        b_eq[root] += np.einsum("vij,j->vi", d.a_mats[root], d.x0)
        eq_vals = np.concatenate(
            [
                np.ones(4 * v),
                -d.a_mats[child].reshape(-1),
                -d.b_mats.reshape(-1),
            ]
        )
        ones = np.ones(v * r)
        n_rows = d.row_normals.reshape(v * r, 2)
        ln = d.lane_normal
        jerk, steer_rate = lim.max_jerk * lim.dt, lim.max_steering_rate * lim.dt
        has = parent >= 0
        ineq_vals = [n_rows[:, 0], n_rows[:, 1], ones]
        ineq_vals += [ln[:, 0], ln[:, 1], -np.ones(v), ln[:, 0], ln[:, 1], np.ones(v)]
        for _ in (0, 1):
            ineq_vals += [np.ones(v), -np.ones(int(has.sum()))]
        lower = np.concatenate(
            [
                np.maximum(d.row_bounds.reshape(v * r), INACTIVE_BOUND),
                np.full(v, -INF),
                d.lane_offset - d.lateral_limit,
                self._rate_bound(-jerk, d.u_prev[0], root),
                self._rate_bound(-steer_rate, d.u_prev[1], root),
            ]
        )
        upper = np.concatenate(
            [
                np.full(v * r, INF),
                d.lane_offset + d.lateral_limit,
                np.full(v, INF),
                np.full(v, INF),
                self._rate_bound(steer_rate, d.u_prev[1], root),
            ]
        )
        # rate rows are interleaved (a, δ) per edge in the pattern: reorder the bounds
        k = v * r + 2 * v
        lower[k:] = np.column_stack([lower[k : k + v], lower[k + v :]]).ravel()
        upper[k:] = np.column_stack([upper[k : k + v], upper[k + v :]]).ravel()
        a_min, a_max = lim.acceleration_range
        x_lo = np.full(self.n_var, -INF)
        x_hi = np.full(self.n_var, INF)
        x_lo[self.ix[:, 3]] = MIN_PLANNED_SPEED
        x_lo[self.iu[:, 0]], x_hi[self.iu[:, 0]] = a_min, a_max
        x_lo[self.iu[:, 1]], x_hi[self.iu[:, 1]] = -d.steering_limit, d.steering_limit
        x_lo[self.isc] = 0.0
        x_lo[self.isl], x_hi[self.isl] = 0.0, d.lateral_cap
        return b_eq.ravel(), eq_vals, np.concatenate(ineq_vals), lower, upper, x_lo, x_hi

    @staticmethod
    def _rate_bound(bound: float, u_prev: float, root: np.ndarray) -> np.ndarray:
        return np.where(root, u_prev + bound, bound)

    # -- solving -----------------------------------------------------------------------------

    def solve(self, data: TreeData) -> TreeSolution:
        """Updates every value from ``data`` and solves.

        Raises:
            ValueError: a value is not finite (a bug upstream, never hidden).
        """
        for name in (
            "x0",
            "a_mats",
            "b_mats",
            "offsets",
            "weight",
            "lane_normal",
            "lane_offset",
            "heading_ref",
            "speed_ref",
            "steering_limit",
            "row_normals",
            "u_prev",
        ):
            value = getattr(data, name)
            if not np.all(np.isfinite(value)):
                raise ValueError(f"MPC data {name} is not finite: {value}")
        if np.isnan(data.row_bounds).any() or np.isposinf(data.row_bounds).any():
            raise ValueError("MPC collision bounds hold NaN or +inf")
        if self.compact:
            packed, rows = self._packed(data)
            if rows < self.shape.rows:  # the packed copy holds rows checked above
                self.last = self._smaller_qp(rows)._solve_checked(packed)
                return self.last
        return self._solve_checked(data)

    def _solve_checked(self, data: TreeData) -> TreeSolution:
        """:meth:`solve` on data already checked."""
        start = time.perf_counter()
        p_vals, q = self._cost(data)
        b_eq, eq_vals, ineq_vals, lower, upper, x_lo, x_hi = self._constraints(data)
        p_mat = self.p_pattern.fill(p_vals)
        a_eq = self.eq_pattern.fill(eq_vals)
        g_mat = self.ineq_pattern.fill(ineq_vals)
        args = (p_mat, q, a_eq, b_eq, g_mat, lower, upper, x_lo, x_hi)
        if self.solver_name == "OSQP":
            z, status, cost = self._osqp.solve(*args)
        else:
            z, status, cost = self._piqp.solve(*args)
            if status != "solved":  # PIQP's iteration cap: OSQP on the same data, not a brake
                z, second, cost = self._osqp.solve(*args)
                status = f"solved by OSQP after {status}" if second == "solved" else status
        seconds = time.perf_counter() - start
        v = self.shape.nodes
        if z is None or not np.all(np.isfinite(z)):
            z = np.full(self.n_var, np.nan)
            status = "rejected: non-finite solution" if status.startswith("solved") else status
        self.last = TreeSolution(
            states=z[: 4 * v].reshape(v, 4),
            controls=z[4 * v : 6 * v].reshape(v, 2),
            slack=z[self.isc],
            lateral_slack=z[self.isl],
            status=status,
            seconds=seconds,
            cost=cost,
        )
        return self.last

    def _packed(self, d: TreeData) -> tuple[TreeData, int]:
        """``d`` with each node's active rows (a finite bound) first, cut to
        the smallest capacity that holds the busiest node's; and that capacity (R: none
        smaller holds them)."""
        active = d.row_bounds > INACTIVE_BOUND
        busiest = int(active.sum(axis=1).max())
        fits = [c for c in ROW_CAPACITIES if busiest <= c < self.shape.rows]
        if not fits:
            return d, self.shape.rows
        rows = fits[0]
        order = np.argsort(~active, axis=1, kind="stable")[:, :rows]  # active first, in order

        def cut(values):
            return np.take_along_axis(values, order[..., None] if values.ndim == 3 else order, 1)

        packed = replace(
            d,
            row_normals=cut(d.row_normals),
            row_bounds=cut(d.row_bounds),
        )
        return packed, rows

    def _smaller_qp(self, rows: int) -> TreeQp:
        if rows not in self._smaller:
            sh = self.shape
            self._smaller[rows] = TreeQp(
                TreeShape(sh.horizon, sh.commit, sh.branches, rows),
                self.weights,
                self.limits,
                self.solver_name,
                self.settings,
            )
        return self._smaller[rows]
