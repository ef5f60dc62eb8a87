"""``swarm plant``: owns the true states, the disturbances and the clock (docs/design.md).

Per tick k: publish every UAV's measurement, collect the commands for k (lockstep: until all
live agents answered or the deadline passed, then fly the UAV's policy or plan on its true
pose (``swarm.control.command_hold``) and count a miss; real time: until the tick's wall-clock end),
integrate (``swarm.model.world``), publish the truth.
Agents join through a queryable and are watched through liveliness tokens.

Defence in depth (every mode, with or without TLS; docs/security.md): a
command counts only if its key's UAV id, its header's and a UAV of the chain agree and its tick
is within :data:`swarm.wire.checks.TICK_WINDOW` of the plant's clock, and its plan is no longer
than the horizon; anything else is dropped and counted per reason (``commands_dropped`` in the
summary). Joins are range-checked, capped (``--max-uavs``; before the start, the UAVs the run
starts with) and rate-limited (``--join-rate``, ``--join-burst``); a join without a liveliness
token is forgotten after ``--join-token-timeout``. No handler exception escapes a Zenoh
callback or the main loop: each is counted (``handler_errors``) and logged once per handler.
The summary is kept as running statistics (:mod:`swarm.model.running`): the plant's memory is
flat in run length; the trajectory (``--trajectory``) is the one thing kept per tick, on request.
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

import numpy as np
from swarm.plant.membership import CHAIN_FULL, RATE_LIMITED, Chain, JoinRefused, TokenBucket

from swarm import config as cfg
from swarm.control.command_hold import CommandHold, in_envelope, safe_mode_settings
from swarm.faults.injector import injector_from_args
from swarm.model.metrics import RunSummary
from swarm.model.running import QuantileSketch, RunningUavMetrics
from swarm.model.world import World, spawn_pose
from swarm.runtime.cpu_latency import cpu_latency_request
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.checks import tick_plausible
from swarm.wire.proto import swarm_pb2 as pb
from swarm.wire.transport import Bus, TransportError, drain

log = logging.getLogger("swarm.plant")

# Default: a joined agent declares its liveliness token within this (it does so right after its
# join reply; 120 s held the start that long for joins that never flew, forged or dead).
JOIN_TOKEN_TIMEOUT_S = 30.0
DEPARTURE_GRACE_S = 3.0  # default: a token must stay gone this long (router restarts drop tokens)
MAX_UAVS = 1000  # default --max-uavs: UAVs the chain holds at once
MAX_UAV_ID = 100_000  # default --max-uav-id (swarm agent --id takes 0..100000)
JOIN_RATE_PER_S, JOIN_BURST = 50.0, 100  # default join rate limit (token bucket)
# A UAV that missed this many lockstep deadlines in a row, and sent no command (of any tick) for
# as many deadlines, is not waited for until a command of it arrives again: a joined UAV that
# never commands (a dead agent behind a live token, a forged token) cost every tick the whole
# deadline. One that is late but answers is waited for, so it catches up as before.
LOCKSTEP_GIVE_UP_TICKS = 3
# The telemetry of tick k is summed into the summary once the plant is this many ticks past it
# (a late command's still counts; what arrives later is counted as telemetry_late): keeps
# N * TELEMETRY_LAG_TICKS samples pending, not a run's worth.
TELEMETRY_LAG_TICKS = 32
LISTED_MAX = 10_000  # joins and departures listed in the summary (all are counted)
_SEPARATION_BRUTE_MAX = 256  # UAVs up to which min separation is all pairs (else a k-d tree)


def _min_separation_now(xy: np.ndarray) -> float:
    """Smallest distance between any two of the positions (N, 2) [m] (inf below 2): all pairs
    (squared distances, one square root: 6x faster than numpy's hypot over the triangle at N =
    50), a k-d tree for many UAVs (scipy.spatial, imported then only: it costs the process
    26 MB)."""
    n = len(xy)
    if n < 2:
        return float("inf")
    if n <= 8:  # a few pairs: Python beats the array calls' overhead
        pts = xy.tolist()
        return min(
            math.hypot(a[0] - b[0], a[1] - b[1]) for i, a in enumerate(pts) for b in pts[i + 1 :]
        )
    if n > _SEPARATION_BRUTE_MAX:
        from scipy.spatial import cKDTree

        d, _ = cKDTree(xy).query(xy, k=2)
        return float(d[:, 1].min())
    dx = xy[:, 0:1] - xy[:, 0]
    dy = xy[:, 1:2] - xy[:, 1]
    d2 = dx * dx + dy * dy
    np.fill_diagonal(d2, np.inf)
    return math.sqrt(float(d2.min()))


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
        max_uavs: int = MAX_UAVS,
        max_uav_id: int = MAX_UAV_ID,
        join_rate_per_s: float = JOIN_RATE_PER_S,
        join_burst: int = JOIN_BURST,
        join_token_timeout_s: float = JOIN_TOKEN_TIMEOUT_S,
        keep_trajectory: bool = False,
    ) -> None:
        """``max_uavs``: UAVs the chain holds at once (before the start: the ``min_agents`` the
        run starts with, or the fleet's count if larger); ``max_uav_id``: the largest UAV id;
        ``join_rate_per_s``, ``join_burst``: the joins' token bucket; ``join_token_timeout_s``:
        a join whose liveliness token is not seen by then is forgotten; ``keep_trajectory``:
        keep every tick's poses for :meth:`trajectory` (grows with the run)."""
        self.departure_grace_s = departure_grace_s
        self.sc, self.bus, self.run_id = sc, bus, run_id
        self.realtime, self.speed = realtime, speed
        self.min_agents = min_agents or sc.fleet.count
        self.join_timeout_s, self.deadline_s = join_timeout_s, deadline_s
        self.dt = sc.scenario.dt_s
        self.world = World(sc, np.random.default_rng(sc.scenario.seed))
        if max_uavs < self.min_agents:
            raise ValueError(
                f"max_uavs {max_uavs} is below the {self.min_agents} agents the run starts with"
            )
        self.max_uavs = int(max_uavs)
        self.start_capacity = min(self.max_uavs, max(self.min_agents, sc.fleet.count))
        self.chain = Chain(max_uav_id)
        self.join_bucket = TokenBucket(join_rate_per_s, join_burst)
        self.join_token_timeout_s = join_token_timeout_s
        self.started = False
        # A command's plan and policy cover the ticks after it up to the horizon (Nc - 1).
        self.max_plan_ticks = sc.mpc.horizon_control
        self.lock = threading.Lock()
        self.inbox: queue.SimpleQueue = queue.SimpleQueue()  # cheaper than Queue per message
        self.drops = msg.DropCounter()
        self.scenario_text = cfg.dumps(sc)
        self.tick = 0
        self.alive: set[int] = set()
        self.gone_since: dict[int, float] = {}
        self.pending_add: list[tuple[int, np.ndarray]] = []
        self.running: dict[int, RunningUavMetrics] = {}  # the summary's metrics, per UAV
        # tick -> uav -> what the summary needs of the Telemetry its command carried (a
        # duplicate once; the values, not the message, which would keep the whole command),
        # until it is summed into ``running`` (TELEMETRY_LAG_TICKS)
        self._telemetry: dict[int, dict[int, tuple]] = {}  # (xe, ye, u1, u2, its, ns, status)
        self._fold_from = 0  # ticks below this are summed: their telemetry comes too late
        self.telemetry_late = 0
        self.misses_by_uav: collections.Counter[int] = collections.Counter()
        self.commands_rejected = 0
        self.heard_at: dict[int, float] = {}  # uav -> when a command of it last arrived
        self._key_uav: dict[str, int] = {}  # command key -> its UAV id (parsed once)
        self.commands_dropped: collections.Counter[str] = collections.Counter()  # by reason
        self.joins_refused: collections.Counter[str] = collections.Counter()
        self.handler_errors: collections.Counter[str] = collections.Counter()
        self._errors_lock = threading.Lock()
        self.departures: list[int] = []
        self.joins: list[int] = []
        self.joins_total = self.departures_total = 0
        self.ticks_run = 0
        self.min_separation_m = float("inf")
        self.tick_time = QuantileSketch()
        self.keep_trajectory = keep_trajectory
        self.truth: list[tuple[tuple[int, ...], np.ndarray]] = []  # keep_trajectory: (ids, poses)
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

    # ------------------------------------------------------------------ handler guards
    def handler_error(self, name: str, exc: BaseException) -> None:
        """Count an exception of handler ``name``; log the first of each handler (one line)."""
        with self._errors_lock:
            self.handler_errors[name] += 1
            first = self.handler_errors[name] == 1
        if first:
            log.error("%s failed (further failures only counted): %s: %s", name,
                      type(exc).__name__, exc)  # fmt: skip

    def guarded(self, name: str, fn, fallback=None):
        """``fn`` for a Zenoh callback: an exception is counted and logged, never raised into
        Zenoh's thread (``fallback(*args)`` answers instead, if given)."""

        def call(*args):
            try:
                return fn(*args)
            except Exception as exc:
                self.handler_error(name, exc)
                if fallback is None:
                    return None
                try:
                    return fallback(*args)
                except Exception:
                    return None

        return call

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
            if not self.join_bucket.take():
                return self._refuse("rate_limited", f"{RATE_LIMITED}: ask again later")
            # Before the start (no UAV flies yet): the UAVs the run starts with.
            started = self.started or bool(self.world.uav_ids)
            capacity = self.max_uavs if started else self.start_capacity
            try:
                a = self.chain.join(role, req.requested_id, capacity)
            except JoinRefused as exc:
                reason = str(exc)
                kind = "chain_full" if reason.startswith(CHAIN_FULL) else "refused"
                return self._refuse(kind, reason)
            pose = self._spawn_pose(a.uav_id)
            self.assigned[who] = (a.uav_id, pose)
            self.joined_at[a.uav_id] = time.monotonic()
            self.agent_names[a.uav_id] = req.agent_name
            self.pending_add.append((a.uav_id, pose))
            self.joins_total += 1
            if len(self.joins) < LISTED_MAX:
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

    def _refuse(self, kind: str, reason: str) -> bytes:
        """An error JoinReply (accepted false, ``reason``), counted by ``kind``; the caller
        holds the lock."""
        self.joins_refused[kind] += 1
        if self.joins_refused[kind] == 1:
            log.warning("refusing a join (further ones of this kind only counted): %s", reason)
        return self._reply(False, reason)

    def _join_failed(self, payload: bytes) -> bytes:
        """The answer to a join whose handling raised (counted as a handler error)."""
        return self._reply(False, "the plant could not handle the join request")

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
        """An agent that joined but never declared its token (it died in between, or the join
        was not an agent's) leaves after ``join_token_timeout_s``."""
        now = time.monotonic()
        with self.lock:
            for uid, t in list(self.joined_at.items()):
                if uid in self.alive or uid not in self.chain:
                    del self.joined_at[uid]
                elif now - t > self.join_token_timeout_s:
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
                    self.departures_total += 1
                    if len(self.departures) < LISTED_MAX:
                        self.departures.append(uid)
                    # Its join is forgotten (an agent asking again gets a new UAV) and so is
                    # its name: nothing of a departed UAV is kept but its summary.
                    self.agent_names.pop(uid, None)
                    self.heard_at.pop(uid, None)
                    self.assigned = {w: a for w, a in self.assigned.items() if a[0] != uid}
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
            self.started = True  # joins from now on: up to max_uavs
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
            poses = self.world.states.copy()  # (N, 3) in ids' order: the truth of tick k
            self.ticks_run = k + 1
            self.min_separation_m = min(self.min_separation_m, _min_separation_now(poses[:, :2]))
            if self.keep_trajectory:
                self.truth.append((tuple(ids), poses))
            for i, u in enumerate(ids):
                p = poses[i]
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
            self.tick_time.add(time.perf_counter() - t_tick)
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
            self._publish_truth(k, ids, missed, poses)
            self._fold_telemetry(k + 1 - TELEMETRY_LAG_TICKS)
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
            waiting = self.waited_for(ids) - set(got)
            if lockstep and not waiting:
                return got
            left = t_end - time.monotonic()
            if left <= 0:
                return got
            for item in drain(self.inbox, min(left, 0.05)):
                self._handle_guarded(item, k, got)

    def waited_for(self, ids: set[int]) -> set[int]:
        """The UAVs of ``ids`` a lockstep tick waits for: the live ones (a departing one is
        held, not waited on) that answer (not: LOCKSTEP_GIVE_UP_TICKS misses in a row and no
        command of any tick for as many deadlines)."""
        streak, heard = self.hold.streak, self.heard_at
        silent_s = LOCKSTEP_GIVE_UP_TICKS * self.deadline_s
        now = time.monotonic()
        with self.lock:
            return {
                u
                for u in ids
                if u not in self.gone_since
                and (
                    streak.get(u, 0) < LOCKSTEP_GIVE_UP_TICKS
                    or now - heard.get(u, -math.inf) < silent_s
                )
            }

    def _drain_inbox(self, timeout_s: float) -> None:
        t_end = time.monotonic() + timeout_s
        while time.monotonic() < t_end:
            items = drain(self.inbox, 0.05)
            for item in items:
                self._handle_guarded(item, self.tick, {})
            if not items:
                break

    def _handle_guarded(self, item, k: int, got: dict) -> None:
        """:meth:`_handle`; an exception (a message no check foresaw) is counted, not raised
        into the run."""
        try:
            self._handle(item, k, got)
        except Exception as exc:
            self.handler_error("command", exc)

    def _drop_command(self, reason: str, detail: str) -> None:
        """Count a command dropped for ``reason``; log the first of each reason."""
        self.commands_dropped[reason] += 1
        if self.commands_dropped[reason] == 1:
            log.warning("dropping a command (%s; further ones only counted): %s", reason, detail)

    def _command_problem(self, key: str, c, k: int) -> tuple[str, str] | None:
        """Why the decoded command ``c`` received on ``key`` at tick ``k`` must not count, as
        (reason, detail), or None."""
        u, tk = c.header.uav_id, c.header.tick
        key_uav = self._key_uav.get(key)
        if key_uav is None:
            try:
                parsed = keys.parse_key(key)
            except keys.InvalidKeyError as exc:
                return "bad_key", str(exc)
            if parsed.topic is not keys.Topic.COMMAND:
                return "bad_key", f"a command on {key}"
            key_uav = parsed.uav_id
            if len(self._key_uav) < 4 * self.max_uavs:  # bounded: keys are anyone's to send
                self._key_uav[key] = key_uav
        if key_uav != u:
            return "key_header_mismatch", f"key {key} carries a command of UAV {u}"
        if u not in self.chain:  # a set lookup: atomic, no lock needed
            return "not_in_chain", f"UAV {u} is not in the chain (departed, or never joined)"
        if not tick_plausible(tk, k):
            return "tick_out_of_window", f"UAV {u}: tick {tk} at the plant's tick {k}"
        if tk > k:
            return "tick_out_of_window", f"UAV {u}: tick {tk} ahead of the plant's tick {k}"
        m = max(len(c.plan_v_mps), len(c.policy_u_c) // 2)
        if m > self.max_plan_ticks:
            return "plan_too_long", (
                f"UAV {u}: a plan or policy of {m} ticks (the horizon: {self.max_plan_ticks})"
            )
        return None

    def _handle(self, item, k: int, got: dict) -> None:
        tag, key, payload = item
        if tag == "command":
            c = msg.try_decode(msg.Command, payload, self.drops, run_id=self.run_id, log=log)
            if c is None:
                return
            problem = self._command_problem(key, c, k)
            if problem is not None:
                self._drop_command(*problem)
                return
            u, tk = c.header.uav_id, c.header.tick
            self.heard_at[u] = time.monotonic()
            if c.HasField("telemetry") and u in self.world.uav_ids:  # a late command's too
                self._keep_telemetry(u, tk, c.telemetry)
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

    def _keep_telemetry(self, u: int, tk: int, t) -> None:
        """Keep what the summary needs of UAV ``u``'s telemetry of tick ``tk`` until it is
        summed (:meth:`_fold_telemetry`); one of a tick already summed is counted late."""
        if tk < self._fold_from:
            self.telemetry_late += 1
            return
        if t.solve_time_ns < 0:  # the wire's int64: a sketch takes times >= 0
            self._drop_command("negative_solve_time", f"UAV {u}: solve_time_ns {t.solve_time_ns}")
            return
        self._telemetry.setdefault(tk, {})[u] = (
            t.error.xe_m, t.error.ye_m, t.u[0], t.u[1], t.solver_iterations, t.solve_time_ns,
            t.solver_status,
        )  # fmt: skip

    def _fold_telemetry(self, before: int | None = None) -> None:
        """Sum the kept telemetry of the ticks below ``before`` (None: all) into the per-UAV
        running metrics of the summary (a lost command's telemetry is lost with it)."""
        sc = self.sc
        end = max(self._telemetry, default=-1) + 1 if before is None else before
        if end <= self._fold_from:
            return
        for tick in (
            range(self._fold_from, end)
            if end - self._fold_from < 4096
            else sorted(t for t in self._telemetry if t < end)
        ):
            kept = self._telemetry.pop(tick, None)
            if not kept:
                continue
            t_s = tick * self.dt
            for uav, (xe, ye, u1, u2, iterations, solve_ns, status) in kept.items():
                r = self.running.get(uav)
                if r is None:
                    r = self.running[uav] = RunningUavMetrics(
                        sc.mpc.u_min, sc.mpc.u_max, sc.scenario.duration_s
                    )
                r.add(t_s, (xe, ye), (u1, u2), iterations, solve_ns * 1e-9,
                      status != pb.SOLVER_STATUS_NOT_RUN)  # fmt: skip
        self._fold_from = end

    def _publish_truth(self, k: int, ids: list[int], missed: list[int], pose_k) -> None:
        """The truth of tick ``k``: ``pose_k`` (N, 3) in ``ids``' order."""
        m = msg.new(msg.PlantState, self.run_id, k, self._stamp_ns(), sim_time_s=k * self.dt)
        for i, u in enumerate(ids):
            p = pose_k[i]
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
        """The run's summary from the running statistics (:mod:`swarm.model.running`): the
        percentiles within its documented error, the rest as the per-tick arrays gave."""
        self._fold_telemetry()
        uavs = [self.running[uid].metrics(uid) for uid in sorted(self.running)]
        return RunSummary(
            scenario=self.sc.scenario.name,
            solver=self.sc.solver.kind,
            ticks=self.ticks_run,
            wall_time_s=getattr(self, "wall_time_s", 0.0),
            min_separation_m=self.min_separation_m,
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
            departures=self.departures_total,
        )
        for u in s.uavs:
            msg.add_uav_summary(m, u)
        return m

    def trajectory(self) -> tuple[np.ndarray, np.ndarray]:
        """(ids (N,), poses (K, N, 3) [m, m, rad]) of every UAV that joined (NaN where absent);
        kept only with ``keep_trajectory`` (else K = 0)."""
        ids = sorted(self.chain.ever)
        col = {u: j for j, u in enumerate(ids)}
        pos = np.full((len(self.truth), len(ids), 3), np.nan)
        for k, (flying, poses) in enumerate(self.truth):
            pos[k, [col[u] for u in flying]] = poses
        return np.asarray(ids), pos


def _limits(args: argparse.Namespace, sc: cfg.Scenario) -> dict:
    """The plant's join limits from ``args`` (defaults where a caller's namespace lacks them),
    checked against each other: ValueError names the option and the allowed range."""
    starts = args.min_agents or sc.fleet.count
    lim = dict(
        # default: MAX_UAVS, or the run's own size if larger (a given --max-uavs is checked)
        max_uavs=getattr(args, "max_uavs", None) or max(MAX_UAVS, starts),
        max_uav_id=getattr(args, "max_uav_id", None) or max(MAX_UAV_ID, 2 * starts),
        join_rate_per_s=getattr(args, "join_rate", None) or JOIN_RATE_PER_S,
        join_burst=getattr(args, "join_burst", None) or JOIN_BURST,
        join_token_timeout_s=getattr(args, "join_token_timeout", None) or JOIN_TOKEN_TIMEOUT_S,
    )
    if lim["max_uavs"] < starts:
        raise ValueError(
            f"--max-uavs {lim['max_uavs']} is below the {starts} agents the run starts with "
            f"(--min-agents or fleet.count): allowed {starts} or more"
        )
    if not lim["max_uavs"] < lim["max_uav_id"] <= keys.MAX_UAV_ID:
        raise ValueError(
            f"--max-uav-id {lim['max_uav_id']} must be in {lim['max_uavs'] + 1}.."
            f"{keys.MAX_UAV_ID} (above --max-uavs {lim['max_uavs']})"
        )
    return lim


def serve(args: argparse.Namespace, sc: cfg.Scenario) -> int:
    run_id = keys.validate_run_id(args.run_id)
    try:
        limits = _limits(args, sc)
    except ValueError as exc:
        print(f"swarm plant: error: {exc}", file=sys.stderr)
        return 2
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
            keep_trajectory=bool(args.trajectory),
            **limits,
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
        g = plant.guarded
        bus.queryable(keys.join_key(run_id), g("join", plant.on_join, plant._join_failed))
        bus.queryable(keys.topology_key(run_id), g("topology query", plant.on_topology_query))
        bus.watch_liveliness(keys.alive_wildcard(run_id), g("liveliness", plant.on_liveliness))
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
            departures_total=plant.departures_total,
            joins_total=plant.joins_total,
            # within swarm.model.running's bound (0.5 %) of numpy's percentiles
            tick_time_p50_s=plant.tick_time.percentile(50) if len(plant.tick_time) else None,
            tick_time_p99_s=plant.tick_time.percentile(99) if len(plant.tick_time) else None,
            malformed_dropped=plant.drops.as_dict(),
            transport_dropped=bus.drops.as_dict(),  # oversized, inbox full
            commands_dropped=dict(sorted(plant.commands_dropped.items())),
            telemetry_late=plant.telemetry_late,
            joins_refused=dict(sorted(plant.joins_refused.items())),
            handler_errors=dict(sorted(plant.handler_errors.items())),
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
