"""Reading MCAP recordings (any file, also one cut short by a crash) and recovering them.

`read_messages` / `read_metadata` / `topic_counts` read a file with or without its footer;
`recover` writes a complete copy of what a truncated file holds (`swarm recover`).

Every file is read as hostile input (docs: "Hostile recordings"): record lengths are checked
against the file's size, a chunk's declared uncompressed size against :data:`MAX_CHUNK_BYTES`,
against :data:`MAX_COMPRESSION_RATIO` times its compressed size and against the file's
decompression budget *before* it is decompressed (and it is decompressed with that bound as
the output limit), chunk and summary CRCs are checked, schemas and channels must be consistent.
A file cut short (the writer killed: the last record runs past the end, no footer) is read up
to its last intact record and flagged (:class:`IncompleteRecordingWarning`); anything else that
is wrong is a :class:`RecordingError` (a ValueError) whose one-line message names the file, the
byte offset, what is wrong and how much was read before it.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import struct
import sys
import warnings
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

import lz4.frame
import zstandard
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema, Statistics
from mcap.records import Message as McapMessage
from mcap.well_known import MessageEncoding, SchemaEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.decoder import DecoderFactory

from swarm.recording.writer import (
    DEFAULT_CHUNK_SIZE,
    KNOWN_CLASSES,
    MAX_RECORD_BYTES,
    MCAP_MAGIC,
    package_version,
)

__all__ = [
    "MAX_CHUNK_BYTES",
    "MAX_COMPRESSION_RATIO",
    "IncompleteRecordingWarning",
    "RecordingError",
    "cli_reading",
    "read_messages",
    "read_metadata",
    "recover",
    "topic_counts",
]

# --- limits -------------------------------------------------------------------------------------

MAX_CHUNK_BYTES: Final = 256 * 2**20
"""Largest uncompressed chunk read. The writer cuts chunks at 64 KiB (DEFAULT_CHUNK_SIZE) plus
one message; the largest message (a NetworkTrace) is ~350 KB for the paper's scenario."""

MAX_COMPRESSION_RATIO: Final = 100
"""Largest uncompressed/compressed size of a chunk over 1 MiB, and of the whole file's chunks
together (at least DECOMPRESS_FLOOR_BYTES): recordings compress 3-4x (zstd); a chunk that
claims 100x more is a compression bomb, not a recording."""

_RATIO_FREE_BYTES: Final = 2**20  # chunks up to this size may compress any amount
DECOMPRESS_FLOOR_BYTES: Final = 16 * 2**20
"""A file's decompression budget is max(this, MAX_COMPRESSION_RATIO x its size): a small file
of many highly compressed chunks cannot inflate to more."""

_CHUNK_OPCODES: Final = (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE)  # what a chunk may hold
_MESSAGE_FIXED: Final = 2 + 4 + 8 + 8  # channel id, sequence, log time, publish time
_FOOTER_BODY: Final = 8 + 8 + 4


class RecordingError(ValueError):
    """A recording that cannot be read: not MCAP, or corrupt or hostile somewhere before its end.

    The message is one line: ``PATH: WHERE: WHAT; read N of ~M messages (P %) before it``.
    Attributes: `path`, `offset` (byte of the record at fault, None if not one record),
    `reason`, `messages_read`, `messages_expected` (None if unknown).
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        reason: str,
        *,
        offset: int | None = None,
        messages_read: int | None = None,
        messages_expected: int | None = None,
    ) -> None:
        self.path, self.reason, self.offset = Path(path), reason, offset
        self.messages_read, self.messages_expected = messages_read, messages_expected
        text = f"{path}: {reason}"
        if messages_read is not None:
            text += f"; {_how_much(messages_read, messages_expected)} before it"
        super().__init__(text)


class IncompleteRecordingWarning(UserWarning):
    """A recording cut short (no footer: its writer was killed): only a prefix was read."""


def _how_much(read: int, expected: int | None) -> str:
    """How much was read: "read 1,204 of ~3,600 messages (33 %)" ("read 1,204 messages")."""
    if expected is None or expected <= 0:
        return f"read {read:,} messages"
    expected = max(expected, read)
    return f"read {read:,} of ~{expected:,} messages ({100 * read // expected} %)"


class _Corrupt(Exception):
    """Raised inside the scan; turned into a RecordingError with the scan's context."""


