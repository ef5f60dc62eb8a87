"""MCAP recording of swarm messages: the writer (reading and recovery: `swarm.recording.reader`).

File layout
- Every message is protobuf with its schema (a FileDescriptorSet) registered once per type, so
  Rerun (`rerun mcap convert`, or opening the .mcap in the viewer) and Foxglove decode every
  channel: `swarm.*` messages by reflection, `foxglove.*` natively.
- For each `Measurement` the recorder also writes the measured pose as `foxglove.PoseInFrame` on
  `/uav/<id>/pose` (Rerun: InstancePoses3D + CoordinateFrame "world") and as
  `foxglove.FrameTransform` world -> uav<id> on `/tf` (Rerun: Transform3D with parent/child
  frames); for each `AgentState` the broadcast pose as PoseInFrame on `/uav/<id>/state_pose`.
- A metadata record named "swarm" holds the caller's metadata (scenario toml, seed, run id, ...)
  plus package versions and the git commit; it is written (and flushed) when the file is opened.

Crash resilience
- Chunks are small (64 KiB by default) and each finished chunk is flushed to the OS at once, also
  after `flush_interval_s` of slow traffic; so after a SIGKILL the file is readable up to its last
  complete chunk. A finalised file (footer, indexes, statistics) is written on `close()`, on
  leaving the `with` block (also by an exception) and, with `install_signal_handlers`, on SIGINT
  and SIGTERM.
- `swarm.recording.reader.read_messages` scans records sequentially (no footer needed) and stops
  at a truncated or corrupt tail; `swarm.recording.reader.recover` rewrites such a file into a
  finalised one.
"""

from __future__ import annotations

import contextlib
import importlib.metadata
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, Final, Literal

from google.protobuf.message import Message
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from swarm.recording import foxglove as fp
from swarm.wire import messages as sm

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "METADATA_NAME",
    "TF_TOPIC",
    "McapRecorder",
    "RecorderClosedError",
    "RecorderStats",
    "close_on_signals",
    "default_metadata",
    "install_signal_handlers",
    "pose_topic",
    "state_pose_topic",
]

DEFAULT_CHUNK_SIZE: Final = 64 * 1024
"""Uncompressed bytes per chunk: at most this much is lost on a SIGKILL."""

METADATA_NAME: Final = "swarm"
"""Name of the metadata record describing the run."""

TF_TOPIC: Final = "/tf"
"""Topic of the world -> uav<id> `foxglove.FrameTransform`s (one per Measurement)."""

MCAP_MAGIC: Final = b"\x89MCAP0\r\n"
# Upper bound for one record; a larger length field is corruption, not data.
MAX_RECORD_BYTES: Final = 1 << 31
# Size of a Message record's fixed part (opcode, length, channel id, sequence, two times).
_MESSAGE_OVERHEAD: Final = 1 + 8 + 2 + 4 + 8 + 8

_COMPRESSION: Final = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
}

# Classes used to decode known schemas (others are built from the file's FileDescriptorSet).
KNOWN_CLASSES: Final[dict[str, type[Message]]] = {
    cls.DESCRIPTOR.full_name: cls
    for cls in (*sm.MESSAGE_CLASSES, sm.PoseInFrame, sm.FrameTransform)
}


def pose_topic(uav_id: int) -> str:
    """Topic of a UAV's measured pose (`foxglove.PoseInFrame`), e.g. `/uav/3/pose`."""
    return f"/uav/{uav_id}/pose"


def state_pose_topic(uav_id: int) -> str:
    """Topic of a UAV's broadcast (AgentState) pose (`foxglove.PoseInFrame`)."""
    return f"/uav/{uav_id}/state_pose"


# --- metadata -----------------------------------------------------------------------------------


def package_version(dist: str) -> str:
    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _git_commit() -> str:
    """Commit of the source tree (SWARM_GIT_COMMIT overrides, e.g. in a container)."""
    env = os.environ.get("SWARM_GIT_COMMIT")
    if env:
        return env
    try:
        out = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return out.stdout.strip() or "unknown"


