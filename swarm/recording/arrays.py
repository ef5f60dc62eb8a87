"""Any MCAP recording read back as per-tick arrays.

`load_recording(path)` reads a recording (finalised or truncated) into per-tick arrays
(`Recording`), indexed by the header's tick and UAV id, NaN where nothing was recorded; and
`recompute_summary` derives the run's metrics from it with `swarm.model.metrics`.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk

from swarm import config as cfg
from swarm.model.metrics import RunSummary, UavMetrics, min_separation, uav_metrics
from swarm.recording.reader import read_messages, read_metadata
from swarm.recording.writer import METADATA_NAME
from swarm.wire import messages as msg

__all__ = ["Recording", "load_recording", "recompute_summary"]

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


def _read_indexed(
    path: Path,
) -> tuple[dict[str, str], list[tuple[str, Any]], dict[str, int]] | None:
    """Fast path for a finalised file: (metadata, [(topic, swarm message)], counts per topic)
    from its summary section and chunk indexes, decoding only the swarm.* channels (the derived
    foxglove poses are skipped). None if the file has no usable summary."""
    try:
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or not summary.chunk_indexes or summary.statistics is None:
                return None
            meta: dict[str, str] = {}
            for record in reader.iter_metadata():
                if record.name == METADATA_NAME:
                    meta = dict(record.metadata)
            decoders: dict[int, tuple[str, Any]] = {}
            for cid, channel in summary.channels.items():
                schema = summary.schemas.get(channel.schema_id)
                cls = _CLASSES_BY_NAME.get(schema.name) if schema is not None else None
                if cls is not None and channel.message_encoding == "protobuf":
                    decoders[cid] = (channel.topic, cls.FromString)
            counts: dict[str, int] = {}
            for cid, n in summary.statistics.channel_message_counts.items():
                topic = summary.channels[cid].topic
                counts[topic] = counts.get(topic, 0) + n
            out: list[tuple[str, Any]] = []
            for index in sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset):
                f.seek(index.chunk_start_offset)
                opcode, length = struct.unpack("<BQ", f.read(9))
                if opcode != Opcode.CHUNK:
                    return None
                chunk = Chunk.read(ReadDataStream(io.BytesIO(f.read(length))))
                data = _decompress(chunk)
                pos, end = 0, len(data)
                while pos < end:
                    op, ln = struct.unpack_from("<BQ", data, pos)
                    pos += 9
                    if op == Opcode.MESSAGE:
                        (cid,) = struct.unpack_from("<H", data, pos)
                        dec = decoders.get(cid)
                        if dec is not None:
                            out.append((dec[0], dec[1](data[pos + 22 : pos + ln])))
                    pos += ln
    except Exception:
        return None
    return meta, out, counts


def _decompress(chunk: Chunk) -> bytes:
    if chunk.compression == "zstd":
        import zstandard

        return zstandard.decompress(chunk.data, chunk.uncompressed_size)
    if chunk.compression == "lz4":
        import lz4.frame

        return lz4.frame.decompress(chunk.data)
    if chunk.compression:
        raise ValueError(f"unsupported chunk compression {chunk.compression!r}")
    return bytes(chunk.data)


def _fill(rows: list[tuple], col: dict[int, int], shape: tuple[int, int]) -> np.ndarray | None:
    """rows (tick, uav id, v1, v2, ...) -> array (K, N, len - 2), NaN where no row."""
    if not rows:
        return None
    a = np.asarray(rows, dtype=float)
    ticks = a[:, 0].astype(np.int64)
    cols = np.fromiter((col[int(u)] for u in a[:, 1]), dtype=np.int64, count=len(a))
    out = np.full((*shape, a.shape[1] - 2), np.nan)
    out[ticks, cols] = a[:, 2:]
    return out


def load_recording(path: str | Path) -> Recording:
    """Read an MCAP recording into a `Recording` (see there)."""
    path = Path(path)
    fast = _read_indexed(path)
    if fast is None:  # truncated (no summary section): sequential scan of what is readable
        meta = read_metadata(path).get("swarm", {})
        messages: Iterable[tuple[str, Any]] = ((t, m) for t, _, m in read_messages(path))
        counts: dict[str, int] | None = {}
    else:
        meta, messages, counts = fast
    meas_rows: list[tuple] = []
    state_rows: list[tuple] = []
    cmd_rows: list[tuple] = []
    tel_rows: list[tuple] = []
    plant_rows: list[tuple] = []
    traces: list[msg.NetworkTrace] = []
    summary = None
    topologies: list[msg.Topology] = []
    scenario_toml = ""
    run_id = meta.get("run_id", "")
    dt = 0.0
    scanned = fast is None
    for topic, m in messages:
        if scanned:
            counts[topic] = counts.get(topic, 0) + 1
        kind = type(m)
        if kind is msg.Measurement:
            h = m.header
            meas_rows.append((h.tick, h.uav_id, m.x_m, m.y_m, m.theta_rad))
            if not dt and h.tick > 0:
                dt = m.sim_time_s / h.tick
        elif kind is msg.Telemetry:
            h, r, e = m.header, m.reference, m.error
            tel_rows.append((
                h.tick, h.uav_id, r.x_m, r.y_m, r.theta_rad, r.v_mps, r.omega_radps,
                e.xe_m, e.ye_m, e.thetae_rad, *m.u, *m.u_c, *m.d_hat, m.solver_status,
                m.solver_iterations, m.solver_residual, m.solve_time_ns, m.step_time_ns, m.mode,
            ))  # fmt: skip
        elif kind is msg.Command:
            cmd_rows.append((m.header.tick, m.header.uav_id, m.v_mps, m.omega_radps))
        elif kind is msg.AgentState:
            h = m.header
            state_rows.append((
                h.tick, h.uav_id, m.x_m, m.y_m, m.theta_rad, m.v_mps, m.omega_radps, m.mode,
            ))  # fmt: skip
        elif kind is msg.PlantState:
            k = m.header.tick
            if not dt and k > 0:
                dt = m.sim_time_s / k
            for t in m.uavs:
                plant_rows.append((
                    k, t.uav_id, t.x_m, t.y_m, t.theta_rad, t.v_applied_mps,
                    t.omega_applied_radps, t.d_v, t.d_omega,
                ))  # fmt: skip
        elif kind is msg.NetworkTrace:
            traces.append(m)
        elif kind is msg.RunSummary:
            summary = m
        elif kind is msg.Topology:
            topologies.append(m)
        elif kind is msg.ScenarioInfo:
            scenario_toml = scenario_toml or m.scenario_toml
        else:
            continue
        if not run_id:
            run_id = m.header.run_id
    per_uav = (meas_rows, state_rows, cmd_rows, tel_rows)
    uav_ids = sorted({int(r[1]) for rows in (*per_uav, plant_rows) for r in rows})
    col = {u: j for j, u in enumerate(uav_ids)}
    n = len(uav_ids)
    k_total = max((r[0] for rows in per_uav for r in rows), default=-1) + 1
    k_plant = max((r[0] for r in plant_rows), default=-1) + 1
    if not k_total:
        k_total = k_plant
    kp = max(k_total, k_plant)

    def get(rows: list[tuple], shape: tuple[int, int], width: int) -> np.ndarray:
        out = _fill(rows, col, shape)
        return np.full((*shape, width), np.nan) if out is None else out

    meas = get(meas_rows, (k_total, n), 3)
    st = get(state_rows, (k_total, n), 6)
    cmd = get(cmd_rows, (k_total, n), 2)
    tel = get(tel_rows, (k_total, n), 20)
    pl = get(plant_rows, (kp, n), 7)
    rec = Recording(
        path=path, run_id=run_id, metadata=meta, uav_ids=uav_ids, dt_s=dt,
        t_s=np.arange(k_total) * dt, meas=meas, pose=pl[..., 0:3], applied=pl[..., 3:5],
        d=pl[..., 5:7], ref=tel[..., 0:5], err=tel[..., 5:8], u=tel[..., 8:10],
        u_c=tel[..., 10:12], d_hat=tel[..., 12:14], cmd=cmd, state=st[..., 0:5],
        state_mode=st[..., 5], status=tel[..., 14], iterations=tel[..., 15],
        residual=tel[..., 16], solve_time_s=tel[..., 17] * 1e-9, step_time_s=tel[..., 18] * 1e-9,
        mode=tel[..., 19], has_tel=~np.isnan(tel[..., 14]), summary=summary,
        topologies=topologies, counts=counts, scenario_toml=scenario_toml,
    )  # fmt: skip
    if traces:
        tr = traces[0]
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


_CLASSES_BY_NAME: Final = {cls.DESCRIPTOR.full_name: cls for cls in msg.MESSAGE_CLASSES}
