"""Hostile MCAP recordings: >= 1,000 mutants of a small real recording through the reading path.

Mutants (seeded, reproducible): bit flips (anywhere, and inside a chunk's compressed bytes),
random overwrites, truncations, chunks with valid framing and garbage protobuf, compression
bombs (a chunk declaring a small size and inflating to GiBs, one declaring a huge size, one over
the compression ratio, many small ones over the file's budget), valid protobuf with absurd
ticks and UAV ids, a forged NetworkTrace shape, missing and duplicated schemas, a metadata
scenario too large, files that are not MCAP. Each goes in process through `load_recording`
(and `topic_counts`, `read_messages`, `recover`, `metrics_markdown` for a share of them): the
result is clean (and then the same as the original where the damage cannot be valid data) or the
one documented RecordingError, never another exception; the worker's peak RSS stays < 500 MB.
A few dozen go through the real CLI (`swarm report`, `replay`, `recover`): one line on stderr,
exit 2, no traceback.
"""

from __future__ import annotations

import json
import os
import random
import resource
import struct
import subprocess
import sys
import time
import traceback
import warnings
import zlib
from pathlib import Path

import numpy as np
import pytest

pytestmark = pytest.mark.security

ROOT = Path(__file__).resolve().parents[1]
MUTANTS = 1000
SEED = 20240611
RSS_LIMIT_MB = 500
FIELDS = ("meas", "pose", "err", "u", "cmd", "state", "residual")

# --- MCAP bytes by hand: the mutations must produce exactly the record they mean -----------------


def records(data: bytes) -> list[tuple[int, int, bytes]]:
    """Top-level records of a (trusted) MCAP file: (offset, opcode, raw record bytes)."""
    out, pos = [], 8
    while pos + 9 <= len(data):
        opcode, length = struct.unpack_from("<BQ", data, pos)
        out.append((pos, opcode, data[pos : pos + 9 + length]))
        pos += 9 + length
        if opcode == 0x02:  # footer
            break
    return out


def join(recs: list[bytes]) -> bytes:
    """A file of these records, its footer rewritten to fit them (summary_start,
    summary_offset_start, summary CRC) so that only the mutation is wrong with it."""
    offsets, pos = [], 8
    for r in recs:
        offsets.append(pos)
        pos += len(r)
    ops = [r[0] for r in recs]
    if ops[-1] == 0x02 and 0x0F in ops:  # a footer after a data end record
        first = ops.index(0x0F) + 1
        summary_start = offsets[first] if first < len(recs) - 1 else 0
        summary_offsets = offsets[ops.index(0x0E)] if 0x0E in ops else 0
        prefix = struct.pack("<BQQQ", 0x02, 20, summary_start, summary_offsets)
        crc = zlib.crc32(prefix, zlib.crc32(b"".join(recs[first:-1])))
        recs = [*recs[:-1], prefix + struct.pack("<I", crc)]
    return b"\x89MCAP0\r\n" + b"".join(recs) + b"\x89MCAP0\r\n"


def record(opcode: int, body: bytes) -> bytes:
    return struct.pack("<BQ", opcode, len(body)) + body


def chunk_record(inner: bytes, compressed: bytes, *, size: int | None = None, crc=None) -> bytes:
    """A Chunk record holding `compressed` (zstd) that declares `size` (default len(inner))."""
    size = len(inner) if size is None else size
    crc = zlib.crc32(inner) if crc is None else crc
    body = struct.pack("<QQQI", 0, 10**9, size, crc) + struct.pack("<I", 4) + b"zstd"
    return record(0x06, body + struct.pack("<Q", len(compressed)) + compressed)


def zstd(data: bytes) -> bytes:
    import zstandard

    return zstandard.ZstdCompressor().compress(data)


def rle_bomb(n: int, byte: int = 0) -> bytes:
    """A zstd frame of RLE blocks that inflates to `n` bytes (no content size in its header):
    ~4 bytes per 128 KiB, so a 32 KB frame inflates to 1 GiB without compressing anything."""
    out = bytearray(b"\x28\xb5\x2f\xfd\x00\x38")  # magic, no content size, 128 KiB window
    while n > 0:
        k = min(2**17, n)
        n -= k
        out += ((k << 3) | (1 << 1) | (n == 0)).to_bytes(3, "little") + bytes([byte])
    return bytes(out)


