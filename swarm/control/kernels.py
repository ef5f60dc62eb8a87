"""The arithmetic of one controller step as two compiled calls, around the solve.

:meth:`swarm.control.controller.Controller.step` is the paper's Table 1 per sample k. Written as
Python over small kernels it made about nine kernel calls and a few dozen numpy operations per
step; in the swarm's processes, where four interpreters share two cores, each of those runs
from cold caches and the step took ≈ 100 µs against 27 µs in a hot loop (measured, N = 3).
Here the same steps are two calls that reuse the same kernels (eq 2, 27, 28, 15-18, 19, the
plan and the policy):

- :func:`pre_step_nb`: close the previous sample (the observer's eq 28 with the input
  applied), e(k) (eq 2), d_hat(k) (eq 27), the QP of eq 15-18 into the MPC's arrays and, for a
  workspace solver (the networks), straight into its workspace with the warm start shifted by
  one step (maths §6b.5);
- the solve (the solver's own call, timed as before);
- :func:`post_step_nb`: u(k) = u(k-1) + du* (eq 19), u_c = u + K_d d_hat (eq 6, 25), the
  command saturated to the envelope (the observer then sees the input applied), the plan and
  the policy roll-outs.

The controller's state lives in one float array ``cs`` (layout ``C_*``), the fixed parameters
in ``par`` (``P_*``), the step's outputs in ``out`` (``O_*``);
:class:`swarm.control.controller.Controller` owns them and reads its attributes through views
of ``cs``.

Pure python + numba: no zenoh, rerun or mcap import here.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.control.mpc import fill_qp, plan_rollout_nb, policy_rollout_nb, shift_row_multipliers
from swarm.control.observer import advance_nb, estimate_nb
from swarm.model.tracking import tracking_error
from swarm.model.unicycle import wrap_angle
from swarm.qp.dual import dnn_kernel
from swarm.qp.primal_dual import pdnn_kernel
from swarm.qp.workspace import FIELDS, I_CHOL_OK, OFF0
from swarm.runtime.jit import njit

# Workspace fields the pre-step writes (indices into swarm.qp.workspace.FIELDS).
_K_P, _K_Q, _K_H, _K_YWARM = ([f[0] for f in FIELDS].index(k) for k in ("P", "q", "h", "ywarm"))
_N_FIELDS = len(FIELDS)

# par: the controller's fixed parameters (float64).
P_DT, P_NP, P_NC, P_OBS, P_WS = 0, 1, 2, 3, 4  # dt [s], Np, Nc, observer on, workspace solver
P_QW, P_RW, P_RHO = 5, 8, 10  # (3,), (2,), (2,) weights
P_UMIN, P_UMAX, P_DUMIN, P_DUMAX = 12, 14, 16, 18  # (2,) bounds each
P_DMAX = 20  # (2,) clip bound of |d_hat|
P_VMIN, P_VMAX, P_WMAX = 22, 23, 24  # the vehicle's envelope [m/s, m/s, rad/s]
N_PAR = 25

# cs: the controller's state between steps (float64; flags are 0.0 / 1.0).
C_U = 0  # (2,) u(k-1), the MPC input of the previous step
C_Z, C_ZSET = 2, 4  # (2,) observer state z and whether it is initialised (eq 27-28)
C_PSET = 5  # a sample awaits its observer advance: the fields below hold it
C_PDHAT, C_PE, C_PUC, C_PUD, C_PVR, C_PWR = 6, 8, 11, 13, 15, 16  # d_hat, e, u_c, u_d, v_r, w_r
C_ASET, C_AV, C_AW = 17, 18, 19  # the plant applied (v, omega) over the last sample, not ours
C_YSET, C_Y = 20, 21  # the last solved QP's row multipliers (m,) follow


def n_state(m: int) -> int:
    """len(cs) for a QP with m rows."""
    return C_Y + m


# out: the step's results.
O_E, O_DHAT, O_U, O_UC, O_V, O_W, O_PLAN = 0, 3, 5, 7, 9, 10, 11  # plan (Nc - 1, 2) at O_PLAN


def o_policy(n_c: int) -> int:
    """Offset in out of the policy's predicted errors (Nc - 1, 3), then its u_c (Nc - 1, 2)."""
    return O_PLAN + 2 * (n_c - 1)


