"""Shared types, input validation and the KKT certificate of every QP backend.

All backends solve the strictly convex QP of maths §5-6 (paper eq 15-18)

    min ½ xᵀPx + qᵀx   s.t.   G x <= h,   lb <= x <= ub

with P (n, n) symmetric positive definite, G (m, n), h (m,), lb/ub (n,) (±inf allowed).
Units are those of the caller (for the MPC: ζ = [ΔU; ε] in the error-model input units).

The certificate (maths §6 "stop on the natural residual in the original coordinates") is
the natural residual of the KKT mixed complementarity system, in the caller's coordinates:

    r_stat = P x + q + Gᵀy − y_lb + y_ub                  (stationarity, free x)
    r_G    = min(y,    h − G x)                            (row feasibility ⟂ y >= 0)
    r_lb   = min(y_lb, x − lb),   r_ub = min(y_ub, ub − x) (bound feasibility ⟂ y_b >= 0)
    residual = ‖[r_stat; r_G; r_lb; r_ub]‖∞

It is zero iff (x, y, y_lb, y_ub) is a KKT point, i.e. iff x is THE minimiser (strict
convexity). A backend may only report SOLVED when this number is <= tol.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from swarm.runtime.jit import njit

__all__ = [
    "QPResult",
    "QPSolver",
    "QPStatus",
    "kkt_residual",
    "make_result",
    "mpc_qp",
    "natural_residual",
    "objective",
    "random_qp",
    "validate_qp",
]


class QPStatus(enum.Enum):
    """Outcome of a solve. Only SOLVED carries a certified (residual <= tol) answer."""

    SOLVED = 0
    MAX_ITER = 1
    PRIMAL_INFEASIBLE = 2
    NUMERICAL_ERROR = 3
    INVALID_INPUT = 4
    NOT_RUN = 5  # no QP was solved: the controller's approach law flew the sample


# Integer codes used inside numba kernels (= QPStatus.value) and their enum.
SOLVED, MAX_ITER, INFEASIBLE, NUMERICAL, INVALID = 0, 1, 2, 3, 4
STATUS_BY_CODE = (
    QPStatus.SOLVED,
    QPStatus.MAX_ITER,
    QPStatus.PRIMAL_INFEASIBLE,
    QPStatus.NUMERICAL_ERROR,
    QPStatus.INVALID_INPUT,
    QPStatus.NOT_RUN,
)


@dataclass(frozen=True, slots=True)
class QPResult:
    """Solution of one QP, in the caller's (original) coordinates.

    x : (n,) primal solution. y : (m,) multipliers of G x <= h (>= 0). y_lb, y_ub : (n,)
    multipliers of lb <= x and x <= ub (>= 0; 0 where the bound is infinite).
    iterations : network iterations (sweeps for the dual network, 0 when the μ = 0 output
    was already optimal), or the exact solver's own count. residual : ∞-norm KKT natural
    residual (module docstring). objective : ½xᵀPx + qᵀx. solve_time_s : wall time [s].
    trajectory : pdnn with record_trajectory only: (k, n + m) network states [x; λ] in
    original coordinates, row 0 the initial state, k = iterations + 1 (+ 1 if the polish
    finished: its solution is appended). y_eq : (p,) free-sign multipliers of A x = b when
    the QP has equality rows (swarm.qp.solvers.solve_qp's A, b), else None.
    """

    x: np.ndarray
    status: QPStatus
    iterations: int
    residual: float
    objective: float
    y: np.ndarray
    y_lb: np.ndarray
    y_ub: np.ndarray
    solve_time_s: float
    trajectory: np.ndarray | None = None
    y_eq: np.ndarray | None = None

    @property
    def solved(self) -> bool:
        """True iff status is SOLVED (residual certified <= tol)."""
        return self.status is QPStatus.SOLVED


_SLOT_SETTERS = tuple(
    QPResult.__dict__[f].__set__
    for f in ("x", "status", "iterations", "residual", "objective", "y", "y_lb", "y_ub",
              "solve_time_s", "trajectory", "y_eq")
)  # fmt: skip


def make_result(
    x: np.ndarray,
    status: QPStatus,
    iterations: int,
    residual: float,
    objective: float,
    y: np.ndarray,
    y_lb: np.ndarray,
    y_ub: np.ndarray,
    solve_time_s: float,
    trajectory: np.ndarray | None = None,
    y_eq: np.ndarray | None = None,
) -> QPResult:
    """QPResult(...) without the frozen-dataclass __init__ (≈ 0.6 µs instead of 1.3 µs on
    the MPC hot path); the instance is the same frozen, slotted object."""
    r = object.__new__(QPResult)
    s = _SLOT_SETTERS
    s[0](r, x)
    s[1](r, status)
    s[2](r, iterations)
    s[3](r, residual)
    s[4](r, objective)
    s[5](r, y)
    s[6](r, y_lb)
    s[7](r, y_ub)
    s[8](r, solve_time_s)
    s[9](r, trajectory)
    s[10](r, y_eq)
    return r


class QPSolver(Protocol):
    """OSQP-style lifecycle used on the MPC hot path (see :func:`swarm.qp.solvers.make_solver`).

    ``setup`` once, ``update`` the changed data each tick, ``solve`` warm-starting from the
    previous solution unless row multipliers ``y0`` (m,) are given.
    """

    name: str
    n: int
    m: int

    def setup(
        self,
        P: np.ndarray,
        q: np.ndarray,
        G: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None: ...

    def update(
        self,
        P: np.ndarray | None = None,
        q: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None: ...

    def solve(self, y0: np.ndarray | None = None) -> QPResult: ...


# ---------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------


def _as_float_array(name: str, value: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    """Return value as a C-contiguous float64 array of exactly ``shape`` or raise ValueError."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a numeric array of shape {what}; got {value!r}") from exc
    if arr.shape != shape:
        raise ValueError(f"{name} must have shape {what} = {shape}; got shape {arr.shape}")
    return np.ascontiguousarray(arr)


