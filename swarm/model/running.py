"""Running statistics for a run's summary: memory flat in run length.

A long-running process (the plant) cannot keep every tick's samples for its summary: a
40,000-tick run of the paper scenario grew the plant by 54 MB that way. These keep what the
summary needs and nothing per tick:

- :class:`QuantileSketch`: p50/p99 of nonnegative samples in a log-bucketed histogram
  (DDSketch's buckets, each with the exact minimum and maximum of its samples).
  **Error bound**: for samples ``x >= 0`` and ``p`` in [0, 100],
  ``|sketch.percentile(p) - numpy.percentile(x, p)| <= rel_error * numpy.percentile(x, p) +
  min_value`` (numpy's default, linear interpolation). Why: each order statistic is read from
  the bucket holding it, whose representative is within ``rel_error`` of every value in the
  bucket (``min_value`` absolute below ``min_value``); numpy's percentile interpolates two order
  statistics with weights ``1 - f`` and ``f``, and so does the sketch, so the errors add up
  to at most ``rel_error`` times the interpolated value. A bucket whose samples are all equal
  answers exactly (integer iteration counts below ``1 / (2 rel_error)`` are exact).
  Memory: at most ``ln(max_value / min_value) / ln(gamma)`` buckets (24 bytes each), whatever
  the number of samples; ``gamma = (1 + rel_error) / (1 - rel_error)``.
- :class:`CompensatedSum`: Neumaier's compensated sum (RMS sums equal numpy's to rounding).
- :class:`RunningUavMetrics`: one UAV's :class:`swarm.model.metrics.UavMetrics` built tick by
  tick, the same numbers as :func:`swarm.model.metrics.uav_metrics` on all the ticks (the
  RMS, the maxima and the final error up to float summation; the percentiles within the
  sketch's bound).

Pure: numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from swarm.model.metrics import UavMetrics

DEFAULT_REL_ERROR = 0.005  # 0.5 %: below the run-to-run noise of solve times (seen: 5-20 %)


class QuantileSketch:
    """Percentiles of nonnegative samples in bounded memory (see the module docstring).

    Parameters
    ----------
    rel_error : float
        Relative error bound ``alpha`` of a percentile, in (0, 0.5).
    min_value : float
        Samples below this go to one bucket of their own (absolute error ``min_value``).
    max_value : float
        Largest sample accepted (bounds the number of buckets).
    batch : int
        Samples kept before they are binned at once (vectorised: adding one costs a list
        append).
    """

    def __init__(
        self,
        rel_error: float = DEFAULT_REL_ERROR,
        min_value: float = 1e-12,
        max_value: float = 1e15,
        batch: int = 1024,
    ) -> None:
        if not 0.0 < rel_error < 0.5:
            raise ValueError(f"rel_error must be in (0, 0.5), got {rel_error!r}")
        if not 0.0 < min_value < max_value < math.inf:
            raise ValueError(f"need 0 < min_value < max_value < inf, got {min_value}, {max_value}")
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        self.rel_error, self.min_value, self.max_value = rel_error, min_value, max_value
        self._gamma = (1.0 + rel_error) / (1.0 - rel_error)
        self._ln_gamma = math.log(self._gamma)
        self._batch = int(batch)
        self._pending: list[float] = []
        self._n = 0
        # Bucket i (i >= _lo) covers (gamma**(i-1), gamma**i]: counts, exact min and max.
        self._lo = 0
        self._counts = np.zeros(0, dtype=np.int64)
        self._mins = np.zeros(0)
        self._maxs = np.zeros(0)
        self._zero = [0, math.inf, -math.inf]  # samples < min_value: count, min, max

    @property
    def max_buckets(self) -> int:
        """Upper bound of the number of buckets (memory: 24 bytes each)."""
        return math.ceil(math.log(self.max_value / self.min_value) / self._ln_gamma) + 2

    def __len__(self) -> int:
        return self._n + len(self._pending)

    @property
    def buckets(self) -> int:
        """Buckets allocated now."""
        self._flush()
        return len(self._counts)

    def add(self, x: float) -> None:
        """Add one sample ``x`` (0 <= x <= max_value; ValueError otherwise)."""
        if not 0.0 <= x <= self.max_value:  # also NaN
            raise ValueError(f"sample {x!r} outside [0, {self.max_value:g}]")
        self._pending.append(float(x))
        if len(self._pending) >= self._batch:
            self._flush()

    def extend(self, xs: Iterable[float]) -> None:
        """Add every sample of ``xs``."""
        for x in xs:
            self.add(x)

    def _flush(self) -> None:
        if not self._pending:
            return
        a = np.asarray(self._pending, dtype=float)
        self._pending = []
        self._n += len(a)
        small = a < self.min_value
        if small.any():
            z = a[small]
            self._zero[0] += len(z)
            self._zero[1] = min(self._zero[1], float(z.min()))
            self._zero[2] = max(self._zero[2], float(z.max()))
            a = a[~small]
        if not len(a):
            return
        idx = np.ceil(np.log(a) / self._ln_gamma).astype(np.int64)
        lo, hi = int(idx.min()), int(idx.max())
        if not len(self._counts):
            self._lo = lo
            size = hi - lo + 1
            self._counts = np.zeros(size, dtype=np.int64)
            self._mins, self._maxs = np.full(size, np.inf), np.full(size, -np.inf)
        else:
            cur_hi = self._lo + len(self._counts) - 1
            new_lo, new_hi = min(lo, self._lo), max(hi, cur_hi)
            if (new_lo, new_hi) != (self._lo, cur_hi):
                before, after = self._lo - new_lo, new_hi - cur_hi
                self._counts = np.concatenate(
                    [np.zeros(before, np.int64), self._counts, np.zeros(after, np.int64)]
                )
                self._mins = np.concatenate([np.full(before, np.inf), self._mins,
                                             np.full(after, np.inf)])  # fmt: skip
                self._maxs = np.concatenate([np.full(before, -np.inf), self._maxs,
                                             np.full(after, -np.inf)])  # fmt: skip
                self._lo = new_lo
        j = idx - self._lo
        self._counts += np.bincount(j, minlength=len(self._counts))
        np.minimum.at(self._mins, j, a)
        np.maximum.at(self._maxs, j, a)

    def _value_at_rank(self, r: int, cum: np.ndarray) -> float:
        """Estimate of the ``r``-th smallest sample (0-based)."""
        zc, zmin, zmax = self._zero
        if r < zc:
            return zmin if zmin == zmax else 0.5 * (zmin + zmax)
        b = int(np.searchsorted(cum, r - zc, side="right"))
        bmin, bmax = float(self._mins[b]), float(self._maxs[b])
        if bmin == bmax:
            return bmin
        rep = 2.0 * self._gamma ** (self._lo + b) / (self._gamma + 1.0)
        return min(max(rep, bmin), bmax)

    def percentile(self, p: float) -> float:
        """The ``p``-th percentile (0..100) as numpy's linear method, within the module's
        bound; NaN without samples."""
        if not 0.0 <= p <= 100.0:
            raise ValueError(f"percentile {p!r} outside [0, 100]")
        self._flush()
        n = self._n
        if n == 0:
            return float("nan")
        cum = np.cumsum(self._counts)
        h = (n - 1) * (p / 100.0)
        lo = math.floor(h)
        hi = min(lo + 1, n - 1)
        f = h - lo
        v_lo = self._value_at_rank(lo, cum)
        if f == 0.0 or hi == lo:
            return v_lo
        v_hi = self._value_at_rank(hi, cum)
        return v_lo + f * (v_hi - v_lo)


class CompensatedSum:
    """A running float sum with Neumaier's compensation (error independent of the count)."""

    __slots__ = ("_c", "_s")

    def __init__(self) -> None:
        self._s = 0.0
        self._c = 0.0

    def add(self, x: float) -> None:
        s = self._s
        t = s + x
        if abs(s) >= abs(x):
            self._c += (s - t) + x
        else:
            self._c += (x - t) + s
        self._s = t

    @property
    def value(self) -> float:
        return self._s + self._c


