"""One UAV's onboard logic: reference source, staleness, safe mode."""

import numpy as np
import pytest

from swarm import config
from swarm.control.pilot import SAFE_DECEL_MPS2, Mode, Pilot
from swarm.model.unicycle import unicycle_exact

DT = 0.5


@pytest.fixture(scope="module")
def sc():
    return config.load("paper", ["faults.safe_after_s=1.5", "faults.loiter_mps=5.0"])


def _broadcast(k: int) -> np.ndarray:
    """The predecessor on a straight line at 15 m/s."""
    return np.r_[unicycle_exact(np.zeros(3), 15.0, 0.0, k * DT), 15.0, 0.0]


def test_leader_tracks_the_mission_trajectory(sc):
    p = Pilot(sc)
    out = p.step(0, np.array(sc.fleet.initial_poses[0]))
    assert out.mode is Mode.NORMAL and out.stale_ticks == 0 and out.step is not None
    assert out.plan.shape == (sc.mpc.horizon_control - 1, 2)
    assert p.step(0, np.zeros(3)) is None  # a duplicate tick is ignored


def test_follower_with_nothing_heard_holds_heading_at_minimum_speed(sc):
    p = Pilot(sc, predecessor_id=1)
    out = p.step(0, np.zeros(3))
    assert out.mode is Mode.SAFE and out.step is None
    assert (out.v_mps, out.omega_radps) == (sc.vehicle.v_min_mps, 0.0)


def test_silent_predecessor_dead_reckoning_then_safe_mode_then_back(sc):
    p = Pilot(sc, predecessor_id=1)
    gap = sc.formation.time_gap_ticks
    pose = lambda k: unicycle_exact(np.array([-30.0, 0.0, 0.0]), 15.0, 0.0, k * DT)  # noqa: E731
    for k in range(10):
        p.on_state(k, _broadcast(k))
        out = p.step(k, pose(k))
    assert out.mode is Mode.NORMAL
    modes, speeds = [], []
    for k in range(10, 20):  # silence from tick 10 on
        out = p.step(k, pose(k))
        modes.append(out.mode)
        speeds.append(out.v_mps)
    # k - D <= 9 is still received; then dead reckoning until stale * dt > 1.5 s.
    n_normal = gap
    n_dr = int(1.5 / DT)
    assert modes[:n_normal] == [Mode.NORMAL] * n_normal
    assert modes[n_normal : n_normal + n_dr] == [Mode.DEAD_RECKONING] * n_dr
    assert set(modes[n_normal + n_dr :]) == {Mode.SAFE}
    safe = speeds[n_normal + n_dr :]
    assert np.allclose(np.diff(safe), -SAFE_DECEL_MPS2 * DT)  # slows gently
    for k in range(20, 24):  # the predecessor is back
        p.on_state(k, _broadcast(k))
    out = p.step(24, pose(24))
    assert out.mode is Mode.NORMAL and not p.safe


def test_preview_gives_the_reference_speeds_already_received(sc):
    p = Pilot(sc, predecessor_id=1)
    for k in range(8):
        s = _broadcast(k)
        s[4] = 0.01 * k  # distinct turn rates per tick
        p.on_state(k, s)
    pv = p.preview(7)  # ticks 8, 9, 10 want broadcasts 5, 6, 7 (D = 3); 11 wants 8: not yet
    assert pv.shape == (3, 2)
    assert np.allclose(pv[:, 1], [0.05, 0.06, 0.07])
    assert Pilot(sc).preview(7) is None  # the leader's trajectory needs none


def test_the_policy_covers_the_ticks_whose_references_are_known(sc):
    """The leader knows its trajectory: a policy for the next Nc - 1 ticks. A follower knows its
    predecessor's broadcasts of k+1-D .. k: D ticks (fewer if one is missing)."""
    n = sc.mpc.horizon_control - 1
    lead = Pilot(sc)
    out = lead.step(4, np.array(sc.fleet.initial_poses[0]))
    assert len(out.policy) == n
    for j, s in enumerate(out.policy, start=1):
        assert np.array_equal(s.ref, lead.trajectory.at((4 + j) * DT))
    gap = sc.formation.time_gap_ticks
    f = Pilot(sc, predecessor_id=1)
    for k in range(10):
        f.on_state(k, _broadcast(k))
    out = f.step(9, _broadcast(9 - gap)[:3] - np.array([0.5, 0.0, 0.0]))
    assert len(out.policy) == min(gap, n)
    assert [s.ref.tolist() for s in out.policy] == [
        _broadcast(9 + j - gap).tolist() for j in range(1, min(gap, n) + 1)
    ]
    g = Pilot(sc, predecessor_id=1)
    for k in (0, 1, 2, 3, 4, 5, 7, 8, 9):  # state 6 lost: it is the reference of tick 6 + D
        g.on_state(k, _broadcast(k))
    assert len(g.step(8, _broadcast(8 - gap)[:3]).policy) == 0  # tick 9's reference is lost
    assert len(g.step(9, _broadcast(9 - gap)[:3]).policy) == min(gap, n)
