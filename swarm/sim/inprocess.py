"""In-process simulation (`swarm sim`): the same step functions as the processes, no network.

Per tick k, in chain order: each UAV's reference (the leader's virtual unicycle, or the
predecessor's broadcast of tick k - D), one controller step, the broadcast; then the plant
integrates every UAV over the sample. The distributed lockstep run reproduces this exactly.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from swarm import config as cfg
from swarm.control.controller import Controller, ControlStep, network_trace
from swarm.control.formation import PredecessorBuffer
from swarm.model.reference import trajectory_of
from swarm.model.world import World, spawn_pose
from swarm.sim.result import SimResult, TickLog

TickHook = Callable[[int, list[ControlStep], World], None]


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
    :func:`swarm.sim.faulted.run` instead, which injects them as on the wire."""
    solver = solver or sc.solver.kind
    from swarm.faults.injector import rules_of_scenario

    if rules_of_scenario(sc)[0]:
        from swarm.sim.faulted import run as run_faulted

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
    bcast = np.empty(5)  # a broadcast [x, y, theta, v, omega]; push() keeps a copy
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
            if i + 1 < n:  # (np.r_ here cost a fifth of the loop at 3,000 UAVs)
                bcast[:3] = world.states[i]
                bcast[3], bcast[4] = st.v_mps, st.omega_radps
                buffers[i + 1].push(k, bcast)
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


def collect_qps(scenario_name: str = "paper", solver: str = "dnn") -> list[tuple]:
    """The QPs (P, q, G, h, lb, ub) of a shipped scenario, in closed-loop order."""
    log: list = []
    run(cfg.load(scenario_name), solver, qp_log=log)
    return log
