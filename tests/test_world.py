"""The plant (swarm.model.world.World) against closed forms and an independent integrator.

Maths §1: the command is held over a sample (zero-order hold) and the applied input is
limits(command + d(t)): a deterministic disturbance (sinusoid, gust) varies within the sample,
so World evaluates it at every RK4 stage time; the seeded random model is one draw per sample.
The references here are written from that statement alone (closed forms, scipy's solve_ivp /
quad at tight tolerance); the disturbance held at d(t_k) over the sample misses every one of
them by ~1e-3 m (asserted, so that each test can fail).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import quad, solve_ivp

from swarm import config
from swarm.model.unicycle import apply_limits, unicycle_exact, wrap_angle
from swarm.model.world import World

K = 37  # a sample away from t = 0, so that the stage times carry an offset


def _world(sets: list[str], poses: list[np.ndarray], seed: int = 0) -> World:
    sc = config.load("paper-disturbed", sets)
    world = World(sc, np.random.default_rng(seed))
    for i, p in enumerate(poses):
        world.add(i + 1, p)
    return world


def _sin_d(sc, t: float, uav_id: int) -> np.ndarray:
    """Maths §1's sinusoid for one UAV, clipped to d_max."""
    d = sc.disturbance
    arg = [d.freq_radps[j] * t + d.phase_rad[j] + uav_id * d.phase_per_uav_rad[j] for j in (0, 1)]
    val = np.array([d.amplitude[j] * math.sin(arg[j]) for j in (0, 1)])
    return np.clip(val, -np.array(d.d_max), np.array(d.d_max))


def _held(world: World, k: int, cmds: np.ndarray) -> np.ndarray:
    """The old plant: d(t_k) held over the sample, exact arcs (a different answer)."""
    sc = world.sc
    d = world.disturbance.sample(k * sc.scenario.dt_s, np.asarray(world.uav_ids))
    v, w = apply_limits(cmds[:, 0] + d[:, 0], cmds[:, 1] + d[:, 1], sc.vehicle.v_min_mps,
                        sc.vehicle.v_max_mps, sc.vehicle.omega_max_radps)  # fmt: skip
    return np.array(
        [unicycle_exact(s, v[i], w[i], sc.scenario.dt_s) for i, s in enumerate(world.states)]
    )


# a fast sinusoid on v only: the straight line stays straight
STRAIGHT = ["disturbance.amplitude=[0.1, 0.0]", "disturbance.freq_radps=[1.0, 0.2]"]


def test_straight_line_with_a_sinusoidal_speed_disturbance_closed_form():
    """omega = 0, d_omega = 0: x(tau) = x0 + cos(th0) (v tau + int d_v dt), the integral of
    A sin(f t + p + i q) in closed form; RK4 integrates it to rounding (Simpson's rule on a
    smooth integrand: h^4 f^4 A / 2880 per metre-second, 1e-13 m here)."""
    th0 = 0.3
    poses = [np.array([5.0, -2.0, th0]), np.array([-40.0, 7.0, th0])]
    world = _world(STRAIGHT, poses)
    sc, tau, v = world.sc, world.sc.scenario.dt_s, 15.0
    cmds = np.array([[v, 0.0], [v, 0.0]])
    held = _held(world, K, cmds)
    world.step(K, cmds)
    t0, t1 = K * tau, (K + 1) * tau
    a, f, p, q = 0.1, 1.0, 0.0, 1.3
    for i, pose in enumerate(poses):
        phase = p + (i + 1) * q
        integral = a / f * (math.cos(f * t0 + phase) - math.cos(f * t1 + phase))
        dist = v * tau + integral
        want = [pose[0] + dist * math.cos(th0), pose[1] + dist * math.sin(th0), th0]
        np.testing.assert_allclose(world.states[i], want, rtol=0, atol=1e-9)
        assert np.abs(held[i, :2] - want[:2]).max() > 1e-3  # holding d(t_k) is another plant
    # last_d is d(t_k) at the sample start (the recording's d of tick k)
    np.testing.assert_array_equal(world.last_d[:, 1], 0.0)
    np.testing.assert_allclose(
        world.last_d[:, 0], [_sin_d(sc, t0, 1)[0], _sin_d(sc, t0, 2)[0]], rtol=0, atol=1e-15
    )
    np.testing.assert_allclose(world.last_applied[:, 0], v + world.last_d[:, 0], atol=1e-15)


