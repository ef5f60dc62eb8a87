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

import re
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from swarm import config as cfg
from swarm.faults.injector import parse_rule
from swarm.model.metrics import RunSummary
from swarm.qp.problem import QPStatus
from swarm.recording.writer import McapRecorder
from swarm.wire import keys
from swarm.wire import messages as msg

__all__ = [
    "sim_messages",
    "sim_run_id",
    "write_mcap",
    "write_outputs",
]

# swarm.qp.problem status values -> wire enum, as the agent maps them.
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
