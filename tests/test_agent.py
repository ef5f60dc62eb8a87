"""agents.agent: a bug met while handling a measurement on its subscriber's thread stops the
agent with that error (as it would on the main thread), instead of leaving it silent."""

from __future__ import annotations

import queue
import threading

import pytest
from swarm.agents.agent import Agent


def _bare_agent() -> Agent:
    """An Agent with only what on_measurement_sample and run touch (no bus, no join)."""
    a = Agent.__new__(Agent)
    a.work, a.done, a.failure = threading.Lock(), threading.Event(), None
    a.inbox, a.plant_gone_since = queue.SimpleQueue(), None
    a.measured_at = a.removed_at_tick = None  # never measured: no membership check
    a.name = ""  # an agent name the plant's links may carry
    return a


def test_an_error_in_the_measurement_thread_stops_the_agent_with_it():
    a = _bare_agent()

    def broken(item):
        raise ZeroDivisionError("a bug in the step")

    a.handle = broken
    t = threading.Thread(target=a.on_measurement_sample, args=("k", b"payload"))
    t.start()
    t.join(5.0)
    assert a.done.is_set()
    with pytest.raises(ZeroDivisionError, match="a bug in the step"):
        a.run()


def test_measurements_and_main_thread_messages_are_handled_one_at_a_time():
    a = _bare_agent()
    inside, overlaps = [0], []

    def handle(item):
        inside[0] += 1
        overlaps.append(inside[0])
        threading.Event().wait(0.002)
        inside[0] -= 1

    a.handle = handle
    threads = [threading.Thread(target=a.on_measurement_sample, args=("k", b"")) for _ in range(8)]
    for _ in range(8):
        a.inbox.put(("topology", "k", b""))
    runner = threading.Thread(target=a.run)
    runner.start()
    for t in threads:
        t.start()
    for t in threads:
        t.join(5.0)
    a._trace = lambda: None
    a.done.set()
    runner.join(5.0)
    assert len(overlaps) == 16 and max(overlaps) == 1


def test_a_process_flying_several_uavs_fails_if_one_of_them_fails():
    from swarm.agents.agent import run_all

    class Fake:
        def __init__(self, uav_id, outcome):
            self.uav_id, self.outcome = uav_id, outcome

        def run(self):
            if isinstance(self.outcome, BaseException):
                raise self.outcome
            return self.outcome

    assert run_all([Fake(1, 0), Fake(2, 0)]) == 0
    assert run_all([Fake(1, 0), Fake(2, ZeroDivisionError("bug")), Fake(3, 0)]) == 1
    assert run_all([Fake(1, 3), Fake(2, ZeroDivisionError("bug"))]) == 3


def _topology(tick: int, links: dict[int, int], names: dict[int, str] | None = None) -> bytes:
    from swarm.wire import messages as msg

    t = msg.new(msg.Topology, "run", tick, tick * 10**8, reason="membership")
    for u, p in links.items():
        t.links.add(uav_id=u, predecessor_id=p, agent_name=(names or {}).get(u, ""))
    return msg.encode(t)


def test_a_topology_older_than_the_last_measurement_does_not_relink():
    """Topology (main thread) and measurements (their own thread) are not handled in arrival
    order: a topology of tick k handled after the measurement of tick >= k says nothing the
    measurement did not, and an older chain must not undo a re-link the measurement made."""
    from swarm.wire import messages as msg

    class Pilot:
        last_tick, pred_id = 40, 3

    a = _bare_agent()
    a.uav_id, a.run_id, a.pilot, a.drops = 4, "run", Pilot(), msg.DropCounter()
    a.chain_tick = 40  # the measurement of tick 40 said: 4 follows 3
    relinks: list[tuple[int, int]] = []
    a._relink = lambda pred, tick: relinks.append((pred, tick))
    # Topologies from ticks whose measurements were handled already, with a chain in which 4
    # followed 2 (the measurements since said 3): late, they must not re-link.
    for tick in (12, 39, 40):
        a.handle(("topology", "k", _topology(tick, {2: 1, 4: 2})))
    assert relinks == []
    a.handle(("topology", "k", _topology(41, {2: 1, 4: 2})))  # newer: 3 departed at tick 41
    assert relinks == [(2, 41)]


