"""``swarm record``: subscribes to ``swarm/<run>/**`` and writes ``OUT/<run-id>.mcap``.

- The Zenoh callback only enqueues (receive wall time, key, payload); the main thread decodes
  each payload with its topic's class (``swarm.wire.messages.decode``, validated, run id
  checked) and writes it through ``swarm.recording.writer.McapRecorder`` on the topic
  ``keys.mcap_topic`` (e.g.
  ``/uav/3/telemetry``), with the foxglove poses the recorder derives. Log time is the receive
  wall clock, publish time the header stamp. Malformed payloads and keys outside the layout are
  counted, not recorded (they have no schema).
- Metadata record "swarm": run id, source, endpoints, plus package versions and git commit
  (``recording.default_metadata``); metadata record "scenario" (name, effective TOML, seed)
  from the plant's ScenarioInfo, published before tick 0.
- SIGINT/SIGTERM: stop receiving, write what is queued, finalise the file, print
  ``RECORDED {json}`` (messages per topic, malformed counts) and exit 0. After a SIGKILL the
  file is readable up to its last chunk (``swarm recover``).
- ``--viewer`` / ``--rerun-url``: also stream every message live to Rerun (``swarm.viz.view``).

Files (docs/security.md#files): the file is opened once the Zenoh session is up (no
router: no file), as a new file (``O_CREAT | O_EXCL | O_NOFOLLOW``, mode 0640): never another
file truncated, overwritten or written through a symbolic link. Where ``<run-id>.mcap``
exists (the run's recorder restarted, or an earlier run of that id) the recording goes to
``<run-id>.1.mcap``, ``<run-id>.2.mcap``, ... (said in one line); each part is a complete MCAP of
what arrived while it was open, metadata ``part`` its number. A symbolic link at the name is
refused (exit 2); the ``--out`` directory itself is the caller's and may be a link.

Bounds: the Zenoh callback drops a sample when the queue holds :data:`INBOX_MAX_BYTES`
(counted as ``inbox_full``), as the transport drops oversized samples (``<Class>.too_large``);
both are in ``RECORDED``'s ``dropped``.
"""

from __future__ import annotations

import argparse
import errno
import json
import logging
import os
import queue
import signal
import sys
import threading
import time
from pathlib import Path
from typing import BinaryIO

from swarm.recording.writer import McapRecorder
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.transport import Bus, TransportError, bound, drain, offer

log = logging.getLogger("swarm.processes.recorder")

__all__ = ["FILE_MODE", "INBOX_MAX_BYTES", "Recorder", "RecordingFileError", "main", "open_part"]

# Owner read/write, group read: a recording holds the run's poses, scenario and hosts'
# metadata, for the recording user and the group it shares them with (compose runs the
# recorder as SWARM_UID:SWARM_GID), not every user of the machine. (The umask may remove more.)
FILE_MODE = 0o640
MAX_PARTS = 10_000  # <run>.1.mcap ... <run>.9999.mcap: then the directory is full of this run
# Bytes the queue from the Zenoh callback to the writer holds: 32 MiB are 50 s of the 50-UAV
# 10 Hz load (650 KB/s, tests/test_recorder.py), which the writer keeps up with; a writer that
# far behind is stuck, and the backlog no longer grows the recorder's memory.
INBOX_MAX_BYTES = 32 << 20


class RecordingFileError(OSError):
    """The recording file cannot be created (a symbolic link at its name, no free name)."""


