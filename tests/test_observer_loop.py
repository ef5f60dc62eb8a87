"""The controller's loop per tick (MPC + observer + compensation), pinned against a reference.

The reference below is written from docs/maths.md alone, in numpy, without swarm's controller,
MPC or observer code: eq 2 (error), 27 (estimate), the QP of eq 13-18 built here and solved by
daqp, eq 19 (u(k) = u(k-1) + du, u(k-1) the MPC's own previous input, compensation not in
it), eq 6/25 (u_c = u - d_hat, saturated to the envelope) and eq 28 advanced with that applied
u_c. Per tick k for UAV i:

    1. e(k) = eq 2 against the reference (leader: the circle; follower: its predecessor's
       broadcast pose and commanded (v, omega) of tick k - D);
    2. d_hat(k) = z(k) + L e(k), clipped (eq 27), with z(0) = -L e(0);
    3. the QP around x_tilde = [e(k); u(k-1)];
    4. u(k) = u(k-1) + du(k);
    5. u_c(k) = u(k) - d_hat(k), (v, omega) from it, saturated; u_c(k) recomputed from them;
    6. z(k+1) = (I - L B_bar) d_hat(k) - L (A_bar e(k) + B_bar u_c(k))     (eq 28).

Two other loops are kept as ``variant`` to show the tests can tell them apart:
``observer_fed_u`` (eq 28 driven by the MPC's u instead of the applied u_c) and
``u_prev_compensated`` (u(k-1) := the applied u_c, compensation included).

The plant is swarm.model.world.World (maths §1: the command held over the sample, the
disturbance evaluated at every RK4 stage), ``ContinuousPlant`` here (the same, in numpy from
the maths: with the second half taken as 100 s <= t <= 200 s, the pose after the last sample
included, it is the independent implementation of the project's issue, digit for digit) or
``HeldPlant`` here (the disturbance held at d(t_k) over the sample: swarm's plant before it was
corrected, which gave the issue's swarm column).
"""

from __future__ import annotations

import math

import daqp
import numpy as np
import pytest

from swarm import config
from swarm.control.controller import Controller
from swarm.control.formation import PredecessorBuffer
from swarm.model.world import World, spawn_pose
from swarm.sim.inprocess import run

OMEGA = 2 * math.pi / 200  # the paper's circle
V_R = 500 * OMEGA


# ----------------------------------------------------------------------------- the reference


