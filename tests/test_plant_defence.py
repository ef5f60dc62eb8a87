"""Defence in depth of the plant and the agents against forged or absurd wire traffic.

Each test names the attack it answers (docs/security.md has the table). The
handler tests call the plant's and the agent's handlers directly, as Zenoh's threads do; the
process tests run the real plant and agents on loopback with a saboteur on the same bus.
"""

from __future__ import annotations

import json
import queue
import threading
import time

import numpy as np
import pytest
from conftest import start, stop, wait_all
from swarm.agents import agent as agent_mod
from swarm.agents.agent import Agent
from swarm.plant.membership import CHAIN_FULL, RATE_LIMITED, Chain, JoinRefused, TokenBucket
from swarm.plant.plant import LOCKSTEP_GIVE_UP_TICKS, Plant

from swarm import config as cfg
from swarm import sim
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.checks import TICK_WINDOW, tick_plausible
from swarm.wire.proto import swarm_pb2 as pb
from swarm.wire.transport import Bus

pytestmark = pytest.mark.security
RUN = "defence"
FAR = 2**63  # the tick of the report (a uint64 on the wire)


# --------------------------------------------------------------------------- plant, handlers
class _Bus:
    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes) -> None:
        self.sent.append((key, payload))


def _join_payload(name: str, role: str = "follower", requested_id: int = 0) -> bytes:
    req = msg.new(
        msg.JoinRequest, RUN, 0, 1, requested_id=requested_id, agent_name=name, pid=1,
        role=pb.ROLE_LEADER if role == "leader" else pb.ROLE_FOLLOWER,
    )  # fmt: skip
    return msg.encode(req)


def _ask(plant: Plant, name: str, role: str = "follower", requested_id: int = 0):
    raw = plant.on_join(_join_payload(name, role, requested_id))
    return msg.decode(msg.JoinReply, raw, run_id=RUN)


def _flying_plant(**kw) -> Plant:
    sc = cfg.load("paper")
    plant = Plant(sc, _Bus(), RUN, **kw)
    for i in range(sc.fleet.count):
        assert _ask(plant, f"agent-{i}", "leader" if i == 0 else "follower").accepted
    plant._apply_membership()
    plant.tick = 40
    return plant


def _command(uav: int, tick: int, plan_ticks: int = 4, header_uav: int | None = None) -> bytes:
    c = msg.new(
        msg.Command, RUN, tick, 0, uav if header_uav is None else header_uav,
        v_mps=15.0, omega_radps=0.1, plan_v_mps=[15.0] * plan_ticks,
        plan_omega_radps=[0.1] * plan_ticks,
    )  # fmt: skip
    return msg.encode(c)


def _handle(plant: Plant, key_uav: int, payload: bytes) -> dict:
    got: dict = {}
    plant._handle_guarded(("command", keys.command_key(RUN, key_uav), payload), plant.tick, got)
    return got


def test_a_command_counts_only_if_key_header_and_chain_agree():
    """Report: a Command put on uav/999/command with header uav_id=1 was accepted."""
    plant = _flying_plant()
    k = plant.tick
    assert _handle(plant, 999, _command(999, k, header_uav=1)) == {}
    assert _handle(plant, 2, _command(2, k, header_uav=1)) == {}  # another UAV's key
    assert plant.commands_dropped == {"key_header_mismatch": 2}
    assert _handle(plant, 999, _command(999, k)) == {}  # agree, but UAV 999 never joined
    assert plant.commands_dropped["not_in_chain"] == 1
    got = _handle(plant, 1, _command(1, k))  # the honest one
    assert set(got) == {1} and got[1][:2] == (15.0, 0.1)
    assert sum(plant.commands_dropped.values()) == 3


