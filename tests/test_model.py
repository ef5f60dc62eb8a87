import math

import numpy as np
import pytest

from swarm.model.unicycle import (
    apply_limits,
    rk4_step,
    rk4_step_all,
    rk4_step_all_staged,
    unicycle_exact,
    wrap_angle,
)


@pytest.mark.parametrize("v, w", [(15.7, 0.0314), (10.0, 0.0), (3.0, -0.8), (0.0, 1.2)])
def test_rk4_matches_closed_form_arc(v, w):
    s0 = np.array([1.0, -2.0, 0.3])
    got = rk4_step(s0, v, w, 0.5, substeps=10)
    want = unicycle_exact(s0, v, w, 0.5)
    assert np.allclose(got[:2], want[:2], atol=1e-9)
    assert math.isclose(got[2], wrap_angle(want[2]), abs_tol=1e-12)


def test_closed_form_hand_values():
    # Quarter circle of radius 10 m: from the origin heading +x, turning left.
    s = unicycle_exact(np.zeros(3), 10.0 * math.pi / 2, math.pi / 2, 1.0)
    assert np.allclose(s, [10.0, 10.0, math.pi / 2])
    # Straight line.
    assert np.allclose(
        unicycle_exact(np.array([0, 0, math.pi / 2]), 2.0, 0.0, 3.0), [0, 6, math.pi / 2]
    )


def test_wrap_angle_range():
    for a in np.linspace(-20, 20, 401):
        w = wrap_angle(a)
        assert -math.pi <= w < math.pi
        assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-12)
    assert wrap_angle(math.pi) == -math.pi


def test_limits_clip():
    v, w = apply_limits(np.array([-1.0, 5.0, 60.0]), np.array([2.0, -0.1, -3.0]), 0.0, 50.0, 1.5)
    assert v.tolist() == [0.0, 5.0, 50.0]
    assert w.tolist() == [1.5, -0.1, -1.5]


def test_staged_rk4_with_constant_stages_is_the_held_step():
    s0 = np.array([[1.0, -2.0, 0.3], [0.0, 5.0, -3.0]])
    v, w = np.array([15.7, 3.0]), np.array([0.0314, -0.8])
    held, staged = s0.copy(), s0.copy()
    rk4_step_all(held, v, w, 0.5, 10)
    rk4_step_all_staged(staged, np.repeat(v[:, None], 21, 1), np.repeat(w[:, None], 21, 1), 0.5, 10)
    np.testing.assert_allclose(staged, held, rtol=0, atol=1e-12)


def test_staged_rk4_exact_for_inputs_linear_in_t():
    """omega(t) = w0 + c t: theta(t) = theta0 + w0 t + c t^2 / 2, which RK4 (Simpson's rule for
    theta' = omega(t)) integrates exactly; with omega = 0 and v(t) = v0 + a t, x(t) = x0 +
    cos(theta0) (v0 t + a t^2 / 2) exactly. The stages are t = m h / 2, m = 0 .. 2 substeps."""
    sub, dt = 4, 0.5
    t = np.arange(2 * sub + 1) * (dt / (2 * sub))
    s = np.array([[0.0, 0.0, 0.2], [1.0, 2.0, -0.4]])
    v = np.vstack([np.full_like(t, 10.0), 10.0 + 3.0 * t])
    w = np.vstack([0.1 - 0.6 * t, np.zeros_like(t)])
    rk4_step_all_staged(s, v, w, dt, sub)
    assert math.isclose(s[0, 2], 0.2 + 0.1 * dt - 0.3 * dt**2, abs_tol=1e-15)
    dist = 10.0 * dt + 1.5 * dt**2
    np.testing.assert_allclose(s[1], [1.0 + dist * math.cos(-0.4), 2.0 + dist * math.sin(-0.4),
                                      -0.4], rtol=0, atol=1e-13)  # fmt: skip
