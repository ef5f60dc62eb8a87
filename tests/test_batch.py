"""Batched runs (swarm.sim.batch.run_batch) against the serial path (swarm.api.dispatch): every
per-tick array of SimResult bit for bit, the summaries (wall times aside) and fault reports
equal; the batched bridging buffer against BridgingBuffer itself; the fallbacks."""

from __future__ import annotations

import numpy as np
import pytest

from swarm import config as cfg
from swarm.api import dispatch
from swarm.control import kernels as sk
from swarm.control.formation import BridgingBuffer
from swarm.faults.injector import parse_rules
from swarm.sim import batch

pytestmark = pytest.mark.batch

ARRAYS = ("pose", "ref", "err", "cmd", "applied", "d", "d_hat", "u", "u_c", "status",
          "iterations", "residual")  # fmt: skip


def _scenario(seed: int, *extra: str, ticks: int = 160) -> cfg.Scenario:
    # 80 s of the paper's disturbed circle: the start-up transient and a steady state.
    dur = ticks * 0.5
    return cfg.load("paper-disturbed", [f"scenario.seed={seed}", f"scenario.duration_s={dur}",
                                        *extra])  # fmt: skip


def _same_summary(a, b, path: str = "summary") -> None:
    """Equal summaries: wall-clock fields aside (a batched run reports its share of the
    batch's), everything else exactly: both bridges of a faulted run call the C library's
    trigonometry (docs/design.md#batched-runs)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), path
        for k in a:
            if "time" not in k:
                _same_summary(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), path
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _same_summary(x, y, f"{path}[{i}]")
    elif isinstance(a, float) and not isinstance(b, bool):
        assert a == b or (a != a and b != b), path  # NaN equals NaN
    else:
        assert a == b, path


def _assert_same(got, want) -> None:
    for name in ARRAYS:
        a, b = getattr(got, name), getattr(want, name)
        assert a.shape == b.shape, name
        np.testing.assert_array_equal(a, b, err_msg=name)
    assert got.solver == want.solver and got.uav_ids == want.uav_ids
    assert (got.trace is None) == (want.trace is None)
    if want.trace is not None:
        np.testing.assert_array_equal(got.trace, want.trace)
    _same_summary(got.summary(), want.summary())
    if want.faults is not None:
        assert got.faults.to_dict() == want.faults.to_dict()
    else:
        assert got.faults is None


def _check(jobs, solver=None) -> None:
    before = batch.STATS.batched
    got = batch.run_batch(jobs, solver)
    assert batch.STATS.batched - before == len(jobs)  # none fell back
    for res, (sc, rules) in zip(got, jobs, strict=True):
        _assert_same(res, dispatch(sc, solver, list(rules), progress=False))


@pytest.mark.parametrize(("solver", "seeds"), [("dnn", (0, 1, 2)), ("pdnn", (3,)), ("exact", (4,))])
def test_plain_runs_equal_serial(solver: str, seeds: tuple[int, ...]) -> None:
    # Mixed configurations in one batch: the observer off in one run, a far start (approach
    # law) in another.
    jobs = [(_scenario(s), []) for s in seeds]
    jobs.append((_scenario(seeds[0], "observer.enabled=false"), []))
    jobs.append((_scenario(seeds[0], "fleet.initial_poses=[[-15.0, -10.0, 0.15], "
                           "[-45.0, 10.0, -0.10], [-270.0, -215.0, 2.5]]"), []))  # fmt: skip
    _check(jobs, solver)


@pytest.mark.faults
@pytest.mark.parametrize(
    ("solver", "seeds"), [("dnn", (5, 6, 7, 8, 9, 10)), ("pdnn", (11, 12)), ("exact", (13, 14))]
)
def test_state_drops_equal_serial(solver: str, seeds: tuple[int, ...]) -> None:
    rules = parse_rules(["drop:state:p=0.2"])
    _check([(_scenario(s), rules) for s in seeds], solver)


@pytest.mark.faults
def test_heavy_drops_and_several_rules_equal_serial() -> None:
    # p = 0.7: silences over 3 s (safe mode), the tick-0 state lost (nothing heard yet);
    # two rules on one key: the second draws only for what the first let through.
    heavy = parse_rules(["drop:state:p=0.7"])
    two = parse_rules(["drop:uav/1/state:p=0.5", "drop:state:p=0.3,seed=7"])
    jobs = [(_scenario(s, ticks=120), heavy) for s in (15, 16, 17)]
    jobs += [(_scenario(s, ticks=120), two) for s in (18, 19)]
    want = [dispatch(sc, None, list(r), progress=False) for sc, r in jobs]
    # The cases this is meant to cover did occur: a follower in safe mode (its logged status
    # stays 0 with no iterations while its predecessor is silent), a state lost at tick 0.
    lost0 = [batch._drop_decisions(sc, r, sc.scenario.seed)[0][0].sum() < 3 for sc, r in jobs]
    assert any(lost0)
    assert any(((w.iterations[:, 1:] == 0) & (w.status[:, 1:] == 0)).any() for w in want)
    got = batch.run_batch(jobs)
    for g, w in zip(got, want, strict=True):
        _assert_same(g, w)


@pytest.mark.faults
def test_unsupported_rules_fall_back_to_the_serial_path() -> None:
    jobs = [
        (_scenario(0, ticks=40), parse_rules(["delay:state:ms=200"])),
        (_scenario(1, ticks=40), parse_rules(["drop:command:p=0.2"])),
        (_scenario(2, ticks=40), parse_rules(["drop:state:p=0.2,side=receive"])),
        (_scenario(3, ticks=40), []),
    ]
    s0, b0 = batch.STATS.serial, batch.STATS.batched
    got = batch.run_batch(jobs)
    assert batch.STATS.serial - s0 == 3 and batch.STATS.batched - b0 == 1
    for g, (sc, r) in zip(got, jobs, strict=True):
        _assert_same(g, dispatch(sc, None, list(r), progress=False))


def test_osqp_falls_back() -> None:
    sc = _scenario(0, ticks=20)
    s0 = batch.STATS.serial
    (got,) = batch.run_batch([(sc, [])], "osqp")
    assert batch.STATS.serial - s0 == 1
    _assert_same(got, dispatch(sc, "osqp", [], progress=False))


def test_vector_draws_are_the_streams_calls() -> None:
    # The precomputed drop decisions rely on it: random(n) is n calls of random().
    a = np.random.default_rng([3, 0, 7, 2]).random(1000)
    g = np.random.default_rng([3, 0, 7, 2])
    b = np.array([g.random() for _ in range(1000)])
    assert np.array_equal(a, b)


def test_bridge_kernel_matches_bridging_buffer() -> None:
    # Random loss patterns and long silences: the array form's reference and upcoming rows
    # against BridgingBuffer on the same received states.
    rng = np.random.default_rng(5)
    gap, n_up, dt, k_total = 3, 4, 0.5, 80
    for trial in range(40):
        p = (0.2, 0.5, 0.9)[trial % 3]
        states = np.column_stack([
            np.cumsum(rng.uniform(5, 9, k_total)), np.cumsum(rng.normal(0, 2, k_total)),
            rng.uniform(-3, 3, k_total), rng.uniform(10, 20, k_total),
            rng.normal(0, 0.1, k_total),
        ])  # fmt: skip
        got = rng.random(k_total) >= p
        rec = np.zeros((1, k_total), dtype=np.uint8)
        st = np.zeros((1, k_total, 5))
        latest = np.full(1, -1, dtype=np.int64)
        buf = BridgingBuffer(gap, dt)
        ref, has, stale = np.zeros((1, 5)), np.zeros(1, np.int64), np.zeros(1, np.int64)
        ahead, nahead = np.zeros((1, n_up, 5)), np.zeros(1, np.int64)
        rows = np.zeros(1, dtype=np.int64)
        for k in range(k_total):
            if got[k]:
                buf.push(k, states[k])
                rec[0, k], st[0, k], latest[0] = 1, states[k], k
            if k < gap:
                continue
            sk.batch_bridge_nb(rows, k, gap, n_up, dt, rec, st, np.zeros_like(rec),
                               np.zeros((1, k_total, 2)), latest, ref, has, stale, ahead,
                               nahead)  # fmt: skip
            br = buf.reference(k)
            assert bool(has[0]) == (br is not None)
            if br is not None:
                np.testing.assert_array_equal(ref[0], br.ref)
                assert stale[0] == br.predicted_ticks
            up = buf.upcoming(k, n_up)
            assert nahead[0] == len(up)
            if up:
                np.testing.assert_array_equal(ahead[0, : len(up)], np.array(up))


def test_a_large_plain_fleet_is_simulated_batched_and_equals_the_serial_loop() -> None:
    # swarm.simulate (api.dispatch) steps a plain fleet of BATCHED_FLEET UAVs or more in the
    # batched engine; the serial loop of swarm.sim.inprocess is the reference, bit for bit.
    from swarm.api import BATCHED_FLEET
    from swarm.sim import inprocess

    sc = cfg.load("line-gust", [f"fleet.count={BATCHED_FLEET}", "scenario.duration_s=10"])
    before = batch.STATS.batched
    got = dispatch(sc, None, [], progress=False)
    assert batch.STATS.batched - before == 1
    want = inprocess.run(sc)
    for name in ARRAYS:
        np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=name)
    _same_summary(got.summary(), want.summary())
    small = cfg.load("line-gust", [f"fleet.count={BATCHED_FLEET - 1}", "scenario.duration_s=2"])
    before = batch.STATS.batched
    dispatch(small, None, [], progress=False)
    assert batch.STATS.batched == before  # below the threshold: the serial loop


@pytest.mark.faults
def test_without_traces_only_the_trace_is_missing() -> None:
    # A sweep keeps summaries only: run_batch(traces=False) skips the leader's network trace
    # and changes nothing else.
    jobs = [(_scenario(s, ticks=40), parse_rules(["drop:state:p=0.2"])) for s in (20, 21)]
    jobs += [(_scenario(22, ticks=40), [])]
    full = batch.run_batch(jobs)
    bare = batch.run_batch(jobs, traces=False)
    for f, b in zip(full, bare, strict=True):
        assert f.trace is not None and b.trace is None
        for name in ARRAYS:
            np.testing.assert_array_equal(getattr(b, name), getattr(f, name), err_msg=name)
        _same_summary(b.summary(), f.summary())
