"""Reading MCAP recordings (any file, also one cut short by a crash) and recovering them.

`read_messages` / `read_metadata` / `topic_counts` read a file with or without its footer;
`recover` writes a complete copy of what a truncated file holds (`swarm recover`).
"""

from __future__ import annotations

import io
import os
import struct
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Attachment, Channel, Chunk, Footer, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import breakup_chunk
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

# --- reading ------------------------------------------------------------------------------------


class _Scan:
    """Sequential reader of MCAP records that needs no footer.

    Yields Schema, Channel, Message, Metadata and Attachment records in file order (chunks are
    opened and checked against their CRC) and stops at the first truncated or corrupt record.
    Afterwards: `complete` (footer reached), `good_end` (bytes up to the end of the last intact
    record), `chunks` (intact chunks seen).
    """

    def __init__(self, f: io.BufferedIOBase) -> None:
        self._f = f
        self.complete = False
        self.good_end = 0
        self.chunks = 0

    def records(self) -> Iterator[Any]:
        if self._f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise ValueError("not an MCAP file (bad magic)")
        self.good_end = len(MCAP_MAGIC)
        while True:
            head = self._f.read(9)
            if len(head) < 9:
                return
            opcode, length = struct.unpack("<BQ", head)
            if length > MAX_RECORD_BYTES:
                return
            body = self._f.read(length)
            if len(body) < length:
                return
            try:
                parsed = self._parse(opcode, body)
            except Exception:
                # The tail of a killed writer is arbitrary bytes: whatever fails to parse
                # (short field, CRC mismatch, bad compression frame) ends the readable part.
                return
            self.good_end += 9 + length
            yield from parsed
            if opcode == Opcode.FOOTER:
                if self._f.read(len(MCAP_MAGIC)) == MCAP_MAGIC:
                    self.good_end += len(MCAP_MAGIC)
                    self.complete = True
                return

    def _parse(self, opcode: int, body: bytes) -> list[Any]:
        stream = ReadDataStream(io.BytesIO(body))
        if opcode == Opcode.CHUNK:
            records = breakup_chunk(Chunk.read(stream), validate_crc=True)
            self.chunks += 1
            return records
        if opcode == Opcode.MESSAGE:
            return [McapMessage.read(stream, len(body))]
        if opcode == Opcode.SCHEMA:
            return [Schema.read(stream)]
        if opcode == Opcode.CHANNEL:
            return [Channel.read(stream)]
        if opcode == Opcode.METADATA:
            return [Metadata.read(stream)]
        if opcode == Opcode.ATTACHMENT:
            return [Attachment.read(stream)]
        if opcode == Opcode.FOOTER:
            Footer.read(stream)
        # Header, indexes, statistics, summary offsets, data end: nothing to return.
        return []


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


def read_messages(path: str | os.PathLike[str]) -> Iterator[tuple[str, int, Any]]:
    """Yield (topic, log_time_ns, decoded message) in file order.

    Works on finalised files and on truncated ones without footer (stops at the last complete
    chunk). Protobuf messages of known types come back as `swarm.wire.messages` / foxglove classes,
    other protobuf types as dynamically built classes, non-protobuf payloads as bytes.
    """
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders = _Decoders()
    with open(path, "rb") as f:
        for record in _Scan(f).records():
            if isinstance(record, McapMessage):
                channel = channels.get(record.channel_id)
                if channel is None:
                    raise ValueError(f"{path}: message on unknown channel {record.channel_id}")
                decode = decoders.get(channel, schemas.get(channel.schema_id))
                yield channel.topic, record.log_time, decode(record.data)
            elif isinstance(record, Schema):
                schemas[record.id] = record
            elif isinstance(record, Channel):
                channels[record.id] = record


def read_metadata(path: str | os.PathLike[str]) -> dict[str, dict[str, str]]:
    """All metadata records of a recording (finalised or truncated), by name."""
    out: dict[str, dict[str, str]] = {}
    with open(path, "rb") as f:
        for record in _Scan(f).records():
            if isinstance(record, Metadata):
                out[record.name] = dict(record.metadata)
    return out


def topic_counts(path: str | os.PathLike[str]) -> dict[str, int]:
    """Number of messages per topic (from the summary if finalised, else by scanning)."""
    try:
        with open(path, "rb") as f:
            summary = make_reader(f).get_summary()
    except Exception:
        # No readable footer/summary (truncated file): fall back to a full scan below.
        summary = None
    if summary is not None and summary.statistics is not None:
        counts: dict[str, int] = {}
        for channel_id, n in summary.statistics.channel_message_counts.items():
            topic = summary.channels[channel_id].topic
            counts[topic] = counts.get(topic, 0) + n
        return counts
    counts = {}
    channels: dict[int, str] = {}
    with open(path, "rb") as f:
        for record in _Scan(f).records():
            if isinstance(record, McapMessage):
                topic = channels[record.channel_id]
                counts[topic] = counts.get(topic, 0) + 1
            elif isinstance(record, Channel):
                channels[record.id] = record.topic
    return counts


# --- recovery -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class RecoverReport:
    """Result of `recover`: messages and chunks kept, bytes of the source's unreadable tail,
    and whether the source was already complete (had its footer)."""

    messages: int
    chunks: int
    lost_tail_bytes: int
    source_complete: bool = False


def recover(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    *,
    chunk_size: int = DEFAULT_CHUNK_SIZE,
) -> RecoverReport:
    """Rewrite the readable part of `src` (e.g. a recording whose writer was killed) into a
    finalised MCAP file `dst`: schemas, channels, every message of every intact chunk (times and
    sequence numbers kept), metadata and attachments. `dst` appears atomically (temp + rename).
    """
    src_path, dst_path = Path(src), Path(dst)
    if src_path.resolve() == dst_path.resolve():
        raise ValueError("recover needs a destination different from the source")
    size = src_path.stat().st_size
    tmp = dst_path.with_name(dst_path.name + ".part")
    try:
        scan, messages = _copy_readable(src_path, tmp, chunk_size)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    os.replace(tmp, dst_path)
    return RecoverReport(
        messages=messages,
        chunks=scan.chunks,
        lost_tail_bytes=size - scan.good_end,
        source_complete=scan.complete,
    )


def _copy_readable(src: Path, dst: Path, chunk_size: int) -> tuple[_Scan, int]:
    """Copy every readable record of `src` into a new finalised file `dst`."""
    schemas: dict[int, Schema] = {}
    schema_ids: dict[int, int] = {}  # source schema id -> destination id
    channel_ids: dict[int, int] = {}  # source channel id -> destination id
    messages = 0
    with open(src, "rb") as f, open(dst, "wb") as out:
        scan = _Scan(f)
        writer = Writer(out, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        writer.start(profile="", library=f"swarm/{package_version('swarm')} recover")
        for record in scan.records():
            if isinstance(record, McapMessage):
                new_id = channel_ids.get(record.channel_id)
                if new_id is None:
                    continue  # its channel record was lost: the message cannot be decoded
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
                        schema_ids[sch.id] = writer.register_schema(
                            sch.name, sch.encoding, sch.data
                        )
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
        writer.finish()
    return scan, messages
