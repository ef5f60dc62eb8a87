"""Solver objects for the MPC hot path (OSQP-style lifecycle), one per backend.

    s = make_solver("dnn", n, m_rows, tol=1e-6, max_iter=...)
    s.setup(P, q, G, h, lb, ub)           # once
    s.update(P=..., q=..., h=...)          # per tick, only what changed
    res = s.solve(y0=shifted_multipliers)  # warm start: own previous solution unless y0

Backends: "dnn" (maths §6b, default), "pdnn" (maths §6, the paper's network), "exact"
(daqp), "osqp" (tests/benchmarks). All return swarm.qp.problem.QPResult and report SOLVED only
with a KKT residual <= tol in the original coordinates.

This module also holds what the two compiled networks share: the workspace (one float64
and one int64 array per solver, laid out by :data:`FIELDS`, so a solve passes only
(fw, iw) through numba's dispatcher, ~0.1 µs per argument), the whitened unit-row form of
the QP (maths §6 preconditioning = §6b.1) and the setup/update/result plumbing
(:class:`WorkspaceSolver`).
"""

from __future__ import annotations

import time

import numpy as np

from swarm.qp.problem import (
    INVALID,
    STATUS_BY_CODE,
    ZERO_ROW_REL,
    QPResult,
    bwd_solve,
    check_data,
    check_vector,
    cholesky,
    feas_threshold,
    fwd_solve,
    make_result,
    store_update,
    validate_qp,
)
from swarm.runtime.jit import njit

__all__ = ["FIELDS", "WorkspaceSolver", "make_workspace"]

# Float workspace: (name, rows, cols) with dimensions in terms of n, m, R = m + 2n (the row
# count including bound rows); cols 0 means a vector. Order must match `views` below.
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
F_RES, F_OBJ, F_TOL, F_STEP, F_BETA, F_ITERS = 0, 1, 2, 3, 4, 5
K_INFO = 31  # index of "info" in FIELDS
N_TRIED = 32  # memory of tried active sets (hashes)
# After the header: float offsets (len(FIELDS) + 1), then rvar, rsgn, act, act_prev, sel
# (R each), tried (N_TRIED), pattern (2n).
N_INT_R = 5
OFF0 = N_HEADER


def _dim(spec: int | str, n: int, m: int) -> int:
    return {"n": n, "m": m, "R": m + 2 * n}[spec] if isinstance(spec, str) else spec


_LAYOUTS: dict[tuple[int, int], tuple[list[int], list[tuple[int, ...]], int]] = {}


def _layout(n: int, m: int) -> tuple[list[int], list[tuple[int, ...]], int]:
    """(float offsets, field shapes, int workspace size) of an (n, m) workspace, cached:
    solve_qp builds a solver per call, and the layout loop was half of that cost."""
    lay = _LAYOUTS.get((n, m))
    if lay is None:
        offsets = [0]
        shapes = []
        for _, r, c in FIELDS:
            shape = (_dim(r, n, m), _dim(c, n, m)) if c else (_dim(r, n, m),)
            shapes.append(shape)
            offsets.append(offsets[-1] + (shape[0] * shape[1] if c else shape[0]))
        n_int = OFF0 + len(offsets) + N_INT_R * (m + 2 * n) + N_TRIED + 2 * n
        lay = (offsets, shapes, n_int)
        if len(_LAYOUTS) < 1024:
            _LAYOUTS[(n, m)] = lay
    return lay


class _Views(dict):
    """Named numpy views into fw, made on first access (most callers need few)."""

    def __init__(self, fw: np.ndarray, offsets: list[int], shapes: list) -> None:
        super().__init__()
        self._fw, self._offsets, self._shapes = fw, offsets, shapes

    def __missing__(self, name: str) -> np.ndarray:
        k = _FIELD_INDEX[name]  # KeyError for an unknown name, as a dict
        v = self._fw[self._offsets[k] : self._offsets[k + 1]]
        if len(self._shapes[k]) == 2:
            v = v.reshape(self._shapes[k])
        self[name] = v
        return v


_FIELD_INDEX = {f[0]: k for k, f in enumerate(FIELDS)}


