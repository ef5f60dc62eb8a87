"""The fast dual projection network of SPEC §6b (the default QP solver, name "dnn").

QP (SPEC §5-6): min ½xᵀPx + qᵀx s.t. Gx <= h, lb <= x <= ub, P ≻ 0.

1. Whitening (§6b.1): P = LLᵀ, x = L⁻ᵀẑ, so the cost is ½‖ẑ‖² + b̂ᵀẑ with b̂ = L⁻¹q. All
   constraints (G rows, then finite upper bounds, then finite lower bounds) become rows
   D ẑ <= d, each scaled to unit norm (Dₙ, dₙ; s_r = ‖D_r‖ is kept to undo the scaling).
2. One neuron per row, state μ >= 0; output ẑ(μ) = −b̂ − Dₙᵀμ; slack g(μ) = dₙ − Dₙẑ(μ).
3. Asynchronous (Gauss-Seidel) over-relaxed sweeps: μ_r ← max(0, μ_r − ω g_r), ẑ updated by
   −Δμ_r Dₙ,ᵣ (Hildreth's procedure for ω = 1; ω ≈ 1.7 converges several times faster).
4. Polish (§6b.4): once {r : μ_r > 0} survived K sweeps unchanged and was not tried, solve
   the equality QP on it exactly (pivoted Cholesky of the active rows' Gram matrix) and keep
   it only if the full KKT residual in the ORIGINAL coordinates is <= tol.
5. Warm start from the previous multipliers (or a caller's shifted y0); when that state is
   μ = 0 the output ẑ(0) = −b̂ is certified first, before the scaled rows are even built.

A result is SOLVED only when :func:`swarm.qp.kkt_residual_nb` of the returned (x, y, y_lb,
y_ub) is <= tol; otherwise MAX_ITER (or PRIMAL_INFEASIBLE when a Farkas direction proves
that no feasible point exists within a huge ball, or INVALID_INPUT / NUMERICAL_ERROR).

The compiled kernels share one float64 and one int64 workspace per solver (few arguments:
numba's dispatch costs ~0.1 µs per argument), laid out by :data:`FIELDS`. The pdnn backend
(swarm/pdnn.py) reuses the same workspace and kernels.
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from swarm.qp import (
    STATUS_BY_CODE,
    QPResult,
    check_vector,
    kkt_residual_nb,
    make_result,
    objective_nb,
    validate_qp,
)

__all__ = ["FIELDS", "DualNetworkSolver", "solve_qp"]

# Status codes inside the kernels (= QPStatus.value).
SOLVED, MAX_ITER, INFEASIBLE, NUMERICAL, INVALID = 0, 1, 2, 3, 4

# Float workspace: (name, rows, cols) with dimensions in terms of n, m, R = m + 2n (the row
# count including bound rows); cols 0 means a vector. Order must match `_views` below.
FIELDS = (
    ("P", "n", "n"), ("q", "n", 0), ("G", "m", "n"), ("h", "m", 0), ("lb", "n", 0),
    ("ub", "n", 0), ("L", "n", "n"), ("Dn", "R", "n"), ("s", "R", 0), ("dn", "R", 0),
    ("mu", "R", 0), ("ywarm", "R", 0), ("z", "n", 0), ("bhat", "n", 0), ("x", "n", 0),
    ("y", "m", 0), ("ylb", "n", 0), ("yub", "n", 0), ("tmp", "n", 0), ("zc", "n", 0),
    ("muc", "R", 0), ("Lg", "n", "n"), ("w", "n", 0), ("musnap", "R", 0), ("xhat", "n", 0),
    ("lam", "R", 0), ("ex", "n", 0), ("el", "R", 0), ("dx", "n", 0), ("dl", "R", 0),
    ("xwarm", "n", 0), ("info", 8, 0),
)  # fmt: skip

# Int workspace header: state slots, then the parameters (written once by the Python
# class, so that a solve passes only (fw, iw) through numba's dispatcher).
I_R, I_CHOL_OK, I_ROWS_OK, I_ITERS, I_NTRIED, I_POLISH, I_SETUP, I_NREC = 0, 1, 2, 3, 4, 5, 6, 7
I_N, I_M, I_MAXIT, I_USE_POLISH, I_POLISH_K, I_NPASS, I_RECORD, I_XGIVEN = range(8, 16)
N_HEADER = 16
# Float slots of the "info" field: outputs, then parameters.
F_RES, F_OBJ, F_TOL, F_STEP, F_BETA = 0, 1, 2, 3, 4
N_TRIED = 32  # memory of tried active sets (hashes)
# After the header: float offsets (len(FIELDS) + 1), then rvar, rsgn, act, act_prev, sel
# (R each), tried (N_TRIED), pattern (2n).
N_INT_R = 5
OFF0 = N_HEADER


def _dim(spec: int | str, n: int, m: int) -> int:
    return {"n": n, "m": m, "R": m + 2 * n}[spec] if isinstance(spec, str) else spec


def make_workspace(n: int, m: int) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Allocate (fw, iw) for an n-variable, m-row QP and named numpy views into fw."""
    offsets = [0]
    for _, r, c in FIELDS:
        size = _dim(r, n, m) * (_dim(c, n, m) if c else 1)
        offsets.append(offsets[-1] + size)
    fw = np.zeros(offsets[-1])
    n_int = OFF0 + len(offsets) + N_INT_R * (m + 2 * n) + N_TRIED + 2 * n
    iw = np.zeros(n_int, dtype=np.int64)
    iw[OFF0 : OFF0 + len(offsets)] = offsets
    views = {}
    for k, (name, r, c) in enumerate(FIELDS):
        v = fw[offsets[k] : offsets[k + 1]]
        views[name] = v.reshape(_dim(r, n, m), _dim(c, n, m)) if c else v
    return fw, iw, views