def message_record(channel: int, seq: int, log_ns: int, data: bytes) -> bytes:
    return record(0x05, struct.pack("<HIQQ", channel, seq, log_ns, log_ns) + data)


class Base:
    """The real recording and what the mutations need of it."""

    def __init__(self, path: Path) -> None:
        from mcap.data_stream import RecordBuilder
        from mcap.records import Chunk, Message
        from mcap.stream_reader import StreamReader, breakup_chunk

        self.path, self.data = path, path.read_bytes()
        self.recs = records(self.data)
        self.chunks = [i for i, (_, op, _) in enumerate(self.recs) if op == 0x06]
        self.inner: dict[int, list] = {}  # record index -> the chunk's records
        self.channels: dict[str, int] = {}
        for i in self.chunks:
            with open(path, "rb") as f:
                f.seek(self.recs[i][0])
                rs = StreamReader(f, skip_magic=True, emit_chunks=True).records
                chunk = next(rs)
            assert isinstance(chunk, Chunk)
            self.inner[i] = breakup_chunk(chunk, validate_crc=True)
            for r in self.inner[i]:
                if hasattr(r, "topic"):
                    self.channels[r.topic] = r.id
        self._builder, self._message = RecordBuilder, Message
        self.meta_index = next(i for i, (_, op, _) in enumerate(self.recs) if op == 0x0C)
        self.first_with = {}
        for i in self.chunks:
            for r in self.inner[i]:
                if isinstance(r, Message):
                    self.first_with.setdefault(r.channel_id, i)

    def reencode(self, i: int, transform) -> bytes:
        """The file with chunk i's records replaced by transform(records) (same framing)."""
        inner = transform(list(self.inner[i]))
        b = self._builder()
        for r in inner:
            r.write(b)
        raw = b.end()
        recs = [r for _, _, r in self.recs]
        recs[i] = chunk_record(raw, zstd(raw))
        return join(recs)

    def replace(self, i: int, new: bytes) -> bytes:
        recs = [r for _, _, r in self.recs]
        recs[i] = new
        return join(recs)


def _set_payload(records_: list, channel: int, fn) -> list:
    """Each Message on `channel` with its payload replaced by fn(payload)."""
    out = []
    for r in records_:
        if getattr(r, "channel_id", None) == channel and hasattr(r, "data"):
            r = type(r)(channel_id=r.channel_id, log_time=r.log_time, data=fn(r.data),
                        publish_time=r.publish_time, sequence=r.sequence)  # fmt: skip
        out.append(r)
    return out


