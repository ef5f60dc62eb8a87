"""Fault injection: grammar, injector statistics, and closed-loop bounds under loss."""

from __future__ import annotations

import itertools
import threading
import time

import numpy as np
import pytest

from swarm import faults
from swarm.config.scenario import ConfigError
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.examples import example

pytestmark = pytest.mark.faults

RUN = "ft"


def _state(tick: int, uav: int = 2) -> tuple[str, bytes]:
    m = msg.new(msg.AgentState, RUN, tick, tick * 500_000_000, uav, x_m=1.0, v_mps=2.0)
    return keys.state_key(RUN, uav), msg.encode(m)


class Sink:
    """Collects what the injector lets through (the `send`/`deliver` callback)."""

    def __init__(self) -> None:
        self.got: list[tuple[float, str, bytes]] = []
        self.lock = threading.Lock()

    def __call__(self, key: str, payload: bytes) -> None:
        with self.lock:
            self.got.append((time.monotonic(), key, payload))

    def on(self, key: str) -> list[bytes]:
        return [p for _, k, p in self.got if k == key]


def _inj(*rules: str, **kw) -> faults.FaultInjector:
    kw.setdefault("dt_s", 0.5)
    return faults.FaultInjector(faults.parse_rules(list(rules)), run_id=RUN, seed=7, **kw)


# ---------------------------------------------------------------------------------- grammar


@pytest.mark.parametrize(
    "text,kind,target",
    [
        ("drop:state:p=0.3", "drop", ("uav", "*", "state")),
        ("burst:command:p_bad=0.05,p_good=0.3", "burst", ("uav", "*", "command")),
        ("delay:state:ms=200,jitter_ms=50", "delay", ("uav", "*", "state")),
        ("dup:command:p=0.1", "dup", ("uav", "*", "command")),
        ("reorder:state:p=0.1", "reorder", ("uav", "*", "state")),
        ("corrupt:measurement:p=0.05", "corrupt", ("uav", "*", "measurement")),
        ("partition:uav=2:from_s=60,to_s=70", "partition", ("uav", "2", "*")),
        ("drop:uav/2/state:p=1,side=receive,seed=3", "drop", ("uav", "2", "state")),
        ("drop:plant/state:p=0.5", "drop", ("plant", "state")),
        ("partition:*:from_s=1,to_s=2,clock=wall", "partition", ("*",)),
    ],
)
def test_every_rule_kind_parses(text, kind, target):
    (r,) = faults.parse_rules([text])
    assert (r.kind, r.target) == (kind, target)
    assert r.text == text


@pytest.mark.parametrize(
    "text,needle",
    [
        ("smash:state:p=1", "unknown kind 'smash'"),
        ("drop:state", "missing parameter 'p'"),
        ("drop:state:p=1.5", "p='1.5'"),
        ("drop:state:p=abc", "p='abc'"),
        ("drop:state:q=0.1", "unknown parameter 'q'"),
        ("drop:state:p", "not NAME=VALUE"),
        ("drop:nowhere:p=0.1", "unknown target 'nowhere'"),
        ("drop:uav=x:p=0.1", "bad UAV id"),
        ("drop::p=0.1", "expected drop:TARGET:PARAMS"),
        ("partition:uav=2:from_s=70,to_s=60", "to_s must be greater"),
        ("drop:state:p=0.1,side=both", "side='both'"),
        ("drop:state:p=0.1,p=0.2", "given twice"),
        ("delay:state:ms=-5", "ms='-5'"),
    ],
)
def test_bad_rules_give_one_line_config_error_naming_the_rule(text, needle):
    with pytest.raises(ConfigError) as ei:
        faults.parse_rules(["drop:state:p=0.1", text])
    text_of = str(ei.value)
    assert "\n" not in text_of
    assert repr(text) in text_of and needle in text_of, text_of


