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
import struct
import subprocess
import sys
import threading
import time
import zlib
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType, TracebackType
from typing import Any, BinaryIO, Final, Literal

import lz4.frame
import numpy as np
import zstandard
from google.protobuf.message import Message
from mcap.data_stream import RecordBuilder
from mcap.opcode import Opcode
from mcap.records import (
    Channel,
    Chunk,
    DataEnd,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)
from mcap.records import Header as McapHeader
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import build_file_descriptor_set

from swarm.recording import foxglove as fp
from swarm.wire import messages as sm

__all__ = [
    "DEFAULT_CHUNK_SIZE",
    "METADATA_NAME",
    "RECORD_HEAD_BYTES",
    "TF_TOPIC",
    "BulkMcapWriter",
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
RECORD_HEAD_BYTES: Final = _MESSAGE_OVERHEAD
"""Bytes of a Message record before its data (`BulkMcapWriter.write_batch`'s heads_reserved)."""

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
    `derive_poses`: also write foxglove poses for Measurement/AgentState (see module doc);
    `file`: a binary file already open for writing at `path` (closed with the recorder).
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
        file: BinaryIO | None = None,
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
        # `file`: opened by the caller at `path` (`swarm record`: a new file, never another's);
        # owned from here on, as one opened here.
        self._file = file if file is not None else open(self.path, "wb")  # noqa: SIM115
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


# --- bulk writing -------------------------------------------------------------------------------

# Packed (unaligned) little-endian layouts of the records built with numpy (MCAP spec).
_MESSAGE_HEAD = np.dtype(
    [("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("seq", "<u4"), ("log", "<u8"), ("pub", "<u8")]
)  # a Message record before its data: _MESSAGE_OVERHEAD bytes
_INDEX_HEAD = np.dtype([("op", "u1"), ("len", "<u8"), ("ch", "<u2"), ("rl", "<u4")])
_INDEX_ENTRY = np.dtype([("log", "<u8"), ("off", "<u8")])
_CHANNEL_OFFSET = np.dtype([("ch", "<u2"), ("off", "<u8")])
assert _MESSAGE_HEAD.itemsize == _MESSAGE_OVERHEAD


def gather_segments(src: np.ndarray, starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """The segments ``src[starts[j] : starts[j] + lengths[j]]`` one after the other, as one
    array (a vectorised ``b"".join``). src : (S,) uint8; starts, lengths : (M,) int."""
    lengths = np.asarray(lengths, dtype=np.int64)
    total = int(lengths.sum())
    if total == 0:
        return np.zeros(0, dtype=np.uint8)
    # int32 indices where they suffice: half the memory and time of int64
    it = np.int32 if max(total, len(src)) < 2**31 else np.int64
    out_start = np.cumsum(lengths) - lengths
    idx = np.repeat((np.asarray(starts, dtype=np.int64) - out_start).astype(it), lengths)
    idx += np.arange(total, dtype=it)
    return src[idx]


class BulkMcapWriter:
    """Writes an MCAP file from messages already serialised, many per call: `swarm sim`'s
    outputs (`swarm.recording.outputs.write_mcap`). A context manager that owns the file.

    The file is laid out as `McapRecorder`'s: a "swarm" metadata record (`default_metadata`
    plus the caller's), protobuf schemas (FileDescriptorSets) and channels inside the chunk
    where they are first used, zstd/lz4 chunks with a MessageIndex per channel after each,
    and a summary (schemas, channels, statistics, chunk and metadata indexes, summary
    offsets) with its CRC. Unlike the recorder it writes no derived poses by itself (the
    caller encodes those as any other message). A chunk is written out after the message that
    brings it to `chunk_size` bytes, as the recorder does. The Message, MessageIndex and
    ChunkIndex records are built with numpy, so a call costs a few array operations per
    chunk whatever the number of messages in it.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        metadata: Mapping[str, str],
        chunk_size: int = DEFAULT_CHUNK_SIZE,
        compression: Literal["zstd", "lz4", "none"] = "zstd",
        zstd_level: int = 3,
    ) -> None:
        if chunk_size <= 0:
            raise ValueError(f"chunk_size must be positive, got {chunk_size}")
        if compression not in _COMPRESSION:
            raise ValueError(f"compression must be one of {sorted(_COMPRESSION)}")
        self.path = Path(path)
        self._chunk_size = chunk_size
        self._compression = "" if compression == "none" else compression
        self._zstd = zstandard.ZstdCompressor(level=zstd_level) if compression == "zstd" else None
        self._schemas: dict[str, int] = {}  # type full name -> schema id
        self._schema_records: list[Schema] = []
        self._channel_records: list[Channel] = []
        self._topics: dict[str, tuple[int, str]] = {}  # topic -> (channel id, type name)
        self._sequence = np.zeros(1, dtype=np.int64)  # next sequence number by channel id
        self._counts = np.zeros(1, dtype=np.int64)  # messages by channel id
        self._time_range: tuple[int, int] | None = None
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[MetadataIndex] = []
        # the open chunk: its non-message records and message batches, in file order
        self._pending: list[np.ndarray] = []
        self._pending_bytes = 0
        self._pending_meta: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # ch, log, off
        self._closed = False
        self._file = open(self.path, "wb")  # noqa: SIM115 - owned by this object, closed in close()
        try:
            self._file.write(MCAP_MAGIC)
            b = RecordBuilder()
            McapHeader(profile="", library=f"swarm/{package_version('swarm')}").write(b)
            self._file.write(b.end())
            md = default_metadata()
            md.update({str(k): str(v) for k, v in metadata.items()})
            self._write_metadata(METADATA_NAME, md)
        except BaseException:
            self._file.close()
            raise

    def __enter__(self) -> BulkMcapWriter:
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

    def channel(self, topic: str, cls: type[Message]) -> int:
        """The channel id of `topic` carrying messages of class `cls`, registered (with its
        schema) in the open chunk on first use. A topic keeps its first type (ValueError)."""
        type_name = cls.DESCRIPTOR.full_name
        entry = self._topics.get(topic)
        if entry is not None:
            if entry[1] != type_name:
                raise ValueError(f"topic {topic!r} carries {entry[1]}, cannot write {type_name}")
            return entry[0]
        b = RecordBuilder()
        schema_id = self._schemas.get(type_name)
        if schema_id is None:
            schema_id = len(self._schemas) + 1
            data = build_file_descriptor_set(cls).SerializeToString()
            schema = Schema(
                id=schema_id, name=type_name, encoding=SchemaEncoding.Protobuf, data=data
            )
            schema.write(b)
            self._schemas[type_name] = schema_id
            self._schema_records.append(schema)
        channel_id = len(self._topics) + 1
        if channel_id > 0xFFFF:
            raise ValueError(f"an MCAP file holds at most 65535 channels ({topic!r})")
        channel = Channel(
            id=channel_id, topic=topic, message_encoding=MessageEncoding.Protobuf,
            metadata={}, schema_id=schema_id,
        )  # fmt: skip
        channel.write(b)
        self._channel_records.append(channel)
        self._topics[topic] = (channel_id, type_name)
        self._add_pending(np.frombuffer(b.end(), dtype=np.uint8))
        return channel_id

    def write_batch(
        self,
        channel_id: np.ndarray,
        log_time_ns: np.ndarray,
        data: np.ndarray | bytes,
        lengths: np.ndarray,
        publish_time_ns: np.ndarray | None = None,
        *,
        heads_reserved: bool = False,
    ) -> None:
        """Messages j = 0..M-1 in file order: `data` (S,) uint8 holds their serialised bytes
        one after the other, `lengths` (M,) how many are each's; `channel_id` (M,) from
        `channel`, `log_time_ns` (M,) and `publish_time_ns` (M,) (default: the log time)
        integer ns in 0..2**63-1. With `heads_reserved`, each message's bytes are preceded by
        RECORD_HEAD_BYTES of room (counted in `lengths`) that this fills with the record's
        head in place, saving a copy of the data. Sequence numbers count per channel from 0,
        as the recorder gives them. Chunks are written out as they fill (see the class)."""
        if self._closed:
            raise RecorderClosedError(f"{self.path} is closed")
        ch = np.asarray(channel_id, dtype=np.int64)
        log = np.asarray(log_time_ns, dtype=np.int64)
        pub = log if publish_time_ns is None else np.asarray(publish_time_ns, dtype=np.int64)
        lengths = np.asarray(lengths, dtype=np.int64)
        data = np.frombuffer(data, dtype=np.uint8) if isinstance(data, bytes) else data
        m = len(ch)
        if heads_reserved and m and int(lengths.min()) < _MESSAGE_OVERHEAD:
            raise ValueError("write_batch: a message shorter than its reserved record head")
        if not (len(log) == len(pub) == len(lengths) == m) or int(lengths.sum()) != len(data):
            raise ValueError("write_batch: channel_id, times and lengths differ in length, or "
                             "lengths do not add up to len(data)")  # fmt: skip
        if m == 0:
            return
        if ch.min() < 1 or ch.max() > len(self._topics):
            raise ValueError("write_batch: a channel id that channel() did not give")
        for name, t in (("log_time_ns", log), ("publish_time_ns", pub)):
            if t.min() < 0:
                raise ValueError(f"{name} must be in 0..2**63-1, got {int(t.min())}")
        n_ch = len(self._topics) + 1
        if len(self._counts) < n_ch:
            grow = n_ch - len(self._counts)
            self._counts = np.concatenate([self._counts, np.zeros(grow, dtype=np.int64)])
            self._sequence = np.concatenate([self._sequence, np.zeros(grow, dtype=np.int64)])
        # sequence = the channel's count so far + the message's rank among its channel's here
        order = np.argsort(ch, kind="stable")
        sorted_ch = ch[order]
        first = np.searchsorted(sorted_ch, sorted_ch, side="left")
        seq = np.empty(m, dtype=np.int64)
        seq[order] = self._sequence[sorted_ch] + (np.arange(m) - first)
        per_ch = np.bincount(ch, minlength=len(self._counts))
        self._sequence = (self._sequence + per_ch) & 0xFFFFFFFF
        self._counts += per_ch
        head = np.empty(m, dtype=_MESSAGE_HEAD)
        head["op"] = int(Opcode.MESSAGE)
        data_len = lengths - _MESSAGE_OVERHEAD if heads_reserved else lengths
        head["len"] = data_len + (_MESSAGE_OVERHEAD - 9)
        head["ch"], head["seq"] = ch, seq & 0xFFFFFFFF
        head["log"], head["pub"] = log, pub
        if heads_reserved:  # the heads into their room
            records = data
            at = np.cumsum(lengths) - lengths
            records[at[:, None] + np.arange(_MESSAGE_OVERHEAD)] = head.view(np.uint8).reshape(
                m, _MESSAGE_OVERHEAD
            )
            rec_len = lengths
        else:  # records = head_j + data_j: one gather from [heads..., data...]
            src = np.concatenate([head.view(np.uint8), data])
            data_start = m * _MESSAGE_OVERHEAD + np.cumsum(lengths) - lengths
            starts = np.empty(2 * m, dtype=np.int64)
            sizes = np.empty(2 * m, dtype=np.int64)
            starts[0::2], sizes[0::2] = np.arange(m) * _MESSAGE_OVERHEAD, _MESSAGE_OVERHEAD
            starts[1::2], sizes[1::2] = data_start, lengths
            records = gather_segments(src, starts, sizes)
            rec_len = lengths + _MESSAGE_OVERHEAD
        lo, hi = int(log.min()), int(log.max())
        tr = self._time_range
        self._time_range = (lo, hi) if tr is None else (min(tr[0], lo), max(tr[1], hi))
        # Into the open chunk up to the message that fills it (as the recorder's rule: a chunk
        # is written out once it holds chunk_size bytes), then into the next.
        end = np.cumsum(rec_len)  # each record's end in `records`
        pos = 0
        while pos < m:
            base = int(end[pos - 1]) if pos else 0
            room = self._chunk_size - self._pending_bytes
            stop = min(int(np.searchsorted(end, base + room, side="left")), m - 1) + 1
            offsets = self._pending_bytes + (end[pos:stop] - rec_len[pos:stop]) - base
            self._pending_meta.append((ch[pos:stop], log[pos:stop], offsets))
            self._add_pending(records[base : int(end[stop - 1])])
            pos = stop
            if self._pending_bytes >= self._chunk_size:
                self._finish_chunk()

    def write_message(
        self, topic: str, message: Message, log_time_ns: int, publish_time_ns: int | None = None
    ) -> None:
        """One protobuf message on `topic` (a `write_batch` of one)."""
        data = message.SerializeToString()
        ch = self.channel(topic, type(message))
        pub = log_time_ns if publish_time_ns is None else publish_time_ns
        self.write_batch(np.array([ch]), np.array([log_time_ns]), data, np.array([len(data)]),
                         np.array([pub]))  # fmt: skip

    def close(self) -> None:
        """Write out the open chunk, the summary and the footer, and close the file;
        idempotent."""
        if self._closed:
            return
        self._closed = True
        try:
            self._finish_chunk()
            b = RecordBuilder()
            DataEnd(data_section_crc=0).write(b)
            self._file.write(b.end())
            self._write_summary()
        finally:
            self._file.close()

    # internals -----------------------------------------------------------------------------

    def _add_pending(self, records: np.ndarray) -> None:
        self._pending.append(records)
        self._pending_bytes += len(records)

    def _write_metadata(self, name: str, data: dict[str, str]) -> None:
        b = RecordBuilder()
        Metadata(name=name, metadata=data).write(b)
        raw = b.end()
        self._metadata_indexes.append(
            MetadataIndex(offset=self._file.tell(), length=len(raw), name=name)
        )
        self._file.write(raw)

    def _finish_chunk(self) -> None:
        if not self._pending_meta:  # no message: the channel records wait for one
            return
        body = np.concatenate(self._pending).tobytes()
        ch = np.concatenate([m[0] for m in self._pending_meta])
        log = np.concatenate([m[1] for m in self._pending_meta])
        off = np.concatenate([m[2] for m in self._pending_meta])
        if self._compression == "zstd":
            packed = self._zstd.compress(body)
        elif self._compression == "lz4":
            packed = lz4.frame.compress(body)
        else:
            packed = body
        start, end = int(log.min()), int(log.max())
        chunk = Chunk(
            message_start_time=start, message_end_time=end, uncompressed_size=len(body),
            uncompressed_crc=zlib.crc32(body), compression=self._compression, data=packed,
        )  # fmt: skip
        b = RecordBuilder()
        chunk.write(b)
        raw = b.end()
        chunk_offset = self._file.tell()
        self._file.write(raw)
        index_offset = chunk_offset + len(raw)
        index, channels, index_at = _message_indexes(ch, log, off)
        self._file.write(index)
        offsets = np.empty(len(channels), dtype=_CHANNEL_OFFSET)
        offsets["ch"], offsets["off"] = channels, index_offset + index_at
        comp = self._compression.encode()
        self._chunk_indexes.append(b"".join([
            struct.pack("<BQQQQQI", Opcode.CHUNK_INDEX,
                        8 * 4 + 4 + offsets.nbytes + 8 + 4 + len(comp) + 16,
                        start, end, chunk_offset, len(raw), offsets.nbytes),
            offsets.tobytes(),
            struct.pack("<QI", len(index), len(comp)), comp,
            struct.pack("<QQ", len(packed), len(body)),
        ]))  # fmt: skip
        self._file.flush()
        self._pending, self._pending_meta, self._pending_bytes = [], [], 0

    def _write_summary(self) -> None:
        summary_start = self._file.tell()
        parts: list[bytes] = []
        groups: list[tuple[Opcode, int, int]] = []
        size = 0

        def group(opcode: Opcode, records: list[bytes]) -> None:
            nonlocal size
            data = b"".join(records)
            groups.append((opcode, summary_start + size, len(data)))
            parts.append(data)
            size += len(data)

        def built(records: Sequence[Any]) -> list[bytes]:
            b = RecordBuilder()
            for r in records:
                r.write(b)
            return [b.end()]

        counts = {int(c): int(n) for c, n in enumerate(self._counts) if n}
        start, end = self._time_range or (0, 0)
        stats = Statistics(
            message_count=int(self._counts.sum()), schema_count=len(self._schema_records),
            channel_count=len(self._channel_records), attachment_count=0,
            metadata_count=len(self._metadata_indexes), chunk_count=len(self._chunk_indexes),
            message_start_time=start, message_end_time=end, channel_message_counts=counts,
        )  # fmt: skip
        group(Opcode.SCHEMA, built(self._schema_records))
        group(Opcode.CHANNEL, built(self._channel_records))
        group(Opcode.STATISTICS, built([stats]))
        group(Opcode.CHUNK_INDEX, self._chunk_indexes)
        group(Opcode.ATTACHMENT_INDEX, [])
        group(Opcode.METADATA_INDEX, built(self._metadata_indexes))
        offsets_start = summary_start + size
        group_offsets = [SummaryOffset(group_opcode=o, group_start=s, group_length=n)
                         for o, s, n in groups]  # fmt: skip
        summary = b"".join(parts) + built(group_offsets)[0]
        footer_head = struct.pack("<BQQQ", Opcode.FOOTER, 20, summary_start, offsets_start)
        crc = zlib.crc32(footer_head, zlib.crc32(summary))
        self._file.write(summary + footer_head + struct.pack("<I", crc) + MCAP_MAGIC)


def _message_indexes(
    ch: np.ndarray, log: np.ndarray, off: np.ndarray
) -> tuple[bytes, np.ndarray, np.ndarray]:
    """The MessageIndex records of a chunk whose messages (file order) are on channels `ch`
    (M,) at log times `log` (M,) and offsets `off` (M,) in the uncompressed chunk: one record
    per channel (ascending id), entries in file order. Returns (the records' bytes, the
    channel ids (U,), each record's offset (U,) in those bytes)."""
    order = np.argsort(ch, kind="stable")
    channels, first, count = np.unique(ch[order], return_index=True, return_counts=True)
    head = np.empty(len(channels), dtype=_INDEX_HEAD)
    head["op"] = int(Opcode.MESSAGE_INDEX)
    head["len"] = 2 + 4 + 16 * count
    head["ch"], head["rl"] = channels, 16 * count
    entry = np.empty(len(ch), dtype=_INDEX_ENTRY)
    entry["log"], entry["off"] = log[order], off[order]
    hsize, esize = _INDEX_HEAD.itemsize, _INDEX_ENTRY.itemsize
    at = np.arange(len(channels)) * hsize + first * esize  # each record's start
    src = np.concatenate([head.view(np.uint8), entry.view(np.uint8)])
    starts = np.empty(2 * len(channels), dtype=np.int64)
    sizes = np.empty(2 * len(channels), dtype=np.int64)
    starts[0::2], sizes[0::2] = np.arange(len(channels)) * hsize, hsize
    starts[1::2], sizes[1::2] = head.nbytes + first * esize, count * esize
    return gather_segments(src, starts, sizes).tobytes(), channels, at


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
