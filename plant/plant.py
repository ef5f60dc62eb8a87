"""``swarm plant``: owns the true states, the disturbances and the clock (docs/design.md).

Per tick k: publish every UAV's measurement, collect the commands for k (lockstep: until all
live agents answered or the deadline passed, then fly the UAV's policy or plan on its true
pose (``swarm.control.command_hold``) and count a miss; real time: until the tick's wall-clock end),
integrate (``swarm.model.world``), publish the truth.
Agents join through a queryable and are watched through liveliness tokens.
"""

from __future__ import annotations

import argparse
import collections
import json
import logging
import math
import queue
import signal
import sys
import threading
import time
from dataclasses import dataclass, field

import numpy as np
from swarm.plant.membership import Chain, JoinRefused

from swarm import config as cfg
from swarm.control.command_hold import CommandHold, in_envelope, safe_mode_settings
from swarm.faults.injector import injector_from_args
from swarm.model.metrics import RunSummary, min_separation, uav_metrics
from swarm.model.world import World, spawn_pose
from swarm.runtime.cpu_latency import cpu_latency_request
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.proto import swarm_pb2 as pb
from swarm.wire.transport import Bus, TransportError, drain

log = logging.getLogger("swarm.plant")

JOIN_TOKEN_TIMEOUT_S = 120.0  # a joined agent declares its liveliness token within this
DEPARTURE_GRACE_S = 3.0  # default: a token must stay gone this long (router restarts drop tokens)


@dataclass
class UavLog:
    """Per-tick telemetry of one UAV, for the run summary."""

    ticks: list[int] = field(default_factory=list)
    err_xy: list[tuple[float, float]] = field(default_factory=list)
    u: list[tuple[float, float]] = field(default_factory=list)
    iterations: list[int] = field(default_factory=list)
    solve_time_s: list[float] = field(default_factory=list)
    mpc_ran: list[bool] = field(default_factory=list)  # False: the approach law flew the tick


