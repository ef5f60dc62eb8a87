"""Unicycle vehicle (paper eq 1) and the plant's RK4 integrator (maths §1).

State ``s = (x, y, theta)`` [m, m, rad], input ``(v, omega)`` [m/s, rad/s]: either constant
over one sample (:func:`rk4_step_all`) or given at every RK4 stage time
(:func:`rk4_step_all_staged`: the command is held, the disturbance added to it varies with t).
Pure numpy/numba.
"""

from __future__ import annotations

import math

import numpy as np

from swarm.runtime.jit import njit

TWO_PI = 2.0 * math.pi


@njit(export="f8(f8)")
def wrap_angle(a: float) -> float:
    """Wrap an angle [rad] to [-pi, pi)."""
    return (a + math.pi) % TWO_PI - math.pi


@njit(cache=True)
def _rk4_unicycle(x, y, th, v, w, h, substeps):
    for _ in range(substeps):
        # k1..k4 of eq 1 with constant (v, w); written out to stay allocation-free.
        c1, s1 = math.cos(th), math.sin(th)
        th2 = th + 0.5 * h * w
        c2, s2 = math.cos(th2), math.sin(th2)
        c4, s4 = math.cos(th + h * w), math.sin(th + h * w)
        x += h / 6.0 * v * (c1 + 4.0 * c2 + c4)
        y += h / 6.0 * v * (s1 + 4.0 * s2 + s4)
        th += h * w
    return x, y, th


@njit(export="void(f8[:, :], f8[:], f8[:], f8, i8)")
def rk4_step_all(states, v, w, dt_s, substeps):
    """Integrate every unicycle over one sample, in place.

    states : (N, 3) [m, m, rad]; v : (N,) [m/s]; w : (N,) [rad/s] applied inputs.
    """
    h = dt_s / substeps
    for i in range(states.shape[0]):
        x, y, th = _rk4_unicycle(states[i, 0], states[i, 1], states[i, 2], v[i], w[i], h, substeps)
        states[i, 0] = x
        states[i, 1] = y
        states[i, 2] = wrap_angle(th)


@njit(cache=True)
def _rk4_unicycle_staged(x, y, th, v, w, h, substeps):
    for j in range(substeps):
        # Classical RK4 of eq 1 with time-varying inputs: (v, w)[2j] at the sub-step's start,
        # [2j + 1] at its midpoint (stages 2 and 3), [2j + 2] at its end (stage 4).
        v1, w1 = v[2 * j], w[2 * j]
        v2, w2 = v[2 * j + 1], w[2 * j + 1]
        v4, w4 = v[2 * j + 2], w[2 * j + 2]
        th2 = th + 0.5 * h * w1
        th3 = th + 0.5 * h * w2
        th4 = th + h * w2
        c1, s1 = math.cos(th), math.sin(th)
        c2, s2 = math.cos(th2), math.sin(th2)
        c3, s3 = math.cos(th3), math.sin(th3)
        c4, s4 = math.cos(th4), math.sin(th4)
        x += h / 6.0 * (v1 * c1 + 2.0 * v2 * (c2 + c3) + v4 * c4)
        y += h / 6.0 * (v1 * s1 + 2.0 * v2 * (s2 + s3) + v4 * s4)
        th += h / 6.0 * (w1 + 4.0 * w2 + w4)
    return x, y, th


@njit(export="void(f8[:, :], f8[:, :], f8[:, :], f8, i8)")
def rk4_step_all_staged(states, v, w, dt_s, substeps):
    """Integrate every unicycle over one sample, in place, with inputs varying within it.

    states : (N, 3) [m, m, rad]; v : (N, 2 substeps + 1) [m/s], w : (N, 2 substeps + 1)
    [rad/s]: the applied inputs at the stage times t_k + m h / 2, m = 0 .. 2 substeps,
    h = dt_s / substeps (each sub-step's start, midpoint and end). With every column equal it
    is :func:`rk4_step_all` up to rounding.
    """
    h = dt_s / substeps
    for i in range(states.shape[0]):
        x, y, th = _rk4_unicycle_staged(
            states[i, 0], states[i, 1], states[i, 2], v[i], w[i], h, substeps
        )
        states[i, 0] = x
        states[i, 1] = y
        states[i, 2] = wrap_angle(th)


def rk4_step(state: np.ndarray, v_mps: float, omega_radps: float, dt_s: float, substeps: int = 10):
    """One sample of eq 1 for one vehicle.

    state : (3,) [m, m, rad]. Returns the new (3,) state, heading wrapped to [-pi, pi).
    """
    s = np.array(state, dtype=np.float64).reshape(1, 3)
    rk4_step_all(s, np.array([v_mps]), np.array([omega_radps]), float(dt_s), int(substeps))
    return s[0]


def unicycle_exact(state: np.ndarray, v_mps: float, omega_radps: float, t_s: float) -> np.ndarray:
    """Closed-form solution of eq 1 for constant (v, omega): a circular arc or a line.

    Used as the independent reference for the integrator. state : (3,) [m, m, rad].
    """
    x, y, th = (float(a) for a in state)
    if abs(omega_radps) < 1e-12:
        return np.array([x + v_mps * t_s * math.cos(th), y + v_mps * t_s * math.sin(th), th])
    th1 = th + omega_radps * t_s
    r = v_mps / omega_radps
    return np.array(
        [x + r * (math.sin(th1) - math.sin(th)), y - r * (math.cos(th1) - math.cos(th)), th1]
    )


def apply_limits(
    v_mps: np.ndarray,
    omega_radps: np.ndarray,
    v_min_mps: float,
    v_max_mps: float,
    omega_max_radps: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Saturate speeds to the vehicle's physical envelope (maths §1). Shapes (N,)."""
    return np.clip(v_mps, v_min_mps, v_max_mps), np.clip(
        omega_radps, -omega_max_radps, omega_max_radps
    )