@pytest.mark.parametrize("tick", [5001, 5000 + TICK_WINDOW, 5000 - TICK_WINDOW - 1, FAR - 1])
def test_a_command_far_from_the_plants_clock_is_dropped(tick):
    """A tick ahead of the plant's (no agent answers a measurement not yet sent) or beyond the
    window behind it is counted, and its telemetry is not kept for the summary."""
    plant = _flying_plant()
    plant.tick = 5000
    assert _handle(plant, 2, _command(2, tick)) == {}
    assert plant.commands_dropped == {"tick_out_of_window": 1}
    assert plant._telemetry == {}


def test_a_late_command_within_the_window_is_no_error():
    plant = _flying_plant()
    plant.tick = 5000
    assert _handle(plant, 2, _command(2, 5000 - TICK_WINDOW)) == {}  # late: held, not dropped
    assert plant.commands_dropped == {}


def test_a_plan_longer_than_the_horizon_is_rejected():
    plant = _flying_plant()
    nc = plant.sc.mpc.horizon_control
    assert set(_handle(plant, 2, _command(2, 40, plan_ticks=nc - 1))) == {2}  # what agents send
    assert _handle(plant, 3, _command(3, 40, plan_ticks=nc + 1)) == {}
    assert _handle(plant, 3, _command(3, 40, plan_ticks=50)) == {}
    assert plant.commands_dropped == {"plan_too_long": 2}


def test_join_ids_are_range_checked_and_the_next_id_never_overflows():
    """Report: a join asking for 2**32-1, then an ordinary join: the next id overflowed the
    JoinReply (no answer before the run, a crash mid-run)."""
    plant = _flying_plant(max_uav_id=1000)
    r = _ask(plant, "big", requested_id=2**32 - 1)
    assert not r.accepted and "outside 1..1000" in r.reason
    assert _ask(plant, "edge", requested_id=1000).accepted  # the largest allowed
    r = _ask(plant, "next")  # used to get 1001 (here) or 2**32 (the report)
    assert r.accepted and 2 <= r.uav_id <= 1000 and r.uav_id not in (1, 2, 3, 1000)
    plant._apply_membership()  # mid-run: every flying id still encodes in a measurement
    for u in plant.world.uav_ids:
        msg.encode(msg.new(msg.Measurement, RUN, 41, 0, u))
    assert plant.handler_errors == {}


def test_chain_ids_past_the_maximum_reuse_free_ones():
    c = Chain(max_id=4)
    assert [c.join("leader").uav_id] + [c.join("follower").uav_id for _ in range(3)] == [1, 2, 3, 4]
    c.leave(3)
    assert c.join("follower").uav_id == 3  # the only free id
    with pytest.raises(JoinRefused, match=CHAIN_FULL):
        c.join("follower")
    with pytest.raises(JoinRefused, match=CHAIN_FULL):
        c.join("follower", capacity=4)


def test_joins_before_the_start_are_capped_at_the_fleet_and_mid_run_at_max_uavs():
    """Report: 300 joins, 299 accepted; nothing capped the chain."""
    sc = cfg.load("paper")  # 3 UAVs
    plant = Plant(sc, _Bus(), RUN, max_uavs=5, join_burst=1000)
    replies = [_ask(plant, f"fake-{i}") for i in range(10)]
    assert sum(r.accepted for r in replies) == 3
    assert all(r.reason.startswith(CHAIN_FULL) for r in replies if not r.accepted)
    plant._apply_membership()  # flying: the cap is max_uavs
    replies = [_ask(plant, f"late-{i}") for i in range(10)]
    assert sum(r.accepted for r in replies) == 2 and len(plant.chain) == 5
    assert plant.joins_refused == {"chain_full": 15}


def test_joins_are_rate_limited():
    plant = Plant(cfg.load("paper"), _Bus(), RUN, max_uavs=1000, join_burst=10,
                  join_rate_per_s=1e-3)  # fmt: skip
    plant._apply_membership()
    plant.world.add(99, np.zeros(3))  # "started": the cap is max_uavs, not the fleet
    replies = [_ask(plant, f"fake-{i}") for i in range(300)]
    assert sum(r.accepted for r in replies) == 10
    limited = [r for r in replies if not r.accepted]
    assert all(r.reason.startswith(RATE_LIMITED) for r in limited) and len(limited) == 290
    assert plant.joins_refused == {"rate_limited": 290}


