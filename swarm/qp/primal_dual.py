"""The paper's primal-dual projection network (maths §6, paper eq 20-23), name "pdnn".

QP: min ½xᵀPx + qᵀx s.t. Gx <= h, lb <= x <= ub, P ≻ 0.

The network state is ξ = [x; λ] with H = [[P, Gᵀ], [−G, 0]], p = [q; h] and
e(ξ) = ξ − P_Ω(ξ − (Hξ + p)); ξ solves the QP iff e(ξ) = 0 (eq 22). Dynamics (eq 23):
ξ̇ = −γ(I + Hᵀ)e(ξ), discretised by explicit Euler with the adaptive step of maths §6,
α = γ‖e‖²/‖(I + Hᵀ)e‖², γ = 1.8 (He's projection-contraction step; any γ in (0, 2)
keeps the distance to the solution set decreasing because H is monotone).

Preconditioning (required, maths §6): the network runs in the whitened coordinates of
swarm/dnn.py — x = L⁻ᵀx̂ with P = LLᵀ, every constraint (G rows and finite bounds) a
unit-norm row of Dₙx̂ <= dₙ — so H = [[I, Dₙᵀ], [−Dₙ, 0]] and Ω = ℝⁿ × [0, ∞)^R. The
result, the residual and the recorded trajectory are in the original coordinates.

Optionally (``polish=True``, default) the rows whose projected multiplier max(0, λ −
slack) is positive, once unchanged for K = 3 iterations, are polished exactly with the
same certified, corrected polish as the dual network (swarm.qp.dual.try_polish) and the result
kept only if its full KKT residual is <= tol. ``polish=False`` is the plain network of the
paper. SOLVED is only reported with residual <= tol (original coordinates).
PRIMAL_INFEASIBLE only comes from the tol-scaled presolve tests shared with the dual
network (a numerically zero row with h_r < −thr, lb_i > ub_i + thr).

The network converges slowly on ill-conditioned active sets (maths §6: p99 ≈ 1,300, worst
≈ 22,000 iterations on the paper scenario); it is kept for fidelity to the paper and for
its state trajectory (Fig 9). The default solver is the dual network (swarm/dnn.py).
"""

from __future__ import annotations

import time

import numpy as np

from swarm.qp.active_set import active_hash, fail_outputs, remember, try_polish
from swarm.qp.problem import (
    INFEASIBLE,
    MAX_ITER,
    NUMERICAL,
    SOLVED,
    QPResult,
    bwd_solve,
    check_vector,
    kkt_residual_nb,
    objective_nb,
    validate_qp,
)
from swarm.qp.workspace import (
    F_BETA,
    F_ITERS,
    F_OBJ,
    F_RES,
    F_STEP,
    F_TOL,
    I_ITERS,
    I_M,
    I_MAXIT,
    I_N,
    I_NPASS,
    I_NREC,
    I_POLISH,
    I_POLISH_K,
    I_R,
    I_RECORD,
    I_USE_POLISH,
    I_XGIVEN,
    WorkspaceSolver,
    ensure_rows,
    has_impossible_row,
    int_views,
    prepare,
    unscale,
    views,
)
from swarm.runtime.jit import njit

__all__ = ["PrimalDualNetworkSolver", "solve_pdnn", "solve_with_trajectory"]


@njit(cache=True)
def _record(traj, k, L, xhat, lam, s, n, m, tmp, beta):
    """Row k of the trajectory: [x; λ_G] in original coordinates (x = L⁻ᵀx̂, λ = βλ̂/s)."""
    bwd_solve(L, xhat, tmp, n)
    for j in range(n):
        traj[k, j] = tmp[j]
    for r in range(m):
        traj[k, n + r] = beta * lam[r] / s[r]


@njit(cache=True)
def _certify_state(P, q, G, h, lb, ub, L, xhat, lam, s, rvar, rsgn, R, n, m, lp,
                   x, y, ylb, yub, beta, work):  # fmt: skip
    """KKT residual (original coordinates) of the state with multipliers β·max(λ, 0)."""
    for r in range(R):
        lp[r] = beta * lam[r] if lam[r] > 0.0 else 0.0
    unscale(L, xhat, lp, s, rvar, rsgn, R, n, m, x, y, ylb, yub)
    return kkt_residual_nb(P, q, G, h, lb, ub, x, y, ylb, yub, work)


