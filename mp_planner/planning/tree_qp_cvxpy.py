"""The contingency MPC's tree QP written as a cvxpy problem with Parameters: disciplined
parametrized (DPP), compiled once per row count (70–130 ms), solved through cvxpy by PIQP or
OSQP, warm-started.

The problem of :class:`~.tree_qp.TreeQp` (its module docstring: cost, constraints, the
per-node L∞ slacks, both tiers with ``overlap``), written from the formulation:

    variables  X [V, 4] (x, y m; ψ rad; v m/s), U [V, 2] (a m/s², δ rad), s_col, s_lat,
               s_ovl [V] (m), and two that keep it DPP: lat [V] = n_vᵀ(x, y)_v − o_v (m) and
               rate [V, 2] = U_v − U_parent(v) (U_v at the root)
    cost       Σ_v ω_v (w_lat lat² + w_ψ (ψ − ψ_ref)² + w_v (v − v_ref)² + w_a a² + w_δ δ²
               + w_ȧ (rate_a − a_prev)² + w_δ̇ (rate_δ − δ_prev)²)   (u_prev at the root only)
               + Σ_v (w_s s_col + w_l s_lat + w_o s_ovl)

A step sets three Parameters (:class:`_Problem`): the node values (dynamics as stacked
A, B, c multiplied elementwise with the parent states, x₀ folded into the root's offset; lane,
limits, the linear cost terms that carry the references), the non-negative weights ω · w, and
the rows (normals, bounds, speed coefficients, floors; [V R]). A quadratic term is
weight ⊙ square(whole variable): a parameter times a parameter-free expression (DPP), and no
auxiliary variable of cvxpy's. ``compact`` and PIQP's second chance by OSQP are TreeQp's.
cvxpy runs ``import piqp``'s CPU-specific build, not TreeQp's portable one.
"""

from __future__ import annotations

import time
from dataclasses import replace

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from .tree_qp import (
    INACTIVE_BOUND,
    MIN_PLANNED_SPEED,
    PIQP_DEFAULTS,
    ROW_CAPACITIES,
    SOLVERS,
    TreeData,
    TreeLimits,
    TreeShape,
    TreeSolution,
    TreeWeights,
)

OSQP_DEFAULTS = {"eps_abs": 1e-4, "eps_rel": 1e-4, "max_iter": 4000, "polishing": False}
"""TreeQp's OSQP settings (cvxpy's own defaults would polish and ask for 1e-5)."""


def solver_options(solver: str, settings: dict | None) -> dict:
    """The keyword arguments ``problem.solve`` passes on to ``solver``: TreeQp's defaults
    updated with ``settings`` (PIQP's ``kkt_solver`` by name, turned into the enum of the
    ``piqp`` build that cvxpy imports)."""
    if solver == "OSQP":
        return {**OSQP_DEFAULTS, **(settings or {})}
    import piqp

    options = {**PIQP_DEFAULTS, **(settings or {})}
    options.pop("verbose")  # cvxpy's own argument
    options["compute_timings"] = True  # else cvxpy reports PIQP's solve time as 0
    members = piqp.KKTSolver.__members__
    if isinstance(options["kkt_solver"], str):
        if options["kkt_solver"] not in members:
            raise ValueError(f"unknown PIQP kkt_solver {options['kkt_solver']!r}")
        options["kkt_solver"] = members[options["kkt_solver"]]
    return options


def _layout(**widths: int) -> dict[str, slice | int]:
    """Column of each named value in a parameter's columns (an int for a width of 1)."""
    out, start = {}, 0
    for name, width in widths.items():
        out[name] = start if width == 1 else slice(start, start + width)
        start += width
    return out


NODE = _layout(
    a=16,  # a_mats[v].ravel(): entry (i, j) at 4 i + j
    b=8,  # b_mats[v].ravel(): entry (i, k) at 2 i + k
    c=4,  # offsets, with A x₀ added at the root
    linear=4,  # the cost's linear terms of ψ, v, rate_a, rate_δ
    lane_normal=2,
    lane_offset=1,
    lateral_limit=1,
    lateral_cap=1,
    steering_limit=1,
    rate_low=2,  # rate_a, rate_δ ≥ (−j dt, −δ̇ dt; shifted by u_prev at the root)
    rate_high=1,  # rate_δ ≤
)
"""Columns of the [V, 41] node parameter."""
WEIGHT = _layout(x=4, u=2, rate=2, lat=1)
"""Columns of the [V, 9] non-negative weight parameter: ω times each quadratic term's weight
(0 for x and y, which enter through lat)."""