def test_token_bucket_refills_at_its_rate():
    now = [0.0]
    b = TokenBucket(rate_per_s=2.0, burst=3, clock=lambda: now[0])
    assert [b.take() for _ in range(4)] == [True, True, True, False]
    now[0] = 1.0  # two tokens back (hand count: 2/s for 1 s)
    assert [b.take() for _ in range(3)] == [True, True, False]
    now[0] = 100.0  # never more than the burst
    assert sum(b.take() for _ in range(10)) == 3


def test_silent_joins_are_forgotten_after_the_token_timeout():
    """Report: the start waited 120 s for joins that never showed a liveliness token."""
    plant = Plant(cfg.load("paper"), _Bus(), RUN, join_token_timeout_s=0.2, departure_grace_s=0.01)
    for i in range(3):
        assert _ask(plant, f"fake-{i}", "leader" if i == 0 else "follower").accepted
    assert not _ask(plant, "real").accepted  # full
    time.sleep(0.3)
    plant._forget_silent_joins()
    plant._apply_membership(adds=False)
    assert len(plant.chain) == 0 and plant.assigned == {} and plant.agent_names == {}
    assert _ask(plant, "real", "leader").accepted


def test_a_uav_that_never_commands_is_not_waited_for_every_tick():
    """A joined UAV behind a live (or forged) token that never sends a command cost every
    lockstep tick the whole deadline; after LOCKSTEP_GIVE_UP_TICKS misses it is not waited for,
    until a command of it (of any tick: a late agent catching up) arrives."""
    plant = _flying_plant(deadline_s=0.2)
    for _ in range(LOCKSTEP_GIVE_UP_TICKS):
        assert plant.waited_for({1, 2}) == {1, 2}
        plant.hold.missed(1)
        plant.hold.received(2, 15.0, 0.0, [])
    assert plant.waited_for({1, 2}) == {2}
    plant._handle_guarded(("command", keys.command_key(RUN, 1), _command(1, 2)), 40, {})
    assert plant.waited_for({1, 2}) == {1, 2}  # late, but it answers
    plant.heard_at[1] -= 10.0  # and then fell silent for longer than 3 deadlines
    assert plant.waited_for({1, 2}) == {2}
    plant.gone_since[2] = 0.0  # departing: held, not waited on
    assert plant.waited_for({1, 2}) == set()


def test_no_handler_exception_escapes():
    """The join queryable answers an error reply; the command handler, the liveliness and
    topology handlers count and log; nothing raises into Zenoh's thread or the run."""
    plant = _flying_plant()

    def broken(*_):
        raise RuntimeError("a bug")

    plant._spawn_pose = broken
    on_join = plant.guarded("join", plant.on_join, plant._join_failed)
    r = msg.decode(msg.JoinReply, on_join(_join_payload("x")), run_id=RUN)
    assert not r.accepted and "could not handle" in r.reason
    plant.guarded("liveliness", plant.on_liveliness)("swarm/../alive", True)  # a bad key: ignored
    plant.guarded("liveliness", broken)("k", True)
    plant._handle_guarded(("command", "k", None), 40, {})  # not bytes: a TypeError inside
    assert plant.handler_errors == {"join": 1, "liveliness": 1, "command": 1}


