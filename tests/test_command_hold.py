"""What the plant flies for a missing command: the plan, then a hold, then the safe command."""

import pytest

from swarm.command_hold import CommandHold

DT, TIMEOUT, LOITER = 0.5, 2.0, 5.0


def test_before_the_first_command_the_safe_command_is_flown():
    h = CommandHold(DT, TIMEOUT, LOITER)
    assert h.command(1) == (LOITER, 0.0)


def test_a_received_command_is_flown_and_ends_a_silence():
    h = CommandHold(DT, TIMEOUT, LOITER)
    h.received(1, 15.0, 0.1, [(15.1, 0.2)])
    assert h.command(1) == (15.0, 0.1)
    h.missed(1)
    h.received(1, 14.0, 0.0, [])
    assert h.command(1) == (14.0, 0.0) and h.streak[1] == 0


def test_missing_commands_fly_the_plan_then_hold_its_last_sample():
    h = CommandHold(DT, TIMEOUT, LOITER)
    h.received(2, 15.0, 0.1, [(15.1, 0.2), (15.2, 0.3)])
    flown = []
    for _ in range(3):
        h.missed(2)
        flown.append(h.command(2))
    assert flown == [(15.1, 0.2), (15.2, 0.3), (15.2, 0.3)]
    assert h.planned_commands == 2


def test_after_the_timeout_the_safe_command_orbits_slowing_to_the_loiter_speed():
    h = CommandHold(DT, TIMEOUT, LOITER)
    h.received(3, 15.0, 0.4, [])
    for _ in range(4):  # 2 s: still the hold
        h.missed(3)
    assert h.command(3) == (15.0, 0.4) and h.safe_commands == 0
    speeds = []
    for _ in range(30):
        h.missed(3)
        speeds.append(h.command(3))
    assert h.safe_commands == 1  # counted once per silence
    assert all(w == 0.4 for _, w in speeds)  # the last turn rate held: an orbit
    assert speeds[0][0] == pytest.approx(15.0 - DT * 1.0)  # slows at 1 m/s^2
    assert speeds[-1][0] == LOITER


def test_forget_drops_a_departed_uav():
    h = CommandHold(DT, TIMEOUT, LOITER)
    h.received(4, 15.0, 0.0, [(1.0, 0.0)])
    h.forget(4)
    assert h.command(4) == (LOITER, 0.0) and 4 not in h.plans