def make_workspace(n: int, m: int) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """Allocate (fw, iw) for an n-variable, m-row QP and named numpy views into fw (a
    mapping by field name; each view is made on first access)."""
    offsets, shapes, n_int = _layout(n, m)
    fw = np.zeros(offsets[-1])
    iw = np.zeros(n_int, dtype=np.int64)
    iw[OFF0 : OFF0 + len(offsets)] = offsets
    return fw, iw, _Views(fw, offsets, shapes)


@njit(cache=True, inline="always")
def views(fw, iw, n, m):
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
def int_views(iw, n, m):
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
# Whitened, row-scaled form shared by both networks (maths §6 preconditioning, §6b.1)
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def build_rows(G, lb, ub, L, Dn, s, rvar, rsgn, pattern, tmp, n, m):
    """§6b.1: rows of D = [G; I_ub; −I_lb] L⁻ᵀ (finite bounds only), scaled to unit norm.

    Returns the row count R. rvar/rsgn record each row's source (G row with rsgn 0, or
    bound variable and side ±1). A G row whose norm is numerically zero (<= ZERO_ROW_REL ·
    the largest row norm, or 0) gets rsgn = 2, Dₙ = 0, s = 1 and dₙ = +inf: it never
    activates, and :func:`has_impossible_row` rejects it only when h is below −threshold.
    """
    # Row r of G L⁻ᵀ is (L⁻¹ g_r)ᵀ, solved in Dn[r] (scaled below, once the largest row norm
    # is known). Four rows at a time: the same operations as fwd_solve in the same order for
    # each row (bit-identical), interleaved so that four independent chains run at once.
    r = 0
    while r + 4 <= m:
        for i in range(n):
            a0 = G[r, i]
            a1 = G[r + 1, i]
            a2 = G[r + 2, i]
            a3 = G[r + 3, i]
            for k in range(i):
                lik = L[i, k]
                a0 -= lik * Dn[r, k]
                a1 -= lik * Dn[r + 1, k]
                a2 -= lik * Dn[r + 2, k]
                a3 -= lik * Dn[r + 3, k]
            d = L[i, i]
            Dn[r, i] = a0 / d
            Dn[r + 1, i] = a1 / d
            Dn[r + 2, i] = a2 / d
            Dn[r + 3, i] = a3 / d
        r += 4
    while r < m:
        for i in range(n):
            a = G[r, i]
            for k in range(i):
                a -= L[i, k] * Dn[r, k]
            Dn[r, i] = a / L[i, i]
        r += 1
    R = 0
    for r in range(m):
        nr = 0.0
        for j in range(n):
            nr += Dn[r, j] * Dn[r, j]
        s[R] = np.sqrt(nr)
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
            # L⁻¹(±e_i): zero above i, so fwd_solve's leading terms are all +0 and its
            # result is that of the solve started at row i (bit-identical, half the work).
            for j in range(i):
                tmp[j] = 0.0
            tmp[i] = float(sgn) / L[i, i]
            for k in range(i + 1, n):
                a = 0.0
                for j in range(i, k):
                    a -= L[k, j] * tmp[j]
                tmp[k] = a / L[k, k]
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
    big = 0.0
    for r in range(R):
        if s[r] > big:
            big = s[r]
    cut = max(ZERO_ROW_REL * big, 1e-290)  # 1e-290: 1/nr and h/nr stay finite
    for r in range(m):
        nr = s[r]
        if nr > cut:
            sc = 1.0 / nr
            for j in range(n):
                Dn[r, j] = Dn[r, j] * sc
        else:
            for j in range(n):
                Dn[r, j] = 0.0
            s[r] = 1.0
            rsgn[r] = 2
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
    """Scaled right-hand sides dₙ = d / s (+inf rows stay +inf and never activate).

    A numerically zero G row (rsgn 2) gets +inf. Bounds crossed by round-off (lb_i > ub_i
    within the threshold of check_data) act as [ub_i, lb_i]: max/min are the identity
    when lb_i <= ub_i."""
    for r in range(R):
        sg = rsgn[r]
        i = rvar[r]
        if sg == 0:
            dn[r] = h[i] / s[r]
        elif sg == 1:
            dn[r] = max(ub[i], lb[i]) / s[r]
        elif sg == -1:
            dn[r] = -min(lb[i], ub[i]) / s[r]
        else:
            dn[r] = np.inf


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
        if rsgn[r] == 1:
            yub[rvar[r]] = v
        elif rsgn[r] == -1:
            ylb[rvar[r]] = v
        else:  # G row (rsgn 0, or 2: numerically zero)
            y[rvar[r]] = v