# --------------------------------------------------------------------------- agent, handlers
class _AgentBus:
    """What an Agent uses of a Bus; the predecessor's states are fed by the test."""

    faults = None

    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []
        self.states: list[bytes] = []
        self.answers: list[bytes] = []  # the topology queryable's answers

    def put(self, key, payload):
        self.puts.append((key, payload))

    def declare(self, *keys):
        pass

    def undeclare(self, key):
        pass

    def subscribe(self, key, callback):
        return key

    def token(self, key):
        return key

    def unsubscribe(self, entity):
        pass

    def query(self, key, payload, timeout_s):
        return list(self.answers)

    def subscribe_polled(self, key, capacity=64):
        bus = self

        class Sub:
            subscriber = key

            def poll(self, callback):
                while bus.states:
                    callback(key, bus.states.pop(0))

        return Sub()


def _follower() -> tuple[Agent, _AgentBus]:
    reply = msg.new(
        msg.JoinReply, "run", 0, 0, accepted=True, uav_id=2, predecessor_id=1,
        scenario_toml=cfg.dumps(cfg.load("paper")),
    )  # fmt: skip
    bus = _AgentBus()
    a = Agent(bus, "run", reply, None, queue.SimpleQueue(), rejoin=lambda: 1 / 0)
    a.wait_s = 0.0
    return a, bus


def _measurement(k: int, pred: int = 1) -> bytes:
    m = msg.new(msg.Measurement, "run", k, 0, 2, x_m=-40.0 + 7.85 * min(k, 400),
                predecessor_id=pred)  # fmt: skip
    return msg.encode(m)


def _topology(tick: int, links: dict[int, int]) -> bytes:
    t = msg.new(msg.Topology, "run", tick, 0, reason="membership")
    for u, p in links.items():
        t.links.add(uav_id=u, predecessor_id=p)
    return msg.encode(t)


def test_a_forged_topology_of_tick_2_63_does_not_freeze_relinking():
    """Report: a forged Topology with tick 2**63 made every later chain look old."""
    a, _ = _follower()
    for k in range(5):
        a.handle(("measurement", "k", _measurement(k)))
    a.handle(("topology", "k", _topology(FAR - 1, {1: 0, 2: 1})))
    a.handle(("topology", "k", _topology(FAR - 1, {1: 0})))  # nor a forced rejoin
    assert a.removed_at_tick is None
    assert a.drops.count("Topology.tick_out_of_window") == 2
    a.handle(("topology", "k", _topology(40, {1: 0, 3: 1, 2: 3})))  # the plant's
    assert a.pred_id == 3
    a.handle(("measurement", "k", _measurement(41, pred=3)))
    assert a.pilot.last_tick == 41


def test_a_forged_removal_that_the_plants_chain_does_not_confirm_forces_no_rejoin():
    """Report: a forged Topology forced re-joins. A pushed topology without our UAV (a tick
    within the window) is checked against the plant's chain (its queryable) first."""
    a, bus = _follower()
    joins = []

    def rejoin():
        joins.append(1)
        raise agent_mod.JoinFailed("no plant here")

    a.rejoin = rejoin
    a.handle(("measurement", "k", _measurement(0)))
    bus.answers = [_topology(1, {1: 0, 2: 1})]  # the plant's chain: we fly
    a.handle(("topology", "k", _topology(1, {1: 0})))  # forged: "2 departed"
    a._check_membership()
    assert joins == [] and a.removed_at_tick is None
    assert a.drops.count("Topology.unconfirmed_removal") == 1
    bus.answers = [_topology(2, {1: 0})]  # the plant's chain agrees: removed
    a.handle(("topology", "k", _topology(2, {1: 0})))
    with pytest.raises(agent_mod.JoinFailed):
        a._check_membership()
    assert joins == [1]


def test_a_forged_measurement_of_a_far_tick_does_not_freeze_the_agent():
    a, bus = _follower()
    a.handle(("measurement", "k", _measurement(0)))
    a.handle(("measurement", "k", _measurement(FAR - 1)))
    assert a.pilot.last_tick == 0 and a.drops.count("Measurement.tick_out_of_window") == 1
    a.handle(("measurement", "k", _measurement(1)))
    assert a.pilot.last_tick == 1 and len(bus.puts) == 4  # a command and a state per tick