class _Cut(Exception):
    """The file ends inside a record: a truncated file, not a corrupt one."""


def _bounded_decompress(compression: str, data: bytes, size: int) -> bytes:
    """`data` decompressed to at most `size` + 1 bytes (the excess shows a lying size field)."""
    if compression == "zstd":
        with zstandard.ZstdDecompressor().stream_reader(data) as r:
            out = r.read(size + 1)
    elif compression == "lz4":
        out = lz4.frame.LZ4FrameDecompressor().decompress(data, max_length=size + 1)
    elif compression == "":
        out = data
    else:
        raise _Corrupt(f"unknown compression {compression[:20]!r}")
    if len(out) != size:
        more = "more" if len(out) > size else f"{len(out):,}"
        raise _Corrupt(f"declares {size:,} uncompressed bytes but decompresses to {more}")
    return out


@contextlib.contextmanager
def cli_reading(prog: str) -> Iterator[None]:
    """For a command that reads a recording (``swarm report`` ...): an
    IncompleteRecordingWarning inside becomes one line ``PROG: warning: ...`` on stderr (other
    warnings are shown as usual)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", IncompleteRecordingWarning)
        try:
            yield
        finally:
            for w in caught:
                if issubclass(w.category, IncompleteRecordingWarning):
                    print(f"{prog}: warning: {w.message}", file=sys.stderr, flush=True)
                else:
                    warnings.showwarning(w.message, w.category, w.filename, w.lineno)


# --- reading ------------------------------------------------------------------------------------


class _Scan:
    """Sequential reader of MCAP records that needs no footer, every field checked.

    `records()` yields Schema, Channel, Message, Metadata and Attachment records in file order
    (chunks opened, bounded and checked against their CRC; every Message's channel known,
    every channel's schema known). It stops quietly where the file is cut short (the writer
    killed: `truncated` says where) and raises RecordingError for anything else that is wrong.
    Afterwards: `complete` (footer reached), `good_end` (bytes up to the end of the last intact
    record), `chunks` (intact chunks), `messages` (messages yielded), `statistics` (the
    summary's, if read). During the scan `offset` is the byte of the record being yielded, for
    :meth:`error`.
    """

    def __init__(self, f: io.BufferedIOBase, path: str | os.PathLike[str]) -> None:
        self._f, self.path = f, path
        self.size = os.fstat(f.fileno()).st_size
        self.complete = False
        self.truncated = ""
        self.good_end = self.offset = 0
        self.what = "record"
        self.chunks = self.messages = 0
        self.statistics: Statistics | None = None
        self.schemas: dict[int, Schema] = {}
        self.channels: dict[int, Channel] = {}
        self._budget = max(DECOMPRESS_FLOOR_BYTES, MAX_COMPRESSION_RATIO * self.size)
        self._summary_start: int | None = None  # the byte after DataEnd
        self._summary_crc = 0
        self._footer: Footer | None = None

    def error(
        self, reason: str, offset: int | None = None, what: str | None = None
    ) -> RecordingError:
        """A RecordingError "WHAT at byte OFFSET: REASON; read ..." (default: the record being
        read) with how much was read before it."""
        offset = self.offset if offset is None else offset
        what = self.what if what is None else what
        return RecordingError(
            self.path,
            f"{what} at byte {offset:,}: {reason}",
            offset=offset,
            messages_read=self.messages,
            messages_expected=self._expected(offset),
        )

    def _expected(self, offset: int) -> int | None:
        """Messages the file should hold: its statistics if its summary reads, else the rate
        of messages per byte read so far, times the file size."""
        if self.statistics is not None:
            return int(self.statistics.message_count)
        try:
            self._f.seek(0)
            summary = make_reader(self._f).get_summary()
            if summary is not None and summary.statistics is not None:
                return int(summary.statistics.message_count)
        except Exception:
            pass  # no readable summary (that is often what is wrong): estimate below
        if self.messages and offset:
            return round(self.messages * self.size / offset)
        return None

    def records(self) -> Iterator[Any]:
        f = self._f
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise RecordingError(self.path, "not an MCAP file (bad magic)")
        self.good_end = pos = len(MCAP_MAGIC)
        # A file that ends with the magic was finalised: a record running past its end is then
        # corruption (a flipped length), not a writer killed mid-record.
        f.seek(-len(MCAP_MAGIC), io.SEEK_END) if self.size >= 2 * len(MCAP_MAGIC) else None
        finalised = self.size >= 2 * len(MCAP_MAGIC) and f.read(len(MCAP_MAGIC)) == MCAP_MAGIC
        f.seek(pos)
        while True:
            self.offset, self.what = pos, "record"
            head = f.read(9)
            if len(head) < 9:
                if finalised:
                    raise self.error("the file ends here, without a footer record")
                self.truncated = f"cut short at byte {pos:,} (no footer)"
                return
            opcode, length = struct.unpack("<BQ", head)
            name = self.what = _record_name(opcode)
            if not (Opcode.HEADER <= opcode <= Opcode.DATA_END or opcode >= 0x80):
                raise self.error(f"invalid opcode 0x{opcode:02x}", what="record")
            left = self.size - pos - 9
            if length > left or length > MAX_RECORD_BYTES:
                if finalised or length > MAX_RECORD_BYTES:
                    raise self.error(f"declares {length:,} bytes, {left:,} are left in the file")
                self.truncated = f"cut short at byte {pos:,}, inside a {name} record (no footer)"
                return
            body = f.read(length)
            try:
                parsed = self._parse(opcode, body)
            except _Corrupt as exc:
                raise self.error(str(exc)) from None
            except RecordingError:
                raise
            except Exception as exc:  # a short field, bad UTF-8: the record is not what it says
                raise self.error(f"does not parse ({type(exc).__name__})") from None
            if self._summary_start is not None and pos >= self._summary_start:
                self._summary_crc = zlib.crc32(head, self._summary_crc)
                self._summary_crc = zlib.crc32(
                    body[:16] if opcode == Opcode.FOOTER else body, self._summary_crc
                )
            pos += 9 + length
            self.good_end = pos
            for record in parsed:
                if isinstance(record, McapMessage):
                    self.messages += 1
                yield record
            if opcode == Opcode.DATA_END:
                self._summary_start = pos
            elif opcode == Opcode.FOOTER:
                self._finish(pos)
                return

    def _finish(self, pos: int) -> None:
        """After the footer record: the summary CRC, the closing magic, nothing after it."""
        footer = self._footer
        assert footer is not None  # _parse read it
        if footer.summary_start and footer.summary_start != self._summary_start:
            raise self.error("summary_start does not point after the data end record")
        if footer.summary_start and footer.summary_crc and self._summary_crc != footer.summary_crc:
            raise self.error("CRC mismatch", footer.summary_start, "summary section")
        magic = self._f.read(len(MCAP_MAGIC))
        if len(magic) < len(MCAP_MAGIC) and MCAP_MAGIC.startswith(magic):
            self.truncated = f"cut short at byte {self.size:,}, inside the closing magic"
            return
        if magic != MCAP_MAGIC:
            raise self.error("no closing magic after the footer", pos, "file end")
        pos += len(MCAP_MAGIC)
        if pos != self.size:
            raise self.error(f"{self.size - pos:,} bytes after the closing magic", pos, "file end")
        self.good_end = pos
        self.complete = True

    def _parse(self, opcode: int, body: bytes) -> list[Any]:
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.CHUNK:
            records = self._open_chunk(Chunk.read(stream))
            self.chunks += 1
            return records
        if opcode == Opcode.MESSAGE:
            return [self._message(body)]
        if opcode == Opcode.SCHEMA:
            return [self._schema(Schema.read(stream))]
        if opcode == Opcode.CHANNEL:
            return [self._channel(Channel.read(stream))]
        if opcode == Opcode.METADATA:
            return [Metadata.read(stream)]
        if opcode == Opcode.ATTACHMENT:
            att = Attachment.read(stream)
            crc = struct.unpack_from("<I", body, len(body) - 4)[0]
            if crc and zlib.crc32(body[:-4]) != crc:
                raise _Corrupt("CRC mismatch")
            return [att]
        if opcode == Opcode.STATISTICS:
            self.statistics = Statistics.read(stream)
        elif opcode == Opcode.FOOTER:
            if len(body) < _FOOTER_BODY:
                raise _Corrupt("too short")
            self._footer = Footer.read(stream)
        # Header, indexes, summary offsets, data end: nothing to return.
        return []

    def _open_chunk(self, chunk: Chunk) -> list[Any]:
        """The records of a chunk: its sizes bounded before anything is decompressed."""
        size, packed = chunk.uncompressed_size, len(chunk.data)
        if size > MAX_CHUNK_BYTES:
            raise _Corrupt(
                f"declares {size:,} uncompressed bytes; the limit is "
                f"{MAX_CHUNK_BYTES:,} (MAX_CHUNK_BYTES)"
            )
        if chunk.compression and size > max(_RATIO_FREE_BYTES, MAX_COMPRESSION_RATIO * packed):
            raise _Corrupt(
                f"declares {size:,} uncompressed bytes from {packed:,}: over "
                f"{MAX_COMPRESSION_RATIO}x, a compression bomb"
            )
        if size > self._budget:
            raise _Corrupt(
                f"its {size:,} bytes exceed the file's decompression budget "
                f"(max({DECOMPRESS_FLOOR_BYTES:,}, {MAX_COMPRESSION_RATIO} x "
                f"{self.size:,} bytes of file))"
            )
        self._budget -= size
        try:
            data = _bounded_decompress(chunk.compression, chunk.data, size)
        except (zstandard.ZstdError, RuntimeError) as exc:  # lz4 raises RuntimeError
            raise _Corrupt(f"{chunk.compression} data does not decompress ({exc})") from None
        if chunk.uncompressed_crc and zlib.crc32(data) != chunk.uncompressed_crc:
            raise _Corrupt("CRC mismatch")
        records: list[Any] = []
        pos, end = 0, len(data)
        while pos < end:
            if end - pos < 9:
                raise _Corrupt(f"a record header cut off at chunk offset {pos:,}")
            opcode, length = struct.unpack_from("<BQ", data, pos)
            if length > end - pos - 9:
                raise _Corrupt(
                    f"record at chunk offset {pos:,} declares {length:,} bytes, "
                    f"{end - pos - 9:,} are left in the chunk"
                )
            if opcode not in _CHUNK_OPCODES:
                raise _Corrupt(
                    f"record opcode 0x{opcode:02x} at chunk offset {pos:,} (a chunk "
                    "holds schemas, channels and messages only)"
                )
            body = data[pos + 9 : pos + 9 + length]
            try:
                if opcode == Opcode.MESSAGE:
                    records.append(self._message(body))
                elif opcode == Opcode.SCHEMA:
                    records.append(self._schema(Schema.read(ReadDataStream(io.BytesIO(body)))))
                else:
                    records.append(self._channel(Channel.read(ReadDataStream(io.BytesIO(body)))))
            except _Corrupt as exc:
                raise _Corrupt(f"{exc} (chunk offset {pos:,})") from None
            except Exception as exc:
                raise _Corrupt(
                    f"{_record_name(opcode)} record at chunk offset {pos:,} does not "
                    f"parse ({type(exc).__name__})"
                ) from None
            pos += 9 + length
        return records

    def _message(self, body: bytes) -> McapMessage:
        if len(body) < _MESSAGE_FIXED:
            raise _Corrupt(f"a message record of {len(body)} bytes (at least {_MESSAGE_FIXED})")
        m = McapMessage.read(ReadDataStream(io.BytesIO(body)), len(body))
        if m.channel_id not in self.channels:
            raise _Corrupt(f"a message on channel {m.channel_id}, which is not in the file")
        return m

    def _schema(self, schema: Schema) -> Schema:
        """A schema, once per id (the summary repeats them: the same contents only)."""
        if schema.id == 0:
            raise _Corrupt("schema id 0 (reserved)")
        old = self.schemas.setdefault(schema.id, schema)
        if (old.name, old.encoding, old.data) != (schema.name, schema.encoding, schema.data):
            raise _Corrupt(f"schema {schema.id} appears twice, with different contents")
        return schema

    def _channel(self, channel: Channel) -> Channel:
        if channel.schema_id and channel.schema_id not in self.schemas:
            raise _Corrupt(
                f"channel {channel.id} ({channel.topic[:60]}) names schema "
                f"{channel.schema_id}, which is not in the file"
            )
        old = self.channels.setdefault(channel.id, channel)
        if (old.topic, old.schema_id, old.message_encoding) != (
            channel.topic,
            channel.schema_id,
            channel.message_encoding,
        ):
            raise _Corrupt(f"channel {channel.id} appears twice, with different contents")
        return channel

    def incomplete(self) -> str:
        """One line saying where the file was cut and how much was read ("" if complete)."""
        if self.complete:
            return ""
        where = self.truncated or "no footer"
        read = f"read {self.messages:,} messages in {self.chunks:,} chunks before it"
        return f"{self.path}: {where}; {read}; `swarm recover` writes a complete copy"

    def warn_if_incomplete(self, stacklevel: int = 3) -> None:
        if not self.complete:
            warnings.warn(self.incomplete(), IncompleteRecordingWarning, stacklevel=stacklevel)


def _record_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name.lower().replace("_", " ")
    except ValueError:
        return f"opcode 0x{opcode:02x}"


class _Decoders:
    """Decoder per channel: our generated classes for known schemas, else reflection."""

    def __init__(self) -> None:
        self._factory = DecoderFactory()
        self._by_channel: dict[int, Callable[[bytes], Any]] = {}

    def get(self, channel: Channel, schema: Schema | None) -> Callable[[bytes], Any]:
        decoder = self._by_channel.get(channel.id)
        if decoder is None:
            if (
                channel.message_encoding != MessageEncoding.Protobuf
                or schema is None
                or schema.encoding != SchemaEncoding.Protobuf
            ):
                decoder = bytes
            elif schema.name in KNOWN_CLASSES:
                decoder = KNOWN_CLASSES[schema.name].FromString
            else:
                decoder = self._factory.decoder_for(channel.message_encoding, schema) or bytes
            self._by_channel[channel.id] = decoder
        return decoder


def _decode(scan: _Scan, decode: Callable[[bytes], Any], record: McapMessage, topic: str) -> Any:
    """One message's payload decoded; a payload that does not decode is a RecordingError."""
    try:
        return decode(record.data)
    except Exception as exc:  # protobuf's DecodeError, or whatever a reflected class raises
        raise scan.error(
            f"the message on {topic[:60]} at log time {record.log_time} does not decode "
            f"({type(exc).__name__})"
        ) from None


def read_messages(path: str | os.PathLike[str]) -> Iterator[tuple[str, int, Any]]:
    """Yield (topic, log_time_ns, decoded message) in file order.

    Works on finalised files and on truncated ones without footer (stops at the last complete
    chunk and warns with IncompleteRecordingWarning). Protobuf messages of known types come
    back as `swarm.wire.messages` / foxglove classes, other protobuf types as dynamically built
    classes, non-protobuf payloads as bytes. Raises RecordingError for a file that is not MCAP
    or is corrupt (see the module doc).
    """
    decoders = _Decoders()
    with open(path, "rb") as f:
        scan = _Scan(f, path)
        for record in scan.records():
            if isinstance(record, McapMessage):
                channel = scan.channels[record.channel_id]
                try:
                    decode = decoders.get(channel, scan.schemas.get(channel.schema_id))
                except Exception as exc:  # a schema that no descriptor can be built from
                    raise scan.error(
                        f"schema {channel.schema_id} of {channel.topic[:60]} does not load "
                        f"({type(exc).__name__})"
                    ) from None
                yield channel.topic, record.log_time, _decode(scan, decode, record, channel.topic)
        scan.warn_if_incomplete()


def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """All metadata records of a recording (finalised or truncated), by name."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        scan = _Scan(f, path)
        for record in scan.records():
            if isinstance(record, Metadata):
                out[record.name] = dict(record.metadata)
    scan.warn_if_incomplete(stacklevel=2)
    return out


def topic_counts(path: str | os.PathLike[str]) -> dict[str, int]:
    """Number of messages per topic, counted by a full scan (a finalised file's statistics
    are checked against the count: a mismatch is a RecordingError)."""
    counts: dict[str, int] = {}
    with open(path, "rb") as f:
        scan = _Scan(f, path)
        for record in scan.records():
            if isinstance(record, McapMessage):
                topic = scan.channels[record.channel_id].topic
                counts[topic] = counts.get(topic, 0) + 1
        check_statistics(scan)
    scan.warn_if_incomplete(stacklevel=2)
    return counts


def check_statistics(scan: _Scan) -> None:
    """A complete file's Statistics record must count the messages the scan found."""
    stats = scan.statistics
    if scan.complete and stats is not None and stats.message_count != scan.messages:
        raise RecordingError(
            scan.path,
            f"the statistics count {stats.message_count:,} messages, the file holds "
            f"{scan.messages:,}",
        )


# --- recovery -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecoverReport:
    """Result of `recover`: messages and chunks kept, bytes of the source's unreadable tail,
    and whether the source was already complete (had its footer)."""

    messages: int
    chunks: int
    lost_tail_bytes: int
    source_complete: bool = False
    corruption: str = ""  # the RecordingError's message if the copy stopped at a corrupt record


def recover(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> RecoverReport:
    """Rewrite the readable part of `src` (e.g. a recording whose writer was killed) into a
    finalised MCAP file `dst`: schemas, channels, every message of every intact chunk (times and
    sequence numbers kept), metadata and attachments. `dst` appears atomically (temp + rename).

    A source that is corrupt somewhere (not only cut short) is copied up to the corrupt record;
    the report's `corruption` then says what is wrong and what was kept. A source that is not
    MCAP at all is a RecordingError (no `dst` is written).
    """
    src_path, dst_path = Path(src), Path(dst)
    if src_path.resolve() == dst_path.resolve():
        raise ValueError("recover needs a destination different from the source")
    size = src_path.stat().st_size
    tmp = dst_path.with_name(dst_path.name + ".part")
    try:
        scan, messages, corruption = _copy_readable(src_path, tmp, chunk_size)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, dst_path)
    return RecoverReport(
        messages=messages,
        chunks=scan.chunks,
        lost_tail_bytes=size - scan.good_end,
        source_complete=scan.complete,
        corruption=corruption,
    )


def _copy_readable(src: Path, dst: Path, chunk_size: int) -> tuple[_Scan, int, str]:
    """Copy every readable record of `src` into a new finalised file `dst`; also returns the
    message of the RecordingError that stopped the copy ("" if none did)."""
    messages = 0
    corruption = ""
    with open(src, "rb") as f, open(dst, "wb") as out:
        scan = _Scan(f, src)
        records = scan.records()
        first = next(records, None)  # not MCAP at all: the RecordingError leaves, no output
        writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="", library=f"swarm/{package_version('swarm')} recover")
        try:
            messages = _copy_records(writer, itertools.chain([first] if first else [], records))
        except RecordingError as exc:
            corruption = str(exc)
        writer.finish()
    return scan, messages, corruption