def n_out(n_c: int) -> int:
    """len(out) for a control horizon Nc."""
    return o_policy(n_c) + 5 * (n_c - 1)


@njit(export="void(f8[::1], i8[::1], f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], f8[::1], "
              "f8[::1], f8[:, ::1], f8[::1], f8[::1], f8[::1])")  # fmt: skip
def pre_step_nb(fw, iw, cs, par, gain, i_minus_lbd, pose, ref, P, q, h, out):
    """Table 1 steps 1-3 up to the solve. gain (2, 3) L and i_minus_lbd (2, 2) of the
    observer; pose (3,) [m, m, rad] measured; ref (5,) [m, m, rad, m/s, rad/s]; P (n, n),
    q (n,), h (m,) the MPC's QP arrays (filled); fw, iw the solver's workspace (written when
    par[P_WS]). Writes e and d_hat to out."""
    dt = par[P_DT]
    obs = par[P_OBS] != 0.0
    z = cs[C_Z : C_Z + 2]
    if cs[C_PSET] != 0.0:  # close the previous sample with the input applied (eq 28)
        cs[C_PSET] = 0.0
        v_rp, w_rp = cs[C_PVR], cs[C_PWR]
        e_p = cs[C_PE : C_PE + 3].copy()
        u_c = cs[C_PUC : C_PUC + 2].copy()
        if cs[C_ASET] != 0.0:  # ours was not flown: u_c of what was (eq 3)
            u_c[0] = v_rp * math.cos(e_p[2]) - cs[C_AV]
            u_c[1] = w_rp - cs[C_AW]
            cs[C_U] = u_c[0] - cs[C_PUD]
            cs[C_U + 1] = u_c[1] - cs[C_PUD + 1]
        if obs:
            d_p = cs[C_PDHAT : C_PDHAT + 2].copy()
            z[:] = advance_nb(i_minus_lbd, gain, d_p, e_p, u_c, v_rp, w_rp, dt)
    cs[C_ASET] = 0.0
    e = tracking_error(ref, pose)  # eq 2
    if obs:
        if cs[C_ZSET] == 0.0:  # d_hat(0) = 0: the initial error is not a disturbance
            z[:] = -(gain @ e)
            cs[C_ZSET] = 1.0
        d_hat = estimate_nb(z.copy(), gain, e, par[P_DMAX : P_DMAX + 2])  # eq 27
    else:
        d_hat = np.zeros(2)
    n_p, n_c = int(par[P_NP]), int(par[P_NC])
    fill_qp(ref[3], ref[4], dt, n_p, n_c, e, cs[C_U : C_U + 2].copy(), par[P_QW : P_QW + 3],
            par[P_RW : P_RW + 2], par[P_RHO : P_RHO + 2], par[P_UMIN : P_UMIN + 2],
            par[P_UMAX : P_UMAX + 2], par[P_DUMIN : P_DUMIN + 2], par[P_DUMAX : P_DUMAX + 2],
            P, q, h)  # fmt: skip
    if par[P_WS] != 0.0:  # the solver's update(P, q, h) and its warm start y0
        o = iw[OFF0 : OFF0 + _N_FIELDS + 1]
        n, m = q.shape[0], h.shape[0]
        fw[o[_K_P] : o[_K_P + 1]] = P.reshape(n * n)
        iw[I_CHOL_OK] = 0  # P changed with the reference speeds: factor it again
        fw[o[_K_Q] : o[_K_Q + 1]] = q
        fw[o[_K_H] : o[_K_H + 1]] = h
        if cs[C_YSET] != 0.0:
            y0 = shift_row_multipliers(cs[C_Y : C_Y + m].copy(), n_c)
            fw[o[_K_YWARM] : o[_K_YWARM] + m] = y0
    out[O_E : O_E + 3] = e
    out[O_DHAT : O_DHAT + 2] = d_hat


