"""agents.agent: a bug met while handling a measurement on its subscriber's thread stops the
agent with that error (as it would on the main thread), instead of leaving it silent."""

from __future__ import annotations

import queue
import threading

import pytest

from agents.agent import Agent


def _bare_agent() -> Agent:
    """An Agent with only what on_measurement_sample and run touch (no bus, no join)."""
    a = Agent.__new__(Agent)
    a.work, a.done, a.failure = threading.Lock(), threading.Event(), None
    a.inbox, a.plant_gone_since = queue.SimpleQueue(), None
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
    from agents.agent import run_all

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


def _topology(tick: int, links: dict[int, int]) -> bytes:
    from swarm import messages as msg

    t = msg.new(msg.Topology, "run", tick, tick * 10**8, reason="membership")
    for u, p in links.items():
        t.links.add(uav_id=u, predecessor_id=p)
    return msg.encode(t)


def test_a_topology_older_than_the_last_measurement_does_not_relink():
    """Topology (main thread) and measurements (their own thread) are not handled in arrival
    order: a topology of tick k handled after the measurement of tick >= k says nothing the
    measurement did not, and an older chain must not undo a re-link the measurement made."""
    from swarm import messages as msg

    class Pilot:
        last_tick, pred_id = 40, 3

    a = _bare_agent()
    a.uav_id, a.run_id, a.pilot, a.drops = 4, "run", Pilot(), msg.DropCounter()
    relinks: list[tuple[int, int]] = []
    a._relink = lambda pred, tick: relinks.append((pred, tick))
    # Topologies from ticks whose measurements were handled already, with a chain in which 4
    # followed 2 (the measurements since said 3): late, they must not re-link.
    for tick in (12, 39, 40):
        a.handle(("topology", "k", _topology(tick, {2: 1, 4: 2})))
    assert relinks == []
    a.handle(("topology", "k", _topology(41, {2: 1, 4: 2})))  # newer: 3 departed at tick 41
    assert relinks == [(2, 41)]
