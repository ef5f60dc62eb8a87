"""Any MCAP recording read back as per-tick arrays.

`load_recording(path)` reads a recording (finalised or truncated) into per-tick arrays
(`Recording`), indexed by the header's tick and UAV id, NaN where nothing was recorded; and
`recompute_summary` derives the run's metrics from it with `swarm.model.metrics`.
"""

from __future__ import annotations

import itertools
import os
import pickle
import subprocess
import sys
import tempfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from mcap.reader import make_reader
from mcap.records import Channel, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.well_known import MessageEncoding
from mcap.writer import MCAP0_MAGIC

from swarm import config as cfg
from swarm.model.metrics import RunSummary, UavMetrics, min_separation, uav_metrics
from swarm.recording.writer import MAX_RECORD_BYTES, METADATA_NAME
from swarm.wire import messages as msg

__all__ = ["Recording", "load_recording", "recompute_summary"]

_NOT_RUN = msg.SolverStatus.Value("SOLVER_STATUS_NOT_RUN")


class _UnknownChannel(ValueError):
    """A message whose channel record is not in the file: not a readable recording."""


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

    @property
    def ticks(self) -> int:
        return len(self.t_s)

    def scenario(self) -> cfg.Scenario | None:
        """The run's scenario: the metadata's TOML (`swarm sim`), else the plant's recorded
        ScenarioInfo (`swarm record`), else the shipped scenario named by the RunSummary; None
        if none is available. Without the ScenarioInfo a run flown with ``--set`` overrides was
        measured with the shipped scenario's duration: the recomputed "second half" was the
        wrong ticks (seen: 1.95 m against the plant's 5e-12 m after a rejoin)."""
        text = self.metadata.get("scenario_toml")
        if text:
            overrides = [o for o in self.metadata.get("overrides", "").splitlines() if o]
            return cfg.loads(text, overrides)
        if self.scenario_toml:
            return cfg.loads(self.scenario_toml)
        name = self.metadata.get("scenario") or (self.summary.scenario if self.summary else "")
        if name:
            try:
                return cfg.load(name)
            except Exception:
                return None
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
        return self


# (the "swarm" metadata record, the rows of the swarm.* messages, messages per topic)
_Read = tuple[dict[str, str], _Rows, dict[str, int]]

# A finalised file this large is read by several worker processes, each a stretch of log time
# (docs/design.md#reading-recordings): `mcap`'s reader is pure Python.
PARALLEL_MIN_BYTES = 16 * 2**20


