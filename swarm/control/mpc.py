"""MPC prediction and QP assembly (paper eq 8-19, maths §4-5).

Decision zeta = [dU (2 Nc,); eps_1; eps_2]. The QP is

    min 1/2 zeta' W zeta + b' zeta   s.t.  G zeta <= h,  lb <= zeta <= ub

with W = blkdiag(Theta' Qbar Theta + Rbar, diag(rho)), b = [Theta' Qbar Phi xt; 0]
(maths §5: this is J/2). The rows of G come in four groups of 2 Nc rows, ordered by control
step, so that a warm start can be shifted by one step (:func:`shift_row_multipliers`).
Hot paths are numba-compiled and fill preallocated arrays: the QP build must not dwarf
the solve (maths §6b).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from swarm.model.tracking import discrete_error_model
from swarm.qp.problem import bwd_solve, cholesky, fwd_solve
from swarm.runtime.jit import njit

N_STATE = 3
N_INPUT = 2
N_AUG = N_STATE + N_INPUT


@njit(cache=True)
def augmented_model(v_r, omega_r, dt_s):
    """Eq 9: A_tilde (5, 5), B_tilde (5, 2) of x_tilde = [e; u(k-1)], input du."""
    a_bar, b_bar = discrete_error_model(v_r, omega_r, dt_s)
    at = np.eye(N_AUG)
    at[:3, :3] = a_bar
    at[:3, 3:] = b_bar
    bt = np.zeros((N_AUG, N_INPUT))
    bt[:3, :] = b_bar
    bt[3, 0] = 1.0
    bt[4, 1] = 1.0
    return at, bt


@njit(cache=True)
def impulse_response(v_r, omega_r, dt_s, n_p, phi, m_blocks):
    """Fill phi (3 Np, 5) with C A^(i+1) and m_blocks (Np, 3, 2) with C A^i B of the augmented
    model (eq 9): Theta's blocks (eq 12). Loops, not ``@``: 5 x 5 products (and a call each)."""
    at, bt = augmented_model(v_r, omega_r, dt_s)
    a_pow = np.eye(N_AUG)
    nxt = np.empty((N_AUG, N_AUG))
    for i in range(n_p):
        for r in range(N_STATE):
            for c in range(N_INPUT):
                acc = 0.0
                for k in range(N_AUG):
                    acc += a_pow[r, k] * bt[k, c]
                m_blocks[i, r, c] = acc
        for r in range(N_AUG):
            for c in range(N_AUG):
                acc = 0.0
                for k in range(N_AUG):
                    acc += a_pow[r, k] * at[k, c]
                nxt[r, c] = acc
        a_pow[:, :] = nxt
        phi[N_STATE * i : N_STATE * (i + 1), :] = a_pow[:3, :]


@njit(cache=True)
def prediction_matrices(v_r, omega_r, dt_s, n_p, n_c):
    """Eq 12 (maths §4): Phi (3 Np, 5) and Theta (3 Np, 2 Nc).

    Y = Phi x_tilde + Theta dU predicts e(k+1..k+Np); beyond Nc the input is held.
    """
    phi = np.zeros((N_STATE * n_p, N_AUG))
    m_blocks = np.zeros((n_p, N_STATE, N_INPUT))
    impulse_response(v_r, omega_r, dt_s, n_p, phi, m_blocks)
    theta = np.zeros((N_STATE * n_p, N_INPUT * n_c))
    for j in range(n_p):
        for col in range(min(j + 1, n_c)):
            theta[N_STATE * j : N_STATE * (j + 1), N_INPUT * col : N_INPUT * (col + 1)] = m_blocks[
                j - col
            ]
    return phi, theta


