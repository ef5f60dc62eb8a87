"""Many controllers stepped together: :class:`BatchControllers`, the maths of
:meth:`swarm.control.controller.Controller.step` for U controllers in one compiled call.

Row b is one controller (one UAV of one run). Its state lives in rows of stacked arrays, the
same arrays a :class:`~swarm.control.controller.Controller` owns (``cs``, ``par``, ``out``),
its solver's workspace (``fw``, ``iw``) and its MPC's QP data (P, q, h, G, lb, ub), copied
from a freshly built controller, so that the kernels of :mod:`swarm.control.kernels` do
exactly the serial step's arithmetic: :func:`~swarm.control.kernels.batch_step_nb` for the
networks (pre-step, approach law, setup or warm start, solve, post-step), or
:func:`~swarm.control.kernels.batch_pre_nb` / :func:`~swarm.control.kernels.batch_post_nb`
around a per-row Python solve for the exact solver (daqp is a C library numba cannot call).

The policy gains (:meth:`Controller.policy_gain`) are not computed here: a caller that needs
a step's policy (a missing command) computes them from the references it passed.

Pure numpy + numba: no zenoh, rerun or mcap import here.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from swarm.control import kernels as sk
from swarm.control.controller import Controller
from swarm.control.mpc import shift_row_multipliers
from swarm.qp.workspace import WorkspaceSolver

KINDS = {"dnn": sk.KIND_DNN, "pdnn": sk.KIND_PDNN, "exact": sk.KIND_EXACT}


def approach_parameters(sc) -> np.ndarray:
    """(N_APAR,) the approach law's settings of a scenario (kernels' ``apar`` row)."""
    a = sc.approach
    out = np.zeros(sk.N_APAR)
    out[sk.A_EN] = 1.0 if a.enabled else 0.0
    out[sk.A_ENTER], out[sk.A_EXIT], out[sk.A_EXITH] = a.enter_m, a.exit_m, a.exit_heading_rad
    out[sk.A_KX], out[sk.A_KY], out[sk.A_KTH] = a.k_x, a.k_y, a.k_theta
    return out


class BatchControllers:
    """U controllers of one solver kind and one QP shape, stepped by rows.

    Parameters
    ----------
    protos : sequence of Controller, length U
        Freshly built controllers (never stepped); row b copies the state of ``protos[b]``.
        Rows may share one prototype object (identical configuration): it is only read.

    Attributes (per row b, written by :meth:`step`)
    ----------------------------------------------
    out : (U, n_out) float
        The kernels' ``out`` (e, d_hat, u, u_c, v, omega, plan, policy roll-out).
    status : (U,) int32
        QPStatus values of the last step (5 NOT_RUN: the approach law flew).
    iters : (U,) int64 ; resid : (U,) float
        Network iterations and KKT residual of the last QP (0 for NOT_RUN).
    nplan : (U,) int64
        Rows of the last step's plan (out[O_PLAN:]); 0 after the approach law or a failed QP.
    """

    def __init__(self, protos: Sequence[Controller]) -> None:
        c0 = protos[0]
        self.kind_name = c0.solver_kind
        self.kind = KINDS[c0.solver_kind]
        self.n_rows = u = len(protos)
        self.n, self.m = c0.problem.n, c0.problem.m
        self.n_c = c0.weights.n_c
        self.ws = isinstance(c0.solver, WorkspaceSolver)
        n, m = self.n, self.m
        # One copy per distinct prototype, then tiled (the sweep repeats configurations).
        ids = [id(p) for p in protos]
        uniq = {i: p for i, p in zip(ids, protos, strict=True)}
        order = {i: k for k, i in enumerate(uniq)}
        idx = np.array([order[i] for i in ids])
        ps = list(uniq.values())

        def stack(get, dtype=float) -> np.ndarray:
            rows = np.stack([np.asarray(get(p), dtype=dtype) for p in ps])
            return np.ascontiguousarray(rows[idx])

        self.cs = stack(lambda p: p._cs)
        self.par = stack(lambda p: p._par)
        self.apar = stack(lambda p: approach_parameters(p.sc))
        self.gain = stack(lambda p: p._gain)
        self.ilbd = stack(lambda p: p._i_minus_lbd)
        self.G = stack(lambda p: p.problem.G)
        self.lb = stack(lambda p: p.problem.lb)
        self.ub = stack(lambda p: p.problem.ub)
        if self.ws:
            self.fw = stack(lambda p: p.solver.workspace[0])
            self.iw = stack(lambda p: p.solver.workspace[1], np.int64)
        else:
            self.fw = np.zeros((u, 1))
            self.iw = np.zeros((u, 1), dtype=np.int64)
            # daqp: one solver object per row (its own warm start), built like the prototype's.
            from swarm.qp.solvers import make_solver

            self.solvers = [
                make_solver("exact", n, m, tol=p.sc.solver.tol, max_iter=p.sc.solver.max_iter)
                for p in protos
            ]
            self.py_setup = np.zeros(u, dtype=bool)
        self.P = np.zeros((u, n, n))
        self.q = np.zeros((u, n))
        self.h = np.zeros((u, m))
        self.out = np.zeros((u, sk.n_out(self.n_c)))
        self.setup = np.zeros(u, dtype=np.int64)
        self.appr = np.zeros(u, dtype=np.int64)
        self.status = np.zeros(u, dtype=np.int64)
        self.nplan = np.zeros(u, dtype=np.int64)
        self.iters = np.zeros(u, dtype=np.int64)
        self.resid = np.zeros(u)
        self.x = np.zeros((u, n))
        self.y = np.zeros((u, m))
        self._traj = np.zeros((1, n + m))
        self.solve_time_s = np.zeros(u)  # per row: the step's solve (exact) or its share

    def step(
        self,
        rows: np.ndarray,
        pose: np.ndarray,
        ref: np.ndarray,
        pv: np.ndarray,
        npv: np.ndarray,
        rf: np.ndarray,
        nrf: np.ndarray,
    ) -> float:
        """One Controller.step of every row in ``rows`` (int64 indices).

        pose : (U, 3) [m, m, rad] measured; ref : (U, 5) [m, m, rad, m/s, rad/s]; pv : (U, M, 2)
        previews with npv (U,) rows each (0: none); rf : (U, M, 5) the policy's references,
        nrf (U,) rows each, at most Nc - 1 (set to the rows the policy used). Rows not in
        ``rows`` are not touched (their inputs are not read). Returns the call's wall time [s].
        """
        t0 = time.perf_counter()
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        if self.kind != sk.KIND_EXACT:
            sk.batch_step_nb(self.kind, rows, self.fw, self.iw, self.cs, self.par, self.apar,
                             self.gain, self.ilbd, pose, ref, self.P, self.q, self.h, self.G,
                             self.lb, self.ub, self.out, pv, npv, rf, nrf, self.setup, self.appr,
                             self.status, self.nplan, self._traj, self.iters,
                             self.resid)  # fmt: skip
            return time.perf_counter() - t0
        sk.batch_pre_nb(rows, self.fw, self.iw, self.cs, self.par, self.apar, self.gain,
                        self.ilbd, pose, ref, self.P, self.q, self.h, self.G, self.lb, self.ub,
                        self.out, self.setup, self.appr, self.status, self.nplan)  # fmt: skip
        solve = rows[self.status[rows] == -1]
        for b in solve.tolist():  # Controller.step's solver calls, per row
            s = self.solvers[b]
            y0 = None
            if not self.py_setup[b]:
                s.setup(self.P[b], self.q[b], self.G[b], self.h[b], self.lb[b], self.ub[b])
                self.py_setup[b] = True
            else:
                s.update(P=self.P[b], q=self.q[b], h=self.h[b])
                if self.cs[b, sk.C_YSET]:
                    y0 = shift_row_multipliers(self.cs[b, sk.C_Y :].copy(), self.n_c)
            qp = s.solve(y0=y0)
            self.status[b] = qp.status.value
            self.iters[b], self.resid[b] = qp.iterations, qp.residual
            self.solve_time_s[b] = qp.solve_time_s
            self.x[b], self.y[b] = qp.x, qp.y
        not_run = rows[self.status[rows] == sk.NOT_RUN_CODE]
        nrf[not_run] = 0
        self.iters[not_run], self.resid[not_run] = 0, 0.0
        sk.batch_post_nb(solve, self.x, self.y, self.cs, self.par, ref, pv, npv, rf, nrf,
                         self.out, self.status, self.nplan)  # fmt: skip
        return time.perf_counter() - t0