def test_scenario_faults_table():
    from swarm import config

    sc = config.load("paper", ["faults.rules=['drop:state:p=0.2']", "faults.seed=4"])
    rules, seed = faults.rules_of_scenario(sc)
    assert [r.text for r in rules] == ["drop:state:p=0.2"] and seed == 4


# ---------------------------------------------------------------------------------- statistics


def _pump(inj, n: int, side: str = "publish", uav: int = 2) -> Sink:
    sink = Sink()
    hook = inj.on_publish if side == "publish" else inj.on_receive
    for k in range(n):
        hook(*_state(k, uav), sink)
    return sink


def test_drop_rate_matches_probability():
    n = 20_000
    inj = _inj("drop:state:p=0.3")
    sink = _pump(inj, n)
    lost = n - len(sink.on(keys.state_key(RUN, 2)))
    assert lost == inj.counters[0]["dropped"]
    assert abs(lost / n - 0.3) < 4 * np.sqrt(0.3 * 0.7 / n)
    # other keys untouched
    sink2 = Sink()
    inj.on_publish(keys.command_key(RUN, 2), b"x", sink2)
    assert sink2.got and sink2.got[0][2] == b"x"


def test_side_receive_only_applies_on_receive():
    inj = _inj("drop:state:p=1,side=receive")
    assert len(_pump(inj, 50, "publish").on(keys.state_key(RUN, 2))) == 50
    assert _pump(inj, 50, "receive").got == []
    assert inj.counters[0]["dropped"] == 50


def test_burst_loss_has_the_gilbert_elliott_rate_and_bursts():
    n = 40_000
    inj = _inj("burst:state:p_bad=0.05,p_good=0.3")
    sink = _pump(inj, n)
    ticks = {msg.peek_header(p).tick for p in sink.on(keys.state_key(RUN, 2))}
    lost = np.array([k not in ticks for k in range(n)])
    expect = 0.05 / (0.05 + 0.3)
    assert abs(lost.mean() - expect) < 0.02
    assert lost.sum() == inj.counters[0]["dropped"]
    # Bursts: mean run length of losses is 1 / p_good (vs ~1 for independent loss).
    runs = np.diff(np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0])))[::2]
    assert abs(runs.mean() - 1 / 0.3) < 0.4


def test_duplication_duplicates():
    n = 5000
    inj = _inj("dup:state:p=0.1,copies=2")
    sink = _pump(inj, n)
    got = sink.on(keys.state_key(RUN, 2))
    extra = len(got) - n
    assert extra == inj.counters[0]["duplicated"]
    assert abs(extra / (2 * n) - 0.1) < 0.02
    assert len(set(got)) == n  # copies are byte-identical


def test_corruption_changes_bytes():
    n = 4000
    inj = _inj("corrupt:state:p=0.05,bytes=2")
    sink = _pump(inj, n)
    got = sink.on(keys.state_key(RUN, 2))
    changed = sum(p != _state(k)[1] for k, p in enumerate(got))
    assert len(got) == n
    assert changed == inj.counters[0]["corrupted"]
    assert abs(changed / n - 0.05) < 0.015
    for k, p in enumerate(got):
        orig = _state(k)[1]
        assert len(p) == len(orig)
        assert sum(a != b for a, b in zip(p, orig, strict=True)) in (0, 2)


def test_delay_delays():
    inj = _inj("delay:state:ms=150,jitter_ms=50")
    sink = Sink()
    t0 = time.monotonic()
    for k in range(20):
        inj.on_publish(*_state(k), sink)
    assert sink.on(keys.state_key(RUN, 2)) == []
    time.sleep(0.4)
    times = [t for t, k, _ in sink.got if k == keys.state_key(RUN, 2)]
    assert len(times) == 20
    assert all(0.15 <= t - t0 <= 0.35 for t in times)
    assert inj.counters[0]["delayed"] == 20
    inj.close()