def _ivp(sc, pose: np.ndarray, uav_id: int, cmd: np.ndarray, t0: float, t1: float):
    veh = sc.vehicle

    def f(t, s):
        d = _sin_d(sc, t, uav_id)
        v = min(max(cmd[0] + d[0], veh.v_min_mps), veh.v_max_mps)
        w = min(max(cmd[1] + d[1], -veh.omega_max_radps), veh.omega_max_radps)
        return [v * math.cos(s[2]), v * math.sin(s[2]), w]

    sol = solve_ivp(f, (t0, t1), pose, method="DOP853", rtol=1e-12, atol=1e-12)
    assert sol.success
    x = sol.y[:, -1].copy()
    x[2] = wrap_angle(x[2])
    return x


@pytest.mark.parametrize(
    "sets, tol",
    [
        ([], 1e-8),  # the paper's sinusoid
        (["disturbance.freq_radps=[2.0, 3.0]"], 2e-7),  # fast: more change within a sample
    ],
)
def test_turning_with_a_sinusoid_matches_solve_ivp(sets, tol):
    """Three UAVs turning (|omega| up to 1 rad/s) against solve_ivp (DOP853, rtol 1e-12) of
    eq 1 with d(t) continuous. RK4's error is O(h^4): halving h (20 sub-steps) divides it by
    ~16, which a disturbance held over the sample (no convergence in h) cannot do."""
    poses = [np.array([0.0, 0.0, 0.0]), np.array([-30.0, 10.0, 2.0]), np.array([4.0, 4.0, -3.0])]
    cmds = np.array([[15.7, 0.0314], [12.0, -0.4], [20.0, 0.9]])
    errs = []
    for sub in (10, 20):
        world = _world([*sets, f"plant.rk4_substeps={sub}"], poses)
        sc, tau = world.sc, world.sc.scenario.dt_s
        held = _held(world, K, cmds)
        world.step(K, cmds)
        want = np.array([_ivp(sc, p, i + 1, cmds[i], K * tau, (K + 1) * tau)
                         for i, p in enumerate(poses)])  # fmt: skip
        errs.append(np.abs(world.states - want).max())
        assert np.abs(held[:, :2] - want[:, :2]).max() > 1e-3
    assert errs[0] < tol
    assert 12.0 < errs[0] / errs[1] < 20.0, errs


def test_a_gust_is_evaluated_within_the_sample():
    """A 1 - cos gust starting inside the sample: its speed integral in closed form."""
    sets = ["disturbance.model=gust", "disturbance.amplitude=[0.1, 0.0]",
            "disturbance.gust_start_s=18.7", "disturbance.gust_duration_s=2.0"]  # fmt: skip
    world = _world(sets, [np.array([0.0, 0.0, 0.0])])
    tau, v = world.sc.scenario.dt_s, 15.0
    world.step(K, np.array([[v, 0.0]]))  # t = 18.5 .. 19.0 s: no gust at t_k
    assert world.last_d[0, 0] == 0.0
    a, s, dur, t1 = 0.1, 18.7, 2.0, (K + 1) * tau
    # int_s^t1 a/2 (1 - cos(2 pi (t - s)/dur)) dt
    integral = a / 2 * ((t1 - s) - dur / (2 * math.pi) * math.sin(2 * math.pi * (t1 - s) / dur))
    assert integral > 1e-4  # the held plant would fly v tau exactly
    # the kink at the gust's start (continuous d, d' and d'') is within a sub-step: O(h^5)
    np.testing.assert_allclose(world.states[0], [v * tau + integral, 0.0, 0.0], atol=1e-9)


