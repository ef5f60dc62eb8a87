import math

import numpy as np

from swarm.model.tracking import (
    discrete_error_model,
    input_from_speeds,
    speeds_from_input,
    tracking_error,
)


def test_tracking_error_hand_values():
    # Reference 10 m ahead along a 90 degree heading: all of it is x_e (along the heading).
    e = tracking_error(np.array([0.0, 10.0, math.pi / 2, 0, 0]), np.array([0.0, 0.0, math.pi / 2]))
    assert np.allclose(e, [10.0, 0.0, 0.0])
    # Heading 0, reference 3 m ahead and 4 m to the left, heading pi/6 more.
    e = tracking_error(np.array([3.0, 4.0, 0.5236, 0, 0]), np.array([0.0, 0.0, 0.0]))
    assert np.allclose(e, [3.0, 4.0, 0.5236])
    # Heading difference wraps: 3 - (-3) = 6 rad -> 6 - 2 pi.
    e = tracking_error(np.array([0.0, 0.0, 3.0, 0, 0]), np.array([0.0, 0.0, -3.0]))
    assert math.isclose(e[2], 6.0 - 2 * math.pi, abs_tol=1e-12)


def _error_rate(e, v_r, w_r, v, w):
    """Eq 3, the nonlinear error dynamics."""
    return np.array(
        [w * e[1] - v + v_r * math.cos(e[2]), -w * e[0] + v_r * math.sin(e[2]), w_r - w]
    )


def test_linearisation_is_the_jacobian_at_omega_r():
    v_r, w_r, dt = 15.7, 0.0314, 0.5
    a_bar, b_bar = discrete_error_model(v_r, w_r, dt)
    a = (a_bar - np.eye(3)) / dt
    b = b_bar / dt

    # Jacobian of eq 3 in (e, u) at e = 0, u = 0 (v = v_r, w = w_r), by central differences.
    def f(e, u):
        v = v_r * math.cos(e[2]) - u[0]
        w = w_r - u[1]
        return _error_rate(e, v_r, w_r, v, w)

    h = 1e-6
    ja = np.column_stack(
        [
            (f(h * np.eye(3)[i], np.zeros(2)) - f(-h * np.eye(3)[i], np.zeros(2))) / (2 * h)
            for i in range(3)
        ]
    )
    jb = np.column_stack(
        [
            (f(np.zeros(3), h * np.eye(2)[i]) - f(np.zeros(3), -h * np.eye(2)[i])) / (2 * h)
            for i in range(2)
        ]
    )
    assert np.allclose(a, ja, atol=1e-6)
    assert np.allclose(b, jb, atol=1e-6)
    assert np.allclose(a, [[0, w_r, 0], [-w_r, 0, v_r], [0, 0, 0]])
    assert np.allclose(b, [[1, 0], [0, 0], [0, 1]])


def test_input_speed_round_trip():
    ref = np.array([0, 0, 0, 15.0, 0.03])
    e = np.array([1.0, 2.0, 0.2])
    u = input_from_speeds(ref, e, 12.0, -0.1)
    assert np.allclose(u, [15 * math.cos(0.2) - 12.0, 0.13])
    assert np.allclose(speeds_from_input(ref, e, u), (12.0, -0.1))