def _copy_records(writer: Writer, records: Iterator[Any]) -> int:
    """Write `records` (from a _Scan) with `writer`; returns the messages written."""
    schemas: dict[int, Schema] = {}
    schema_ids: dict[int, int] = {}  # source schema id -> destination id
    channel_ids: dict[int, int] = {}  # source channel id -> destination id
    messages = 0
    for record in records:
        if isinstance(record, McapMessage):
            new_id = channel_ids[record.channel_id]  # the scan knows every message's channel
            writer.add_message(
                channel_id=new_id,
                log_time=record.log_time,
                data=record.data,
                publish_time=record.publish_time,
                sequence=record.sequence,
            )
            messages += 1
        elif isinstance(record, Schema):
            # The summary section repeats schemas and channels: register each id once.
            schemas.setdefault(record.id, record)
        elif isinstance(record, Channel):
            if record.id in channel_ids:
                continue
            new_schema = 0
            if record.schema_id in schemas:
                if record.schema_id not in schema_ids:
                    sch = schemas[record.schema_id]
                    schema_ids[sch.id] = writer.register_schema(sch.name, sch.encoding, sch.data)
                new_schema = schema_ids[record.schema_id]
            channel_ids[record.id] = writer.register_channel(
                topic=record.topic,
                message_encoding=record.message_encoding,
                schema_id=new_schema,
                metadata=dict(record.metadata),
            )
        elif isinstance(record, Metadata):
            writer.add_metadata(record.name, dict(record.metadata))
        elif isinstance(record, Attachment):
            writer.add_attachment(
                record.create_time, record.log_time, record.name, record.media_type, record.data
            )
    return messages