@njit(export="void(f8[::1], f8[::1], i8, f8[::1], f8[::1], f8[:, ::1], f8[:, ::1], "
              "f8[::1], f8[::1])")  # fmt: skip
def post_step_nb(cs, par, solved, x, y, preview, refs, ref, out):
    """Table 1 steps 4-5 after the solve. solved: the QP's status is SOLVED; x (n,), y (m,)
    its solution and row multipliers; preview (M, 2) the reference speeds of ticks k+1 ..
    (for the plan; M = 0: held); refs (M', 5) the references of ticks k+1 .. k+M' (for the
    policy; M' <= Nc - 1); ref (5,) of tick k. Reads e and d_hat from out (pre_step_nb),
    writes u, u_c, the command (v, omega), the plan and the policy's roll-out to out."""
    dt = par[P_DT]
    n_c = int(par[P_NC])
    v_r, w_r = ref[3], ref[4]
    e = out[O_E : O_E + 3].copy()
    d_hat = out[O_DHAT : O_DHAT + 2].copy()
    u = cs[C_U : C_U + 2].copy()
    if solved:  # eq 19; else hold u(k-1) (du = 0): never fly an uncertified answer
        u[0] += x[0]
        u[1] += x[1]
        m = y.shape[0]
        cs[C_Y : C_Y + m] = y
        cs[C_YSET] = 1.0
    u_d = -d_hat if par[P_OBS] != 0.0 else np.zeros(2)  # u_d = K_d d_hat, K_d = -I (eq 25)
    u_c = u + u_d  # eq 6
    v = v_r * math.cos(e[2]) - u_c[0]
    w = w_r - u_c[1]
    v_sat = min(max(v, par[P_VMIN]), par[P_VMAX])
    w_sat = min(max(w, -par[P_WMAX]), par[P_WMAX])
    if v_sat != v or w_sat != w:  # the observer must see the input actually applied
        u_c[0] = v_r * math.cos(e[2]) - v_sat
        u_c[1] = w_r - w_sat
    cs[C_PDHAT : C_PDHAT + 2] = d_hat
    cs[C_PE : C_PE + 3] = e
    cs[C_PUC : C_PUC + 2] = u_c
    cs[C_PUD : C_PUD + 2] = u_d
    cs[C_PVR], cs[C_PWR], cs[C_PSET] = v_r, w_r, 1.0
    cs[C_U : C_U + 2] = u
    out[O_U : O_U + 2] = u
    out[O_UC : O_UC + 2] = u_c
    out[O_V], out[O_W] = v_sat, w_sat
    if not solved or n_c < 2:
        return
    steps = np.empty((n_c, 2))
    for j in range(n_c):
        steps[j, 0], steps[j, 1] = x[2 * j], x[2 * j + 1]
    plan = np.empty((n_c - 1, 2))
    plan_rollout_nb(steps, e, u, u_c, u_d, v_r, w_r, preview, dt, par[P_VMIN], par[P_VMAX],
                    par[P_WMAX], plan)  # fmt: skip
    out[O_PLAN : O_PLAN + 2 * (n_c - 1)] = plan.ravel()
    k = refs.shape[0]
    if k > 0:
        e_pred, u_cs = np.empty((k, 3)), np.empty((k, 2))
        policy_rollout_nb(steps, e, u, u_c, u_d, d_hat, v_r, w_r, refs, dt, e_pred, u_cs)
        base = O_PLAN + 2 * (n_c - 1)
        out[base : base + 3 * k] = e_pred.ravel()
        out[base + 3 * (n_c - 1) : base + 3 * (n_c - 1) + 2 * k] = u_cs.ravel()