@njit(cache=True)
def prepare(P, q, G, h, lb, ub, L, bhat, iw, n, tol):
    """Value checks, Cholesky (only if P changed) and b̂ = L⁻¹q.

    Returns -1 if ready, else a final status code (tol: the certificate tolerance, which
    scales the lb > ub test of check_data).
    """
    st = check_data(P, q, G, h, lb, ub, iw[I_CHOL_OK] == 0, tol)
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
def ensure_rows(G, h, lb, ub, L, iw, n, m, Dn, s, dn, rvar, rsgn, pat, tmp, ywarm):
    """Build the scaled rows if stale, then refresh dₙ (cheap, every solve). A new set
    of finite bounds renumbers the bound rows, so their warm multipliers are dropped."""
    changed = pattern_changed(lb, ub, pat, n)
    if iw[I_ROWS_OK] == 0 or changed:
        if changed:
            for r in range(m, ywarm.shape[0]):
                ywarm[r] = 0.0
        iw[I_R] = build_rows(G, lb, ub, L, Dn, s, rvar, rsgn, pat, tmp, n, m)
        iw[I_ROWS_OK] = 1
    fill_dn(h, lb, ub, s, rvar, rsgn, dn, iw[I_R])


@njit(cache=True)
def has_impossible_row(h, lb, ub, rvar, rsgn, R, tol):
    """True if a numerically zero row of G (rsgn 2) reads 0ᵀx <= h_r with h_r < −thr,
    thr = :func:`swarm.qp.problem.feas_threshold` (>= tol: no x meets it within tol).
    A row with −thr <= h_r < 0 (round-off, e.g. −2.8e-17) is satisfied and ignored."""
    thr = -1.0  # computed only if needed
    for r in range(R):
        if rsgn[r] == 2 and h[rvar[r]] < 0.0:
            if thr < 0.0:
                thr = feas_threshold(h, lb, ub, tol)
            if h[rvar[r]] < -thr:
                return True
    return False


# ---------------------------------------------------------------------------------------
# Python API
# ---------------------------------------------------------------------------------------


class WorkspaceSolver:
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
        k = _FIELD_INDEX["x"]
        offs = self._iw[OFF0 : OFF0 + len(FIELDS) + 1]
        self._out = self._fw[offs[k] : offs[k + 4]]
        self._cuts = (self.n, self.n + self.m, 2 * self.n + self.m)
        self._info6 = self._info[:6]
        self._shape_P = (self.n, self.n)
        self._ready = False
        iw = self._iw
        iw[I_N], iw[I_M], iw[I_MAXIT] = self.n, self.m, max_iter
        self._info[F_TOL] = float(tol)

    @property
    def workspace(self) -> tuple[np.ndarray, np.ndarray]:
        """(fw, iw), for compiled callers that load the QP data in place: what :meth:`update`
        writes (P, q, h, lb, ub) and the warm start y0 of :meth:`solve` (ywarm), laid out by
        :data:`FIELDS` (swarm.control.kernels.pre_step_nb does)."""
        return self._fw, self._iw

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
        store_update((self._P, self._q, self._h, self._lb, self._ub), P, q, h, lb, ub)
        if P is not None:
            self._iw[I_CHOL_OK] = 0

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
        res, obj, _, _, _, iters = self._info6.tolist()
        return make_result(
            out[:a], STATUS_BY_CODE[code], int(iters), res, obj, out[a:b], out[b:c], out[c:],
            (time.perf_counter_ns() - t0) * 1e-9, trajectory,
        )  # fmt: skip
