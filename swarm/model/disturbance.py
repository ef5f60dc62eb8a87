"""Input disturbances d(t) on (v, omega) [m/s, rad/s] (maths §1), matched with the input.

Applied speeds = commanded + d, |d_j| <= d_max. Each model is evaluated at the start of a
sample and held over it (zero-order hold, like the command). Randomness comes from a seeded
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
    + uav_id * phase_per_uav_j). random: uniform in [-amplitude, amplitude], redrawn every
    sample. gust: a 1 - cos gust of peak ``amplitude`` from ``gust_start_s`` for
    ``gust_duration_s``. Every model is clipped to |d| <= d_max.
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

    def sample(self, t_s: float, uav_ids: np.ndarray) -> np.ndarray:
        """d for each UAV at time t_s: (N, 2) [m/s, rad/s]. Call once per sample, in order."""
        sp = self.spec
        n = len(uav_ids)
        if sp.model == "none":
            d = np.zeros((n, 2))
        elif sp.model == "constant":
            d = np.tile(np.asarray(sp.constant, dtype=float), (n, 1))
            if sp.constant_alternating:
                d *= np.where(np.asarray(uav_ids) % 2 == 1, 1.0, -1.0)[:, None]
        elif sp.model == "sinusoid":
            ids = np.asarray(uav_ids, dtype=float)[:, None]
            arg = (
                np.asarray(sp.freq_radps) * t_s
                + np.asarray(sp.phase_rad)
                + ids * np.asarray(sp.phase_per_uav_rad)
            )
            d = np.asarray(sp.amplitude) * np.sin(arg)
        elif sp.model == "random":
            amp = np.asarray(sp.amplitude, dtype=float)
            d = np.array([self._stream(int(i)).uniform(-amp, amp) for i in uav_ids]).reshape(n, 2)
        else:  # gust
            tau = (t_s - sp.gust_start_s) / sp.gust_duration_s
            shape = 0.5 * (1.0 - math.cos(2.0 * math.pi * tau)) if 0.0 <= tau <= 1.0 else 0.0
            d = np.tile(np.asarray(sp.amplitude, dtype=float) * shape, (n, 1))
        return np.clip(d, -self._d_max, self._d_max)

    def _stream(self, uav_id: int) -> np.random.Generator:
        if uav_id not in self._streams:
            self._streams[uav_id] = np.random.default_rng([self._base_seed, uav_id])
        return self._streams[uav_id]
