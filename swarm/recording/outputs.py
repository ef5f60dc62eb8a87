"""`swarm sim`'s outputs: a run's arrays as `.npz` and as an MCAP recording.

`write_outputs(res, out_dir)` writes `<run>.npz` (`SimResult.save_npz`) and `<run>.mcap`. The
MCAP is built from the same message types the processes publish (Measurement, AgentState,
Command, Telemetry per UAV and tick, PlantState per tick, Topology at the start, NetworkTrace of
the solver's trace tick, RunSummary at the end) through the same writer as `swarm record`
(`swarm.recording.writer.McapRecorder`), so `swarm replay` / `swarm report` / Rerun / Foxglove read
both alike. One addition: the sim also writes the PlantState of tick K (the pose after the last
step, inputs zero), so the recording holds all K + 1 poses of `SimResult.pose`.

No rerun or matplotlib import here.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterator
from pathlib import Path
from typing import Any, Final, Literal

import numpy as np

from swarm import config as cfg
from swarm.faults.injector import parse_rule
from swarm.model.metrics import RunSummary
from swarm.qp.problem import QPStatus
from swarm.recording import foxglove as fp
from swarm.recording.writer import (
    DEFAULT_CHUNK_SIZE,
    RECORD_HEAD_BYTES,
    TF_TOPIC,
    BulkMcapWriter,
    pose_topic,
    state_pose_topic,
)
from swarm.wire import keys
from swarm.wire import messages as msg

__all__ = [
    "sim_chunk_size",
    "sim_messages",
    "sim_run_id",
    "write_mcap",
    "write_outputs",
]

# swarm.qp.problem status values -> wire enum, as the agent maps them.
_STATUS = {s.value: msg.SOLVER_STATUS_BY_NAME[s.name] for s in QPStatus}
_NOT_RUN = msg.SolverStatus.Value("SOLVER_STATUS_NOT_RUN")
_NUMERICAL_ERROR = msg.SolverStatus.Value("SOLVER_STATUS_NUMERICAL_ERROR")
_NORMAL, _APPROACH = msg.Mode.Value("MODE_NORMAL"), msg.Mode.Value("MODE_APPROACH")
# (tick, UAV) rows encoded at once: about 10 MB of messages (7 per row) and 40 MB of indices.
_ROWS_PER_BATCH: Final = 12_000
_RECORD_HEAD: Final = RECORD_HEAD_BYTES
# zstd level of the chunks: 1 compresses a sim's MCAP at several times level 3's speed for a
# file a few per cent larger (bench/fleet.py).
_ZSTD_LEVEL: Final = 1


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
    if res.metrics is not None:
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
    s: RunSummary = res.metrics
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


def sim_chunk_size(n_uavs: int) -> int:
    """Uncompressed bytes per chunk of a `swarm sim` MCAP of `n_uavs` UAVs: about four ticks
    of the fleet's messages (7 per UAV, ~770 bytes), at least the recorder's 64 KiB, at most
    4 MiB. Each chunk holds one MessageIndex record per channel (and the summary one entry
    per channel and chunk): chunks smaller than a few ticks of a large fleet would make
    the indexes a large part of the file."""
    return int(min(4 * 2**20, max(DEFAULT_CHUNK_SIZE, 4 * 800 * n_uavs)))


def write_mcap(
    res,
    path: Path,
    run_id: str | None = None,
    *,
    chunk_size: int | None = None,
    compression: Literal["zstd", "lz4", "none"] = "zstd",
) -> Path:
    """The SimResult as an MCAP recording (see module doc). Log time = the header stamp.

    The messages and their order are those of :func:`sim_messages` through a `McapRecorder`,
    byte for byte, but encoded for a batch of ticks at a time (see "bulk encoding" below)
    and written by :class:`~swarm.recording.writer.BulkMcapWriter`, whose chunks are closed
    once they hold ``chunk_size`` bytes, as the recorder's. Default: :func:`sim_chunk_size`."""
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
    ids = list(res.uav_ids)
    n_ticks, dt = len(res.t_s), sc.scenario.dt_s
    chunk_size = chunk_size or sim_chunk_size(len(ids))
    with BulkMcapWriter(path, metadata=meta, chunk_size=chunk_size,
                        compression=compression, zstd_level=_ZSTD_LEVEL) as w:  # fmt: skip
        topo = msg.new(msg.Topology, run_id, 0, 0, reason="start")
        for i, u in enumerate(ids):
            topo.links.add(uav_id=u, predecessor_id=ids[i - 1] if i else 0)
        topo.joined.extend(ids)
        w.write_message(_topic(run_id, keys.topology_key(run_id)), topo, 0)
        # channels in the order the messages first use them (as the recorder registers them)
        ch: dict[str, Any] = {k: np.zeros(len(ids), dtype=np.int64) for k in
                              ("meas", "pose", "state", "state_pose", "cmd", "tel")}  # fmt: skip
        for i, u in enumerate(ids):
            ch["meas"][i] = w.channel(_topic(run_id, keys.measurement_key(run_id, u)),
                                      msg.Measurement)  # fmt: skip
            ch["pose"][i] = w.channel(pose_topic(u), msg.PoseInFrame)
            ch["tf"] = w.channel(TF_TOPIC, msg.FrameTransform)
        for i, u in enumerate(ids):
            ch["state"][i] = w.channel(_topic(run_id, keys.state_key(run_id, u)), msg.AgentState)
            ch["state_pose"][i] = w.channel(state_pose_topic(u), msg.PoseInFrame)
            ch["cmd"][i] = w.channel(_topic(run_id, keys.command_key(run_id, u)), msg.Command)
            ch["tel"][i] = w.channel(_topic(run_id, keys.telemetry_key(run_id, u)),
                                     msg.Telemetry)  # fmt: skip
        plant_topic = _topic(run_id, keys.plant_state_key(run_id))
        ch["plant"] = w.channel(plant_topic, msg.PlantState)
        if res.trace is not None and ids:
            ch["trace"] = w.channel(_topic(run_id, keys.trace_key(run_id, ids[0])),
                                    msg.NetworkTrace)  # fmt: skip
        # whole ticks per batch: large arrays for numpy, a bounded memory for the gathers
        per_batch = max(1, _ROWS_PER_BATCH // max(1, len(ids)))
        for k0 in range(0, n_ticks, per_batch):
            chans, stamps, records, lengths = _batch(
                res, run_id, k0, min(k0 + per_batch, n_ticks), ch
            )
            w.write_batch(chans, stamps, records, lengths, heads_reserved=True)
        # The pose after the last step (see module doc).
        s_end = round(n_ticks * dt * 1e9)
        data, ln = _plant_states(res, run_id, np.array([n_ticks]), np.array([s_end]))
        w.write_batch(np.array([ch["plant"]]), np.array([s_end]), data, ln, heads_reserved=True)
        faults = getattr(res, "faults", None)
        if faults is not None:  # each injector's final counters, as the processes publish them
            for inj in faults.injectors:
                fc = msg.new(msg.FaultCounters, run_id, n_ticks, s_end, inj["uav_id"])
                for rule, counts in zip(inj["rules"], inj["counters"], strict=True):
                    fc.rules.add(rule=rule, key_expr=parse_rule(rule).key_expr(run_id), **counts)
                w.write_message(_topic(run_id, keys.faults_key(run_id)), fc, s_end)
        if res.metrics is not None:
            sm = _summary_msg(res, run_id, n_ticks)
            w.write_message(
                _topic(run_id, keys.summary_key(run_id)), sm, max(sm.header.stamp_ns, 0)
            )
    return path


def write_outputs(res, out_dir: Path) -> list[Path]:
    """`<run>.npz` and `<run>.mcap` of a `swarm sim` run in `out_dir` (created)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_id = sim_run_id(res)
    npz = res.save_npz(out_dir / f"{run_id}.npz")
    mcap = write_mcap(res, out_dir / f"{run_id}.mcap", run_id)
    return [npz, mcap]


# --- bulk encoding ------------------------------------------------------------------------------
#
# `write_mcap` encodes each message kind for many ticks and UAVs at once: a message is a row
# of byte columns, one per field, each with a mask of the bytes present (a proto3 field equal
# to its default is not on the wire, a varint has 1-10 bytes), and the rows are packed by one
# boolean index. The bytes are those of the protobuf library's own SerializeToString (field
# order, default omission, -0.0 kept, sub-messages always present as `sim_messages` sets
# them): tests/test_fleet.py checks every message of runs against it.

_DOUBLE, _VARINT, _LEN = 1, 0, 2  # protobuf wire types


def _key(field: int, wire_type: int) -> bytes:
    return _varint_bytes((field << 3) | wire_type)


def _varint_bytes(v: int) -> bytes:
    out = bytearray()
    while True:
        b, v = v & 0x7F, v >> 7
        out.append(b | (0x80 if v else 0))
        if not v:
            return bytes(out)


class _Rows:
    """Protobuf bytes of M messages of one type, built field by field (see above)."""

    def __init__(self, m: int) -> None:
        self.m = m
        self.cols: list[np.ndarray] = []  # (M, w) uint8
        self.masks: list[np.ndarray] = []  # (M, w) bool, or (w,) for all rows alike
        self.sizes: list[np.ndarray | int] = []  # bytes present: (M,), or one for all rows

    def raw(self, b: bytes) -> _Rows:
        """Bytes every message has."""
        if b:
            self.cols.append(np.broadcast_to(np.frombuffer(b, np.uint8), (self.m, len(b))))
            self.masks.append(np.ones(len(b), dtype=bool))
            self.sizes.append(len(b))
        return self

    def double(self, field: int, x: np.ndarray) -> _Rows:
        """A double field; x : (M,). Omitted where its bits are zero (+0.0)."""
        x = np.ascontiguousarray(x, dtype="<f8")
        col = np.empty((self.m, 9), dtype=np.uint8)
        col[:, 0] = _key(field, _DOUBLE)[0]
        col[:, 1:] = x.view(np.uint8).reshape(self.m, 8)
        present = x.view(np.uint64) != 0
        self.cols.append(col)
        self.masks.append(np.repeat(present[:, None], 9, axis=1))
        self.sizes.append(9 * present)
        return self

    def doubles(self, first_field: int, x: np.ndarray) -> _Rows:
        """Double fields first_field, first_field + 1, ...; x : (M, n)."""
        for j in range(x.shape[1]):
            self.double(first_field + j, x[:, j])
        return self

    def varint(self, field: int, v: np.ndarray, keep_zero: bool = False) -> _Rows:
        """A varint field (uint32/64, int64 as two's complement, enum, bool); v : (M,)
        integers. Omitted where 0 unless keep_zero."""
        self._key_and_varint(_key(field, _VARINT), np.asarray(v).astype(np.int64), keep_zero)
        return self

    def packed(self, field: int, x: np.ndarray) -> _Rows:
        """A packed repeated double field of n > 0 values per message; x : (M, n)."""
        n = x.shape[1]
        return self.raw(_key(field, _LEN) + _varint_bytes(8 * n)).raw_cols(
            np.ascontiguousarray(x, dtype="<f8").view(np.uint8).reshape(self.m, 8 * n)
        )

    def reserve(self, n: int) -> _Rows:
        """n zero bytes in every message (room for what the writer fills in)."""
        return self.raw(bytes(n))

    def extend(self, other: _Rows) -> _Rows:
        """The fields of `other` (rows of the same messages) after these."""
        self.cols += other.cols
        self.masks += other.masks
        self.sizes += other.sizes
        return self

    def raw_cols(self, col: np.ndarray) -> _Rows:
        """Bytes (M, w), all present."""
        self.cols.append(col)
        self.masks.append(np.ones(col.shape[1], dtype=bool))
        self.sizes.append(col.shape[1])
        return self

    def message(self, field: int, sub: _Rows) -> _Rows:
        """A sub-message field, present in every message (possibly empty)."""
        col, mask = sub.joined()
        size = sub.lengths()
        self._key_and_varint(_key(field, _LEN), size, True)
        self.cols.append(col)
        self.masks.append(mask)
        self.sizes.append(size)
        return self

    def string(self, field: int, table: list[bytes], index: np.ndarray) -> _Rows:
        """A string field: message j carries table[index[j]] (omitted where empty)."""
        enc = [(_key(field, _LEN) + _varint_bytes(len(s)) + s) if s else b"" for s in table]
        w = max((len(e) for e in enc), default=0)
        tab = np.zeros((len(enc), w), dtype=np.uint8)
        tmask = np.zeros((len(enc), w), dtype=bool)
        for r, e in enumerate(enc):
            tab[r, : len(e)] = np.frombuffer(e, np.uint8)
            tmask[r, : len(e)] = True
        self.cols.append(tab[index])
        self.masks.append(tmask[index])
        self.sizes.append(np.array([len(e) for e in enc], dtype=np.int64)[index])
        return self

    def _key_and_varint(self, key: bytes, v: np.ndarray, keep_zero: bool) -> None:
        u = v.astype(np.uint64)
        top = int(u.max()) if len(u) else 0
        w = max(1, (top.bit_length() + 6) // 7)
        col = np.empty((self.m, len(key) + w), dtype=np.uint8)
        mask = np.empty(col.shape, dtype=bool)
        col[:, : len(key)] = np.frombuffer(key, np.uint8)
        for j in range(w):
            rest = u >> np.uint64(7 * (j + 1))
            col[:, len(key) + j] = ((u >> np.uint64(7 * j)) & np.uint64(0x7F)).astype(np.uint8)
            col[:, len(key) + j] |= np.where(rest != 0, 0x80, 0).astype(np.uint8)
            mask[:, len(key) + j] = (u >> np.uint64(7 * j)) != 0 if j else True
        present = np.ones(self.m, dtype=bool) if keep_zero else u != 0
        mask[:, : len(key)] = present[:, None]
        mask[:, len(key) :] &= present[:, None]
        self.cols.append(col)
        self.masks.append(mask)
        self.sizes.append(mask.sum(axis=1))

    def joined(self) -> tuple[np.ndarray, np.ndarray]:
        """(bytes (M, W), mask (M, W)): the columns side by side."""
        if not self.cols:
            return np.zeros((self.m, 0), np.uint8), np.zeros((self.m, 0), bool)
        col = np.concatenate(self.cols, axis=1)
        pairs = zip(self.masks, self.cols, strict=True)
        mask = np.concatenate([np.broadcast_to(k, c.shape) for k, c in pairs], axis=1)
        return col, mask

    def lengths(self) -> np.ndarray:
        """(M,) bytes of each message."""
        n = np.zeros(self.m, dtype=np.int64)
        for size in self.sizes:
            n += size
        return n

    def packed_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """(bytes (S,) the messages one after the other, lengths (M,))."""
        col, mask = self.joined()
        return col[mask], self.lengths()


def _header(cls: type, run_id: str, tick: np.ndarray, stamp_ns: np.ndarray, uav_id) -> _Rows:
    """Header rows of messages of class `cls` (as `msg.make_header`)."""
    fixed = msg.pb.Header(schema_version=msg.SCHEMA_VERSION, msg_type=msg.msg_type_of(cls),
                          run_id=run_id).SerializeToString()  # fmt: skip
    h = _Rows(len(tick)).raw(fixed).varint(4, tick).varint(5, stamp_ns)
    return h.varint(6, np.broadcast_to(np.asarray(uav_id), tick.shape))


def _quaternion_zw(theta_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """z, w of `foxglove.yaw_to_quaternion`, with the same `math` calls (numpy's sin and cos
    may differ from them in the last bit)."""
    half = (0.5 * theta_rad).tolist()
    n = len(half)
    return np.fromiter(map(math.sin, half), float, n), np.fromiter(map(math.cos, half), float, n)


def _pose_rows(x, y, qzw, stamp_ns, child_frame: tuple[list[bytes], np.ndarray] | None):
    """`foxglove.PoseInFrame` (child_frame None) or `foxglove.FrameTransform` rows, as
    `swarm.recording.foxglove` builds them; qzw: `_quaternion_zw` of the yaw."""
    m = len(x)
    qz, qw = qzw
    ts = _Rows(m).varint(1, stamp_ns // 1_000_000_000).varint(2, stamp_ns % 1_000_000_000)
    pos = _Rows(m).double(1, x).double(2, y)
    rot = _Rows(m).double(3, qz).double(4, qw)
    out = _Rows(m).message(1, ts).string(2, [fp.WORLD_FRAME.encode()], np.zeros(m, np.int64))
    if child_frame is None:
        return out.message(3, _Rows(m).message(1, pos).message(2, rot))
    return out.string(3, *child_frame).message(4, pos).message(5, rot)


def _batch(res, run_id: str, k0: int, k1: int, ch: dict[str, np.ndarray]):
    """The messages of ticks k0..k1-1 (every per-UAV kind, the trace, the PlantStates) in the
    order of `sim_messages`: (channel ids (M,), stamps (M,), bytes (S,), lengths (M,)), each
    message after RECORD_HEAD_BYTES of room (`BulkMcapWriter.write_batch`'s heads_reserved)."""
    sc, ids = res.scenario, np.asarray(res.uav_ids, dtype=np.int64)
    n, dt, b = len(ids), sc.scenario.dt_s, k1 - k0
    ticks = np.arange(k0, k1, dtype=np.int64)
    stamp_t = np.rint(ticks * dt * 1e9).astype(np.int64)  # round(k * dt * 1e9), half to even
    tick = np.repeat(ticks, n)  # rows (k, i), row-major
    stamp = np.repeat(stamp_t, n)
    col = np.tile(np.arange(n), b)
    uid = ids[col]
    pose = res.pose[k0:k1].reshape(-1, 3)
    cmd = res.cmd[k0:k1].reshape(-1, 2)
    status = res.status[k0:k1].reshape(-1)
    mode = np.where(status == QPStatus.NOT_RUN.value, _APPROACH, _NORMAL)
    x, y, th = pose[:, 0], pose[:, 1], pose[:, 2]
    m = len(tick)

    meas = _header(msg.Measurement, run_id, tick, stamp, uid)
    meas = _Rows(m).message(1, meas).doubles(2, pose).double(5, (tick * dt).astype(float))
    state = _Rows(m).message(1, _header(msg.AgentState, run_id, tick, stamp, uid))
    pred = np.concatenate([[0], ids[:-1]])[col]
    state.doubles(2, pose).doubles(5, cmd).varint(7, pred).varint(8, mode)
    command = _Rows(m).message(1, _header(msg.Command, run_id, tick, stamp, uid)).doubles(2, cmd)
    tel = _Rows(m).message(1, _header(msg.Telemetry, run_id, tick, stamp, uid))
    tel.message(2, _Rows(m).doubles(1, res.ref[k0:k1].reshape(-1, 5)))
    tel.message(3, _Rows(m).doubles(1, res.err[k0:k1].reshape(-1, 3)))
    for field, a in ((4, res.u), (5, res.u_c), (6, res.d_hat)):
        tel.packed(field, a[k0:k1].reshape(-1, 2))
    wire_status = np.full(status.shape, _NUMERICAL_ERROR, dtype=np.int64)
    for value, wire in _STATUS.items():
        wire_status[status == value] = wire
    tel.varint(7, wire_status).varint(8, res.iterations[k0:k1].reshape(-1))
    tel.double(9, res.residual[k0:k1].reshape(-1))
    for field, a in ((10, res.solve_time_s), (11, res.step_time_s)):
        tel.varint(field, (a[k0:k1].reshape(-1) * 1e9).astype(np.int64))  # int(): truncation
    tel.varint(12, mode)
    frames = ([fp.uav_frame_id(int(u)).encode() for u in ids], col)
    qzw = _quaternion_zw(th)
    # the measured and the broadcast pose are both pose[k, i]: the same PoseInFrame
    pose_in_frame = _pose_rows(x, y, qzw, stamp, None)
    # A tick is: per UAV its Measurement, PoseInFrame, FrameTransform (group A); per UAV its
    # AgentState, PoseInFrame, Command, Telemetry (group B); the trace; the PlantState. A row
    # of a group holds one UAV's records, so a tick's part of each group is contiguous.
    groups = (
        [(ch["meas"], meas), (ch["pose"], pose_in_frame),
         (np.full(n, ch["tf"]), _pose_rows(x, y, qzw, stamp, frames))],
        [(ch["state"], state), (ch["state_pose"], pose_in_frame), (ch["cmd"], command),
         (ch["tel"], tel)],
    )  # fmt: skip
    packed, tick_bytes, lens, chans = [], [], [], []
    for group in groups:
        rows = _Rows(m)
        for _, kind in group:
            rows.reserve(_RECORD_HEAD).extend(kind)
        data, row_len = rows.packed_rows()
        packed.append(data)
        tick_bytes.append(row_len.reshape(b, n).sum(axis=1))
        # (B, N, kinds): each message's length, in file order within the tick
        lens.append(np.stack([_RECORD_HEAD + kind.lengths() for _, kind in group], axis=1))
        chans.append(np.stack([c for c, _ in group], axis=1).ravel())
    plant, plant_len = _plant_states(res, run_id, ticks, stamp_t)
    k = sc.solver.trace_tick
    trace = None
    if res.trace is not None and k0 <= k < k1 and n:
        trace = bytes(_RECORD_HEAD) + _trace_msg(res, run_id, k, int(stamp_t[k - k0]))
        trace = np.frombuffer(trace, np.uint8)
    # bytes: per tick [A_k, B_k, the trace at the trace tick, plant_k]
    ends = [np.cumsum(t) for t in (*tick_bytes, plant_len)]
    pieces = []
    for j in range(b):
        for g, (src, end) in enumerate(zip((*packed, plant), ends, strict=True)):
            pieces.append(src[(end[j - 1] if j else 0) : end[j]])
            if g == 1 and trace is not None and k0 + j == k:
                pieces.append(trace)
    data = np.concatenate(pieces)
    per_tick = 7 * n + 1
    lengths = np.concatenate(
        [lens[0].reshape(b, 3 * n), lens[1].reshape(b, 4 * n), plant_len[:, None]], axis=1
    ).ravel()
    chan = np.tile(np.concatenate([chans[0], chans[1], [ch["plant"]]]), b)
    stamps = np.repeat(stamp_t, per_tick)
    if trace is not None:
        at = (k - k0) * per_tick + 7 * n
        lengths = np.insert(lengths, at, len(trace))
        chan = np.insert(chan, at, ch["trace"])
        stamps = np.insert(stamps, at, stamp_t[k - k0])
    return chan, stamps, data, lengths


def _trace_msg(res, run_id: str, k: int, s: int) -> bytes:
    tr = np.asarray(res.trace, dtype=float)
    tr = tr.reshape(tr.shape[0], -1)
    nt = msg.new(msg.NetworkTrace, run_id, k, s, res.uav_ids[0],
                 n_iterations=tr.shape[0], n_states=tr.shape[1])  # fmt: skip
    nt.values.extend(tr.ravel().tolist())
    return nt.SerializeToString()


def _plant_states(
    res, run_id: str, ticks: np.ndarray, stamp_ns: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The PlantState messages of `ticks` (B,) (tick K: the pose after the last step, inputs
    zero), as `_plant_state(...).SerializeToString()`: (bytes (S,), lengths (B,)), each after
    RECORD_HEAD_BYTES of room."""
    n, dt, k_total = len(res.uav_ids), res.scenario.scenario.dt_s, len(res.t_s)
    b = len(ticks)
    head_rows = _Rows(b).message(1, _header(msg.PlantState, run_id, ticks, stamp_ns, 0))
    head, head_len = head_rows.packed_rows()
    tail, tail_len = _Rows(b).double(3, ticks * dt).packed_rows()
    if n:
        flown = ticks < k_total
        kk = np.minimum(ticks, k_total - 1)
        applied = np.where(flown[:, None, None], res.applied[kk], 0.0).reshape(-1, 2)
        d = np.where(flown[:, None, None], res.d[kk], 0.0).reshape(-1, 2)
        truth = _Rows(b * n).varint(1, np.tile(np.asarray(res.uav_ids), b))
        truth.doubles(2, res.pose[ticks].reshape(-1, 3)).doubles(5, applied).doubles(7, d)
        entries, entry_len = _Rows(b * n).message(2, truth).packed_rows()
        entries_len = entry_len.reshape(b, n).sum(axis=1)
    else:
        entries, entries_len = np.zeros(0, np.uint8), np.zeros(b, np.int64)
    # record j = room for the writer's record head + head_j + entries of tick j + tail_j
    head_rows = _Rows(b).reserve(_RECORD_HEAD).extend(head_rows)
    head, head_len = head_rows.packed_rows()
    pieces = []
    ends = [np.cumsum(x) for x in (head_len, entries_len, tail_len)]
    for j in range(b):
        for src, end in zip((head, entries, tail), ends, strict=True):
            pieces.append(src[(end[j - 1] if j else 0) : end[j]])
    return np.concatenate(pieces), head_len + entries_len + tail_len
