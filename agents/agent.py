"""``swarm agent``: one UAV's process: joins, runs the controller of ``swarm sim``, publishes.

Per measurement of tick k: the reference (the mission trajectory when it has no predecessor,
else the predecessor's broadcast of tick k - D from the buffer, dead-reckoned if missing),
one :class:`swarm.control.controller.Controller` step, then the command (for the plant, with
the plan, the policy and the tick's telemetry) and the state (for the follower) are published,
in that order.

Threads: the measurement is handled on its subscriber's thread, topology and summary on the
main thread (``Agent.work``); the predecessor's states wait in Zenoh until the measurement's
handler polls them (``Bus.subscribe_polled``). Why: docs/design.md#agent-threads.

Tick-stamped messages (measurements, the predecessor's states, topologies, the run summary) far
from the agent's clock (:func:`swarm.wire.checks.tick_plausible`) are dropped and counted: a
forged tick of 2**63 froze re-linking (every later chain looked old). The run summary must also
carry a tick the scenario can reach. Without authentication (TLS and access control) a forged
message within the window is still taken.
"""

from __future__ import annotations

import argparse
import functools
import logging
import os
import queue
import signal
import socket
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from swarm import config as cfg
from swarm.control.controller import Controller, network_trace
from swarm.control.pilot import Pilot
from swarm.faults.injector import injector_from_args, parse_rules
from swarm.model.reference import trajectory_of
from swarm.qp.primal_dual import solve_with_trajectory
from swarm.runtime.cpu_latency import cpu_latency_request
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.checks import TICK_WINDOW, tick_plausible
from swarm.wire.proto import swarm_pb2 as pb
from swarm.wire.transport import Bus, TransportError, drain

log = logging.getLogger("swarm.agent")

PLANT_GONE_S = 15.0  # exit when the plant's token has been gone this long
STATE_POLL_S = 2e-4  # waiting for a late predecessor state: look again this often
# No measurement for this long while flying: ask the plant for its chain (were we removed?).
SILENT_S = 1.0


# The UAV whose network trajectory of solver.trace_tick is kept (Fig 9), as in `swarm sim`: one
# is all the figure shows. Every agent kept its own before: 0.3-8 MB each after the run (the
# plain network runs to tolerance), 44 of a 50-UAV recording's 52 MB.
TRACE_UAV = 1
JOIN_NOTE_S = 10.0  # while no plant answers the join, say so this often
# Refusals worth asking again (the plant's reasons start so: swarm.plant.membership): our old id
# (the plant has not seen us leave yet), a full chain (a slot may free), the join rate limit.
JOIN_RETRY = ("UAV id", "chain full", "rate limited")
JOIN_RETRY_S = (0.2, 1.0)  # the wait before asking again after a refusal: uniform in this


class JoinFailed(RuntimeError):
    pass


def join(bus: Bus, run_id: str, role: str, requested_id: int, name: str, timeout_s: float):
    """Ask the plant's queryable for an id until accepted (the plant may start later)."""
    req = msg.new(
            msg.JoinRequest, run_id, 0, time.time_ns(), requested_id=requested_id,
        role=pb.ROLE_LEADER if role == "leader" else pb.ROLE_FOLLOWER, agent_name=name,
        pid=os.getpid(),
    )  # fmt: skip
    payload, key = msg.encode(req), keys.join_key(run_id)
    t0 = time.monotonic()
    t_end, next_note = t0 + timeout_s, t0 + JOIN_NOTE_S
    drops = msg.DropCounter()
    refused: set[str] = set()
    rng = np.random.default_rng()
    while (now := time.monotonic()) < t_end:
        if now >= next_note:  # silence would look like a hang
            next_note += JOIN_NOTE_S
            log.warning(
                "no plant has answered on %s yet (%.0f of %.0f s): is it started with --run-id "
                "%s, and can it reach this process? (agents on a host whose network the others "
                "cannot reach need --mode client)",
                key, now - t0, timeout_s, run_id,
            )  # fmt: skip
        backoff = False
        for raw in bus.query(key, payload, timeout_s=1.0):
            reply = msg.try_decode(msg.JoinReply, raw, drops, run_id=run_id, log=log)
            if reply is None:
                continue
            if not reply.accepted and _retry(reply.reason):
                kind = reply.reason.split(":")[0]
                if kind not in refused:  # once per kind: a refusal repeats while it lasts
                    refused.add(kind)
                    log.warning(
                        "the plant refused the join for now (%s); asking again", reply.reason
                    )
                backoff = True
                continue
            if not reply.accepted:
                raise JoinFailed(f"the plant refused the join: {reply.reason}")
            return reply
        # After a refusal, spread out: agents refused together must not all ask again together.
        time.sleep(float(rng.uniform(*JOIN_RETRY_S)) if backoff else 0.2)
    raise JoinFailed(f"no plant answered on {key} within {timeout_s:g} s")