@njit(export="i8(f8[::1], i8[::1], f8[:, ::1])")
def pdnn_kernel(fw, iw, traj):
    """Full solve of the §6 network on the workspace; returns a status code.

    traj : (max_iter + 2, n + m) output rows when recording, else any (1, n + m) array.
    """
    n = iw[I_N]
    m = iw[I_M]
    max_iter = iw[I_MAXIT]
    use_polish = iw[I_USE_POLISH] != 0
    polish_k = iw[I_POLISH_K]
    npass = iw[I_NPASS]
    record = iw[I_RECORD] != 0
    x_given = iw[I_XGIVEN] != 0
    (P, q, G, h, lb, ub, L, Dn, s, dn, _mu, ywarm, _z, bhat, x, y, ylb, yub, tmp, zc, muc, Lg,
     w, lp, xh, lam, ex, el, dx, dl, xwarm, info) = views(fw, iw, n, m)  # fmt: skip
    rvar, rsgn, act, act_prev, sel, tried, pat = int_views(iw, n, m)
    tol = info[F_TOL]
    gamma = info[F_STEP]
    beta = info[F_BETA]
    iw[I_ITERS] = 0
    info[F_ITERS] = 0.0
    iw[I_POLISH] = 0
    info[F_RES] = np.inf
    info[F_OBJ] = np.nan
    st = prepare(P, q, G, h, lb, ub, L, bhat, iw, n, tol)
    if st >= 0:
        fail_outputs(x, y, ylb, yub, ywarm, n, m)
        return st
    ensure_rows(G, h, lb, ub, L, iw, n, m, Dn, s, dn, rvar, rsgn, pat, tmp, ywarm)
    R = iw[I_R]
    if has_impossible_row(h, lb, ub, rvar, rsgn, R, tol):
        fail_outputs(x, y, ylb, yub, ywarm, n, m)
        return INFEASIBLE
    # κ bounds the original-coordinate residual by the scaled one: stationarity maps by L,
    # row r's min(y, slack) by max(s_r, 1/s_r). It gates the (full) certificate.
    kappa = 1.0
    for i in range(n):
        a = 0.0
        for j in range(i + 1):
            a += abs(L[i, j])
        kappa = max(kappa, a)
    for r in range(R):
        kappa = max(kappa, s[r], 1.0 / s[r])
    # Initial state: λ from the warm multipliers; x̂ from x0 if given, else the minimiser
    # of the Lagrangian at that λ (x̂ = −b̂ − Dₙᵀλ), which zeroes the primal residual.
    for r in range(R):
        v = ywarm[r]
        lam[r] = v * s[r] / beta if v > 0.0 else 0.0
        act_prev[r] = 0
    if x_given:
        for i in range(n):
            a = 0.0
            for k in range(i, n):
                a += L[k, i] * xwarm[k]
            xh[i] = a  # x̂ = Lᵀx
    else:
        for j in range(n):
            xh[j] = -bhat[j]
        for r in range(R):
            if lam[r] != 0.0:
                for j in range(n):
                    xh[j] -= beta * lam[r] * Dn[r, j]
    status = MAX_ITER
    stable = 0
    ntried = 0
    it = 0
    nrec = 0
    while True:
        # F(ξ) = Hξ + p:  F_x = x̂ + b̂ + Dₙᵀλ,  F_λ = dₙ − Dₙx̂ (the row slacks).
        for j in range(n):
            ex[j] = xh[j] + bhat[j]
        for r in range(R):
            if lam[r] != 0.0:
                for j in range(n):
                    ex[j] += beta * lam[r] * Dn[r, j]
        einf = 0.0
        ee = 0.0
        for j in range(n):
            ee += ex[j] * ex[j]
            einf = max(einf, abs(ex[j]))
        for r in range(R):
            g = dn[r]
            for j in range(n):
                g -= Dn[r, j] * xh[j]
            t = lam[r] - beta * g  # e_λ = λ − max(0, λ − F_λ)
            e = lam[r] - (t if t > 0.0 else 0.0)
            el[r] = e
            ee += e * e
            einf = max(einf, abs(e))
            act[r] = 1 if t > 0.0 else 0
            dl[r] = t  # projected-multiplier estimate, the polish's ordering weight
        if record:
            _record(traj, nrec, L, xh, lam, s, n, m, tmp, beta)
            nrec += 1
        if not np.isfinite(ee):
            status = NUMERICAL
            break
        if kappa * einf <= tol or (it % 8 == 0 and kappa * einf <= 1e3 * tol) or it == max_iter:
            res = _certify_state(P, q, G, h, lb, ub, L, xh, lam, s, rvar, rsgn, R, n, m, lp,
                                 x, y, ylb, yub, beta, tmp)  # fmt: skip
            if res <= tol:
                status = SOLVED
                break
        if use_polish:
            same = True
            for r in range(R):
                if act[r] != act_prev[r]:
                    same = False
                act_prev[r] = act[r]
            stable = stable + 1 if same else 0
            # retried every 64 steps while it stays put (see swarm.qp.dual._dnn_network)
            if stable >= polish_k and (
                remember(tried, ntried, active_hash(act, R)) or stable % 64 == 0
            ):
                ntried += 1
                iw[I_POLISH] += 1
                res, ntried = try_polish(P, q, G, h, lb, ub, L, bhat, Dn, dn, s, rvar, rsgn, dl,
                                         act, R, n, m, sel, Lg, w, muc, zc, x, y, ylb, yub,
                                         tried, ntried, tol, npass)  # fmt: skip
                if res <= tol:
                    for j in range(n):
                        xh[j] = zc[j]
                    for r in range(R):
                        lam[r] = muc[r] / beta
                    if record:
                        _record(traj, nrec, L, xh, lam, s, n, m, tmp, beta)
                        nrec += 1
                    status = SOLVED
                    break
        if it == max_iter:
            break
        # Direction (I + Hᵀ)e with Hᵀ = [[I, −Dₙᵀ], [Dₙ, 0]]:
        #   d_x = 2 e_x − Dₙᵀe_λ,   d_λ = e_λ + Dₙe_x;   α = γ‖e‖²/‖d‖² (maths §6).
        for j in range(n):
            dx[j] = 2.0 * ex[j]
        for r in range(R):
            e = el[r]
            a = 0.0
            for j in range(n):
                a += Dn[r, j] * ex[j]
            dl[r] = e + beta * a
            if e != 0.0:
                for j in range(n):
                    dx[j] -= beta * e * Dn[r, j]
        dd = 0.0
        for j in range(n):
            dd += dx[j] * dx[j]
        for r in range(R):
            dd += dl[r] * dl[r]
        if not dd > 0.0:
            status = NUMERICAL
            break
        alpha = gamma * ee / dd
        for j in range(n):
            xh[j] -= alpha * dx[j]
        for r in range(R):
            lam[r] -= alpha * dl[r]
        it += 1
    iw[I_ITERS] = it
    info[F_ITERS] = it
    iw[I_NREC] = nrec
    if status == NUMERICAL:
        fail_outputs(x, y, ylb, yub, ywarm, n, m)
        return status
    res = _certify_state(P, q, G, h, lb, ub, L, xh, lam, s, rvar, rsgn, R, n, m, lp,
                         x, y, ylb, yub, beta, tmp)  # fmt: skip
    if status == SOLVED and not res <= tol:
        status = MAX_ITER  # never report an uncertified answer
    info[F_RES] = res
    info[F_OBJ] = objective_nb(P, q, x)
    for r in range(ywarm.shape[0]):
        ywarm[r] = 0.0
    for r in range(R):
        ywarm[r] = lp[r] / s[r]
    for j in range(n):
        xwarm[j] = x[j]
    return status