@njit(cache=True, inline="always")
def _views(fw, iw, n, m):
    """Kernel-side named views of the workspace (same order as FIELDS)."""
    R = m + 2 * n
    o = iw[OFF0 : OFF0 + 33]
    return (
        fw[o[0] : o[1]].reshape((n, n)), fw[o[1] : o[2]], fw[o[2] : o[3]].reshape((m, n)),
        fw[o[3] : o[4]], fw[o[4] : o[5]], fw[o[5] : o[6]], fw[o[6] : o[7]].reshape((n, n)),
        fw[o[7] : o[8]].reshape((R, n)), fw[o[8] : o[9]], fw[o[9] : o[10]], fw[o[10] : o[11]],
        fw[o[11] : o[12]], fw[o[12] : o[13]], fw[o[13] : o[14]], fw[o[14] : o[15]],
        fw[o[15] : o[16]], fw[o[16] : o[17]], fw[o[17] : o[18]], fw[o[18] : o[19]],
        fw[o[19] : o[20]], fw[o[20] : o[21]], fw[o[21] : o[22]].reshape((n, n)),
        fw[o[22] : o[23]], fw[o[23] : o[24]], fw[o[24] : o[25]], fw[o[25] : o[26]],
        fw[o[26] : o[27]], fw[o[27] : o[28]], fw[o[28] : o[29]], fw[o[29] : o[30]],
        fw[o[30] : o[31]], fw[o[31] : o[32]],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _int_views(iw, n, m):
    """rvar, rsgn, act, act_prev, sel (R each), tried (N_TRIED), pattern (2n)."""
    R = m + 2 * n
    b = OFF0 + 33
    e = b + N_INT_R * R
    return (
        iw[b : b + R], iw[b + R : b + 2 * R], iw[b + 2 * R : b + 3 * R],
        iw[b + 3 * R : b + 4 * R], iw[b + 4 * R : b + 5 * R], iw[e : e + N_TRIED],
        iw[e + N_TRIED : e + N_TRIED + 2 * n],
    )  # fmt: skip


# ---------------------------------------------------------------------------------------
# Small dense kernels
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


@njit(cache=True)
def check_data(P, q, G, h, lb, ub, check_matrices):
    """Value checks (shapes were checked in Python): returns -1 if fine, else a status."""
    n = q.shape[0]
    m = h.shape[0]
    if check_matrices:
        for i in range(n):
            for j in range(n):
                if not np.isfinite(P[i, j]):
                    return INVALID
                # SPEC §6 needs a symmetric P (the Cholesky reads its lower triangle).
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
    for i in range(n):
        if lb[i] > ub[i] or lb[i] == np.inf or ub[i] == -np.inf:
            return INFEASIBLE
    for r in range(m):
        if h[r] == -np.inf:
            return INFEASIBLE
    return -1


@njit(cache=True)
def build_rows(G, lb, ub, L, Dn, s, rvar, rsgn, pattern, tmp, n, m):
    """§6b.1: rows of D = [G; I_ub; −I_lb] L⁻ᵀ (finite bounds only), scaled to unit norm.

    Returns the row count R. A zero row of G keeps Dₙ = 0 and s = 1 (the caller rejects
    it when h < 0). rvar/rsgn record each row's source (G row, or bound variable and side).
    """
    R = 0
    for r in range(m):
        fwd_solve(L, G[r], tmp, n)  # row r of G L⁻ᵀ is (L⁻¹ g_r)ᵀ
        nr = 0.0
        for j in range(n):
            nr += tmp[j] * tmp[j]
        nr = np.sqrt(nr)
        sc = 1.0 / nr if nr > 0.0 else 0.0
        for j in range(n):
            Dn[R, j] = tmp[j] * sc
        s[R] = nr if nr > 0.0 else 1.0
        rvar[R] = r
        rsgn[R] = 0
        R += 1
    for sgn in (1, -1):
        for i in range(n):
            bnd = ub[i] if sgn == 1 else lb[i]
            fin = np.isfinite(bnd)
            pattern[i if sgn == 1 else n + i] = 1 if fin else 0
            if not fin:
                continue
            for j in range(n):
                tmp[j] = 0.0
            tmp[i] = float(sgn)
            fwd_solve(L, tmp, tmp, n)  # in place is safe: out[k] for k < i only read
            nr = 0.0
            for j in range(n):
                nr += tmp[j] * tmp[j]
            nr = np.sqrt(nr)
            for j in range(n):
                Dn[R, j] = tmp[j] / nr
            s[R] = nr
            rvar[R] = i
            rsgn[R] = sgn
            R += 1
    return R


@njit(cache=True)
def pattern_changed(lb, ub, pattern, n):
    """True if the finiteness of the bounds differs from the one the rows were built for."""
    for i in range(n):
        if (1 if np.isfinite(ub[i]) else 0) != pattern[i]:
            return True
        if (1 if np.isfinite(lb[i]) else 0) != pattern[n + i]:
            return True
    return False


@njit(cache=True)
def fill_dn(h, lb, ub, s, rvar, rsgn, dn, R):
    """Scaled right-hand sides dₙ = d / s (+inf rows stay +inf and never activate)."""
    for r in range(R):
        sg = rsgn[r]
        if sg == 0:
            dn[r] = h[rvar[r]] / s[r]
        elif sg == 1:
            dn[r] = ub[rvar[r]] / s[r]
        else:
            dn[r] = -lb[rvar[r]] / s[r]


@njit(cache=True)
def z_from_mu(bhat, Dn, mu, R, n, z):
    """Output of the network ẑ(μ) = −b̂ − Dₙᵀμ (§6b.2), recomputed exactly."""
    for j in range(n):
        z[j] = -bhat[j]
    for r in range(R):
        a = mu[r]
        if a != 0.0:
            for j in range(n):
                z[j] -= a * Dn[r, j]


@njit(cache=True)
def unscale(L, z, mu, s, rvar, rsgn, R, n, m, x, y, ylb, yub):
    """Back to original coordinates: x = L⁻ᵀẑ, y_r = μ_r / s_r (rows), bound multipliers."""
    bwd_solve(L, z, x, n)
    for i in range(n):
        ylb[i] = 0.0
        yub[i] = 0.0
    for r in range(R):
        v = mu[r] / s[r]
        if rsgn[r] == 0:
            y[rvar[r]] = v
        elif rsgn[r] == 1:
            yub[rvar[r]] = v
        else:
            ylb[rvar[r]] = v


@njit(cache=True)
def active_hash(act, R):
    """Hash of an active set (for the 'not tried yet' test of §6b.4); collisions only
    skip a polish, they cannot produce a wrong answer."""
    hsh = 1469598103934665603
    cnt = 0
    for r in range(R):
        if act[r]:
            hsh = (hsh ^ (r + 1)) * 1099511628211
            cnt += 1
    return hsh ^ cnt


@njit(cache=True)
def remember(tried, ntried, hsh):
    """Record hsh; False if it was already tried."""
    k = min(ntried, N_TRIED)
    for i in range(k):
        if tried[i] == hsh:
            return False
    tried[ntried % N_TRIED] = hsh
    return True


@njit(cache=True)
def polish(Dn, dn, bhat, weight, act, R, n, sel, Lg, w, muc, zc):
    """§6b.4: exact solution of min ½‖ẑ‖² + b̂ᵀẑ s.t. Dₙ,ₐẑ = dₙ,ₐ on the active rows.

    Rows are taken by decreasing ``weight`` (the network's multiplier) and kept only if
    their Schur-complement pivot in the Gram matrix Dₙ,ₐDₙ,ₐᵀ exceeds 1e-10 (nearly
    dependent rows are skipped: their multiplier is set to 0). Writes μ into muc (R,) and
    ẑ into zc (n,). The caller certifies the candidate; nothing here is trusted.
    """
    na = 0
    for r in range(R):
        muc[r] = 0.0
        if act[r]:
            sel[na] = r
            na += 1
    # insertion sort of sel[:na] by decreasing weight
    for i in range(1, na):
        a = sel[i]
        j = i - 1
        while j >= 0 and weight[sel[j]] < weight[a]:
            sel[j + 1] = sel[j]
            j -= 1
        sel[j + 1] = a
    k = 0
    for t in range(na):
        a = sel[t]
        for i in range(k):
            g = 0.0
            for j in range(n):
                g += Dn[sel[i], j] * Dn[a, j]
            for j in range(i):
                g -= Lg[i, j] * w[j]
            w[i] = g / Lg[i, i]
        piv = 0.0
        for j in range(n):
            piv += Dn[a, j] * Dn[a, j]
        for i in range(k):
            piv -= w[i] * w[i]
        if piv > 1e-10:
            for i in range(k):
                Lg[k, i] = w[i]
            Lg[k, k] = np.sqrt(piv)
            sel[k] = a
            k += 1
            if k == n:
                break
    # Dₐẑ = dₐ with ẑ = −b̂ − Dₐᵀμₐ gives the Gram system (DₐDₐᵀ) μₐ = −dₐ − Dₐb̂,
    # solved by two triangular solves (w holds rhs, then solution).
    for i in range(k):
        g = -dn[sel[i]]
        for j in range(n):
            g -= Dn[sel[i], j] * bhat[j]
        for j in range(i):
            g -= Lg[i, j] * w[j]
        w[i] = g / Lg[i, i]
    for i in range(k - 1, -1, -1):
        g = w[i]
        for j in range(i + 1, k):
            g -= Lg[j, i] * w[j]
        w[i] = g / Lg[i, i]
    for i in range(k):
        muc[sel[i]] = w[i]
    z_from_mu(bhat, Dn, muc, R, n, zc)
    return k


@njit(cache=True)
def dependent_swap(Dn, d, sel, k, Lg, w, muc, n):
    """The row of the factorised set to leave when the violated row d depends on it.

    D_d = Σ cᵢ D_sel,i with (D_sel D_selᵀ) c = D_sel D_dᵀ. Raising d's multiplier by t
    changes the others by −t c, so the first to reach zero (the ratio test of dual
    active-set methods, Goldfarb-Idnani) is the one to drop. Returns its index in sel
    or -1.
    """
    for i in range(k):
        g = 0.0
        for j in range(n):
            g += Dn[sel[i], j] * Dn[d, j]
        for j in range(i):
            g -= Lg[i, j] * w[j]
        w[i] = g / Lg[i, i]
    for i in range(k - 1, -1, -1):
        g = w[i]
        for j in range(i + 1, k):
            g -= Lg[j, i] * w[j]
        w[i] = g / Lg[i, i]
    best = -1
    ratio = np.inf
    for i in range(k):
        if w[i] > 1e-12:
            t = muc[sel[i]] / w[i]
            if t < ratio:
                ratio = t
                best = i
    return best


@njit(cache=True)
def try_polish(P, q, G, h, lb, ub, L, bhat, Dn, dn, s, rvar, rsgn, weight, act, R, n, m,
               sel, Lg, w, muc, zc, x, y, ylb, yub, tried, ntried, tol, npass):  # fmt: skip
    """Polish on ``act`` (modified in place), certified; returns (residual, ntried).

    If the equality solution on the set is not certified, the set is corrected the way a
    primal-dual active-set step would (drop rows with a negative multiplier, add rows the
    equality solution violates; if only a dependent row of the set is violated, swap it
    in by :func:`dependent_swap`) and tried again, at most ``npass`` sets in all; each
    set is remembered so that no set is ever factorised twice in one solve.
    """
    res = np.inf
    for p in range(npass):
        k = polish(Dn, dn, bhat, weight, act, R, n, sel, Lg, w, muc, zc)
        changed = False
        neg = False
        dep = -1  # most violated row of the set that the pivot test skipped
        dep_g = 0.0
        # Next set (primal-dual active-set rule): the rows with a positive multiplier in
        # the equality solution, plus the rows it violates. Rows of the set that the pivot
        # test skipped (dependent) and that are satisfied leave it.
        for r in range(R):
            if muc[r] > 0.0:
                continue
            a = 0
            if muc[r] < 0.0:
                # Clip so the candidate stays dual feasible; the certificate judges it.
                muc[r] = 0.0
                neg = True
            elif dn[r] < np.inf:
                g = dn[r]
                for j in range(n):
                    g -= Dn[r, j] * zc[j]
                if g < 0.0:
                    a = 1
                    if act[r] and g < dep_g:
                        dep = r
                        dep_g = g
            if a != act[r]:
                act[r] = a
                changed = True
        if neg:
            z_from_mu(bhat, Dn, muc, R, n, zc)
        unscale(L, zc, muc, s, rvar, rsgn, R, n, m, x, y, ylb, yub)
        res = kkt_residual_nb(P, q, G, h, lb, ub, x, y, ylb, yub, w)  # w is free again
        if res <= tol or p == npass - 1:
            break
        if not changed and dep >= 0:
            # The set is consistent only without one of its rows (degenerate vertex).
            i = dependent_swap(Dn, dep, sel, k, Lg, w, muc, n)
            if i >= 0:
                act[sel[i]] = 0
                changed = True
        if not changed:
            break
        if not remember(tried, ntried, active_hash(act, R)):
            break
        ntried += 1
    return res, ntried


@njit(cache=True)
def prepare(P, q, G, h, lb, ub, L, bhat, iw, n):
    """Value checks, Cholesky (only if P changed) and b̂ = L⁻¹q.

    Returns -1 if ready, else a final status code.
    """
    st = check_data(P, q, G, h, lb, ub, iw[I_CHOL_OK] == 0)
    if st >= 0:
        return st
    if iw[I_CHOL_OK] == 0:
        if not cholesky(P, L, n):
            return INVALID
        iw[I_CHOL_OK] = 1
        iw[I_ROWS_OK] = 0
    fwd_solve(L, q, bhat, n)
    return -1


@njit(cache=True)
def ensure_rows(G, h, lb, ub, L, iw, n, m, Dn, s, dn, rvar, rsgn, pat, tmp):
    """Build the scaled rows if stale, then refresh dₙ (cheap, every solve)."""
    if iw[I_ROWS_OK] == 0 or pattern_changed(lb, ub, pat, n):
        iw[I_R] = build_rows(G, lb, ub, L, Dn, s, rvar, rsgn, pat, tmp, n, m)
        iw[I_ROWS_OK] = 1
    fill_dn(h, lb, ub, s, rvar, rsgn, dn, iw[I_R])


@njit(cache=True)
def has_impossible_row(Dn, dn, rsgn, R, n):
    """True if some row reads 0ᵀx <= h with h < 0 (a zero row of G)."""
    for r in range(R):
        if rsgn[r] == 0 and dn[r] < 0.0:
            zero = True
            for j in range(n):
                if Dn[r, j] != 0.0:
                    zero = False
                    break
            if zero:
                return True
    return False


@njit(cache=True)
def certify(P, q, G, h, lb, ub, L, bhat, Dn, s, rvar, rsgn, mu, R, n, m, z, x, y, ylb, yub,
            work):  # fmt: skip
    """Recompute ẑ(μ) exactly, unscale, and return the full KKT residual (original coords).
    work : (n,) scratch."""
    z_from_mu(bhat, Dn, mu, R, n, z)
    unscale(L, z, mu, s, rvar, rsgn, R, n, m, x, y, ylb, yub)
    return kkt_residual_nb(P, q, G, h, lb, ub, x, y, ylb, yub, work)


@njit(cache=True)
def sweep(Dn, dn, s, mu, z, R, n, omega):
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
def farkas_infeasible(Dn, dn, mu, musnap, z, bhat, R, n, w):
    """PRIMAL_INFEASIBLE test on the multiplier growth v = max(μ − μ_snap, 0) >= 0.

    For any feasible ẑ, vᵀDₙẑ <= vᵀdₙ, hence ‖ẑ‖∞ >= −vᵀdₙ / ‖Dₙᵀv‖₁. When that lower
    bound exceeds 1e8 · (1 + ‖ẑ_k‖∞ + ‖b̂‖∞) no reasonable feasible point exists.
    """
    c = 0.0
    for j in range(n):
        w[j] = 0.0
    for r in range(R):
        v = mu[r] - musnap[r]
        if v > 0.0:
            c += v * dn[r]
            for j in range(n):
                w[j] += v * Dn[r, j]
    if not c < 0.0:
        return False
    nw = 0.0
    scale = 1.0
    for j in range(n):
        nw += abs(w[j])
        scale = max(scale, 1.0 + abs(z[j]) + abs(bhat[j]))
    return -c > 1e8 * scale * nw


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


@njit(cache=True)
def dnn_kernel(fw, iw):
    """Full solve on the workspace; returns a status code (QPStatus.value).

    Entry: checks, (re)factorisation and the §6b.5 μ = 0 shortcut; the network itself
    runs in :func:`_dnn_network` only when the shortcut is not certified.
    """
    n = iw[I_N]
    m = iw[I_M]
    P, q, G, h, lb, ub, L, ywarm, bhat, x, y, ylb, yub, tmp, info = _short_views(fw, iw, n, m)
    tol = info[F_TOL]
    iw[I_ITERS] = 0
    iw[I_POLISH] = 0
    info[F_RES] = np.inf
    info[F_OBJ] = np.nan
    st = prepare(P, q, G, h, lb, ub, L, bhat, iw, n)
    if st >= 0:
        _fail_outputs(x, y, ylb, yub, ywarm, n, m)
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
     w, musnap, _xh, _lam, _ex, _el, _dx, _dl, _xw, info) = _views(fw, iw, n, m)  # fmt: skip
    rvar, rsgn, act, act_prev, sel, tried, pat = _int_views(iw, n, m)
    ensure_rows(G, h, lb, ub, L, iw, n, m, Dn, s, dn, rvar, rsgn, pat, tmp)
    R = iw[I_R]
    if has_impossible_row(Dn, dn, rsgn, R, n):
        _fail_outputs(x, y, ylb, yub, ywarm, n, m)
        return INFEASIBLE
    # State from the warm multipliers (original units, clipped to >= 0): μ = y · s.
    for r in range(R):
        v = ywarm[r]
        mu[r] = v * s[r] if v > 0.0 else 0.0
        musnap[r] = mu[r]
        act_prev[r] = 1 if mu[r] > 0.0 else 0
    z_from_mu(bhat, Dn, mu, R, n, z)
    status = MAX_ITER
    stable = 0
    ntried = 0
    it = 0
    while it < max_iter:
        it += 1
        proxy = sweep(Dn, dn, s, mu, z, R, n, omega)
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
            if farkas_infeasible(Dn, dn, mu, musnap, z, bhat, R, n, w):
                status = INFEASIBLE
                break
            for r in range(R):
                musnap[r] = mu[r]
    iw[I_ITERS] = it
    if status == NUMERICAL:
        _fail_outputs(x, y, ylb, yub, ywarm, n, m)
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


