"""Input disturbances d(t) on (v, omega) [m/s, rad/s] (maths §1), matched with the input.

Applied speeds = commanded + d(t), |d_j| <= d_max. Only the command is held over a sample
(zero-order hold); the deterministic models (constant, sinusoid, gust: functions of t) are
evaluated by the plant at every RK4 stage time (:meth:`Disturbance.at_times`), a
continuous-time disturbance. The seeded random model is piecewise constant: one draw per
sample (:meth:`Disturbance.sample`), held over it. Randomness comes from a seeded
``numpy.random.Generator`` passed in, so a run is reproducible in and out of process.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MODELS = ("none", "constant", "sinusoid", "random", "gust")


@dataclass(frozen=True)
class DisturbanceSpec:
    """Parameters of every model; ``model`` selects one (see :data:`MODELS`).

    constant: d = constant (2,), its sign alternating along the chain (UAV 1 +, UAV 2 -, ...)
    when ``constant_alternating`` (a uniform wind cancels between neighbours).
    sinusoid (maths §1): d_j = amplitude_j sin(freq_j t + phase_j
    + uav_id * phase_per_uav_j). random: uniform in [-amplitude, amplitude], drawn once per
    sample and constant within it (not a function of t). gust: a 1 - cos gust of peak
    ``amplitude`` from ``gust_start_s`` for ``gust_duration_s``. Every model is clipped to
    |d| <= d_max.
    """

    model: str = "none"
    d_max: tuple[float, float] = (0.1, 0.1)
    constant: tuple[float, float] = (0.1, -0.1)
    constant_alternating: bool = True
    amplitude: tuple[float, float] = (0.1, 0.1)
    freq_radps: tuple[float, float] = (0.1, 0.2)
    phase_rad: tuple[float, float] = (0.0, 0.7)
    phase_per_uav_rad: tuple[float, float] = (1.3, 2.1)
    gust_start_s: float = 60.0
    gust_duration_s: float = 10.0


class Disturbance:
    """Evaluates a :class:`DisturbanceSpec` for UAV ids at sample times."""

    def __init__(self, spec: DisturbanceSpec, rng: np.random.Generator) -> None:
        if spec.model not in MODELS:
            raise ValueError(f"disturbance.model: {spec.model!r} is not one of {MODELS}")
        self.spec = spec
        # One stream per UAV id, derived from the generator passed in, so that the draws of a
        # UAV do not depend on which other UAVs exist (agents join and leave).
        self._base_seed = int(rng.integers(2**63))
        self._streams: dict[int, np.random.Generator] = {}
        self._d_max = np.asarray(spec.d_max, dtype=float)

    @property
    def time_varying(self) -> bool:
        """True when d is a non-constant function of t (sinusoid, gust): the plant evaluates
        it at every RK4 stage (:meth:`at_times`). False for none and constant (a constant)
        and random (one draw per sample, held over it)."""
        return self.spec.model in ("sinusoid", "gust")

    def sample(self, t_s: float, uav_ids: np.ndarray) -> np.ndarray:
        """d for each UAV at time t_s: (N, 2) [m/s, rad/s]. Call once per sample, in order
        (the random model draws once per call: its value over the sample from t_s)."""
        sp = self.spec
        n = len(uav_ids)
        if sp.model == "random":
            amp = np.asarray(sp.amplitude, dtype=float)
            d = np.array([self._stream(int(i)).uniform(-amp, amp) for i in uav_ids]).reshape(n, 2)
            return np.clip(d, -self._d_max, self._d_max)
        return self.at_times(np.array([float(t_s)]), uav_ids)[0]

    def at_times(self, t_s: np.ndarray, uav_ids: np.ndarray) -> np.ndarray:
        """d of a deterministic model at times t_s (M,) [s]: (M, N, 2) [m/s, rad/s].

        Pure (no state): the plant calls it at the RK4 stage times within a sample. The random
        model has no value at an arbitrary t (a draw per sample: :meth:`sample`) and raises.
        """
        sp = self.spec
        t = np.asarray(t_s, dtype=float).reshape(-1)
        m, n = len(t), len(uav_ids)
        if sp.model == "none":
            d = np.zeros((m, n, 2))
        elif sp.model == "constant":
            row = np.asarray(sp.constant, dtype=float)
            if sp.constant_alternating:
                row = row * np.where(np.asarray(uav_ids) % 2 == 1, 1.0, -1.0)[:, None]
            d = np.broadcast_to(row, (m, n, 2)).copy()
        elif sp.model == "sinusoid":
            ids = np.asarray(uav_ids, dtype=float)[:, None]
            per_uav = ids * np.asarray(sp.phase_per_uav_rad, dtype=float)  # (N, 2)
            # freq t + phase + id q, summed in that order (maths §1)
            d = (np.asarray(sp.freq_radps, dtype=float) * t[:, None] + sp.phase_rad)[:, None, :]
            d = d + per_uav[None, :, :]
            np.sin(d, out=d)
            d *= np.asarray(sp.amplitude, dtype=float)
        elif sp.model == "gust":
            tau = (t - sp.gust_start_s) / sp.gust_duration_s
            inside = (tau >= 0.0) & (tau <= 1.0)
            shape = np.where(inside, 0.5 * (1.0 - np.cos(2.0 * math.pi * tau)), 0.0)
            row = np.asarray(sp.amplitude, dtype=float) * shape[:, None]  # (M, 2)
            d = np.broadcast_to(row[:, None, :], (m, n, 2)).copy()
        else:
            raise ValueError("disturbance.model random: one draw per sample, not a function of t")
        if sp.model in ("sinusoid", "gust") and np.all(np.abs(sp.amplitude) <= self._d_max):
            return d  # |d| <= |amplitude| <= d_max: the clip is the identity (the plant's hot path)
        return np.clip(d, -self._d_max, self._d_max)

    def _stream(self, uav_id: int) -> np.random.Generator:
        if uav_id not in self._streams:
            self._streams[uav_id] = np.random.default_rng([self._base_seed, uav_id])
        return self._streams[uav_id]
