"""The QP solvers the planner runs: their names and PIQP's settings (its portable build, the
planner's tolerances and KKT factorization)."""

from __future__ import annotations

import importlib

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