# ---------------------------------------------------------------------------------------
# Batched steps (swarm.control.batch): many controllers, one compiled call per tick.
#
# Row b of every array below is one controller (one UAV of one run): the arrays of
# Controller (cs, par, out), its solver's workspace (fw, iw) and its MPC's QP (P, q, h, G, lb,
# ub) stacked. Each row runs exactly Controller.step's arithmetic: pre_step_nb, the approach
# test and law, the solver's setup or warm start, the solve and post_step_nb.
# ---------------------------------------------------------------------------------------

KIND_DNN, KIND_PDNN, KIND_EXACT = 0, 1, 2
# apar: the approach law's parameters (swarm.control.approach) per row.
A_EN, A_ENTER, A_EXIT, A_EXITH, A_KX, A_KY, A_KTH = 0, 1, 2, 3, 4, 5, 6
N_APAR = 7
NOT_RUN_CODE = 5  # QPStatus.NOT_RUN.value
_K_G, _K_LB, _K_UB, _K_X, _K_Y, _K_XWARM, _K_INFO = (
    [f[0] for f in FIELDS].index(k) for k in ("G", "lb", "ub", "x", "y", "xwarm", "info")
)
_I_CHOL_OK, _I_ROWS_OK, _I_SETUP, _I_RECORD, _I_XGIVEN = 1, 2, 6, 14, 15  # workspace header
_F_RES, _F_ITERS = 0, 5


@njit(cache=True)
def _is_far_row(e0, e1, e2, far_now, apar):
    """swarm.control.approach.is_far."""
    if apar[A_EN] == 0.0:
        return False
    dist_m = math.hypot(e0, e1)
    if far_now:
        return not (dist_m < apar[A_EXIT] and abs(e2) < apar[A_EXITH])
    return dist_m > apar[A_ENTER]


@njit(cache=True)
def _ws_setup(fw, iw, P, q, G, h, lb, ub):
    """WorkspaceSolver.setup on validated data: load the QP, reset the warm start."""
    o = iw[OFF0 : OFF0 + _N_FIELDS + 1]
    n, m = q.shape[0], h.shape[0]
    fw[o[_K_P] : o[_K_P + 1]] = P.reshape(n * n)
    fw[o[_K_Q] : o[_K_Q + 1]] = q
    fw[o[_K_G] : o[_K_G + 1]] = G.reshape(m * n)
    fw[o[_K_H] : o[_K_H + 1]] = h
    fw[o[_K_LB] : o[_K_LB + 1]] = lb
    fw[o[_K_UB] : o[_K_UB + 1]] = ub
    fw[o[_K_YWARM] : o[_K_YWARM + 1]] = 0.0
    fw[o[_K_XWARM] : o[_K_XWARM + 1]] = 0.0
    iw[_I_CHOL_OK] = 0
    iw[_I_ROWS_OK] = 0
    iw[_I_SETUP] = 1


@njit(cache=True)
def _pre_row(b, ws, FW, IW, CS, PAR, APAR, GAIN, ILBD, POSE, REF, P, Q, H, G, LB, UB, OUT,
             setup, appr, status, nplan):  # fmt: skip
    """Controller.step up to the solve for row b; False if the approach law flew (done)."""
    fast = setup[b] != 0 and ws
    PAR[b, P_WS] = 1.0 if fast else 0.0
    pre_step_nb(FW[b], IW[b], CS[b], PAR[b], GAIN[b], ILBD[b], POSE[b], REF[b], P[b], Q[b],
                H[b], OUT[b])  # fmt: skip
    out = OUT[b]
    e0, e1, e2 = out[O_E], out[O_E + 1], out[O_E + 2]
    far = _is_far_row(e0, e1, e2, appr[b] != 0, APAR[b])
    appr[b] = 1 if far else 0
    if far:  # Controller._approach_step
        par, apar, cs = PAR[b], APAR[b], CS[b]
        v_r, w_r = REF[b, 3], REF[b, 4]
        v = v_r * math.cos(e2) + apar[A_KX] * e0
        w = w_r + v_r * (apar[A_KY] * e1 + apar[A_KTH] * math.sin(e2))
        v = min(max(v, par[P_VMIN]), par[P_VMAX])
        w = min(max(w, -par[P_WMAX]), par[P_WMAX])
        u0 = v_r * math.cos(e2) - v
        u1 = w_r - w
        cs[C_U], cs[C_U + 1] = u0, u1
        cs[C_PSET] = 0.0
        cs[C_ZSET] = 0.0
        out[O_U], out[O_U + 1], out[O_UC], out[O_UC + 1] = u0, u1, u0, u1
        out[O_DHAT], out[O_DHAT + 1] = 0.0, 0.0
        out[O_V], out[O_W] = v, w
        status[b] = NOT_RUN_CODE
        nplan[b] = 0
        return False
    if setup[b] == 0 and ws:
        _ws_setup(FW[b], IW[b], P[b], Q[b], G[b], H[b], LB[b], UB[b])
        setup[b] = 1
    status[b] = -1  # a QP to solve
    return True


