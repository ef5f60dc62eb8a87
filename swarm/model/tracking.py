"""Body-frame tracking error and its linearisation (paper eq 2-5, maths §3).

The reference r = (x_r, y_r, theta_r, v_r, omega_r) [m, m, rad, m/s, rad/s] is the leader's
virtual unicycle or, for a follower, its predecessor's broadcast state of tick k - D.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.model.unicycle import wrap_angle
from swarm.runtime.jit import njit


@njit(export="f8[::1](f8[:], f8[:])")
def tracking_error(ref, pose):
    """Eq 2 (maths §3): e = [x_e, y_e, theta_e] in the vehicle's body frame.

    ref : (>=3,) [m, m, rad, ...]; pose : (3,) [m, m, rad]. Returns e : (3,) [m, m, rad];
    x_e is along the heading, y_e across it.
    """
    dx = ref[0] - pose[0]
    dy = ref[1] - pose[1]
    c = math.cos(pose[2])
    s = math.sin(pose[2])
    e = np.empty(3)
    e[0] = dx * c + dy * s
    e[1] = -dx * s + dy * c
    e[2] = wrap_angle(ref[2] - pose[2])
    return e


@njit(export="UniTuple(f8[:, ::1], 2)(f8, f8, f8)")
def discrete_error_model(v_r, omega_r, dt_s):
    """Forward-Euler error model (eq 4-5), linearised at omega = omega_r (maths §3).

    Returns A_bar (3, 3) and B_bar (3, 2): e(k+1) = A_bar e(k) + B_bar u(k) (+ B_bar d(k)).
    """
    a_bar = np.eye(3)
    a_bar[0, 1] = dt_s * omega_r
    a_bar[1, 0] = -dt_s * omega_r
    a_bar[1, 2] = dt_s * v_r
    b_bar = np.zeros((3, 2))
    b_bar[0, 0] = dt_s
    b_bar[2, 1] = dt_s
    return a_bar, b_bar


def input_from_speeds(
    ref: np.ndarray, e: np.ndarray, v_mps: float, omega_radps: float
) -> np.ndarray:
    """Error-model input u = [v_r cos(theta_e) - v, omega_r - omega] (eq 3). Shape (2,)."""
    return input_at(ref[3], ref[4], e, v_mps, omega_radps)


def input_at(
    v_r: float, omega_r: float, e: np.ndarray, v_mps: float, omega_radps: float
) -> np.ndarray:
    """:func:`input_from_speeds` at reference speeds v_r [m/s], omega_r [rad/s]. Shape (2,)."""
    return np.array([v_r * math.cos(e[2]) - v_mps, omega_r - omega_radps])


def speeds_from_input(ref: np.ndarray, e: np.ndarray, u: np.ndarray) -> tuple[float, float]:
    """Inverse of :func:`input_from_speeds`: v = v_r cos(theta_e) - u1, omega = omega_r - u2."""
    return float(ref[3] * math.cos(e[2]) - u[0]), float(ref[4] - u[1])
