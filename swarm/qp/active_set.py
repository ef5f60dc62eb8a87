"""The active-set kernels both networks share (maths §6b.4): remembering tried sets, the
certified polish on a candidate set and its primal-dual corrections."""

from __future__ import annotations

import numpy as np

from swarm.qp.problem import kkt_residual_nb
from swarm.qp.workspace import N_TRIED, unscale, z_from_mu
from swarm.runtime.jit import njit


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
    set is remembered so that no set is ever factorised twice in one solve. A numerically
    zero row (rsgn 2: Dₙ = 0, dₙ = +inf) is never violated, so it never enters a set.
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
def fail_outputs(x, y, ylb, yub, ywarm, n, m):
    """NaN outputs and a cold warm-start after an invalid / infeasible / broken solve."""
    for i in range(n):
        x[i] = np.nan
        ylb[i] = np.nan
        yub[i] = np.nan
    for r in range(m):
        y[r] = np.nan
    for r in range(ywarm.shape[0]):
        ywarm[r] = 0.0
