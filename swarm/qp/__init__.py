"""Quadratic programs min ½xᵀPx + qᵀx s.t. Gx <= h, lb <= x <= ub (optionally A x = b), and
their solvers.

- :mod:`swarm.qp.problem`: validation, :class:`QPStatus`, the frozen :class:`QPResult`, KKT
  residuals, dense Cholesky kernels.
- :mod:`swarm.qp.workspace`: the one-array workspace both networks run on, and the
  OSQP-style setup / update / solve lifecycle (:class:`~swarm.qp.workspace.WorkspaceSolver`).
- :mod:`swarm.qp.dual`: the dual projection network (``"dnn"``, the default).
- :mod:`swarm.qp.primal_dual`: the paper's primal-dual projection network (``"pdnn"``).
- :mod:`swarm.qp.active_set`: the certified polish both networks share.
- :mod:`swarm.qp.backends`: daqp (``"exact"``) and OSQP (``"osqp"``) behind the same lifecycle.
- :mod:`swarm.qp.solvers`: :func:`make_solver` and :func:`solve_qp` by backend name (or
  ``"auto"``: the dual network up to 12 × 48, daqp above, :func:`auto_backend`), and
  :class:`EqualityQPSolver`, which adds equality rows A x = b (keyword-only) by a null-space
  elimination in front of any backend.
"""

from swarm.qp.problem import QPResult, QPStatus, kkt_residual
from swarm.qp.solvers import (
    SOLVER_CHOICES,
    SOLVER_NAMES,
    EqualityQPSolver,
    auto_backend,
    make_solver,
    solve_qp,
)

__all__ = [
    "SOLVER_CHOICES",
    "SOLVER_NAMES",
    "EqualityQPSolver",
    "QPResult",
    "QPStatus",
    "auto_backend",
    "kkt_residual",
    "make_solver",
    "solve_qp",
]