class _Problem:
    """One compiled problem for ``shape`` (its rows R a node). Three Parameters, so that a
    step sets three arrays: ``node`` [V, 41] (:data:`NODE`), ``weight`` [V, 9]
    (:data:`WEIGHT`) and ``row`` [V R, 3 (+ speed) (+ floor)]: normal x, y, bound, node-major.
    """

    def __init__(self, shape: TreeShape, w: TreeWeights, lim: TreeLimits, overlap, speed_rows):
        v, r = shape.nodes, shape.rows
        parent = shape.parents()
        child = np.flatnonzero(parent >= 0)
        # [V, V] picks each node's parent (a zero row at the root); [V R, V] repeats a node's
        # value for each of its rows
        up = sp.csr_matrix((np.ones(len(child)), (child, parent[child])), shape=(v, v))
        each_row = sp.kron(sp.identity(v), np.ones((r, 1)), format="csr")
        self.root, self.overlap, self.w, self.lim = parent < 0, overlap, w, lim
        optional = {"speed": speed_rows, "floor": overlap}
        self.row = _layout(nx=1, ny=1, bound=1, **{k: 1 for k, on in optional.items() if on})
        a_min, a_max = lim.acceleration_range
        x_low, x_high = np.full((v, 4), -np.inf), np.full((v, 4), np.inf)
        x_low[:, 3] = MIN_PLANNED_SPEED
        u_low, u_high = np.full((v, 2), -np.inf), np.full((v, 2), np.inf)
        u_low[:, 0], u_high[:, 0] = a_min, a_max
        zero, inf = np.zeros(v), np.full(v, np.inf)
        # constant bounds: box bounds for PIQP (cvxpy passes them as x_l, x_u), rows for OSQP
        self.x = x = cp.Variable((v, 4), bounds=[x_low, x_high])
        self.u = u = cp.Variable((v, 2), bounds=[u_low, u_high])
        self.s_col = cp.Variable(v, bounds=[zero, inf])
        self.s_lat = cp.Variable(v, bounds=[zero, inf])
        self.s_ovl = cp.Variable(v, bounds=[zero, inf]) if overlap else None
        lat, rate = cp.Variable(v), cp.Variable((v, 2))
        self.node = cp.Parameter((v, 1 + NODE["rate_high"]))
        self.weight = cp.Parameter((v, 1 + WEIGHT["lat"]), nonneg=True)
        self.rows = cp.Parameter((v * r, len(self.row)))

        def node(name):
            return self.node[:, NODE[name]]

        def row(name):
            return self.rows[:, self.row[name]]

        parent_x = up @ x
        dynamics = node("c")
        for j in range(4):  # column j of every A_v times the parent's state j
            dynamics += cp.multiply(node("a")[:, j::4], parent_x[:, j : j + 1] @ np.ones((1, 4)))
        for k in range(2):
            dynamics += cp.multiply(node("b")[:, k::2], u[:, k : k + 1] @ np.ones((1, 4)))
        px, py = each_row @ x[:, 0], each_row @ x[:, 1]  # [V R] each row's node position
        lhs = cp.multiply(row("nx"), px) + cp.multiply(row("ny"), py)
        if speed_rows:
            lhs += cp.multiply(row("speed"), each_row @ x[:, 3])
        n = node("lane_normal")
        lane = cp.multiply(n[:, 0], x[:, 0]) + cp.multiply(n[:, 1], x[:, 1])
        limit = node("lateral_limit") + self.s_lat
        constraints = [
            x == dynamics,
            lhs + each_row @ self.s_col >= row("bound"),
            lat == lane - node("lane_offset"),
            lat <= limit,
            -lat <= limit,
            self.s_lat <= node("lateral_cap"),
            u[:, 1] <= node("steering_limit"),  # not cp.abs: that costs a variable a node
            -u[:, 1] <= node("steering_limit"),
            rate == u - up @ u,
            rate >= node("rate_low"),
            rate[:, 1] <= node("rate_high"),
        ]
        if overlap:
            constraints.append(lhs + each_row @ self.s_ovl >= row("floor"))
        # whole variables squared (a slice would cost cvxpy an auxiliary variable each)
        cost = sum(
            cp.sum(cp.multiply(self.weight[:, WEIGHT[name]], cp.square(z)))
            for name, z in (("x", x), ("u", u), ("rate", rate), ("lat", lat))
        )
        cost += cp.sum(cp.multiply(node("linear"), cp.hstack([x[:, 2:4], rate])))
        cost += w.slack * cp.sum(self.s_col) + w.lateral_slack * cp.sum(self.s_lat)
        if overlap:
            cost += w.overlap_slack * cp.sum(self.s_ovl)
        self.problem = cp.Problem(cp.Minimize(cost), constraints)
        if not self.problem.is_dpp():
            raise AssertionError("the tree QP is not DPP: cvxpy would recompile every step")

    def set(self, d: TreeData) -> None:
        """Fills the Parameters from ``d``, and ``constant``: the objective's constant that
        TreeQp's cost (½zᵀPz + qᵀz) leaves out."""
        w, lim, root = self.w, self.lim, self.root
        om = d.weight
        offsets = d.offsets.copy()
        offsets[root] += d.a_mats[root] @ d.x0
        previous = np.where(root[:, None], d.u_prev, 0.0)  # [V, 2] u_prev at the root
        jerk, steer = lim.max_jerk * lim.dt, lim.max_steering_rate * lim.dt
        node = np.empty(self.node.shape)
        node[:, NODE["a"]] = d.a_mats.reshape(-1, 16)
        node[:, NODE["b"]] = d.b_mats.reshape(-1, 8)
        node[:, NODE["c"]] = offsets
        linear = [w.heading * d.heading_ref, w.speed * d.speed_ref]
        linear += [w.acceleration_rate * previous[:, 0], w.steering_rate * previous[:, 1]]
        node[:, NODE["linear"]] = -2.0 * om[:, None] * np.column_stack(linear)
        node[:, NODE["lane_normal"]] = d.lane_normal
        node[:, NODE["lane_offset"]] = d.lane_offset
        node[:, NODE["lateral_limit"]] = d.lateral_limit
        node[:, NODE["lateral_cap"]] = d.lateral_cap
        node[:, NODE["steering_limit"]] = d.steering_limit
        node[:, NODE["rate_low"]] = previous + np.array([-jerk, -steer])
        node[:, NODE["rate_high"]] = previous[:, 1] + steer
        self.node.value = node
        terms = [0.0, 0.0, w.heading, w.speed, w.acceleration, w.steering]
        terms += [w.acceleration_rate, w.steering_rate, w.lateral]
        self.weight.value = om[:, None] * np.array(terms)
        normals, bounds = d.row_normals, d.row_bounds
        rows = [normals[..., 0], normals[..., 1], np.maximum(bounds, INACTIVE_BOUND)]
        if "speed" in self.row:
            rows.append(d.row_speed if d.row_speed is not None else np.zeros_like(bounds))
        if self.overlap:
            floors = d.row_floors if d.row_floors is not None else np.full_like(bounds, -np.inf)
            rows.append(np.maximum(floors, INACTIVE_BOUND))
        self.rows.value = np.stack([a.ravel() for a in rows], axis=1)
        self.constant = float(w.lateral * np.sum(om * d.lane_offset**2))  # lat includes −o


