"""The time-gap buffer (SPEC §2): which state is the reference, and how a gap is bridged."""

import math

import numpy as np

from swarm.formation import BridgingBuffer, PredecessorBuffer, applied_speeds
from swarm.model import unicycle_exact

V, W, DT = 15.0, 0.05, 0.5


def _states(ticks):
    """Broadcasts of a unicycle on an exact arc, (x, y, theta, v, omega) per tick."""
    out = {}
    for k in ticks:
        p = unicycle_exact(np.zeros(3), V, W, k * DT)
        out[k] = np.r_[p, V, W]
    return out


def test_reference_is_the_state_of_tick_k_minus_d():
    buf = PredecessorBuffer(3, DT)
    for k, s in _states(range(10)).items():
        buf.push(k, s)
    r = buf.reference(9)
    assert r.source_tick == 6 and r.predicted_ticks == 0
    assert np.allclose(r.ref, _states([6])[6])
    assert buf.reference(1).source_tick == 0  # before tick D: the oldest state received


def test_missing_state_is_dead_reckoned_exactly_on_an_arc():
    buf = PredecessorBuffer(3, DT)
    for k, s in _states([0, 1, 2, 3]).items():
        buf.push(k, s)
    r = buf.reference(9)  # wants tick 6; the latest is 3
    assert r.source_tick == 3 and r.predicted_ticks == 3
    assert np.allclose(r.ref, _states([6])[6], atol=1e-9)


def test_bridge_interpolates_between_received_states():
    buf = BridgingBuffer(3, DT)
    states = _states([0, 1, 2, 3, 5, 6])  # tick 4 lost
    for k, s in states.items():
        buf.push(k, s)
    r = buf.reference(7)  # wants tick 4: between 3 and 5 on the arc
    assert r.predicted_ticks == 1
    assert np.allclose(r.ref, _states([4])[4], atol=1e-9)


def test_applied_speeds_inverts_the_unicycle():
    a = np.array([1.0, 2.0, 0.3])
    b = unicycle_exact(a, 12.0, -0.2, 0.5)
    v, w = applied_speeds(a, b, 0.5)
    assert math.isclose(v, 12.0, rel_tol=1e-9) and math.isclose(w, -0.2, rel_tol=1e-9)


def test_correct_speeds_replaces_a_broadcast():
    buf = PredecessorBuffer(1, DT)
    buf.push(4, np.array([0, 0, 0, 15.0, 0.1]))
    buf.correct_speeds(4, 14.0, 0.0)
    assert np.allclose(buf.reference(5).ref[3:], [14.0, 0.0])


def test_mid_run_link_runs_the_first_state_back_to_tick_k_minus_d():
    buf = PredecessorBuffer(3, DT)
    buf.push(20, _states([20])[20])  # re-linked at tick 20: the first broadcast it gets
    r = buf.reference(20)  # wants tick 17
    assert r.source_tick == 20 and r.predicted_ticks == 3
    assert np.allclose(r.ref, _states([17])[17], atol=1e-9)