def open_part(out_dir: Path, run_id: str) -> tuple[Path, int, BinaryIO]:
    """A new file for the recording of ``run_id`` in ``out_dir``: ``<run>.mcap``, or the first
    free ``<run>.<n>.mcap`` if that exists; (path, n, file open for writing). Never opens an
    existing file nor follows a symbolic link at the name (RecordingFileError)."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0)
    for n in range(MAX_PARTS):
        path = out_dir / (f"{run_id}.mcap" if n == 0 else f"{run_id}.{n}.mcap")
        try:
            fd = os.open(path, flags, FILE_MODE)
        except FileExistsError:
            if path.is_symlink():  # O_EXCL never follows it; say so rather than step past it
                raise RecordingFileError(
                    errno.ELOOP, f"{path} is a symbolic link: not writing through it"
                ) from None
            continue
        return path, n, os.fdopen(fd, "wb")
    raise RecordingFileError(
        errno.EEXIST, f"{out_dir}: {run_id}.mcap and {MAX_PARTS - 1} further parts exist"
    )


class Recorder:
    """Decodes queued samples of one run and writes them to an McapRecorder (and a live viz)."""

    def __init__(
        self, rec: McapRecorder, run_id: str, live=None, max_bytes: int = INBOX_MAX_BYTES
    ) -> None:
        self.rec = rec
        self.run_id = run_id
        self.live = live
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()
        bound(self.inbox, max_bytes)
        self.drops = msg.DropCounter()
        self.received = 0
        self._topics: dict[str, tuple[str, type] | None] = {}

    def on_sample(self, key: str, payload: bytes) -> None:
        """Zenoh callback: enqueue only (a full queue: dropped, counted as ``inbox_full``)."""
        if not offer(self.inbox, (time.time_ns(), key, payload)) and self.drops.record(
            "inbox_full"
        ):
            log.warning("the queue to the writer is full: dropping (further ones counted)")

    def _route(self, key: str) -> tuple[str, type] | None:
        entry = self._topics.get(key, ())
        if entry == ():
            try:
                parsed = keys.parse_key(key)
            except keys.InvalidKeyError:
                entry = None
            else:
                cls = msg.message_class(parsed.topic)
                entry = None if cls is None else (keys.mcap_topic(parsed), cls)
            self._topics[key] = entry
        return entry

    def handle(self, item: tuple[int, str, bytes]) -> None:
        t_ns, key, payload = item
        self.received += 1
        entry = self._route(key)
        if entry is None:
            if self.drops.record("unknown_key"):
                log.warning("not recording %s: not a key of the swarm layout", key)
            return
        topic, cls = entry
        try:
            m = msg.decode(cls, payload, run_id=self.run_id)
        except msg.DecodeError as err:
            if self.drops.record(err):
                log.warning(
                    "not recording a malformed %s (further ones counted): %s", cls.__name__, err
                )
            return
        out = [(topic, m)]
        if cls is msg.Command and m.HasField("telemetry"):
            # The telemetry rides in the command; on file it keeps its own channel, as `swarm
            # sim` writes it (swarm.recording.outputs), and the command goes without it.
            tel = msg.Telemetry()
            tel.CopyFrom(m.telemetry)
            m.ClearField("telemetry")
            where = keys.ParsedKey(self.run_id, keys.Topic.TELEMETRY, m.header.uav_id)
            out.append((keys.mcap_topic(where), tel))
        for channel, message in out:
            self._write(channel, message, t_ns)

    def _write(self, topic: str, m, t_ns: int) -> None:
        self.rec.write(topic, m, log_time_ns=t_ns)
        if isinstance(m, msg.ScenarioInfo):  # what was flown, as a metadata record too
            self.rec.add_metadata(
                "scenario", {"name": m.name, "toml": m.scenario_toml, "seed": str(m.seed)}
            )
        if self.live is not None:
            try:
                self.live.log_message(topic, m)
            except Exception as exc:  # a viewer going away must not stop the recording
                log.warning("live viewer: %s; streaming stopped", exc)
                self.live = None

    def pump(self, timeout_s: float) -> int:
        items = drain(self.inbox, timeout_s)
        for item in items:
            self.handle(item)
        self.rec.maybe_flush()
        return len(items)


def _live(args: argparse.Namespace, run_id: str):
    if not (args.viewer or args.rerun_url):
        return None
    try:
        from swarm.viz import view as viz

        return viz.LiveViz(run_id, spawn=args.viewer, url=args.rerun_url)
    except Exception as exc:
        log.warning("no live Rerun stream: %s", exc)
        return None


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    try:
        run_id = keys.validate_run_id(args.run_id)
    except keys.InvalidKeyError as exc:
        print(f"swarm record: error: {exc}", file=sys.stderr)
        return 2
    out_dir = Path(args.out)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"swarm record: error: --out {out_dir}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    path = out_dir / f"{run_id}.mcap"
    stop = threading.Event()
    previous = {s: signal.signal(s, lambda *_: stop.set()) for s in (signal.SIGINT, signal.SIGTERM)}
    meta = {
        "run_id": run_id,
        "source": "swarm record",
        "connect": ",".join(args.connect),
        "scenario_env": os.environ.get("SWARM_SCENARIO", ""),
    }
    try:
        with Bus(
            mode=getattr(args, "mode", None) or "peer", connect=args.connect,
            listen=args.listen, config_file=args.zenoh_config,
        ) as bus:  # fmt: skip
            if stop.is_set():  # stopped while connecting: nothing to record
                return 0
            # Only now, connected: a recorder that cannot reach the router leaves no file.
            path, part, file = open_part(out_dir, run_id)
            if part:
                print(f"swarm record: {out_dir / (run_id + '.mcap')} exists: recording part "
                      f"{part} of run {run_id} to {path}", flush=True)  # fmt: skip
            meta["part"] = str(part)
            with McapRecorder(path, metadata=meta, file=file) as rec:
                recorder = Recorder(rec, run_id, _live(args, run_id))
                bus.subscribe_direct(keys.run_wildcard(run_id), recorder.on_sample)
                print(f"swarm record: run {run_id} -> {path}", flush=True)
                while not stop.is_set():
                    recorder.pump(0.1)
                bus.close()
                # The session is closed: no callback runs any more; write what is queued.
                while recorder.pump(0.0):
                    pass
                stats = rec.stats
                if recorder.live is not None:
                    recorder.live.close()
    except TransportError as exc:
        print(f"swarm record: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # the recording file: a link at its name, no free name, no room
        print(f"swarm record: error: {exc.strerror or exc}", file=sys.stderr)
        return 2
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    dropped = recorder.drops.as_dict()
    for kind, n in bus.drops.as_dict().items():  # oversized samples, dropped by the transport
        dropped[kind] = dropped.get(kind, 0) + n
    report = {
        "file": str(path),
        "part": part,
        "messages": stats.messages,
        "received": recorder.received,
        "per_topic": stats.per_topic,
        "dropped": dropped,
    }
    print("RECORDED " + json.dumps(report), flush=True)
    return 0
