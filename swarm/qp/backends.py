"""Exact reference backends with the network solvers' result type and lifecycle.

- "exact": daqp (dual active-set, Arnström et al. 2022) through its reusable
  ``daqp.Model`` workspace. Simple bounds go first in daqp's bound vectors.
- "osqp": OSQP (ADMM) at eps 1e-9 with solution polishing, for tests and benchmarks only.

Both are certified like the networks: SOLVED only if the solver reports success AND the
KKT natural residual (swarm.qp.problem.kkt_residual_nb, original coordinates) is <= tol; a
"successful" answer above tol is reported as NUMERICAL_ERROR.
"""

from __future__ import annotations

import time

import daqp
import numpy as np

from swarm.qp.problem import (
    ZERO_ROW_REL,
    QPResult,
    QPStatus,
    check_vector,
    kkt_residual_nb,
    objective_nb,
    store_update,
    validate_qp,
)

__all__ = ["DaqpSolver", "OsqpSolver", "solve_daqp", "solve_osqp"]

# daqp exit flags (daqp/include/constants.h)
_DAQP_OPTIMAL = (1, 2)
_DAQP_INFEASIBLE = -1
_DAQP_ITERLIMIT = -4
_DAQP_NONCONVEX = -5  # P not positive definite (setup flag)


def _daqp_status(flag: int) -> QPStatus:
    """Status of a failed daqp setup or solve (the networks' INVALID_INPUT for a P that is
    not SPD). daqp's own infeasibility flag is kept: after the tol-scaled presolve of
    _ExactBase it only comes from daqp's active-set iterations."""
    return {
        _DAQP_INFEASIBLE: QPStatus.PRIMAL_INFEASIBLE,
        _DAQP_ITERLIMIT: QPStatus.MAX_ITER,
        _DAQP_NONCONVEX: QPStatus.INVALID_INPUT,
    }.get(int(flag), QPStatus.NUMERICAL_ERROR)


