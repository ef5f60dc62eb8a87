"""Any MCAP recording read back as per-tick arrays.

`load_recording(path)` reads a recording (finalised or truncated) into per-tick arrays
(`Recording`), indexed by the header's tick and UAV id, NaN where nothing was recorded; and
`recompute_summary` derives the run's metrics from it with `swarm.model.metrics`.

A file that is not MCAP, corrupt or hostile is a :class:`~swarm.recording.reader.RecordingError`
(a ValueError, one line: file, byte, what is wrong, how much was read); a file cut short loads
its readable prefix with an :class:`~swarm.recording.reader.IncompleteRecordingWarning`. Ticks
and UAV ids are bounded before any array is sized (:func:`load_recording`).
"""

from __future__ import annotations

import io
import itertools
import os
import pickle
import re
import struct
import subprocess
import sys
import tempfile
import warnings
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.well_known import MessageEncoding

from swarm import config as cfg
from swarm.config.scenario import MEMORY_LIMIT_ENV, format_bytes, memory_limit_bytes
from swarm.model.metrics import RunSummary, UavMetrics, min_separation, uav_metrics
from swarm.recording.reader import (
    IncompleteRecordingWarning,
    RecordingError,
    _decode,
    _Scan,
    check_statistics,
)
from swarm.recording.writer import METADATA_NAME
from swarm.wire import messages as msg

__all__ = [
    "IncompleteRecordingWarning",
    "Recording",
    "RecordingError",
    "load_recording",
    "recompute_summary",
]

CELLS_PER_MESSAGE: Final = 16
"""A recording's (tick, UAV) grid may have at most this many cells per message read (or
MIN_CELLS): a recording holds ~5 messages per UAV and tick, so a grid far sparser than its
messages is a forged tick or id (tick 5e8 in a 6 KB file), not a recording."""
MIN_CELLS: Final = 2**18
_FLOATS_PER_CELL: Final = 3 + 6 + 2 + 20 + 7  # meas, state, cmd, tel, plant (see load_recording)

_NOT_RUN = msg.SolverStatus.Value("SOLVER_STATUS_NOT_RUN")


@dataclass
class Recording:
    """A recording as arrays, shapes (K, N, ...) for ticks 0..K-1 and UAVs `uav_ids` (sorted).

    From Measurement: `meas` (K, N, 3). From PlantState (truth): `pose` (Kp, N, 3) for the
    ticks that have one (Kp = K, or K + 1 for `swarm sim`), `applied`, `d` (Kp, N, 2).
    From Telemetry: `ref` (K, N, 5), `err` (K, N, 3), `u`, `u_c`, `d_hat` (K, N, 2),
    `status`, `iterations`, `residual`, `solve_time_s`, `step_time_s`, `mode` (K, N) float,
    `has_tel` (K, N) bool. From Command: `cmd` (K, N, 2). From AgentState: `state` (K, N, 5)
    [x, y, theta, v, omega], `state_mode` (K, N) its Mode. `trace` (iterations, states) of
    the first NetworkTrace and its `trace_tick` / `trace_uav`; `summary` the RunSummary
    message (or None); `topologies`; `counts` messages per topic; `metadata` the "swarm"
    metadata record.
    """

    path: Path
    run_id: str
    metadata: dict[str, str]
    uav_ids: list[int]
    dt_s: float
    t_s: np.ndarray
    meas: np.ndarray
    pose: np.ndarray
    applied: np.ndarray
    d: np.ndarray
    ref: np.ndarray
    err: np.ndarray
    u: np.ndarray
    u_c: np.ndarray
    d_hat: np.ndarray
    cmd: np.ndarray
    state: np.ndarray
    state_mode: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    solve_time_s: np.ndarray
    step_time_s: np.ndarray
    mode: np.ndarray
    has_tel: np.ndarray
    trace: np.ndarray | None = None
    trace_tick: int | None = None
    trace_uav: int | None = None
    summary: msg.RunSummary | None = None
    topologies: list[msg.Topology] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)
    scenario_toml: str = ""  # the plant's ScenarioInfo: the scenario flown, overrides applied
    incomplete: str = ""  # why only a prefix was read (a file cut short), "" if all of it

    @property
    def ticks(self) -> int:
        return len(self.t_s)

    def scenario(self) -> cfg.Scenario | None:
        """The run's scenario: the metadata's TOML (`swarm sim`), else the plant's recorded
        ScenarioInfo (`swarm record`), else the shipped scenario named by the RunSummary; None
        if none is available. Without the ScenarioInfo a run flown with ``--set`` overrides was
        measured with the shipped scenario's duration: the recomputed "second half" was the
        wrong ticks (seen: 1.95 m against the plant's 5e-12 m after a rejoin)."""
        return _scenario_of(self.metadata, self.scenario_toml, self.summary)


