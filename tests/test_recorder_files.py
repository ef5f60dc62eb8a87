"""`swarm record`'s files: a new file only (never one truncated, overwritten or written through a
symbolic link), mode 0640, opened once the Zenoh session is up; a restart records the next part
and every earlier part stays as it was."""

from __future__ import annotations

import json
import os
import queue
import signal
import stat
import subprocess
import threading
import time
from pathlib import Path

import pytest
from conftest import free_port, start, stop

from swarm.processes.recorder import RecordingFileError, open_part
from swarm.recording.reader import (
    IncompleteRecordingWarning,
    read_messages,
    read_metadata,
    topic_counts,
)
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.examples import example
from swarm.wire.transport import Bus

pytestmark = pytest.mark.security


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _record(*args: str):
    """``swarm record ARGS``, its stderr merged into its stdout (read by :func:`_lines`)."""
    return start("record", *args, stderr=subprocess.STDOUT)


def _lines(proc) -> queue.Queue:
    """The process's output lines, as they come (a reader thread: readline has no timeout)."""
    q: queue.Queue = queue.Queue()

    def read() -> None:
        for line in proc.stdout:
            q.put(line.rstrip("\n"))
        q.put(None)
        proc.stdout.close()  # the process is gone: its pipe with it

    threading.Thread(target=read, daemon=True).start()
    return q


def _wait_line(lines: queue.Queue, prefix: str, timeout_s: float) -> list[str]:
    """Lines up to the first starting with ``prefix`` (AssertionError if none in time)."""
    seen, t_end = [], time.monotonic() + timeout_s
    while (left := t_end - time.monotonic()) > 0:
        try:
            line = lines.get(timeout=left)
        except queue.Empty:
            break
        if line is None:
            break
        seen.append(line)
        if line.startswith(prefix):
            return seen
    raise AssertionError(f"no line {prefix!r} within {timeout_s} s; saw {seen}")


# --- open_part, in process -----------------------------------------------------------------------


def test_a_new_file_has_mode_0640_without_umask_widening(tmp_path):
    path, part, f = open_part(tmp_path, "r1")
    f.write(b"x")
    f.close()
    assert (path, part) == (tmp_path / "r1.mcap", 0)
    # 0640 minus whatever the umask takes; never group-write nor any bit for others
    assert stat.S_IMODE(path.stat().st_mode) == 0o640 & ~_umask()


def test_existing_files_are_never_opened_the_next_free_part_is(tmp_path):
    first = os.urandom(1000)
    (tmp_path / "r1.mcap").write_bytes(first)
    (tmp_path / "r1.1.mcap").write_bytes(b"part one")
    path, part, f = open_part(tmp_path, "r1")
    f.write(b"new")
    f.close()
    assert (path.name, part) == ("r1.2.mcap", 2)
    assert (tmp_path / "r1.mcap").read_bytes() == first
    assert (tmp_path / "r1.1.mcap").read_bytes() == b"part one"


@pytest.mark.parametrize("dangling", [False, True])
def test_a_symlink_at_the_name_is_refused(tmp_path, dangling):
    target = tmp_path / "elsewhere"
    if not dangling:
        target.write_bytes(b"precious")
    (tmp_path / "r1.mcap").symlink_to(target)
    with pytest.raises(RecordingFileError, match="symbolic link"):
        open_part(tmp_path, "r1")
    assert target.read_bytes() == b"precious" if not dangling else not target.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        ["r1.mcap"] + ([] if dangling else ["elsewhere"])
    )


# --- swarm record, as a process ------------------------------------------------------------------


def _publish(endpoint: str, run: str, ticks: range) -> None:
    with Bus(connect=[endpoint]) as bus:
        key = keys.measurement_key(run, 1)
        bus.declare(key)
        time.sleep(0.5)
        for k in ticks:
            bus.put(key, msg.encode(example(msg.Measurement, run_id=run, tick=k, uav_id=1)))
        time.sleep(1.5)  # quiet for longer than the recorder's flush interval (1 s)


def _recorded_ticks(path: Path) -> list[int]:
    return [m.header.tick for t, _, m in read_messages(path) if t == "/uav/1/measurement"]


@pytest.mark.zenoh
def test_record_refuses_a_symlink_with_one_line_and_exit_2(tmp_path, router):
    victim = tmp_path / "victim.txt"
    victim.write_bytes(b"do not touch")
    out = tmp_path / "out"
    out.mkdir()
    (out / "r2.mcap").symlink_to(victim)
    proc = start("record", "--connect", router, "--run-id", "r2", "--out", str(out))
    o, e = proc.communicate(timeout=60)
    assert proc.returncode == 2, e
    assert "swarm record: run" not in o  # it never recorded
    lines = [ln for ln in e.splitlines() if ln.strip()]
    assert len(lines) == 1 and "symbolic link" in lines[0] and "Traceback" not in e, e
    assert victim.read_bytes() == b"do not touch"


@pytest.mark.zenoh
def test_no_file_until_the_session_is_up(tmp_path):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    rec = _record("--connect", endpoint, "--run-id", "r3", "--out", str(tmp_path))
    router = None
    try:
        lines = _lines(rec)
        time.sleep(3.0)  # the recorder retries the router meanwhile
        assert rec.poll() is None
        assert list(tmp_path.iterdir()) == []
        router = start("router", "--listen", endpoint)
        _wait_line(lines, "swarm record: run r3", 40.0)
        assert (tmp_path / "r3.mcap").is_file()
    finally:
        stop(rec)
        if router is not None:
            stop(router)
            router.communicate(timeout=10)  # closes its pipes


@pytest.mark.zenoh
def test_a_restart_keeps_every_part_byte_identical(tmp_path, router):
    """A recorder killed mid-run and restarted with the same run id (compose's restart with run
    id `compose`): part 0 stays byte-identical, part 1 holds the rest of the run."""
    run = "r4"
    rec = _record("--connect", router, "--run-id", run, "--out", str(tmp_path))
    try:
        _wait_line(_lines(rec), "swarm record: run", 60.0)
        time.sleep(0.5)
        _publish(router, run, range(0, 10))  # ends with a quiet second: flushed to a chunk
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        stop(rec)
    first = tmp_path / f"{run}.mcap"
    before = first.read_bytes()
    rec = _record("--connect", router, "--run-id", run, "--out", str(tmp_path))
    try:
        lines = _lines(rec)
        seen = _wait_line(lines, "swarm record: run", 60.0)
        time.sleep(0.5)
        _publish(router, run, range(10, 25))
        rec.send_signal(signal.SIGTERM)
        rest = _wait_line(lines, "RECORDED ", 30.0)
        assert rec.wait(timeout=30) == 0, rest
    finally:
        stop(rec)
    second = tmp_path / f"{run}.1.mcap"
    said = f"swarm record: {first} exists: recording part 1 of run {run} to {second}"
    assert [ln for ln in seen if "exists" in ln] == [said]  # one line, before it records
    assert first.read_bytes() == before  # not truncated, not appended to
    with pytest.warns(IncompleteRecordingWarning):  # SIGKILLed: no footer, every chunk readable
        assert _recorded_ticks(first) == list(range(10))
    assert _recorded_ticks(second) == list(range(10, 25))
    assert topic_counts(second)["/uav/1/measurement"] == 15  # finalised: its own statistics
    assert read_metadata(second)["swarm"]["part"] == "1"
    report = json.loads(rest[-1][9:])
    assert report["file"] == str(second) and report["part"] == 1
    assert stat.S_IMODE(second.stat().st_mode) == 0o640 & ~_umask()
