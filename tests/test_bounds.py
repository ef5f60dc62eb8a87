"""Size and memory bounds of the bus (swarm.wire.transport): the message size limit of every
process, the per-class payload limit checked before a sample is copied out of Zenoh, bounded
queues, and the plant's and recorder's memory under a flood of 100 MB payloads."""

from __future__ import annotations

import json
import os
import signal
import threading
import time

import pytest
from conftest import free_port, proc_status_kib, start, stop

from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.examples import example
from swarm.wire.transport import (
    _ITEM_BYTES,
    DEFAULT_MAX_MESSAGE_BYTES,
    MAX_MESSAGE_KEY,
    Bus,
    TransportError,
    bound,
    drain,
    held_bytes,
    make_config,
    offer,
)

pytestmark = pytest.mark.security

MB = 1 << 20


def _limit(conf) -> int:
    return int(json.loads(conf.get_json(MAX_MESSAGE_KEY)))


# --- configuration -------------------------------------------------------------------------------


def test_every_config_gets_the_limit_well_under_zenohs_1_gib(monkeypatch):
    monkeypatch.delenv("SWARM_MAX_MESSAGE_BYTES", raising=False)
    for mode in ("peer", "client", "router"):
        assert _limit(make_config(mode)) == 8 * MB
    assert DEFAULT_MAX_MESSAGE_BYTES < (1 << 30) // 32


def test_the_environment_overrides_the_default(monkeypatch):
    monkeypatch.setenv("SWARM_MAX_MESSAGE_BYTES", str(4 * MB))
    assert _limit(make_config("peer")) == 4 * MB
    assert Bus(mode="peer").max_message_bytes == 4 * MB


@pytest.mark.parametrize("value", ["lots", "0", "100", str((1 << 30) + 1), "1e6"])
def test_a_bad_environment_value_is_one_clear_error(monkeypatch, value):
    monkeypatch.setenv("SWARM_MAX_MESSAGE_BYTES", value)
    with pytest.raises(TransportError) as err:
        make_config("peer")
    text = str(err.value)
    assert "SWARM_MAX_MESSAGE_BYTES" in text and "[65536, 1073741824]" in text
    assert "\n" not in text


def test_a_config_files_own_limit_wins(tmp_path, monkeypatch):
    monkeypatch.setenv("SWARM_MAX_MESSAGE_BYTES", str(4 * MB))
    own = tmp_path / "own.json5"
    own.write_text("{ transport: { link: { rx: { max_message_size: 2097152 } } } }")
    assert _limit(make_config("peer", config_file=own)) == 2 * MB
    silent = tmp_path / "silent.json5"  # says nothing about it: ours applies
    silent.write_text("{ transport: { link: { tx: { lease: 5000 } } } }")
    assert _limit(make_config("peer", config_file=silent)) == 4 * MB


def test_a_swarm_command_with_a_bad_limit_exits_2_with_one_line(tmp_path):
    env = dict(os.environ, SWARM_MAX_MESSAGE_BYTES="huge")
    proc = start("record", "--run-id", "x", "--out", str(tmp_path), env=env)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "SWARM_MAX_MESSAGE_BYTES" in lines[0], err
    assert list(tmp_path.iterdir()) == []


# --- per-class payload limit ---------------------------------------------------------------------


def test_decode_refuses_an_oversized_command_before_parsing():
    c = example(msg.Command)
    # A valid command, its plan 5000 ticks long: 80 KB, above the 64 KiB of any real one
    # (horizon 100: 15 KB).
    c.plan_v_mps.extend([1.0] * 5000)
    c.plan_omega_radps.extend([0.0] * 5000)
    payload = msg.encode(c)
    assert len(payload) > 64 * 1024
    with pytest.raises(msg.DecodeError) as err:
        msg.decode(msg.Command, payload)
    assert err.value.kind == "too_large"
    drops = msg.DropCounter()
    assert msg.try_decode(msg.Command, payload, drops) is None and drops.count("Command") == 1


def test_the_largest_real_messages_fit_their_limits():
    """A Command at the largest horizon (100 ticks of plan and policy, with telemetry) and a
    PlantState of 1000 UAVs are accepted (the limits were sized from these)."""
    c = example(msg.Command)
    per_tick = {"plan_v_mps": 1, "plan_omega_radps": 1, "policy_ref": 5, "policy_e_pred": 3,
                "policy_u_c": 2, "policy_gain": 6}  # fmt: skip
    for name, n in per_tick.items():
        field = getattr(c, name)
        del field[:]
        field.extend([0.123456789e3] * (n * 100))
    assert msg.decode(msg.Command, msg.encode(c)) == c
    s = msg.new(msg.PlantState, "r", 1, 1, sim_time_s=1.0)
    for u in range(1, 1001):
        s.uavs.add(uav_id=u, x_m=1.5e3, y_m=-2.5e3, theta_rad=0.3, v_applied_mps=12.0)
    payload = msg.encode(s)
    assert len(payload) < DEFAULT_MAX_MESSAGE_BYTES
    assert len(msg.decode(msg.PlantState, payload).uavs) == 1000