def test_reorder_swaps_with_the_next_message():
    inj = _inj("reorder:state:p=0.2,hold_ms=10000")
    sink = _pump(inj, 2000)
    inj.close()  # releases a message still held at the end
    ticks = [msg.peek_header(p).tick for p in sink.on(keys.state_key(RUN, 2))]
    assert sorted(ticks) == list(range(2000))
    inversions = sum(a > b for a, b in itertools.pairwise(ticks))
    assert inversions == inj.counters[0]["reordered"]
    assert abs(inversions / 2000 - 0.2 * 0.8) < 0.04  # held only when nothing is held


def test_reorder_releases_a_held_message_after_hold_ms():
    inj = _inj("reorder:state:p=1,hold_ms=50")
    sink = Sink()
    inj.on_publish(*_state(0), sink)
    assert sink.got == []
    time.sleep(0.2)
    assert len(sink.on(keys.state_key(RUN, 2))) == 1
    inj.close()


def test_partition_cuts_exactly_its_window():
    inj = _inj("partition:uav=2:from_s=60,to_s=70")  # dt 0.5: ticks 120..139
    sink = _pump(inj, 400)
    ticks = [msg.peek_header(p).tick for p in sink.on(keys.state_key(RUN, 2))]
    assert ticks == [k for k in range(400) if not 120 <= k < 140]
    assert inj.counters[0]["partitioned"] == 20
    other = _pump(inj, 400, uav=3)  # UAV 3 is not cut off
    assert len(other.on(keys.state_key(RUN, 3))) == 400


def test_partition_by_wall_clock():
    now = [0.0]
    inj = _inj("partition:uav/2/state:from_s=1,to_s=2,clock=wall", clock=lambda: now[0])
    sink = Sink()
    passed = []
    for t in (0.5, 0.99, 1.0, 1.5, 1.99, 2.0, 3.0):
        now[0] = t
        before = len(sink.on(keys.state_key(RUN, 2)))
        inj.on_publish(*_state(0), sink)
        passed.append(len(sink.on(keys.state_key(RUN, 2))) > before)
    assert passed == [True, True, False, False, False, True, True]


def test_seeded_and_independent_per_uav():
    a = _pump(_inj("drop:state:p=0.5"), 500).got
    b = _pump(_inj("drop:state:p=0.5"), 500).got
    assert [p for *_, p in a] == [p for *_, p in b]
    inj = _inj("drop:state:p=0.5")
    inj.bind(uav_id=3)
    c = _pump(inj, 500).got
    assert [p for *_, p in a] != [p for *_, p in c]


def test_published_counters_equal_the_injectors_own():
    inj = _inj("drop:state:p=0.3", "dup:command:p=0.5", publish_period_s=0.0)
    sink = Sink()
    for k in range(300):
        inj.on_publish(*_state(k), sink)
        inj.on_publish(keys.command_key(RUN, 2), msg.encode(example(msg.Command)), sink)
    inj.close()
    published = sink.on(keys.faults_key(RUN))
    assert len(published) > 1  # periodically and at close
    last = msg.decode(msg.FaultCounters, published[-1], run_id=RUN)
    own = inj.counters
    assert [r.rule for r in last.rules] == ["drop:state:p=0.3", "dup:command:p=0.5"]
    assert last.rules[0].key_expr == f"swarm/{RUN}/uav/*/state"
    for r, c in zip(last.rules, own, strict=True):
        assert {k: getattr(r, k) for k in faults.COUNTERS} == c
    assert own[0]["dropped"] > 50 and own[1]["duplicated"] > 100
    # the counters themselves are never faulted
    drop_all = _inj("drop:*:p=1", publish_period_s=0.0)
    s2 = Sink()
    drop_all.on_publish(*_state(1), s2)
    drop_all.close()
    assert s2.on(keys.faults_key(RUN)) and not s2.on(keys.state_key(RUN, 2))


