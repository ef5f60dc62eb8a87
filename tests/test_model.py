import math

import numpy as np
import pytest

from swarm.model.unicycle import apply_limits, rk4_step, unicycle_exact, wrap_angle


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