@njit(cache=True)
def hessian_gradient(m_blocks, q_w, free, n_c, hess, grad):
    """hess = Theta' Qbar Theta (2 Nc, 2 Nc) and grad = Theta' Qbar free (2 Nc,) from Theta's
    blocks (Theta[j, c] = m_blocks[j - c] for j >= c, eq 12; Qbar = diag(q_w) per step, eq 15):
    only the nonzero blocks are summed, about a quarter of the dense product's work."""
    n_p = m_blocks.shape[0]
    for a in range(n_c):
        for ia in range(N_INPUT):
            g = 0.0
            for j in range(a, n_p):
                for r in range(N_STATE):
                    g += m_blocks[j - a, r, ia] * q_w[r] * free[N_STATE * j + r]
            grad[N_INPUT * a + ia] = g
        for c in range(a, n_c):
            for ia in range(N_INPUT):
                for ic in range(N_INPUT):
                    acc = 0.0
                    for j in range(c, n_p):  # max(a, c) = c
                        for r in range(N_STATE):
                            acc += m_blocks[j - a, r, ia] * q_w[r] * m_blocks[j - c, r, ic]
                    hess[N_INPUT * a + ia, N_INPUT * c + ic] = acc
                    hess[N_INPUT * c + ic, N_INPUT * a + ia] = acc


@njit(export="void(f8, f8, f8, i8, i8, " + "f8[:], " * 9 + "f8[:, :], f8[:], f8[:])")
def fill_qp(
    v_r, omega_r, dt_s, n_p, n_c, e, u_prev, q_w, r_w, rho, u_min, u_max, du_min, du_max, w, b, h
):
    """Build W (n, n), b (n,) and h (8 Nc,) of eq 15-18 in place for one tick.

    e : (3,) [m, m, rad] tracking error; u_prev : (2,) u(k-1); q_w (3,), r_w (2,), rho (2,)
    diagonal weights; u_min/u_max/du_min/du_max : (2,) bounds of u and du.
    """
    phi = np.empty((N_STATE * n_p, N_AUG))
    m_blocks = np.empty((n_p, N_STATE, N_INPUT))
    impulse_response(v_r, omega_r, dt_s, n_p, phi, m_blocks)
    nu = N_INPUT * n_c
    free = np.empty(N_STATE * n_p)  # the free response Phi x_tilde, x_tilde = [e; u(k-1)]
    for r in range(N_STATE * n_p):
        free[r] = (phi[r, 0] * e[0] + phi[r, 1] * e[1] + phi[r, 2] * e[2]
                   + phi[r, 3] * u_prev[0] + phi[r, 4] * u_prev[1])  # fmt: skip
    hess = np.empty((nu, nu))
    grad = np.empty(nu)
    hessian_gradient(m_blocks, q_w, free, n_c, hess, grad)
    w[:, :] = 0.0
    w[:nu, :nu] = hess
    for i in range(nu):
        w[i, i] += r_w[i % N_INPUT]
        b[i] = grad[i]
    for j in range(2):
        w[nu + j, nu + j] = rho[j]
        b[nu + j] = 0.0
    # Rows (maths §5): u(k-1) + I_tilde dU <= U_max + eps1 V1, ... dU <= dU_max + eps2 V2.
    for i in range(nu):
        c = i % N_INPUT
        h[i] = u_max[c] - u_prev[c]
        h[nu + i] = -u_min[c] + u_prev[c]
        h[2 * nu + i] = du_max[c]
        h[3 * nu + i] = -du_min[c]


@njit(export="f8[:, ::1](f8, f8, f8, i8, i8, f8[:], f8[:])")
def first_move_gain_nb(v_r, omega_r, dt_s, n_p, n_c, q_w, r_w):
    """Compiled body of :func:`first_move_gain` (a Cholesky solve of H against F's rows)."""
    phi, theta = prediction_matrices(v_r, omega_r, dt_s, n_p, n_c)
    nu = N_INPUT * n_c
    qtheta = theta.copy()
    for r in range(N_STATE * n_p):
        qtheta[r, :] *= q_w[r % N_STATE]
    hess = theta.T @ qtheta
    for i in range(nu):
        hess[i, i] += r_w[i % N_INPUT]
    f = qtheta.T @ phi  # (nu, 5)
    chol = np.zeros((nu, nu))
    cholesky(hess, chol, nu)  # H = Theta' Qbar Theta + Rbar > 0 (R > 0)
    y, x = np.empty(nu), np.empty(nu)
    out = np.empty((N_INPUT, N_AUG))
    for c in range(N_AUG):
        fwd_solve(chol, f[:, c].copy(), y, nu)
        bwd_solve(chol, y, x, nu)
        out[0, c] = -x[0]
        out[1, c] = -x[1]
    return out