def mutants(base: Base, rng: random.Random):
    """(kind, bytes) for the fuzz loop: each kind in turn, its parameters from `rng`."""
    from mcap.records import Channel, Metadata, Schema

    from swarm.wire import messages as msg

    data = base.data
    meas_ch = base.channels["/uav/2/measurement"]
    tel_ch = base.channels["/uav/1/telemetry"]

    def with_header(cls, **h):
        def fn(payload: bytes) -> bytes:
            m = cls.FromString(payload)
            for k, v in h.items():
                setattr(m.header, k, v)
            return m.SerializeToString()

        return fn

    def flip_chunk():
        i = rng.choice(base.chunks)
        off, _, raw = base.recs[i]
        start = off + 9 + 8 + 8 + 8 + 4 + 4 + 4 + 8  # the compressed bytes of the chunk
        b = bytearray(data)
        pos = rng.randrange(start, off + len(raw))
        b[pos] ^= 1 << rng.randrange(8)
        return bytes(b)

    def flip_any():
        b = bytearray(data)
        for _ in range(rng.randint(1, 4)):
            b[rng.randrange(len(b))] ^= 1 << rng.randrange(8)
        return bytes(b)

    def overwrite():
        b = bytearray(data)
        pos = rng.randrange(len(b))
        b[pos : pos + rng.randint(1, 64)] = rng.randbytes(rng.randint(1, 64))
        return bytes(b)

    def truncate():
        return data[: rng.randrange(8, len(data))]

    def garbage_chunk():  # valid framing and CRC, payloads that are no protobuf
        i = base.first_with[meas_ch]
        bad = b"\x07" + rng.randbytes(rng.randint(0, 40))  # field 0: never valid protobuf
        return base.reencode(i, lambda rs: _set_payload(rs, meas_ch, lambda _: bad))

    def random_payload():
        i = base.first_with[tel_ch]
        junk = rng.randbytes(rng.randint(0, 80))
        return base.reencode(i, lambda rs: _set_payload(rs, tel_ch, lambda _: junk))

    def bomb_small_declared():  # declares the real size, inflates to 1-4 GiB
        i = rng.choice(base.chunks)
        return base.replace(i, chunk_record(b"", rle_bomb(rng.randint(1, 4) * 2**30), size=4096))

    def bomb_huge_declared():
        i = rng.choice(base.chunks)
        size = rng.choice((2**40, 2**63, 300 * 2**20))
        return base.replace(i, chunk_record(b"", zstd(b"\0" * 64), size=size, crc=0))

    def bomb_ratio():  # honest about its size, but 200 MiB from 6 KB
        i = rng.choice(base.chunks)
        return base.replace(i, chunk_record(b"", rle_bomb(200 * 2**20), size=200 * 2**20, crc=0))

    def bomb_budget():  # many 1 MiB chunks of one message each: the file's budget runs out
        one = message_record(base.channels["/tf"], 0, 1, bytes(2**20 - 31))  # not decoded
        chunk = chunk_record(one, zstd(one))
        recs = [r for _, _, r in base.recs]
        last = base.chunks[-1] + 1
        return join(recs[:last] + [chunk] * 24 + recs[last:])

    def tick():
        k = rng.choice((5 * 10**8, 2**64 - 1, 2**53 + 1, 10**6))
        i = base.first_with[meas_ch]
        return base.reencode(
            i, lambda rs: _set_payload(rs, meas_ch, with_header(msg.Measurement, tick=k))
        )

    def uav_id():
        i = base.first_with[meas_ch]
        u = rng.choice((2**32 - 1, 0, 4))
        return base.reencode(
            i, lambda rs: _set_payload(rs, meas_ch, with_header(msg.Measurement, uav_id=u))
        )

    def trace():  # a NetworkTrace whose shape does not fit its values, on a channel of its own
        t = msg.new(msg.NetworkTrace, "fuzz", 1, 0, 1, n_iterations=10**9, n_states=10**3)
        t.values.extend([0.5] * rng.randint(0, 8))
        schema = Schema(id=50, name="swarm.NetworkTrace", encoding="protobuf", data=b"")
        channel = Channel(id=50, topic="/uav/1/trace", message_encoding="protobuf", schema_id=50,
                          metadata={})  # fmt: skip
        i = base.first_with[meas_ch]

        def swap(rs):  # one Measurement becomes the trace: the message count stays
            k = next(j for j, r in enumerate(rs) if getattr(r, "channel_id", None) == meas_ch)
            m = rs[k]
            rs[k] = type(m)(channel_id=50, log_time=m.log_time, data=t.SerializeToString(),
                            publish_time=m.publish_time, sequence=m.sequence)  # fmt: skip
            return [schema, channel, *rs]

        return base.reencode(i, swap)

    def schema_missing():
        i = base.chunks[0]
        return base.reencode(i, lambda rs: [r for r in rs if not isinstance(r, Schema)])

    def schema_duplicate():
        b = base._builder()
        Schema(id=1, name="swarm.Other", encoding="protobuf", data=rng.randbytes(16)).write(b)
        recs = [r for _, _, r in base.recs]
        return join([*recs[:1], b.end(), *recs[1:]])

    def channel_duplicate():
        i = base.chunks[0]

        def dup(rs):
            ch = next(r for r in rs if hasattr(r, "topic"))
            twin = type(ch)(id=ch.id, topic=ch.topic + "/x", message_encoding=ch.message_encoding,
                            schema_id=ch.schema_id, metadata={})  # fmt: skip
            return [*rs, twin]

        return base.reencode(i, dup)

    def scenario_huge():
        b = base._builder()
        toml = "[scenario]\nduration_s = 1e6\ndt_s = 0.001\n"
        Metadata(name="swarm", metadata={"scenario_toml": toml, "run_id": "x"}).write(b)
        return base.replace(base.meta_index, b.end())

    def not_mcap():
        return rng.choice((b"", b"\x89MCAP", rng.randbytes(rng.randint(1, 4000))))

    kinds = [flip_chunk, flip_any, overwrite, truncate, garbage_chunk, random_payload,
             bomb_small_declared, bomb_huge_declared, bomb_ratio, bomb_budget, tick, uav_id,
             trace, schema_missing, schema_duplicate, channel_duplicate, scenario_huge,
             not_mcap]  # fmt: skip
    # the costly kinds less often: the cheap ones carry the count
    weights = [12, 12, 8, 8, 3, 3, 1, 2, 1, 1, 3, 2, 1, 1, 1, 1, 1, 2]
    while True:
        kind = rng.choices(kinds, weights)[0]
        out = kind()
        if out is not None:
            yield kind.__name__, out


