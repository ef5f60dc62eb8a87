"""`swarm record` in a lockstep loopback run: zero loss, metrics from the MCAP = the summary."""

from __future__ import annotations

import json
import signal
import time

import pytest
from conftest import start, stop

from swarm.recording.arrays import load_recording, recompute_summary
from swarm.recording.reader import read_metadata, topic_counts
from swarm.recording.writer import pose_topic
from swarm.wire import messages as msg
from swarm.wire.examples import example

pytestmark = pytest.mark.zenoh

RUN = "rec"
# The paper flown 150 s instead of its 200 (300 ticks of 0.5 s): the recording must measure the
# run with the scenario flown, not the shipped one (its "second half" then starts at 75 s).
DURATION_S = 150
TICKS = 300
UAVS = (1, 2, 3)


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """Router, recorder, plant and 3 agents as subprocesses; the plant's SUMMARY, the
    recorder's RECORDED report and the MCAP path."""
    from conftest import free_port

    out = tmp_path_factory.mktemp("rec")
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    router = start("router", "--listen", endpoint)
    time.sleep(0.5)
    rec = start("record", "--connect", endpoint, "--run-id", RUN, "--out", str(out))
    try:
        # The recorder prints its first line once subscribed; give the router a moment to
        # propagate the subscription before anything is published.
        assert rec.stdout.readline().startswith("swarm record: run rec")
        time.sleep(0.5)
        # A generous lockstep deadline: a loaded test machine must not turn into command misses.
        plant = start(
            "plant", "paper", "--connect", endpoint, "--run-id", RUN, "--deadline-ms", "30000",
            "--set", f"scenario.duration_s={DURATION_S}",
        )  # fmt: skip
        roles = ["leader", "follower", "follower"]
        agents = [
            start("agent", "--role", r, "--connect", endpoint, "--run-id", RUN) for r in roles
        ]
        p_out, p_err = plant.communicate(timeout=120)
        assert plant.returncode == 0, p_err[-3000:]
        summary = json.loads(next(ln for ln in p_out.splitlines() if ln.startswith("SUMMARY "))[8:])
        for a in agents:
            a.communicate(timeout=30)
            assert a.returncode == 0
        rec.send_signal(signal.SIGTERM)
        r_out, r_err = rec.communicate(timeout=15)
        assert rec.returncode == 0, r_err[-3000:]
        report = json.loads(next(ln for ln in r_out.splitlines() if ln.startswith("RECORDED "))[9:])
    finally:
        stop(rec)
        stop(router)
    return summary, report, out / f"{RUN}.mcap"


def test_every_published_message_is_recorded(recorded):
    summary, report, path = recorded
    assert summary["ticks"] == TICKS and summary["command_misses"] == 0
    counts = topic_counts(path)  # from the finalised file's statistics
    rec = load_recording(path)
    expected = {"/plant/state": TICKS, "/plant/summary": 1, "/plant/topology": 1}
    expected["/plant/scenario"] = 1
    for j, u in enumerate(UAVS):
        for t in ("measurement", "command", "state"):
            expected[f"/uav/{u}/{t}"] = TICKS
        # An agent publishes Telemetry only for ticks it had a reference for; it says so in
        # that tick's AgentState (MODE_SAFE). A follower can miss its predecessor's tick-0
        # broadcast in lockstep (agent race, see the report), so count what it published.
        safe = int((rec.state_mode[:, j] == msg.Mode.Value("MODE_SAFE")).sum())
        assert safe <= 3, f"UAV {u}: {safe} ticks without a reference"
        expected[f"/uav/{u}/telemetry"] = TICKS - safe
    # The network trajectory of solver.trace_tick (Fig 9): the leader's alone, as in swarm sim.
    expected["/uav/1/trace"] = 1
    for topic, n in expected.items():
        assert counts.get(topic) == n, (topic, counts.get(topic), n)
    assert not [t for t in counts if t.endswith("/trace") and t != "/uav/1/trace"], counts
    # derived foxglove poses: one per Measurement / AgentState
    for u in UAVS:
        assert counts[pose_topic(u)] == TICKS
    assert counts["/tf"] == TICKS * len(UAVS)
    assert report["dropped"] == {}
    # The telemetry rides in the commands: one received message, two channels on file.
    telemetry = sum(n for topic, n in expected.items() if topic.endswith("/telemetry"))
    assert report["received"] == sum(expected.values()) - telemetry
    assert report["per_topic"] == counts
    # the file reads back message by message, too (not only its summary section)
    assert {t: rec.counts[t] for t in expected} == expected
    scenario = read_metadata(path)["scenario"]  # what was flown, from the plant
    assert scenario["name"] == "paper" and scenario["seed"] == "0"
    assert "horizon_predict = 5" in scenario["toml"]
    meta = read_metadata(path)["swarm"]
    assert meta["run_id"] == RUN and meta["git_commit"] and meta["mcap"]


