"""swarm.wire.transport on loopback: a polled subscription keeps its samples in Zenoh until polled,
in order, the newest ones when more arrived than it holds, through receive-side fault rules."""

from __future__ import annotations

import time

from swarm.faults.injector import FaultInjector, parse_rules
from swarm.processes.launcher import free_port
from swarm.wire.transport import Bus


def _pair():
    ep = f"tcp/127.0.0.1:{free_port()}"
    a = Bus(mode="peer", listen=[ep])
    b = Bus(mode="peer", connect=[ep])
    return a, b


def _poll_until(sub, n: int, got: list, timeout_s: float = 5.0) -> None:
    t_end = time.monotonic() + timeout_s
    while len(got) < n and time.monotonic() < t_end:
        sub.poll(lambda k, p: got.append((k, p)))
        time.sleep(0.01)


def test_samples_wait_until_polled_and_come_in_order():
    a, b = _pair()
    with a, b:
        sub = b.subscribe_polled("t/state", capacity=16)
        a.declare("t/state")
        time.sleep(0.5)  # the subscription reaches the publisher
        assert sub.poll(lambda k, p: None) == 0
        for i in range(5):
            a.put("t/state", bytes([i]))
        got: list = []
        _poll_until(sub, 5, got)
        assert [p for _, p in got] == [bytes([i]) for i in range(5)]
        assert {k for k, _ in got} == {"t/state"}
        assert sub.poll(lambda k, p: None) == 0  # taken once


def test_a_full_subscription_keeps_the_newest_samples():
    a, b = _pair()
    with a, b:
        sub = b.subscribe_polled("t/state", capacity=4)
        a.declare("t/state")
        time.sleep(0.5)
        for i in range(10):
            a.put("t/state", bytes([i]))
        time.sleep(0.5)  # all delivered into the ring meanwhile
        got: list = []
        sub.poll(lambda k, p: got.append(p))
        assert got == [bytes([i]) for i in range(6, 10)]


def test_receive_side_fault_rules_apply_to_polled_samples():
    a, b = _pair()
    with a, b:
        b.faults = FaultInjector(parse_rules(["drop:*:p=1,side=receive"]), timer_thread=False)
        sub = b.subscribe_polled("swarm/default/uav/1/state", capacity=8)
        a.declare("swarm/default/uav/1/state")
        time.sleep(0.5)
        for i in range(3):
            a.put("swarm/default/uav/1/state", bytes([i]))
        time.sleep(0.5)
        got: list = []
        assert sub.poll(lambda k, p: got.append(p)) == 3  # taken from Zenoh...
        assert got == []  # ...and dropped by the rule
        assert b.faults.totals()["dropped"] == 3