class RunningUavMetrics:
    """One UAV's metrics built tick by tick (:func:`swarm.model.metrics.uav_metrics`'s).

    Parameters
    ----------
    u_min, u_max : (2,)
        The MPC's input bounds (for the violation).
    duration_s : float
        The run's duration [s]: the second half is ``t >= duration_s / 2``.
    rel_error : float
        The percentiles' relative error (:class:`QuantileSketch`).
    """

    def __init__(
        self,
        u_min: Iterable[float],
        u_max: Iterable[float],
        duration_s: float,
        rel_error: float = DEFAULT_REL_ERROR,
    ) -> None:
        self.u_min = tuple(float(v) for v in u_min)
        self.u_max = tuple(float(v) for v in u_max)
        self.half_s = 0.5 * float(duration_s)
        self.n = 0
        self.sum_sq = CompensatedSum()
        self.n_half = 0
        self.sum_sq_half = CompensatedSum()
        self.last_t_s = -math.inf
        self.final_error_m = float("nan")
        self.max_violation = 0.0
        self.iterations = QuantileSketch(rel_error)
        self.iterations_max = 0
        self.solve_time_s = QuantileSketch(rel_error)

    def add(
        self,
        t_s: float,
        err_xy_m: tuple[float, float],
        u: tuple[float, float],
        iterations: int,
        solve_time_s: float,
        mpc_ran: bool = True,
    ) -> None:
        """One tick: time [s], tracking error (x_e, y_e) [m], MPC input (2,), solver
        iterations (>= 0), solve time [s] (>= 0); ``mpc_ran`` False: the approach law flew it
        (only the error counts). Ticks may come in any order; each must come once."""
        d = math.hypot(err_xy_m[0], err_xy_m[1])
        self.n += 1
        self.sum_sq.add(d * d)
        if t_s >= self.half_s:
            self.n_half += 1
            self.sum_sq_half.add(d * d)
        if t_s > self.last_t_s:
            self.last_t_s, self.final_error_m = t_s, d
        if not mpc_ran:
            return
        for i in (0, 1):
            v = max(u[i] - self.u_max[i], self.u_min[i] - u[i], 0.0)
            if v > self.max_violation:
                self.max_violation = v
        self.iterations.add(iterations)
        self.iterations_max = max(self.iterations_max, int(iterations))
        self.solve_time_s.add(solve_time_s)

    def metrics(self, uav_id: int) -> UavMetrics:
        """The UAV's :class:`UavMetrics` so far (NaN where there are no samples, as
        :func:`swarm.model.metrics.uav_metrics`)."""
        nan = float("nan")
        return UavMetrics(
            id=int(uav_id),
            rms_error_m=math.sqrt(self.sum_sq.value / self.n) if self.n else nan,
            rms_error_second_half_m=(
                math.sqrt(self.sum_sq_half.value / self.n_half) if self.n_half else nan
            ),
            final_error_m=self.final_error_m,
            max_u_violation=self.max_violation,
            solver_iterations_p50=self.iterations.percentile(50),
            solver_iterations_p99=self.iterations.percentile(99),
            solver_iterations_max=self.iterations_max,
            solve_time_p50_s=self.solve_time_s.percentile(50),
            solve_time_p99_s=self.solve_time_s.percentile(99),
        )