def first_move_gain(wts: MpcWeights, v_r: float, omega_r: float) -> np.ndarray:
    """(2, 5) sensitivity d du*(k) / d x_tilde(k) of the MPC's first move, x_tilde = [e; u(k-1)].

    At inactive constraints the slacks are zero and the QP reduces to min 1/2 dU' H dU + dU' F
    x_tilde (H = Theta' Qbar Theta + Rbar, F = Theta' Qbar Phi), so dU* = -H^-1 F x_tilde and
    the first move's gain is the first two rows of -H^-1 F. The plant flies it for a lost
    command (:class:`swarm.control.command_hold.PolicySample`)."""
    return first_move_gain_nb(
        float(v_r), float(omega_r), wts.dt_s, wts.n_p, wts.n_c, wts.q_w, wts.r_w
    )


@njit(export="void(f8[:, :], " + "f8[:], " * 4 + "f8, f8, f8[:, :], f8, f8, f8, f8, f8[:, :])")
def plan_rollout_nb(steps, e, u, u_c, u_d, v_r, w_r, preview, dt_s, v_min, v_max, w_max, out):
    """Compiled body of :func:`swarm.control.controller.planned_commands`: rows j = 0 .. Nc-2 of out
    (Nc - 1, 2) the planned (v, omega) of tick k+1+j. steps (Nc, 2) the optimal du's; e (3,),
    u, u_c, u_d (2,) of tick k at reference speeds v_r, w_r; preview (M, 2) the reference speeds
    of ticks k+1 .. k+M (M = 0: held), the last one held beyond M."""
    a_bar, b_bar = discrete_error_model(v_r, w_r, dt_s)
    e, u, u_c = e.copy(), u.copy(), u_c.copy()
    e_next = np.empty(3)
    m = preview.shape[0]
    for j in range(1, steps.shape[0]):
        for r in range(3):  # e = A_bar e + B_bar u_c (eq 5)
            e_next[r] = (a_bar[r, 0] * e[0] + a_bar[r, 1] * e[1] + a_bar[r, 2] * e[2]
                         + b_bar[r, 0] * u_c[0] + b_bar[r, 1] * u_c[1])  # fmt: skip
        e[:] = e_next
        if m > 0:
            v_r, w_r = preview[min(j, m) - 1, 0], preview[min(j, m) - 1, 1]
            a_bar, b_bar = discrete_error_model(v_r, w_r, dt_s)
        for c in range(2):
            u[c] += steps[j, c]  # eq 19 continued
            u_c[c] = u[c] + u_d[c]
        out[j - 1, 0] = min(max(v_r * np.cos(e[2]) - u_c[0], v_min), v_max)
        out[j - 1, 1] = min(max(w_r - u_c[1], -w_max), w_max)


@njit(export="void(f8[:, :], " + "f8[:], " * 5 + "f8, f8, f8[:, :], f8, f8[:, :], f8[:, :])")
def policy_rollout_nb(steps, e, u, u_c, u_d, d_hat, v_r, w_r, refs, dt_s, e_out, u_c_out):
    """Compiled body of :meth:`swarm.control.controller.Controller._policy`: rows j = 0 .. M-1 of
    e_out (M, 3) and u_c_out (M, 2) for tick k+1+j. steps (Nc, 2) the optimal du's; e (3,),
    u, u_c, u_d, d_hat (2,) of tick k at reference speeds v_r, w_r; refs (M, 5) of ticks
    k+1 .. (the MPC's own model: the estimated disturbance included)."""
    a_bar, b_bar = discrete_error_model(v_r, w_r, dt_s)
    e, u, u_c = e.copy(), u.copy(), u_c.copy()
    e_next = np.empty(3)
    for j in range(refs.shape[0]):
        for r in range(3):  # e = A_bar e + B_bar (u_c + d_hat), as loops (see impulse_response)
            e_next[r] = (a_bar[r, 0] * e[0] + a_bar[r, 1] * e[1] + a_bar[r, 2] * e[2]
                         + b_bar[r, 0] * (u_c[0] + d_hat[0])
                         + b_bar[r, 1] * (u_c[1] + d_hat[1]))  # fmt: skip
        e[:] = e_next
        a_bar, b_bar = discrete_error_model(refs[j, 3], refs[j, 4], dt_s)
        u = u + steps[j + 1]
        u_c = u + u_d
        e_out[j] = e
        u_c_out[j] = u_c