class PrimalDualNetworkSolver(WorkspaceSolver):
    """maths §6 network with the setup/update/solve lifecycle (see DualNetworkSolver).

    ``gamma`` in (0, 2) scales the adaptive step; ``polish`` enables the certified
    active-set polish after ``polish_after`` unchanged iterations; ``record_trajectory``
    makes solve() return the state trajectory (the paper's Fig 9); ``row_norm`` is the
    common norm of the preconditioned rows (maths §6 "equal norm"; 1 by default).
    """

    name = "pdnn"
    default_max_iter = 20000

    def __init__(
        self,
        n: int,
        m_rows: int,
        *,
        tol: float = 1e-6,
        max_iter: int | None = None,
        gamma: float = 1.8,
        polish: bool = True,
        polish_after: int = 3,
        polish_passes: int = 4,
        record_trajectory: bool = False,
        row_norm: float = 1.0,
    ) -> None:
        super().__init__(n, m_rows, tol=tol, max_iter=max_iter)
        if not 0.0 < gamma < 2.0:
            raise ValueError(f"gamma must be in (0, 2); got {gamma}")
        if not row_norm > 0.0:
            raise ValueError(f"row_norm must be > 0; got {row_norm}")
        iw = self._iw
        self._info[F_STEP] = float(gamma)
        self._info[F_BETA] = float(row_norm)
        iw[I_USE_POLISH] = int(bool(polish))
        iw[I_POLISH_K] = max(0, int(polish_after))
        iw[I_NPASS] = max(1, int(polish_passes))
        self.record_trajectory = bool(record_trajectory)
        self._no_traj = np.zeros((1, self.n + self.m))

    def set_x0(self, x0: np.ndarray) -> None:
        """Start the next solve from x0 (n,) instead of the Lagrangian minimiser."""
        self._xwarm[:] = check_vector("x0", x0, self.n, "(n,)")
        self._iw[I_XGIVEN] = 1

    def solve(
        self,
        y0: np.ndarray | None = None,
        x0: np.ndarray | None = None,
        record_trajectory: bool | None = None,
    ) -> QPResult:
        """Solve the loaded QP, warm-started from the previous λ unless y0 (m,) is given;
        x0 (n,) sets the primal start (default: the Lagrangian minimiser at λ0)."""
        t0 = time.perf_counter_ns()
        self._start(y0)
        if x0 is not None:
            self.set_x0(x0)
        rec = self.record_trajectory if record_trajectory is None else bool(record_trajectory)
        traj = np.empty((self.max_iter + 2, self.n + self.m)) if rec else self._no_traj
        self._iw[I_RECORD] = int(rec)
        code = pdnn_kernel(self._fw, self._iw, traj)
        self._iw[I_XGIVEN] = 0
        out = traj[: int(self._iw[I_NREC])].copy() if rec else None
        return self._result(code, t0, out)


