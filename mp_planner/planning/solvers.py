"""The QP solvers the planner runs: their names, PIQP's settings (its portable build, the
planner's tolerances and KKT factorization), and each solver kept set up on one QP's pattern.

Both take the QP as ½ zᵀPz + qᵀz subject to A_eq z = b_eq, lower ≤ G z ≤ upper and
x_lo ≤ z ≤ x_hi (P, A_eq, G sparse CSC with a pattern that never changes), are set up at the
first solve and updated in place after, and answer (z or None, status, objective).
"""

from __future__ import annotations

import importlib

import numpy as np
import scipy.sparse as sp

SOLVERS = ("OSQP", "PIQP")


def portable_piqp():
    """PIQP's portable build (``piqp.piqp_python``), whatever the CPU.

    ``import piqp`` loads the package's AVX-512 or AVX2 build where the CPU has one. The builds
    round differently, and on a hard step near the iteration cap that decides solved or not
    (an emergency brake), so seeded closed-loop runs — the committed references, the table's
    episodes — ended differently on an AVX2-only and an AVX-512 machine. The portable build
    gives every x86-64 machine the same plans; its median solve time was within 1 % of the
    AVX2 build's on 120 recorded planner QPs (2-core AMD EPYC).
    """
    try:
        return importlib.import_module("piqp.piqp_python")
    except ImportError as error:
        raise ImportError(
            "PIQP's portable build piqp.piqp_python is missing from the installed piqp; "
            "the planner pins it for machine-independent plans (pyproject: piqp>=0.6,<0.8)"
        ) from error


PIQP_DEFAULTS = {
    "verbose": False,
    "eps_abs": 1e-5,
    "eps_rel": 1e-5,
    "max_iter": 500,
    "kkt_solver": "sparse_ldlt_cond",
}
"""The planner's PIQP settings. Centimetres, not PIQP's default 1e-8: fewer iterations, and
the iteration cap is met on far fewer steps. The KKT system is factored with the inequality
rows condensed into the primal block (``sparse_ldlt_cond``; PIQP's default ``sparse_ldlt``
keeps them as rows of the system): on recorded ``mpc-multipath`` QPs (312 variables, 936
rows) it solved every one of 380 intersection problems where the default hit the iteration
cap on 10 (each an OSQP second chance or an emergency brake), at a median 0.85–0.9 × the time,
to the same objective (relative 1e-8); docs/benchmarks.md."""


def piqp_settings(overrides: dict) -> dict:
    """:data:`PIQP_DEFAULTS` updated with ``overrides``, ``kkt_solver`` named by its string
    (one of ``piqp.KKTSolver``'s members) turned into PIQP's enum."""
    settings = {**PIQP_DEFAULTS, **overrides}
    kkt = settings["kkt_solver"]
    if isinstance(kkt, str):
        members = portable_piqp().KKTSolver.__members__
        if kkt not in members:
            raise ValueError(f"unknown PIQP kkt_solver {kkt!r}; choose from {sorted(members)}")
        settings["kkt_solver"] = members[kkt]
    return settings


class PiqpSolver:
    """PIQP's portable build, set up at the first solve, updated in place after.

    Args:
        settings: :func:`piqp_settings`' resolved settings.
    """

    def __init__(self, settings: dict) -> None:
        self.settings = settings
        self.reset()

    def reset(self) -> None:
        """Drops the set-up problem: the next solve starts from scratch."""
        self.solver = None

    def solve(self, p_mat, q, a_eq, b_eq, g_mat, lower, upper, x_lo, x_hi):
        piqp = portable_piqp()
        if self.solver is None:
            self.solver = piqp.SparseSolver()
            for key, value in self.settings.items():
                setattr(self.solver.settings, key, value)
            self.solver.setup(p_mat, q, a_eq, b_eq, g_mat, lower, upper, x_lo, x_hi)
        else:
            self.solver.update(p_mat, q, a_eq, b_eq, g_mat, lower, upper, x_lo, x_hi)
        status = self.solver.solve()
        if status != piqp.PIQP_SOLVED:
            return None, f"piqp: {status.name if hasattr(status, 'name') else status}", float("inf")
        return np.array(self.solver.result.x), "solved", float(self.solver.result.info.primal_obj)


