"""The start-up of a chain (maths §2): what a follower tracks before its predecessor has D
broadcasts.

Before tick D the predecessor's state of tick k - D does not exist. The follower's history for
those ticks is the predecessor's state of tick 0 flown backwards along its heading at its
commanded speed of tick 0 (swarm.control.formation.startup_history), so the reference moves on
from tick 0 and does not step at k = D. Holding the state of tick 0 instead (the reference
standing still for D ticks, then moving) pulled UAV 5 to 11.6 m of UAV 4 at t = 3 s in the
5-UAV case below; an independent implementation with the backward history keeps 23.2 m.
"""

import numpy as np
import pytest

import swarm
from swarm.control.formation import BridgingBuffer, PredecessorBuffer, startup_history
from swarm.control.pilot import Pilot
from swarm.model.unicycle import unicycle_exact

# The case: 5 UAVs on the paper's circle, observer off, 30 m apart along the chain.
FIVE_UAVS = [
    "fleet.count=5",
    "observer.enabled=false",
    "fleet.initial_poses=[[-15.0, -10.0, 0.15], [-45.0, 10.0, -0.10], [-70.0, -15.0, 0.20],"
    " [-100.0, 5.0, 0.1], [-130.0, -10.0, -0.15]]",
]
# The time gap along the circle is D tau v_r = 3 * 0.5 * 15.71 = 23.56 m; this case keeps
# 23.45 m (measured, UAV 3-4 at t = 15.5 s: the start-up is no longer the closest approach).
# 22 m leaves 1.4 m for tracking changes elsewhere; holding tick 0's state gave 11.6 m.
MIN_SEPARATION_M = 22.0


@pytest.fixture(scope="module")
def five():
    sc = swarm.load_scenario("paper-disturbed", overrides=FIVE_UAVS)
    return sc, swarm.simulate(sc)


def _min_separation(pose: np.ndarray) -> tuple[float, int, int]:
    """(distance [m], tick, index of the first UAV of the pair) of the closest pair."""
    best = (np.inf, 0, 0)
    n = pose.shape[1]
    for a in range(n):
        for b in range(a + 1, n):
            d = np.hypot(*(pose[:, a, :2] - pose[:, b, :2]).T)
            k = int(np.argmin(d))
            best = min(best, (float(d[k]), k, a))
    return best


def _hand_history(pose0: np.ndarray, v: float, d: int, k: int, dt: float) -> np.ndarray:
    """The closed form: pose0 - (D - k) dt v (cos theta, sin theta), heading theta, (v, 0)."""
    x, y, th = pose0
    back = (d - k) * dt * v
    return np.array([x - back * np.cos(th), y - back * np.sin(th), th, v, 0.0])


def test_five_uavs_keep_the_time_gap_from_the_start(five):
    sc, r = five
    d, k, a = _min_separation(np.asarray(r.pose))
    assert d >= MIN_SEPARATION_M, f"UAV {a + 1}-{a + 2}: {d:.2f} m at t = {k * sc.scenario.dt_s} s"
    assert r.summary()["min_separation_m"] >= MIN_SEPARATION_M


def test_follower_reference_before_tick_d_is_the_predecessor_run_back(five):
    """In the simulation: every follower's reference of ticks 0 .. D-1 is the hand-computed
    backward history of its predecessor's pose of tick 0 at its commanded speed of tick 0."""
    sc, r = five
    ref, pose, cmd = np.asarray(r.ref), np.asarray(r.pose), np.asarray(r.cmd)
    d, dt = sc.formation.time_gap_ticks, sc.scenario.dt_s
    for i in range(1, sc.fleet.count):
        v0 = cmd[0, i - 1, 0]
        assert v0 > 1.0  # flying: the history is not the predecessor standing still
        for k in range(d):
            np.testing.assert_allclose(
                ref[k, i], _hand_history(pose[0, i - 1], v0, d, k, dt), atol=1e-9,
                err_msg=f"UAV {i + 1}, tick {k}",
            )  # fmt: skip
        np.testing.assert_allclose(ref[d, i], np.r_[pose[0, i - 1], cmd[0, i - 1]], atol=1e-12)