def _retry(reason: str) -> bool:
    """A join refusal worth asking again (:data:`JOIN_RETRY`)."""
    return reason.startswith(JOIN_RETRY[1:]) or (
        reason.startswith(JOIN_RETRY[0]) and "already flying" in reason
    )


class Agent:
    # Set by _adopt; the defaults (no window) serve an Agent built without one (tests).
    joined_tick = 0
    adopted_at = 0.0

    def __init__(
        self,
        bus: Bus,
        run_id: str,
        reply,
        solver: str | None,
        inbox: queue.SimpleQueue,
        rejoin: Callable[[], Any] | None = None,
        name: str = "",
    ) -> None:
        """``reply``: the plant's JoinReply; ``rejoin()``: the same join asked again (a new
        JoinReply, or JoinFailed), for when the plant removed this agent's UAV; ``name``: the
        agent's name in its join request (the plant's chain names the agent of each UAV)."""
        self.bus, self.run_id, self.solver, self.name = bus, run_id, solver, name
        self.pilot_lock = threading.Lock()  # the handler's vs a fault timer's delivered state
        self.inbox = inbox
        self.rejoin = rejoin
        self.drops = msg.DropCounter()
        self.pred_sub = None
        self.done = threading.Event()
        self.work = threading.Lock()  # measurement vs topology/summary handling (two threads)
        self.failure: BaseException | None = None
        self.plant_gone_since: float | None = None
        self._trace_qp: tuple | None = None
        self._wired: list[Any] = []
        # The tick of the newest chain information applied (a measurement's predecessor or a
        # topology): older information must not re-link (see handle).
        self.chain_tick = -1
        self._adopt(reply)

    def _adopt(self, reply, rejoined: bool = False) -> None:
        """Fly the UAV ``reply`` assigned: at the start, and again after a rejoin."""
        self.uav_id = reply.uav_id
        self.joined_tick = reply.header.tick
        self.adopted_at = time.monotonic()
        from_tick = reply.header.tick if rejoined else 0
        if rejoined:  # chain information from before the join is older (and a restarted
            # plant's ticks start again at 0)
            self.chain_tick = reply.header.tick - 1
        self.sc = cfg.loads(reply.scenario_toml)
        self.pilot = Pilot(self.sc, self.solver)
        self.dt = self.sc.scenario.dt_s
        self.wait_s = min(2.0, 0.5 * self.dt)
        # The predecessor's newest tick when a wait for its state last ran out (None: it did
        # not): a silent predecessor is waited for once, not at every tick (see
        # _wait_for_reference).
        self._waited_out_at: int | None = None
        # Membership (see _check_membership): when the last measurement of ours arrived (None:
        # none yet, the run may not have started) and the plant's chain was last asked for;
        # the tick of a topology without our UAV.
        self.measured_at: float | None = None
        self.asked_at = 0.0
        self.removed_at_tick: int | None = None
        self._relink(reply.predecessor_id, from_tick)

    def wire(self) -> None:
        """Publishers, the measurement subscription and the liveliness token of our UAV."""
        u = self.uav_id
        self.bus.declare(keys.state_key(self.run_id, u), keys.command_key(self.run_id, u))
        self._wired = [
            self.bus.subscribe(keys.measurement_key(self.run_id, u), self.on_measurement_sample),
            self.bus.token(keys.alive_uav_key(self.run_id, u)),
        ]

    def unwire(self) -> None:
        """Undo :meth:`wire` (and the predecessor's subscription)."""
        for entity in self._wired:
            self.bus.unsubscribe(entity)
        self._wired = []
        self.bus.undeclare(keys.state_key(self.run_id, self.uav_id))
        self.bus.undeclare(keys.command_key(self.run_id, self.uav_id))
        self._drop_pred_sub()

    @property
    def pred_id(self) -> int:
        return self.pilot.pred_id

    def plausible(self, tick: int, behind: int | None = None) -> bool:
        """``tick`` within the window of our clock: the newest tick we flew (or were given at
        the join), plus what a plant can run while we heard nothing (a hang, a partition)."""
        clock = max(self.pilot.last_tick, self.joined_tick)
        heard = self.measured_at if self.measured_at is not None else self.adopted_at
        return tick_plausible(tick, clock, time.monotonic() - heard, behind=behind)

    def _implausible(self, kind: str, tick: int) -> None:
        """Count a message of ``kind`` dropped for its tick; log the first of each kind."""
        if self.drops.record(f"{kind}.tick_out_of_window"):
            log.warning(
                "dropping a %s of tick %d, far from ours (%d; further ones only counted)",
                kind, tick, max(self.pilot.last_tick, self.joined_tick),
            )  # fmt: skip

    # ------------------------------------------------------------------ wiring
    def _drop_pred_sub(self) -> None:
        if self.pred_sub is not None:
            self.bus.unsubscribe(self.pred_sub.subscriber)
            self.pred_sub = None

    def _relink(self, pred_id: int, tick: int) -> None:
        self._drop_pred_sub()
        with self.pilot_lock:
            self.pilot.relink(pred_id, tick)
        self._waited_out_at = None
        if pred_id:
            self.pred_sub = self.bus.subscribe_polled(keys.state_key(self.run_id, pred_id))
        log.info(
            "UAV %d follows %s from tick %d", self.uav_id, pred_id or "the mission trajectory", tick
        )

    def _take_states(self) -> None:
        """The predecessor's states received since the last look (they wait in Zenoh)."""
        if self.pred_sub is not None:
            self.pred_sub.poll(self._on_state)

    def _on_state(self, key: str, payload: bytes) -> None:
        s = msg.try_decode(msg.AgentState, payload, self.drops, run_id=self.run_id, log=log)
        if s is None:
            return
        if not self.plausible(s.header.tick, behind=TICK_WINDOW):
            self._implausible("AgentState", s.header.tick)
            return
        with self.pilot_lock:
            self.pilot.on_agent_state(s)

    def on_plant_alive(self, key: str, alive: bool) -> None:
        try:
            if keys.parse_key(key).topic is not keys.Topic.ALIVE_PLANT:
                return
        except keys.InvalidKeyError:
            return
        if alive and self.plant_gone_since is not None:
            log.info("the plant is back (its liveliness token)")
        elif not alive and self.plant_gone_since is None:
            log.warning("the plant's liveliness token is gone")
        self.plant_gone_since = None if alive else time.monotonic()

    # ------------------------------------------------------------------ control
    def _wait_for_reference(self, k: int) -> None:
        """Take the predecessor's states, and give its state of tick k - D a moment to arrive
        before bridging it (it is there already but after a loss, a join or a re-link).

        Once a wait has run out, the predecessor is not waited for again until a state of it
        arrives: a hung or partitioned predecessor otherwise cost every tick the whole wait,
        and in real time (at 10x: 5 ticks per wait) the agent fell ever further behind the
        plant, flying stale measurements (measured with ``swarm up --chaos stop:2@10-60``)."""
        self._take_states()
        if self.pred_id == 0:
            return
        buf = self.pilot.buffer
        if self._waited_out_at is not None and buf.latest_tick == self._waited_out_at:
            return  # still silent
        self._waited_out_at = None
        j = buf.wanted_tick(k)
        if j >= self.pilot.subscribed_from_tick:  # a later state arrived: j's is lost
            ready = lambda: buf.has(j) or buf.latest_tick > j  # noqa: E731
        elif len(buf) == 0:  # just re-linked: the predecessor's next broadcast
            ready = lambda: len(buf) > 0  # noqa: E731
        else:
            return
        t_end = time.monotonic() + self.wait_s
        while True:
            with self.pilot_lock:
                if ready():
                    return
            if time.monotonic() >= t_end:
                self._waited_out_at = buf.latest_tick
                return
            time.sleep(STATE_POLL_S)
            self._take_states()

    def on_measurement(self, m) -> None:
        k = m.header.tick
        if k <= self.pilot.last_tick:
            return  # duplicate or from the past
        self._wait_for_reference(k)
        with self.pilot_lock:
            out = self.pilot.on_measurement(m)
        if out is None:
            return
        u, stamp = self.uav_id, m.header.stamp_ns
        # The command first: the plant waits for it; the state is for the follower's next
        # ticks (D >= 1). The telemetry rides in the command: on a topic of its own it cost the
        # lockstep tick 0.2 ms at N = 3 and doubled its p99 (measured, bench/distributed.py).
        cmd, state = msg.command_and_state(
            self.run_id, m, out.v_mps, out.omega_radps, out.plan, int(out.mode), out.policy
        )
        # The hot path is not validated at the sender (27 % of a tick's Python, measured):
        # receivers validate everything, and the plant rejects a bad command.
        if out.step is not None:
            self._telemetry(cmd.telemetry, k, stamp, out.step, int(out.mode), out.stale_ticks)
        self.bus.put(keys.command_key(self.run_id, u), msg.encode(cmd, check=False))
        self.bus.put(keys.state_key(self.run_id, u), msg.encode(state, check=False))
        if out.step is not None and k == self.sc.solver.trace_tick and u == TRACE_UAV:
            # Kept for the end of the run: running the plain network (hundreds of
            # iterations) now would delay the next ticks.
            p = self.pilot.ctrl.problem
            qp = (p.P.copy(), p.q.copy(), p.G, p.h.copy(), p.lb, p.ub)
            self._trace_qp = (k, stamp, u, qp)

    def _trace(self) -> None:
        """The paper network's state trajectory on the trace tick's QP (Fig 9), published at
        the end of the run for the recorder."""
        if self._trace_qp is None:
            return
        k, stamp, uav_id, qp = self._trace_qp  # the UAV then: it may have rejoined as another
        traj = solve_with_trajectory(*qp, tol=self.sc.solver.tol)
        if traj is None:
            return
        t = msg.new(
            msg.NetworkTrace, self.run_id, k, stamp, uav_id,
            n_iterations=traj.shape[0], n_states=traj.shape[1],
        )  # fmt: skip
        t.values.extend(traj.ravel().tolist())
        self.bus.put(keys.trace_key(self.run_id, self.uav_id), msg.encode(t))

    def _telemetry(self, t, k: int, stamp: int, step, mode: int, stale: int) -> None:
        """Fill ``t`` (the command's Telemetry field) from a controller step."""
        qp = step.qp
        t.header.CopyFrom(
            msg.make_header(msg.Telemetry, run_id=self.run_id, tick=k, stamp_ns=stamp,
                            uav_id=self.uav_id)
        )  # fmt: skip
        t.solver_status = msg.SOLVER_STATUS_BY_NAME.get(
            qp.status.name, pb.SOLVER_STATUS_NUMERICAL_ERROR
        )
        t.solver_iterations, t.solver_residual = int(qp.iterations), float(qp.residual)
        t.solve_time_ns, t.step_time_ns = int(qp.solve_time_s * 1e9), int(step.step_time_s * 1e9)
        t.mode, t.staleness_ticks = mode, int(stale)
        t.messages_dropped_malformed = self.drops.total
        r = step.ref
        t.reference.x_m, t.reference.y_m, t.reference.theta_rad = r[0], r[1], r[2]
        t.reference.v_mps, t.reference.omega_radps = r[3], r[4]
        t.error.xe_m, t.error.ye_m, t.error.thetae_rad = step.e[0], step.e[1], step.e[2]
        t.u.extend(step.u.tolist())
        t.u_c.extend(step.u_c.tolist())
        t.d_hat.extend((-step.d_hat).tolist())  # as a physical (v, omega) disturbance

    def on_measurement_sample(self, key: str, payload: bytes) -> None:
        """A measurement, handled on its subscriber's thread rather than queued for the main
        thread: one thread hand-off less between the plant's publish and our command."""
        try:
            with self.work:
                self.handle(("measurement", key, payload))
        except BaseException as exc:  # a bug: the agent stops with it, as on the main thread
            self.failure = exc
            self.done.set()

    def handle(self, item) -> None:
        tag, _key, payload = item
        if tag == "measurement":
            m = msg.try_decode(msg.Measurement, payload, self.drops, run_id=self.run_id, log=log)
            if m is not None and not self.plausible(m.header.tick):
                self._implausible("Measurement", m.header.tick)
            elif m is not None and m.header.uav_id == self.uav_id:
                self.measured_at = time.monotonic()
                # The plant's chain wins, unless a newer topology said otherwise: an agent
                # behind the plant must not re-link back to a departed predecessor.
                k = m.header.tick
                if k >= self.chain_tick:
                    self.chain_tick = k
                    if m.predecessor_id != self.pred_id:
                        self._relink(m.predecessor_id, k)
                self.on_measurement(m)
        elif tag == "topology":
            t = msg.try_decode(msg.Topology, payload, self.drops, run_id=self.run_id, log=log)
            if t is not None:
                self._on_topology(t)
        elif tag == "summary":
            s = msg.try_decode(msg.RunSummary, payload, self.drops, run_id=self.run_id, log=log)
            if s is not None and self._summary_plausible(s):
                self.done.set()

    def _summary_plausible(self, s) -> bool:
        """A run summary ends the agent: it must be of our run (decode checked that), of a tick
        near ours and one the scenario reaches (the plant's last tick; earlier if it was
        stopped). Without authentication a forged summary within these bounds is taken."""
        tick, ticks = s.header.tick, self.sc.ticks
        if self.plausible(tick, behind=TICK_WINDOW) and tick < ticks and s.ticks <= ticks:
            return True
        self._implausible("RunSummary", tick)
        return False

    def _on_topology(self, t, current: bool = False) -> None:
        """A chain from the plant: pushed (``current`` False: it may arrive late) or its
        answer to our query (the chain now)."""
        # Ours: our UAV, flown by us (a restarted plant may have given its id to another agent
        # that joined it first).
        mine = next((ln for ln in t.links if ln.uav_id == self.uav_id), None)
        ours = mine is not None and mine.agent_name in ("", self.name)
        if current and not ours:
            # Removed whatever its tick: also by a *restarted* plant, whose ticks start at 0.
            self.removed_at_tick = t.header.tick
            return
        if not self.plausible(t.header.tick):  # (older ones are ignored below)
            self._implausible("Topology", t.header.tick)
            return
        # The plant publishes tick k's topology before tick k's measurements, from the same
        # chain; measurements are handled on their own thread, so a topology can be handled
        # after a later measurement. Once a measurement or topology of its tick or later has
        # been handled it says nothing new, and an older one would re-link to a stale chain.
        if t.header.tick <= self.chain_tick:
            return
        self.chain_tick = t.header.tick
        if not ours:
            # Removed (our token was gone longer than the plant's departure grace: a hang, a
            # partition), unless the chain is from before our join.
            if t.header.tick > self.joined_tick:
                self.removed_at_tick = t.header.tick
        elif mine.predecessor_id != self.pred_id:
            self._relink(mine.predecessor_id, self.pilot.last_tick + 1)

    # ------------------------------------------------------------------ membership
    def _check_membership(self) -> None:
        """Join again if the plant removed our UAV. A topology without it says so; but one
        published while we were hung or cut off is lost to us, so after SILENT_S without a
        measurement (while the plant lives) we ask the plant for its chain. Before, an agent
        removed that way idled until the end of the run (measured: ``swarm up --chaos
        stop:2@40-100 --realtime --speed 10``). The answer is the plant's chain now
        (:meth:`_on_topology`), also that of a restarted plant.

        A removal is confirmed: if any answer of the plant's queryable lists our UAV as ours,
        the removal was forged (a pushed topology, or another queryable's answer) and the
        agent flies on (counted as ``Topology.unconfirmed_removal``)."""
        now = time.monotonic()
        answers: list[bytes] | None = None
        if (
            self.removed_at_tick is None
            and self.measured_at is not None
            and self.plant_gone_since is None
            and now - max(self.measured_at, self.asked_at) > SILENT_S
        ):
            self.asked_at = now
            answers = self.bus.query(keys.topology_key(self.run_id), b"", timeout_s=1.0)
            if not answers:
                log.info("no measurement for %g s, no answer to our query of the chain", SILENT_S)
            for raw in answers:
                t = msg.try_decode(msg.Topology, raw, self.drops, run_id=self.run_id, log=log)
                if t is not None:
                    with self.work:
                        self._on_topology(t, current=True)
        if self.removed_at_tick is not None and self.rejoin is not None and not self.done.is_set():
            if answers is None:  # a pushed topology said so: ask the plant
                answers = self.bus.query(keys.topology_key(self.run_id), b"", timeout_s=1.0)
            if self._listed_as_ours(answers):
                if self.drops.record("Topology.unconfirmed_removal"):
                    log.warning(
                        "a topology without UAV %d (tick %d) that the plant's chain does not "
                        "confirm: flying on (further ones only counted)",
                        self.uav_id, self.removed_at_tick,
                    )  # fmt: skip
                self.removed_at_tick = None
                return
            self._rejoin()

    def _listed_as_ours(self, answers: list[bytes]) -> bool:
        """Whether any of the chains ``answers`` (the topology queryable's) lists our UAV as
        flown by us."""
        for raw in answers:
            t = msg.try_decode(msg.Topology, raw, self.drops, run_id=self.run_id, log=log)
            if t is not None and any(
                ln.uav_id == self.uav_id and ln.agent_name in ("", self.name) for ln in t.links
            ):
                return True
        return False

    def _rejoin(self) -> None:
        old, tick = self.uav_id, self.removed_at_tick
        log.warning(
            "UAV %d is not ours in the plant's chain of tick %d (the plant removed it: its "
            "liveliness was gone longer than the departure grace; or the plant restarted); "
            "joining again",
            old,
            tick,
        )
        self.unwire()  # not under self.work: the measurement's handler may be waiting for it
        reply = self.rejoin()  # JoinFailed: the agent exits with it
        with self.work:
            self._adopt(reply, rejoined=True)
        self.wire()
        print(
            f"swarm agent: UAV {old} rejoined run {self.run_id} as UAV {self.uav_id}, "
            f"predecessor {self.pred_id}",
            flush=True,
        )

    def run(self) -> int:
        while not self.done.is_set():
            for item in drain(self.inbox, 0.2):
                with self.work:
                    self.handle(item)
            if (
                self.plant_gone_since is not None
                and time.monotonic() - self.plant_gone_since > PLANT_GONE_S
            ):
                log.error("the plant is gone (no liveliness for %.0f s); exiting", PLANT_GONE_S)
                return 3
            self._check_membership()
        if self.failure is not None:
            raise self.failure
        self._trace()
        return 0


