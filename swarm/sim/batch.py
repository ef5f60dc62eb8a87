"""Many runs in lockstep (:func:`run_batch`): the controllers of every UAV of every run of a
batch advance in one compiled call per tick (:class:`swarm.control.batch.BatchControllers`),
the plants in a few numpy operations; each result equals the run's serial one
(:func:`swarm.api.dispatch`), tested bit for bit on every array but the wall times.

Jobs with the same structure (fleet count, ticks, sample time, time gap, horizons, solver,
plant sub-steps, fault mode) form one batch. Two modes run batched:

- plain (no fault rule): :func:`swarm.sim.inprocess.run`'s loop; with a time gap D >= 1 every
  UAV of a tick steps in one call (its reference is the predecessor's broadcast of k - D);
- state drops (every rule ``drop`` on the publish side, matching only AgentState keys):
  :func:`swarm.sim.faulted.run`'s loop without encoding a message. Each injector's decisions
  are drawn up front from its own streams (a drop rule draws once per message it sees, so
  the draws of a rule are its stream's first values, in message order); measurements and
  commands all arrive, so the plant flies every command and no controller bridges a gap. The
  follower's :class:`~swarm.control.formation.BridgingBuffer` runs in array form
  (:func:`swarm.control.kernels.batch_bridge_nb`), one chain position per call (the policy
  needs the predecessor's state of the same tick); the pilot's safe mode is a numpy mask.

Anything else (delay, reorder, corrupt, duplicate, burst, partition rules; drops of
measurements or commands; receive-side rules; solvers other than dnn, pdnn and exact) runs
through the serial path, counted in :data:`STATS`.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from swarm import config as cfg
from swarm.control import kernels as sk
from swarm.control.batch import BatchControllers
from swarm.control.command_hold import ENVELOPE_MARGIN, SAFE_DECEL_MPS2, safe_mode_settings
from swarm.control.controller import Controller
from swarm.control.formation import BridgingBuffer, startup_history
from swarm.faults.injector import COUNTERS, Rule, rules_of_scenario
from swarm.model.reference import trajectory_of
from swarm.model.tracking import tracking_error
from swarm.model.unicycle import apply_limits, rk4_step_all, rk4_step_all_staged
from swarm.model.world import World, spawn_pose
from swarm.sim.result import SimResult, summarize
from swarm.wire import keys

__all__ = ["STATS", "BatchStats", "run_batch"]

RUN_ID = "sim"  # as swarm.sim.faulted: the keys the rules match
SUPPORTED_SOLVERS = ("dnn", "pdnn", "exact")


@dataclass
class BatchStats:
    """What :func:`run_batch` did in this process (cumulative): runs batched, runs that went
    through the serial path, and why."""

    batched: int = 0
    serial: int = 0
    batches: int = 0
    reasons: dict[str, int] = field(default_factory=dict)

    def fallback(self, why: str) -> None:
        self.serial += 1
        self.reasons[why] = self.reasons.get(why, 0) + 1


STATS = BatchStats()


def _mode(sc: cfg.Scenario, kind: str, rules: list[Rule]) -> tuple[str | None, str]:
    """("plain" | "drop_state" | None, why not batched) of a job (rules: all of it)."""
    if kind not in SUPPORTED_SOLVERS:
        return None, f"solver {kind}"
    if not rules:
        return "plain", ""
    ids = range(1, sc.fleet.count + 1)
    for r in rules:
        if r.kind != "drop" or r.side != "publish":
            return None, f"rule {r.kind}:{r.side}"
        for u in ids:
            if r.matches(keys.measurement_key(RUN_ID, u)) or r.matches(keys.command_key(RUN_ID, u)):
                return None, "drop of measurements or commands"
    return "drop_state", ""


def run_batch(
    jobs: Sequence[tuple[cfg.Scenario, Sequence[Rule]]],
    solver: str | None = None,
    *,
    progress: Callable[[int, int], None] | None = None,
    tick_progress: Callable[[int, int], None] | None = None,
    traces: bool = True,
) -> list[SimResult]:
    """Run every job; result i equals ``swarm.api.dispatch(sc, solver, list(rules),
    progress=False)`` of job i (up to the wall times).

    Parameters
    ----------
    jobs : sequence of (Scenario, sequence of Rule)
        The runs; the rules are added to the scenario's own ``[faults]`` rules, as
        :func:`swarm.sim.faulted.run` does.
    solver : {"dnn", "pdnn", "exact", "osqp"} or None
        The QP solver of every run (None: each scenario's ``solver.kind``).
    progress : callable (done, total) or None
        Called with the number of finished jobs as batches and serial runs end.
    tick_progress : callable (tick, ticks) or None
        Called after every tick of each batch (a progress bar for one large run).
    traces : bool
        Whether batched runs keep the leader's network trace (``SimResult.trace``, the
        network's state trajectory at ``solver.trace_tick``, Fig 9): a sweep that keeps only
        summaries skips it (about 7 % of a faulted batch's time). Serial runs always keep it.

    Returns
    -------
    list of SimResult
        In the order of ``jobs``; ``faults`` set for a job with fault rules. The wall times
        (``wall_time_s``, ``solve_time_s``, ``step_time_s``) of a batched run are its share of
        the batch's.
    """
    results: list[SimResult | None] = [None] * len(jobs)
    groups: dict[tuple, list[int]] = {}
    prepared: dict[int, tuple[str, list[Rule], int]] = {}
    serial: list[int] = []
    for j, (sc, rules) in enumerate(jobs):
        kind = solver or sc.solver.kind
        sc_rules, sc_seed = rules_of_scenario(sc)
        given = list(rules)
        # dispatch: given rules -> faulted.run (plus the scenario's); none -> inprocess.run,
        # which hands a scenario with rules of its own to faulted.run.
        all_rules = given + sc_rules
        mode, why = _mode(sc, kind, all_rules)
        if mode is None:
            serial.append(j)
            STATS.fallback(why)
            continue
        seed = sc_seed if sc_seed is not None else sc.scenario.seed
        prepared[j] = (kind, all_rules, seed)
        key = (mode, kind, sc.fleet.count, sc.ticks, sc.scenario.dt_s,
               sc.formation.time_gap_ticks, sc.mpc.horizon_predict, sc.mpc.horizon_control,
               sc.plant.rk4_substeps)  # fmt: skip
        groups.setdefault(key, []).append(j)
    done = 0
    for key, idx in groups.items():
        runner = _run_plain if key[0] == "plain" else _run_drop_state
        outs = runner([jobs[j][0] for j in idx], [prepared[j] for j in idx], tick_progress,
                      traces)  # fmt: skip
        for j, res in zip(idx, outs, strict=True):
            results[j] = res
        STATS.batched += len(idx)
        STATS.batches += 1
        done += len(idx)
        if progress is not None:
            progress(done, len(jobs))
    for j in serial:
        sc, rules = jobs[j]
        results[j] = _serial(sc, solver, list(rules))
        done += 1
        if progress is not None:
            progress(done, len(jobs))
    return results  # type: ignore[return-value]


def _serial(sc: cfg.Scenario, solver: str | None, rules: list[Rule]) -> SimResult:
    """swarm.api.dispatch without its progress bar (this layer is below the API)."""
    from swarm.sim import faulted, inprocess

    if rules:
        return faulted.run(sc, solver, rules=rules)
    return inprocess.run(sc, solver)  # hands a scenario with a [faults] table to faulted.run


class _Batch:
    """The arrays shared by both modes: controllers, plants, per-tick logs, for B runs of N
    UAVs (row b = run r * N + chain index i)."""

    def __init__(self, scs: list[cfg.Scenario], kind: str, traces: bool = True) -> None:
        sc0 = scs[0]
        self.scs, self.kind, self.keep_traces = scs, kind, traces
        self.B, self.N, self.K = len(scs), sc0.fleet.count, sc0.ticks
        self.dt, self.D = sc0.scenario.dt_s, sc0.formation.time_gap_ticks
        self.sub = sc0.plant.rk4_substeps
        B, N, K = self.B, self.N, self.K
        U = self.U = B * N
        protos = [Controller(sc, kind) for sc in scs]
        self.ctrl = BatchControllers([protos[b // N] for b in range(U)])
        self.n_c = self.ctrl.n_c
        self.n_up = max(self.n_c - 1, 0)
        self.chain = np.tile(np.arange(N), B)  # chain index of each row
        self.ids = self.chain + 1
        # Plants: one World per run for its disturbance (random streams), states stacked.
        self.worlds = [World(sc, np.random.default_rng(sc.scenario.seed)) for sc in scs]
        for w, sc in zip(self.worlds, scs, strict=True):
            for i in range(N):
                w.add(i + 1, spawn_pose(sc, i))
        self.states = np.ascontiguousarray(np.concatenate([w.states for w in self.worlds]))
        vs = [sc.vehicle for sc in scs]
        rep = lambda vals: np.repeat(np.asarray(vals, dtype=float), N)  # noqa: E731
        self.v_min, self.v_max = rep([v.v_min_mps for v in vs]), rep([v.v_max_mps for v in vs])
        self.w_max = rep([v.omega_max_radps for v in vs])
        # Leader references of ticks 0 .. K + Nc (a trajectory per distinct configuration).
        cache: dict[str, np.ndarray] = {}
        self.lref = []
        for sc in scs:
            traj = trajectory_of(sc)
            k = repr(traj)
            if k not in cache:
                cache[k] = np.array([traj.at(t * self.dt) for t in range(K + self.n_c + 1)])
            self.lref.append(cache[k])
        self.lref_all = np.stack(self.lref)  # (B, K + Nc + 1, 5)
        # Disturbance specs: the deterministic ones are evaluated once per distinct spec.
        self.dist_groups: dict[str, list[int]] = {}
        for r, w in enumerate(self.worlds):
            spec = w.disturbance.spec
            k = "random" + str(r) if spec.model == "random" else repr(spec)
            self.dist_groups.setdefault(k, []).append(r)
        # Logs.
        self.ref = np.zeros((K, U, 5))
        self.err = np.zeros((K, U, 3))
        self.cmd = np.zeros((K, U, 2))
        self.applied = np.zeros((K, U, 2))
        self.d = np.zeros((K, U, 2))
        self.d_hat = np.zeros((K, U, 2))
        self.u = np.zeros((K, U, 2))
        self.u_c = np.zeros((K, U, 2))
        self.status = np.zeros((K, U), dtype=np.int32)
        self.iters = np.zeros((K, U), dtype=np.int64)
        self.resid = np.zeros((K, U))
        self.pose = np.zeros((K + 1, U, 3))
        self.pose[0] = self.states
        self.traces: list[np.ndarray | None] = [None] * B
        self.step_time = np.zeros(K)
        # Step inputs.
        self.pv = np.zeros((U, max(self.n_up, 1), 2))
        self.npv = np.zeros(U, dtype=np.int64)
        self.rf = np.zeros((U, max(self.n_up, 1), 5))
        self.nrf = np.zeros(U, dtype=np.int64)
        self.refs = np.zeros((U, 5))
        self.t0 = time.perf_counter()

    def step(self, k: int, rows: np.ndarray, pose: np.ndarray) -> None:
        """Controller steps of ``rows`` at tick k; logs them."""
        c = self.ctrl
        self.step_time[k] += c.step(rows, pose, self.refs, self.pv, self.npv, self.rf, self.nrf)
        o = c.out[rows]
        self.ref[k, rows] = self.refs[rows]
        self.err[k, rows] = o[:, sk.O_E : sk.O_E + 3]
        self.u[k, rows] = o[:, sk.O_U : sk.O_U + 2]
        self.u_c[k, rows] = o[:, sk.O_UC : sk.O_UC + 2]
        self.d_hat[k, rows] = -o[:, sk.O_DHAT : sk.O_DHAT + 2]
        self.status[k, rows] = c.status[rows]
        self.iters[k, rows] = c.iters[rows]
        self.resid[k, rows] = c.resid[rows]
        if self.keep_traces and k == self.scs[0].solver.trace_tick:
            self._traces(rows)

    def _traces(self, rows: np.ndarray) -> None:
        """network_trace of every run's leader (its QP of this tick), as the serial runs."""
        from swarm.qp.primal_dual import solve_with_trajectory

        c = self.ctrl
        for b in rows.tolist():
            if self.chain[b] != 0:
                continue
            r = b // self.N
            if self.scs[r].solver.trace_tick != self.scs[0].solver.trace_tick:
                continue
            self.traces[r] = solve_with_trajectory(
                c.P[b], c.q[b], c.G[b], c.h[b], c.lb[b], c.ub[b], tol=self.scs[r].solver.tol
            )

    def plant(self, k: int, cmds: np.ndarray) -> None:
        """World.step of every run with commands (U, 2); logs cmd, applied, d, pose."""
        N, dt, sub = self.N, self.dt, self.sub
        t0 = k * dt
        U = self.U
        d = np.empty((U, 2))
        staged = []  # (runs, (2 sub, N, 2) disturbances at the RK4 stages) per time-varying group
        ids = np.arange(1, N + 1)
        for runs in self.dist_groups.values():
            dist = self.worlds[runs[0]].disturbance
            dr = dist.sample(t0, ids)  # a random model's group is one run (its streams)
            d.reshape(self.B, N, 2)[runs] = dr
            if dist.time_varying:
                t = t0 + np.arange(1, 2 * sub + 1) * (0.5 * dt / sub)
                staged.append((runs, dist.at_times(t, ids)))
        v, w = apply_limits(cmds[:, 0] + d[:, 0], cmds[:, 1] + d[:, 1], self.v_min, self.v_max,
                            self.w_max)  # fmt: skip
        self.cmd[k] = cmds
        self.d[k] = d
        self.applied[k] = np.column_stack([v, w])
        plain = np.ones(self.B, dtype=bool)
        if staged:
            runs = np.concatenate([np.asarray(r) for r, _ in staged])
            # (2 sub, R, N, 2): each group's stages evaluated once, repeated over its runs
            ds = np.concatenate(
                [np.broadcast_to(x[:, None], (2 * sub, len(r), N, 2)) for r, x in staged], axis=1
            ).reshape(2 * sub, len(runs) * N, 2)  # rows in `runs` order: RK4 is per row
            rows = (runs[:, None] * N + np.arange(N)).ravel()
            c = cmds[rows]
            vst, wst = apply_limits(c[None, :, 0] + ds[:, :, 0], c[None, :, 1] + ds[:, :, 1],
                                    self.v_min[rows], self.v_max[rows],
                                    self.w_max[rows])  # fmt: skip
            same = ((vst == v[rows]) & (wst == w[rows])).reshape(2 * sub, len(runs), N)
            staged_runs = ~same.all(axis=(0, 2))
            if staged_runs.any():
                sr = runs[staged_runs]
                plain[sr] = False
                sel = np.repeat(staged_runs, N)
                srow = rows[sel]
                v_st = np.empty((len(srow), 2 * sub + 1))
                w_st = np.empty((len(srow), 2 * sub + 1))
                v_st[:, 0], w_st[:, 0] = v[srow], w[srow]
                v_st[:, 1:], w_st[:, 1:] = vst[:, sel].T, wst[:, sel].T
                st = np.ascontiguousarray(self.states[srow])
                rk4_step_all_staged(st, v_st, w_st, dt, sub)
                self.states[srow] = st
        prow = np.repeat(plain, N)
        if prow.all():
            rk4_step_all(self.states, v, w, dt, sub)
        elif prow.any():
            st = np.ascontiguousarray(self.states[prow])
            rk4_step_all(st, np.ascontiguousarray(v[prow]), np.ascontiguousarray(w[prow]), dt, sub)
            self.states[prow] = st
        self.pose[k + 1] = self.states

    def results(self, faults: list | None = None) -> list[SimResult]:
        wall = time.perf_counter() - self.t0
        N, K = self.N, self.K
        share = self.step_time / self.U  # (K,) per controller step
        out = []
        for r, sc in enumerate(self.scs):
            s = slice(r * N, (r + 1) * N)

            def cp(a: np.ndarray, s: slice = s) -> np.ndarray:
                return np.ascontiguousarray(a[:, s])

            step_t = np.repeat(share[:, None], N, axis=1)
            res = SimResult(
                sc, self.kind, list(range(1, N + 1)), np.arange(K) * sc.scenario.dt_s,
                cp(self.pose), cp(self.ref), cp(self.err), cp(self.cmd), cp(self.applied),
                cp(self.d), cp(self.d_hat), cp(self.u), cp(self.u_c), cp(self.status),
                cp(self.iters), cp(self.resid), step_t.copy(), step_t,
                wall_time_s=wall / self.B, trace=self.traces[r],
            )  # fmt: skip
            if faults is not None:
                res.faults = faults[r]
            res.metrics = summarize(res)
            out.append(res)
        return out


def _run_plain(
    scs: list[cfg.Scenario], prep: list[tuple], tick_progress=None, traces: bool = True
) -> list[SimResult]:
    """swarm.sim.inprocess.run of every scenario, in lockstep."""
    bt = _Batch(scs, prep[0][0], traces)
    N, K, D, U = bt.N, bt.K, bt.D, bt.U
    hist = np.zeros((K, U, 5))  # what each UAV broadcast at tick k: pose, v, omega
    leader = np.flatnonzero(bt.chain == 0)
    follower = np.flatnonzero(bt.chain > 0)
    # A follower's reference of tick k is its predecessor's broadcast of k - D, or before tick
    # D the start-up history run back from its broadcast of tick 0: at tick 0 (and with D = 0)
    # the chain steps in order, one position per call; otherwise all at once.
    chained = [np.flatnonzero(bt.chain == i) for i in range(N)]
    together = [np.arange(U)]
    dt = bt.dt
    for k in range(K):
        phases = chained if k == 0 or D == 0 else together
        bt.refs[leader] = bt.lref_all[:, k]
        cmds = np.zeros((U, 2))
        for rows in phases:
            fol = np.intersect1d(rows, follower)
            if len(fol):
                if k >= D:
                    bt.refs[fol] = hist[k - D, fol - 1]
                else:  # the start-up history (PredecessorBuffer._startup_reference)
                    for b in fol.tolist():
                        s0 = hist[0, b - 1]
                        bt.refs[b] = startup_history(s0, D - k, dt, float(s0[3]))
            pose = bt.states.copy()
            bt.step(k, rows, pose)
            o = bt.ctrl.out[rows]
            cmds[rows, 0], cmds[rows, 1] = o[:, sk.O_V], o[:, sk.O_W]
            hist[k, rows, :3] = pose[rows]
            hist[k, rows, 3:] = cmds[rows]
        bt.plant(k, cmds)
        if tick_progress is not None:
            tick_progress(k + 1, K)
    return bt.results()


def _drop_decisions(sc: cfg.Scenario, rules: list[Rule], seed: int) -> tuple[np.ndarray, list]:
    """(keep (K, N) bool: whether agent u's AgentState of tick k is delivered, the
    injectors' report entries) for rules that drop only states: agent u publishes a command
    and a state every tick (every measurement arrives), each rule draws once per message it
    sees, in order (FaultInjector._rule), so rule after rule over all messages is the same."""
    import zlib

    n, k_total = sc.fleet.count, sc.ticks
    keep = np.ones((k_total, n), dtype=bool)
    texts = [r.text for r in rules]
    zero = dict.fromkeys(COUNTERS, 0)
    plant = [dict(zero) for _ in rules]  # no rule matches a measurement
    entries = [{"role": "plant", "uav_id": 0, "rules": texts, "counters": plant}]
    role = zlib.crc32(b"agent")
    for u in range(1, n + 1):
        counters = []
        alive = np.ones(k_total, dtype=bool) if u < n else np.zeros(k_total, dtype=bool)
        key = keys.state_key(RUN_ID, u)
        for i, r in enumerate(rules):
            c = dict(zero)
            if r.matches(key) and u < n:
                rng = np.random.default_rng([seed if r.seed is None else r.seed, i, role, u])
                at = np.flatnonzero(alive)
                draws = rng.random(len(at))
                dropped = at[draws < r.params["p"]]
                alive[dropped] = False
                c["dropped"] = len(dropped)
            counters.append(c)
        if u < n:
            keep[:, u - 1] = alive
        entries.append({"role": "agent", "uav_id": u, "rules": texts, "counters": counters})
    return keep, entries


def _run_drop_state(
    scs: list[cfg.Scenario], prep: list[tuple], tick_progress=None, traces: bool = True
) -> list[SimResult]:
    """swarm.sim.faulted.run of every scenario (state drops only), in lockstep."""
    from swarm.sim.faulted import FaultReport

    bt = _Batch(scs, prep[0][0], traces)
    N, K, D, U, dt, n_up = bt.N, bt.K, bt.D, bt.U, bt.dt, bt.n_up
    keep = np.zeros((K, U), dtype=bool)
    entries = []
    for r, (sc, (_, rules, seed)) in enumerate(zip(scs, prep, strict=True)):
        kp, ent = _drop_decisions(sc, rules, seed)
        keep[:, r * N : (r + 1) * N] = kp
        entries.append(ent)
    # Each follower's bridging buffer (row b: the states of row b - 1 it received).
    rec = np.zeros((U, K), dtype=np.uint8)
    st = np.zeros((U, K, 5))
    fls = np.zeros((U, K), dtype=np.uint8)  # speeds flown (never: every command arrives)
    fl = np.zeros((U, K, 2))
    latest = np.full(U, -1, dtype=np.int64)
    has = np.ones(U, dtype=np.int64)
    stale = np.zeros(U, dtype=np.int64)
    ahead = np.zeros((U, max(n_up, 1), 5))
    nahead = np.zeros(U, dtype=np.int64)
    safe_after = np.repeat([safe_mode_settings(sc)[0] for sc in scs], N)
    loiter = np.repeat([safe_mode_settings(sc)[1] for sc in scs], N)
    last_v = bt.v_min.copy()
    phases = [np.flatnonzero(bt.chain == i) for i in range(N)]
    lref = bt.lref_all
    for k in range(K):
        cmds = np.zeros((U, 2))
        pose = bt.states.copy()
        for i, rows in enumerate(phases):
            if i == 0:
                bt.refs[rows] = lref[:, k]
                stale[rows] = 0
                has[rows] = 1
                if n_up:
                    bt.rf[rows, :n_up] = lref[:, k + 1 : k + 1 + n_up]
                bt.nrf[rows] = n_up
                bt.npv[rows] = 0  # the leader's plan holds the speeds
            else:
                if k >= D:
                    sk.batch_bridge_nb(rows, k, D, n_up, dt, rec, st, fls, fl, latest, bt.refs,
                                       has, stale, ahead, nahead)  # fmt: skip
                else:
                    _startup_rows(rows, k, D, n_up, dt, rec, st, latest, bt.refs, has, stale,
                                  ahead, nahead)  # fmt: skip
                m = nahead[rows]
                bt.rf[rows] = ahead[rows]
                bt.nrf[rows] = m
                bt.pv[rows] = ahead[rows, :, 3:5]
                bt.npv[rows] = m
            safe = (has[rows] == 1) & (stale[rows] * dt > safe_after[rows])
            noref = has[rows] == 0
            go = rows[~safe & ~noref]
            if len(go):
                bt.step(k, go, pose)
                o = bt.ctrl.out[go]
                cmds[go, 0], cmds[go, 1] = o[:, sk.O_V], o[:, sk.O_W]
            if safe.any() or noref.any():
                sr = rows[safe]
                dv = SAFE_DECEL_MPS2 * dt
                lv = last_v[sr]
                cmds[sr, 0] = np.minimum(np.maximum(loiter[sr], lv - dv), lv + dv)
                nr = rows[noref]
                cmds[nr, 0] = bt.v_min[nr]
                cmds[np.r_[sr, nr], 1] = 0.0
                for b in sr.tolist():  # the true tracking error all the same (metrics)
                    bt.ref[k, b] = bt.refs[b]
                    bt.err[k, b] = tracking_error(bt.refs[b], pose[b])
            last_v[rows] = cmds[rows, 0]
            if i + 1 < N:  # the states reach the next chain position before it steps
                nxt = rows + 1
                got = keep[k, rows]
                dst = nxt[got]
                rec[dst, k] = 1
                st[dst, k, :3] = pose[rows[got]]
                st[dst, k, 3:] = cmds[rows[got]]
                latest[dst] = k
        mg = ENVELOPE_MARGIN
        ok = (np.abs(cmds[:, 1]) <= bt.w_max + mg) & (cmds[:, 0] >= bt.v_min - mg)
        ok &= cmds[:, 0] <= bt.v_max + mg
        if not ok.all():  # the plant would reject it: not modelled here
            raise RuntimeError("a command outside the envelope in a batched run")
        bt.plant(k, cmds)
        if tick_progress is not None:
            tick_progress(k + 1, K)
    # Every message but the dropped states arrives: no command is missed, held or rejected.
    faults = [FaultReport(injectors=ent) for ent in entries]
    return bt.results(faults)


def _startup_rows(rows, k, D, n_up, dt, rec, st, latest, REF, HAS, STALE, AHEAD, NAHEAD) -> None:
    """Ticks k < D: the follower's BridgingBuffer itself (start-up history), per row."""
    for b in rows.tolist():
        buf = BridgingBuffer(D, dt)
        for t in range(k + 1):
            if rec[b, t]:
                buf.push(t, st[b, t])
        br = buf.reference(k)
        if br is None:
            HAS[b] = 0
        else:
            HAS[b], REF[b], STALE[b] = 1, br.ref, br.predicted_ticks
        up = buf.upcoming(k, n_up)
        NAHEAD[b] = len(up)
        for j, row in enumerate(up):
            AHEAD[b, j] = row
