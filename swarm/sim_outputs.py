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

import math
import re
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm import config as cfg
from swarm import keys
from swarm import messages as msg
from swarm.metrics import RunSummary, UavMetrics, min_separation, uav_metrics
from swarm.recording import McapRecorder, read_messages, read_metadata

__all__ = [
    "Recording",
    "load_recording",
    "recompute_summary",
    "sim_messages",
    "sim_run_id",
    "write_mcap",
    "write_outputs",
]

# swarm.qp status values (0 solved .. 4 invalid input) -> wire enum, as the agent maps them.
_STATUS = {
    0: msg.SolverStatus.Value("SOLVER_STATUS_SOLVED"),
    1: msg.SolverStatus.Value("SOLVER_STATUS_MAX_ITER"),
    2: msg.SolverStatus.Value("SOLVER_STATUS_PRIMAL_INFEASIBLE"),
    3: msg.SolverStatus.Value("SOLVER_STATUS_NUMERICAL_ERROR"),
    4: msg.SolverStatus.Value("SOLVER_STATUS_INVALID_INPUT"),
}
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
    normal = msg.Mode.Value("MODE_NORMAL")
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
            st = msg.new(
                msg.AgentState, run_id, k, s, u, x_m=x, y_m=y, theta_rad=th, v_mps=v,
                omega_radps=w, predecessor_id=pred, mode=normal,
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
                step_time_ns=int(res.step_time_s[k, i] * 1e9), mode=normal,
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


def _finite(x: float) -> float:
    return x if math.isfinite(x) else -1.0


def _summary_msg(res, run_id: str, n_ticks: int) -> msg.RunSummary:
    s: RunSummary = res.summary
    dt = res.scenario.scenario.dt_s
    m = msg.new(
        msg.RunSummary, run_id, n_ticks, round(n_ticks * dt * 1e9),
        scenario=s.scenario, solver=s.solver, ticks=s.ticks, wall_time_s=s.wall_time_s,
        min_separation_m=_finite(s.min_separation_m), command_misses=0, departures=0,
    )  # fmt: skip
    for u in s.uavs:
        m.uavs.add(
            uav_id=u.id, rms_error_m=_finite(u.rms_error_m),
            rms_error_second_half_m=_finite(u.rms_error_second_half_m),
            final_error_m=_finite(u.final_error_m), max_u_violation=_finite(u.max_u_violation),
            solver_iterations_p50=_finite(u.solver_iterations_p50),
            solver_iterations_p99=_finite(u.solver_iterations_p99),
            solver_iterations_max=u.solver_iterations_max,
            solve_time_p50_s=_finite(u.solve_time_p50_s),
            solve_time_p99_s=_finite(u.solve_time_p99_s),
        )  # fmt: skip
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

    @property
    def ticks(self) -> int:
        return len(self.t_s)

    def scenario(self) -> cfg.Scenario | None:
        """The run's scenario: the metadata's TOML, else the shipped scenario named by the
        RunSummary; None if neither is available."""
        text = self.metadata.get("scenario_toml")
        if text:
            overrides = [o for o in self.metadata.get("overrides", "").splitlines() if o]
            return cfg.loads(text, overrides)
        name = self.metadata.get("scenario") or (self.summary.scenario if self.summary else "")
        if name:
            try:
                return cfg.load(name)
            except Exception:
                return None
        return None


def load_recording(path: str | Path) -> Recording:
    """Read an MCAP recording into a `Recording` (see there)."""
    path = Path(path)
    meta = read_metadata(path).get("swarm", {})
    per_uav: dict[str, list] = {"meas": [], "tel": [], "cmd": [], "state": []}
    plant: list[msg.PlantState] = []
    traces: list[msg.NetworkTrace] = []
    summary = None
    topologies: list[msg.Topology] = []
    counts: dict[str, int] = {}
    for topic, _, m in read_messages(path):
        counts[topic] = counts.get(topic, 0) + 1
        if isinstance(m, msg.Measurement):
            per_uav["meas"].append(m)
        elif isinstance(m, msg.Telemetry):
            per_uav["tel"].append(m)
        elif isinstance(m, msg.Command):
            per_uav["cmd"].append(m)
        elif isinstance(m, msg.AgentState):
            per_uav["state"].append(m)
        elif isinstance(m, msg.PlantState):
            plant.append(m)
        elif isinstance(m, msg.NetworkTrace):
            traces.append(m)
        elif isinstance(m, msg.RunSummary):
            summary = m
        elif isinstance(m, msg.Topology):
            topologies.append(m)
    ids: set[int] = {m.header.uav_id for lst in per_uav.values() for m in lst}
    ids |= {t.uav_id for p in plant for t in p.uavs}
    uav_ids = sorted(ids)
    col = {u: j for j, u in enumerate(uav_ids)}
    n = len(uav_ids)
    ticks = [m.header.tick for lst in per_uav.values() for m in lst]
    k_total = max(ticks) + 1 if ticks else (max((p.header.tick for p in plant), default=-1) + 1)
    kp = max(k_total, max((p.header.tick for p in plant), default=-1) + 1)
    run_id = meta.get("run_id", "")
    if not run_id:
        for lst in (*per_uav.values(), plant):
            if lst:
                run_id = lst[0].header.run_id
                break

    def nan(*shape: int) -> np.ndarray:
        return np.full(shape, np.nan)

    meas, state, cmd = nan(k_total, n, 3), nan(k_total, n, 5), nan(k_total, n, 2)
    state_mode = nan(k_total, n)
    dt = 0.0
    for m in per_uav["meas"]:
        meas[m.header.tick, col[m.header.uav_id]] = (m.x_m, m.y_m, m.theta_rad)
        if not dt and m.header.tick > 0:
            dt = m.sim_time_s / m.header.tick
    for m in per_uav["state"]:
        state[m.header.tick, col[m.header.uav_id]] = (
            m.x_m, m.y_m, m.theta_rad, m.v_mps, m.omega_radps,
        )  # fmt: skip
        state_mode[m.header.tick, col[m.header.uav_id]] = m.mode
    for m in per_uav["cmd"]:
        cmd[m.header.tick, col[m.header.uav_id]] = (m.v_mps, m.omega_radps)
    ref, err = nan(k_total, n, 5), nan(k_total, n, 3)
    u, u_c, d_hat = nan(k_total, n, 2), nan(k_total, n, 2), nan(k_total, n, 2)
    scal = {
        k: nan(k_total, n) for k in ("status", "iterations", "residual", "solve", "step", "mode")
    }
    has_tel = np.zeros((k_total, n), dtype=bool)
    for t in per_uav["tel"]:
        k, j = t.header.tick, col[t.header.uav_id]
        r = t.reference
        ref[k, j] = (r.x_m, r.y_m, r.theta_rad, r.v_mps, r.omega_radps)
        err[k, j] = (t.error.xe_m, t.error.ye_m, t.error.thetae_rad)
        u[k, j], u_c[k, j], d_hat[k, j] = t.u, t.u_c, t.d_hat
        scal["status"][k, j] = t.solver_status
        scal["iterations"][k, j] = t.solver_iterations
        scal["residual"][k, j] = t.solver_residual
        scal["solve"][k, j] = t.solve_time_ns * 1e-9
        scal["step"][k, j] = t.step_time_ns * 1e-9
        scal["mode"][k, j] = t.mode
        has_tel[k, j] = True
    pose, applied, d = nan(kp, n, 3), nan(kp, n, 2), nan(kp, n, 2)
    for p in plant:
        k = p.header.tick
        if not dt and k > 0:
            dt = p.sim_time_s / k
        for tr in p.uavs:
            j = col[tr.uav_id]
            pose[k, j] = (tr.x_m, tr.y_m, tr.theta_rad)
            applied[k, j] = (tr.v_applied_mps, tr.omega_applied_radps)
            d[k, j] = (tr.d_v, tr.d_omega)
    rec = Recording(
        path=path, run_id=run_id, metadata=meta, uav_ids=uav_ids, dt_s=dt,
        t_s=np.arange(k_total) * dt, meas=meas, pose=pose, applied=applied, d=d, ref=ref,
        err=err, u=u, u_c=u_c, d_hat=d_hat, cmd=cmd, state=state,
        state_mode=state_mode, status=scal["status"],
        iterations=scal["iterations"], residual=scal["residual"], solve_time_s=scal["solve"],
        step_time_s=scal["step"], mode=scal["mode"], has_tel=has_tel, summary=summary,
        topologies=topologies, counts=counts,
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