# Kinds whose mutant can only be rejected (the file is not a valid recording).
ALWAYS_ERROR = {
    "garbage_chunk", "bomb_small_declared", "bomb_huge_declared", "bomb_ratio", "bomb_budget",
    "tick", "trace", "schema_missing", "schema_duplicate", "channel_duplicate", "scenario_huge",
    "not_mcap",
}  # fmt: skip


def _same(rec, base) -> bool:
    return rec.counts == base.counts and all(
        np.array_equal(getattr(rec, f), getattr(base, f), equal_nan=True) for f in FIELDS
    )


def _peak_rss_kib() -> int:
    """This process's own peak RSS [KiB]: VmHWM, not ru_maxrss. Linux carries the parent's
    high-water mark across fork and exec into ru_maxrss, so a worker started by a large pytest
    process would report the parent's peak (717 MB after a full run) as its own. Its own
    reader, not conftest.proc_status_kib: this worker runs as a plain script, without
    conftest's imports (they would count in the peak)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1])
    raise AssertionError("no VmHWM in /proc/self/status")


def fuzz(base_path: Path, work: Path, n: int, seed: int) -> dict:
    """The fuzz loop (run in a worker process: its peak RSS is measured)."""
    from swarm.recording.arrays import RecordingError, load_recording
    from swarm.recording.reader import read_messages, recover, topic_counts
    from swarm.viz.report import metrics_markdown

    rng = random.Random(seed)
    base = Base(base_path)
    original = load_recording(base_path)
    gen = mutants(base, rng)
    verdicts: dict[str, dict[str, int]] = {}
    failures: list[str] = []
    path = work / "mutant.mcap"
    samples: dict[str, list[str]] = {}
    seconds: dict[str, float] = {}
    for i in range(n):
        t0 = time.process_time()
        kind, blob = next(gen)
        path.write_bytes(blob)
        try:
            with warnings.catch_warnings(record=True):
                warnings.simplefilter("always")
                rec = load_recording(path)
                verdict = "incomplete" if rec.incomplete else "clean"
                if i % 5 == 0 and rec.uav_ids and rec.scenario() is not None:
                    metrics_markdown(rec)
                if i % 4 == 0:
                    topic_counts(path)
                    sum(1 for _ in read_messages(path))
                if i % 10 == 0:
                    recover(path, work / "recovered.mcap")
            if kind in ALWAYS_ERROR:
                failures.append(f"#{i} {kind}: accepted ({verdict})")
            elif kind == "flip_chunk" and not _same(rec, original):
                failures.append(f"#{i} {kind}: a damaged chunk read as different data")
            elif kind == "truncate" and not (rec.ticks <= original.ticks):
                failures.append(f"#{i} {kind}: more ticks than the original")
        except RecordingError as exc:
            verdict = "error"
            text = str(exc)
            if "\n" in text or not text.startswith(str(path)):
                failures.append(f"#{i} {kind}: message not one line naming the file: {text!r}")
            if kind == "truncate":
                failures.append(f"#{i} {kind}: a cut file is an error: {text}")
            samples.setdefault(kind, []).append(text.removeprefix(f"{path}: ")[:160])
        except Exception as exc:
            verdict = "unexpected"
            failures.append(f"#{i} {kind}: {type(exc).__name__}: {exc}\n{traceback.format_exc()}")
        verdicts.setdefault(kind, {}).setdefault(verdict, 0)
        verdicts[kind][verdict] += 1
        seconds[kind] = seconds.get(kind, 0.0) + time.process_time() - t0
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return {
        "mutants": n,
        "verdicts": verdicts,
        "failures": failures[:20],
        "n_failures": len(failures),
        "samples": {k: v[:2] for k, v in samples.items()},
        "peak_rss_mb": _peak_rss_kib() / 1024,
        "cpu_s_per_kind": {k: round(v, 2) for k, v in seconds.items()},
        "cpu_s": usage.ru_utime + usage.ru_stime,
    }


# --- the tests ------------------------------------------------------------------------------------


def write_base(path: Path) -> Path:
    """A small real recording through the writer (`McapRecorder`, 2 KiB chunks): 20 ticks of
    3 UAVs of the paper scenario (10 s), every message kind `swarm sim` records, its scenario
    in the metadata. Made with the writer directly, not a simulation: no kernels to build."""
    import math

    from swarm import config
    from swarm.recording.writer import McapRecorder
    from swarm.wire import messages as sm
    from swarm.wire.examples import example

    sc = config.load("paper", ["scenario.duration_s=10"])
    meta = {"run_id": "fuzz", "source": "swarm sim", "scenario": "paper",
            "scenario_toml": sc.source_toml, "overrides": "\n".join(sc.overrides), "seed": "0",
            "solver": "dnn"}  # fmt: skip
    t0, dt_ns, uavs = 10**18, 500_000_000, (1, 2, 3)
    with McapRecorder(path, metadata=meta, chunk_size=2048, flush_interval_s=None) as rec:
        rec.write("/plant/topology", example(sm.Topology, run_id="fuzz"), t0)
        for k in range(sc.ticks + 1):
            t = t0 + k * dt_ns
            plant = sm.new(sm.PlantState, "fuzz", k, k * dt_ns, 0, sim_time_s=0.5 * k)
            for u in uavs:
                th = 0.01 * k * u
                x, y = 10 * math.cos(th) - 20 * u, 10 * math.sin(th)
                plant.uavs.add(uav_id=u, x_m=x, y_m=y, theta_rad=th, v_applied_mps=1.0)
                if k == sc.ticks:
                    continue
                m = sm.new(sm.Measurement, "fuzz", k, k * dt_ns, u, x_m=x, y_m=y, theta_rad=th,
                           sim_time_s=0.5 * k)  # fmt: skip
                rec.write(f"/uav/{u}/measurement", m, t)
                for cls, topic in ((sm.AgentState, "state"), (sm.Command, "command"),
                                   (sm.Telemetry, "telemetry")):  # fmt: skip
                    rec.write(
                        f"/uav/{u}/{topic}", example(cls, run_id="fuzz", tick=k, uav_id=u), t + 1
                    )
            rec.write("/plant/state", plant, t + 2)
        summary = example(sm.RunSummary, run_id="fuzz")
        summary.scenario, summary.ticks = "paper", sc.ticks
        rec.write("/plant/summary", summary, t0 + (sc.ticks + 1) * dt_ns)
    return path


@pytest.fixture(scope="module")
def base_recording(tmp_path_factory) -> Path:
    return write_base(tmp_path_factory.mktemp("fuzz") / "base.mcap")


def test_mutants_give_a_clean_result_or_the_one_error(base_recording, tmp_path):
    out = tmp_path / "result.json"
    run = subprocess.run(
        [sys.executable, __file__, str(base_recording), str(tmp_path), str(MUTANTS), str(SEED),
         str(out)],
        capture_output=True, text=True, timeout=600, cwd=ROOT,
    )  # fmt: skip
    assert run.returncode == 0, run.stderr[-3000:]
    res = json.loads(out.read_text())
    print(
        json.dumps({k: res[k] for k in ("verdicts", "peak_rss_mb", "cpu_s", "samples")}, indent=1)
    )
    assert res["mutants"] >= 1000
    assert res["n_failures"] == 0, "\n".join(res["failures"])
    v = res["verdicts"]
    # Every kind was made, and the loop saw all three outcomes.
    assert len(v) == 18, sorted(v)
    assert sum(k.get("error", 0) for k in v.values()) > 300
    assert sum(k.get("incomplete", 0) for k in v.values()) > 50
    assert v["flip_chunk"].get("error", 0) > 0.9 * sum(v["flip_chunk"].values())
    assert res["peak_rss_mb"] < RSS_LIMIT_MB


# Damage in the payloads only: `swarm recover` copies records without decoding them.
PAYLOAD_KINDS = {"garbage_chunk", "tick", "scenario_huge"}
CLI_KINDS = ("flip_chunk", "garbage_chunk", "bomb_small_declared", "bomb_huge_declared",
             "bomb_ratio", "tick", "schema_missing", "scenario_huge", "not_mcap")  # fmt: skip


def test_the_cli_prints_one_line_and_exits_2(base_recording, tmp_path):
    """Representative mutants through `swarm report`, `replay --save` and `recover`."""
    rng = random.Random(SEED + 1)
    base = Base(base_recording)
    picked: dict[str, bytes] = {}
    for kind, blob in mutants(base, rng):
        if kind in CLI_KINDS and kind not in picked:
            picked[kind] = blob
        if len(picked) == len(CLI_KINDS):
            break
    env = {**os.environ, "RERUN_ANALYTICS": "false"}
    procs = []
    for kind, blob in picked.items():
        path = tmp_path / f"{kind}.mcap"
        path.write_bytes(blob)
        commands = (
            ["report", str(path), "--out", str(tmp_path / f"{kind}-rep")],
            ["replay", str(path), "--save", str(tmp_path / f"{kind}.rrd")],
            ["recover", str(path), "--out", str(tmp_path / f"{kind}-rec.mcap")],
        )
        for cmd in commands:
            p = subprocess.Popen([sys.executable, "-m", "swarm", *cmd], stdout=subprocess.PIPE,
                                 stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)  # fmt: skip
            procs.append((kind, cmd[0], path, p))
            if len(procs) % 4 == 0:  # four at a time
                for *_, q in procs[-4:]:
                    q.wait(timeout=120)
    for kind, cmd, path, p in procs:
        _, err = p.communicate(timeout=120)
        lines = err.strip().splitlines()
        assert "Traceback" not in err, (kind, cmd, err[-2000:])
        if cmd == "recover" and kind in PAYLOAD_KINDS:  # framing intact: copied as it is
            assert p.returncode == 0 and not lines, (kind, cmd, err[-2000:])
            continue
        assert p.returncode == 2, (kind, cmd, err[-2000:])
        assert len(lines) == 1, (kind, cmd, err[-2000:])
        assert lines[0].startswith(f"swarm {cmd}: error: {path}: "), (kind, cmd, lines)
    assert len(procs) == 3 * len(CLI_KINDS)


def test_a_cut_file_warns_and_exits_0(base_recording, tmp_path):
    data = base_recording.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    run = subprocess.run([sys.executable, "-m", "swarm", "recover", str(cut)],
                         capture_output=True, text=True, timeout=120, cwd=ROOT)  # fmt: skip
    assert run.returncode == 0, run.stderr
    from swarm.recording.arrays import load_recording
    from swarm.recording.reader import IncompleteRecordingWarning

    with pytest.warns(
        IncompleteRecordingWarning, match=r"cut short at byte [\d,]+.*read [\d,]+ messages"
    ):
        rec = load_recording(cut)
    assert rec.incomplete and 0 < rec.ticks < 21


if __name__ == "__main__":  # the fuzz worker: BASE WORKDIR N SEED OUT.json
    _base, _work, _n, _seed, _out = sys.argv[1:6]
    Path(_out).write_text(json.dumps(fuzz(Path(_base), Path(_work), int(_n), int(_seed))))
