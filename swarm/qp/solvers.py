"""Choosing a QP backend by name: :func:`make_solver` (the OSQP-style object) and
:func:`solve_qp` (one call).

Equality rows A x = b (qpsolvers' convention, given by keyword) are eliminated before any
backend runs (:class:`EqualityQPSolver`): x = x₀ + Z u with x₀ the least-norm solution
and Z an orthonormal null-space basis of A (SVD), so every backend, the networks
included, solves an inequality QP in u with the same maths (no equality row split into
two opposite inequalities, whose multipliers a dual network would have to drive apart).
"""

from __future__ import annotations

import time

import numpy as np

from swarm.qp.dual import DualNetworkSolver
from swarm.qp.problem import (
    QPResult,
    QPSolver,
    QPStatus,
    check_vector,
    kkt_residual,
    make_result,
    objective,
    store_update,
    validate_qp,
)

__all__ = [
    "AUTO_DNN_MAX_M",
    "AUTO_DNN_MAX_N",
    "SOLVER_CHOICES",
    "SOLVER_NAMES",
    "EqualityQPSolver",
    "auto_backend",
    "make_solver",
    "solve_qp",
]


SOLVER_NAMES = ("dnn", "pdnn", "exact", "osqp")  # the backends
SOLVER_CHOICES = (*SOLVER_NAMES, "auto")  # what make_solver / solve_qp accept

# solver="auto": the dual network up to this size (the paper's QPs are 12 × 40), daqp above.
# Measured (bench/solver.py section 4, docs/performance.md): from 16 × 32 to 50 × 100 the
# warm-started network is 1.1–2.0× daqp's median on well-conditioned plants (cart, balancing
# robot, LIPM preview) but 3.8–65× (p99 105–185×, some QPs uncertified after 5,000 sweeps) on
# chains of integrators with many active rows (a quadrotor axis: cond(D_A D_Aᵀ) 1e5–1e7), and
# the plant, not the size, decides which; a sweep costs O((m + 2n) n) (2 µs at 16 × 32, 9 µs
# at 50 × 100). daqp's cost follows the active set and stays within 1.3–2.6× of raw daqp
# through the certified adapter on every plant, so "auto" takes it above the paper's size.
AUTO_DNN_MAX_N = 12
AUTO_DNN_MAX_M = 48


def auto_backend(n: int, m_rows: int) -> str:
    """The backend solver="auto" uses for an n-variable QP with m_rows rows of G x <= h:
    "dnn" if n <= AUTO_DNN_MAX_N and m_rows <= AUTO_DNN_MAX_M, else "exact" (daqp)."""
    return "dnn" if int(n) <= AUTO_DNN_MAX_N and int(m_rows) <= AUTO_DNN_MAX_M else "exact"