@njit(cache=True)
def _post_row(b, x, y, CS, PAR, REF, PV, NPV, RF, NRF, OUT, status, nplan):
    """Controller.step after the solve for row b (x (n,), y (m,) the solver's answer)."""
    solved = status[b] == 0
    n_c = int(PAR[b, P_NC])
    mr = NRF[b] if solved and n_c >= 2 else 0
    post_step_nb(CS[b], PAR[b], solved, x, y, PV[b, : NPV[b]], RF[b, :mr], REF[b], OUT[b])
    NRF[b] = mr
    nplan[b] = n_c - 1 if solved and n_c >= 2 else 0


@njit(export="void(i8, i8[::1], f8[:, ::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], "
              "f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], f8[:, ::1], "
              "f8[:, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], "
              "i8[::1], f8[:, :, ::1], i8[::1], i8[::1], i8[::1], i8[::1], i8[::1], "
              "f8[:, ::1], i8[::1], f8[::1])")  # fmt: skip
def batch_step_nb(kind, rows, FW, IW, CS, PAR, APAR, GAIN, ILBD, POSE, REF, P, Q, H, G, LB,
                  UB, OUT, PV, NPV, RF, NRF, setup, appr, status, nplan, traj, iters,
                  resid):  # fmt: skip
    """Controller.step of every row in ``rows`` with a network solver (kind KIND_DNN or
    KIND_PDNN), in one call. Per row b: POSE[b] (3,), REF[b] (5,) as in Controller.step;
    PV[b, :NPV[b]] the preview (M, 2), RF[b, :NRF[b]] the policy's references (M', 5), NRF
    set to the rows the policy used; setup/appr the controller's flags; writes OUT[b]
    (kernels' out), status[b] (QPStatus value), nplan[b] (plan rows), iters[b], resid[b]."""
    for t in range(rows.shape[0]):
        b = rows[t]
        if not _pre_row(b, True, FW, IW, CS, PAR, APAR, GAIN, ILBD, POSE, REF, P, Q, H, G, LB,
                        UB, OUT, setup, appr, status, nplan):  # fmt: skip
            NRF[b] = 0
            iters[b] = 0
            resid[b] = 0.0
            continue
        fw, iw = FW[b], IW[b]
        if kind == KIND_PDNN:
            iw[_I_RECORD] = 0
            code = pdnn_kernel(fw, iw, traj)
            iw[_I_XGIVEN] = 0
        else:
            code = dnn_kernel(fw, iw)
        status[b] = code
        o = iw[OFF0 : OFF0 + _N_FIELDS + 1]
        iters[b] = int(fw[o[_K_INFO] + _F_ITERS])
        resid[b] = fw[o[_K_INFO] + _F_RES]
        _post_row(b, fw[o[_K_X] : o[_K_X + 1]], fw[o[_K_Y] : o[_K_Y + 1]], CS, PAR, REF, PV,
                  NPV, RF, NRF, OUT, status, nplan)  # fmt: skip


@njit(export="void(i8[::1], f8[:, ::1], i8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], "
              "f8[:, :, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8[:, :, ::1], f8[:, ::1], "
              "f8[:, ::1], f8[:, :, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], i8[::1], i8[::1], "
              "i8[::1], i8[::1])")  # fmt: skip