OSQP_DEFAULTS = {
    "verbose": False,
    "polishing": False,
    "warm_starting": True,
    "eps_abs": 1e-4,
    "eps_rel": 1e-4,
    "max_iter": 4000,
}
"""The planner's OSQP settings (docs/experiments/osqp_settings.md)."""


class OsqpSolver:
    """OSQP, its constraints stacked as one [A_eq; G; I] matrix, set up at the first solve and
    updated in place (warm-started from its last solution) after.

    Two parts of the planner's QP cost OSQP's ADMM iterations that they do not cost PIQP, and
    it gets them in the form it needs (docs/experiments/osqp_formulation.md):

    - Unused rows. An inequality whose lower bound is at or below ``unused_below`` (the fixed
      pattern's placeholder rows, bound −1e3 m) goes to OSQP as free (−∞), and OSQP gives a
      free row the smallest step size instead of adapting one to a row that never binds.
    - Exact penalties. OSQP divides the whole cost by the larger of its mean curvature and
      its largest linear coefficient, so slack penalties of 300 and 1,000 beside tracking
      terms of order ten flatten the curvature it iterates on. It first solves with the
      ``penalty`` variables' costs scaled down to the largest other linear coefficient.
      Where every penalty variable then stays within
      ``penalty_tolerance`` of 0 that is the solution with the true costs too (the two
      objectives agree where the penalty variables are 0 and the true one is no lower
      anywhere, so a lighter penalty the solution does not use is not needed); otherwise it
      solves again with the true costs, warm-started from the first. The objective returned is
      the true one.

    Args:
        settings: over :data:`OSQP_DEFAULTS`.
        penalty: indices of the variables that carry an exact penalty (non-negative slacks
            with a linear cost); none: one solve with the costs as given.
        unused_below: lower bounds at or below it mark unused rows (None: none).
        penalty_tolerance: the largest penalty variable a first solve may keep.
    """

    def __init__(
        self,
        settings: dict,
        penalty: np.ndarray | None = None,
        unused_below: float | None = None,
        penalty_tolerance: float = 1e-2,
    ) -> None:
        self.settings = {**OSQP_DEFAULTS, **settings}
        self.penalty = np.asarray(penalty if penalty is not None else [], dtype=np.int64)
        self.unused_below = unused_below
        self.penalty_tolerance = penalty_tolerance
        self.reset()

    def reset(self) -> None:
        """Drops the set-up problem and its warm start."""
        self.solver = None

    def solve(self, p_mat, q, a_eq, b_eq, g_mat, lower, upper, x_lo, x_hi):
        import osqp

        if self.unused_below is not None:
            lower = np.where(lower <= self.unused_below, -np.inf, lower)
        eye = sp.identity(p_mat.shape[0], format="csc")
        a_all = sp.vstack([a_eq, g_mat, eye], format="csc")
        a_all.indices = a_all.indices.astype(np.int32)
        a_all.indptr = a_all.indptr.astype(np.int32)
        l_all = np.concatenate([b_eq, lower, x_lo])
        u_all = np.concatenate([b_eq, upper, x_hi])
        q_first = self._lighter(q)
        if self.solver is None:
            self.solver = osqp.OSQP()
            self.solver.setup(p_mat, q_first, a_all, l_all, u_all, **self.settings)
        else:
            self.solver.update(q=q_first, l=l_all, u=u_all, Px=p_mat.data, Ax=a_all.data)
        result = self.solver.solve(raise_error=False)
        if q_first is not q and not (
            result.info.status == "solved"
            and np.all(result.x[self.penalty] <= self.penalty_tolerance)
        ):
            self.solver.update(q=q)
            q_first = q
            result = self.solver.solve(raise_error=False)
        status = result.info.status
        solved = status in ("solved", "solved inaccurate")
        cost = float(result.info.obj_val + (q - q_first) @ result.x) if solved else float("inf")
        return (result.x if solved else None), ("solved" if status == "solved" else status), cost

    def _lighter(self, q: np.ndarray) -> np.ndarray:
        """``q`` with the penalty costs scaled down to the largest other |coefficient| (at
        least 1), or ``q`` itself where they are no larger."""
        if not len(self.penalty):
            return q
        rest = np.delete(np.abs(q), self.penalty)
        ceiling = max(float(rest.max()) if len(rest) else 0.0, 1.0)
        largest = float(np.abs(q[self.penalty]).max())
        if largest <= ceiling:
            return q
        lighter = q.copy()
        lighter[self.penalty] *= ceiling / largest
        return lighter