class _Sample:
    def __init__(self, key: str, payload: bytes) -> None:
        self.key_expr, self._payload = key, payload

    @property
    def payload(self):
        return self

    def to_bytes(self) -> bytes:
        return self._payload


class _FakeBus:
    """What an Agent uses of a Bus: puts recorded, the predecessor's states fed by the test."""

    faults = None

    def __init__(self) -> None:
        self.puts: list[tuple[str, bytes]] = []
        self.states: list[_Sample] = []
        self.declared: set[str] = set()  # publishers, subscriptions and tokens, by key
        self.queries: list[str] = []
        self.answers: dict[str, list[bytes]] = {}  # key -> the replies to a query on it

    def put(self, key: str, payload: bytes) -> None:
        self.puts.append((key, payload))

    def declare(self, *keys: str) -> None:
        self.declared.update(f"pub {k}" for k in keys)

    def undeclare(self, key: str) -> None:
        self.declared.discard(f"pub {key}")

    def subscribe(self, key: str, callback):
        self.declared.add(f"sub {key}")
        return f"sub {key}"

    def token(self, key: str):
        self.declared.add(f"token {key}")
        return f"token {key}"

    def unsubscribe(self, entity) -> None:
        self.declared.discard(entity)

    def query(self, key: str, payload: bytes, timeout_s: float) -> list[bytes]:
        self.queries.append(key)
        return list(self.answers.get(key, []))

    def deliver(self, sample, callback) -> None:
        from swarm.wire.transport import Bus

        Bus.deliver(self, sample, callback)  # type: ignore[arg-type]

    def subscribe_polled(self, key: str, capacity: int = 64):
        from swarm.wire.transport import PolledSubscription

        bus = self

        class Sub:
            def try_recv(self):
                return bus.states.pop(0) if bus.states else None

        return PolledSubscription(self, Sub())


def _reply(uav_id: int = 2, pred_id: int = 1, tick: int = 0):
    from swarm import config as cfg
    from swarm.wire import messages as msg

    return msg.new(
        msg.JoinReply, "run", tick, 0, accepted=True, uav_id=uav_id, predecessor_id=pred_id,
        scenario_toml=cfg.dumps(cfg.load("paper")),
    )  # fmt: skip


def _follower(pred_id: int = 1, rejoin=None):
    """A real Agent (UAV 2, the paper scenario) on a fake bus."""
    bus = _FakeBus()
    return Agent(bus, "run", _reply(2, pred_id), None, queue.SimpleQueue(), rejoin), bus


def _measurement(k: int, pred_id: int = 1) -> bytes:
    from swarm.wire import messages as msg

    m = msg.new(
        msg.Measurement, "run", k, k * 500_000_000, 2, x_m=-40.0 + 7.85 * k, y_m=0.0,
        theta_rad=0.0, predecessor_id=pred_id,
    )  # fmt: skip
    return msg.encode(m)


def _state(k: int, uav: int = 1) -> _Sample:
    from swarm.wire import keys
    from swarm.wire import messages as msg

    s = msg.new(
        msg.AgentState, "run", k, k * 500_000_000, uav, x_m=7.85 * k, y_m=0.0, theta_rad=0.0,
        v_mps=15.7, omega_radps=0.0,
    )  # fmt: skip
    return _Sample(keys.state_key("run", uav), msg.encode(s))