class TreeQpCvxpy:
    """:class:`~.tree_qp.TreeQp`'s problem and contract through cvxpy (arguments as there;
    ``settings`` over TreeQp's defaults for the solver, passed to ``problem.solve``).

    Attributes:
        last: the last :class:`~.tree_qp.TreeSolution`; ``seconds`` is the whole wall time of
            :meth:`solve` (parameters and ``problem.solve``).
        last_solver_seconds: the solver's own reported time of the last solve (cvxpy's
            ``solver_stats.solve_time``); the rest of ``seconds`` is cvxpy's and this class's.
    """

    def __init__(
        self,
        shape: TreeShape,
        weights: TreeWeights,
        limits: TreeLimits,
        solver: str = "PIQP",
        settings: dict | None = None,
        overlap: bool = False,
        speed_rows: bool = False,
        compact: bool = False,
    ) -> None:
        if solver not in SOLVERS:
            raise ValueError(f"unknown QP solver {solver!r}; choose from {SOLVERS}")
        self.shape, self.weights, self.limits, self.solver_name = shape, weights, limits, solver
        self.options = solver_options(solver, settings)
        self.overlap, self.speed_rows, self.compact = overlap, speed_rows, compact
        self._problems: dict[tuple[int, str], _Problem] = {}
        self.reset()

    def reset(self) -> None:
        """Drops the problems and their solvers' state: the next solve compiles and sets up
        from scratch."""
        self._problems.clear()
        self.last: TreeSolution | None = None
        self.last_solver_seconds = 0.0

    def _problem(self, rows: int, solver: str) -> _Problem:
        if (rows, solver) not in self._problems:
            shape = replace(self.shape, rows=rows)
            self._problems[rows, solver] = _Problem(
                shape, self.weights, self.limits, self.overlap, self.speed_rows
            )
        return self._problems[rows, solver]

    def solve(self, data: TreeData) -> TreeSolution:
        """Sets the Parameters from ``data`` and solves (warm-started).

        Raises:
            ValueError: a value is not finite, or a ``row_speed`` without ``speed_rows``.
        """
        start = time.perf_counter()
        for name in ("x0", "a_mats", "b_mats", "offsets", "weight", "lane_normal", "row_normals"):
            if not np.all(np.isfinite(getattr(data, name))):
                raise ValueError(f"MPC data {name} is not finite")
        if data.row_speed is not None and not self.speed_rows:
            raise ValueError("row_speed given to a QP built without speed_rows")
        rows = self.shape.rows
        if self.compact:
            data, rows = packed(data, self.overlap, rows)
        status, built, solver_seconds = self._solve_with(self.solver_name, rows, data)
        if self.solver_name == "PIQP" and status != "solved":  # TreeQp's second chance
            second, built, more = self._solve_with("OSQP", rows, data)
            solver_seconds += more
            status = f"solved by OSQP after {status}" if second == "solved" else status
        solved = status.startswith("solved")
        v = self.shape.nodes

        def value(var):
            return var.value if solved else np.full(var.shape, np.nan)

        self.last_solver_seconds = solver_seconds
        self.last = TreeSolution(
            states=value(built.x),
            controls=value(built.u),
            slack=value(built.s_col),
            lateral_slack=value(built.s_lat),
            overlap_slack=value(built.s_ovl) if self.overlap else np.zeros(v),
            status=status,
            seconds=time.perf_counter() - start,
            cost=float(built.problem.value) - built.constant if solved else float("inf"),
        )
        return self.last

    def _solve_with(self, solver: str, rows: int, data: TreeData):
        """(status, the problem, solver seconds) of one solve by ``solver``."""
        built = self._problem(rows, solver)
        built.set(data)
        options = self.options if solver == self.solver_name else solver_options(solver, None)
        try:
            built.problem.solve(solver=solver, warm_start=True, **options)
        except cp.SolverError as error:
            return f"{solver.lower()}: {error}", built, 0.0
        seconds = built.problem.solver_stats.solve_time or 0.0
        status = {cp.OPTIMAL: "solved", cp.OPTIMAL_INACCURATE: "solved inaccurate"}.get(
            built.problem.status, f"{solver.lower()}: {built.problem.status}"
        )
        return status, built, seconds


def packed(d: TreeData, overlap: bool, rows: int) -> tuple[TreeData, int]:
    """``d`` with each node's active rows (a finite bound in either tier) first, cut to the
    smallest of :data:`~.tree_qp.ROW_CAPACITIES` below ``rows`` that holds the busiest node's;
    and that count (``rows``: none smaller holds them)."""
    active = d.row_bounds > INACTIVE_BOUND
    if d.row_floors is not None and overlap:
        active |= d.row_floors > INACTIVE_BOUND
    busiest = int(active.sum(axis=1).max())
    fits = [c for c in ROW_CAPACITIES if busiest <= c < rows]
    if not fits:
        return d, rows
    order = np.argsort(~active, axis=1, kind="stable")[:, : fits[0]]

    def cut(values):
        if values is None:
            return None
        return np.take_along_axis(values, order[..., None] if values.ndim == 3 else order, 1)

    cuts = {k: cut(getattr(d, k)) for k in ("row_normals", "row_bounds", "row_floors", "row_speed")}
    return replace(d, **cuts), fits[0]
