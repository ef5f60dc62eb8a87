"""Recordings as arrays: `swarm sim`'s outputs, and any MCAP recording read back per tick.

`write_outputs(res, out_dir)` writes `<run>.npz` (`SimResult.save_npz`) and `<run>.mcap`. The
MCAP is built from the same message types the processes publish (Measurement, AgentState,
Command, Telemetry per UAV and tick, PlantState per tick, Topology at the start, NetworkTrace of
the solver's trace tick, RunSummary at the end) through the same writer as `swarm record`
(`swarm.recording.McapRecorder`), so `swarm replay` / `swarm report` / Rerun / Foxglove read
both alike. One addition: the sim also writes the PlantState of tick K (the pose after the last
step, inputs zero), so the recording holds all K + 1 poses of `SimResult.pose`.

`load_recording(path)` reads a recording (finalised or truncated) into per-tick arrays
(`Recording`), indexed by the header's tick and UAV id, NaN where nothing was recorded; and
`recompute_summary` derives the run's metrics from it with `swarm.metrics`.

No rerun or matplotlib import here.
"""

from __future__ import annotations

import io
import re
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Final

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.records import Chunk

from swarm import config as cfg
from swarm import keys
from swarm import messages as msg
from swarm.faults import parse_rule
from swarm.metrics import RunSummary, UavMetrics, min_separation, uav_metrics
from swarm.qp import QPStatus
from swarm.recording import METADATA_NAME, McapRecorder
from swarm.recording_read import read_messages, read_metadata

__all__ = [
    "Recording",
    "load_recording",
    "recompute_summary",
    "sim_messages",
    "sim_run_id",
    "write_mcap",
    "write_outputs",
]

# swarm.qp status values -> wire enum, as the agent maps them.
_STATUS = {s.value: msg.SOLVER_STATUS_BY_NAME[s.name] for s in QPStatus}
_NOT_RUN = msg.SolverStatus.Value("SOLVER_STATUS_NOT_RUN")
_NUMERICAL_ERROR = msg.SolverStatus.Value("SOLVER_STATUS_NUMERICAL_ERROR")


def sim_run_id(res) -> str:
    """Run id of a `swarm sim` run: `sim-<scenario name>` (sanitised to the key rules)."""
    name = re.sub(r"[^A-Za-z0-9_.\-]", "_", res.scenario.scenario.name)[:60] or "run"
    return keys.validate_run_id(f"sim-{name}")


def _topic(run_id: str, key: str) -> str:
    return keys.mcap_topic(keys.parse_key(key))


def sim_messages(res, run_id: str) -> Iterator[tuple[str, msg.Message]]:
    """(MCAP topic, message) of a SimResult, in the order the processes publish them."""
    sc = res.scenario
    dt = sc.scenario.dt_s
    ids = list(res.uav_ids)
    n_ticks = len(res.t_s)

    def stamp(k: int) -> int:
        return round(k * dt * 1e9)

    topo = msg.new(msg.Topology, run_id, 0, 0, reason="start")
    for i, u in enumerate(ids):
        topo.links.add(uav_id=u, predecessor_id=ids[i - 1] if i else 0)
    topo.joined.extend(ids)
    yield _topic(run_id, keys.topology_key(run_id)), topo
    normal, approach = msg.Mode.Value("MODE_NORMAL"), msg.Mode.Value("MODE_APPROACH")
    for k in range(n_ticks):
        s = stamp(k)
        for i, u in enumerate(ids):
            x, y, th = (float(v) for v in res.pose[k, i])
            m = msg.new(
                msg.Measurement, run_id, k, s, u, x_m=x, y_m=y, theta_rad=th, sim_time_s=k * dt
            )
            yield _topic(run_id, keys.measurement_key(run_id, u)), m
        for i, u in enumerate(ids):
            x, y, th = (float(v) for v in res.pose[k, i])
            v, w = (float(c) for c in res.cmd[k, i])
            pred = ids[i - 1] if i else 0
            mode = approach if int(res.status[k, i]) == QPStatus.NOT_RUN.value else normal
            st = msg.new(
                msg.AgentState, run_id, k, s, u, x_m=x, y_m=y, theta_rad=th, v_mps=v,
                omega_radps=w, predecessor_id=pred, mode=mode,
            )  # fmt: skip
            yield _topic(run_id, keys.state_key(run_id, u)), st
            cmd = msg.new(msg.Command, run_id, k, s, u, v_mps=v, omega_radps=w)
            yield _topic(run_id, keys.command_key(run_id, u)), cmd
            t = msg.new(
                msg.Telemetry, run_id, k, s, u,
                solver_status=_STATUS.get(int(res.status[k, i]), _NUMERICAL_ERROR),
                solver_iterations=int(res.iterations[k, i]),
                solver_residual=float(res.residual[k, i]),
                solve_time_ns=int(res.solve_time_s[k, i] * 1e9),
                step_time_ns=int(res.step_time_s[k, i] * 1e9), mode=mode,
            )  # fmt: skip
            r = res.ref[k, i]
            t.reference.x_m, t.reference.y_m, t.reference.theta_rad = r[0], r[1], r[2]
            t.reference.v_mps, t.reference.omega_radps = r[3], r[4]
            e = res.err[k, i]
            t.error.xe_m, t.error.ye_m, t.error.thetae_rad = e[0], e[1], e[2]
            t.u.extend(res.u[k, i].tolist())
            t.u_c.extend(res.u_c[k, i].tolist())
            t.d_hat.extend(res.d_hat[k, i].tolist())
            yield _topic(run_id, keys.telemetry_key(run_id, u)), t
        if res.trace is not None and k == sc.solver.trace_tick and ids:
            tr = np.asarray(res.trace, dtype=float)
            tr = tr.reshape(tr.shape[0], -1)
            nt = msg.new(
                msg.NetworkTrace, run_id, k, s, ids[0],
                n_iterations=tr.shape[0], n_states=tr.shape[1],
            )  # fmt: skip
            nt.values.extend(tr.ravel().tolist())
            yield _topic(run_id, keys.trace_key(run_id, ids[0])), nt
        yield _topic(run_id, keys.plant_state_key(run_id)), _plant_state(res, run_id, k, s)
    # The pose after the last step (see module doc).
    yield (
        _topic(run_id, keys.plant_state_key(run_id)),
        _plant_state(res, run_id, n_ticks, stamp(n_ticks)),
    )
    faults = getattr(res, "faults", None)
    if faults is not None:  # each injector's final counters, as the processes publish them
        for inj in faults.injectors:
            fc = msg.new(msg.FaultCounters, run_id, n_ticks, stamp(n_ticks), inj["uav_id"])
            for rule, counts in zip(inj["rules"], inj["counters"], strict=True):
                fc.rules.add(rule=rule, key_expr=parse_rule(rule).key_expr(run_id), **counts)
            yield _topic(run_id, keys.faults_key(run_id)), fc
    if res.summary is not None:
        yield _topic(run_id, keys.summary_key(run_id)), _summary_msg(res, run_id, n_ticks)