def batch_pre_nb(rows, FW, IW, CS, PAR, APAR, GAIN, ILBD, POSE, REF, P, Q, H, G, LB, UB, OUT,
                 setup, appr, status, nplan):  # fmt: skip
    """The pre-step of every row in ``rows`` for a solver outside the kernels (exact): status[b]
    is -1 where a QP is to be solved (P, Q, H filled), NOT_RUN where the approach law flew."""
    for t in range(rows.shape[0]):
        _pre_row(rows[t], False, FW, IW, CS, PAR, APAR, GAIN, ILBD, POSE, REF, P, Q, H, G, LB,
                 UB, OUT, setup, appr, status, nplan)  # fmt: skip


@njit(export="void(i8[::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], f8[:, ::1], "
              "f8[:, :, ::1], i8[::1], f8[:, :, ::1], i8[::1], f8[:, ::1], i8[::1], "
              "i8[::1])")  # fmt: skip
def batch_post_nb(rows, X, Y, CS, PAR, REF, PV, NPV, RF, NRF, OUT, status, nplan):
    """The post-step of every row in ``rows`` (status[b] the solve's QPStatus value; X[b],
    Y[b] its answer)."""
    for t in range(rows.shape[0]):
        b = rows[t]
        _post_row(b, X[b], Y[b], CS, PAR, REF, PV, NPV, RF, NRF, OUT, status, nplan)


# ---------------------------------------------------------------------------------------
# The bridging buffer (swarm.control.formation.BridgingBuffer) in array form, for the
# batched faulted runs: rec[b, t] whether the predecessor's state of tick t arrived, st[b, t]
# that state (5,), fls/fl the speeds flown over tick t if a later broadcast said so.
# ---------------------------------------------------------------------------------------


@njit(cache=True)
def _applied_speeds(a, b, dt_s):
    """swarm.control.formation.applied_speeds."""
    dth = wrap_angle(b[2] - a[2])
    chord = math.hypot(b[0] - a[0], b[1] - a[1])
    arc = chord if abs(dth) < 1e-9 else chord * dth / (2.0 * math.sin(dth / 2.0))
    return arc / dt_s, dth / dt_s


@njit(cache=True)
def _hermite_pose(a, b, span_s, f, out):
    """swarm.control.formation.hermite_pose into out[:3] (same operations, same order)."""
    v, _ = _applied_speeds(a, b, span_s)
    m00, m01 = v * span_s * math.cos(a[2]), v * span_s * math.sin(a[2])
    m10, m11 = v * span_s * math.cos(b[2]), v * span_s * math.sin(b[2])
    f2, f3 = f * f, f * f * f
    c0, c1, c2, c3 = 2 * f3 - 3 * f2 + 1, f3 - 2 * f2 + f, -2 * f3 + 3 * f2, f3 - f2
    p0 = c0 * a[0] + c1 * m00 + c2 * b[0] + c3 * m10
    p1 = c0 * a[1] + c1 * m01 + c2 * b[1] + c3 * m11
    g0, g1, g2 = 6 * f2 - 6 * f, 3 * f2 - 4 * f + 1, 3 * f2 - 2 * f
    t0 = g0 * (a[0] - b[0]) + g1 * m00 + g2 * m10
    t1 = g0 * (a[1] - b[1]) + g1 * m01 + g2 * m11
    still = math.hypot(t0, t1) < 1e-9  # standing still: interpolate the heading
    theta = a[2] + f * wrap_angle(b[2] - a[2]) if still else math.atan2(t1, t0)
    out[0], out[1], out[2] = p0, p1, wrap_angle(theta)


@njit(cache=True)
def _unicycle_exact(x, y, th, v, w, t_s, out):
    """swarm.model.unicycle.unicycle_exact into out[:3]."""
    if abs(w) < 1e-12:
        out[0], out[1], out[2] = x + v * t_s * math.cos(th), y + v * t_s * math.sin(th), th
        return
    th1 = th + w * t_s
    r = v / w
    out[0] = x + r * (math.sin(th1) - math.sin(th))
    out[1] = y - r * (math.cos(th1) - math.cos(th))
    out[2] = th1