def validate_qp(
    P: object,
    q: object,
    G: object | None = None,
    h: object | None = None,
    lb: object | None = None,
    ub: object | None = None,
    *,
    m_rows: int | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Check shapes and return float64 C-contiguous (P, q, G, h, lb, ub).

    P : (n, n); q : (n,); G : (m, n) or None (then m = 0); h : (m,), required with G;
    lb, ub : (n,) or None (-inf / +inf). ``m_rows`` pins m (solver objects). Raises
    ValueError naming the argument and the expected shape. Values (NaN, lb > ub, an
    indefinite P) are not errors here: the backends report them as a status.
    """
    p_arr = np.asarray(P, dtype=np.float64) if P is not None else None
    if p_arr is None or p_arr.ndim != 2 or p_arr.shape[0] != p_arr.shape[1]:
        got = None if p_arr is None else p_arr.shape
        raise ValueError(f"P must be a square 2-D array of shape (n, n); got shape {got}")
    n = p_arr.shape[0]
    if n == 0:
        raise ValueError("P must have shape (n, n) with n >= 1; got shape (0, 0)")
    p_arr = np.ascontiguousarray(p_arr)
    q_arr = _as_float_array("q", q, (n,), "(n,)")
    if G is None:
        if h is not None and np.size(h) != 0:
            raise ValueError("h was given without G; G must have shape (m, n)")
        m = 0 if m_rows is None else m_rows
        if m != 0:
            raise ValueError(f"G must have shape (m, n) = ({m}, {n}); got None")
        g_arr = np.zeros((0, n))
        h_arr = np.zeros(0)
    else:
        g_raw = np.asarray(G, dtype=np.float64)
        if g_raw.ndim != 2 or g_raw.shape[1] != n:
            raise ValueError(f"G must have shape (m, n) with n = {n}; got shape {g_raw.shape}")
        m = g_raw.shape[0]
        if m_rows is not None and m != m_rows:
            raise ValueError(f"G must have shape (m, n) = ({m_rows}, {n}); got {g_raw.shape}")
        g_arr = np.ascontiguousarray(g_raw)
        if h is None:
            raise ValueError(f"h must have shape (m,) = ({m},) when G is given; got None")
        h_arr = _as_float_array("h", h, (m,), "(m,)")
    lb_arr = np.full(n, -np.inf) if lb is None else _as_float_array("lb", lb, (n,), "(n,)")
    ub_arr = np.full(n, np.inf) if ub is None else _as_float_array("ub", ub, (n,), "(n,)")
    return p_arr, q_arr, g_arr, h_arr, lb_arr, ub_arr


def check_vector(name: str, value: object, size: int, what: str) -> np.ndarray:
    """Hot-path shape check for ``update``: value must be (size,) (``what`` names it)."""
    arr = value if isinstance(value, np.ndarray) else np.asarray(value, dtype=np.float64)
    if arr.shape != (size,):
        raise ValueError(f"{name} must have shape {what} = ({size},); got shape {arr.shape}")
    return arr


def store_update(
    into: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    P: object = None,
    q: object = None,
    h: object = None,
    lb: object = None,
    ub: object = None,
) -> None:
    """``update``'s shape checks and copies: the given parts of a QP written in place into a
    solver's own arrays ``into`` = (P (n, n), q (n,), h (m,), lb (n,), ub (n,)); None keeps one.
    Raises ValueError on a shape mismatch."""
    P_, q_, h_, lb_, ub_ = into
    n, m = q_.size, h_.size
    if P is not None:
        P = P if isinstance(P, np.ndarray) else np.asarray(P, dtype=np.float64)
        if P.shape != (n, n):
            raise ValueError(f"P must have shape (n, n) = {(n, n)}; got {P.shape}")
        P_[:] = P
    if q is not None:
        q_[:] = check_vector("q", q, n, "(n,)")
    if h is not None:
        h_[:] = check_vector("h", h, m, "(m,)")
    if lb is not None:
        lb_[:] = check_vector("lb", lb, n, "(n,)")
    if ub is not None:
        ub_[:] = check_vector("ub", ub, n, "(n,)")


# ---------------------------------------------------------------------------------------
# Certificate (numpy reference form; the compiled twin below is used by the backends)
# ---------------------------------------------------------------------------------------


def kkt_residual(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None,
    h: np.ndarray | None,
    lb: np.ndarray | None,
    ub: np.ndarray | None,
    x: np.ndarray,
    y: np.ndarray | None,
    y_lb: np.ndarray | None,
    y_ub: np.ndarray | None,
    *,
    A: np.ndarray | None = None,
    b: np.ndarray | None = None,
    y_eq: np.ndarray | None = None,
) -> float:
    """∞-norm KKT natural residual (module docstring) in the given coordinates.

    P (n, n), q (n,), G (m, n), h (m,), lb/ub (n,) as in :func:`validate_qp`; x (n,);
    y (m,) row multipliers; y_lb, y_ub (n,) bound multipliers (None = zeros).
    With equality rows A (p, n) x = b (p,) and their free multipliers y_eq (p,) (None =
    zeros), stationarity gains Aᵀy_eq and the residual A x − b joins the vector.
    Returns inf if any input is NaN.
    """
    P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub)
    n, m = q.size, h.size
    x = _as_float_array("x", x, (n,), "(n,)")
    y = np.zeros(m) if y is None else _as_float_array("y", y, (m,), "(m,)")
    y_lb = np.zeros(n) if y_lb is None else _as_float_array("y_lb", y_lb, (n,), "(n,)")
    y_ub = np.zeros(n) if y_ub is None else _as_float_array("y_ub", y_ub, (n,), "(n,)")
    parts = [P @ x + q + G.T @ y - y_lb + y_ub]
    if A is not None:
        A = np.asarray(A, dtype=np.float64).reshape(-1, n)
        b = _as_float_array("b", b, (A.shape[0],), "(p,)")
        ye = np.zeros(A.shape[0]) if y_eq is None else _as_float_array(
            "y_eq", y_eq, (A.shape[0],), "(p,)")  # fmt: skip
        parts[0] = parts[0] + A.T @ ye
        parts.append(A @ x - b)
    with np.errstate(invalid="ignore"):
        parts.append(np.minimum(y, h - G @ x))
        parts.append(np.minimum(y_lb, x - lb))
        parts.append(np.minimum(y_ub, ub - x))
    r = np.concatenate(parts)
    if np.isnan(r).any():
        return float("inf")
    return float(np.max(np.abs(r), initial=0.0))


def natural_residual(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None,
    h: np.ndarray | None,
    lb: np.ndarray | None,
    ub: np.ndarray | None,
    x: np.ndarray,
    lam: np.ndarray | None,
) -> float:
    """‖e(ξ)‖∞ of maths §6: e(ξ) = ξ − P_Ω(ξ − (Hξ + p)), ξ = [x; λ], bounds by projection.

    H = [[P, Gᵀ], [−G, 0]], p = [q; h], Ω = [lb, ub] × [0, ∞)^m. x (n,), lam (m,).
    Zero iff (x, λ) is a KKT point; used by pdnn and by the tests as a second certificate.
    """
    P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub)
    lam = np.zeros(h.size) if lam is None else _as_float_array("lam", lam, (h.size,), "(m,)")
    x = _as_float_array("x", x, (q.size,), "(n,)")
    fx = P @ x + q + G.T @ lam
    ex = x - np.clip(x - fx, lb, ub)
    with np.errstate(invalid="ignore"):
        el = lam - np.maximum(0.0, lam - (h - G @ x))
    r = np.concatenate([ex, el])
    if np.isnan(r).any():
        return float("inf")
    return float(np.max(np.abs(r), initial=0.0))


def objective(P: np.ndarray, q: np.ndarray, x: np.ndarray) -> float:
    """½ xᵀPx + qᵀx for P (n, n), q (n,), x (n,)."""
    return float(0.5 * x @ P @ x + q @ x)


@njit(
    export="f8(f8[:, :], f8[:], f8[:, :], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:], f8[:])"
)
def kkt_residual_nb(P, q, G, h, lb, ub, x, y, ylb, yub, work):
    """Compiled twin of :func:`kkt_residual` (same definition; NaN -> inf).

    work : (n,) scratch. Allocation-free and row-major (G is read by rows, zero
    multipliers skipped), so it is cheap enough to certify every candidate.
    """
    n = q.shape[0]
    m = h.shape[0]
    res = 0.0
    for i in range(n):
        acc = q[i] - ylb[i] + yub[i]
        for j in range(n):
            acc += P[i, j] * x[j]
        work[i] = acc
    for r in range(m):
        sl = h[r]
        yr = y[r]
        for j in range(n):
            sl -= G[r, j] * x[j]
        if yr != 0.0:
            for j in range(n):
                work[j] += G[r, j] * yr
        a = abs(yr if yr < sl else sl)
        if not a <= res:  # also catches NaN
            res = a
    for i in range(n):
        a = abs(work[i])
        if not a <= res:
            res = a
        sl = x[i] - lb[i]
        a = abs(ylb[i] if ylb[i] < sl else sl)
        if not a <= res:
            res = a
        sl = ub[i] - x[i]
        a = abs(yub[i] if yub[i] < sl else sl)
        if not a <= res:
            res = a
    if res != res:
        return np.inf
    return res


@njit(export="f8(f8[:, :], f8[:], f8[:])")
def objective_nb(P, q, x):
    """½ xᵀPx + qᵀx, compiled."""
    n = q.shape[0]
    acc = 0.0
    for i in range(n):
        t = 0.0
        for j in range(n):
            t += P[i, j] * x[j]
        acc += x[i] * (0.5 * t + q[i])
    return acc


# ---------------------------------------------------------------------------------------
# Small dense kernels shared by the compiled backends
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def cholesky(P, L, n):
    """Lower Cholesky P = LLᵀ in place of L; False if P is not (numerically) SPD."""
    for j in range(n):
        d = P[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 1e-300:  # also rejects NaN
            return False
        d = np.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            a = P[i, j]
            for k in range(j):
                a -= L[i, k] * L[j, k]
            L[i, j] = a / d
        for i in range(j):
            L[i, j] = 0.0
    return True


@njit(cache=True)
def fwd_solve(L, b, out, n):
    """out = L⁻¹ b (L lower triangular)."""
    for i in range(n):
        a = b[i]
        for k in range(i):
            a -= L[i, k] * out[k]
        out[i] = a / L[i, i]


@njit(cache=True)
def bwd_solve(L, b, out, n):
    """out = L⁻ᵀ b (L lower triangular)."""
    for i in range(n - 1, -1, -1):
        a = b[i]
        for k in range(i + 1, n):
            a -= L[k, i] * out[k]
        out[i] = a / L[i, i]


# A row of G whose (whitened) norm is at most ZERO_ROW_REL times the largest row norm of
# the QP is numerically zero: cancellation noise (~1e-16 relative) must not become a
# constraint with a random direction. Such a row is dropped, or proves infeasibility.
ZERO_ROW_REL = 1e-14


@njit(cache=True)
def feas_threshold(h, lb, ub, tol):
    """Slack below which a presolve test may call the QP infeasible: tol·max(1, |h|∞, |lb|∞,
    |ub|∞) over finite entries.

    It is >= tol, so an infeasibility reported on it (0ᵀx <= h_r with h_r < −thr, lb_i >
    ub_i + thr) is one that no x meets within the certificate's tol; and it grows with
    the data because the round-off in h, lb, ub does (h_r = −2.8e-17 is 0, not < 0).
    """
    a = 1.0
    for r in range(h.shape[0]):
        v = abs(h[r])
        if v > a and v < np.inf:
            a = v
    for i in range(lb.shape[0]):
        v = abs(lb[i])
        if v > a and v < np.inf:
            a = v
        v = abs(ub[i])
        if v > a and v < np.inf:
            a = v
    return tol * a


@njit(cache=True)
def check_data(P, q, G, h, lb, ub, check_matrices, tol):
    """Value checks (shapes were checked in Python): returns -1 if fine, else a status.

    lb_i > ub_i is INFEASIBLE only beyond :func:`feas_threshold` (tol-scaled); a crossing
    by round-off is a fixed variable, which the bound rows treat as [ub_i, lb_i]."""
    n = q.shape[0]
    m = h.shape[0]
    if check_matrices:
        for i in range(n):
            for j in range(n):
                if not np.isfinite(P[i, j]):
                    return INVALID
                # maths §6 needs a symmetric P (the Cholesky reads its lower triangle).
                if abs(P[i, j] - P[j, i]) > 1e-10 * (abs(P[i, i]) + abs(P[j, j])):
                    return INVALID
        for r in range(m):
            for j in range(n):
                if not np.isfinite(G[r, j]):
                    return INVALID
    for i in range(n):
        if not np.isfinite(q[i]) or lb[i] != lb[i] or ub[i] != ub[i]:
            return INVALID
    for r in range(m):
        if h[r] != h[r]:
            return INVALID
    thr = -1.0  # computed only if some bounds cross
    for i in range(n):
        if lb[i] == np.inf or ub[i] == -np.inf:
            return INFEASIBLE
        if lb[i] > ub[i]:
            if thr < 0.0:
                thr = feas_threshold(h, lb, ub, tol)
            if lb[i] - ub[i] > thr:
                return INFEASIBLE
    for r in range(m):
        if h[r] == -np.inf:
            return INFEASIBLE
    return -1


# ---------------------------------------------------------------------------------------
# Test problems (used by the tests and bench/solver.py; not by the controller)
# ---------------------------------------------------------------------------------------


def random_qp(
    rng: np.random.Generator,
    n: int,
    m: int,
    *,
    cond: float = 1e2,
    bounds: bool = True,
    q_scale: float = 10.0,
    tight: float = 1.0,
) -> tuple[np.ndarray, ...]:
    """A feasible, strictly convex random QP (P, q, G, h, lb, ub).

    P = U diag(logspace(0, log10 cond)) Uᵀ; G Gaussian; a random point x_f is strictly
    feasible (h = G x_f + tight·U[0, 1]), so the QP is always feasible; small ``tight``
    and large ``q_scale`` make many rows active. Bounds |x − x_f| <= tight·(0.5 + U[0, 1])
    on roughly half the variables when ``bounds``.
    """
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    eig = np.logspace(0.0, np.log10(cond), n)
    P = (u * eig) @ u.T
    P = 0.5 * (P + P.T)
    q = q_scale * rng.standard_normal(n)
    G = rng.standard_normal((m, n))
    xf = rng.standard_normal(n)
    h = G @ xf + tight * rng.uniform(0.0, 1.0, m)
    lb = np.full(n, -np.inf)
    ub = np.full(n, np.inf)
    if bounds:
        which = rng.uniform(size=n) < 0.5
        lb[which] = xf[which] - tight * (0.5 + rng.uniform(size=which.sum()))
        which = rng.uniform(size=n) < 0.5
        ub[which] = xf[which] + tight * (0.5 + rng.uniform(size=which.sum()))
    return P, q, G, h, lb, ub


def mpc_qp(
    rng: np.random.Generator,
    *,
    n_c: int = 5,
    v_r: float = 15.7,
    omega_r: float = 0.0314,
    dt_s: float = 0.5,
    q_scale: float = 10.0,
    bound_scale: float = 1.0,
) -> tuple[np.ndarray, ...]:
    """A QP with the MPC structure of maths §5 (n = 2 Nc + 2, m = 8 Nc), random data.

    P = blkdiag(ΘᵀQ̄Θ + R̄, diag(10, 10)) from the error model at (v_r [m/s], ω_r
    [rad/s], τ = dt_s [s]), Q = 5 I3, R = I2, Np = Nc; rows [Ĩ, −V1, 0], [−Ĩ, −V1, 0],
    [I, 0, −V2], [−I, 0, −V2]; 0 <= ε <= 1. q = ΘᵀQ̄Φx̃ for a random augmented state
    x̃ = [e; u(k−1)] (large ``q_scale`` -> many active rows); u(k−1) is drawn inside the box so
    ζ = 0 is feasible; ``bound_scale`` < 1 tightens U_max and ΔU_max.
    The tracking error is e = [q_scale·N(0,1) m, q_scale·N(0,1) m, U(−0.5, 0.5) rad].
    """
    n_p = n_c
    a = np.array([[0.0, omega_r, 0.0], [-omega_r, 0.0, v_r], [0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    a_bar = np.eye(3) + dt_s * a
    b_bar = dt_s * b
    at = np.block([[a_bar, b_bar], [np.zeros((2, 3)), np.eye(2)]])
    bt = np.vstack([b_bar, np.eye(2)])
    ct = np.hstack([np.eye(3), np.zeros((3, 2))])
    phi = np.vstack([ct @ np.linalg.matrix_power(at, j + 1) for j in range(n_p)])
    theta = np.zeros((3 * n_p, 2 * n_c))
    for j in range(n_p):
        for col in range(min(j + 1, n_c)):
            blk = ct @ np.linalg.matrix_power(at, j - col) @ bt
            theta[3 * j : 3 * j + 3, 2 * col : 2 * col + 2] = blk
    qbar = np.kron(np.eye(n_p), 5.0 * np.eye(3))
    rbar = np.eye(2 * n_c)
    nu = 2 * n_c
    n = nu + 2
    P = np.zeros((n, n))
    P[:nu, :nu] = theta.T @ qbar @ theta + rbar
    P[nu, nu] = P[nu + 1, nu + 1] = 10.0
    P = 0.5 * (P + P.T)
    u_max = bound_scale * np.array([30.0, np.pi / 4])
    du_max = bound_scale * np.array([5.0, np.pi / 10])
    u_prev = rng.uniform(-1.0, 1.0, 2) * u_max
    e = np.array([q_scale * rng.standard_normal(), q_scale * rng.standard_normal(),
                  rng.uniform(-0.5, 0.5)])  # fmt: skip
    xt = np.concatenate([e, u_prev])
    q = np.zeros(n)
    q[:nu] = theta.T @ qbar @ phi @ xt
    i_tilde = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(2))
    v1 = np.tile([0.5, 0.5], n_c)
    v2 = np.tile([0.1, 0.1], n_c)
    G = np.zeros((4 * nu, n))
    G[:nu, :nu] = i_tilde
    G[nu : 2 * nu, :nu] = -i_tilde
    G[:nu, nu] = -v1
    G[nu : 2 * nu, nu] = -v1
    G[2 * nu : 3 * nu, :nu] = np.eye(nu)
    G[3 * nu :, :nu] = -np.eye(nu)
    G[2 * nu : 3 * nu, nu + 1] = -v2
    G[3 * nu :, nu + 1] = -v2
    big_u = np.tile(u_prev, n_c)
    h = np.concatenate(
        [np.tile(u_max, n_c) - big_u, np.tile(u_max, n_c) + big_u, np.tile(du_max, 2 * n_c)]
    )
    lb = np.full(n, -np.inf)
    ub = np.full(n, np.inf)
    lb[nu:] = 0.0
    ub[nu:] = 1.0
    return P, q, G, h, lb, ub