def test_metrics_from_the_mcap_equal_the_plant_summary(recorded):
    summary, _, path = recorded
    rec = load_recording(path)
    assert rec.uav_ids == list(UAVS) and rec.ticks == TICKS
    assert rec.scenario().scenario.duration_s == DURATION_S  # the plant's ScenarioInfo
    got = recompute_summary(rec).to_dict()
    assert got["ticks"] == summary["ticks"]
    assert got["min_separation_m"] == summary["min_separation_m"]
    # The same telemetry: exact, but for the plant's percentiles, which come from its bounded
    # quantile sketch (swarm.model.running: within 0.5 % + 1e-12 of numpy's).
    assert [u["id"] for u in got["uavs"]] == [u["id"] for u in summary["uavs"]]
    for mine, plants in zip(got["uavs"], summary["uavs"], strict=True):
        for field, value in mine.items():
            if "_p50" in field or "_p99" in field:
                assert abs(plants[field] - value) <= 0.005 * abs(value) + 1e-12, field
            else:
                assert plants[field] == pytest.approx(value, rel=1e-12, abs=1e-15), field


def test_bad_run_id_is_a_usage_error(tmp_path):
    proc = start("record", "--run-id", "no/slash", "--out", str(tmp_path))
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 2 and "invalid run id" in err


def test_rerun_reads_every_uav_pose_from_the_recording(recorded, tmp_path):
    from test_replay import assert_native_poses

    _, _, path = recorded
    rec = load_recording(path)
    assert_native_poses(path, tmp_path / "native.rrd", rec.meas, rec.uav_ids)


def _load_plan(run: str, n: int) -> list[tuple[str, type, int]]:
    """(key, class, uav id) of one tick of n UAVs: 3 messages per UAV (the command carries the
    telemetry, as an agent's does) and the plant state."""
    from swarm.wire import keys

    per_uav = {
        keys.measurement_key: msg.Measurement,
        keys.state_key: msg.AgentState,
        keys.command_key: msg.Command,
    }
    plan = [(f(run, u), cls, u) for u in range(1, n + 1) for f, cls in per_uav.items()]
    plan.append((keys.plant_state_key(run), msg.PlantState, 0))
    return plan


def _publish(router: str, run: str, plan, ticks: int, hz: float) -> float:
    """Publish `ticks` ticks of `plan` at `hz`; returns how late the publisher finished [s]."""
    from swarm.wire.transport import Bus

    with Bus(connect=[router]) as bus:
        bus.declare(*(k for k, _, _ in plan))
        time.sleep(0.3)
        t0 = time.monotonic()
        for k in range(ticks):
            for key, cls, u in plan:
                bus.put(key, msg.encode(example(cls, run_id=run, tick=k, uav_id=u or 1)))
            time.sleep(max(0.0, t0 + (k + 1) / hz - time.monotonic()))
        late = time.monotonic() - t0 - ticks / hz
        time.sleep(1.0)
    return late


def _topic_of(key: str) -> str:
    from swarm.wire import keys

    return keys.mcap_topic(keys.parse_key(key))


def test_recorder_keeps_up_with_50_uavs_at_10_hz(router, tmp_path):
    """Real-time load of 50 UAVs at 10 Hz (3 messages per UAV and tick + the plant state,
    ~1500 messages/s, 4 channels per UAV on file) for 5 s: every message is recorded."""
    run, ticks = "load50", 50
    plan = _load_plan(run, 50)
    rec = start("record", "--connect", router, "--run-id", run, "--out", str(tmp_path))
    try:
        assert rec.stdout.readline().startswith("swarm record:")
        time.sleep(0.5)
        late = _publish(router, run, plan, ticks, 10.0)
        rec.send_signal(signal.SIGTERM)
        out, err = rec.communicate(timeout=30)
        assert rec.returncode == 0, err[-3000:]
    finally:
        stop(rec)
    assert late < 0.5, f"the publisher itself fell behind by {late:.2f} s"
    counts = topic_counts(tmp_path / f"{run}.mcap")
    for key, _, _ in plan:
        assert counts.get(_topic_of(key)) == ticks, (key, counts.get(_topic_of(key)))
    for u in range(1, 51):  # the telemetry the commands carried, on its own channel
        assert counts.get(f"/uav/{u}/telemetry") == ticks, u
    report = json.loads(next(ln for ln in out.splitlines() if ln.startswith("RECORDED "))[9:])
    assert report["received"] == ticks * len(plan) and report["dropped"] == {}


def test_sigkilled_recorder_is_recovered_by_swarm_recover(router, tmp_path):
    """SIGKILL after a quiet second: the idle flush put every message in a complete chunk, so
    `swarm recover` restores all of them into a finalised file."""
    run, ticks = "killed", 20
    plan = _load_plan(run, 10)
    rec = start("record", "--connect", router, "--run-id", run, "--out", str(tmp_path))
    try:
        assert rec.stdout.readline().startswith("swarm record:")
        time.sleep(0.5)
        _publish(router, run, plan, ticks, 20.0)  # ends with 1 s of quiet (> flush interval)
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        stop(rec)
    src, dst = tmp_path / f"{run}.mcap", tmp_path / "fixed.mcap"
    fix = start("recover", str(src), "--out", str(dst))
    out, err = fix.communicate(timeout=60)
    assert fix.returncode == 0, err
    assert "lost" in out  # the source had no footer
    counts = topic_counts(dst)  # from the recovered file's own summary
    for key, _, _ in plan:
        assert counts.get(_topic_of(key)) == ticks, (key, counts.get(_topic_of(key)))
    assert load_recording(dst).ticks == ticks