def _scenario_of(
    metadata: dict[str, str], scenario_toml: str, summary: msg.RunSummary | None
) -> cfg.Scenario | None:
    """See :meth:`Recording.scenario`. A shipped scenario is looked up by a plain name only (a
    name in a file is no path to read)."""
    text = metadata.get("scenario_toml")
    if text:
        overrides = [o for o in metadata.get("overrides", "").splitlines() if o]
        return cfg.loads(text, overrides)
    if scenario_toml:
        return cfg.loads(scenario_toml)
    name = metadata.get("scenario") or (summary.scenario if summary else "")
    plain = bool(name) and re.fullmatch(r"[A-Za-z0-9_-]{1,64}", name) is not None
    if plain and (cfg.SCENARIO_DIR / f"{name}.toml").is_file():
        return cfg.load(name)
    return None


def _swarm_decoders(channels: dict[int, Channel], schemas: dict[int, Schema]) -> dict[int, Any]:
    """channel id -> FromString of our generated class, for the swarm.* protobuf channels (the
    derived foxglove poses and anything else are left out)."""
    out: dict[int, Any] = {}
    for cid, channel in channels.items():
        schema = schemas.get(channel.schema_id)
        cls = CLASSES_BY_NAME.get(schema.name) if schema is not None else None
        if cls is not None and channel.message_encoding == MessageEncoding.Protobuf:
            out[cid] = cls.FromString
    return out


class _BadMessage(ValueError):
    """A message that decodes but cannot be a row (the caller names the file and byte)."""


