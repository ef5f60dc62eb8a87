"""What the plant flies for a missing command: the policy, the plan, a hold, the safe command."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from swarm.control.command_hold import CommandHold, PolicySample, policy_command
from swarm.wire.examples import example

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


VEHICLE = SimpleNamespace(v_min_mps=0.0, v_max_mps=50.0, omega_max_radps=1.5)
DU = ((-5.0, -math.pi / 10), (5.0, math.pi / 10))
GAIN = np.array([[-2.0, 0.0, 0.0], [0.0, -0.2, -5.0]])


def _sample(e_pred=(0.9, -0.5, 0.12)) -> PolicySample:
    return PolicySample(
        np.array([10.0, 5.0, 0.1, 15.0, 0.05]), np.array(e_pred), np.array([0.3, -0.02]), GAIN
    )


def test_policy_command_by_hand():
    # pose (9, 5.5, 0): e = (1, -0.5, 0.1); e - e_pred = (0.1, 0, -0.02);
    # K de = (-0.2, 0.1); u_c = (0.1, 0.08); v = 15 cos 0.1 - 0.1, omega = 0.05 - 0.08.
    v, w = policy_command(_sample(), np.array([9.0, 5.5, 0.0]), VEHICLE, *DU)
    assert v == pytest.approx(15.0 * math.cos(0.1) - 0.1, abs=1e-12)
    assert w == pytest.approx(-0.03, abs=1e-12)


def test_policy_command_at_the_predicted_error_is_the_planned_input():
    s = _sample(e_pred=(1.0, -0.5, 0.1))
    v, w = policy_command(s, np.array([9.0, 5.5, 0.0]), VEHICLE, *DU)
    assert (v, w) == pytest.approx((15.0 * math.cos(0.1) - 0.3, 0.05 + 0.02), abs=1e-12)


def test_policy_correction_is_clipped_to_the_input_moves_and_the_speeds_saturated():
    # e - e_pred = (-99.9, 0, -0.02) -> K de = (199.8, 0.1): clipped to 5 m/s; then the vehicle.
    s = _sample(e_pred=(100.9, -0.5, 0.12))
    v, w = policy_command(s, np.array([9.0, 5.5, 0.0]), VEHICLE, *DU)
    assert v == pytest.approx(15.0 * math.cos(0.1) - 0.3 - 5.0, abs=1e-12)
    assert w == pytest.approx(-0.03, abs=1e-12)
    s = PolicySample(s.ref, s.e_pred, np.array([30.0, -3.0]), GAIN)
    assert policy_command(s, np.array([9.0, 5.5, 0.0]), VEHICLE, *DU) == (0.0, 1.5)


def test_the_heading_difference_is_wrapped():
    # e_theta = -pi + 0.05 and e_pred's pi - 0.05 are 0.1 rad apart, not 2 pi - 0.1:
    # K de = (0, -0.5), clipped to -pi/10; omega = 0.05 - (-0.02 - pi/10).
    ref = np.array([10.0, 5.0, -math.pi + 0.05, 15.0, 0.05])
    s = PolicySample(ref, np.array([1.0, -0.5, math.pi - 0.05]), np.array([0.3, -0.02]), GAIN)
    _, w = policy_command(s, np.array([9.0, 5.5, 0.0]), VEHICLE, *DU)
    assert w == pytest.approx(0.05 + 0.02 + math.pi / 10, abs=1e-12)


def test_missing_commands_fly_the_policy_on_the_true_pose_then_the_plan():
    h = CommandHold(DT, TIMEOUT, LOITER, VEHICLE, DU)
    h.received(2, 15.0, 0.1, [(15.1, 0.2), (15.2, 0.3)], [_sample()])
    pose = np.array([9.0, 5.5, 0.0])
    h.missed(2, pose)
    assert h.command(2) == policy_command(_sample(), pose, VEHICLE, *DU)
    h.missed(2, pose)  # no policy for the second tick: the plan's
    assert h.command(2) == (15.2, 0.3)
    assert (h.planned_commands, h.policy_commands) == (2, 1)


@pytest.mark.parametrize(
    "hold",
    [
        CommandHold(DT, TIMEOUT, LOITER, VEHICLE, DU, use_policy=False),
        CommandHold(DT, TIMEOUT, LOITER),  # no limits: no policy
    ],
)
def test_without_the_policy_the_plan_is_flown(hold):
    hold.received(2, 15.0, 0.1, [(15.1, 0.2)], [_sample()])
    hold.missed(2, np.array([9.0, 5.5, 0.0]))
    assert hold.command(2) == (15.1, 0.2) and hold.policy_commands == 0


def test_a_decoded_commands_policy_is_flown_as_sent():
    """The plant keeps the decoded Command's policy (swarm.wire.messages.CommandPolicy, lazy)."""
    from swarm.wire import messages as msg

    m = example(msg.Measurement)
    cmd, _ = msg.command_and_state("r", m, 15.0, 0.1, [(15.1, 0.2)], 1, [_sample()])
    decoded = msg.decode(msg.Command, msg.encode(cmd))
    h = CommandHold(DT, TIMEOUT, LOITER, VEHICLE, DU)
    h.received(2, 15.0, 0.1, [(15.1, 0.2)], msg.policy_of(decoded))
    pose = np.array([9.0, 5.5, 0.0])
    h.missed(2, pose)
    assert h.command(2) == policy_command(_sample(), pose, VEHICLE, *DU)