def default_metadata() -> dict[str, str]:
    """Package versions, git commit, schema version and creation time (unix ns)."""
    return {
        "schema_version": str(sm.SCHEMA_VERSION),
        "git_commit": _git_commit(),
        "created_unix_ns": str(time.time_ns()),
        "python": sys.version.split()[0],
        "swarm": package_version("swarm"),
        "protobuf": package_version("protobuf"),
        "mcap": package_version("mcap"),
        "mcap-protobuf-support": package_version("mcap-protobuf-support"),
        "foxglove-schemas-protobuf": package_version("foxglove-schemas-protobuf"),
    }


# --- writing ------------------------------------------------------------------------------------


class RecorderClosedError(RuntimeError):
    """`write` on a recorder that was closed (e.g. by a signal while callbacks still run)."""


@dataclass(frozen=True)
class RecorderStats:
    """Counters of a recorder.

    `messages`: MCAP messages written (derived poses included); `chunks`: chunks on disk;
    `flushed_messages`: messages inside those chunks, i.e. safe from a SIGKILL;
    `per_topic`: messages per topic.
    """

    messages: int
    chunks: int
    flushed_messages: int
    per_topic: dict[str, int] = field(default_factory=dict)


class McapRecorder:
    """Writes protobuf messages to an MCAP file; a context manager that owns the file.

    Thread-safe: Zenoh callbacks may call `write` concurrently. Use as

        meta = {"scenario_toml": toml, "seed": "7", "run_id": run}
        with McapRecorder(path, metadata=meta) as rec:
            rec.write("/uav/1/measurement", msg, log_time_ns=time.time_ns())

    `chunk_size`: uncompressed bytes per chunk; `flush_interval_s`: a chunk with messages older
    than this is written out at the next `write`/`maybe_flush` (None: size only);
    `derive_poses`: also write foxglove poses for Measurement/AgentState (see module doc).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, str],
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        flush_interval_s: float | None = 1.0,
        derive_poses: bool = True,
        compression: Literal["zstd", "lz4", "none"] = "zstd",
    ) -> None:
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        self.path = Path(path)
        self._chunk_size = chunk_size
        self._flush_interval_ns = None if flush_interval_s is None else int(flush_interval_s * 1e9)
        self._derive_poses = derive_poses
        # RLock + owner: a signal handler running in the thread that holds the lock must not
        # deadlock; it defers the close until the interrupted call is done (see _defer).
        self._lock = threading.RLock()
        self._owner: int | None = None
        self._deferred: Callable[[], None] | None = None
        self._closed = False
        self._schemas: dict[str, int] = {}  # type full name -> schema id
        self._channels: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type name)
        self._sequence: dict[int, int] = {}
        self._per_topic: dict[str, int] = {}
        self._messages = 0
        self._chunks = 0
        self._flushed_messages = 0
        self._pending_bytes = 0
        self._pending_messages = 0
        self._pending_since_ns = 0
        self._file = open(self.path, "wb")  # noqa: SIM115 - owned by this object, closed in close()
        try:
            # The writer's own chunking is disabled (huge chunk_size): chunks are cut here, so
            # each one is flushed to the OS as soon as it is complete and counted exactly.
            self._writer = Writer(
                self._file, chunk_size=1 << 62, compression=_COMPRESSION[compression]
            )
            self._writer.start(profile="", library=f"swarm/{package_version('swarm')}")
            md = default_metadata()
            md.update({str(k): str(v) for k, v in metadata.items()})
            self._writer.add_metadata(METADATA_NAME, md)
            self._writer.flush()
        except BaseException:
            self._file.close()
            raise

    # context manager
    def __enter__(self) -> McapRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def closed(self) -> bool:
        """True once the file is finalised and closed."""
        return self._closed

    @property
    def stats(self) -> RecorderStats:
        """Snapshot of the counters."""
        with self._locked():
            return RecorderStats(
                self._messages, self._chunks, self._flushed_messages, dict(self._per_topic)
            )

    def add_metadata(self, name: str, data: dict[str, str]) -> None:
        """Add a metadata record ``name`` (e.g. the scenario once it is known)."""
        with self._locked():
            if self._closed:
                raise RecorderClosedError(f"{self.path} is closed")
            self._writer.add_metadata(name, {str(k): str(v) for k, v in data.items()})

    def write(
        self,
        topic: str,
        msg: Message,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Record `msg` on `topic` at `log_time_ns` (integer ns, usually receive wall time).

        `publish_time_ns` defaults to the message header's `stamp_ns` (or `log_time_ns` if the
        message has no header or a negative stamp). A topic keeps the type of its first message:
        writing another type on it raises ValueError. Raises RecorderClosedError after close().
        """
        if publish_time_ns is None:
            publish_time_ns = log_time_ns
            header = getattr(msg, "header", None)
            if isinstance(header, sm.Header) and header.stamp_ns >= 0:
                publish_time_ns = header.stamp_ns
        for name, t in (("log_time_ns", log_time_ns), ("publish_time_ns", publish_time_ns)):
            if not 0 <= t < 2**64:
                raise ValueError(f"{name} must be in 0..2**64-1, got {t}")
        with self._locked():
            if self._closed:
                raise RecorderClosedError(f"{self.path} is closed")
            self._write_one(topic, msg, log_time_ns, publish_time_ns)
            if self._derive_poses:
                self._write_poses(msg, log_time_ns, publish_time_ns)
            if self._pending_bytes >= self._chunk_size or self._interval_elapsed():
                self._finish_chunk()

    def maybe_flush(self) -> None:
        """Write out the open chunk if it is older than `flush_interval_s` (call when idle)."""
        with self._locked():
            if not self._closed and self._interval_elapsed():
                self._finish_chunk()

    def flush(self) -> None:
        """Write out the open chunk now (it becomes safe from a SIGKILL)."""
        with self._locked():
            if not self._closed:
                self._finish_chunk()

    def close(self) -> None:
        """Finalise (summary, indexes, footer) and close the file; idempotent."""
        with self._locked():
            if self._closed:
                return
            self._closed = True
            try:
                self._flushed_messages += self._pending_messages
                self._chunks += 1 if self._pending_messages else 0
                self._pending_messages = self._pending_bytes = 0
                self._writer.finish()
            finally:
                self._file.close()

    # internals -----------------------------------------------------------------------------

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        with self._lock:
            outer = self._owner
            self._owner = threading.get_ident()
            try:
                yield
            finally:
                self._owner = outer
        # A signal that arrived while this (main) thread held the lock is handled now that the
        # interrupted call is complete. Only the outermost call of the main thread runs it.
        if (
            self._deferred is not None
            and outer is None
            and threading.current_thread() is threading.main_thread()
        ):
            action, self._deferred = self._deferred, None
            self.close()
            action()

    def _defer(self, action: Callable[[], None]) -> bool:
        """Called by a signal handler: if this thread is inside a recorder call, run `action`
        (after closing) when that call returns, and return True; else return False."""
        if self._owner == threading.get_ident():
            self._deferred = action
            return True
        return False

    def _interval_elapsed(self) -> bool:
        return (
            self._flush_interval_ns is not None
            and self._pending_messages > 0
            and time.monotonic_ns() - self._pending_since_ns >= self._flush_interval_ns
        )

    def _finish_chunk(self) -> None:
        if self._pending_messages == 0:
            return
        # Writer.flush() finalises the chunk (with its message indexes) and flushes the file.
        self._writer.flush()
        self._chunks += 1
        self._flushed_messages += self._pending_messages
        self._pending_messages = 0
        self._pending_bytes = 0

    def _write_one(self, topic: str, msg: Message, log_time_ns: int, publish_time_ns: int) -> None:
        type_name = msg.DESCRIPTOR.full_name
        entry = self._channels.get(topic)
        if entry is None:
            schema_id = self._schemas.get(type_name)
            if schema_id is None:
                fds = build_file_descriptor_set(type(msg))
                data = fds.SerializeToString()
                schema_id = self._writer.register_schema(
                    name=type_name, encoding=SchemaEncoding.Protobuf, data=data
                )
                self._schemas[type_name] = schema_id
                self._pending_bytes += len(data) + len(type_name) + 32
            channel_id = self._writer.register_channel(
                topic=topic, message_encoding=MessageEncoding.Protobuf, schema_id=schema_id
            )
            entry = (channel_id, type_name)
            self._channels[topic] = entry
            self._pending_bytes += len(topic) + 32
        channel_id, channel_type = entry
        if channel_type != type_name:
            raise ValueError(f"topic {topic!r} carries {channel_type}, cannot write {type_name}")
        data = msg.SerializeToString()
        seq = self._sequence.get(channel_id, 0)
        self._sequence[channel_id] = (seq + 1) & 0xFFFFFFFF
        self._writer.add_message(
            channel_id=channel_id,
            log_time=log_time_ns,
            data=data,
            publish_time=publish_time_ns,
            sequence=seq,
        )
        if self._pending_messages == 0:
            self._pending_since_ns = time.monotonic_ns()
        self._pending_messages += 1
        self._pending_bytes += len(data) + _MESSAGE_OVERHEAD
        self._messages += 1
        self._per_topic[topic] = self._per_topic.get(topic, 0) + 1

    def _write_poses(self, msg: Message, log_time_ns: int, publish_time_ns: int) -> None:
        if isinstance(msg, sm.Measurement) and msg.header.uav_id:
            uid, stamp = msg.header.uav_id, msg.header.stamp_ns
            pose = fp.pose_in_frame(msg.x_m, msg.y_m, msg.theta_rad, stamp)
            self._write_one(pose_topic(uid), pose, log_time_ns, publish_time_ns)
            tf = fp.frame_transform(msg.x_m, msg.y_m, msg.theta_rad, stamp, uid)
            self._write_one(TF_TOPIC, tf, log_time_ns, publish_time_ns)
        elif isinstance(msg, sm.AgentState) and msg.header.uav_id:
            uid, stamp = msg.header.uav_id, msg.header.stamp_ns
            pose = fp.pose_in_frame(msg.x_m, msg.y_m, msg.theta_rad, stamp)
            self._write_one(state_pose_topic(uid), pose, log_time_ns, publish_time_ns)