def test_a_silent_predecessor_is_waited_for_once_not_at_every_tick():
    """A hung predecessor cost every tick the whole wait for its state; in real time the agent
    fell behind the plant (swarm up --chaos stop). Once a wait runs out, the next ticks bridge
    at once, until a state arrives again."""
    import time

    a, bus = _follower()
    a.wait_s = 0.2
    for k in range(6):  # the predecessor's states of ticks 0..5 arrive, then it goes silent
        bus.states.append(_state(k))
        a.handle(("measurement", "k", _measurement(k)))
    took = []
    for k in range(6, 12):
        t = time.monotonic()
        a.handle(("measurement", "k", _measurement(k)))
        took.append(time.monotonic() - t)
    assert max(took[:3]) < 0.1, took  # ticks 6-8 track states 3-5 (D = 3): in the buffer
    assert took[3] >= 0.2, took  # tick 9 waits for state 6, which never comes
    assert max(took[4:]) < 0.1, took  # still silent: bridged at once
    assert len(bus.puts) == 2 * 12  # a command and a state for every measurement
    bus.states.append(_state(12))  # back: its next missing state is waited for again
    a.handle(("measurement", "k", _measurement(12)))
    t = time.monotonic()
    a.handle(("measurement", "k", _measurement(16)))
    assert time.monotonic() - t >= 0.2


def test_a_measurement_older_than_the_last_topology_does_not_relink():
    """An agent behind the plant handles measurements from before a departure after the
    topology that announced it: they must not re-link it back to the departed UAV."""
    a, _bus = _follower(pred_id=3)
    a.wait_s = 0.0
    for k in range(5):
        a.handle(("measurement", "k", _measurement(k, pred_id=3)))
    a.handle(("topology", "k", _topology(40, {1: 0, 2: 1})))  # 3 departed at tick 40
    assert a.pred_id == 1
    a.handle(("measurement", "k", _measurement(5, pred_id=3)))  # late, from before
    assert a.pred_id == 1
    a.handle(("measurement", "k", _measurement(41, pred_id=1)))
    a.handle(("measurement", "k", _measurement(42, pred_id=4)))  # newer: the chain changed
    assert a.pred_id == 4


def test_an_agent_removed_by_the_plant_joins_again_and_flies_the_new_uav():
    """Hung or cut off longer than the plant's departure grace, an agent is removed from the
    chain; it used to idle until the end of the run. A topology without its UAV (newer than
    its join) makes it join again and fly the UAV the plant then assigns."""
    from swarm.wire import keys

    joins = []
    a, bus = _follower(rejoin=lambda: joins.append(1) or _reply(uav_id=5, pred_id=4, tick=61))
    a.wire()
    a.wait_s = 0.0
    for k in range(3):
        a.handle(("measurement", "k", _measurement(k)))
    a.handle(("topology", "k", _topology(0, {1: 0})))  # from before the join: not a removal
    a._check_membership()
    assert joins == [] and a.uav_id == 2
    a.handle(("topology", "k", _topology(60, {1: 0, 3: 1, 4: 3})))  # 2 departed at tick 60
    a._check_membership()
    assert joins == [1]
    assert (a.uav_id, a.pred_id, a.pilot.last_tick) == (5, 4, -1)  # a new UAV, from scratch
    assert bus.declared == {
        f"pub {keys.state_key('run', 5)}", f"pub {keys.command_key('run', 5)}",
        f"sub {keys.measurement_key('run', 5)}", f"token {keys.alive_uav_key('run', 5)}",
    }  # fmt: skip
    a._check_membership()
    assert joins == [1]  # once


def test_a_silent_agent_asks_the_plant_for_its_chain():
    """The topology that removed a UAV is lost to an agent that was hung when it was
    published: without measurements for SILENT_S it asks the plant's chain, and joins again
    only if its UAV is not in it."""
    import time

    from swarm.wire import keys

    joins = []
    a, bus = _follower(rejoin=lambda: joins.append(1) or _reply(uav_id=5, pred_id=4, tick=90))
    a.wait_s = 0.0
    a._check_membership()
    assert bus.queries == []  # not flying yet (the plant may wait for more agents)
    a.handle(("measurement", "k", _measurement(0)))
    a._check_membership()
    assert bus.queries == []  # heard just now
    bus.answers[keys.topology_key("run")] = [_topology(30, {1: 0, 2: 1})]  # still flying
    a.measured_at = time.monotonic() - 5.0
    a._check_membership()
    a._check_membership()
    assert bus.queries == [keys.topology_key("run")]  # once per SILENT_S
    assert joins == [] and a.uav_id == 2
    bus.answers[keys.topology_key("run")] = [_topology(80, {1: 0, 3: 1})]  # removed
    a.asked_at -= 5.0
    a._check_membership()
    assert joins == [1] and a.uav_id == 5


