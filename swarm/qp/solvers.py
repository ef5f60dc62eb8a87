"""Choosing a QP backend by name: :func:`make_solver` (the OSQP-style object) and
:func:`solve_qp` (one call)."""

from __future__ import annotations

import numpy as np

from swarm.qp.dual import DualNetworkSolver
from swarm.qp.problem import QPResult, QPSolver, check_vector, validate_qp

__all__ = ["SOLVER_NAMES", "make_solver", "solve_qp"]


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
        return DualNetworkSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    if name == "pdnn":
        from swarm.qp.primal_dual import PrimalDualNetworkSolver

        return PrimalDualNetworkSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    if name == "exact":
        from swarm.qp.backends import DaqpSolver

        return DaqpSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    if name == "osqp":
        from swarm.qp.backends import OsqpSolver

        return OsqpSolver(n, m_rows, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    raise ValueError(f"solver must be one of {SOLVER_NAMES}; got {name!r}")


def solve_qp(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    *,
    solver: str = "dnn",
    tol: float = 1e-6,
    max_iter: int | None = None,
    x0: np.ndarray | None = None,
    y0: np.ndarray | None = None,
    **options: object,
) -> QPResult:
    """Solve min ½xᵀPx + qᵀx s.t. Gx <= h, lb <= x <= ub (qpsolvers-style convention).

    P (n, n) SPD, q (n,), G (m, n), h (m,), lb/ub (n,) (None: no rows / unbounded).
    solver in {"dnn", "pdnn", "exact", "osqp"}; x0 (n,) / y0 (m,) warm start (the dual
    network ignores x0: its state is the multipliers). ``options`` go to the backend
    (e.g. omega, polish; pdnn: gamma, record_trajectory).
    """
    P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub)
    n, m = q.size, h.size
    s = make_solver(solver, n, m, tol=tol, max_iter=max_iter, **options)
    s.setup(P, q, G, h, lb, ub)
    if x0 is not None:
        x0 = check_vector("x0", x0, n, "(n,)")
        if hasattr(s, "set_x0"):
            s.set_x0(x0)
    return s.solve(y0=y0)
