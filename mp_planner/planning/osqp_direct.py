"""A direct OSQP path for a cvxpy problem that is re-solved with new parameter values.

cvxpy keeps the problem's canonical form; each solve asks it for the QP data with the current
parameters (``get_problem_data``), then updates one persistent OSQP solver in place (values
of P and A, q, l, u) and warm-starts it from the previous solution. cvxpy's own OSQP
warm-start path fails here ("Problem data validation" on update, then stale results); this one
re-runs OSQP's setup whenever the sparsity pattern changes, so an update never mixes
patterns. The cvxpy formulation stays the source of truth: results are unpacked back into the
problem's variables by cvxpy itself, and a test checks them against Clarabel.
"""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import osqp
import scipy.sparse as sp


class DirectOsqp:
    """Solves ``problem`` with a persistent OSQP instance.

    Args:
        problem: a DPP cvxpy problem (QP).
        settings: OSQP settings (eps_abs, eps_rel, max_iter, ...).
    """

    def __init__(self, problem: cp.Problem, settings: dict | None = None) -> None:
        self.problem = problem
        self.settings = {
            "verbose": False,
            "polishing": False,
            "warm_starting": True,
            **(settings or {}),
        }
        self._solver: osqp.OSQP | None = None
        self._pattern: tuple | None = None
        self.setups = 0

    def solve(self) -> str:
        """Solves with the current parameter values; fills the variables; returns the status."""
        data, chain, inverse = self.problem.get_problem_data(cp.OSQP)
        p_mat = sp.csc_matrix(sp.triu(data["P"], format="csc"))
        a_mat = sp.csc_matrix(sp.vstack([data["A"], data["F"]], format="csc"))
        for m in (p_mat, a_mat):
            m.indices = m.indices.astype(np.int32)
            m.indptr = m.indptr.astype(np.int32)
        q = data["q"]
        lower = np.concatenate([data["b"], np.full(len(data["G"]), -np.inf)])
        upper = np.concatenate([data["b"], data["G"]])
        pattern = (
            p_mat.indices.tobytes(),
            p_mat.indptr.tobytes(),
            a_mat.indices.tobytes(),
            a_mat.indptr.tobytes(),
        )
        if self._solver is None or pattern != self._pattern:
            self._solver = osqp.OSQP()
            self._solver.setup(p_mat, q, a_mat, lower, upper, **self.settings)
            self._pattern = pattern
            self.setups += 1
        else:
            self._solver.update(q=q, l=lower, u=upper, Px=p_mat.data, Ax=a_mat.data)
        result = self._solver.solve()
        self.problem.unpack_results(result, chain, inverse)
        return self.problem.status