# --- bounded queues ------------------------------------------------------------------------------


def test_a_bounded_queue_holds_its_bytes_and_frees_them_on_drain():
    import queue

    q: queue.SimpleQueue = queue.SimpleQueue()
    item = ("tag", "k", b"x" * 800)
    bound(q, 3 * (800 + _ITEM_BYTES))  # room for exactly three
    assert [offer(q, item) for _ in range(5)] == [True, True, True, False, False]
    assert held_bytes(q) == 3 * 1000
    assert len(drain(q, 0.0)) == 3 and held_bytes(q) == 0
    assert offer(q, item)


@pytest.mark.zenoh
def test_an_inbox_nobody_drains_drops_and_counts_the_rest():
    import queue

    ep = f"tcp/127.0.0.1:{free_port()}"
    with Bus(mode="peer", listen=[ep]) as a, Bus(mode="peer", connect=[ep]) as b:
        q: queue.SimpleQueue = queue.SimpleQueue()
        payload = b"p" * 1000
        b.subscribe_queue("t/cmd", q, "command", max_bytes=10 * (1000 + _ITEM_BYTES))
        a.declare("t/cmd")
        time.sleep(0.5)
        for _ in range(25):
            a.put("t/cmd", payload)
        t_end = time.monotonic() + 10
        while b.drops.count("inbox_full.command") < 15 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert b.drops.as_dict() == {"inbox_full.command": 15}
        assert [p for _, _, p in drain(q, 0.0)] == [payload] * 10


@pytest.mark.zenoh
def test_a_slow_callback_subscriber_is_bounded_too():
    """Bus.subscribe's callback thread: what waits for it is bounded; the rest is counted."""
    ep = f"tcp/127.0.0.1:{free_port()}"
    release, busy = threading.Event(), threading.Event()
    got: list[bytes] = []

    def slow(key: str, payload: bytes) -> None:
        busy.set()
        release.wait(10)
        got.append(payload)

    with Bus(mode="peer", listen=[ep]) as a, Bus(mode="peer", connect=[ep]) as b:
        b.subscribe("t/m", slow, max_bytes=5 * (1000 + _ITEM_BYTES))
        a.declare("t/m")
        time.sleep(0.5)
        a.put("t/m", bytes([0]) * 1000)
        assert busy.wait(10)  # the first sample is in the callback
        for i in range(1, 20):
            a.put("t/m", bytes([i]) * 1000)
        t_end = time.monotonic() + 10
        # One sample is in the callback, five wait: fourteen dropped.
        while b.drops.count("backlog.t/m") < 14 and time.monotonic() < t_end:
            time.sleep(0.05)
        release.set()
        t_end = time.monotonic() + 10
        while len(got) < 6 and time.monotonic() < t_end:
            time.sleep(0.05)
        assert b.drops.as_dict() == {"backlog.t/m": 14}
        assert got == [bytes([i]) * 1000 for i in range(6)]


@pytest.mark.zenoh
def test_oversized_samples_are_dropped_before_the_copy_and_not_sent_above_the_limit():
    ep = f"tcp/127.0.0.1:{free_port()}"
    with (
        Bus(mode="peer", listen=[ep], max_message=1 << 30) as a,
        Bus(mode="peer", connect=[ep], max_message=4 * MB) as b,
    ):
        key = keys.command_key("r", 1)
        got: list[bytes] = []
        b.subscribe(key, lambda k, p: got.append(p))
        a.declare(key)
        time.sleep(0.5)
        ok = msg.encode(example(msg.Command, run_id="r", uav_id=1))
        a.put(key, b"c" * (100 * 1024))  # above Command's 64 KiB: dropped by b's transport
        # Far above b's 4 MiB: dropped by Zenoh as it reassembles it at b's link (which
        # enforces its limit loosely: up to twice the limit passed, measured; the transport's
        # own check above is exact)
        a.put(key, b"c" * (100 * MB))
        a.put(key, ok)
        t_end = time.monotonic() + 10
        while not got and time.monotonic() < t_end:
            time.sleep(0.05)
        time.sleep(0.3)
        assert got == [ok]  # the link stayed up: the valid command after both arrived
        assert b.drops.as_dict() == {"Command.too_large": 1}
        b.put(key, b"x" * (5 * MB))  # b's own limit: never sent
        assert b.drops.count("too_large_to_send") == 1