@njit(cache=True)
def _fly(s, t_s, ref):
    """swarm.control.formation.fly_state into ref (5,)."""
    _unicycle_exact(s[0], s[1], s[2], s[3], s[4], t_s, ref)
    ref[2] = wrap_angle(ref[2])
    ref[3], ref[4] = s[3], s[4]


@njit(export="void(i8[::1], i8, i8, i8, f8, u1[:, ::1], f8[:, :, ::1], u1[:, ::1], "
              "f8[:, :, ::1], i8[::1], f8[:, ::1], i8[::1], i8[::1], f8[:, :, ::1], "
              "i8[::1])")  # fmt: skip
def batch_bridge_nb(rows, k, gap, n_up, dt_s, rec, st, fls, fl, latest, REF, HAS, STALE, AHEAD,
                    NAHEAD):  # fmt: skip
    """BridgingBuffer.reference(k) and .upcoming(k, n_up) of every row in ``rows``, for
    k >= gap (the start-up history is the caller's): REF[b] (5,), HAS[b] 0 if nothing was
    received yet, STALE[b] the dead-reckoned ticks; AHEAD[b, :NAHEAD[b]] the references of
    ticks k+1 .. known now. latest[b]: the newest tick received (-1: none)."""
    tmp = np.empty(3)
    for t in range(rows.shape[0]):
        b = rows[t]
        r, s, ref = rec[b], st[b], REF[b]
        j = k - gap
        HAS[b] = 1
        if latest[b] < 0:
            HAS[b] = 0
        elif r[j]:
            ref[:] = s[j]
            STALE[b] = 0
        else:
            j0 = j - 1
            while j0 >= 0 and not r[j0]:
                j0 -= 1
            j1 = j + 1
            while j1 <= latest[b] and not r[j1]:
                j1 += 1
            after = j1 <= latest[b]
            if j0 < 0:  # nothing before j: the first state run back (PredecessorBuffer)
                _fly(s[j1], (j - j1) * dt_s, ref)
                STALE[b] = j1 - j
            elif not after and j - j0 > 8:  # MAX_BRIDGE_TICKS: plain dead reckoning
                _fly(s[j0], (j - j0) * dt_s, ref)
                STALE[b] = j - j0
            else:
                a = s[j0]
                if after:
                    bb = s[j1]
                    f = (j - j0) / (j1 - j0)
                    _hermite_pose(a, bb, (j1 - j0) * dt_s, f, tmp)
                    if fls[b, j]:
                        vw0, vw1 = fl[b, j, 0], fl[b, j, 1]
                    else:
                        vw0 = (1.0 - f) * a[3] + f * bb[3]
                        vw1 = (1.0 - f) * a[4] + f * bb[4]
                else:
                    dv, dw = 0.0, 0.0
                    for tt in range(j0 - 1, j0 - 9, -1):
                        if tt >= 0 and r[tt] and r[tt + 1]:
                            v, w = _applied_speeds(s[tt], s[tt + 1], dt_s)
                            dv, dw = v - s[tt, 3], w - s[tt, 4]
                            break
                    v, w = a[3] + dv, a[4] + dw
                    _unicycle_exact(a[0], a[1], a[2], v, w, (j - j0) * dt_s, tmp)
                    if fls[b, j]:
                        vw0, vw1 = fl[b, j, 0], fl[b, j, 1]
                    else:
                        vw0, vw1 = v, w
                ref[0], ref[1], ref[2] = tmp[0], tmp[1], wrap_angle(tmp[2])
                ref[3], ref[4] = vw0, vw1
                STALE[b] = j - j0
        m = 0
        for jj in range(k + 1 - gap, k + 1 - gap + n_up):
            if jj > latest[b] or not r[jj]:
                break
            AHEAD[b, m] = s[jj]
            m += 1
        NAHEAD[b] = m