def _read_stretch(path: str, starting_at: int | None, ending_before: int | None) -> _Rows:
    """The swarm.* messages of a finalised file with log time in [starting_at, ending_before)
    (None: unbounded), through `mcap`'s seeking reader and its chunk indexes, in file order."""
    rows = _Rows()
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        decoders = _swarm_decoders(summary.channels, summary.schemas)
        topics = {summary.channels[cid].topic for cid in decoders}
        add = rows.add
        for _, channel, message in reader.iter_messages(
            topics=topics, log_time_order=False, starting_at=starting_at,
            ending_before=ending_before,
        ):  # fmt: skip
            decode = decoders.get(channel.id)
            if decode is not None:
                add(decode(message.data))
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
    """A finalised file through `mcap`'s seeking reader: metadata, the swarm.* messages' rows
    from its chunk indexes, counts per topic from its statistics; ``workers`` processes (default:
    one per core up to 4 for a file over PARALLEL_MIN_BYTES) each read a stretch of log time.
    None if the file has no usable summary (truncated: no footer) or an index does not hold."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            stats = summary.statistics if summary is not None else None
            if summary is None or not summary.chunk_indexes or stats is None:
                return None
            meta: dict[str, str] = {}
            for record in reader.iter_metadata():
                if record.name == METADATA_NAME:
                    meta = dict(record.metadata)
        counts: dict[str, int] = {}
        for cid, n in stats.channel_message_counts.items():
            topic = summary.channels[cid].topic
            counts[topic] = counts.get(topic, 0) + n
        n = _workers(workers, path.stat().st_size)
        if n == 1:
            return meta, _read_stretch(str(path), None, None), counts
        t0, t1 = stats.message_start_time, stats.message_end_time + 1
        edges = [t0 + (t1 - t0) * i // n for i in range(n + 1)]
        parts = _read_in_workers(path, edges)
        rows = parts[0]
        for part in parts[1:]:
            rows.extend(part)
    except Exception:
        # Whatever the seeking read trips on (no footer, a bad index or chunk) is left to the
        # sequential read, which keeps what is readable.
        return None
    return meta, rows, counts


def _read_sequential(path: Path) -> _Read:
    """Any file, also one cut short (no footer, summary or indexes): `mcap`'s non-seeking
    `StreamReader` from the start, chunk CRCs checked, up to the first record that is cut off or
    corrupt (the tail of a killed writer); counts are of the messages read. A file that is not
    MCAP at all is a ValueError."""
    meta: dict[str, str] = {}
    rows = _Rows()
    counts: dict[str, int] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, Any] = {}
    with open(path, "rb") as f:
        if f.read(len(MCAP0_MAGIC)) != MCAP0_MAGIC:
            raise ValueError("not an MCAP file (bad magic)")
        f.seek(0)
        records = StreamReader(f, validate_crcs=True, record_size_limit=MAX_RECORD_BYTES).records
        try:
            for record in records:
                if isinstance(record, McapMessage):
                    channel = channels.get(record.channel_id)
                    if channel is None:
                        raise _UnknownChannel(f"message on unknown channel {record.channel_id}")
                    counts[channel.topic] = counts.get(channel.topic, 0) + 1
                    decode = decoders.get(record.channel_id)
                    if decode is not None:
                        rows.add(decode(record.data))
                elif isinstance(record, Channel):
                    if record.id not in channels:
                        channels[record.id] = record
                        decoders.update(_swarm_decoders({record.id: record}, schemas))
                elif isinstance(record, Schema):
                    schemas.setdefault(record.id, record)
                elif isinstance(record, Metadata) and record.name == METADATA_NAME:
                    meta = dict(record.metadata)
        except _UnknownChannel:
            raise
        except Exception:
            # The tail of a killed writer is arbitrary bytes: whatever fails to read (cut-off
            # record, CRC mismatch, bad compression frame) ends the readable part.
            pass
    return meta, rows.frozen(), counts


def _fill(rows: Any, col: dict[int, int], shape: tuple[int, int], width: int) -> np.ndarray:
    """rows (n, 2 + width) of (tick, uav id, values...) -> (K, N, width), NaN where no row."""
    out = np.full((*shape, width), np.nan)
    if len(rows):
        ticks = rows[:, 0].astype(np.int64)
        cols = np.fromiter((col[int(u)] for u in rows[:, 1]), dtype=np.int64, count=len(rows))
        out[ticks, cols] = rows[:, 2:]
    return out


def load_recording(path: str | Path, *, workers: int | None = None) -> Recording:
    """Read an MCAP recording, finalised or truncated, into a `Recording` (see there).

    workers: processes reading a finalised file (default: one per core, up to 4, for a file
    over PARALLEL_MIN_BYTES; else 1). Raises ValueError for a file that is not MCAP."""
    path = Path(path)
    read = _read_indexed(path, workers)
    if read is None:  # truncated (no summary section): sequential read of what is readable
        read = _read_sequential(path)
    meta, rows, counts = read
    per_uav = [rows.rows[k] for k in ("meas", "state", "cmd", "tel")]
    plant_rows = rows.rows["plant"]
    ids = [r[:, 1] for r in (*per_uav, plant_rows) if len(r)]
    uav_ids = sorted({int(u) for u in np.unique(np.concatenate(ids))}) if ids else []
    col = {u: j for j, u in enumerate(uav_ids)}
    n = len(uav_ids)
    k_total = max((int(r[:, 0].max()) for r in per_uav if len(r)), default=-1) + 1
    k_plant = int(plant_rows[:, 0].max()) + 1 if len(plant_rows) else 0
    if not k_total:
        k_total = k_plant
    kp = max(k_total, k_plant)
    meas = _fill(rows.rows["meas"], col, (k_total, n), 3)
    st = _fill(rows.rows["state"], col, (k_total, n), 6)
    cmd = _fill(rows.rows["cmd"], col, (k_total, n), 2)
    tel = _fill(rows.rows["tel"], col, (k_total, n), 20)
    pl = _fill(plant_rows, col, (kp, n), 7)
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
    )  # fmt: skip
    if rows.traces:
        tr = rows.traces[0]
        rec.trace = np.asarray(tr.values, dtype=float).reshape(tr.n_iterations, tr.n_states)
        rec.trace_tick, rec.trace_uav = tr.header.tick, tr.header.uav_id
    sc = rec.scenario()
    if sc is not None:
        rec.dt_s = sc.scenario.dt_s
        rec.t_s = np.arange(k_total) * rec.dt_s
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