@njit(cache=True)
def _fail_outputs(x, y, ylb, yub, ywarm, n, m):
    """NaN outputs and a cold warm-start after an invalid / infeasible / broken solve."""
    for i in range(n):
        x[i] = np.nan
        ylb[i] = np.nan
        yub[i] = np.nan
    for r in range(m):
        y[r] = np.nan
    for r in range(ywarm.shape[0]):
        ywarm[r] = 0.0


# ---------------------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------------------


class _WorkspaceSolver:
    """Shared Python side of the network solvers: workspace, setup/update, results.

    The hot path is setup once, then per tick ``update`` (shape check + copy into the
    workspace) and ``solve`` (one compiled call on (fw, iw), then the result). Parameters
    are fixed at construction (they live in the workspace header).
    """

    name = "base"
    default_max_iter = 5000

    def __init__(self, n: int, m_rows: int, *, tol: float = 1e-6, max_iter: int | None = None):
        if int(n) < 1 or int(m_rows) < 0:
            raise ValueError(f"n must be >= 1 and m_rows >= 0; got n={n}, m_rows={m_rows}")
        if not tol > 0.0:
            raise ValueError(f"tol must be > 0; got {tol}")
        max_iter = int(self.default_max_iter if max_iter is None else max_iter)
        if max_iter < 0:
            raise ValueError(f"max_iter must be >= 0; got {max_iter}")
        self.n = int(n)
        self.m = int(m_rows)
        self._fw, self._iw, v = make_workspace(self.n, self.m)
        self._P, self._q, self._G, self._h = v["P"], v["q"], v["G"], v["h"]
        self._lb, self._ub, self._ywarm, self._info = v["lb"], v["ub"], v["ywarm"], v["info"]
        self._xwarm = v["xwarm"]
        # x, y, y_lb, y_ub are adjacent in FIELDS: one copy per result, then views of it.
        k = [f[0] for f in FIELDS].index("x")
        offs = self._iw[OFF0 : OFF0 + len(FIELDS) + 1]
        self._out = self._fw[offs[k] : offs[k + 4]]
        self._cuts = (self.n, self.n + self.m, 2 * self.n + self.m)
        self._shape_P = (self.n, self.n)
        self._ready = False
        iw = self._iw
        iw[I_N], iw[I_M], iw[I_MAXIT] = self.n, self.m, max_iter
        self._info[F_TOL] = float(tol)

    @property
    def tol(self) -> float:
        """Certificate tolerance (∞-norm KKT residual, original coordinates)."""
        return float(self._info[F_TOL])

    @property
    def max_iter(self) -> int:
        """Iteration cap (sweeps for dnn, steps for pdnn)."""
        return int(self._iw[I_MAXIT])

    def setup(
        self,
        P: np.ndarray,
        q: np.ndarray,
        G: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None:
        """Load a QP: P (n, n) SPD, q (n,), G (m, n), h (m,), lb/ub (n,) (None = ∓inf).

        Resets the warm start to μ = 0. Raises ValueError on a shape mismatch.
        """
        P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub, m_rows=self.m)
        if P.shape != self._shape_P:
            raise ValueError(f"P must have shape (n, n) = {self._shape_P}; got {P.shape}")
        self._P[:] = P
        self._q[:] = q
        self._G[:] = G
        self._h[:] = h
        self._lb[:] = lb
        self._ub[:] = ub
        self._ywarm[:] = 0.0
        self._xwarm[:] = 0.0
        self._iw[I_CHOL_OK] = 0
        self._iw[I_ROWS_OK] = 0
        self._iw[I_SETUP] = 1
        self._ready = True

    def update(
        self,
        P: np.ndarray | None = None,
        q: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None:
        """Replace some QP data in place (same shapes as in setup); keeps the warm start.

        A new P re-factors lazily at the next solve (its rows only if μ = 0 fails). Values
        are checked by the solve (NaN -> INVALID_INPUT), shapes here (ValueError).
        """
        if P is not None:
            if P.shape != self._shape_P:
                raise ValueError(f"P must have shape (n, n) = {self._shape_P}; got {P.shape}")
            self._P[:] = P
            self._iw[I_CHOL_OK] = 0
        if q is not None:
            self._q[:] = check_vector("q", q, self.n, "(n,)")
        if h is not None:
            self._h[:] = check_vector("h", h, self.m, "(m,)")
        if lb is not None:
            self._lb[:] = check_vector("lb", lb, self.n, "(n,)")
        if ub is not None:
            self._ub[:] = check_vector("ub", ub, self.n, "(n,)")

    def reset(self) -> None:
        """Forget the warm start (next solve starts from μ = 0 / x = 0)."""
        self._ywarm[:] = 0.0
        self._xwarm[:] = 0.0

    def _start(self, y0: np.ndarray | None) -> None:
        if not self._ready:
            raise RuntimeError(f"{self.name}: call setup() before solve()")
        if y0 is not None:
            self._ywarm[: self.m] = check_vector("y0", y0, self.m, "(m,)")

    def _result(self, code: int, t0: int, trajectory: np.ndarray | None = None) -> QPResult:
        out = self._out.copy()
        a, b, c = self._cuts
        info = self._info
        return make_result(
            out[:a], STATUS_BY_CODE[code], int(self._iw[I_ITERS]), float(info[F_RES]),
            float(info[F_OBJ]), out[a:b], out[b:c], out[c:],
            (time.perf_counter_ns() - t0) * 1e-9, trajectory,
        )  # fmt: skip


class DualNetworkSolver(_WorkspaceSolver):
    """SPEC §6b dual projection network with the OSQP-style setup/update/solve lifecycle.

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
    if solver == "dnn":
        s = DualNetworkSolver(n, m, tol=tol, max_iter=max_iter, **options)  # type: ignore[arg-type]
    else:
        from swarm.solvers import make_solver  # lazy: avoids importing daqp/osqp for dnn

        s = make_solver(solver, n, m, tol=tol, max_iter=max_iter, **options)
    s.setup(P, q, G, h, lb, ub)
    if x0 is not None:
        x0 = check_vector("x0", x0, n, "(n,)")
        if hasattr(s, "set_x0"):
            s.set_x0(x0)
    return s.solve(y0=y0)