def error_model(v_r: float, w_r: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """A_bar, B_bar of eq 4-5 (maths §3)."""
    a = np.array([[0.0, w_r, 0.0], [-w_r, 0.0, v_r], [0.0, 0.0, 0.0]])
    b = np.array([[1.0, 0.0], [0.0, 0.0], [0.0, 1.0]])
    return np.eye(3) + dt * a, dt * b


def tracking_error(ref: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Eq 2 (maths §3)."""
    dx, dy = ref[0] - pose[0], ref[1] - pose[1]
    c, s = math.cos(pose[2]), math.sin(pose[2])
    th = (ref[2] - pose[2] + math.pi) % (2 * math.pi) - math.pi
    return np.array([c * dx + s * dy, -s * dx + c * dy, th])


def prediction(v_r: float, w_r: float, dt: float, n_p: int, n_c: int):
    """Phi (3 Np, 5), Theta (3 Np, 2 Nc) of eq 12 (maths §4)."""
    a_bar, b_bar = error_model(v_r, w_r, dt)
    at = np.block([[a_bar, b_bar], [np.zeros((2, 3)), np.eye(2)]])
    bt = np.vstack([b_bar, np.eye(2)])
    c = np.hstack([np.eye(3), np.zeros((3, 2))])
    phi = np.vstack([c @ np.linalg.matrix_power(at, j) for j in range(1, n_p + 1)])
    theta = np.zeros((3 * n_p, 2 * n_c))
    for j in range(1, n_p + 1):
        for m in range(1, min(j, n_c) + 1):
            theta[3 * (j - 1) : 3 * j, 2 * (m - 1) : 2 * m] = (
                c @ np.linalg.matrix_power(at, j - m) @ bt
            )
    return phi, theta


class RefController:
    """One UAV's loop of the module docstring, from the maths alone."""

    def __init__(self, sc, variant: str = "paper") -> None:
        assert variant in ("paper", "observer_fed_u", "u_prev_compensated")
        self.variant = variant
        m, v = sc.mpc, sc.vehicle
        self.dt, self.n_p, self.n_c = sc.scenario.dt_s, m.horizon_predict, m.horizon_control
        self.q = np.kron(np.eye(self.n_p), np.diag(m.q_weights))
        self.r = np.kron(np.eye(self.n_c), np.diag(m.r_weights))
        self.rho = np.diag(m.rho)
        self.u_min, self.u_max = np.array(m.u_min), np.array(m.u_max)
        self.du_min, self.du_max = np.array(m.du_min), np.array(m.du_max)
        nc = self.n_c
        i_tilde = np.kron(np.tril(np.ones((nc, nc))), np.eye(2))
        v1, v2 = np.tile(m.v1max, nc)[:, None], np.tile(m.v2max, nc)[:, None]
        z, eye = np.zeros((2 * nc, 1)), np.eye(2 * nc)
        self.E = np.block(  # maths §5
            [[i_tilde, -v1, z], [-i_tilde, -v1, z], [eye, z, -v2], [-eye, z, -v2]]
        )
        self.eps_max = m.slack_max
        self.env = (v.v_min_mps, v.v_max_mps, v.omega_max_radps)
        self.obs = sc.observer.enabled
        self.L = np.array(sc.observer.gain, dtype=float)
        self.d_max = np.array(sc.observer.d_hat_max)
        self.u_prev = np.zeros(2)
        self.z: np.ndarray | None = None

    def first_move_gain(self, v_r: float, w_r: float) -> np.ndarray:
        """(2, 5) d du / d x_tilde of the unconstrained QP: the first rows of -H^-1 F."""
        phi, theta = prediction(v_r, w_r, self.dt, self.n_p, self.n_c)
        h = theta.T @ self.q @ theta + self.r
        return -np.linalg.solve(h, theta.T @ self.q @ phi)[:2]

    def qp_first_move(self, e: np.ndarray, v_r: float, w_r: float) -> np.ndarray:
        phi, theta = prediction(v_r, w_r, self.dt, self.n_p, self.n_c)
        nu = 2 * self.n_c
        xt = np.r_[e, self.u_prev]
        w = np.zeros((nu + 2, nu + 2))
        w[:nu, :nu] = theta.T @ self.q @ theta + self.r
        w[nu:, nu:] = self.rho
        b = np.r_[theta.T @ self.q @ phi @ xt, 0.0, 0.0]
        u_k = np.tile(self.u_prev, self.n_c)
        c = np.r_[
            np.tile(self.u_max, self.n_c) - u_k,
            -np.tile(self.u_min, self.n_c) + u_k,
            np.tile(self.du_max, self.n_c),
            -np.tile(self.du_min, self.n_c),
        ]
        lo = np.r_[np.full(nu, -1e30), 0.0, 0.0]
        hi = np.r_[np.full(nu, 1e30), self.eps_max, self.eps_max]
        bu = np.r_[hi, c]
        bl = np.r_[lo, np.full(len(c), -1e30)]
        x, _, flag, _ = daqp.solve(w, b, self.E, bu, bl, np.zeros(len(bu), dtype=np.int32))
        assert flag == 1, flag
        return np.asarray(x[:2])

    def step(self, e: np.ndarray, v_r: float, w_r: float):
        """One tick: (v, omega) to fly and the loop's quantities."""
        a_bar, b_bar = error_model(v_r, w_r, self.dt)
        if self.obs:  # step 2 (eq 27)
            if self.z is None:
                self.z = -self.L @ e
            d_hat = np.clip(self.z + self.L @ e, -self.d_max, self.d_max)
        else:
            d_hat = np.zeros(2)
        u = self.u_prev + self.qp_first_move(e, v_r, w_r)  # steps 3-4 (eq 19)
        u_c = u - d_hat  # step 5 (eq 6, 25)
        v_min, v_max, w_max = self.env
        v = min(max(v_r * math.cos(e[2]) - u_c[0], v_min), v_max)
        w = min(max(w_r - u_c[1], -w_max), w_max)
        u_c = np.array([v_r * math.cos(e[2]) - v, w_r - w])  # the input applied
        if self.obs:  # step 6 (eq 28)
            drive = u if self.variant == "observer_fed_u" else u_c
            self.z = (np.eye(2) - self.L @ b_bar) @ d_hat - self.L @ (a_bar @ e + b_bar @ drive)
        self.u_prev = u_c if self.variant == "u_prev_compensated" else u
        return v, w, u, u_c, d_hat


def _disturbance(sc, t: float, ids: np.ndarray) -> np.ndarray:
    d = sc.disturbance
    assert d.model == "sinusoid"
    arg = (np.array(d.freq_radps) * t + np.array(d.phase_rad)
           + ids[:, None] * np.array(d.phase_per_uav_rad))  # fmt: skip
    return np.clip(np.array(d.amplitude) * np.sin(arg), -np.array(d.d_max), np.array(d.d_max))


class ContinuousPlant:
    """RK4 of eq 1 with the sinusoid evaluated at every stage (not held over the sample)."""

    def __init__(self, sc, poses: np.ndarray) -> None:
        self.sc, self.states = sc, poses.copy()
        self.ids = np.arange(1, len(poses) + 1, dtype=float)

    def step(self, k: int, cmds: np.ndarray) -> None:
        sc = self.sc
        dt, sub, veh = sc.scenario.dt_s, sc.plant.rk4_substeps, sc.vehicle

        def f(x, t):
            d = _disturbance(sc, t, self.ids)
            v = np.clip(cmds[:, 0] + d[:, 0], veh.v_min_mps, veh.v_max_mps)
            w = np.clip(cmds[:, 1] + d[:, 1], -veh.omega_max_radps, veh.omega_max_radps)
            return np.column_stack([v * np.cos(x[:, 2]), v * np.sin(x[:, 2]), w])

        x, t, h = self.states, k * dt, dt / sub
        for _ in range(sub):
            k1 = f(x, t)
            k2 = f(x + 0.5 * h * k1, t + 0.5 * h)
            k3 = f(x + 0.5 * h * k2, t + 0.5 * h)
            k4 = f(x + h * k3, t + h)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += h
        x[:, 2] = (x[:, 2] + math.pi) % (2 * math.pi) - math.pi
        self.states = x


class HeldPlant(ContinuousPlant):
    """RK4 of eq 1 with the sinusoid evaluated at t_k and held over the sample."""

    def step(self, k: int, cmds: np.ndarray) -> None:
        sc = self.sc
        dt, sub, veh = sc.scenario.dt_s, sc.plant.rk4_substeps, sc.vehicle
        d = _disturbance(sc, k * dt, self.ids)
        v = np.clip(cmds[:, 0] + d[:, 0], veh.v_min_mps, veh.v_max_mps)
        w = np.clip(cmds[:, 1] + d[:, 1], -veh.omega_max_radps, veh.omega_max_radps)

        def f(x):
            return np.column_stack([v * np.cos(x[:, 2]), v * np.sin(x[:, 2]), w])

        x, h = self.states, dt / sub
        for _ in range(sub):
            k1 = f(x)
            k2 = f(x + 0.5 * h * k1)
            k3 = f(x + 0.5 * h * k2)
            k4 = f(x + h * k3)
            x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
        x[:, 2] = (x[:, 2] + math.pi) % (2 * math.pi) - math.pi
        self.states = x


def reference_loop(sc, plant: str = "world", variant: str = "paper", startup: str = "swarm"):
    """The chain on a scenario: err (K + 1, N, 3), the last row the pose after the last sample.
    plant: "world" (swarm.model.world.World, maths §1), "continuous" (ContinuousPlant) or
    "held" (HeldPlant).
    startup: a follower's reference before its predecessor's tick D exists: "swarm" (the
    formation's own buffer, swarm.control.formation.PredecessorBuffer: the formation is not
    the loop under test) or "oldest" (the predecessor's state of tick 0, as the issue's
    independent implementation did)."""
    n, k_total, dt, gap = sc.fleet.count, sc.ticks, sc.scenario.dt_s, sc.formation.time_gap_ticks
    poses = np.array([spawn_pose(sc, i) for i in range(n)])
    if plant == "world":
        world = World(sc, np.random.default_rng(sc.scenario.seed))
        for i in range(n):
            world.add(i + 1, poses[i])
    else:
        world = {"continuous": ContinuousPlant, "held": HeldPlant}[plant](sc, poses)
    ctrls = [RefController(sc, variant) for _ in range(n)]
    sent: list[dict[int, np.ndarray]] = [{} for _ in range(n)]
    buffers = [PredecessorBuffer(gap, dt) for _ in range(n)]

    def follower_ref(i: int, k: int) -> np.ndarray:
        if startup == "swarm":
            return buffers[i].reference(k).ref
        return sent[i - 1][max(k - gap, 0)]

    r0 = sc.reference
    assert r0.kind == "circle" and tuple(r0.start_m) == (0.0, 0.0) and r0.heading0_rad == 0.0
    om = 2 * math.pi / r0.period_s
    err = np.zeros((k_total + 1, n, 3))
    for k in range(k_total):
        t = k * dt
        cmds = np.zeros((n, 2))
        for i in range(n):
            if i == 0:
                ref = np.array([r0.radius_m * math.sin(om * t),
                                r0.radius_m * (1 - math.cos(om * t)), om * t,
                                r0.radius_m * om, om])  # fmt: skip
                ref[2] = (ref[2] + math.pi) % (2 * math.pi) - math.pi
            else:
                ref = follower_ref(i, k)
            e = tracking_error(ref, world.states[i])
            err[k, i] = e
            v, w, *_ = ctrls[i].step(e, ref[3], ref[4])
            cmds[i] = v, w
            sent[i][k] = np.r_[world.states[i], v, w]
            if i + 1 < n:
                buffers[i + 1].push(k, sent[i][k])
        world.step(k, cmds)
    for i in range(n):  # the pose after the last sample, against the reference of tick K
        ref = (np.array([r0.radius_m * math.sin(om * k_total * dt),
                         r0.radius_m * (1 - math.cos(om * k_total * dt)),
                         om * k_total * dt, 0.0, 0.0]) if i == 0
               else follower_ref(i, k_total))  # fmt: skip
        err[k_total, i] = tracking_error(ref, world.states[i])
    return err


def second_half_rms(err: np.ndarray, dt: float, duration_s: float, with_end: bool) -> np.ndarray:
    """RMS of |(x_e, y_e)| over t >= T/2: ticks 0 .. K-1 (swarm's metric) or 0 .. K."""
    t = np.arange(len(err)) * dt
    keep = (t >= 0.5 * duration_s) & ((t <= duration_s) if with_end else (t < duration_s))
    return np.sqrt(np.mean(np.hypot(err[keep, :, 0], err[keep, :, 1]) ** 2, axis=0))


# ------------------------------------------------------------------- swarm against the reference

# A certified QP answer is within the solver's tol (1e-6, natural KKT residual) of the exact
# one, so each du differs from daqp's by O(1e-6) at worst and e(k+1) by tau times that; the
# loop is stable, so the errors differ by O(1e-6) m, not growing with k. Measured: 4e-13 m (the
# network polishes onto daqp's active set). A changed loop moves them by > 1e-3 m (below).
TOL_M = 1e-6

CASES = {
    "observer on": [],
    "observer off": ["observer.enabled=false"],
    "gain 2": ["observer.gain=[[2,0,0],[0,0,2]]"],
    "time gap 5": ["formation.time_gap_ticks=5"],
}


@pytest.mark.parametrize("case", list(CASES))
def test_swarm_flies_the_reference_loop_on_paper_disturbed(case):
    sc = config.load("paper-disturbed", CASES[case])
    res = run(sc)  # the scenario's solver: the network
    ref = reference_loop(sc)
    np.testing.assert_allclose(res.err, ref[:-1], rtol=0, atol=TOL_M)
    rms = second_half_rms(ref, sc.scenario.dt_s, sc.scenario.duration_s, with_end=False)
    got = [u.rms_error_second_half_m for u in res.metrics.uavs]
    np.testing.assert_allclose(got, rms, rtol=1e-6)


@pytest.mark.parametrize("variant", ["observer_fed_u", "u_prev_compensated"])
def test_another_loop_is_told_apart(variant):
    """The comparison above can fail: either change of the loop moves the errors by far more
    than TOL_M (over the first 60 s)."""
    sc = config.load("paper-disturbed", ["scenario.duration_s=60"])
    res = run(sc)
    diff = np.abs(res.err - reference_loop(sc, variant=variant)[:-1]).max()
    assert diff > 1e3 * TOL_M


def test_the_issues_independent_column_is_a_continuous_disturbance():
    """The issue's independent figures (second-half RMS, UAV 1/2/3) come from the same loop
    with the sinusoid evaluated at every RK4 stage and t = 200 s counted in the second half;
    with the disturbance held over the sample the same loop gives the issue's swarm column
    (swarm's plant before the correction). swarm's World now flies the continuous plant: the
    whole error history equals ContinuousPlant's to rounding (both the same RK4 stages)."""
    want = {"on": [0.0552, 0.1056, 0.1045], "off": [0.3149, 0.5892, 0.5881]}
    held_col = {"on": [0.0600, 0.1147, 0.1128], "off": [0.3140, 0.5879, 0.5906]}
    for key, sets in (("on", []), ("off", ["observer.enabled=false"])):
        sc = config.load("paper-disturbed", sets)
        dt, dur = sc.scenario.dt_s, sc.scenario.duration_s
        cont_err = reference_loop(sc, "continuous", startup="oldest")
        cont = second_half_rms(cont_err, dt, dur, with_end=True)
        np.testing.assert_allclose(cont, want[key], rtol=0, atol=5e-5)
        held = second_half_rms(
            reference_loop(sc, "held", startup="oldest"), dt, dur, with_end=False
        )
        np.testing.assert_allclose(held, held_col[key], rtol=0, atol=5e-5)
        world_err = reference_loop(sc, "world", startup="oldest")
        np.testing.assert_allclose(world_err, cont_err, rtol=0, atol=1e-9)


# ------------------------------------------------ a constant disturbance on the linear model


def _fly_linear(ctrl_step, d: np.ndarray, e0: np.ndarray, ticks: int, dt: float):
    """The linear error model as the plant, e(k+1) = A_bar e + B_bar (u_c + d), constant d in
    error-model units; ctrl_step(e) -> (u, u_c, d_hat). Returns e, u, u_c, d_hat per tick."""
    a_bar, b_bar = error_model(V_R, OMEGA, dt)
    e = e0.copy()
    out = {k: [] for k in ("e", "u", "u_c", "d_hat")}
    for _ in range(ticks):
        u, u_c, d_hat = ctrl_step(e)
        for key, val in (("e", e), ("u", u), ("u_c", u_c), ("d_hat", d_hat)):
            out[key].append(np.array(val, dtype=float))
        e = a_bar @ e + b_bar @ (u_c + d)
    return {k: np.array(v) for k, v in out.items()}


def _swarm_step(ctrl: Controller):
    def step(e):
        # pose 0 heading 0: eq 2 gives back e exactly, so the plant is the linear model
        st = ctrl.step(np.zeros(3), np.array([e[0], e[1], e[2], V_R, OMEGA]))
        assert st.qp.solved
        return st.u, st.u_c, st.d_hat

    return step


def _ref_step(rc: RefController):
    def step(e):
        _, _, u, u_c, d_hat = rc.step(e, V_R, OMEGA)
        return u, u_c, d_hat

    return step


D_CONST = np.array([0.08, -0.05])  # [m/s, rad/s], error-model units (inside d_hat_max)
E0 = np.array([2.0, -1.0, 0.05])


@pytest.mark.parametrize("g", [1.0, 1.5, 2.0])
def test_constant_disturbance_closed_form(g):
    """d_hat(k) = (I - (I - L B_bar)^k) d exactly (d_hat(0) = 0; L B_bar = g tau I: the pole
    1 - g/2 is 0.5, 0.25, 0 - deadbeat), and at steady state e = 0, u = 0 and u_c = -d: the
    compensation takes the whole disturbance, the MPC none of it."""
    sets = [f"observer.gain=[[{g},0,0],[0,0,{g}]]"]
    sc = config.load("paper-disturbed", sets)
    dt = sc.scenario.dt_s
    pole = 1.0 - g * dt
    for solver, tol in (("exact", 1e-10), ("dnn", 1e-6)):
        run_ = _fly_linear(_swarm_step(Controller(sc, solver)), D_CONST, E0, 300, dt)
        k = np.arange(300)[:, None]
        np.testing.assert_allclose(run_["d_hat"], (1.0 - pole**k) * D_CONST, rtol=0, atol=1e-12)
        np.testing.assert_allclose(run_["e"][-1], 0.0, rtol=0, atol=tol)
        np.testing.assert_allclose(run_["u"][-1], 0.0, rtol=0, atol=tol)
        np.testing.assert_allclose(run_["u_c"][-1], -D_CONST, rtol=0, atol=tol)


def _steady_state_without_compensation(rc: RefController, d: np.ndarray):
    """By hand: at rest du = K [e; u] = 0 and e = A_bar e + B_bar (u + d), i.e.
    w_r y_e + u_1 + d_1 = 0, -w_r x_e + v_r th_e = 0, u_2 + d_2 = 0 (tau A e + tau B (u + d) = 0)
    with K the MPC's unconstrained first-move gain: five linear equations in (e, u)."""
    k = rc.first_move_gain(V_R, OMEGA)
    a = np.zeros((5, 5))
    rhs = np.zeros(5)
    a[:2] = k
    a[2] = [0, OMEGA, 0, 1, 0]
    rhs[2] = -d[0]
    a[3] = [-OMEGA, 0, V_R, 0, 0]
    a[4] = [0, 0, 0, 0, 1]
    rhs[4] = -d[1]
    x = np.linalg.solve(a, rhs)
    return x[:3], x[3:]


def test_constant_disturbance_without_observer_leaves_the_hand_computed_error():
    sc = config.load("paper-disturbed", ["observer.enabled=false"])
    e_ss, u_ss = _steady_state_without_compensation(RefController(sc), D_CONST)
    assert np.hypot(e_ss[0], e_ss[1]) > 0.1  # the MPC alone does not reject it
    run_ = _fly_linear(_swarm_step(Controller(sc, "exact")), D_CONST, E0, 400, sc.scenario.dt_s)
    np.testing.assert_allclose(run_["e"][-1], e_ss, rtol=0, atol=1e-9)
    np.testing.assert_allclose(run_["u"][-1], u_ss, rtol=0, atol=1e-9)


def test_the_other_loops_miss_the_closed_form():
    """The loop of the module docstring meets the closed form; the two others do not: fed the
    MPC's u, eq 28 sees the compensation as a disturbance and d_hat settles at d / 2 (d_hat(k+1)
    = d_hat + L B_bar (d - 2 d_hat)); with the compensation inside u(k-1) it is integrated
    again every tick, and the MPC must cancel it: du = d_hat at rest, so e stays off zero."""
    sc = config.load("paper-disturbed")
    dt = sc.scenario.dt_s
    paper = _fly_linear(_ref_step(RefController(sc)), D_CONST, E0, 300, dt)
    np.testing.assert_allclose(paper["d_hat"][-1], D_CONST, rtol=0, atol=1e-12)
    np.testing.assert_allclose(paper["e"][-1], 0.0, rtol=0, atol=1e-10)
    fed_u = _fly_linear(_ref_step(RefController(sc, "observer_fed_u")), D_CONST, E0, 300, dt)
    np.testing.assert_allclose(fed_u["d_hat"][-1], D_CONST / 2, rtol=0, atol=1e-9)
    assert np.abs(fed_u["e"][-1]).max() > 1e-2
    comp = _fly_linear(_ref_step(RefController(sc, "u_prev_compensated")), D_CONST, E0, 300, dt)
    np.testing.assert_allclose(comp["d_hat"][-1], D_CONST, rtol=0, atol=1e-9)
    assert np.abs(comp["e"][-1]).max() > 1e-2
