"""swarm.model.running: the plant's running summary statistics against numpy on all samples."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm.model.metrics import uav_metrics
from swarm.model.running import CompensatedSum, QuantileSketch, RunningUavMetrics

PCTS = (0, 1, 25, 50, 75, 90, 99, 99.9, 100)


def _check(sketch: QuantileSketch, x: np.ndarray) -> None:
    """The module's documented bound, against numpy's (linear) percentiles."""
    for p in PCTS:
        want = float(np.percentile(x, p))
        got = sketch.percentile(p)
        bound = sketch.rel_error * want + sketch.min_value
        assert abs(got - want) <= bound * (1 + 1e-9), (p, got, want, bound)


@pytest.mark.parametrize(
    "draw",
    [
        lambda r, n: r.lognormal(-9.0, 1.0, n),  # solve times [s]: ~0.1 ms, a long tail
        lambda r, n: r.exponential(3e-3, n),  # tick times [s]
        lambda r, n: r.uniform(0.0, 1.0, n),
        lambda r, n: r.pareto(1.5, n) * 1e3,  # heavy tail over many decades
        lambda r, n: np.concatenate([np.zeros(n // 3), r.uniform(1, 2, n - n // 3)]),
    ],
)
@pytest.mark.parametrize("n", [1, 2, 7, 1000, 50_000])
def test_percentiles_within_the_documented_error(draw, n):
    rng = np.random.default_rng(n)
    x = draw(rng, n)
    s = QuantileSketch(batch=257)  # several flushes, and a partial one
    s.extend(x.tolist())
    assert len(s) == n
    _check(s, x)


def test_integer_counts_below_the_bucket_width_are_exact():
    """Solver iterations: integers; below 1 / (2 rel_error) each bucket holds one integer."""
    x = np.random.default_rng(1).integers(0, 80, 10_001)
    s = QuantileSketch()
    s.extend(x.tolist())
    for p in PCTS:
        assert s.percentile(p) == pytest.approx(np.percentile(x, p), abs=1e-12)


@pytest.mark.parametrize("rel_error", [0.001, 0.01, 0.1])
def test_the_bound_scales_with_rel_error(rel_error):
    x = np.random.default_rng(2).lognormal(0.0, 2.0, 20_000)
    s = QuantileSketch(rel_error=rel_error)
    s.extend(x.tolist())
    _check(s, x)


def test_memory_does_not_grow_with_the_number_of_samples():
    rng = np.random.default_rng(3)
    s = QuantileSketch()
    s.extend(rng.lognormal(-9.0, 1.0, 10_000).tolist())
    after_10k = s.buckets
    s.extend(rng.lognormal(-9.0, 1.0, 200_000).tolist())
    # A few more buckets in the far tails at most; nowhere near one per sample.
    assert s.buckets <= after_10k + 200
    assert s.buckets <= s.max_buckets


def test_empty_and_bad_samples():
    s = QuantileSketch()
    assert math.isnan(s.percentile(50))
    for bad in (-1e-3, float("nan"), float("inf"), 1e16):
        with pytest.raises(ValueError, match="outside"):
            s.add(bad)
    with pytest.raises(ValueError, match="percentile"):
        s.percentile(101)
    with pytest.raises(ValueError, match="rel_error"):
        QuantileSketch(rel_error=0.5)


def test_compensated_sum_against_fsum():
    x = np.random.default_rng(4).normal(0.0, 1.0, 100_000) ** 2 * 1e-6
    c = CompensatedSum()
    for v in x.tolist():
        c.add(v)
    assert c.value == pytest.approx(math.fsum(x.tolist()), rel=1e-15)


def test_running_uav_metrics_equal_uav_metrics_on_all_ticks():
    """The plant's running summary against swarm.model.metrics.uav_metrics (the one it
    replaces), ticks fed out of order as late commands arrive."""
    rng = np.random.default_rng(5)
    k = 4000
    dt, duration = 0.05, 200.0
    ticks = np.arange(k)
    err = rng.normal(0.0, 0.1, (k, 2))
    u = rng.normal(0.0, 1.2, (k, 2))
    its = rng.integers(0, 300, k)
    solve = rng.lognormal(-9.0, 0.7, k)
    ran = rng.random(k) > 0.1
    u_min, u_max = np.array([-1.0, -1.5]), np.array([1.0, 1.5])
    want = uav_metrics(7, ticks * dt, err, u, u_min, u_max, its, solve, duration, ran)
    r = RunningUavMetrics(u_min, u_max, duration)
    order = rng.permutation(k)
    for i in order.tolist():
        r.add(ticks[i] * dt, tuple(err[i]), tuple(u[i]), int(its[i]), float(solve[i]),
              bool(ran[i]))  # fmt: skip
    got = r.metrics(7)
    assert got.id == 7
    assert got.rms_error_m == pytest.approx(want.rms_error_m, rel=1e-12)
    assert got.rms_error_second_half_m == pytest.approx(want.rms_error_second_half_m, rel=1e-12)
    assert got.final_error_m == pytest.approx(want.final_error_m, rel=1e-15)
    assert got.max_u_violation == want.max_u_violation
    assert got.solver_iterations_max == want.solver_iterations_max
    for name in ("solver_iterations_p50", "solver_iterations_p99", "solve_time_p50_s",
                 "solve_time_p99_s"):  # fmt: skip
        w = getattr(want, name)
        assert abs(getattr(got, name) - w) <= 0.005 * w + 1e-12, name


def test_running_uav_metrics_without_samples_are_nan_like_uav_metrics():
    r = RunningUavMetrics((-1, -1), (1, 1), 10.0)
    r.add(1.0, (0.3, 0.4), (0.0, 0.0), 0, 0.0, mpc_ran=False)  # only the approach law flew
    got = r.metrics(2)
    assert got.rms_error_m == pytest.approx(0.5)
    assert math.isnan(got.rms_error_second_half_m)  # t = 1 s < 5 s
    assert math.isnan(got.solver_iterations_p50) and got.solver_iterations_max == 0
    assert got.max_u_violation == 0.0