def test_random_is_constant_within_a_sample():
    """One draw per sample, held over it: the sample is the exact arc of limits(cmd + draw),
    and the draws are those of the model's own stream, one per step."""
    sets = ["disturbance.model=random"]
    poses = [np.array([1.0, 2.0, 0.5]), np.array([-3.0, 0.0, -1.0])]
    world = _world(sets, poses, seed=7)
    twin = World(world.sc, np.random.default_rng(7)).disturbance  # the same streams
    ids = np.array([1, 2])
    with pytest.raises(ValueError, match="random"):
        twin.at_times(np.array([0.0, 0.1]), ids)
    cmds = np.array([[15.0, 0.2], [10.0, -0.3]])
    tau = world.sc.scenario.dt_s
    for k in range(3):
        start = world.states.copy()
        draw = twin.sample(k * tau, ids)
        world.step(k, cmds)
        np.testing.assert_array_equal(world.last_d, draw)
        for i in range(2):
            v, w = cmds[i] + draw[i]
            want = unicycle_exact(start[i], v, w, tau)
            want[2] = wrap_angle(want[2])
            np.testing.assert_allclose(world.states[i], want, rtol=0, atol=1e-9)


def test_saturation_applies_to_command_plus_d_at_every_stage():
    """A command over v_max: limits(cmd + d(t)) = v_max at every stage, a straight line at
    v_max exactly (limits(cmd) + d(t) would fly v_max + d)."""
    world = _world(STRAIGHT, [np.array([0.0, 0.0, 0.0])])
    vmax, tau = world.sc.vehicle.v_max_mps, world.sc.scenario.dt_s
    world.step(K, np.array([[vmax + 1.0, 0.0]]))
    np.testing.assert_allclose(world.states[0], [vmax * tau, 0.0, 0.0], rtol=0, atol=1e-12)
    assert world.last_applied[0, 0] == vmax


def test_saturation_within_a_sample():
    """cmd + d(t) crosses v_max inside the sample (a fast sinusoid peaking mid-sample): the
    distance is int min(cmd + d, v_max) dt, by scipy's quad split at the two crossings. RK4
    across a kink of the speed is locally O(h^2) accurate (measured 8e-6 m);
    not clipping misses by > 1e-2 m, holding d(t_k) by > 2e-3 m."""
    f, a, r = 4.0, 0.1, 0.6
    t_c = (K + 0.5) * 0.5  # the centre of sample K
    phase = (math.pi / 2 - 1.3 - f * t_c) % (2 * math.pi)  # UAV 1: peak of d_v at t_c
    sets = ["disturbance.amplitude=[0.1, 0.0]", f"disturbance.freq_radps=[{f}, 0.2]",
            f"disturbance.phase_rad=[{phase}, 0.7]"]  # fmt: skip
    world = _world(sets, [np.array([0.0, 0.0, 0.0])])
    sc, tau = world.sc, world.sc.scenario.dt_s
    vmax = sc.vehicle.v_max_mps
    cmd = vmax - r * a  # saturated while sin > r
    t0, t1 = K * tau, (K + 1) * tau
    half = (math.pi / 2 - math.asin(r)) / f
    cross = (t_c - half, t_c + half)
    assert t0 < cross[0] < cross[1] < t1

    def speed(t):
        return min(cmd + a * math.sin(f * t + phase + 1.3), vmax)

    want = sum(quad(speed, lo, hi, epsabs=1e-13, epsrel=1e-13)[0]
               for lo, hi in ((t0, cross[0]), cross, (cross[1], t1)))  # fmt: skip
    unclipped = cmd * tau + a / f * (
        math.cos(f * t0 + phase + 1.3) - math.cos(f * t1 + phase + 1.3)
    )
    held = min(cmd + a * math.sin(f * t0 + phase + 1.3), vmax) * tau
    world.step(K, np.array([[cmd, 0.0]]))
    assert abs(world.states[0, 0] - want) < 5e-5  # measured 8e-6
    assert abs(unclipped - want) > 1e-2 and abs(held - want) > 2e-3