def test_injector_from_args():
    import argparse

    assert faults.injector_from_args(argparse.Namespace(faults=[]), None, "agent") is None
    ns = argparse.Namespace(faults=["drop:state:p=0.3"], run_id="r1")
    inj = faults.injector_from_args(ns, None, "agent")
    assert inj is not None and inj.run_id == "r1" and inj.dt_s is None
    with pytest.raises(ConfigError):
        faults.injector_from_args(argparse.Namespace(faults=["nope"]), None, "plant")


# ---------------------------------------------------------------------------------- closed loop
# Distributed path: router + plant + 3 agents as loopback subprocesses (lockstep). The agents use
# the exact solver (deterministic, fast); lockstep reproduces `swarm sim` to 1e-9, so the
# fault-free reference figures come from the in-process run of the same scenario and solver.


@pytest.fixture(scope="module")
def fault_free():
    from swarm import config, sim

    sc = config.load("paper-disturbed", ["solver.trace_tick=100000"])
    res = sim.run(sc, "exact")
    return {u.id: u.rms_error_second_half_m for u in res.metrics.uavs}


def _fly(endpoint: str, run_id: str, plant_args, agent_args, watch_key: str, on_sample):
    """paper-disturbed: the plant and 3 agents (exact solver) on ``endpoint``, ``on_sample``
    called for every sample on ``watch_key`` meanwhile. Returns the plant's (stdout, stderr)
    and each agent's (stdout, stderr); asserts that every process exited 0."""
    from conftest import start, stop

    from swarm.wire.transport import Bus

    with Bus(connect=[endpoint]) as bus:
        bus.subscribe(watch_key, on_sample)
        plant = start(
            "plant", "paper-disturbed", "--connect", endpoint, "--run-id", run_id, *plant_args
        )
        common = ("--connect", endpoint, "--run-id", run_id, "--solver", "exact", *agent_args)
        agents = [start("agent", "--role", r, *common) for r in ("leader", "follower", "follower")]
        try:
            out, err = plant.communicate(timeout=180)
            assert plant.returncode == 0, err[-3000:]
            outs = [a.communicate(timeout=30) for a in agents]
        finally:
            for p in (plant, *agents):
                stop(p)
        time.sleep(0.3)  # the agents' final counters
    assert [a.returncode for a in agents] == [0, 0, 0], [e[-2000:] for _, e in outs]
    return out, err, outs


def _faulty_run(endpoint: str, run_id: str, rules: list[str]):
    import json

    fa = [x for r in rules for x in ("--fault", r)]
    published: dict[int, bytes] = {}

    def on_faults(k, p):
        published[msg.peek_header(p).uav_id] = p

    out, err, outs = _fly(
        endpoint, run_id, ["--deadline-ms", "200", *fa], fa, keys.faults_key(run_id), on_faults
    )
    line = next(ln for ln in out.splitlines() if ln.startswith("SUMMARY "))
    summary = json.loads(line[len("SUMMARY ") :])
    own = {}
    for e in (err, *(e for _, e in outs)):
        for ln in e.splitlines():
            if "FAULTS " in ln:
                d = json.loads(ln.split("FAULTS ", 1)[1])
                own[d["uav_id"]] = d["rules"]
    return summary, published, own


def _check_counts(published, own, n_rules: int) -> int:
    """Published FaultCounters (the last of each agent) equal the agents' own; total dropped."""
    assert set(published) == set(own) == {0, 1, 2, 3}  # the plant's (0) and each agent's
    dropped = 0
    for uid, payload in published.items():
        m = msg.decode(msg.FaultCounters, payload)
        assert len(m.rules) == n_rules
        got = [{k: getattr(r, k) for k in faults.COUNTERS} for r in m.rules]
        assert got == own[uid]
        dropped += sum(r.dropped for r in m.rules)
    return dropped