# --- the plant and the recorder under a flood ----------------------------------------------------


def _rss_mb(pid: int) -> float:
    return proc_status_kib(pid) / 1024


class _Peak:
    """The largest VmRSS of some processes, sampled every 20 ms on a thread."""

    def __init__(self, pids: dict[str, int]) -> None:
        self.pids, self.peak = pids, {n: _rss_mb(p) for n, p in pids.items()}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.02):
            for name, pid in self.pids.items():
                self.peak[name] = max(self.peak[name], _rss_mb(pid))

    def stop(self) -> dict[str, float]:
        self._stop.set()
        self._thread.join(5)
        return self.peak


def _line(proc, prefix: str, timeout_s: float) -> str:
    """The first stdout line of ``proc`` starting with ``prefix`` (reads on a thread)."""
    found: list[str] = []

    def read() -> None:
        for line in proc.stdout:
            if line.startswith(prefix):
                found.append(line)
                return

    t = threading.Thread(target=read, daemon=True)
    t.start()
    t.join(timeout_s)
    assert found, f"no {prefix!r} line within {timeout_s} s"
    return found[0]


@pytest.mark.zenoh
def test_plant_and_recorder_memory_stays_bounded_under_100_mb_payloads(tmp_path):
    """3 x 100 MB on a UAV's command key (which the recorder records too) and 20 x 100 KB
    (above a Command's limit, below the link's), from a session of its own through a router
    that forwards messages up to 1 GiB (zenohd's default, as in compose): the plant and the
    recorder stay within +50 MB of VmRSS at the peak, the run completes, the 100 KB ones are
    counted (the 100 MB ones Zenoh drops at each process's link, unseen by the process; a
    flood of 1 MB ones costs +20 to +40 MB of allocator arenas, measured, not part of this)."""
    run = "bounds"
    ep = f"tcp/127.0.0.1:{free_port()}"
    wide = dict(os.environ, SWARM_MAX_MESSAGE_BYTES=str(1 << 30))  # the router forwards them
    router = start("router", "--listen", ep, env=wide)
    procs = [router]
    try:
        time.sleep(0.5)
        rec = start("record", "--connect", ep, "--run-id", run, "--out", str(tmp_path))
        procs.append(rec)
        _line(rec, "swarm record: run", 60)
        plant = start(
            "plant", "paper", "--connect", ep, "--run-id", run, "--min-agents", "1",
            "--set", "fleet.count=1", "--set", "scenario.duration_s=10", "--deadline-ms", "30000",
        )  # fmt: skip
        procs.append(plant)
        _line(plant, "swarm plant: run", 60)
        time.sleep(3.0)  # the plant loads its integrator's code before it waits for agents
        pids = {"plant": plant.pid, "recorder": rec.pid}
        before = {n: _rss_mb(p) for n, p in pids.items()}
        peak = _Peak(pids)
        key = keys.command_key(run, 1)
        # linger: what is still queued for the router reaches it before the session closes
        with Bus(connect=[ep], max_message=1 << 30, linger_s=3.0) as attacker:
            attacker.declare(key)
            time.sleep(0.5)
            for _ in range(3):
                attacker.put(key, b"\x00" * (100 * MB))
            for _ in range(20):
                attacker.put(key, b"\x01" * (100 << 10))
        time.sleep(1.0)
        peaks = peak.stop()
        after = {n: _rss_mb(p) for n, p in pids.items()}
        print(f"VmRSS MB before {before} peak {peaks} after {after}")
        for name in pids:
            assert peaks[name] - before[name] < 50, (name, before[name], peaks[name])
        assert plant.poll() is None and rec.poll() is None  # both alive
        agent = start("agent", "--role", "leader", "--connect", ep, "--run-id", run)
        procs.append(agent)
        out, err = plant.communicate(timeout=180)
        assert plant.returncode == 0, err[-3000:]
        summary = json.loads(next(ln for ln in out.splitlines() if ln.startswith("SUMMARY "))[8:])
        assert summary["ticks"] == 20
        assert summary["transport_dropped"] == {"Command.too_large": 20}
        agent.communicate(timeout=60)
        rec.send_signal(signal.SIGTERM)
        r_out, r_err = rec.communicate(timeout=30)
        assert rec.returncode == 0, r_err[-3000:]
        report = json.loads(next(ln for ln in r_out.splitlines() if ln.startswith("RECORDED "))[9:])
        assert report["dropped"] == {"Command.too_large": 20}
        assert report["per_topic"]["/uav/1/command"] == 20  # the run's own commands
    finally:
        for p in reversed(procs):
            stop(p)