# --- signals ------------------------------------------------------------------------------------


def _chain(signum: int, frame: FrameType | None, previous: Any) -> None:
    """Continue as the handler that was installed before ours would have."""
    if callable(previous):
        previous(signum, frame)
    elif previous == signal.SIG_IGN:
        return
    elif signum == signal.SIGINT:
        raise KeyboardInterrupt
    else:
        # Default action of SIGTERM & co. is to die; exiting by exception instead lets every
        # context manager (Zenoh sessions, ...) close on the way out.
        raise SystemExit(128 + signum)


def install_signal_handlers(
    recorder: McapRecorder,
    signals: Sequence[signal.Signals] = (signal.SIGINT, signal.SIGTERM),
) -> Callable[[], None]:
    """On each of `signals`, finalise `recorder`, then behave as before (KeyboardInterrupt for
    SIGINT, SystemExit(128 + signum) for a default-handled signal, or the previous handler).

    Must be called from the main thread. Returns a function restoring the previous handlers.
    """
    previous: dict[int, Any] = {}

    def handler(signum: int, frame: FrameType | None) -> None:
        def then() -> None:
            _chain(signum, frame, previous.get(signum))

        # Interrupted inside a recorder call: close once that call has returned.
        if recorder._defer(then):
            return
        recorder.close()
        then()

    for sig in signals:
        previous[sig] = signal.signal(sig, handler)

    def restore() -> None:
        for sig, prev in previous.items():
            signal.signal(sig, prev if prev is not None else signal.SIG_DFL)

    return restore


@contextlib.contextmanager
def close_on_signals(
    recorder: McapRecorder,
    signals: Sequence[signal.Signals] = (signal.SIGINT, signal.SIGTERM),
) -> Iterator[McapRecorder]:
    """`install_signal_handlers` for the duration of a `with` block."""
    restore = install_signal_handlers(recorder, signals)
    try:
        yield recorder
    finally:
        restore()
