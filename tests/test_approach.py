"""swarm.control.approach: far from its reference a UAV flies Kanayama's law, not the MPC.

The closed-loop cases are starts that a random search (uniform over 20-300 m and any heading,
the paper scenario's circle) found to end in the MPC's limit cycle, 26-47 m off after 200 s:
the test shows both that they do so without the approach law and that they converge with it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from swarm import config as cfg
from swarm.control.approach import approach_command, is_far
from swarm.control.controller import Controller
from swarm.model.metrics import uav_metrics
from swarm.model.reference import trajectory_of
from swarm.model.tracking import input_at
from swarm.model.unicycle import rk4_step
from swarm.qp.problem import QPStatus

# (t0 [s], x [m], y [m], theta [rad]): the follower's start against the circle at t0.
LIMIT_CYCLE_STARTS = [
    (27.0, 336.7, 42.1, -1.49),
    (171.0, -581.5, 376.4, -0.18),
    (3.5, -100.8, 31.1, -1.35),
    (149.0, -519.0, 567.8, 2.08),
    (174.5, -374.1, 208.0, 1.10),
]


def test_the_law_by_hand():
    a = cfg.ApproachSection(k_x=0.4, k_y=6.4e-4, k_theta=0.032)
    veh = cfg.VehicleSection()
    e = (30.0, -40.0, 0.5)
    v, w = approach_command(e, 15.0, 0.03, a, veh)
    # v = 15 cos 0.5 + 0.4 * 30; w = 0.03 + 15 (6.4e-4 * -40 + 0.032 sin 0.5)
    assert v == pytest.approx(13.16374 + 12.0, abs=1e-4)
    assert w == pytest.approx(0.03 + 15.0 * (-0.0256 + 0.015342), abs=1e-5)
    # Saturated to the envelope: [0, 50] m/s, |omega| <= 1.5 rad/s.
    assert approach_command((500.0, 0.0, 0.0), 15.0, 0.0, a, veh)[0] == 50.0
    assert approach_command((-500.0, 0.0, 0.0), 15.0, 0.0, a, veh)[0] == 0.0
    assert approach_command((0.0, 1e5, 0.0), 15.0, 0.0, a, veh)[1] == 1.5


def test_switching_has_hysteresis():
    a = cfg.ApproachSection(enter_m=50.0, exit_m=10.0, exit_heading_rad=0.5)
    assert not is_far((49.0, 0.0, 3.0), False, a)
    assert is_far((40.0, 31.0, 0.0), False, a)  # 50.6 m
    assert is_far((30.0, 0.0, 0.0), True, a)  # between the radii: stays
    assert is_far((5.0, 0.0, 0.6), True, a)  # close, but heading off
    assert not is_far((5.0, 5.0, 0.4), True, a)
    off = cfg.ApproachSection(enabled=False)
    assert not is_far((1e4, 0.0, 0.0), False, off)


def test_exit_beyond_enter_is_refused():
    with pytest.raises(cfg.ConfigError, match=r"approach\.exit_m: got 60.0; allowed: <="):
        cfg.load("paper", ["approach.exit_m=60.0"])
    with pytest.raises(cfg.ConfigError, match=r"approach\.k_y: got -1.0; allowed range"):
        cfg.load("paper", ["approach.k_y=-1.0"])


def _fly(sc: cfg.Scenario, t0: float, pose, ticks: int = 400):
    """One follower on the paper's circle (the mission trajectory as its reference)."""
    traj, dt = trajectory_of(sc), sc.scenario.dt_s
    ctrl, x = Controller(sc), np.array(pose, dtype=float)
    k0 = round(t0 / dt)
    errs, statuses = [], []
    for k in range(k0, k0 + ticks):
        st = ctrl.step(x, traj.at(k * dt))
        errs.append(math.hypot(st.e[0], st.e[1]))
        statuses.append(st.qp.status)
        x = rk4_step(x, st.v_mps, st.omega_radps, dt)
    return np.array(errs), statuses


@pytest.mark.parametrize("start", LIMIT_CYCLE_STARTS)
def test_far_starts_converge_with_the_law_and_circle_without_it(start):
    t0, *pose = start
    errs, statuses = _fly(cfg.load("paper"), t0, pose)
    assert errs[-1] < 1e-6, errs[::40]
    assert QPStatus.NOT_RUN in statuses and statuses[-1] is QPStatus.SOLVED  # the MPC at the end
    stuck, _ = _fly(cfg.load("paper", ["approach.enabled=false"]), t0, pose)
    assert stuck[-40:].min() > 20.0, stuck[::40]  # the MPC alone: still circling, 20-50 m off


def test_the_mpc_resumes_from_the_input_flown_with_a_fresh_observer():
    sc = cfg.load("paper")
    traj = trajectory_of(sc)
    ctrl = Controller(sc)
    ref = traj.at(0.0)
    st = ctrl.step(np.array([-80.0, 0.0, 0.0]), ref)  # 80 m behind: the law flies
    assert st.qp.status is QPStatus.NOT_RUN and ctrl.approaching
    assert st.plan.shape == (0, 2) and not np.any(st.d_hat)
    e = st.e
    np.testing.assert_allclose(st.u_c, input_at(ref[3], ref[4], e, st.v_mps, st.omega_radps))
    np.testing.assert_allclose(ctrl.u_prev, st.u_c)  # the MPC's increments start from it
    assert ctrl.observer.z is None  # restarted: d_hat = 0 at the MPC's first step
    st2 = ctrl.step(np.array([-2.0, 1.0, 0.05]), ref)  # close: the MPC again
    assert st2.qp.status is QPStatus.SOLVED and not ctrl.approaching
    assert not np.any(st2.d_hat)
    du = st2.u - st.u_c
    assert np.all(du <= np.asarray(sc.mpc.du_max) * (1 + 1e-9) + 0.1 * sc.mpc.slack_max)


def test_metrics_count_the_mpc_ticks_only():
    """An approach tick's input is not the MPC's: it does not count as a violation of the
    MPC's input bounds, nor in the solver's figures."""
    t = np.arange(4) * 0.5
    err = np.zeros((4, 2))
    u = np.array([[0.0, 0.0], [-40.0, 0.0], [0.0, 0.0], [1.0, 0.0]])  # tick 1: the law's
    its, solve = np.array([5, 0, 7, 9]), np.array([1e-5, 0.0, 2e-5, 3e-5])
    lo, hi = np.array([-30.0, -1.0]), np.array([30.0, 1.0])
    ran = np.array([True, False, True, True])
    m = uav_metrics(2, t, err, u, lo, hi, its, solve, 2.0, ran)
    assert m.max_u_violation == 0.0 and m.solver_iterations_p50 == 7.0
    m_all = uav_metrics(2, t, err, u, lo, hi, its, solve, 2.0)
    assert m_all.max_u_violation == 10.0 and m_all.solver_iterations_p50 == 6.0