class Plant:
    """The plant's state machine; I/O goes through ``bus`` (a :class:`swarm.wire.transport.Bus`)."""

    def __init__(
        self,
        sc: cfg.Scenario,
        bus: Bus,
        run_id: str,
        *,
        realtime: bool = False,
        speed: float = 1.0,
        min_agents: int | None = None,
        join_timeout_s: float = 120.0,
        deadline_s: float = 2.0,
        departure_grace_s: float = DEPARTURE_GRACE_S,
        command_timeout_s: float = 2.0,
    ) -> None:
        self.departure_grace_s = departure_grace_s
        self.sc, self.bus, self.run_id = sc, bus, run_id
        self.realtime, self.speed = realtime, speed
        self.min_agents = min_agents or sc.fleet.count
        self.join_timeout_s, self.deadline_s = join_timeout_s, deadline_s
        self.dt = sc.scenario.dt_s
        self.world = World(sc, np.random.default_rng(sc.scenario.seed))
        self.chain = Chain()
        self.lock = threading.Lock()
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()  # cheaper than Queue per message
        self.drops = msg.DropCounter()
        self.scenario_text = cfg.dumps(sc)
        self.tick = 0
        self.alive: set[int] = set()
        self.gone_since: dict[int, float] = {}
        self.pending_add: list[tuple[int, np.ndarray]] = []
        self.logs: dict[int, UavLog] = {}
        # (uav, tick) -> what the summary needs of the Telemetry its command carried (a
        # duplicate once; the values, not the message, which would keep the whole command)
        self._telemetry: dict[tuple[int, int], tuple] = {}  # (xe, ye, u1, u2, its, ns, status)
        self.misses_by_uav: collections.Counter[int] = collections.Counter()
        self.commands_rejected = 0
        self.departures: list[int] = []
        self.joins: list[int] = []
        self.positions: list[dict[int, tuple[float, float]]] = []
        self.truth: list[dict[int, np.ndarray]] = []  # pose of each UAV at each tick
        self.stop = threading.Event()
        self.progress = False
        self.held: set[int] = set()  # UAVs whose last sample ran on a held command
        self.assigned: dict[tuple[str, int], tuple[int, np.ndarray]] = {}  # (name, pid) -> id
        self.agent_names: dict[int, str] = {}  # uav id -> the name of the agent flying it
        self.joined_at: dict[int, float] = {}
        _, loiter_mps = safe_mode_settings(sc)
        # A missing command: the UAV's policy on its true pose, else its plan
        # (swarm.control.command_hold).
        self.hold = CommandHold(
            self.dt, command_timeout_s, loiter_mps, sc.vehicle, (sc.mpc.du_min, sc.mpc.du_max)
        )

    @property
    def command_misses(self) -> int:
        """Commands missed (held), all UAVs."""
        return self.misses_by_uav.total()

    # ------------------------------------------------------------------ membership
    def on_join(self, payload: bytes) -> bytes:
        """Queryable handler (Zenoh thread): assign an id, a predecessor and a spawn pose."""
        try:
            req = msg.decode(msg.JoinRequest, payload, run_id=self.run_id)
        except msg.DecodeError as err:
            if self.drops.record(err):
                log.warning("dropping malformed join request (%d bytes): %s", len(payload), err)
            return self._reply(False, f"malformed join request: {err}")
        role = "leader" if req.role == pb.ROLE_LEADER else "follower"
        who = (req.agent_name, req.pid)
        with self.lock:
            again = self.assigned.get(who)
            if again is not None and again[0] in self.chain:
                # The agent asked again (its first reply was late): the same answer, not a
                # second UAV that would never fly.
                uid, pose = again
                return self._reply(True, "", uid, role, self.chain.predecessor(uid), pose)
            try:
                a = self.chain.join(role, req.requested_id)
            except JoinRefused as exc:
                return self._reply(False, str(exc))
            pose = self._spawn_pose(a.uav_id)
            self.assigned[who] = (a.uav_id, pose)
            self.joined_at[a.uav_id] = time.monotonic()
            self.agent_names[a.uav_id] = req.agent_name
            self.pending_add.append((a.uav_id, pose))
            self.joins.append(a.uav_id)
            log.info(
                "UAV %d joined as %s behind %d (%s)",
                a.uav_id,
                role,
                a.predecessor_id,
                req.agent_name,
            )
            return self._reply(True, "", a.uav_id, role, a.predecessor_id, pose)

    def _spawn_pose(self, uav_id: int) -> np.ndarray:
        idx = self.chain.order.index(uav_id)
        if self.tick == 0 and not self.world.uav_ids:  # before the run: the scenario's poses
            return spawn_pose(self.sc, idx)
        # Mid-run: behind the current tail, on its heading. The tail may have joined since the
        # last tick and not fly yet: two agents joining between the same ticks spawned on one
        # spot (seen: two cut-off followers rejoining together, minimum separation 0 m).
        poses = {u: self.world.pose(u) for u in self.world.uav_ids}
        poses.update((u, pose) for u, pose in self.pending_add if u in self.chain)
        tail = [u for u in self.chain.order if u != uav_id and u in poses]
        if not tail:
            return spawn_pose(self.sc, idx)
        p = poses[tail[-1]]
        back = self.sc.fleet.spawn_spacing_m
        return np.array([p[0] - back * math.cos(p[2]), p[1] - back * math.sin(p[2]), p[2]])

    def _reply(self, ok, reason, uav_id=0, role="follower", pred=0, pose=(0.0, 0.0, 0.0)) -> bytes:
        reply = msg.new(
            msg.JoinReply,
            self.run_id,
            self.tick,
            self._stamp_ns(),
            accepted=ok,
            reason=reason,
            uav_id=uav_id,
            role=pb.ROLE_LEADER if role == "leader" else pb.ROLE_FOLLOWER,
            predecessor_id=pred,
            scenario_toml=self.scenario_text if ok else "",
        )
        if ok:
            reply.spawn.x_m, reply.spawn.y_m, reply.spawn.theta_rad = (float(v) for v in pose)
        return msg.encode(reply)

    def on_liveliness(self, key: str, alive: bool) -> None:
        try:
            parsed = keys.parse_key(key)
        except keys.InvalidKeyError:
            return
        if parsed.uav_id is None:
            return
        with self.lock:
            if alive:
                self.alive.add(parsed.uav_id)
                self.gone_since.pop(parsed.uav_id, None)
            else:
                self.alive.discard(parsed.uav_id)
                if parsed.uav_id in self.chain:
                    self.gone_since.setdefault(parsed.uav_id, time.monotonic())

    def _forget_silent_joins(self) -> None:
        """An agent that joined but never declared its token (it died in between) leaves."""
        now = time.monotonic()
        with self.lock:
            for uid, t in list(self.joined_at.items()):
                if uid in self.alive:
                    del self.joined_at[uid]
                elif now - t > JOIN_TOKEN_TIMEOUT_S and uid in self.chain:
                    del self.joined_at[uid]
                    self.gone_since.setdefault(uid, 0.0)
                    log.warning("UAV %d joined but never showed its token: removed", uid)

    def _apply_membership(self, adds: bool = True) -> None:
        """Between ticks: add joined UAVs, remove departed ones, publish the topology."""
        changed, departed, joined = False, [], []
        with self.lock:
            now = time.monotonic()
            for uid, since in list(self.gone_since.items()):
                if now - since >= self.departure_grace_s or self.stop.is_set():
                    del self.gone_since[uid]
                    succ = self.chain.leave(uid)
                    self.alive.discard(uid)
                    if uid in self.world.uav_ids:
                        self.world.remove(uid)
                    self.hold.forget(uid)
                    departed.append(uid)
                    self.departures.append(uid)
                    log.warning(
                        "UAV %d departed at tick %d; successor %s re-links", uid, self.tick, succ
                    )
                    changed = True
            for uid, pose in self.pending_add if adds else ():
                if uid in self.chain and uid not in self.world.uav_ids:
                    self.world.add(uid, pose)
                    joined.append(uid)
                    changed = True
                    log.info("UAV %d flies from tick %d", uid, self.tick)
            if adds:
                self.pending_add.clear()
            links = self.chain.links()
        if changed:
            self._publish_topology(links, departed, joined)

    def _publish_topology(self, links, departed, joined) -> None:
        self.bus.put(keys.topology_key(self.run_id), self._topology(links, departed, joined))

    def _topology(self, links, departed=(), joined=(), reason="membership") -> bytes:
        m = msg.new(msg.Topology, self.run_id, self.tick, self._stamp_ns(), reason=reason)
        for u, p in links:
            m.links.add(uav_id=u, predecessor_id=p, agent_name=self.agent_names.get(u, ""))
        m.departed.extend(departed)
        m.joined.extend(joined)
        return msg.encode(m)

    def on_topology_query(self, payload: bytes) -> bytes:
        """Queryable handler (Zenoh thread): the chain now. An agent that hears nothing for a
        while asks: a topology that removed its UAV may have been published while it was
        hung or cut off."""
        with self.lock:
            links = self.chain.links()
        return self._topology(links, reason="query")

    # ------------------------------------------------------------------ the run
    def _stamp_ns(self) -> int:
        return round(self.tick * self.dt * 1e9)

    def wait_for_agents(self) -> None:
        t_end = time.monotonic() + self.join_timeout_s
        log.info("waiting for %d agents (run %s)", self.min_agents, self.run_id)
        while True:
            with self.lock:
                n = len(self.chain)
                # An agent declares its token after subscribing: once every token is seen, no
                # agent can miss tick 0.
                ready = n >= self.min_agents and all(u in self.alive for u in self.chain.order)
            if ready:
                break
            if time.monotonic() > t_end:
                raise TimeoutError(
                    f"only {n} of {self.min_agents} agents joined within {self.join_timeout_s:g} s "
                    f"(is the router reachable, are the agents started with --run-id "
                    f"{self.run_id}?)"
                )
            if self.stop.wait(0.02):
                return
            self._forget_silent_joins()
            self._apply_membership(adds=False)  # an agent may die before the start
        with self.lock:  # initial poses follow the chain order, whoever joined first
            self.pending_add = [(u, spawn_pose(self.sc, i)) for i, u in enumerate(self.chain.order)]
        self._apply_membership()
        info = msg.new(
            msg.ScenarioInfo, self.run_id, 0, 0, name=self.sc.scenario.name,
            scenario_toml=self.scenario_text, seed=self.sc.scenario.seed,
        )  # fmt: skip
        self.bus.put(keys.scenario_key(self.run_id), msg.encode(info))
        # Followers that joined before their predecessor re-subscribe on this topology; give
        # the new subscriptions time to reach the router before tick 0 (lockstep determinism).
        time.sleep(0.2)

    def run(self) -> RunSummary:
        t_wall = time.perf_counter()
        # Load the integrator's compiled code now, not during the first (real-time) tick.
        scratch = World(self.sc, np.random.default_rng(0))
        scratch.add(1, np.zeros(3))
        scratch.step(0, np.zeros((1, 2)))
        self.wait_for_agents()
        self.tick_times: list[float] = []
        t_start = time.monotonic()
        for k in range(self.sc.ticks):
            if self.stop.is_set():
                break
            self.tick = k
            self._forget_silent_joins()
            self._apply_membership()
            t_tick = time.perf_counter()
            ids = list(self.world.uav_ids)
            with self.lock:
                preds = {u: self.chain.predecessor(u) for u in ids}
            self.truth.append({u: self.world.pose(u) for u in ids})
            for u in ids:
                p = self.world.pose(u)
                m = msg.new(
                    msg.Measurement,
                    self.run_id,
                    k,
                    self._stamp_ns(),
                    u,
                    predecessor_id=preds[u],
                    command_held=u in self.held,
                    applied_v_mps=self.hold.command(u)[0],
                    applied_omega_radps=self.hold.command(u)[1],
                    x_m=p[0],
                    y_m=p[1],
                    theta_rad=p[2],
                    sim_time_s=k * self.dt,
                )
                # Not validated again at the sender (27 % of a tick's Python, measured): every
                # receiver validates, and these fields come from the integrator.
                self.bus.put(keys.measurement_key(self.run_id, u), msg.encode(m, check=False))
            got = self._collect_commands(k, set(ids), t_start)
            self.tick_times.append(time.perf_counter() - t_tick)
            cmds = np.zeros((len(ids), 2))
            missed = []
            for i, u in enumerate(ids):
                if u in got:
                    self.hold.received(u, *got[u])
                else:
                    self.misses_by_uav[u] += 1
                    missed.append(u)
                    self.hold.missed(u, self.world.pose(u))
                cmds[i] = self.hold.command(u)
            self.held = set(missed)
            self.world.step(k, cmds)
            if k == 0:
                t_start = time.monotonic()  # the real-time clock starts after tick 0
            self._publish_truth(k, ids, missed)
            if self.progress and (k % 10 == 9 or k + 1 == self.sc.ticks):
                print(f"PROGRESS {k + 1} {self.sc.ticks}", flush=True)
        # Late commands of the last tick (for their telemetry).
        self._drain_inbox(0.3)
        self.wall_time_s = time.perf_counter() - t_wall
        summary = self.summary()
        self.bus.put(keys.summary_key(self.run_id), msg.encode(self._summary_msg(summary)))
        return summary

    def _collect_commands(
        self, k: int, ids: set[int], t_start: float
    ) -> dict[int, tuple[float, float, list]]:
        got: dict[int, tuple[float, float, list, list]] = {}  # uav -> (v, omega, plan, policy)
        # Real time starts once every UAV sent its first command (tick 0 is waited for as in
        # lockstep): a UAV without any command would stand still while the others fly on.
        lockstep = not self.realtime or k == 0
        if lockstep:
            t_end = time.monotonic() + self.deadline_s
        else:
            t_end = t_start + k * self.dt / self.speed
        while True:
            with self.lock:
                # Only live UAVs are waited for; a departing one is held, not waited on.
                waiting = {u for u in ids if u not in self.gone_since} - set(got)
            if lockstep and not waiting:
                return got
            left = t_end - time.monotonic()
            if left <= 0:
                return got
            for item in drain(self.inbox, min(left, 0.05)):
                self._handle(item, k, got)

    def _drain_inbox(self, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            items = drain(self.inbox, 0.05)
            for item in items:
                self._handle(item, self.tick, {})
            if not items:
                break

    def _handle(self, item, k: int, got: dict) -> None:
        tag, _key, payload = item
        if tag == "command":
            c = msg.try_decode(msg.Command, payload, self.drops, run_id=self.run_id, log=log)
            if c is None:
                return
            u, tk = c.header.uav_id, c.header.tick
            if c.HasField("telemetry") and u in self.world.uav_ids:  # a late command's too
                t = c.telemetry
                self._telemetry[(u, tk)] = (t.error.xe_m, t.error.ye_m, t.u[0], t.u[1],
                                            t.solver_iterations, t.solve_time_ns,
                                            t.solver_status)  # fmt: skip
            if u not in self.world.uav_ids or tk != k:
                return  # late (already held) or not flying: not an error
            # Commands outside the physical envelope are rejected, never integrated; NaN/inf
            # never decode.
            if not in_envelope(self.sc.vehicle, c.v_mps, c.omega_radps):
                self.commands_rejected += 1
                if self.drops.record("Command.out_of_range"):
                    log.warning(
                        "rejecting out-of-range command from UAV %d: v=%g omega=%g",
                        u,
                        c.v_mps,
                        c.omega_radps,
                    )
                return
            plan = list(zip(c.plan_v_mps, c.plan_omega_radps, strict=True))  # equal (decode)
            got[u] = (c.v_mps, c.omega_radps, plan, msg.policy_of(c))  # decoded if needed

    def _log_telemetry(self) -> None:
        """The telemetry of the commands received (a lost command's is lost with it), in tick
        order, into the per-UAV logs of the summary."""
        kept, self._telemetry = self._telemetry, {}
        for (uav, tick), (xe, ye, u1, u2, iterations, solve_ns, status) in sorted(kept.items()):
            lg = self.logs.setdefault(uav, UavLog())
            lg.ticks.append(tick)
            lg.err_xy.append((xe, ye))
            lg.u.append((u1, u2))
            lg.iterations.append(iterations)
            lg.solve_time_s.append(solve_ns * 1e-9)
            lg.mpc_ran.append(status != pb.SOLVER_STATUS_NOT_RUN)

    def _publish_truth(self, k: int, ids: list[int], missed: list[int]) -> None:
        m = msg.new(msg.PlantState, self.run_id, k, self._stamp_ns(), sim_time_s=k * self.dt)
        pose_k = self.truth[-1]
        for i, u in enumerate(ids):
            p = pose_k[u]
            m.uavs.add(
                uav_id=u,
                x_m=p[0],
                y_m=p[1],
                theta_rad=p[2],
                v_applied_mps=self.world.last_applied[i, 0],
                omega_applied_radps=self.world.last_applied[i, 1],
                d_v=self.world.last_d[i, 0],
                d_omega=self.world.last_d[i, 1],
                command_missed=u in missed,
            )
        self.bus.put(keys.plant_state_key(self.run_id), msg.encode(m, check=False))

    # ------------------------------------------------------------------ summary
    def summary(self) -> RunSummary:
        self._log_telemetry()
        sc = self.sc
        u_min, u_max = np.asarray(sc.mpc.u_min), np.asarray(sc.mpc.u_max)
        uavs = []
        for uid in sorted(self.logs):
            lg = self.logs[uid]
            order = np.argsort(lg.ticks, kind="stable")
            t_s = np.asarray(lg.ticks)[order] * self.dt
            uavs.append(
                uav_metrics(
                    uid,
                    t_s,
                    np.asarray(lg.err_xy)[order],
                    np.asarray(lg.u)[order],
                    u_min,
                    u_max,
                    np.asarray(lg.iterations)[order],
                    np.asarray(lg.solve_time_s)[order],
                    sc.scenario.duration_s,
                    np.asarray(lg.mpc_ran, dtype=bool)[order],
                )
            )
        ids, pose = self.trajectory()
        pos = pose[:, :, :2]
        return RunSummary(
            scenario=sc.scenario.name,
            solver=sc.solver.kind,
            ticks=len(self.truth),
            wall_time_s=getattr(self, "wall_time_s", 0.0),
            min_separation_m=min_separation(pos) if len(ids) > 1 else float("inf"),
            uavs=uavs,
        )

    def _summary_msg(self, s: RunSummary):
        m = msg.new(
            msg.RunSummary,
            self.run_id,
            self.tick,
            self._stamp_ns(),
            scenario=s.scenario,
            solver=s.solver,
            ticks=s.ticks,
            wall_time_s=s.wall_time_s,
            min_separation_m=s.min_separation_m if math.isfinite(s.min_separation_m) else 0.0,
            command_misses=self.command_misses,
            departures=len(self.departures),
        )
        for u in s.uavs:
            msg.add_uav_summary(m, u)
        return m

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """(ids (N,), poses (K, N, 3)) of every UAV that flew (NaN where absent)."""
        ids = sorted(self.chain.ever)
        pos = np.full((len(self.truth), len(ids), 3), np.nan)
        for k, poses in enumerate(self.truth):
            for j, u in enumerate(ids):
                if u in poses:
                    pos[k, j] = poses[u]
        return np.asarray(ids), pos


def serve(args: argparse.Namespace, sc: cfg.Scenario) -> int:
    run_id = keys.validate_run_id(args.run_id)
    with Bus(
        mode=args.mode,
        connect=args.connect,
        listen=args.listen,
        config_file=args.zenoh_config,
        linger_s=0.5,  # the summary and the last counters reach everyone before the close
        faults=injector_from_args(args, sc, "plant"),
    ) as bus:
        plant = Plant(
            sc,
            bus,
            run_id,
            realtime=args.realtime,
            speed=args.speed,
            min_agents=args.min_agents,
            join_timeout_s=args.join_timeout,
            deadline_s=args.deadline_ms / 1000.0,
            departure_grace_s=args.departure_grace,
            command_timeout_s=args.command_timeout,
        )
        plant.progress = args.progress
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: plant.stop.set())
        bus.declare(
            keys.topology_key(run_id), keys.summary_key(run_id), keys.plant_state_key(run_id),
            keys.scenario_key(run_id),
        )  # fmt: skip
        bus.token(keys.alive_plant_key(run_id))
        bus.subscribe_queue(
            keys.uav_topic_wildcard(run_id, keys.Topic.COMMAND), plant.inbox, "command"
        )
        bus.queryable(keys.join_key(run_id), plant.on_join)
        bus.queryable(keys.topology_key(run_id), plant.on_topology_query)
        bus.watch_liveliness(keys.alive_wildcard(run_id), plant.on_liveliness)
        print(
            f"swarm plant: run {run_id}, scenario {sc.scenario.name}, "
            f"waiting for {plant.min_agents} agents",
            flush=True,
        )
        try:
            summary = plant.run()
        except TimeoutError as exc:
            print(f"swarm plant: error: {exc}", file=sys.stderr)
            return 3
        data = summary.to_dict()
        data.update(
            command_misses=plant.command_misses,
            command_misses_by_uav={str(u): n for u, n in sorted(plant.misses_by_uav.items())},
            commands_rejected=plant.commands_rejected,
            safe_commands=plant.hold.safe_commands,
            planned_commands=plant.hold.planned_commands,
            policy_commands=plant.hold.policy_commands,
            departures=plant.departures,
            joins=plant.joins,
            tick_time_p50_s=float(np.percentile(plant.tick_times, 50))
            if plant.tick_times
            else None,
            tick_time_p99_s=float(np.percentile(plant.tick_times, 99))
            if plant.tick_times
            else None,
            malformed_dropped=plant.drops.as_dict(),
        )
        if args.json:
            args.json.write_text(json.dumps(data, indent=2) + "\n")
        if args.trajectory:
            ids, pos = plant.trajectory()
            np.savez_compressed(args.trajectory, uav_ids=ids, pose=pos)
        print("SUMMARY " + json.dumps(data), flush=True)
    return 0


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    sc = cfg.load(args.scenario, args.overrides)
    try:
        with cpu_latency_request(args.cpu_latency_us, who="swarm plant"):
            return serve(args, sc)
    except (TransportError, keys.InvalidKeyError) as exc:
        print(f"swarm plant: error: {exc}", file=sys.stderr)
        return 2
