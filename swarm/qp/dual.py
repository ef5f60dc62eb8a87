"""The fast dual projection network of maths §6b (the default QP solver, name "dnn").

QP (maths §5-6): min ½xᵀPx + qᵀx s.t. Gx <= h, lb <= x <= ub, P ≻ 0.

1. Whitening (§6b.1): P = LLᵀ, x = L⁻ᵀẑ, so the cost is ½‖ẑ‖² + b̂ᵀẑ with b̂ = L⁻¹q. All
   constraints (G rows, then finite upper bounds, then finite lower bounds) become rows
   D ẑ <= d, each scaled to unit norm (Dₙ, dₙ; s_r = ‖D_r‖ is kept to undo the scaling).
2. One neuron per row, state μ >= 0; output ẑ(μ) = −b̂ − Dₙᵀμ; slack g(μ) = dₙ − Dₙẑ(μ).
3. Asynchronous (Gauss-Seidel) over-relaxed sweeps: μ_r ← max(0, μ_r − ω g_r), ẑ updated by
   −Δμ_r Dₙ,ᵣ (Hildreth's procedure for ω = 1; ω ≈ 1.7 converges several times faster).
4. Polish (§6b.4): once {r : μ_r > 0} survived K = 2 sweeps unchanged and was not tried,
   solve the equality QP on it exactly (pivoted Cholesky of the active rows' Gram matrix)
   and keep it only if the full KKT residual in the ORIGINAL coordinates is <= tol. A set
   that fails is corrected at most 3 times by primal-dual active-set steps (drop negative
   multipliers, add violated rows, swap a dependent violated row in by the dual ratio
   test) — this fixes the degenerate sets (more active rows than variables) on which the
   sweeps crawl — and a set that stays put is retried every 64 sweeps. The network still
   identifies the set; nothing uncertified is ever returned.
5. Warm start from the previous multipliers (or a caller's shifted y0); when that state is
   μ = 0 the output ẑ(0) = −b̂ is certified first, before the scaled rows are even built.

A result is SOLVED only when :func:`swarm.qp.problem.kkt_residual_nb` of the returned (x, y, y_lb,
y_ub) is <= tol; otherwise MAX_ITER (or PRIMAL_INFEASIBLE when a Farkas direction proves
that no feasible point exists within a huge ball, or INVALID_INPUT / NUMERICAL_ERROR).
Every presolve / infeasibility test is tol-scaled (swarm.qp.problem.feas_threshold): a
numerically zero row with h_r = −2.8e-17 is round-off, dropped, not a proof.

The kernels run on the workspace of swarm.qp.workspace (one float64 and one int64 array per
solver). The pdnn backend (swarm/pdnn.py) reuses the rows, polish and certificate kernels.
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
    feas_threshold,
    kkt_residual_nb,
    objective_nb,
)
from swarm.qp.workspace import (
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
    I_POLISH,
    I_POLISH_K,
    I_R,
    I_USE_POLISH,
    K_INFO,
    OFF0,
    WorkspaceSolver,
    ensure_rows,
    has_impossible_row,
    int_views,
    prepare,
    unscale,
    views,
    z_from_mu,
)
from swarm.runtime.jit import njit

__all__ = ["DualNetworkSolver"]


@njit(cache=True)
def certify(P, q, G, h, lb, ub, L, bhat, Dn, s, rvar, rsgn, mu, R, n, m, z, x, y, ylb, yub,
            work):  # fmt: skip
    """Recompute ẑ(μ) exactly, unscale, and return the full KKT residual (original coords).
    work : (n,) scratch."""
    z_from_mu(bhat, Dn, mu, R, n, z)
    unscale(L, z, mu, s, rvar, rsgn, R, n, m, x, y, ylb, yub)
    return kkt_residual_nb(P, q, G, h, lb, ub, x, y, ylb, yub, work)


@njit(cache=True)
def relax_sweep(Dn, dn, s, mu, z, R, n, omega):
    """One asynchronous over-relaxed sweep (§6b.3). Returns a proxy of the natural
    residual in original units (max over rows of |min(y_r, slack_r)| when visited)."""
    proxy = 0.0
    for r in range(R):
        g = dn[r]
        for j in range(n):
            g -= Dn[r, j] * z[j]
        mo = mu[r]
        sr = s[r]
        yv = mo / sr
        sl = g * sr
        a = abs(yv if yv < sl else sl)
        if a > proxy:
            proxy = a
        mn = mo - omega * g
        if mn < 0.0:
            mn = 0.0
        d = mn - mo
        if d != 0.0:
            mu[r] = mn
            for j in range(n):
                z[j] -= d * Dn[r, j]
    return proxy


@njit(cache=True)
def farkas_infeasible(Dn, dn, s, mu, musnap, z, bhat, R, n, w, thr):
    """PRIMAL_INFEASIBLE test on the multiplier growth v = max(μ − μ_snap, 0) >= 0.

    For any ẑ, vᵀ(Dₙẑ − dₙ) >= −vᵀdₙ − ‖Dₙᵀv‖₁‖ẑ‖∞, and the left side is at most
    (max_r of row r's violation in original units) · Σ v_r / s_r. So when
    −vᵀdₙ > X ‖Dₙᵀv‖₁ + thr Σ v_r / s_r with X = 1e8 · (1 + ‖ẑ_k‖∞ + ‖b̂‖∞), every point
    of the ball ‖ẑ‖∞ <= X violates some row by more than thr (>= tol, see
    :func:`swarm.qp.problem.feas_threshold`): no reasonable point is feasible even to
    the certificate's tolerance. Without the thr term, two rows crossing by round-off
    (Dₙᵀv = 0, vᵀdₙ = −1e-17 v) would be "proved" infeasible.
    """
    c = 0.0
    sv = 0.0
    for j in range(n):
        w[j] = 0.0
    for r in range(R):
        v = mu[r] - musnap[r]
        if v > 0.0:
            c += v * dn[r]
            sv += v / s[r]
            for j in range(n):
                w[j] += v * Dn[r, j]
    if not c < 0.0:
        return False
    nw = 0.0
    scale = 1.0
    for j in range(n):
        nw += abs(w[j])
        scale = max(scale, 1.0 + abs(z[j]) + abs(bhat[j]))
    return -c > 1e8 * scale * nw + thr * sv


@njit(cache=True, inline="always")
def _short_views(fw, iw, n, m):
    """The views the μ = 0 shortcut needs (views cost refcount traffic: take few)."""
    o = iw[OFF0 : OFF0 + 33]
    return (
        fw[o[0] : o[1]].reshape((n, n)), fw[o[1] : o[2]], fw[o[2] : o[3]].reshape((m, n)),
        fw[o[3] : o[4]], fw[o[4] : o[5]], fw[o[5] : o[6]], fw[o[6] : o[7]].reshape((n, n)),
        fw[o[11] : o[12]], fw[o[13] : o[14]], fw[o[14] : o[15]], fw[o[15] : o[16]],
        fw[o[16] : o[17]], fw[o[17] : o[18]], fw[o[18] : o[19]], fw[o[31] : o[32]],
    )  # fmt: skip


@njit(export="i8(f8[::1], i8[::1])")
def dnn_kernel(fw, iw):
    """Full solve on the workspace; returns a status code (QPStatus.value).

    info[:6] then holds (residual, objective, tol, ω, -, iterations) for one tolist().
    """
    st = _dnn_solve(fw, iw)
    fw[iw[OFF0 + K_INFO] + F_ITERS] = iw[I_ITERS]
    return st


@njit(cache=True)
def _dnn_solve(fw, iw):
    """Checks, (re)factorisation and the §6b.5 μ = 0 shortcut; the network itself runs
    in :func:`_dnn_network` only when the shortcut is not certified."""
    n = iw[I_N]
    m = iw[I_M]
    P, q, G, h, lb, ub, L, ywarm, bhat, x, y, ylb, yub, tmp, info = _short_views(fw, iw, n, m)
    tol = info[F_TOL]
    iw[I_ITERS] = 0
    iw[I_POLISH] = 0
    info[F_RES] = np.inf
    info[F_OBJ] = np.nan
    st = prepare(P, q, G, h, lb, ub, L, bhat, iw, n, tol)
    if st >= 0:
        fail_outputs(x, y, ylb, yub, ywarm, n, m)
        return st
    warm_zero = True
    for r in range(ywarm.shape[0]):
        if ywarm[r] > 0.0:
            warm_zero = False
            break
    if warm_zero:
        # ẑ(0) = −b̂, i.e. x = −P⁻¹q, certified before the scaled rows are even built.
        for j in range(n):
            tmp[j] = -bhat[j]
        bwd_solve(L, tmp, x, n)
        for r in range(m):
            y[r] = 0.0
        for i in range(n):
            ylb[i] = 0.0
            yub[i] = 0.0
        res = kkt_residual_nb(P, q, G, h, lb, ub, x, y, ylb, yub, tmp)
        if res <= tol:
            info[F_RES] = res
            info[F_OBJ] = objective_nb(P, q, x)
            return SOLVED
    return _dnn_network(fw, iw, n, m, tol, info[F_STEP], iw[I_MAXIT], iw[I_USE_POLISH] != 0,
                        iw[I_POLISH_K], iw[I_NPASS])  # fmt: skip


@njit(cache=True)
def _dnn_network(fw, iw, n, m, tol, omega, max_iter, use_polish, polish_k, npass):
    """§6b.2-4: the sweeps, the certified polish and the infeasibility test."""
    (P, q, G, h, lb, ub, L, Dn, s, dn, mu, ywarm, z, bhat, x, y, ylb, yub, tmp, zc, muc, Lg,
     w, musnap, _xh, _lam, _ex, _el, _dx, _dl, _xw, info) = views(fw, iw, n, m)  # fmt: skip
    rvar, rsgn, act, act_prev, sel, tried, pat = int_views(iw, n, m)
    ensure_rows(G, h, lb, ub, L, iw, n, m, Dn, s, dn, rvar, rsgn, pat, tmp, ywarm)
    R = iw[I_R]
    if has_impossible_row(h, lb, ub, rvar, rsgn, R, tol):
        fail_outputs(x, y, ylb, yub, ywarm, n, m)
        return INFEASIBLE
    # State from the warm multipliers (original units, clipped to >= 0): μ = y · s.
    for r in range(R):
        v = ywarm[r]
        mu[r] = v * s[r] if v > 0.0 else 0.0
        musnap[r] = mu[r]
        act_prev[r] = 1 if mu[r] > 0.0 else 0
    z_from_mu(bhat, Dn, mu, R, n, z)
    thr = feas_threshold(h, lb, ub, tol)  # the Farkas test's tolerance (original units)
    status = MAX_ITER
    stable = 0
    ntried = 0
    it = 0
    while it < max_iter:
        it += 1
        proxy = relax_sweep(Dn, dn, s, mu, z, R, n, omega)
        finite = True
        for j in range(n):
            if not np.isfinite(z[j]):
                finite = False
        if not finite:
            status = NUMERICAL
            break
        if proxy <= tol:
            res = certify(P, q, G, h, lb, ub, L, bhat, Dn, s, rvar, rsgn, mu, R, n, m, z,
                          x, y, ylb, yub, tmp)  # fmt: skip
            if res <= tol:
                status = SOLVED
                break
        if use_polish:
            # §6b.4: the network's positive neurons, unchanged for K sweeps, not tried yet.
            same = True
            for r in range(R):
                a = 1 if mu[r] > 0.0 else 0
                if a != act_prev[r]:
                    same = False
                act[r] = a
                act_prev[r] = a
            stable = stable + 1 if same else 0
            # A set that stays put is retried every 64 sweeps: the pivot order (by μ) of
            # a degenerate set improves as the network converges.
            if stable >= polish_k and (
                remember(tried, ntried, active_hash(act, R)) or stable % 64 == 0
            ):
                ntried += 1
                iw[I_POLISH] += 1
                res, ntried = try_polish(P, q, G, h, lb, ub, L, bhat, Dn, dn, s, rvar, rsgn, mu,
                                         act, R, n, m, sel, Lg, w, muc, zc, x, y, ylb, yub,
                                         tried, ntried, tol, npass)  # fmt: skip
                if res <= tol:
                    for r in range(R):
                        mu[r] = muc[r]
                    for j in range(n):
                        z[j] = zc[j]
                    status = SOLVED
                    break
        if it % 16 == 0:
            if farkas_infeasible(Dn, dn, s, mu, musnap, z, bhat, R, n, w, thr):
                status = INFEASIBLE
                break
            for r in range(R):
                musnap[r] = mu[r]
    iw[I_ITERS] = it
    if status == NUMERICAL:
        fail_outputs(x, y, ylb, yub, ywarm, n, m)
        return status
    res = certify(P, q, G, h, lb, ub, L, bhat, Dn, s, rvar, rsgn, mu, R, n, m, z,
                  x, y, ylb, yub, tmp)  # fmt: skip
    if status == MAX_ITER and res <= tol:
        status = SOLVED
    if status == SOLVED and not res <= tol:
        status = MAX_ITER  # never report an uncertified answer
    info[F_RES] = res
    info[F_OBJ] = objective_nb(P, q, x)
    for r in range(ywarm.shape[0]):
        ywarm[r] = 0.0
    if status != INFEASIBLE:  # a diverging state is no warm start
        for r in range(R):
            ywarm[r] = mu[r] / s[r]
    return status


class DualNetworkSolver(WorkspaceSolver):
    """maths §6b dual projection network with the OSQP-style setup/update/solve lifecycle.

    ``omega`` in (0, 2) is the over-relaxation; ``polish`` enables the certified
    active-set polish once a candidate set survived ``polish_after`` sweeps, trying at
    most ``polish_passes`` corrected sets per candidate. ``max_iter`` counts sweeps.
    """

    name = "dnn"
    default_max_iter = 5000

    def __init__(
        self,
        n: int,
        m_rows: int,
        *,
        tol: float = 1e-6,
        max_iter: int | None = None,
        omega: float = 1.7,
        polish: bool = True,
        polish_after: int = 2,
        polish_passes: int = 4,
    ) -> None:
        super().__init__(n, m_rows, tol=tol, max_iter=max_iter)
        if not 0.0 < omega < 2.0:
            raise ValueError(f"omega must be in (0, 2); got {omega}")
        iw = self._iw
        self._info[F_STEP] = float(omega)
        iw[I_USE_POLISH] = int(bool(polish))
        iw[I_POLISH_K] = max(0, int(polish_after))
        iw[I_NPASS] = max(1, int(polish_passes))

    def solve(self, y0: np.ndarray | None = None) -> QPResult:
        """Solve the loaded QP. y0 (m,) row multipliers of G x <= h (original units) replace
        the warm start for the rows; default: the previous solution (bound rows always)."""
        t0 = time.perf_counter_ns()
        self._start(y0)
        return self._result(dnn_kernel(self._fw, self._iw), t0)
