"""Discrete disturbance observer and compensation (paper eq 24-30, maths §7).

The observer estimates the matched disturbance d of the error model
e(k+1) = A_bar e(k) + B_bar u_c(k) + B_bar_d d(k), with B_bar_d = B_bar:

    d_hat(k)  = z(k) + L e(k)                                        (eq 27)
    z(k+1)    = (I - L B_bar_d) d_hat(k) - L (A_bar e(k) + B_bar u_c(k))   (eq 28, discrete)

so that d_hat(k+1) = d_hat(k) + L B_bar_d (d(k) - d_hat(k)): the estimation error has the
pole I - L B_bar_d (0.5 for the paper's L and tau = 0.5 s). Compensation u_d = K_d d_hat with
K_d = -pinv(B_bar) B_bar_d = -I_2 (eq 25-26; the paper's 3x1 K_d cannot multiply a 2-vector).

Note the sign: a physical input disturbance (v, omega) += d_phys enters the error model as
d = -d_phys (u = v_r cos(theta_e) - v), so d_hat estimates -d_phys; see :func:`physical`.
"""

from __future__ import annotations

import numpy as np

from swarm.model.tracking import discrete_error_model
from swarm.runtime.jit import njit

PAPER_GAIN = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


class DisturbanceObserver:
    """State z (2,) of eq 27-28 for one UAV.

    gain : (2, 3) L; dt_s : sample time [s]; d_hat_max : (2,) clip bound of |d_hat|;
    state : (3,) float64 where z lives, [z_1, z_2, 1.0 once initialised] (default: its own; the
    controller passes a view of the array its compiled step reads, swarm.control.kernels).
    """

    def __init__(
        self,
        gain: np.ndarray,
        dt_s: float,
        d_hat_max: np.ndarray,
        state: np.ndarray | None = None,
    ) -> None:
        self.gain = np.asarray(gain, dtype=float)
        if self.gain.shape != (2, 3):
            raise ValueError(f"observer gain must have shape (2, 3), got {self.gain.shape}")
        self.dt_s = float(dt_s)
        self.d_hat_max = np.asarray(d_hat_max, dtype=float)
        _, b_bar = discrete_error_model(0.0, 0.0, self.dt_s)
        self.i_minus_lbd = np.eye(2) - self.gain @ b_bar  # B_bar_d = B_bar (maths §1)
        if state is None:
            state = np.zeros(3)
        elif state.shape != (3,) or state.dtype != np.float64:
            raise ValueError(f"observer state must be a (3,) float64 array, got {state.shape}")
        self._state = state
        self._state[2] = 0.0

    @property
    def z(self) -> np.ndarray | None:
        """(2,) the state z of eq 27-28 (a copy), None before the first estimate."""
        return self._state[:2].copy() if self._state[2] else None

    @z.setter
    def z(self, value: np.ndarray | None) -> None:
        if value is None:
            self._state[2] = 0.0  # the next estimate starts again from d_hat = 0
        else:
            self._state[:2] = value
            self._state[2] = 1.0

    def pole_radius(self) -> float:
        """Spectral radius of I - L B_bar_d: the estimate converges iff it is < 1."""
        return float(np.max(np.abs(np.linalg.eigvals(self.i_minus_lbd))))

    def estimate(self, e: np.ndarray) -> np.ndarray:
        """d_hat(k) (2,) from e(k) (3,) [m, m, rad], eq 27, clipped to d_hat_max.

        On the first call z is initialised to -L e(0), i.e. d_hat(0) = 0: the initial tracking
        error is not a disturbance (with z(0) = 0 the paper's observer would report L e(0)).
        """
        e = np.asarray(e, dtype=float)
        if not self._state[2]:
            self.z = -(self.gain @ e)
        return estimate_nb(self._state[:2], self.gain, e, self.d_hat_max)

    def advance(
        self, d_hat: np.ndarray, e: np.ndarray, u_c: np.ndarray, v_r: float, omega_r: float
    ) -> None:
        """z(k+1) from d_hat(k) (2,), e(k) (3,), the applied input u_c(k) (2,) (eq 28)."""
        self.z = advance_nb(self.i_minus_lbd, self.gain, np.asarray(d_hat, dtype=float),
                            np.asarray(e, dtype=float), np.asarray(u_c, dtype=float),
                            float(v_r), float(omega_r), self.dt_s)  # fmt: skip


# The observer's two steps as compiled kernels: a controller step calls each once, and in the
# swarm's processes their numpy form (six small products and a clip) cost 14 % of an agent's
# Python per tick (py-spy, N = 3), the calls more than the arithmetic.
@njit(export="f8[::1](f8[:], f8[:, :], f8[:], f8[:])")
def estimate_nb(z, gain, e, d_hat_max):
    """Eq 27: d_hat = clip(z + L e, -d_hat_max, d_hat_max). z (2,), L (2, 3), e (3,)."""
    out = np.empty(2)
    for i in range(2):  # loops, not ``@``: a BLAS call costs more than these six products
        d = z[i] + gain[i, 0] * e[0] + gain[i, 1] * e[1] + gain[i, 2] * e[2]
        out[i] = min(max(d, -d_hat_max[i]), d_hat_max[i]) if d == d else d  # NaN stays NaN
    return out


@njit(export="f8[::1](f8[:, :], f8[:, :], f8[:], f8[:], f8[:], f8, f8, f8)")
def advance_nb(i_minus_lbd, gain, d_hat, e, u_c, v_r, omega_r, dt_s):
    """Eq 28: z(k+1) = (I - L B_bar) d_hat - L (A_bar e + B_bar u_c)."""
    a_bar, b_bar = discrete_error_model(v_r, omega_r, dt_s)
    pred = np.empty(3)  # A_bar e + B_bar u_c
    for r in range(3):
        pred[r] = (a_bar[r, 0] * e[0] + a_bar[r, 1] * e[1] + a_bar[r, 2] * e[2]
                   + b_bar[r, 0] * u_c[0] + b_bar[r, 1] * u_c[1])  # fmt: skip
    out = np.empty(2)
    for i in range(2):
        lp = gain[i, 0] * pred[0] + gain[i, 1] * pred[1] + gain[i, 2] * pred[2]
        out[i] = i_minus_lbd[i, 0] * d_hat[0] + i_minus_lbd[i, 1] * d_hat[1] - lp
    return out


def compensation(d_hat: np.ndarray) -> np.ndarray:
    """u_d = K_d d_hat with K_d = -I_2 (maths §7). d_hat : (2,)."""
    return -np.asarray(d_hat)


def physical(d_hat: np.ndarray) -> np.ndarray:
    """The estimate expressed as a physical (v, omega) disturbance [m/s, rad/s]: -d_hat."""
    return -np.asarray(d_hat)