def constraint_matrix(n_c: int, v1max: np.ndarray, v2max: np.ndarray) -> np.ndarray:
    """E of eq 16 with maths §5's corrected signs: (8 Nc, 2 Nc + 2)."""
    nu = N_INPUT * n_c
    i_tilde = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(N_INPUT))
    v1 = np.tile(np.asarray(v1max, dtype=float), n_c)
    v2 = np.tile(np.asarray(v2max, dtype=float), n_c)
    g = np.zeros((4 * nu, nu + 2))
    g[:nu, :nu] = i_tilde
    g[nu : 2 * nu, :nu] = -i_tilde
    g[:nu, nu] = -v1
    g[nu : 2 * nu, nu] = -v1
    g[2 * nu : 3 * nu, :nu] = np.eye(nu)
    g[3 * nu :, :nu] = -np.eye(nu)
    g[2 * nu : 3 * nu, nu + 1] = -v2
    g[3 * nu :, nu + 1] = -v2
    return g


@njit(export="f8[::1](f8[::1], i8)")
def shift_row_multipliers(y, n_c):
    """Warm start (maths §6b.5): shift each group's multipliers by one control step."""
    nu = N_INPUT * n_c
    out = np.empty_like(y)
    for g in range(4):
        base = g * nu
        for i in range(nu):
            src = min(i + N_INPUT, nu - N_INPUT + (i % N_INPUT))
            out[base + i] = y[base + src]
    return out


@dataclass(frozen=True)
class MpcWeights:
    """Diagonal weights and bounds of eq 13-14 (maths §8). All arrays float64."""

    n_p: int
    n_c: int
    dt_s: float
    q_w: np.ndarray  # (3,) on [x_e, y_e, theta_e]
    r_w: np.ndarray  # (2,) on du
    rho: np.ndarray  # (2,) on eps
    u_min: np.ndarray  # (2,)
    u_max: np.ndarray  # (2,)
    du_min: np.ndarray  # (2,)
    du_max: np.ndarray  # (2,)
    v1max: np.ndarray  # (2,)
    v2max: np.ndarray  # (2,)
    eps_max: float


class MpcProblem:
    """Preallocated QP data of one UAV's MPC; :meth:`update` refills it for a tick."""

    def __init__(self, wts: MpcWeights) -> None:
        self.wts = wts
        nu = N_INPUT * wts.n_c
        self.n = nu + 2
        self.m = 4 * nu
        self.P = np.zeros((self.n, self.n))
        self.q = np.zeros(self.n)
        self.h = np.zeros(self.m)
        self.G = constraint_matrix(wts.n_c, wts.v1max, wts.v2max)
        self.lb = np.full(self.n, -np.inf)
        self.ub = np.full(self.n, np.inf)
        self.lb[nu:] = 0.0  # maths §5: 0 <= eps <= eps_max
        self.ub[nu:] = wts.eps_max

    def update(self, v_r: float, omega_r: float, e: np.ndarray, u_prev: np.ndarray) -> None:
        """Refill P, q, h for reference speeds [m/s, rad/s], e (3,) and u(k-1) (2,)."""
        w = self.wts
        fill_qp(
            float(v_r),
            float(omega_r),
            w.dt_s,
            w.n_p,
            w.n_c,
            e,
            u_prev,
            w.q_w,
            w.r_w,
            w.rho,
            w.u_min,
            w.u_max,
            w.du_min,
            w.du_max,
            self.P,
            self.q,
            self.h,
        )

    def objective(self, zeta: np.ndarray) -> float:
        """1/2 zeta' P zeta + q' zeta for zeta (n,)."""
        return float(0.5 * zeta @ self.P @ zeta + self.q @ zeta)