def test_a_restarted_plant_is_joined_again():
    """A plant that crashed and was restarted (Docker's restart policy) has an empty chain
    and ticks from 0 again: the agents' check finds their UAV missing from the chain it
    answers, whatever its tick, and they join it; its ticks then count as new."""
    import time

    from swarm.wire import keys

    joins = []
    a, bus = _follower(rejoin=lambda: joins.append(1) or _reply(uav_id=2, pred_id=1, tick=0))
    a.wait_s = 0.0
    for k in range(50):
        a.handle(("measurement", "k", _measurement(k)))
    a.handle(("topology", "k", _topology(3, {1: 0})))  # a late one, pushed: not a removal
    a._check_membership()
    assert joins == []
    bus.answers[keys.topology_key("run")] = [_topology(0, {})]  # the new plant, no one yet
    a.measured_at = time.monotonic() - 5.0
    a._check_membership()
    assert joins == [1] and a.pilot.last_tick == -1
    a.handle(("measurement", "k", _measurement(0)))  # the new plant's first tick is flown
    assert a.pilot.last_tick == 0 and len(bus.puts) == 2 * 51
    a.handle(("topology", "k", _topology(1, {1: 0, 3: 1, 2: 3})))  # and its chain applies
    assert a.pred_id == 3


def test_our_uav_id_flown_by_another_agent_is_not_ours():
    """A restarted plant gives ids in join order: the agent that joins it first may get our old
    id. The chain names each UAV's agent; ours is missing from it, so we join too."""
    import time

    from swarm.wire import keys

    joins = []
    a, bus = _follower(rejoin=lambda: joins.append(1) or _reply(uav_id=3, pred_id=2, tick=0))
    a.name, a.wait_s = "follower-me", 0.0
    a.handle(("measurement", "k", _measurement(0)))
    bus.answers[keys.topology_key("run")] = [_topology(9, {1: 0, 2: 1}, {2: "follower-me"})]
    a.measured_at = time.monotonic() - 5.0
    a._check_membership()
    assert joins == []  # ours, by name
    bus.answers[keys.topology_key("run")] = [_topology(0, {2: 0}, {2: "follower-other"})]
    a.asked_at -= 5.0
    a._check_membership()
    assert joins == [1] and a.uav_id == 3


def test_an_agent_waiting_for_the_plant_says_so_and_then_fails(monkeypatch, caplog):
    """No plant answers the join: the agent says so every JOIN_NOTE_S, naming the run and the
    usual causes, then fails with the key it asked (never a silent wait)."""
    from agents import agent as agent_mod

    class NoPlant:
        def __init__(self) -> None:
            self.asked: list[str] = []

        def query(self, key, payload, timeout_s):
            self.asked.append(key)
            return []

    monkeypatch.setattr(agent_mod, "JOIN_NOTE_S", 0.3)
    bus = NoPlant()
    with (
        caplog.at_level("WARNING", logger="swarm.agent"),
        pytest.raises(
            agent_mod.JoinFailed, match=r"no plant answered on swarm/r1/plant/join within 1 s"
        ),
    ):
        agent_mod.join(bus, "r1", "follower", 0, "f", timeout_s=1.0)
    notes = [r.getMessage() for r in caplog.records if "no plant has answered" in r.getMessage()]
    assert 2 <= len(notes) <= 4, notes
    assert "--run-id r1" in notes[0] and "--mode client" in notes[0]
    assert set(bus.asked) == {"swarm/r1/plant/join"}