def test_a_forged_predecessor_state_of_a_far_tick_is_dropped():
    a, bus = _follower()
    s = msg.new(msg.AgentState, "run", FAR - 1, 0, 1, x_m=1.0, v_mps=15.0)
    bus.states.append(msg.encode(s))
    a.handle(("measurement", "k", _measurement(0)))
    assert a.pilot.buffer.latest_tick < TICK_WINDOW
    assert a.drops.count("AgentState.tick_out_of_window") == 1


@pytest.mark.parametrize(
    ("tick", "ticks", "ends"),
    [(FAR - 1, 400, False), (400, 400, False), (399, 401, False), (399, 400, True), (3, 4, True)],
)
def test_a_run_summary_needs_a_plausible_tick(tick, ticks, ends):
    """Report: one forged RunSummary made a real follower exit 0. It must be of the run (the
    decode checks), of a tick near ours that the scenario reaches (paper: 400 ticks)."""
    a, _ = _follower()
    a.handle(("measurement", "k", _measurement(0)))
    s = msg.new(msg.RunSummary, "run", tick, 0, ticks=ticks)
    a.handle(("summary", "k", msg.encode(s)))
    assert a.done.is_set() is ends


def test_the_agent_asks_again_after_the_plants_temporary_refusals():
    """Rate limited and chain full are worth asking again; an id out of range is not."""
    assert agent_mod._retry(f"{RATE_LIMITED}: ask again later")
    assert agent_mod._retry(f"{CHAIN_FULL}: 3 of 3 UAVs fly")
    assert agent_mod._retry("UAV id 4 is already flying")
    assert not agent_mod._retry("requested UAV id 4294967295 outside 1..100000")

    class Plantish:
        def __init__(self):
            self.n = 0

        def query(self, key, payload, timeout_s):
            self.n += 1
            ok = self.n >= 3
            r = msg.new(msg.JoinReply, "r", 0, 0, accepted=ok, uav_id=2 if ok else 0,
                        reason="" if ok else f"{RATE_LIMITED}: ask again later")  # fmt: skip
            return [msg.encode(r)]

    bus = Plantish()
    reply = agent_mod.join(bus, "r", "follower", 0, "f", timeout_s=30.0)
    assert reply.accepted and reply.uav_id == 2 and bus.n == 3


def test_the_window():
    assert tick_plausible(1000, 0) and not tick_plausible(1001, 0)
    assert tick_plausible(5000, 0, silent_s=1.0)  # heard nothing for 1 s: a plant ran on
    assert not tick_plausible(FAR - 1, 0, silent_s=1e9)
    assert not tick_plausible(0, 1001) and tick_plausible(0, 1001, behind=None)


# --------------------------------------------------------------------------- processes
def _summary(proc, timeout_s: float) -> dict:
    try:
        out, err = proc.communicate(timeout=timeout_s)
    except Exception:
        stop(proc)
        out, err = proc.communicate()
    assert proc.returncode == 0, f"plant failed ({proc.returncode}):\n{err[-3000:]}"
    line = next(ln for ln in out.splitlines() if ln.startswith("SUMMARY "))
    return json.loads(line[len("SUMMARY ") :])


def _agents(router: str, run_id: str, n: int = 3):
    roles = ["leader"] + ["follower"] * (n - 1)
    return [start("agent", "--role", r, "--connect", router, "--run-id", run_id) for r in roles]


def _join_query(bus: Bus, run_id: str, name: str, requested_id: int = 0):
    req = msg.new(msg.JoinRequest, run_id, 0, 1, requested_id=requested_id, agent_name=name,
                  pid=7, role=pb.ROLE_FOLLOWER)  # fmt: skip
    return [msg.decode(msg.JoinReply, r, run_id=run_id)
            for r in bus.query(keys.join_key(run_id), msg.encode(req), timeout_s=2.0)]  # fmt: skip


