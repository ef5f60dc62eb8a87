"""Closed-loop behaviour of the paper scenario (compare maths §9)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm import config, sim


@pytest.fixture(scope="module")
def runs():
    """Each closed loop once per module (they are reused by several tests)."""
    cache: dict = {}

    def get(name: str, solver: str = "dnn", *overrides: str):
        key = (name, solver, overrides)
        if key not in cache:
            cache[key] = sim.run(config.load(name, list(overrides)), solver)
        return cache[key]

    return get


def _second_half(res) -> list[float]:
    return [u.rms_error_second_half_m for u in res.metrics.uavs]


def test_paper_no_disturbance_converges_and_keeps_apart(runs):
    res = runs("paper")
    assert all(r < 0.01 for r in _second_half(res)), _second_half(res)
    assert res.metrics.min_separation_m > 15.0
    assert (res.status == 0).all()  # every QP certified SOLVED


def test_observer_reduces_sinusoid_error_threefold(runs):
    on = _second_half(runs("paper-disturbed"))
    off = _second_half(runs("paper-disturbed", "dnn", "observer.enabled=false"))
    for a, b in zip(on, off, strict=True):
        assert b >= 3.0 * a, (on, off)
    # maths §9 (independent implementation): off ~0.31/0.61/0.59 m, on ~0.06/0.10/0.11 m.
    assert off[0] == pytest.approx(0.31, rel=0.2) and on[0] == pytest.approx(0.06, rel=0.3)


def test_constant_disturbance_with_observer_is_removed(runs):
    assert all(r < 0.01 for r in _second_half(runs("paper-constant")))
    off = _second_half(runs("paper-constant", "dnn", "observer.enabled=false"))
    assert off[0] == pytest.approx(0.44, rel=0.1) and off[1] == pytest.approx(1.05, rel=0.1)


@pytest.mark.parametrize("solver", ["dnn", "pdnn"])
def test_network_closed_loop_matches_exact_solver(runs, solver):
    for name in ("paper", "paper-disturbed"):
        net, exact = runs(name, solver), runs(name, "exact")
        assert np.abs(net.pose[..., :2] - exact.pose[..., :2]).max() <= 1e-4


def test_collect_qps_returns_closed_loop_qps():
    qps = sim.collect_qps("paper")
    assert len(qps) == 400 * 3
    P, _, G, h, _, _ = qps[0]
    assert P.shape == (12, 12) and G.shape == (40, 12) and h.shape == (40,)


def test_trace_is_recorded(runs):
    res = runs("paper")
    assert res.trace is not None and res.trace.ndim == 2 and res.trace.shape[1] == 12 + 40
