"""MCAP recording: read-back of everything written, metadata, crash resilience (SIGKILL of a
writing child process, truncation at arbitrary offsets), finalisation on SIGINT/SIGTERM, and
what Rerun's MCAP loader makes of our files."""

from __future__ import annotations

import math
import os
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from swarm.recording import foxglove as fp
from swarm.recording.reader import read_messages, read_metadata, recover, topic_counts
from swarm.recording.writer import (
    METADATA_NAME,
    TF_TOPIC,
    McapRecorder,
    RecorderClosedError,
    install_signal_handlers,
    pose_topic,
    state_pose_topic,
)
from swarm.wire import messages as sm
from swarm.wire.examples import example

ROOT = Path(__file__).resolve().parents[1]
T0 = 1_700_000_000_000_000_000  # log times: unix ns
RUN = "rec-test"


def _finalised(path: Path) -> bool:
    """True if the file has a readable summary (footer, statistics)."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:
        return False
    return summary is not None and summary.statistics is not None


def _write_run(rec: McapRecorder, ticks: int, uavs: tuple[int, ...] = (1, 2, 3)) -> list[tuple]:
    """Write a small run: every message type. Returns what was written: (topic, log_ns, msg)."""
    written = []

    def put(topic: str, msg: Any, log_ns: int) -> None:
        rec.write(topic, msg, log_ns)
        written.append((topic, log_ns, msg))

    put("/plant/topology", example(sm.Topology, run_id=RUN), T0)
    put("/faults", example(sm.FaultCounters, run_id=RUN), T0)
    for k in range(ticks):
        t = T0 + k * 50_000_000
        stamp = k * 50_000_000
        for u in uavs:
            x, y, th = 0.1 * k + u, -0.05 * k, 0.02 * k * u
            m = sm.new(sm.Measurement, RUN, k, stamp, u, x_m=x, y_m=y, theta_rad=th)
            m.sim_time_s = k * 0.05
            put(f"/uav/{u}/measurement", m, t)
            s = example(sm.AgentState, run_id=RUN, tick=k, uav_id=u)
            s.x_m, s.y_m, s.theta_rad = x + 0.01, y - 0.01, th
            put(f"/uav/{u}/state", s, t + 1)
            put(f"/uav/{u}/command", example(sm.Command, run_id=RUN, tick=k, uav_id=u), t + 2)
            tel = example(sm.Telemetry, run_id=RUN, tick=k, uav_id=u)
            put(f"/uav/{u}/telemetry", tel, t + 3)
            put(f"/uav/{u}/trace", example(sm.NetworkTrace, run_id=RUN, tick=k, uav_id=u), t + 4)
        put("/plant/state", example(sm.PlantState, run_id=RUN, tick=k), t + 5)
    put("/plant/summary", example(sm.RunSummary, run_id=RUN), T0 + ticks * 50_000_000)
    return written


def _expected_counts(written: list[tuple]) -> Counter:
    counts = Counter(topic for topic, _, _ in written)
    for _, _, msg in written:
        if isinstance(msg, sm.Measurement):
            counts[pose_topic(msg.header.uav_id)] += 1
            counts[TF_TOPIC] += 1
        elif isinstance(msg, sm.AgentState):
            counts[state_pose_topic(msg.header.uav_id)] += 1
    return counts


# --- round trip ---------------------------------------------------------------------------------


def test_every_written_message_is_read_back(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    meta = {"scenario_toml": 'name = "paper"\nseed = 7\n', "seed": "7", "run_id": RUN}
    with McapRecorder(path, metadata=meta, chunk_size=8 * 1024) as rec:
        written = _write_run(rec, ticks=30)
    stats = rec.stats
    expected = _expected_counts(written)
    assert rec.closed and _finalised(path)
    assert dict(expected) == stats.per_topic == topic_counts(path)
    assert stats.messages == stats.flushed_messages == sum(expected.values())
    assert stats.chunks > 5  # small chunks really are small

    back = list(read_messages(path))
    assert Counter(topic for topic, _, _ in back) == expected
    swarm_back = [(t, lt, m) for t, lt, m in back if m.DESCRIPTOR.full_name.startswith("swarm.")]
    assert swarm_back == written  # same order, times and contents, as our generated classes
    assert all(type(m) is type(w) for (_, _, m), (_, _, w) in zip(swarm_back, written, strict=True))

    # derived poses follow the message they come from
    poses = [(t, m) for t, _, m in back if t == pose_topic(2)]
    meas = [m for t, _, m in written if t == "/uav/2/measurement"]
    assert len(poses) == len(meas)
    for (_, p), m in zip(poses, meas, strict=True):
        assert p.DESCRIPTOR.full_name == "foxglove.PoseInFrame" and p.frame_id == "world"
        assert (p.pose.position.x, p.pose.position.y) == (m.x_m, m.y_m)
        assert math.isclose(p.pose.orientation.z, math.sin(m.theta_rad / 2))
        assert p.timestamp.ToNanoseconds() == m.header.stamp_ns
    tfs = [m for t, _, m in back if t == TF_TOPIC]
    assert {tf.child_frame_id for tf in tfs} == {"uav1", "uav2", "uav3"}
    assert {tf.parent_frame_id for tf in tfs} == {"world"}


def test_metadata_and_schemas(tmp_path: Path) -> None:
    path = tmp_path / "meta.mcap"
    meta = {"scenario_toml": "a = 1\n", "seed": "42", "run_id": RUN}
    with McapRecorder(path, metadata=meta) as rec:
        written = _write_run(rec, ticks=3)
    md = read_metadata(path)
    assert set(md) == {METADATA_NAME}
    got = md[METADATA_NAME]
    assert {k: got[k] for k in meta} == meta
    for key in ("git_commit", "protobuf", "mcap", "swarm", "python", "schema_version"):
        assert got[key], key
    assert got["schema_version"] == "2"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    # one schema per message type, one channel per topic
    names = [s.name for s in summary.schemas.values()]
    assert len(names) == len(set(names))
    types = {m.DESCRIPTOR.full_name for _, _, m in written}
    assert set(names) == types | {"foxglove.PoseInFrame", "foxglove.FrameTransform"}
    assert {s.encoding for s in summary.schemas.values()} == {"protobuf"}
    assert len(summary.channels) == len(_expected_counts(written))


def test_publish_time_defaults_to_the_header_stamp(tmp_path: Path) -> None:
    path = tmp_path / "pt.mcap"
    with McapRecorder(path, metadata={}, derive_poses=False) as rec:
        rec.write("/a", sm.new(sm.Command, RUN, 1, 12345, 1), 99)
        rec.write("/a", sm.new(sm.Command, RUN, 1, 12345, 1), 99, publish_time_ns=7)
        rec.write("/b", fp.pose_in_frame(0, 0, 0, 5), 100)
    with open(path, "rb") as f:
        times = [
            (c.topic, m.log_time, m.publish_time) for _, c, m in make_reader(f).iter_messages()
        ]
    assert times == [("/a", 99, 12345), ("/a", 99, 7), ("/b", 100, 100)]


def test_misuse_is_rejected(tmp_path: Path) -> None:
    path = tmp_path / "misuse.mcap"
    with McapRecorder(path, metadata={}) as rec:
        rec.write("/uav/1/command", example(sm.Command), T0)
        with pytest.raises(ValueError, match=r"carries swarm\.Command"):
            rec.write("/uav/1/command", example(sm.Telemetry), T0)
        with pytest.raises(ValueError, match="log_time_ns"):
            rec.write("/uav/1/command", example(sm.Command), -1)
    with pytest.raises(RecorderClosedError):
        rec.write("/uav/1/command", example(sm.Command), T0)
    rec.close()  # idempotent
    with pytest.raises(ValueError):
        McapRecorder(tmp_path / "x.mcap", metadata={}, chunk_size=0)


def test_concurrent_writers(tmp_path: Path) -> None:
    """Zenoh callbacks write from several threads at once."""
    path = tmp_path / "threads.mcap"
    with McapRecorder(path, metadata={}, chunk_size=2048) as rec:

        def worker(u: int) -> None:
            for k in range(300):
                m = sm.new(sm.Measurement, RUN, k, k, u, x_m=float(k))
                rec.write(f"/uav/{u}/measurement", m, T0 + k)

        threads = [threading.Thread(target=worker, args=(u,)) for u in (1, 2, 3, 4)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    counts = topic_counts(path)
    assert counts[TF_TOPIC] == 1200
    for u in (1, 2, 3, 4):
        assert counts[f"/uav/{u}/measurement"] == counts[pose_topic(u)] == 300
        ticks = [m.header.tick for t, _, m in read_messages(path) if t == f"/uav/{u}/measurement"]
        assert ticks == list(range(300))


def test_exception_inside_with_still_finalises(tmp_path: Path) -> None:
    path = tmp_path / "exc.mcap"
    with pytest.raises(RuntimeError, match="boom"), McapRecorder(path, metadata={}) as rec:
        _write_run(rec, ticks=2)
        raise RuntimeError("boom")
    assert _finalised(path)
    assert sum(topic_counts(path).values()) == rec.stats.messages


def test_open_file_is_readable_up_to_the_last_flushed_chunk(tmp_path: Path) -> None:
    path = tmp_path / "open.mcap"
    with McapRecorder(path, metadata={"seed": "1"}, chunk_size=2048, flush_interval_s=None) as rec:
        for k in range(200):
            rec.write("/uav/1/command", example(sm.Command, tick=k), T0 + k)
            if k % 37 == 0:
                # what a reader sees while the writer runs: exactly the complete chunks
                st = rec.stats
                assert sum(1 for _ in read_messages(path)) == st.flushed_messages
                assert read_metadata(path)[METADATA_NAME]["seed"] == "1"
        rec.flush()
        assert sum(1 for _ in read_messages(path)) == rec.stats.flushed_messages == 200


def test_flush_interval_bounds_the_age_of_unwritten_data(tmp_path: Path) -> None:
    path = tmp_path / "interval.mcap"
    with McapRecorder(path, metadata={}, flush_interval_s=0.0) as rec:
        for k in range(5):
            rec.write("/uav/1/command", example(sm.Command, tick=k), T0 + k)
            assert rec.stats.flushed_messages == k + 1  # every write went to disk at once
        assert rec.stats.chunks == 5
    with McapRecorder(path, metadata={}, flush_interval_s=3600.0) as rec:
        rec.write("/uav/1/command", example(sm.Command), T0)
        rec.maybe_flush()
        assert rec.stats.flushed_messages == 0
        rec.flush()
        assert rec.stats.flushed_messages == 1


# --- truncation and recovery --------------------------------------------------------------------


def test_truncated_files_read_a_prefix_and_recover(tmp_path: Path) -> None:
    full = tmp_path / "full.mcap"
    with McapRecorder(full, metadata={"seed": "3"}, chunk_size=4096) as rec:
        _write_run(rec, ticks=12)
    everything = list(read_messages(full))
    data = full.read_bytes()
    report = recover(full, tmp_path / "same.mcap")
    assert report.source_complete and report.lost_tail_bytes == 0
    assert report.messages == len(everything) and report.chunks == rec.stats.chunks
    assert list(read_messages(tmp_path / "same.mcap")) == everything

    cut_path, fixed = tmp_path / "cut.mcap", tmp_path / "fixed.mcap"
    step = max(1, len(data) // 150)
    seen_lengths = set()
    for cut in [*range(0, len(data), step), len(data) - 1, len(data) - 20]:
        cut_path.write_bytes(data[:cut])
        if cut < 8:
            with pytest.raises(ValueError, match="not an MCAP"):
                list(read_messages(cut_path))
            continue
        part = list(read_messages(cut_path))
        assert part == everything[: len(part)]  # a prefix: nothing reordered or invented
        seen_lengths.add(len(part))
        assert sum(topic_counts(cut_path).values()) == len(part)
        rep = recover(cut_path, fixed)
        assert rep.messages == len(part)
        assert not rep.source_complete
        assert 0 <= rep.lost_tail_bytes <= cut
        assert _finalised(fixed)
        assert list(read_messages(fixed)) == part
        assert read_metadata(fixed)[METADATA_NAME]["seed"] == "3"
    assert len(seen_lengths) > 10  # the cuts really landed in different chunks


def test_recover_refuses_to_overwrite_its_source(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    with McapRecorder(path, metadata={}) as rec:
        rec.write("/x", example(sm.Command), T0)
    with pytest.raises(ValueError):
        recover(path, path)


_CHILD = textwrap.dedent(
    """
    import sys, time
    from swarm.wire import messages as sm
    from swarm.recording.writer import McapRecorder, install_signal_handlers

    path, mode = sys.argv[1], sys.argv[2]
    rec = McapRecorder(path, metadata={"seed": "5", "run_id": "child"},
                       chunk_size=4096, flush_interval_s=None)
    if mode == "signals":
        install_signal_handlers(rec)  # no `with`: only the handler can finalise this file
    k = 0
    while True:
        m = sm.new(sm.Measurement, "child", k, k * 1000, 1, x_m=0.01 * k, y_m=1.0,
                   theta_rad=0.001 * k, sim_time_s=0.05 * k)
        rec.write("/uav/1/measurement", m, 10**18 + k)
        st = rec.stats
        print(k, st.messages, st.flushed_messages, flush=True)
        k += 1
    """
)


def _run_child(tmp_path: Path, mode: str, sig: signal.Signals, after_ticks: int) -> tuple:
    """Start a writing child, send `sig` once it reported `after_ticks` writes; return
    (path, returncode, last reported (tick, messages, flushed_messages))."""
    path = tmp_path / f"child-{mode}-{sig.name}.mcap"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.Popen(
        [sys.executable, "-c", _CHILD, str(path), mode],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
    )
    last: tuple[int, int, int] | None = None
    try:
        assert proc.stdout is not None
        for line in proc.stdout:
            last = tuple(int(x) for x in line.split())  # type: ignore[assignment]
            if last[0] >= after_ticks:
                proc.send_signal(sig)
                break
        # drain what it printed until it died (the pipe never blocks the child)
        for line in proc.stdout:
            parts = line.split()
            if len(parts) == 3 and line.endswith("\n"):
                last = tuple(int(x) for x in parts)  # type: ignore[assignment]
        rc = proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert last is not None, proc.stderr.read() if proc.stderr else ""
    return path, rc, last


def test_sigkill_mid_run_loses_at_most_the_open_chunk(tmp_path: Path) -> None:
    path, rc, (tick, messages, flushed) = _run_child(tmp_path, "plain", signal.SIGKILL, 1500)
    assert rc == -signal.SIGKILL
    assert not _finalised(path)
    # each write = measurement + pose + tf; the child may have done one more write after its
    # last report, and the open chunk (< 4 KiB of messages) was never on disk
    assert messages == 3 * (tick + 1)
    assert 0 <= messages - flushed < 4096 // 30

    readable = list(read_messages(path))
    n = len(readable)
    assert flushed <= n <= messages + 3  # every complete chunk survived
    ticks = [m.header.tick for t, _, m in readable if t == "/uav/1/measurement"]
    assert ticks == list(range(len(ticks)))  # a gap-free prefix of what was written
    assert read_metadata(path)[METADATA_NAME] == {
        **read_metadata(path)[METADATA_NAME],
        "seed": "5",
        "run_id": "child",
    }

    fixed = tmp_path / "fixed.mcap"
    report = recover(path, fixed)
    assert report.messages == n and report.chunks >= flushed // (4096 // 30 + 3)
    assert not report.source_complete and report.lost_tail_bytes >= 0
    assert _finalised(fixed)
    assert list(read_messages(fixed)) == readable
    assert topic_counts(fixed) == dict(Counter(t for t, _, _ in readable))


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signals_finalise_the_file(tmp_path: Path, sig: signal.Signals) -> None:
    path, rc, (_, messages, _) = _run_child(tmp_path, "signals", sig, 300)
    if sig == signal.SIGTERM:
        assert rc == 128 + signal.SIGTERM  # SystemExit raised by the handler
    else:
        assert rc in (-signal.SIGINT, 128 + signal.SIGINT)  # uncaught KeyboardInterrupt
    assert _finalised(path)
    total = sum(topic_counts(path).values())
    assert total in (messages, messages + 3)  # nothing lost: at most the write after the report
    report = recover(path, tmp_path / "copy.mcap")
    assert report.source_complete and report.lost_tail_bytes == 0 and report.messages == total


def test_signal_inside_write_is_deferred_until_the_write_is_complete(tmp_path: Path) -> None:
    path = tmp_path / "deferred.mcap"
    rec = McapRecorder(path, metadata={})
    restore = install_signal_handlers(rec, signals=(signal.SIGUSR1,))
    try:
        original = rec._writer.add_message
        calls: list[int] = []

        def add_message(**kw: Any) -> None:
            if not calls:
                signal.raise_signal(signal.SIGUSR1)  # handled right here, mid-write
            calls.append(1)
            original(**kw)

        rec._writer.add_message = add_message  # type: ignore[method-assign]
        with pytest.raises(SystemExit) as info:
            rec.write("/uav/1/measurement", example(sm.Measurement, uav_id=1), T0)
        assert info.value.code == 128 + signal.SIGUSR1
        assert rec.closed and len(calls) == 3  # measurement + pose + tf all written first
        assert topic_counts(path) == {"/uav/1/measurement": 1, pose_topic(1): 1, TF_TOPIC: 1}
        assert _finalised(path)
    finally:
        restore()
        rec.close()


def test_signal_outside_write_closes_and_chains_the_previous_handler(tmp_path: Path) -> None:
    seen: list[int] = []
    previous = signal.signal(signal.SIGUSR2, lambda signum, frame: seen.append(signum))
    try:
        rec = McapRecorder(tmp_path / "chain.mcap", metadata={})
        rec.write("/x", example(sm.Command), T0)
        restore = install_signal_handlers(rec, signals=(signal.SIGUSR2,))
        try:
            signal.raise_signal(signal.SIGUSR2)
            assert rec.closed and seen == [signal.SIGUSR2]
            assert _finalised(tmp_path / "chain.mcap")
        finally:
            restore()
        assert signal.getsignal(signal.SIGUSR2) is not None
    finally:
        signal.signal(signal.SIGUSR2, previous)


# --- Rerun --------------------------------------------------------------------------------------


def _rerun_cli() -> str:
    found = shutil.which("rerun", path=str(Path(sys.executable).parent)) or shutil.which("rerun")
    assert found, "the rerun CLI (rerun-sdk) is a dependency and must be installed"
    return found


def _convert(mcap: Path, rrd: Path, *extra: str) -> None:
    cli = _rerun_cli()
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    run = subprocess.run(
        [cli, "mcap", "convert", *extra, str(mcap), "-o", str(rrd)],
        capture_output=True,
        text=True,
        timeout=300,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    verify = subprocess.run(
        [cli, "rrd", "verify", str(rrd)], capture_output=True, text=True, timeout=300, env=env
    )
    assert verify.returncode == 0, verify.stderr


def _rerun_poses(rrd: Path) -> tuple[dict, dict, set]:
    """From an .rrd: InstancePoses3D translations per entity, Transform3D translations per
    child frame (with the parent frame), and the entities with reflected swarm messages."""
    import pyarrow as pa
    from rerun.chunk import RrdReader  # rerun only here: it is heavy

    poses: dict[str, list] = {}
    transforms: dict[str, list] = {}
    swarm_entities: set[str] = set()
    for chunk in RrdReader(rrd).stream():
        batch = chunk.to_record_batch()
        names = set(batch.schema.names)

        def col(name: str, batch: Any = batch) -> list:
            return batch.column(name).to_pylist()

        if "InstancePoses3D:translations" in names:
            # log time as integer ns (pyarrow's datetime conversion would drop the ns)
            times = batch.column("message_log_time").cast(pa.int64()).to_pylist()
            rows = zip(
                times,
                col("InstancePoses3D:translations"),
                col("CoordinateFrame:frame"),
                strict=True,
            )
            poses.setdefault(chunk.entity_path, []).extend(rows)
        if "Transform3D:child_frame" in names:
            times = batch.column("message_log_time").cast(pa.int64()).to_pylist()
            rows = zip(
                times,
                col("Transform3D:child_frame"),
                col("Transform3D:parent_frame"),
                col("Transform3D:translation"),
                strict=True,
            )
            for t, child, parent, xyz in rows:
                transforms.setdefault(child[0], []).append((t, parent[0], xyz[0]))
        if any(name.startswith("swarm.") for name in names):
            swarm_entities.add(chunk.entity_path)
    return poses, transforms, swarm_entities


def test_rerun_mcap_convert_yields_poses_for_every_uav(tmp_path: Path) -> None:
    mcap, rrd = tmp_path / "rr.mcap", tmp_path / "rr.rrd"
    uavs, ticks = (1, 2, 3), 20
    with McapRecorder(mcap, metadata={"run_id": RUN}, chunk_size=4096) as rec:
        written = _write_run(rec, ticks=ticks, uavs=uavs)
    _convert(mcap, rrd)
    poses, transforms, swarm_entities = _rerun_poses(rrd)
    for u in uavs:
        meas = [m for t, _, m in written if t == f"/uav/{u}/measurement"]
        rows = sorted(poses[pose_topic(u)], key=lambda r: r[0])
        assert len(rows) == ticks
        for (_, xyz, frame), m in zip(rows, meas, strict=True):
            assert frame == ["world"]
            assert xyz[0] == pytest.approx([m.x_m, m.y_m, 0.0], abs=1e-5)  # float32 in Rerun
        assert len(poses[state_pose_topic(u)]) == ticks
        tf = sorted(transforms[f"uav{u}"], key=lambda r: r[0])
        assert len(tf) == ticks
        for (_, parent, xyz), m in zip(tf, meas, strict=True):
            assert parent == "world"
            assert xyz == pytest.approx([m.x_m, m.y_m, 0.0], abs=1e-5)
    # custom swarm.* messages are decoded by Rerun's protobuf reflection, not left as blobs
    for topic in ("/uav/1/telemetry", "/uav/2/state", "/plant/state", "/plant/summary"):
        assert topic in swarm_entities, topic


def test_rerun_reads_a_recovered_recording(tmp_path: Path) -> None:
    """After a crash: the `recover` output converts, with the poses of every complete chunk."""
    mcap = tmp_path / "crash.mcap"
    with McapRecorder(mcap, metadata={}, chunk_size=4096, flush_interval_s=None) as rec:
        _write_run(rec, ticks=10, uavs=(1, 2))
        rec.flush()
        rec.write("/uav/1/measurement", example(sm.Measurement, uav_id=1), T0)  # not flushed
        # the file as a SIGKILL would leave it, plus the start of a chunk record being written
        crashed = mcap.read_bytes() + b"\x06" + (5000).to_bytes(8, "little") + b"\x00" * 100
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(crashed)
    fixed = tmp_path / "fixed.mcap"
    report = recover(cut, fixed)
    assert report.lost_tail_bytes == 109
    kept = topic_counts(fixed)
    assert kept[pose_topic(1)] == kept[pose_topic(2)] == 10
    _convert(fixed, tmp_path / "fixed.rrd")
    poses, transforms, _ = _rerun_poses(tmp_path / "fixed.rrd")
    for u in (1, 2):
        assert len(poses[pose_topic(u)]) == 10
        assert len(transforms[f"uav{u}"]) == 10
    # Rerun can also read the unrecovered file itself, if asked to (`--recover`); without it,
    # rerun 0.41 logs an error and writes an .rrd with no recording, yet exits 0.
    _convert(cut, tmp_path / "cut.rrd", "--recover")
    poses, transforms, _ = _rerun_poses(tmp_path / "cut.rrd")
    for u in (1, 2):
        assert len(poses[pose_topic(u)]) == 10
        assert len(transforms[f"uav{u}"]) == 10