class _Rows:
    """What a pass over a recording's swarm.* messages collects: per message kind, rows
    (tick, uav id, values...), lists while reading and float arrays once :meth:`frozen` (so
    that a worker process returns them cheaply); and the few whole messages kept."""

    KINDS = ("meas", "state", "cmd", "tel", "plant")

    def __init__(self) -> None:
        self.rows: dict[str, Any] = {k: [] for k in self.KINDS}
        self.traces: list[msg.NetworkTrace] = []
        self.summary: msg.RunSummary | None = None
        self.topologies: list[msg.Topology] = []
        self.scenario_toml = ""
        self.run_id = ""
        self.dt_s = 0.0
        self.messages = 0  # messages read (all topics), for the bounds of load_recording

    def add(self, m: Any) -> None:
        """One decoded message, in file order."""
        kind, rows = type(m), self.rows
        if kind is msg.Measurement:
            h = m.header
            rows["meas"].append((h.tick, h.uav_id, m.x_m, m.y_m, m.theta_rad))
            if not self.dt_s and h.tick > 0:
                self.dt_s = m.sim_time_s / h.tick
        elif kind is msg.Telemetry:
            h, r, e = m.header, m.reference, m.error
            if not len(m.u) == len(m.u_c) == len(m.d_hat) == 2:  # the columns of one row
                raise _BadMessage(
                    f"a Telemetry of UAV {h.uav_id} at tick {h.tick} with u, u_c, d_hat of "
                    f"{len(m.u)}, {len(m.u_c)}, {len(m.d_hat)} values (2 each)"
                )
            rows["tel"].append((
                h.tick, h.uav_id, r.x_m, r.y_m, r.theta_rad, r.v_mps, r.omega_radps,
                e.xe_m, e.ye_m, e.thetae_rad, *m.u, *m.u_c, *m.d_hat, m.solver_status,
                m.solver_iterations, m.solver_residual, m.solve_time_ns, m.step_time_ns, m.mode,
            ))  # fmt: skip
        elif kind is msg.Command:
            rows["cmd"].append((m.header.tick, m.header.uav_id, m.v_mps, m.omega_radps))
        elif kind is msg.AgentState:
            h = m.header
            rows["state"].append((
                h.tick, h.uav_id, m.x_m, m.y_m, m.theta_rad, m.v_mps, m.omega_radps, m.mode,
            ))  # fmt: skip
        elif kind is msg.PlantState:
            k = m.header.tick
            if not self.dt_s and k > 0:
                self.dt_s = m.sim_time_s / k
            for t in m.uavs:
                rows["plant"].append((
                    k, t.uav_id, t.x_m, t.y_m, t.theta_rad, t.v_applied_mps,
                    t.omega_applied_radps, t.d_v, t.d_omega,
                ))  # fmt: skip
        elif kind is msg.NetworkTrace:
            self.traces.append(m)
        elif kind is msg.RunSummary:
            self.summary = m
        elif kind is msg.Topology:
            self.topologies.append(m)
        elif kind is msg.ScenarioInfo:
            self.scenario_toml = self.scenario_toml or m.scenario_toml
        else:
            return
        self.run_id = self.run_id or m.header.run_id

    def frozen(self) -> _Rows:
        """The rows as float arrays (n, width); an empty kind stays an empty list."""
        for k, rows in self.rows.items():
            if isinstance(rows, list) and rows:
                self.rows[k] = np.asarray(rows, dtype=float)
        return self

    def extend(self, later: _Rows) -> _Rows:
        """Append what a pass over the next stretch of the file collected."""
        for k in self.KINDS:
            parts = [a for a in (self.rows[k], later.rows[k]) if len(a)]
            self.rows[k] = np.concatenate(parts) if len(parts) == 2 else (parts or [[]])[0]
        self.traces += later.traces
        self.summary = later.summary or self.summary
        self.topologies += later.topologies
        self.scenario_toml = self.scenario_toml or later.scenario_toml
        self.run_id = self.run_id or later.run_id
        self.dt_s = self.dt_s or later.dt_s
        self.messages += later.messages
        return self


# (the "swarm" metadata record, the rows of the swarm.* messages, messages per topic, and why
# only a prefix was read: "" if all of it)
_Read = tuple[dict[str, str], _Rows, dict[str, int], str]

# A finalised file this large is read by several worker processes, each a stretch of log time
# (docs/design.md#reading-recordings): `mcap`'s reader is pure Python.
PARALLEL_MIN_BYTES = 16 * 2**20
_MAX_SUMMARY_BYTES = 64 * 2**20  # a larger summary section is not trusted to seek with


def _indexed_summary(f: Any, path: str) -> tuple[Any, _Scan]:
    """A finalised file's summary (its CRC checked) and a _Scan that knows its schemas and
    channels, for opening the chunks its indexes point at. Raises on anything amiss."""
    size = os.fstat(f.fileno()).st_size
    summary = make_reader(f).get_summary()
    if summary is None or not summary.chunk_indexes or summary.statistics is None:
        raise LookupError("no summary with chunk indexes and statistics")
    f.seek(size - 8 - 20)  # the footer's body: summary_start, summary_offset_start, crc
    summary_start, _, crc = struct.unpack("<QQI", f.read(20))
    if not 0 < summary_start < size or size - summary_start > _MAX_SUMMARY_BYTES:
        raise LookupError("summary section out of range")
    f.seek(summary_start)
    if crc and zlib.crc32(f.read(size - 8 - 4 - summary_start)) != crc:
        raise LookupError("summary CRC mismatch")
    scan = _Scan(f, path)
    for schema in summary.schemas.values():
        scan._schema(schema)
    for channel in summary.channels.values():
        scan._channel(channel)
    return summary, scan