def make_solver(
    name: str,
    n: int,
    m_rows: int,
    *,
    tol: float = 1e-6,
    max_iter: int | None = None,
    p_eq: int = 0,
    **options: object,
) -> QPSolver:
    """A solver object for QPs with n variables and m_rows rows of G x <= h.

    name in SOLVER_CHOICES ("auto": the backend :func:`auto_backend` picks for (n, m_rows),
    whose object is returned, so its results are that backend's; with p_eq > 0 the pick is
    made on the reduced QP's size); tol: certificate tolerance (∞-norm KKT residual); max_iter:
    sweeps (dnn), iterations (pdnn) or the exact solver's limit (None = backend default).
    p_eq > 0: the QP also has p_eq equality rows A x = b, eliminated by
    :class:`EqualityQPSolver` (its setup/update take A, b). options go to the backend's
    constructor (dnn: omega, polish, polish_after, polish_passes; pdnn: gamma, polish,
    polish_after, record_trajectory, row_norm).
    """
    if name not in SOLVER_CHOICES:
        raise ValueError(f"solver must be one of {SOLVER_CHOICES}; got {name!r}")
    if int(p_eq) < 0:
        raise ValueError(f"p_eq must be >= 0; got {p_eq}")
    if name == "auto" and int(p_eq) == 0:
        name = auto_backend(n, m_rows)
    if int(p_eq) > 0:
        return EqualityQPSolver(name, n, m_rows, int(p_eq), tol=tol, max_iter=max_iter,
                                **options)  # type: ignore[return-value]  # fmt: skip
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
    raise ValueError(f"solver must be one of {SOLVER_CHOICES}; got {name!r}")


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
    A: np.ndarray | None = None,
    b: np.ndarray | None = None,
    **options: object,
) -> QPResult:
    """Solve min ½xᵀPx + qᵀx s.t. Gx <= h, A x = b, lb <= x <= ub (qpsolvers-style).

    P (n, n) SPD, q (n,), G (m, n), h (m,), lb/ub (n,) (None: no rows / unbounded);
    A (p, n), b (p,) equality rows, keyword-only (lb, ub keep their positions, so no
    existing positional call changes meaning); the result's y_eq holds their multipliers.
    solver in {"dnn", "pdnn", "exact", "osqp", "auto"} ("auto": :func:`auto_backend` of
    (n, m), i.e. the dual network up to 12 variables × 48 rows, daqp above; the result is
    that backend's); x0 (n,) / y0 (m,) warm start (the dual
    network ignores x0: its state is the multipliers). ``options`` go to the backend
    (e.g. omega, polish; pdnn: gamma, record_trajectory).
    """
    P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub)
    n, m = q.size, h.size
    if A is not None or b is not None:
        A, b = validate_eq(A, b, n)
        if A.shape[0] > 0:
            s = EqualityQPSolver(solver, n, m, A.shape[0], tol=tol, max_iter=max_iter,
                                 **options)  # fmt: skip
            s.setup(P, q, G, h, lb, ub, A=A, b=b)
            return s.solve(y0=y0)
    s = make_solver(solver, n, m, tol=tol, max_iter=max_iter, **options)
    s.setup(P, q, G, h, lb, ub)
    if x0 is not None:
        x0 = check_vector("x0", x0, n, "(n,)")
        if hasattr(s, "set_x0"):
            s.set_x0(x0)
    return s.solve(y0=y0)


