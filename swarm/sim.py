"""In-process simulation (`swarm sim`): the same step functions as the processes, no network.

Per tick k, in chain order: each UAV's reference (the leader's virtual unicycle, or the
predecessor's broadcast of tick k - D), one controller step, the broadcast; then the plant
integrates every UAV over the sample. The distributed lockstep run reproduces this exactly.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swarm import config as cfg
from swarm.controller import Controller, ControlStep
from swarm.formation import PredecessorBuffer
from swarm.metrics import RunSummary, min_separation, uav_metrics
from swarm.qp import QPStatus
from swarm.trajectories import trajectory_of
from swarm.world import World, spawn_pose


@dataclass
class SimResult:
    """Per-tick arrays of a run, shapes (K, N, ...) for K ticks and N UAVs (chain order).

    pose (K + 1, N, 3) true states [m, m, rad] at ticks 0..K; ref (K, N, 5); err (K, N, 3);
    cmd / applied / d / d_hat / u / u_c (K, N, 2) [m/s, rad/s] (d_hat as a physical
    disturbance estimate); status / iterations (K, N) int; residual / solve_time_s /
    step_time_s (K, N); trace: the network state trajectory of ``trace_tick`` (Fig 9).
    """

    scenario: cfg.Scenario
    solver: str
    uav_ids: list[int]
    t_s: np.ndarray
    pose: np.ndarray
    ref: np.ndarray
    err: np.ndarray
    cmd: np.ndarray
    applied: np.ndarray
    d: np.ndarray
    d_hat: np.ndarray
    u: np.ndarray
    u_c: np.ndarray
    status: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    solve_time_s: np.ndarray
    step_time_s: np.ndarray
    wall_time_s: float = 0.0
    trace: np.ndarray | None = None
    summary: RunSummary | None = field(default=None)
    faults: Any = None  # swarm.simnet.FaultReport of a run with fault rules

    def save_npz(self, path: Path) -> Path:
        """Write every array to one ``.npz`` (numpy) file."""
        arrays = {
            k: getattr(self, k)
            for k in (
                "t_s",
                "pose",
                "ref",
                "err",
                "cmd",
                "applied",
                "d",
                "d_hat",
                "u",
                "u_c",
                "status",
                "iterations",
                "residual",
                "solve_time_s",
                "step_time_s",
            )
        }
        if self.trace is not None:
            arrays["trace"] = self.trace
        np.savez_compressed(path, uav_ids=np.asarray(self.uav_ids), **arrays)
        return Path(path)


def summarize(res: SimResult) -> RunSummary:
    """Metrics of a run (issue 2 field names)."""
    sc = res.scenario
    u_min, u_max = np.asarray(sc.mpc.u_min), np.asarray(sc.mpc.u_max)
    uavs = [
        uav_metrics(
            uid,
            res.t_s,
            res.err[:, i, :2],
            res.u[:, i],
            u_min,
            u_max,
            res.iterations[:, i],
            res.solve_time_s[:, i],
            sc.scenario.duration_s,
            res.status[:, i] != QPStatus.NOT_RUN.value,
        )
        for i, uid in enumerate(res.uav_ids)
    ]
    return RunSummary(
        scenario=sc.scenario.name,
        solver=res.solver,
        ticks=len(res.t_s),
        wall_time_s=res.wall_time_s,
        min_separation_m=min_separation(res.pose[:, :, :2]),
        uavs=uavs,
    )


TickHook = Callable[[int, list[ControlStep], World], None]


class TickLog:
    """Collects the per-tick arrays of a :class:`SimResult` for K ticks and N UAVs."""

    def __init__(self, k_total: int, n: int, initial_pose: np.ndarray) -> None:
        shape = (k_total, n)
        widths = (("ref", 5), ("err", 3), ("cmd", 2), ("applied", 2), ("d", 2), ("d_hat", 2),
                  ("u", 2), ("u_c", 2))  # fmt: skip
        self.out = {k: np.zeros((*shape, w)) for k, w in widths}
        self.status = np.zeros(shape, dtype=np.int32)
        self.iters = np.zeros(shape, dtype=np.int64)
        self.resid, self.solve_t, self.step_t = np.zeros(shape), np.zeros(shape), np.zeros(shape)
        self.pose = np.zeros((k_total + 1, n, 3))
        self.pose[0] = initial_pose
        self.trace: np.ndarray | None = None
        self.t_wall = time.perf_counter()

    def step(self, k: int, i: int, st: ControlStep) -> None:
        """UAV i's controller step of tick k."""
        out = self.out
        out["ref"][k, i], out["err"][k, i] = st.ref, st.e
        out["u"][k, i], out["u_c"][k, i], out["d_hat"][k, i] = st.u, st.u_c, -st.d_hat
        self.status[k, i], self.iters[k, i] = st.qp.status.value, st.qp.iterations
        self.resid[k, i], self.solve_t[k, i] = st.qp.residual, st.qp.solve_time_s
        self.step_t[k, i] = st.step_time_s

    def plant(self, k: int, cmds: np.ndarray, world: World) -> None:
        """The commands (N, 2) flown over tick k and the world after it."""
        self.out["cmd"][k] = cmds
        self.out["applied"][k], self.out["d"][k] = world.last_applied, world.last_d
        self.pose[k + 1] = world.states

    def result(self, sc: cfg.Scenario, solver: str, ids: list[int]) -> SimResult:
        o = self.out
        res = SimResult(
            sc, solver, ids, np.arange(len(self.status)) * sc.scenario.dt_s, self.pose,
            o["ref"], o["err"], o["cmd"], o["applied"], o["d"], o["d_hat"], o["u"], o["u_c"],
            self.status, self.iters, self.resid, self.solve_t, self.step_t,
            wall_time_s=time.perf_counter() - self.t_wall, trace=self.trace,
        )  # fmt: skip
        res.summary = summarize(res)
        return res