def warm_up(solver: str | None) -> None:
    """Load the compiled kernels (numba's disk cache, or compile them) before joining: a cold
    agent would spend its first ticks compiling and miss the lockstep deadlines."""
    sc = cfg.load("paper")
    ctrl = Controller(sc, solver)
    ctrl.step(np.array(sc.fleet.initial_poses[0]), trajectory_of(sc).at(0.0))
    network_trace(ctrl)  # the paper network's kernels too (Fig 9 trace)


def serve(args: argparse.Namespace) -> int:
    """Join and fly ``args.uavs`` UAVs (default 1) on one Zenoh session: the first with
    ``args.role``, the others as followers (each joins at the tail in turn). One UAV per process
    is the architecture; several per process share the interpreter, the compiled kernels and
    the session (a many-UAV simulation on one machine: see README "Scaling")."""
    run_id = keys.validate_run_id(args.run_id)
    # A nonce: a restarted container has the same host name and, in its pid namespace, often
    # the same pid; the plant's idempotent join (by name and pid) must see a new process.
    base = args.name or f"{args.role}-{socket.gethostname()}-{os.getpid()}-{os.urandom(3).hex()}"
    n = int(getattr(args, "uavs", 1) or 1)
    parse_rules(list(args.faults or []))  # a bad --fault fails now, not after the join
    warm_up(args.solver)
    with Bus(
        mode=args.mode, connect=args.connect, listen=args.listen,
        config_file=args.zenoh_config, connect_timeout_s=args.join_timeout, linger_s=0.5,
    ) as bus:  # fmt: skip
        agents: list[Agent] = []
        for i in range(n):
            role = args.role if i == 0 else "follower"
            inbox: queue.SimpleQueue = queue.SimpleQueue()  # cheaper than Queue per message
            # Run-wide topics first, so no topology published right after the join is missed.
            bus.subscribe_queue(keys.topology_key(run_id), inbox, "topology")
            bus.subscribe_queue(keys.summary_key(run_id), inbox, "summary")
            want = args.id + i if args.id else 0
            name = base if n == 1 else f"{base}-{i}"
            ask = functools.partial(join, bus, run_id, role, want, name, args.join_timeout)
            agents.append(Agent(bus, run_id, ask(), args.solver, inbox, rejoin=ask, name=name))
            if i == 0:
                # The fault injector once the scenario is known (its [faults] rules and seed,
                # the sim time of partitions), random streams per process (its first UAV).
                bus.faults = injector_from_args(args, agents[0].sc, "agent")
                if bus.faults is not None:
                    bus.faults.bind(uav_id=agents[0].uav_id)
            agents[-1].wire()
            print(
                f"swarm agent: UAV {agents[-1].uav_id} ({role}) joined run {run_id}, "
                f"predecessor {agents[-1].pred_id}",
                flush=True,
            )
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: [a.done.set() for a in agents])
        bus.watch_liveliness(
            keys.alive_wildcard(run_id),
            lambda k, alive: [a.on_plant_alive(k, alive) for a in agents],
        )
        return agents[0].run() if n == 1 else run_all(agents)


def run_all(agents: list) -> int:
    """Each agent's :meth:`Agent.run` on a thread of its own; the worst exit code, 1 for an agent
    that raised (logged): the process must not exit 0 when one of its UAVs failed."""
    codes: list[int] = []

    def one(a) -> None:
        try:
            codes.append(a.run())
        except BaseException:
            log.exception("UAV %d failed", a.uav_id)
            codes.append(1)

    threads = [threading.Thread(target=one, args=(a,), name=f"uav-{a.uav_id}") for a in agents]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    return max(codes, default=0)


def main(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s", stream=sys.stderr)
    try:
        with cpu_latency_request(args.cpu_latency_us, who="swarm agent"):
            return serve(args)
    except (TransportError, JoinFailed, keys.InvalidKeyError) as exc:
        print(f"swarm agent: error: {exc}", file=sys.stderr)
        return 2