@pytest.mark.zenoh
def test_forged_traffic_is_dropped_and_the_run_is_swarm_sims(router, tmp_path):
    """A saboteur on the bus, every tick: a command on uav/999 with header UAV 1, a command of
    a far tick, one with an over-long plan, a measurement, a predecessor state and a topology
    of tick 2**63 - 1, a run summary of that tick. The plant drops and counts the commands;
    the agents drop the rest; the lockstep run is still exactly `swarm sim`'s."""
    run_id = "forged"
    traj = tmp_path / "traj.npz"
    plant = start("plant", "paper", "--connect", router, "--run-id", run_id,
                  "--trajectory", str(traj))  # fmt: skip
    agents = _agents(router, run_id)
    stop_flag, sent = threading.Event(), {"n": 0}

    def saboteur():
        with Bus(connect=[router]) as bus:
            ticks: queue.SimpleQueue = queue.SimpleQueue()
            bus.subscribe(keys.plant_state_key(run_id), lambda k, p: ticks.put(p))
            while not stop_flag.is_set():
                try:
                    raw = ticks.get(timeout=0.2)
                except queue.Empty:
                    continue
                k = msg.peek_header(raw).tick
                far = FAR - 1
                forged = [
                    (keys.command_key(run_id, 999), _cmd(run_id, 1, k)),
                    (keys.command_key(run_id, 2), _cmd(run_id, 2, far)),
                    (keys.command_key(run_id, 3), _cmd(run_id, 3, k, plan_ticks=50)),
                    (keys.measurement_key(run_id, 2), msg.encode(msg.new(
                        msg.Measurement, run_id, far, 0, 2, predecessor_id=1))),
                    (keys.state_key(run_id, 1), msg.encode(msg.new(
                        msg.AgentState, run_id, far, 0, 1, v_mps=15.0))),
                    (keys.topology_key(run_id), msg.encode(msg.new(
                        msg.Topology, run_id, far, 0, reason="membership"))),
                    (keys.summary_key(run_id), msg.encode(msg.new(
                        msg.RunSummary, run_id, far, 0, ticks=far))),
                ]  # fmt: skip
                for key, payload in forged:
                    bus.put(key, payload)
                    sent["n"] += 1

    th = threading.Thread(target=saboteur)
    th.start()
    try:
        summary = _summary(plant, 180)
    finally:
        stop_flag.set()
        th.join(10)
    assert wait_all(agents, 30.0) == [0, 0, 0]
    assert sent["n"] > 7 * 100
    dropped = summary["commands_dropped"]
    assert dropped["key_header_mismatch"] > 100, dropped
    assert dropped["tick_out_of_window"] > 100, dropped
    assert dropped["plan_too_long"] > 100, dropped
    assert summary["handler_errors"] == {}
    # Nothing forged flew, no agent re-joined or stopped early: `swarm sim`'s run.
    assert summary["command_misses"] == 0 and sorted(summary["joins"]) == [1, 2, 3]
    ref = sim.run(cfg.load("paper"))
    got = np.load(traj)
    assert np.abs(got["pose"] - ref.pose[: ref.scenario.ticks]).max() <= 1e-9
    for u, r in zip(summary["uavs"], ref.metrics.uavs, strict=True):
        assert u["rms_error_m"] == pytest.approx(r.rms_error_m, rel=1e-9)
        # the running sketch's bound (swarm.model.running): 0.5 % of numpy's percentile
        assert abs(u["solver_iterations_p50"] - r.solver_iterations_p50) <= (
            0.005 * r.solver_iterations_p50 + 1e-9
        )


def _cmd(run_id: str, uav: int, tick: int, plan_ticks: int = 4) -> bytes:
    c = msg.new(msg.Command, run_id, tick, 0, uav, v_mps=15.0, omega_radps=0.0,
                plan_v_mps=[15.0] * plan_ticks, plan_omega_radps=[0.0] * plan_ticks)  # fmt: skip
    return msg.encode(c)


