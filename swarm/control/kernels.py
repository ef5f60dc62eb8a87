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
