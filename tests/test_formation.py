"""The time-gap buffer (maths §2): which state is the reference, and how a gap is bridged."""

import math

import numpy as np

from swarm.control.formation import BridgingBuffer, PredecessorBuffer, applied_speeds, hermite_pose
from swarm.model.unicycle import unicycle_exact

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
    r = buf.reference(1)  # before tick D: tick 0's state run back 2 samples (maths §2)
    assert r.source_tick == 0 and r.predicted_ticks == 0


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


def test_hermite_bridge_is_exact_at_the_ends_and_on_a_straight_line():
    a = np.array([0.0, 0.0, 0.3, 10.0, 0.0])
    b = np.r_[unicycle_exact(a[:3], 10.0, 0.0, 1.5), 10.0, 0.0]
    assert np.allclose(hermite_pose(a, b, 1.5, 0.0), a[:3], atol=1e-12)
    assert np.allclose(hermite_pose(a, b, 1.5, 1.0), b[:3], atol=1e-12)
    mid = unicycle_exact(a[:3], 10.0, 0.0, 0.5)
    assert np.allclose(hermite_pose(a, b, 1.5, 1 / 3), mid, atol=1e-12)


def test_hermite_bridge_follows_an_s_turn_that_one_arc_cannot():
    """Left then right turn: both end headings equal, so the single arc through the ends is a
    straight chord; the Hermite curve bends with the path (hand-built S, 1.5 s gap)."""
    p0 = np.zeros(3)
    p1 = unicycle_exact(p0, 15.0, 0.4, 0.75)
    p2 = unicycle_exact(p1, 15.0, -0.4, 0.75)
    a, b = np.r_[p0, 15.0, 0.4], np.r_[p2, 15.0, -0.4]
    err_hermite = np.hypot(*(hermite_pose(a, b, 1.5, 0.5)[:2] - p1[:2]))
    v, w = applied_speeds(a, b, 1.5)
    err_arc = np.hypot(*(unicycle_exact(p0, v, w, 0.75)[:2] - p1[:2]))
    assert err_hermite < 0.25 * err_arc and err_hermite < 0.1


def test_lost_state_takes_the_speeds_flown_when_they_are_known():
    """The next broadcast says the plant flew other speeds over the lost tick (its command was
    lost): the bridged reference carries those, not an interpolation."""
    buf = BridgingBuffer(3, DT)
    for k, s in _states([0, 1, 2, 3, 5, 6]).items():
        buf.push(k, s)
    buf.correct_speeds(4, 13.0, 0.2)  # tick 4 itself is missing
    assert np.allclose(buf.reference(7).ref[3:], [13.0, 0.2])


def test_dead_reckoning_uses_the_disturbance_seen_on_an_earlier_tick():
    """Broadcasts say (V, W) but the predecessor flew W + 0.1 (a disturbance): with the state
    just before the last one lost, the latest received pair of consecutive states tells."""
    states = {}
    for k in range(8):
        p = unicycle_exact(np.zeros(3), V, W + 0.1, k * DT)
        states[k] = np.r_[p, V, W]
    buf = BridgingBuffer(3, DT)
    for k in (0, 1, 2, 3, 5):  # 4 lost, nothing after 5 yet
        buf.push(k, states[k])
    dv, dw = buf.disturbance_seen(5)
    assert abs(dv) < 1e-9 and math.isclose(dw, 0.1, rel_tol=1e-9)
    r = buf.reference(10)  # wants tick 7: two ticks past 5
    assert r.predicted_ticks == 2
    truth = unicycle_exact(np.zeros(3), V, W + 0.1, 7 * DT)
    assert np.allclose(r.ref[:3], truth, atol=1e-9)


def test_a_full_buffer_keeps_the_newest_ticks_and_drops_the_oldest_in_batches():
    from swarm.control.formation import EVICT_BATCH, PredecessorBuffer

    buf = PredecessorBuffer(3, 0.5, capacity=40)
    sizes = []
    for t in range(200):
        buf.push(t, np.array([float(t), 0.0, 0.0, 1.0, 0.0]))
        sizes.append(len(buf))
        kept = sorted(buf._states)
        assert kept == list(range(kept[0], t + 1))  # the newest ticks, none missing
    assert min(sizes[40:]) == 40 and max(sizes) == 40 + EVICT_BATCH
    assert buf.state(199)[0] == 199.0 and not buf.has(199 - 40 - EVICT_BATCH)


def test_upcoming_gives_the_received_references_of_the_next_ticks_in_a_row():
    buf = PredecessorBuffer(3, 0.5)
    for t in (0, 1, 2, 3, 5, 6):
        buf.push(t, np.array([float(t), 0.0, 0.0, 1.0, 0.0]))
    # tick k's reference is the state of k - 3 (before tick 3: tick 0's run back at 1 m/s)
    assert [s[0] for s in buf.upcoming(4, 4)] == [2.0, 3.0]  # ticks 5, 6; 4 is missing
    assert [s[0] for s in buf.upcoming(0, 4)] == [-1.0, -0.5, 0.0, 1.0]  # ticks 1..4
    assert [s[0] for s in buf.upcoming(7, 2)] == [5.0, 6.0]
    assert buf.upcoming(9, 3) == []


def test_start_up_history_without_tick_0_runs_the_first_state_back_to_tick_0_first():
    """Tick 0's state lost: the first one received (tick 2) is run back along its arc to tick
    0, then straight along that heading; it counts as dead-reckoned over the 2 samples."""
    for cls in (PredecessorBuffer, BridgingBuffer):
        buf = cls(3, DT)
        buf.push(2, _states([2])[2])
        r = buf.reference(1)  # wants tick -2
        s0 = _states([0])[0]  # the arc back to tick 0: the origin, heading 0, speeds (V, W)
        assert r.source_tick == 2 and r.predicted_ticks == 2
        assert np.allclose(r.ref, [-2 * DT * V, 0.0, 0.0, V, 0.0], atol=1e-9), (cls, r.ref, s0)
        assert buf.upcoming(0, 3) == []  # the preview waits for tick 0's state


def test_start_up_history_uses_a_given_cruise_speed():
    buf = PredecessorBuffer(3, DT, cruise_mps=10.0)
    buf.push(0, np.array([5.0, 1.0, math.pi / 2, 20.0, 0.3]))
    assert np.allclose(buf.reference(0).ref, [5.0, 1.0 - 3 * DT * 10.0, math.pi / 2, 10.0, 0.0])