@pytest.mark.zenoh
def test_30pc_state_drop_keeps_second_half_rms_within_2x(router, fault_free):
    summary, published, own = _faulty_run(router, "drop30", ["drop:state:p=0.3"])
    dropped = _check_counts(published, own, 1)
    assert 300 < dropped < 420  # of the 3 x 400 broadcasts
    rms = {u["id"]: u["rms_error_second_half_m"] for u in summary["uavs"]}
    print("fault-free", fault_free, "30% state drop", rms, "dropped", dropped)
    for uid in (2, 3):
        assert rms[uid] <= 2.0 * fault_free[uid], (uid, rms[uid], fault_free[uid])
    assert summary["min_separation_m"] > 10.0


@pytest.mark.zenoh
def test_partition_of_the_leaders_state_enters_and_leaves_safe_mode(router):
    """UAV 1's broadcasts cut from t = 60 s to 70 s: UAV 2 dead-reckons, enters safe mode after
    safe_after_s = 2 s, leaves it by itself when they return; the run completes, UAVs apart."""
    import json

    run_id = "part"
    rule = ["--fault", "partition:uav/1/state:from_s=60,to_s=70"]
    modes: dict[int, int] = {}

    def on_state(k, p):
        modes[msg.peek_header(p).tick] = msg.decode(msg.AgentState, p).mode

    out, _, _ = _fly(
        router, run_id, ["--set", "faults.safe_after_s=2", *rule], rule,
        keys.state_key(run_id, 2), on_state,
    )  # fmt: skip
    summary = json.loads(next(ln for ln in out.splitlines() if ln.startswith("SUMMARY "))[8:])
    # dt 0.5 s, D = 3: UAV 2 wants tick k - 3; states of ticks 120..139 are lost.
    safe = sorted(k for k, m in modes.items() if m == msg.Mode.Value("MODE_SAFE"))
    dead = sorted(k for k, m in modes.items() if m == msg.Mode.Value("MODE_DEAD_RECKONING"))
    assert safe and dead
    assert 120 + 3 < safe[0] <= 120 + 3 + 5 and safe[-1] < 140 + 3 + 2, safe
    # Recovered: back from ~50 m off, by the approach law (swarm.control.approach) then the MPC.
    back = {msg.Mode.Value("MODE_NORMAL"), msg.Mode.Value("MODE_APPROACH")}
    assert all(modes[k] in back for k in range(150, 400)), "recovered"
    assert all(modes[k] == msg.Mode.Value("MODE_NORMAL") for k in range(200, 400)), "tracking"
    assert summary["min_separation_m"] > 10.0
    print("safe ticks", safe[0], safe[-1], "min separation", summary["min_separation_m"])


@pytest.mark.zenoh
def test_20pc_command_drop_keeps_second_half_rms_bounded(router, fault_free):
    """20 % of the commands to the plant lost: the plant flies the UAV's policy (sent with each
    command: its controller's affine law around the plan, evaluated on the true pose), tells the
    agent what it applied (Measurement.command_held) so that its observer and u(k-1) use it; a
    follower's plan and policy use the references it already holds. With a plain zero-order
    hold this run diverges (errors of 30 to 600 m, measured); with the plan alone it was 2.0 to
    3.1x fault-free. Every UAV within the issue's 2x (measured 1.04 / 1.07 / 1.16x)."""
    summary, published, own = _faulty_run(router, "cmd20", ["drop:command:p=0.2"])
    dropped = _check_counts(published, own, 1)
    assert 180 < dropped < 300  # of the 3 x 400 commands
    assert summary["command_misses"] >= dropped  # the dropped ones, and any late on a busy machine
    rms = {u["id"]: u["rms_error_second_half_m"] for u in summary["uavs"]}
    print("fault-free", fault_free, "20% command drop", rms, "dropped", dropped)
    # A loaded machine adds late commands to the dropped ones; the policy covers those too.
    for uid in (1, 2, 3):
        assert rms[uid] <= 2.0 * fault_free[uid], (uid, rms[uid], fault_free[uid])
    assert summary["planned_commands"] > 0.8 * dropped  # the plan, not a hold, filled the gaps
    assert summary["policy_commands"] > 0.8 * dropped  # and its policy, on the true pose
    assert summary["min_separation_m"] > 10.0