class _ExactBase:
    """Shared setup/update bookkeeping of the exact backends (same API as the networks)."""

    name = "base"

    def __init__(self, n: int, m_rows: int, *, tol: float = 1e-6, max_iter: int | None = None):
        if int(n) < 1 or int(m_rows) < 0:
            raise ValueError(f"n must be >= 1 and m_rows >= 0; got n={n}, m_rows={m_rows}")
        self.n = int(n)
        self.m = int(m_rows)
        self.tol = float(tol)
        self.max_iter = max_iter
        self._P = np.zeros((self.n, self.n))
        self._q = np.zeros(self.n)
        self._G = np.zeros((self.m, self.n))
        self._h = np.zeros(self.m)
        self._lb = np.full(self.n, -np.inf)
        self._ub = np.full(self.n, np.inf)
        self._work = np.zeros(self.n)
        self._null = np.zeros(self.m, dtype=bool)
        self._ready = False

    def _load(self, P, q, G, h, lb, ub) -> None:  # shapes as in swarm.qp.problem.validate_qp
        P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub, m_rows=self.m)
        if P.shape != (self.n, self.n):
            raise ValueError(f"P must have shape (n, n) = {(self.n, self.n)}; got {P.shape}")
        self._P[:] = P
        self._q[:] = q
        self._G[:] = G
        self._h[:] = h
        self._lb[:] = lb
        self._ub[:] = ub
        # Numerically zero rows of G (the networks' test, swarm.qp.workspace.build_rows, on
        # the unwhitened rows): dropped, or infeasible by _presolve_infeasible.
        nrm = np.linalg.norm(self._G, axis=1) if self.m else np.zeros(0)
        big = float(nrm.max(initial=0.0))
        self._null = ~(nrm > max(ZERO_ROW_REL * big, 1e-290))
        self._ready = True

    def _presolve_infeasible(self) -> bool:
        """The networks' presolve tests, tol-scaled (swarm.qp.problem.feas_threshold): a
        numerically zero row with h_r < −thr, or lb_i > ub_i + thr. Smaller crossings are
        round-off: the row is dropped (_rows_h), the bounds act as [ub_i, lb_i] (_box)."""
        # = swarm.qp.problem.feas_threshold (numpy here: no JIT compile in AOT processes)
        fin = np.concatenate([self._h, self._lb, self._ub])
        fin = np.abs(fin[np.isfinite(fin)])
        thr = self.tol * max(1.0, float(fin.max(initial=0.0)))
        if self._null.any() and bool((self._h[self._null] < -thr).any()):
            return True
        return bool((self._lb - self._ub > thr).any())

    def _rows_h(self) -> np.ndarray:
        """h with the numerically zero rows removed (+inf)."""
        return np.where(self._null, np.inf, self._h) if self._null.any() else self._h

    def _box(self) -> tuple[np.ndarray, np.ndarray]:
        """(lower, upper) bounds with round-off crossings lb_i > ub_i read as [ub_i, lb_i]."""
        return np.minimum(self._lb, self._ub), np.maximum(self._lb, self._ub)

    def _nan_result(self, status: QPStatus, iters: int, t0: int) -> QPResult:
        """A result with no solution: NaN x and multipliers, infinite residual."""
        nan_n = np.full(self.n, np.nan)
        t_s = (time.perf_counter_ns() - t0) * 1e-9
        return QPResult(nan_n, status, iters, np.inf, np.nan, np.full(self.m, np.nan),
                        nan_n.copy(), nan_n.copy(), t_s)  # fmt: skip

    def _infeasible_result(self, t0: int) -> QPResult:
        return self._nan_result(QPStatus.PRIMAL_INFEASIBLE, 0, t0)

    def _store(self, P, q, h, lb, ub) -> None:
        store_update((self._P, self._q, self._h, self._lb, self._ub), P, q, h, lb, ub)

    def _finish(self, ok: bool, fail: QPStatus, x, y, ylb, yub, iters: int, t0: int) -> QPResult:
        """Certify (x, y, y_lb, y_ub) and package the result."""
        if x is None or not np.all(np.isfinite(x)):
            return self._nan_result(fail if not ok else QPStatus.NUMERICAL_ERROR, iters, t0)
        d = (self._P, self._q, self._G, self._h, self._lb, self._ub)
        res = kkt_residual_nb(*d, x, y, ylb, yub, self._work)
        # A backend's "optimal" is trusted only with the certificate.
        status = (
            fail if not ok else QPStatus.SOLVED if res <= self.tol else QPStatus.NUMERICAL_ERROR
        )
        return QPResult(x, status, iters, float(res), float(objective_nb(self._P, self._q, x)),
                        y, ylb, yub, (time.perf_counter_ns() - t0) * 1e-9)  # fmt: skip