def _read_stretch(path: str, starting_at: int | None, ending_before: int | None) -> _Rows:
    """The swarm.* messages of a finalised file with log time in [starting_at, ending_before)
    (None: unbounded), through its chunk indexes, in file order; every chunk bounded and checked
    as the sequential read does (reader._Scan). `rows.messages`: all messages of the stretch."""
    rows = _Rows()
    with open(path, "rb") as f:
        summary, scan = _indexed_summary(f, path)
        decoders = _swarm_decoders(summary.channels, summary.schemas)
        add = rows.add
        lo = -1 if starting_at is None else starting_at
        hi = 2**64 if ending_before is None else ending_before
        for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
            if index.message_end_time < lo or index.message_start_time >= hi:
                continue
            f.seek(index.chunk_start_offset)
            opcode, length = struct.unpack("<BQ", f.read(9))
            if opcode != Opcode.CHUNK or length + 9 != index.chunk_length:
                raise LookupError(f"no chunk at byte {index.chunk_start_offset}")
            scan.offset, scan.what = index.chunk_start_offset, "chunk"
            chunk = Chunk.read(ReadDataStream(io.BytesIO(f.read(length))))
            for record in scan._open_chunk(chunk):
                if isinstance(record, McapMessage) and lo <= record.log_time < hi:
                    rows.messages += 1
                    decode = decoders.get(record.channel_id)
                    if decode is not None:
                        add(
                            _decode(scan, decode, record, summary.channels[record.channel_id].topic)
                        )
    return rows.frozen()


def _workers(requested: int | None, size_bytes: int) -> int:
    if requested is not None:
        return max(1, int(requested))
    if size_bytes < PARALLEL_MIN_BYTES:
        return 1
    return max(1, min(4, len(os.sched_getaffinity(0))))


def _read_in_workers(path: Path, edges: list[int]) -> list[_Rows]:
    """:func:`_read_stretch` of [edges[i], edges[i + 1]): the first stretch here, each other one
    in a fresh interpreter, all at once. Fresh interpreters, not multiprocessing: a fork would
    copy this process's threads (a Rerun viewer's, Zenoh's), and spawn or forkserver would
    import the caller's main script again."""
    with tempfile.TemporaryDirectory(prefix="swarm-read-") as tmp:
        jobs = []
        for i, (start, end) in enumerate(itertools.pairwise(edges[1:])):
            out = Path(tmp) / f"{i}.pickle"
            cmd = [sys.executable, "-P", "-m", "swarm.recording.arrays", str(path), str(start),
                   str(end), str(out)]  # fmt: skip
            proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
            jobs.append((proc, out))
        parts = [_read_stretch(str(path), edges[0], edges[1])]
        for proc, out in jobs:
            err = proc.communicate()[1]
            if proc.returncode != 0:
                raise RuntimeError(err.decode(errors="replace").strip().splitlines()[-1])
            parts.append(pickle.loads(out.read_bytes()))  # written by our own worker
        return parts


