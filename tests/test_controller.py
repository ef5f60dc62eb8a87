"""One UAV's controller: the policy it sends with each command."""

import math

import numpy as np
import pytest

from swarm import config
from swarm.control.controller import Controller
from swarm.control.mpc import first_move_gain, plan_rollout_nb
from swarm.model.tracking import discrete_error_model, tracking_error

OMEGA = 2 * math.pi / 200  # the paper's circle
V_R = 500 * OMEGA


@pytest.fixture(scope="module")
def sc():
    return config.load("paper-disturbed")


def _ref(k: int, dt: float) -> np.ndarray:
    t = k * dt
    return np.array(
        [500 * math.sin(OMEGA * t), 500 - 500 * math.cos(OMEGA * t), OMEGA * t, V_R, OMEGA]
    )


def _pose_for(ref: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The pose whose tracking error from ``ref`` is e (eq 2 inverted)."""
    th = ref[2] - e[2]
    c, s = math.cos(th), math.sin(th)
    return np.array([ref[0] - (c * e[0] - s * e[1]), ref[1] - (s * e[0] + c * e[1]), th])


def _warm(sc, dt):
    """A controller (exact QP solver) after two steps near the reference, the second off the
    first's prediction (d_hat != 0), with the policy of the second for ticks 2..5."""
    ctrl = Controller(sc, "exact")
    ctrl.step(_pose_for(_ref(0, dt), np.array([0.3, -0.2, 0.02])), _ref(0, dt))
    refs = np.array([_ref(j, dt) for j in range(2, 6)])
    st = ctrl.step(_pose_for(_ref(1, dt), np.array([0.2, -0.1, 0.03])), _ref(1, dt), refs=refs)
    assert np.all(np.abs(st.d_hat) > 1e-3)
    return ctrl, st, refs


def test_policy_gain_is_the_controllers_sensitivity_to_the_error(sc):
    """Finite differences of a fresh controller's next step (MPC by the exact solver, and the
    observer's d_hat = z + L e) around the policy's predicted error equal the policy's gain."""
    dt = sc.scenario.dt_s
    _, st, refs = _warm(sc, dt)
    sample = st.policy[0]
    assert np.array_equal(sample.ref, refs[0])

    def next_u_c(e):
        ctrl, _, _ = _warm(sc, dt)  # the same two steps, then e(2) = e
        nxt = ctrl.step(_pose_for(refs[0], e), refs[0])
        assert np.allclose(tracking_error(refs[0], _pose_for(refs[0], e)), e, atol=1e-12)
        assert np.all(nxt.qp.x[-2:] < 1e-9)  # slacks at zero: constraints inactive
        return nxt.u_c

    h = 1e-5
    fd = np.column_stack(
        [(next_u_c(sample.e_pred + h * d) - next_u_c(sample.e_pred - h * d)) / (2 * h)
         for d in np.eye(3)]
    )  # fmt: skip
    assert np.allclose(fd, sample.gain, atol=1e-5)
    # The observer's share is -L (u_d = -d_hat, d_hat = z + L e, eq 27), the rest the MPC's.
    mpc = first_move_gain(Controller(sc, "exact").weights, V_R, OMEGA)[:, :3]
    assert np.allclose(fd - mpc, -np.asarray(sc.observer.gain), atol=1e-5)


def test_policy_follows_the_plan_with_the_models_error_prediction(sc):
    """Sample j: the plan's u(k+j) plus the held u_d, and e rolled forward by the model with
    the input flown plus d_hat (the disturbance the controller compensates)."""
    dt = sc.scenario.dt_s
    _, st, refs = _warm(sc, dt)
    assert len(st.policy) == sc.mpc.horizon_control - 1
    steps = st.qp.x[: 2 * sc.mpc.horizon_control].reshape(-1, 2)
    u_d = -st.d_hat  # K_d = -I (no saturation here)
    assert np.allclose(st.u_c, st.u + u_d)
    e, u, u_c, (v_r, w_r) = st.e, st.u, st.u_c, st.ref[3:5]
    for j, s in enumerate(st.policy, start=1):
        a, b = discrete_error_model(v_r, w_r, dt)
        e = a @ e + b @ (u_c + st.d_hat)
        u = u + steps[j]
        u_c = u + u_d
        v_r, w_r = refs[j - 1][3:5]
        assert np.allclose(s.e_pred, e) and np.allclose(s.u_c, u_c)
        assert np.array_equal(s.ref, refs[j - 1])


def test_no_policy_without_known_references(sc):
    st = Controller(sc, "exact").step(np.zeros(3), _ref(0, sc.scenario.dt_s))
    assert len(st.policy) == 0


def test_a_gap_longer_than_the_plan_restarts_the_disturbance_estimate(sc):
    """Measurements lost for longer than the plan: the plant flew inputs the controller cannot
    know, so d_hat restarts at 0 and u(k-1) is the input the plant says it flew last."""
    dt = sc.scenario.dt_s
    ctrl, st, _ = _warm(sc, dt)
    gap = len(st.plan) + 1
    k = 2 + gap
    applied = (15.0, 0.02)
    e_prev, ref_prev = st.e, st.ref
    out = ctrl.step(_pose_for(_ref(k, dt), np.array([1.0, 2.0, 0.1])), _ref(k, dt),
                    applied=applied, gap_ticks=gap)  # fmt: skip
    np.testing.assert_array_equal(out.d_hat, np.zeros(2))
    u_flown = [ref_prev[3] * math.cos(e_prev[2]) - applied[0], ref_prev[4] - applied[1]]
    np.testing.assert_allclose(out.u - (out.qp.x[:2]), u_flown, atol=1e-12)


def test_a_gap_within_the_plan_keeps_estimating(sc):
    dt = sc.scenario.dt_s
    ctrl, st, _ = _warm(sc, dt)
    out = ctrl.step(_pose_for(_ref(4, dt), np.array([0.2, -0.1, 0.03])), _ref(4, dt),
                    applied=tuple(st.plan[1]), gap_ticks=2)  # fmt: skip
    assert np.all(np.abs(out.d_hat) > 1e-4)


@pytest.mark.parametrize("preview", [None, np.array([[7.0, 0.05], [8.0, -0.02]])])
def test_plan_rolls_the_error_model_forward_by_hand(preview):
    """The plan's roll-out (swarm.control.mpc.plan_rollout_nb) against the plan written out by hand:
    e(k+j) = A e + B u_c (eq 5) at the reference speeds of the tick, u(k+j) = u(k+j-1) + du_j
    (eq 19), the command v_r cos(theta_e) - u_c1, omega_r - u_c2 saturated; the preview's
    speeds, the last held."""
    dt, v_r, w_r = 0.5, 6.0, 0.03
    du = np.array([0.1, -0.02, 0.05, 0.01, -0.2, 0.03, 0.02, -0.04])  # Nc = 4
    e, u, u_c, u_d = (np.array([0.4, -0.3, 0.05]), np.array([0.2, 0.01]),
                      np.array([0.25, 0.0]), np.array([0.05, -0.01]))  # fmt: skip
    limits = (3.0, 9.0, 0.025)
    plan = np.empty((3, 2))
    pv = np.zeros((0, 2)) if preview is None else preview
    plan_rollout_nb(du.reshape(-1, 2), e, u, u_c, u_d, v_r, w_r, pv, dt, *limits, plan)
    want, vr, wr = [], v_r, w_r
    for j in range(1, 4):
        a, b = discrete_error_model(vr, wr, dt)
        e = a @ e + b @ u_c
        if preview is not None:
            vr, wr = preview[min(j, len(preview)) - 1]
        u = u + du[2 * j : 2 * j + 2]
        u_c = u + u_d
        want.append((min(max(vr * math.cos(e[2]) - u_c[0], 3.0), 9.0),
                     min(max(wr - u_c[1], -0.025), 0.025)))  # fmt: skip
    assert plan.shape == (3, 2)
    np.testing.assert_allclose(plan, want, rtol=0, atol=1e-12)
    assert np.any(np.abs(plan[:, 1]) == 0.025)  # the saturation was exercised


@pytest.mark.parametrize("solver", ["dnn", "exact"])
def test_each_step_is_table_1_written_out(sc, solver):
    """Four steps of the compiled step (swarm.control.kernels) against the paper's Table 1 in plain
    numpy, the QP solved by OSQP: the first step sets the solver up, the third follows a sample
    over which the plant flew another command (held), the fourth saturates v (v_r beyond v_max).
    Eq 2 (error), 27-28 (observer, advanced with the input applied), 19, 6 and 25 (input)."""
    from swarm.qp.solvers import solve_qp

    dt = sc.scenario.dt_s
    veh = sc.vehicle
    gain, d_max = np.array(sc.observer.gain), np.array(sc.observer.d_hat_max)
    b_bar = dt * np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    ctrl = Controller(sc, solver)
    z, u_prev, pending = None, np.zeros(2), None
    errors = [[0.3, -0.2, 0.02], [0.2, -0.1, 0.03], [0.25, 0.05, -0.01], [5.0, 0.0, 0.0]]
    applied = [None, None, (V_R - 0.4, OMEGA + 0.01), None]
    for k, (e_set, flown) in enumerate(zip(errors, applied, strict=True)):
        ref = _ref(k, dt)
        if k == 3:
            ref[3] = veh.v_max_mps + 10.0
        pose = _pose_for(ref, np.array(e_set))
        st = ctrl.step(pose, ref, flown)
        assert st.qp.solved
        if pending is not None:  # eq 28 over the last sample, with the input flown
            d_p, e_p, uc_p, ud_p, vr_p, wr_p = pending
            if flown is not None:
                uc_p = np.array([vr_p * math.cos(e_p[2]) - flown[0], wr_p - flown[1]])
                u_prev = uc_p - ud_p
            a_bar = np.eye(3) + dt * np.array([[0, wr_p, 0], [-wr_p, 0, vr_p], [0, 0, 0]])
            z = (np.eye(2) - gain @ b_bar) @ d_p - gain @ (a_bar @ e_p + b_bar @ uc_p)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = ref[0] - pose[0], ref[1] - pose[1]
        th_e = (ref[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
        e = np.array([c * dx + s * dy, -s * dx + c * dy, th_e])  # eq 2
        if z is None:
            z = -gain @ e  # d_hat(0) = 0
        d_hat = np.clip(z + gain @ e, -d_max, d_max)  # eq 27
        p = ctrl.problem
        du = solve_qp(p.P, p.q, p.G, p.h, p.lb, p.ub, solver="osqp", tol=1e-10).x[:2]
        u = u_prev + du  # eq 19
        u_d = -d_hat  # eq 25, K_d = -I
        u_c = u + u_d  # eq 6
        v, w = ref[3] * math.cos(e[2]) - u_c[0], ref[4] - u_c[1]
        v_sat = min(max(v, veh.v_min_mps), veh.v_max_mps)
        w_sat = min(max(w, -veh.omega_max_radps), veh.omega_max_radps)
        if (v_sat, w_sat) != (v, w):
            u_c = np.array([ref[3] * math.cos(e[2]) - v_sat, ref[4] - w_sat])
        np.testing.assert_allclose(st.e, e, rtol=0, atol=1e-12)
        np.testing.assert_allclose(st.d_hat, d_hat, rtol=0, atol=1e-9)
        np.testing.assert_allclose(st.u, u, rtol=0, atol=1e-5)
        np.testing.assert_allclose(st.u_c, u_c, rtol=0, atol=1e-5)
        assert st.v_mps == pytest.approx(v_sat, abs=1e-5)
        assert st.omega_radps == pytest.approx(w_sat, abs=1e-5)
        pending, u_prev = (d_hat, e, u_c, u_d, ref[3], ref[4]), u
    assert st.v_mps == veh.v_max_mps  # the last step saturated