class DaqpSolver(_ExactBase):
    """daqp behind the setup/update/solve lifecycle. ``solve(y0)`` seeds daqp's working
    set with the rows whose y0 > 0; otherwise daqp reuses its previous working set."""

    name = "exact"

    def __init__(self, n: int, m_rows: int, *, tol: float = 1e-6, max_iter: int | None = None):
        super().__init__(n, m_rows, tol=tol, max_iter=max_iter)
        self._model = daqp.Model()
        self._bu = np.empty(self.n + self.m)
        self._bl = np.empty(self.n + self.m)
        self._sense = np.zeros(self.n + self.m, dtype=np.int32)
        self._dirty: dict[str, np.ndarray] = {}

    def _bounds(self) -> None:
        n = self.n
        self._bl[:n], self._bu[:n] = self._box()
        self._bu[n:] = self._rows_h()
        self._bl[n:] = -np.inf

    def setup(
        self,
        P: np.ndarray,
        q: np.ndarray,
        G: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None:
        """Load the QP (shapes as in swarm.qp.problem.validate_qp) and build daqp's workspace."""
        self._load(P, q, G, h, lb, ub)
        self._bounds()
        self._setup_flag = self._daqp_setup()

    def _daqp_setup(self) -> int:
        """(Re)build daqp's model from the stored data; daqp's setup flag (< 0: failed,
        e.g. -1 when its own presolve finds an infeasible bound; the model is then not
        usable and the next solve sets it up again instead of raising)."""
        self._model = daqp.Model()
        flag, _ = self._model.setup(self._P, self._q, self._G, self._bu, self._bl)
        if flag >= 0:
            if self.max_iter is not None:
                self._model.settings = {"iter_limit": int(self.max_iter)}
            # primal feasibility well inside tol, so the certificate is not decided by round-off
            self._model.settings = {"primal_tol": min(1e-6, 0.01 * self.tol)}
        return int(flag)

    def update(
        self,
        P: np.ndarray | None = None,
        q: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None:
        """Replace some data (same shapes); daqp keeps its working set."""
        self._store(P, q, h, lb, ub)
        kw: dict[str, np.ndarray] = {}
        if P is not None:
            kw["H"] = self._P
        if q is not None:
            kw["f"] = self._q
        if h is not None or lb is not None or ub is not None:
            self._bounds()
            kw["bupper"] = self._bu
            kw["blower"] = self._bl
        if kw and self._setup_flag >= 0:
            self._model.update(**kw)

    def solve(self, y0: np.ndarray | None = None) -> QPResult:
        """Solve; y0 (m,) row multipliers seed the working set (rows with y0 > 0)."""
        t0 = time.perf_counter_ns()
        if not self._ready:
            raise RuntimeError("exact: call setup() before solve()")
        if self._presolve_infeasible():
            return self._infeasible_result(t0)
        if self._setup_flag < 0:
            self._setup_flag = self._daqp_setup()
            if self._setup_flag < 0:
                return self._finish(False, _daqp_status(self._setup_flag), None, None, None,
                                    None, 0, t0)  # fmt: skip
        if y0 is not None:
            y0 = check_vector("y0", y0, self.m, "(m,)")
            self._sense[:] = 0
            self._sense[self.n :][y0 > 0.0] = 1  # daqp ACTIVE bit: start with these rows
            self._model.update(sense=self._sense)
        x, _fval, flag, info = self._model.solve()
        lam = np.asarray(info["lam"], dtype=float)
        n = self.n
        # daqp: λ > 0 on an active upper bound, λ < 0 on an active lower bound.
        yub = np.maximum(lam[:n], 0.0)
        ylb = np.maximum(-lam[:n], 0.0)
        y = np.maximum(lam[n:], 0.0)
        fail = _daqp_status(flag)
        x = np.asarray(x, dtype=float)
        return self._finish(
            flag in _DAQP_OPTIMAL, fail, x, y, ylb, yub, int(info["iterations"]), t0
        )


class OsqpSolver(_ExactBase):
    """OSQP at eps_abs = eps_rel = 1e-9 with polishing; A = [G; I], l = [−inf; lb]."""

    name = "osqp"

    def __init__(self, n: int, m_rows: int, *, tol: float = 1e-6, max_iter: int | None = None,
                 eps: float = 1e-9):  # fmt: skip
        super().__init__(n, m_rows, tol=tol, max_iter=max_iter)
        try:  # an extra: osqp (and the scipy it brings) is only needed for this backend
            import osqp  # noqa: F401
            from scipy import sparse
        except ImportError as exc:
            raise ImportError(
                "the osqp solver needs the osqp package: pip install 'swarm[osqp]'"
            ) from exc

        self._sparse = sparse
        self.eps = float(eps)
        iu = np.triu_indices(self.n)
        # Full upper-triangular pattern (explicit zeros kept) so P updates never change it.
        order = np.lexsort((iu[0], iu[1]))  # CSC order: by column, then row
        self._pi, self._pj = iu[0][order], iu[1][order]
        self._prob = None

    def _p_csc(self):
        n = self.n
        data = self._P[self._pi, self._pj]
        indptr = np.concatenate([[0], np.cumsum(np.arange(1, n + 1))])
        return self._sparse.csc_matrix((data, self._pi, indptr), shape=(n, n))

    def setup(
        self,
        P: np.ndarray,
        q: np.ndarray,
        G: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None:
        """Load the QP (shapes as in swarm.qp.problem.validate_qp) and run OSQP's setup."""
        import osqp

        self._load(P, q, G, h, lb, ub)
        a = self._sparse.csc_matrix(np.vstack([self._G, np.eye(self.n)]))
        self._prob = osqp.OSQP()
        lo, hi = self._box()  # OSQP rejects l > u even by round-off
        self._prob.setup(
            self._p_csc(), self._q, a, np.concatenate([np.full(self.m, -np.inf), lo]),
            np.concatenate([self._rows_h(), hi]), eps_abs=self.eps, eps_rel=self.eps,
            polishing=True, verbose=False,
            max_iter=int(self.max_iter) if self.max_iter is not None else 200000,
        )  # fmt: skip

    def update(
        self,
        P: np.ndarray | None = None,
        q: np.ndarray | None = None,
        h: np.ndarray | None = None,
        lb: np.ndarray | None = None,
        ub: np.ndarray | None = None,
    ) -> None:
        """Replace some data (same shapes as in setup)."""
        self._store(P, q, h, lb, ub)
        kw: dict[str, np.ndarray] = {}
        if P is not None:
            kw["Px"] = self._P[self._pi, self._pj]
        if q is not None:
            kw["q"] = self._q
        if h is not None or lb is not None or ub is not None:
            lo, hi = self._box()
            kw["l"] = np.concatenate([np.full(self.m, -np.inf), lo])
            kw["u"] = np.concatenate([self._rows_h(), hi])
        if kw:
            self._prob.update(**kw)

    def solve(self, y0: np.ndarray | None = None) -> QPResult:
        """Solve (OSQP warm-starts from its previous iterate; y0 (m,) overrides the rows)."""
        t0 = time.perf_counter_ns()
        if self._prob is None:
            raise RuntimeError("osqp: call setup() before solve()")
        if self._presolve_infeasible():
            return self._infeasible_result(t0)
        if y0 is not None:
            y0 = check_vector("y0", y0, self.m, "(m,)")
            yfull = np.concatenate([y0, np.zeros(self.n)])
            self._prob.warm_start(y=yfull)
        r = self._prob.solve(raise_error=False)
        st = r.info.status_val
        y_all = np.asarray(r.y, dtype=float) if r.y is not None else None
        x = np.asarray(r.x, dtype=float) if r.x is not None else None
        if y_all is None or x is None:
            return self._finish(False, QPStatus.NUMERICAL_ERROR, None, None, None, None, 0, t0)
        m = self.m
        y = np.maximum(y_all[:m], 0.0)
        yub = np.maximum(y_all[m:], 0.0)
        ylb = np.maximum(-y_all[m:], 0.0)
        fail = {3: QPStatus.PRIMAL_INFEASIBLE, 4: QPStatus.PRIMAL_INFEASIBLE,
                7: QPStatus.MAX_ITER}.get(st, QPStatus.NUMERICAL_ERROR)  # fmt: skip
        return self._finish(st in (1, 2), fail, x, y, ylb, yub, int(r.info.iter), t0)


def _one_shot(cls, P, q, G, h, lb, ub, tol, max_iter, y0) -> QPResult:
    P, q, G, h, lb, ub = validate_qp(P, q, G, h, lb, ub)
    s = cls(q.size, h.size, tol=tol, max_iter=max_iter)
    s.setup(P, q, G, h, lb, ub)
    return s.solve(y0=y0)


def solve_daqp(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    *,
    tol: float = 1e-6,
    max_iter: int | None = None,
    y0: np.ndarray | None = None,
) -> QPResult:
    """One-shot daqp solve (shapes as in swarm.qp.solvers.solve_qp)."""
    return _one_shot(DaqpSolver, P, q, G, h, lb, ub, tol, max_iter, y0)


def solve_osqp(
    P: np.ndarray,
    q: np.ndarray,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
    lb: np.ndarray | None = None,
    ub: np.ndarray | None = None,
    *,
    tol: float = 1e-6,
    max_iter: int | None = None,
    y0: np.ndarray | None = None,
) -> QPResult:
    """One-shot OSQP (eps 1e-9, polish) solve (shapes as in swarm.qp.solvers.solve_qp)."""
    return _one_shot(OsqpSolver, P, q, G, h, lb, ub, tol, max_iter, y0)