@pytest.mark.zenoh
def test_join_id_overflow_gets_an_error_reply_and_the_run_completes(router):
    """Report: a join for 2**32 - 1, then an ordinary join: before the run followers failed
    with "no plant answered", mid-run the plant crashed."""
    run_id = "overflow"
    plant = start("plant", "paper", "--connect", router, "--run-id", run_id,
                  "--join-token-timeout", "1", "--deadline-ms", "300")  # fmt: skip
    with Bus(connect=[router]) as bus:
        t_end = time.monotonic() + 60
        replies = []
        while not replies and time.monotonic() < t_end:  # the plant may still be starting
            replies = _join_query(bus, run_id, "big", requested_id=2**32 - 1)
        (r,) = replies
        assert not r.accepted and "outside 1..100000" in r.reason
        agents = _agents(router, run_id)
        measured = threading.Event()
        bus.subscribe(keys.plant_state_key(run_id), lambda k, p: measured.set())
        assert measured.wait(90), "the run did not start"
        # Mid-run: the largest id, then an ordinary join (which used to get 2**32).
        (edge,) = _join_query(bus, run_id, "edge", requested_id=100_000)
        (nxt,) = _join_query(bus, run_id, "next")
        assert edge.accepted and nxt.accepted and 2 <= nxt.uav_id <= 100_000
        summary = _summary(plant, 180)
    assert wait_all(agents, 30.0) == [0, 0, 0]
    assert summary["ticks"] == 400 and summary["handler_errors"] == {}
    assert summary["joins_refused"] == {"refused": 1}
    assert {1, 2, 3, 100_000, nxt.uav_id} == set(summary["joins"])


@pytest.mark.zenoh
def test_a_flood_of_joins_is_capped_and_rate_limited_and_the_run_completes(router):
    """Report: 300 fake joins in 0.1 s: 299 accepted, the start waited 120 s for them."""
    run_id = "flood"
    plant = start("plant", "paper", "--connect", router, "--run-id", run_id,
                  "--join-burst", "10", "--join-rate", "20",
                  "--join-token-timeout", "2")  # fmt: skip
    answers: list = []
    with Bus(connect=[router]) as bus:
        t_end = time.monotonic() + 60
        while not _join_query(bus, run_id, "probe-ready", requested_id=2**32 - 1):
            assert time.monotonic() < t_end, "the plant did not answer"

        def flood(j):
            for i in range(30):
                answers.extend(_join_query(bus, run_id, f"fake-{j}-{i}"))

        threads = [threading.Thread(target=flood, args=(j,)) for j in range(10)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(60)
    assert len(answers) == 300
    fakes = sum(r.accepted for r in answers)
    agents = _agents(router, run_id)
    summary = _summary(plant, 240)
    assert wait_all(agents, 30.0) == [0, 0, 0]
    assert fakes <= 3  # the fleet's count before the start
    refused = summary["joins_refused"]
    assert refused["rate_limited"] >= 250, refused
    assert summary["ticks"] == 400
    # The fakes never showed a token: forgotten, and the real agents flew the run.
    assert summary["joins_total"] == fakes + 3 and summary["departures_total"] == fakes
    assert len(summary["uavs"]) == 3 and summary["command_misses"] == 0


@pytest.mark.parametrize("n", [1, 2, 3, 8, 9, 50, 257])
def test_the_running_min_separation_is_the_summarys(n):
    """The plant's minimum separation per tick (its summary keeps the running minimum)
    against swarm.model.metrics.min_separation, the all-ticks array version it replaces."""
    from swarm.plant.plant import _min_separation_now

    from swarm.model.metrics import min_separation

    xy = np.random.default_rng(n).normal(0.0, 100.0, (n, 2))
    want = min_separation(xy[None])
    assert _min_separation_now(xy) == pytest.approx(want, rel=1e-12)
