"""Large fleets: the bulk MCAP path of `swarm sim` and the separation over many UAVs.

The bulk writer (`write_mcap` through `BulkMcapWriter`) is checked against the per-message
path it replaces (`sim_messages` through `McapRecorder`, the protobuf library's own
serialisation and mcap's own writer): the same messages, byte for byte, in the same order, with
the same times and sequence numbers; the file reads with mcap's readers (CRCs checked, the
chunk and message indexes used). `min_separation` over a KD-tree is checked against every
pair compared.
"""

from __future__ import annotations

import dataclasses
import struct

import numpy as np
import pytest
import zstandard
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk, MessageIndex
from mcap.stream_reader import StreamReader

import swarm
from swarm import config
from swarm.model.metrics import min_separation
from swarm.recording import outputs
from swarm.recording.arrays import load_recording
from swarm.recording.outputs import sim_messages, sim_run_id, write_mcap
from swarm.recording.reader import read_metadata
from swarm.recording.writer import BulkMcapWriter, McapRecorder
from swarm.sim import inprocess
from swarm.wire import messages as msg

pytestmark = pytest.mark.slow


def _per_message(res, path):
    """The file as `write_mcap` wrote it before the bulk path: message by message."""
    run_id = sim_run_id(res)
    with McapRecorder(path, metadata={}, flush_interval_s=None) as rec:
        for topic, m in sim_messages(res, run_id):
            rec.write(topic, m, log_time_ns=max(m.header.stamp_ns, 0))
    return path


def _messages(path, **kw):
    with open(path, "rb") as f:
        reader = make_reader(f)
        return [
            (c.topic, m.log_time, m.publish_time, m.sequence, m.data)
            for _, c, m in reader.iter_messages(log_time_order=False, **kw)
        ]


def _same_files(res, tmp_path):
    bulk = write_mcap(res, tmp_path / "bulk.mcap")
    ref = _per_message(res, tmp_path / "ref.mcap")
    got, want = _messages(bulk), _messages(ref)
    assert len(got) == len(want)
    for j, (a, b) in enumerate(zip(got, want, strict=True)):
        assert a == b, f"message {j}: {a[:4]} != {b[:4]}"
    return bulk, ref


@pytest.fixture(scope="module")
def gust20():
    sc = config.load("line-gust", ["fleet.count=20", "scenario.duration_s=30",
                                   "solver.trace_tick=8"])  # fmt: skip
    return inprocess.run(sc)


def test_bulk_mcap_is_the_per_message_recording_byte_for_byte(tmp_path):
    res = inprocess.run(config.load("paper", ["solver.trace_tick=5"]))
    bulk, ref = _same_files(res, tmp_path)
    # the same chunking rule as the recorder (64 KiB for a small fleet)
    stats = []
    for p in (bulk, ref):
        with open(p, "rb") as f:
            stats.append(make_reader(f).get_summary().statistics)
    assert stats[0].chunk_count == stats[1].chunk_count > 4
    assert stats[0].channel_message_counts.keys() == stats[1].channel_message_counts.keys()
    meta = read_metadata(bulk)["swarm"]
    assert meta["source"] == "swarm sim" and meta["scenario"] == "paper" and meta["git_commit"]


def test_batches_split_across_ticks_keep_every_message(gust20, tmp_path, monkeypatch):
    """Batches of 2 ticks, the trace tick the first of a batch, chunks cut inside batches."""
    monkeypatch.setattr(outputs, "_ROWS_PER_BATCH", 40)
    _same_files(gust20, tmp_path)
    # the trace (of tick 8) filed under tick 9: the last tick of a batch
    over = ["fleet.count=20", "scenario.duration_s=30", "solver.trace_tick=9"]
    _same_files(dataclasses.replace(gust20, scenario=config.load("line-gust", over)), tmp_path)


def test_a_faulted_run_keeps_its_fault_counters(tmp_path):
    res = swarm.simulate("paper", faults=["drop:state:p=0.2"])
    _same_files(res, tmp_path)
    kinds = {t for t, *_ in _messages(tmp_path / "bulk.mcap")}
    assert "/faults" in kinds