def _plant_state(res, run_id: str, k: int, s: int) -> msg.PlantState:
    dt = res.scenario.scenario.dt_s
    m = msg.new(msg.PlantState, run_id, k, s, sim_time_s=k * dt)
    last = k >= len(res.t_s)
    for i, u in enumerate(res.uav_ids):
        x, y, th = (float(v) for v in res.pose[k, i])
        va, wa = (0.0, 0.0) if last else (float(c) for c in res.applied[k, i])
        dv, dw = (0.0, 0.0) if last else (float(c) for c in res.d[k, i])
        m.uavs.add(
            uav_id=u, x_m=x, y_m=y, theta_rad=th, v_applied_mps=va, omega_applied_radps=wa,
            d_v=dv, d_omega=dw, command_missed=False,
        )  # fmt: skip
    return m


def _summary_msg(res, run_id: str, n_ticks: int) -> msg.RunSummary:
    s: RunSummary = res.summary
    dt = res.scenario.scenario.dt_s
    m = msg.new(
        msg.RunSummary, run_id, n_ticks, round(n_ticks * dt * 1e9),
        scenario=s.scenario, solver=s.solver, ticks=s.ticks, wall_time_s=s.wall_time_s,
        min_separation_m=msg.metric_to_wire(s.min_separation_m), departures=0,
        command_misses=res.faults.command_misses if getattr(res, "faults", None) else 0,
    )  # fmt: skip
    for u in s.uavs:
        msg.add_uav_summary(m, u)
    return m


def write_mcap(res, path: Path, run_id: str | None = None) -> Path:
    """The SimResult as an MCAP recording (see module doc). Log time = the header stamp."""
    run_id = run_id or sim_run_id(res)
    sc = res.scenario
    meta = {
        "run_id": run_id,
        "source": "swarm sim",
        "scenario": sc.scenario.name,
        "scenario_toml": sc.source_toml or cfg.dumps(sc),
        "overrides": "\n".join(sc.overrides),
        "seed": str(sc.scenario.seed),
        "solver": res.solver,
    }
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with McapRecorder(path, metadata=meta, flush_interval_s=None) as rec:
        for topic, m in sim_messages(res, run_id):
            rec.write(topic, m, log_time_ns=max(m.header.stamp_ns, 0))
    return path


def write_outputs(res, out_dir: Path) -> list[Path]:
    """`<run>.npz` and `<run>.mcap` of a `swarm sim` run in `out_dir` (created)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_id = sim_run_id(res)
    npz = res.save_npz(out_dir / f"{run_id}.npz")
    mcap = write_mcap(res, out_dir / f"{run_id}.mcap", run_id)
    return [npz, mcap]


# --- reading ------------------------------------------------------------------------------------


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


_CLASSES_BY_NAME: Final = {cls.DESCRIPTOR.full_name: cls for cls in msg.MESSAGE_CLASSES}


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
    """The run's metrics recomputed from the recording (`swarm.metrics`), as the plant and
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