def run(
    sc: cfg.Scenario,
    solver: str | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    qp_log: list | None = None,
    on_tick: TickHook | None = None,
) -> SimResult:
    """Run a scenario in process. ``qp_log`` collects every QP (closed-loop order).

    With fault rules (the scenario's ``[faults]`` table) the messages go through
    :func:`swarm.simnet.run` instead, which injects them as on the wire."""
    solver = solver or sc.solver.kind
    from swarm.faults import rules_of_scenario

    if rules_of_scenario(sc)[0]:
        from swarm.simnet import run as run_faulted

        return run_faulted(sc, solver, progress=progress)
    n, k_total, dt = sc.fleet.count, sc.ticks, sc.scenario.dt_s
    ids = list(range(1, n + 1))
    world = World(sc, np.random.default_rng(sc.scenario.seed))
    for i, uid in enumerate(ids):
        world.add(uid, spawn_pose(sc, i))
    ctrls = [Controller(sc, solver) for _ in ids]
    buffers = [PredecessorBuffer(sc.formation.time_gap_ticks, dt) for _ in ids]
    leader_ref = trajectory_of(sc)
    log = TickLog(k_total, n, world.states)
    cmds = np.zeros((n, 2))
    for k in range(k_total):
        t = k * dt
        steps = []
        for i in range(n):
            ref = leader_ref.at(t) if i == 0 else buffers[i].reference(k).ref
            st = ctrls[i].step(world.states[i], ref)
            if qp_log is not None:
                p = ctrls[i].problem
                qp_log.append((p.P.copy(), p.q.copy(), p.G, p.h.copy(), p.lb, p.ub))
            if k == sc.solver.trace_tick and i == 0:
                log.trace = network_trace(ctrls[i])
            if i + 1 < n:
                buffers[i + 1].push(k, np.r_[world.states[i], st.v_mps, st.omega_radps])
            cmds[i] = (st.v_mps, st.omega_radps)
            steps.append(st)
            log.step(k, i, st)
        world.step(k, cmds)
        log.plant(k, cmds, world)
        if on_tick is not None:
            on_tick(k, steps, world)
        if progress is not None:
            progress(k + 1, k_total)
    return log.result(sc, solver, ids)


def network_trace(ctrl: Controller) -> np.ndarray | None:
    """The paper network's state trajectory on this controller's current QP (Fig 9)."""
    from swarm.pdnn import solve_with_trajectory

    p = ctrl.problem
    return solve_with_trajectory(p.P, p.q, p.G, p.h, p.lb, p.ub, tol=ctrl.sc.solver.tol)


def collect_qps(scenario_name: str = "paper", solver: str = "dnn") -> list[tuple]:
    """The QPs (P, q, G, h, lb, ub) of a shipped scenario, in closed-loop order."""
    log: list = []
    run(cfg.load(scenario_name), solver, qp_log=log)
    return log