def test_the_file_reads_with_crcs_indexes_and_time_ranges(gust20, tmp_path):
    path = write_mcap(gust20, tmp_path / "g.mcap", chunk_size=8 * 1024)
    with open(path, "rb") as f:  # every record, chunk CRCs checked, chunks kept whole
        records = list(StreamReader(f, validate_crcs=True, emit_chunks=True).records)
    assert type(records[-1]).__name__ == "Footer"
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary.statistics.chunk_count == len(summary.chunk_indexes) > 10
    every = _messages(path)
    assert summary.statistics.message_count == len(every)
    # a topic and a time range through the chunk indexes
    t0, t1 = 5_000_000_000, 12_000_000_000
    part = _messages(path, topics=["/uav/7/telemetry"], starting_at=t0, ending_before=t1)
    want = [m for m in every if m[0] == "/uav/7/telemetry" and t0 <= m[1] < t1]
    assert part == want and len(want) == 14
    # each MessageIndex entry points at a Message record of its channel and log time
    chunk, checked = None, 0
    for r in records:
        if isinstance(r, Chunk):
            chunk = zstandard.ZstdDecompressor().decompress(r.data, r.uncompressed_size)
            assert len(chunk) == r.uncompressed_size
        elif isinstance(r, MessageIndex):
            for log_time, offset in r.records:
                op, _, channel_id, _, log = struct.unpack_from("<BQHIQ", chunk, offset)
                assert (op, channel_id, log) == (Opcode.MESSAGE, r.channel_id, log_time)
                checked += 1
    assert checked == len(every)
    # the parallel reader (stretches of log time) gives what one pass gives
    one, two = load_recording(path, workers=1), load_recording(path, workers=2)
    np.testing.assert_array_equal(one.err, two.err)
    np.testing.assert_array_equal(one.pose, gust20.pose)


def test_write_batch_refuses_mismatched_arrays(tmp_path):
    with BulkMcapWriter(tmp_path / "x.mcap", metadata={}) as w:
        ch = w.channel("/a", msg.Command)
        with pytest.raises(ValueError, match="lengths"):
            w.write_batch(np.array([ch]), np.array([0]), b"abc", np.array([2]))
        with pytest.raises(ValueError, match="channel id"):
            w.write_batch(np.array([ch + 1]), np.array([0]), b"abc", np.array([3]))
        with pytest.raises(ValueError, match="log_time_ns"):
            w.write_batch(np.array([ch]), np.array([-1]), b"abc", np.array([3]))
        with pytest.raises(ValueError, match="carries"):
            w.channel("/a", msg.Telemetry)


def _all_pairs(positions_m):
    """The separation as computed before the KD-tree: every pair of every tick at once."""
    n = positions_m.shape[1]
    diff = positions_m[:, :, None, :] - positions_m[:, None, :, :]
    d = np.hypot(diff[..., 0], diff[..., 1])
    iu = np.triu_indices(n, 1)
    vals = d[:, iu[0], iu[1]]
    return float(np.nanmin(vals)) if np.isfinite(vals).any() else float("inf")


def test_min_separation_over_a_kd_tree_equals_every_pair():
    rng = np.random.default_rng(3)
    pos = rng.uniform(-500, 500, size=(6, 300, 2))
    pos[2, 17] = np.nan  # an absent UAV
    pos[4, :, 1] = np.nan  # a tick with nobody
    assert min_separation(pos) == _all_pairs(pos)
    # ties and near-ties: a lattice (many equal distances), one pair a hair closer
    g = np.stack(np.meshgrid(np.arange(20.0), np.arange(20.0)), axis=-1).reshape(1, -1, 2) * 7.3
    g[0, 55, 0] += 1e-12
    assert min_separation(g) == _all_pairs(g)
    both = np.concatenate([pos[:, :200], g[:, :200].repeat(6, axis=0)], axis=0)
    assert min_separation(both) == _all_pairs(both)
    # two UAVs at one point
    pos[1, 5] = pos[1, 9]
    assert min_separation(pos) == 0.0 == _all_pairs(pos)
    assert min_separation(np.full((3, 100, 2), np.nan)) == float("inf")
