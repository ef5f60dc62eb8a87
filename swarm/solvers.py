"""Solver objects for the MPC hot path (OSQP-style lifecycle), one per backend.

    s = make_solver("dnn", n, m_rows, tol=1e-6, max_iter=...)
    s.setup(P, q, G, h, lb, ub)           # once
    s.update(P=..., q=..., h=...)          # per tick, only what changed
    res = s.solve(y0=shifted_multipliers)  # warm start: own previous solution unless y0

Backends: "dnn" (SPEC §6b, default), "pdnn" (SPEC §6, the paper's network), "exact"
(daqp), "osqp" (tests/benchmarks). All return swarm.qp.QPResult and report SOLVED only
with a KKT residual <= tol in the original coordinates.
"""

from __future__ import annotations

from swarm.qp import QPSolver

__all__ = ["SOLVER_NAMES", "make_solver"]

SOLVER_NAMES = ("dnn", "pdnn", "exact", "osqp")


def make_solver(
    name: str,
    n: int,
    m_rows: int,
    *,
    tol: float = 1e-6,
    max_iter: int | None = None,
    **options: object,
) -> QPSolver:
    """A solver object for QPs with n variables and m_rows rows of G x <= h.

    name in SOLVER_NAMES; tol: certificate tolerance (∞-norm KKT residual); max_iter:
    sweeps (dnn), iterations (pdnn) or the exact solver's limit (None = backend default).
    options go to the backend's constructor (dnn: omega, polish, polish_after,
    polish_passes; pdnn: gamma, polish, polish_after, record_trajectory, row_norm).
    """
    if name == "dnn":
        from swarm.dnn import DualNetworkSolver

        return DualNetworkSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    if name == "pdnn":
        from swarm.pdnn import PrimalDualNetworkSolver

        return PrimalDualNetworkSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    if name == "exact":
        from swarm.exact import DaqpSolver

        return DaqpSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    if name == "osqp":
        from swarm.exact import OsqpSolver

        return OsqpSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    raise ValueError(f"solver must be one of {SOLVER_NAMES}; got {name!r}")