def validate_eq(
    A: object, b: object, n: int, p: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Check and return float64 (A (p, n), b (p,)); both or neither (then p = 0)."""
    if A is None and b is None:
        return np.zeros((0, n)), np.zeros(0)
    if A is None or b is None:
        raise ValueError("A and b must be given together (A (p, n), b (p,))")
    a = np.asarray(A, dtype=np.float64)
    if a.ndim == 1 and a.size == n:
        a = a[None, :]
    if a.ndim != 2 or a.shape[1] != n or (p is not None and a.shape[0] != p):
        want = f"({p}, {n})" if p is not None else f"(p, {n})"
        raise ValueError(f"A must have shape {want}; got shape {a.shape}")
    bb = np.asarray(b, dtype=np.float64).reshape(-1) if np.ndim(b) <= 1 else None
    if bb is None or bb.shape != (a.shape[0],):
        raise ValueError(f"b must have shape (p,) = ({a.shape[0]},); got {np.shape(b)}")
    return np.ascontiguousarray(a), np.ascontiguousarray(bb)


class EqualityQPSolver:
    """min ½xᵀPx + qᵀx s.t. Gx <= h, A x = b, lb <= x <= ub on any backend, by
    null-space elimination, with the OSQP-style lifecycle (setup / update / solve).

    A = U S Vᵀ (SVD), rank r (singular values > max(p, n)·eps·s_max); x₀ = V_r S_r⁻¹U_rᵀb,
    Z = V[:, r:], x = x₀ + Z u. The backend solves the inequality QP in u (k = n − r
    variables): ZᵀPZ (SPD), Zᵀ(P x₀ + q), rows [G Z; Z; −Z] <= [h − G x₀; ub − x₀;
    x₀ − lb] (the bounds become rows; infinite ones have +inf right-hand sides, which
    never activate), so the backend's own presolve (tol-scaled zero rows, e.g. a
    variable that A fixes) applies. Multipliers: y, y_ub, y_lb from the backend's rows;
    y_eq = −(Aᵀ)⁺(P x + q + Gᵀy − y_lb + y_ub) (least squares). The backend certifies at
    tol / √n (‖Z r‖∞ <= ‖r‖₂ <= √k ‖r‖∞), and SOLVED is reported only if the full residual
    (:func:`swarm.qp.problem.kkt_residual` with A, b, y_eq) is <= tol in the original
    coordinates. A is fixed at setup (like G); b changes by update. An inconsistent A x =
    b (residual of x₀ beyond tol·max(1, ‖b‖∞)) is PRIMAL_INFEASIBLE.
    """

    def __init__(self, name: str, n: int, m_rows: int, p_eq: int, *, tol: float = 1e-6,
                 max_iter: int | None = None, **options: object) -> None:  # fmt: skip
        if name not in SOLVER_CHOICES:
            raise ValueError(f"solver must be one of {SOLVER_CHOICES}; got {name!r}")
        if int(n) < 1 or int(m_rows) < 0 or int(p_eq) < 1:
            raise ValueError(f"need n >= 1, m_rows >= 0, p_eq >= 1; got {n}, {m_rows}, {p_eq}")
        if not tol > 0.0:
            raise ValueError(f"tol must be > 0; got {tol}")
        self.name = name
        self.n, self.m, self.p = int(n), int(m_rows), int(p_eq)
        self.tol = float(tol)
        self.max_iter = max_iter
        self._options = options
        self._inner = None
        self._ready = False

    def setup(self, P, q, G=None, h=None, lb=None, ub=None, *, A=None, b=None) -> None:
        """Load the QP (shapes as in swarm.qp.problem.validate_qp; A (p, n), b (p,))."""
        P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub, m_rows=self.m)
        if P.shape != (self.n, self.n):
            raise ValueError(f"P must have shape (n, n) = {(self.n, self.n)}; got {P.shape}")
        A, b = validate_eq(A, b, self.n, self.p)
        self._P, self._q, self._G, self._h = P.copy(), q.copy(), G.copy(), h.copy()
        self._lb, self._ub, self._A, self._b = lb.copy(), ub.copy(), A.copy(), b.copy()
        self._valid = bool(np.isfinite(A).all())
        u, sv, vt = np.linalg.svd(A if self._valid else np.zeros_like(A))
        cut = max(A.shape) * np.finfo(float).eps * (sv[0] if sv.size else 0.0)
        r = int(np.sum(sv > cut)) if sv.size and sv[0] > 0.0 else 0
        self._ur, self._sr, self._vr = u[:, :r], sv[:r], vt[:r].T
        self._Z = np.ascontiguousarray(vt[r:].T)
        k = self.n - r
        self._inner = None
        if k > 0:
            self._inner = make_solver(self.name, k, self.m + 2 * self.n,
                                      tol=self.tol / np.sqrt(self.n), max_iter=self.max_iter,
                                      **self._options)  # fmt: skip
        red = self._reduced()
        if self._inner is not None:
            self._inner.setup(*red)
        self._ready = True

    def update(self, P=None, q=None, h=None, lb=None, ub=None, *, b=None) -> None:
        """Replace some data (same shapes as in setup); the backend keeps its warm start."""
        store_update((self._P, self._q, self._h, self._lb, self._ub), P, q, h, lb, ub)
        if b is not None:
            self._b[:] = check_vector("b", b, self.p, "(p,)")
        red = self._reduced()
        if self._inner is not None:
            self._inner.update(P=red[0] if P is not None else None, q=red[1], h=red[3])

    def _reduced(self):
        P, Z = self._P, self._Z
        with np.errstate(invalid="ignore", over="ignore"):
            self._x0 = self._vr @ ((self._ur.T @ self._b) / self._sr)
            lo, hi = np.minimum(self._lb, self._ub), np.maximum(self._lb, self._ub)
            pu = Z.T @ P @ Z
            pu = 0.5 * (pu + pu.T)
            qu = Z.T @ (P @ self._x0 + self._q)
            gu = np.vstack([self._G @ Z, Z, -Z])
            hu = np.concatenate([self._h - self._G @ self._x0, hi - self._x0, self._x0 - lo])
        return pu, qu, gu, hu, None, None

    def _presolve(self) -> QPStatus | None:
        data = (self._P, self._q, self._G, self._h, self._A, self._b)
        if not self._valid or any(np.isnan(d).any() for d in data):
            return QPStatus.INVALID_INPUT
        if not (np.isfinite(self._P).all() and np.isfinite(self._G).all()):
            return QPStatus.INVALID_INPUT
        thr = self.tol * max(1.0, float(np.abs(self._b).max(initial=0.0)))
        if not np.isfinite(self._b).all() or np.abs(self._A @ self._x0 - self._b).max() > thr:
            return QPStatus.PRIMAL_INFEASIBLE
        return None

    def solve(self, y0: np.ndarray | None = None) -> QPResult:
        """Solve; y0 (m,) multipliers of G x <= h warm-start the backend's G rows."""
        t0 = time.perf_counter_ns()
        if not self._ready:
            raise RuntimeError(f"{self.name}: call setup() before solve()")
        n, m = self.n, self.m
        st = self._presolve()
        if st is not None:
            nan_n = np.full(n, np.nan)
            return make_result(nan_n, st, 0, np.inf, np.nan, np.full(m, np.nan), nan_n.copy(),
                               nan_n.copy(), (time.perf_counter_ns() - t0) * 1e-9, None,
                               np.full(self.p, np.nan))  # fmt: skip
        if self._inner is None:  # A fixes x: x = x₀, checked by the certificate
            x = self._x0.copy()
            y, ylb, yub = np.zeros(m), np.zeros(n), np.zeros(n)
            iters = 0
            viol = max(float(np.max(self._G @ x - self._h, initial=0.0)),
                       float(np.max(self._lb - x, initial=0.0)),
                       float(np.max(x - self._ub, initial=0.0)))  # fmt: skip
            thr = self.tol * max(1.0, float(np.abs(np.concatenate(
                [self._h, self._lb, self._ub, self._b])[np.isfinite(np.concatenate(
                    [self._h, self._lb, self._ub, self._b]))]).max(initial=0.0)))  # fmt: skip
            status = QPStatus.PRIMAL_INFEASIBLE if viol > thr else QPStatus.SOLVED
            traj = None
        else:
            yi0 = None
            if y0 is not None:
                yi0 = np.concatenate([check_vector("y0", y0, m, "(m,)"), np.zeros(2 * n)])
            ri = self._inner.solve(y0=yi0)
            status, iters, traj = ri.status, ri.iterations, ri.trajectory
            x = self._x0 + self._Z @ ri.x
            y, yub, ylb = ri.y[:m], ri.y[m : m + n], ri.y[m + n :]
            if traj is not None:  # (k, kk + m + 2n) states -> [x; λ_G] in original coordinates
                kk = self._Z.shape[1]
                traj = np.hstack([self._x0 + traj[:, :kk] @ self._Z.T, traj[:, kk : kk + m]])
        if status is QPStatus.PRIMAL_INFEASIBLE or not np.isfinite(x).all():
            nan_n = np.full(n, np.nan)
            return make_result(nan_n, status, iters, np.inf, np.nan, np.full(m, np.nan),
                               nan_n.copy(), nan_n.copy(),
                               (time.perf_counter_ns() - t0) * 1e-9, traj,
                               np.full(self.p, np.nan))  # fmt: skip
        r0 = self._P @ x + self._q + self._G.T @ y - ylb + yub
        y_eq = -(self._ur @ ((self._vr.T @ r0) / self._sr))
        res = kkt_residual(self._P, self._q, self._G, self._h, self._lb, self._ub, x, y, ylb,
                           yub, A=self._A, b=self._b, y_eq=y_eq)  # fmt: skip
        if status is QPStatus.SOLVED and not res <= self.tol:
            status = (
                QPStatus.MAX_ITER
                if getattr(self._inner, "name", self.name) in ("dnn", "pdnn")
                else QPStatus.NUMERICAL_ERROR
            )  # never an uncertified SOLVED
        return make_result(x, status, iters, float(res), objective(self._P, self._q, x), y,
                           ylb, yub, (time.perf_counter_ns() - t0) * 1e-9, traj,
                           y_eq)  # fmt: skip