def solve_pdnn(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    *,
    tol: float = 1e-6,
    max_iter: int | None = None,
    x0: np.ndarray | None = None,
    y0: np.ndarray | None = None,
    polish: bool = True,
    record_trajectory: bool = False,
    gamma: float = 1.8,
) -> QPResult:
    """One-shot §6 network solve. Shapes as in swarm.qp.solvers.solve_qp; with
    ``record_trajectory`` the result's trajectory is (k, n + m) states [x; λ] in original
    coordinates (row 0 the initial state; a final polished state is appended)."""
    P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub)
    s = PrimalDualNetworkSolver(q.size, h.size, tol=tol, max_iter=max_iter, gamma=gamma,
                                polish=polish, record_trajectory=record_trajectory)  # fmt: skip
    s.setup(P, q, G, h, lb, ub)
    return s.solve(y0=y0, x0=x0)


def solve_with_trajectory(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    *,
    tol: float = 1e-6,
    max_iter: int | None = None,
) -> np.ndarray:
    """The plain §6 network's state trajectory (k, n + m) from a cold start (paper Fig 9),
    states [x; λ] in original coordinates, row 0 the initial state. It ends where the
    residual reached tol, or after max_iter steps (then it is not a certified solution)."""
    res = solve_pdnn(P, q, G, h, lb, ub, tol=tol, max_iter=max_iter, polish=False,
                     record_trajectory=True)  # fmt: skip
    return res.trajectory