def test_no_step_in_the_reference_at_tick_d(five):
    """Between ticks D-1 and D the reference moves one sample at the speed of tick 0 along the
    heading of tick 0: exactly v0 dt (cos th0, sin th0). Between D and D+1 it moves as the
    predecessor flew over tick 0 (an arc of length v_a dt turning w_a dt): the two steps differ
    by at most |v_a - v0| dt + v_a dt |w_a| dt / 2 (chord against tangent), ~1.2 m of ~10 m
    here. Holding tick 0's state, the first step was 0 and the second the whole ~10 m."""
    sc, r = five
    ref, pose = np.asarray(r.ref), np.asarray(r.pose)
    cmd, applied = np.asarray(r.cmd), np.asarray(r.applied)
    d, dt = sc.formation.time_gap_ticks, sc.scenario.dt_s
    for i in range(1, sc.fleet.count):
        v0, th0 = cmd[0, i - 1, 0], pose[0, i - 1, 2]
        step_in = ref[d, i, :2] - ref[d - 1, i, :2]
        np.testing.assert_allclose(step_in, v0 * dt * np.array([np.cos(th0), np.sin(th0)]),
                                   atol=1e-9)  # fmt: skip
        step_out = ref[d + 1, i, :2] - ref[d, i, :2]
        va, wa = applied[0, i - 1]
        bound = abs(va - v0) * dt + va * dt * abs(wa) * dt / 2 * 1.01
        jump = float(np.hypot(*(step_out - step_in)))
        assert jump <= bound, (i + 1, jump, bound)
        assert jump < 0.15 * v0 * dt  # "small": under 15 % of one sample's travel


def test_the_pilot_path_is_the_same_code():
    """The faulted simulation and the agent fly swarm.control.pilot.Pilot (a BridgingBuffer):
    its start-up references equal the in-process simulation's, bit for bit."""
    sc = swarm.load_scenario("paper-disturbed", overrides=[*FIVE_UAVS, "scenario.duration_s=5.0"])
    plain = swarm.simulate(sc)
    wired = swarm.simulate(sc, faults=["drop:state:p=0"])  # the wire codec and the Pilot
    assert wired.faults is not None
    np.testing.assert_array_equal(np.asarray(wired.ref), np.asarray(plain.ref))
    np.testing.assert_array_equal(np.asarray(wired.pose), np.asarray(plain.pose))


@pytest.mark.parametrize("cls", [PredecessorBuffer, BridgingBuffer])
def test_buffer_history_closed_form(cls):
    """By hand, D = 4, tau = 0.5: tick 0's state at (10, -3) heading 2.0, 12 m/s, 0.2 rad/s."""
    s0 = np.array([10.0, -3.0, 2.0, 12.0, 0.2])
    buf = cls(4, 0.5)
    buf.push(0, s0)
    for k in range(4):
        back = (4 - k) * 0.5 * 12.0
        want = [10.0 - back * np.cos(2.0), -3.0 - back * np.sin(2.0), 2.0, 12.0, 0.0]
        r = buf.reference(k)
        np.testing.assert_allclose(r.ref, want, atol=1e-12)
        assert r.source_tick == 0 and r.predicted_ticks == 0  # not stale: no safe mode
        np.testing.assert_allclose(startup_history(s0, 4 - k, 0.5, 12.0), want, atol=1e-12)
    assert np.array_equal(buf.reference(4).ref, s0)
    # The preview of the plan: ticks 1 .. 4 are the history of -3 .. -1, then tick 0's state.
    rows = buf.upcoming(0, 4)
    assert len(rows) == 4 and np.array_equal(rows[3], s0)
    np.testing.assert_allclose(rows[0], buf.reference(1).ref, atol=1e-12)


def test_pilot_reference_before_tick_d():
    sc = swarm.load_scenario("paper")
    pilot = Pilot(sc, predecessor_id=1)
    p0 = np.array([-15.0, -10.0, 0.15])
    pilot.on_state(0, np.r_[p0, 20.0, 0.4])
    for k in range(3):
        ref, stale = pilot.reference(k)
        assert stale == 0
        np.testing.assert_allclose(ref, _hand_history(p0, 20.0, 3, k, 0.5), atol=1e-12)
    # The speeds really flown over tick 0 (the command was held) replace the broadcast ones.
    pilot.on_state(1, np.r_[unicycle_exact(p0, 18.0, 0.0, 0.5), 19.0, 0.1], (18.0, 0.0))
    np.testing.assert_allclose(pilot.reference(2)[0], _hand_history(p0, 18.0, 3, 2, 0.5),
                               atol=1e-12)  # fmt: skip