def _read_indexed(path: Path, workers: int | None = None) -> _Read | None:
    """A finalised file through its summary: metadata, the swarm.* messages' rows from its chunk
    indexes, counts per topic from its statistics; ``workers`` processes (default: one per core
    up to 4 for a file over PARALLEL_MIN_BYTES) each read a stretch of log time. None if the
    file has no usable summary (truncated: no footer), its summary CRC or an index does not
    hold, a chunk is corrupt or the messages read are not the statistics' count: the
    sequential read then says what is wrong (or reads what is readable)."""
    try:
        with open(path, "rb") as f:
            summary, _ = _indexed_summary(f, str(path))
            f.seek(0)
            reader = make_reader(f)
            meta: dict[str, str] = {}
            for record in reader.iter_metadata():
                if record.name == METADATA_NAME:
                    meta = dict(record.metadata)
        stats = summary.statistics
        counts: dict[str, int] = {}
        for cid, n in stats.channel_message_counts.items():
            topic = summary.channels[cid].topic
            counts[topic] = counts.get(topic, 0) + n
        n = _workers(workers, path.stat().st_size)
        if n == 1:
            rows = _read_stretch(str(path), None, None)
        else:
            t0, t1 = stats.message_start_time, stats.message_end_time + 1
            edges = [t0 + (t1 - t0) * i // n for i in range(n + 1)]
            parts = _read_in_workers(path, edges)
            rows = parts[0]
            for part in parts[1:]:
                rows.extend(part)
        if rows.messages != stats.message_count or sum(counts.values()) != rows.messages:
            return None
    except Exception:
        # Whatever the seeking read trips on (no footer, a bad index or chunk) is left to the
        # sequential read, which keeps what is readable and names what is wrong.
        return None
    return meta, rows, counts, ""


def _read_sequential(path: Path) -> _Read:
    """Any file, also one cut short (no footer, summary or indexes): every record from the
    start, bounded and checked (`swarm.recording.reader._Scan`), up to the end or to where it
    was cut short; counts are of the messages read. Raises RecordingError for a file that is
    not MCAP or is corrupt."""
    meta: dict[str, str] = {}
    rows = _Rows()
    counts: dict[str, int] = {}
    decoders: dict[int, Any] = {}
    with open(path, "rb") as f:
        scan = _Scan(f, path)
        for record in scan.records():
            if isinstance(record, McapMessage):
                channel = scan.channels[record.channel_id]  # the scan checked it is there
                counts[channel.topic] = counts.get(channel.topic, 0) + 1
                decode = decoders.get(record.channel_id)
                if decode is not None:
                    try:
                        rows.add(_decode(scan, decode, record, channel.topic))
                    except _BadMessage as exc:
                        raise scan.error(str(exc)) from None
            elif isinstance(record, Channel):
                decoders.update(_swarm_decoders({record.id: record}, scan.schemas))
            elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                meta = dict(record.metadata)
        check_statistics(scan)
    rows.messages = scan.messages
    return meta, rows.frozen(), counts, scan.incomplete()


def _fill(rows: Any, col: dict[int, int], shape: tuple[int, int], width: int) -> np.ndarray:
    """rows (n, 2 + width) of (tick, uav id, values...) -> (K, N, width), NaN where no row."""
    out = np.full((*shape, width), np.nan)
    if len(rows):
        ticks = rows[:, 0].astype(np.int64)
        cols = np.fromiter((col[int(u)] for u in rows[:, 1]), dtype=np.int64, count=len(rows))
        out[ticks, cols] = rows[:, 2:]
    return out


def _grid(path: Path, rows: _Rows, sc: cfg.Scenario | None) -> tuple[list[int], int, int]:
    """The UAV ids (sorted), ticks K and plant ticks Kp of the arrays, checked before anything
    is allocated: every tick within the scenario's (0..scenario.ticks: the plant's last state
    is after the last tick), the (tick, UAV) grid at most CELLS_PER_MESSAGE cells per message
    (or MIN_CELLS), and its arrays within swarm.config.scenario.memory_limit_bytes()."""
    per_uav = [rows.rows[k] for k in ("meas", "state", "cmd", "tel")]
    plant_rows = rows.rows["plant"]
    kinds = [r for r in (*per_uav, plant_rows) if len(r)]
    uav_ids = (
        sorted({int(u) for u in np.unique(np.concatenate([r[:, 1] for r in kinds]))})
        if kinds
        else []
    )
    top = max((float(r[:, 0].max()) for r in kinds), default=-1.0)
    if sc is not None and top > sc.ticks:
        raise RecordingError(
            path,
            f"a message at tick {top:.0f}, beyond the scenario's {sc.ticks} ticks "
            f"(scenario.duration_s / scenario.dt_s = {sc.scenario.duration_s:g} / "
            f"{sc.scenario.dt_s:g})",
        )
    k_total = max((float(r[:, 0].max()) for r in per_uav if len(r)), default=-1.0) + 1
    k_plant = float(plant_rows[:, 0].max()) + 1 if len(plant_rows) else 0.0
    k_total = k_total or k_plant
    kp = max(k_total, k_plant)
    n = len(uav_ids)
    cells = kp * n
    allowed = max(MIN_CELLS, CELLS_PER_MESSAGE * max(rows.messages, sum(len(r) for r in kinds)))
    if cells > allowed:
        raise RecordingError(
            path,
            f"ticks 0..{kp - 1:.0f} x {n:,} UAV ids = {cells:.3g} (tick, UAV) cells for "
            f"{rows.messages:,} messages; a recording has at most {allowed:,} "
            f"(CELLS_PER_MESSAGE = {CELLS_PER_MESSAGE} per message): a forged tick or UAV id",
        )
    need = 8 * _FLOATS_PER_CELL * cells
    limit = memory_limit_bytes()
    if need > limit:
        raise RecordingError(
            path,
            f"ticks 0..{kp - 1:.0f} x {n:,} UAVs need ~{format_bytes(need)} of arrays; "
            f"the limit is {format_bytes(limit)} ({MEMORY_LIMIT_ENV} sets it)",
        )
    return uav_ids, int(k_total), int(kp)


def load_recording(path: str | Path, *, workers: int | None = None) -> Recording:
    """Read an MCAP recording, finalised or truncated, into a `Recording` (see there).

    workers: processes reading a finalised file (default: one per core, up to 4, for a file
    over PARALLEL_MIN_BYTES; else 1: one sequential pass that checks every record).

    Raises
    ------
    RecordingError
        (a ValueError) for a file that is not MCAP, is corrupt (a CRC, a record, a payload
        that does not decode, a compression bomb), whose scenario does not load, or whose
        ticks or UAV ids are beyond its scenario's or forged (see :func:`_grid`); the one-line
        message names the file, where and what, and how much was read before it.

    Warns
    -----
    IncompleteRecordingWarning
        for a file cut short (no footer): its readable prefix is loaded, `incomplete` says
        where it was cut and how much was read.
    """
    path = Path(path)
    n = _workers(workers, path.stat().st_size)
    read = _read_indexed(path, n) if n > 1 else None
    if read is None:  # one worker, or the index does not hold: every record in turn
        read = _read_sequential(path)
    meta, rows, counts, incomplete = read
    try:
        sc = _scenario_of(meta, rows.scenario_toml, rows.summary)
    except cfg.ConfigError as exc:
        raise RecordingError(path, f"its scenario does not load: {exc}") from None
    uav_ids, k_total, kp = _grid(path, rows, sc)
    col = {u: j for j, u in enumerate(uav_ids)}
    n = len(uav_ids)
    meas = _fill(rows.rows["meas"], col, (k_total, n), 3)
    st = _fill(rows.rows["state"], col, (k_total, n), 6)
    cmd = _fill(rows.rows["cmd"], col, (k_total, n), 2)
    tel = _fill(rows.rows["tel"], col, (k_total, n), 20)
    pl = _fill(rows.rows["plant"], col, (kp, n), 7)
    dt = rows.dt_s
    rec = Recording(
        path=path, run_id=meta.get("run_id", "") or rows.run_id, metadata=meta, uav_ids=uav_ids,
        dt_s=dt, t_s=np.arange(k_total) * dt, meas=meas, pose=pl[..., 0:3], applied=pl[..., 3:5],
        d=pl[..., 5:7], ref=tel[..., 0:5], err=tel[..., 5:8], u=tel[..., 8:10],
        u_c=tel[..., 10:12], d_hat=tel[..., 12:14], cmd=cmd, state=st[..., 0:5],
        state_mode=st[..., 5], status=tel[..., 14], iterations=tel[..., 15],
        residual=tel[..., 16], solve_time_s=tel[..., 17] * 1e-9, step_time_s=tel[..., 18] * 1e-9,
        mode=tel[..., 19], has_tel=~np.isnan(tel[..., 14]), summary=rows.summary,
        topologies=rows.topologies, counts=counts, scenario_toml=rows.scenario_toml,
        incomplete=incomplete,
    )  # fmt: skip
    if rows.traces:
        tr = rows.traces[0]
        if tr.n_iterations * tr.n_states != len(tr.values):
            raise RecordingError(
                path,
                f"the NetworkTrace of UAV {tr.header.uav_id} at tick {tr.header.tick} holds "
                f"{len(tr.values):,} values for n_iterations x n_states = {tr.n_iterations:,} x "
                f"{tr.n_states:,}",
            )
        rec.trace = np.asarray(tr.values, dtype=float).reshape(tr.n_iterations, tr.n_states)
        rec.trace_tick, rec.trace_uav = tr.header.tick, tr.header.uav_id
    if sc is not None:
        rec.dt_s = sc.scenario.dt_s
        rec.t_s = np.arange(k_total) * rec.dt_s
    if incomplete:
        warnings.warn(incomplete, IncompleteRecordingWarning, stacklevel=2)
    return rec


def recompute_summary(rec: Recording, sc: cfg.Scenario | None = None) -> RunSummary:
    """The run's metrics recomputed from the recording (`swarm.model.metrics`), as the plant and
    `swarm sim` compute them: per UAV over the ticks with Telemetry; the separation over the
    PlantState poses."""
    sc = sc or rec.scenario()
    if sc is None:
        raise ValueError(f"{rec.path}: no scenario in the recording's metadata or summary")
    u_min, u_max = np.asarray(sc.mpc.u_min), np.asarray(sc.mpc.u_max)
    uavs: list[UavMetrics] = []
    for j, uid in enumerate(rec.uav_ids):
        mask = rec.has_tel[:, j]
        if not mask.any():
            continue
        uavs.append(
            uav_metrics(
                uid,
                rec.t_s[mask],
                rec.err[mask, j, :2],
                rec.u[mask, j],
                u_min,
                u_max,
                rec.iterations[mask, j].astype(np.int64),
                rec.solve_time_s[mask, j],
                sc.scenario.duration_s,
                rec.status[mask, j] != _NOT_RUN,
            )
        )
    have = ~np.isnan(rec.pose[:, :, 0]).all(axis=1)
    pos = rec.pose[have, :, :2] if have.any() else rec.meas[:, :, :2]
    return RunSummary(
        scenario=rec.summary.scenario if rec.summary is not None else sc.scenario.name,
        solver=rec.summary.solver if rec.summary is not None else sc.solver.kind,
        ticks=rec.ticks,
        wall_time_s=rec.summary.wall_time_s if rec.summary is not None else 0.0,
        min_separation_m=min_separation(pos) if len(rec.uav_ids) > 1 else float("inf"),
        uavs=uavs,
    )


CLASSES_BY_NAME: Final = {cls.DESCRIPTOR.full_name: cls for cls in msg.MESSAGE_CLASSES}


if __name__ == "__main__":  # a worker of _read_in_workers: PATH STARTING_AT ENDING_BEFORE OUT
    from swarm.recording import arrays  # this file's module by its name, so that _Rows unpickles

    _path, _start, _end, _out = sys.argv[1:5]
    Path(_out).write_bytes(pickle.dumps(arrays._read_stretch(_path, int(_start), int(_end))))
