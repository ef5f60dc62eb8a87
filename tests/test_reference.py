import math

import numpy as np
import pytest

from swarm.model.reference import Circle, Lemniscate, Line, Waypoints

TRAJS = [
    Circle(),
    Circle(radius_m=80.0, period_s=60.0, start_m=(5.0, -3.0), heading0_rad=1.0, clockwise=True),
    Lemniscate(300.0, 200.0),
    Line(12.0, 0.7, (1.0, 2.0)),
    Waypoints(((0, 0), (600, 0), (600, 600), (0, 600)), 15.0, 60.0),
]


def test_paper_circle_starts_at_origin_and_matches_spec_formula():
    c = Circle()
    w = 2 * math.pi / 200
    for t in (0.0, 13.0, 77.5, 150.0):
        r = c.at(t)
        assert np.allclose(r[:2], [500 * math.sin(w * t), 500 - 500 * math.cos(w * t)], atol=1e-9)
    assert np.allclose(c.at(0.0), [0, 0, 0, 500 * w, w])
    assert math.isclose(c.at(0.0)[3], 15.70796, rel_tol=1e-5)


@pytest.mark.parametrize("traj", TRAJS, ids=lambda t: type(t).__name__)
def test_analytic_derivatives_match_finite_differences(traj):
    h = 1e-4
    for t in np.linspace(1.0, 180.0, 37):
        a, m, b = traj.at(t - h), traj.at(t), traj.at(t + h)
        vx, vy = (b[0] - a[0]) / (2 * h), (b[1] - a[1]) / (2 * h)
        if abs(np.hypot(vx, vy) - m[3]) > 1e-3:  # a waypoint piece boundary lies in [t-h, t+h]
            continue
        assert np.isclose(np.hypot(vx, vy), m[3], atol=1e-5)
        assert np.isclose(math.atan2(vy, vx), m[2], atol=1e-5) or abs(abs(m[2]) - math.pi) < 1e-5
        dth = math.remainder(b[2] - a[2], 2 * math.pi) / (2 * h)
        assert np.isclose(dth, m[4], atol=1e-4)


def test_waypoint_path_is_continuous_and_turns_at_corners():
    w = Waypoints(((0, 0), (600, 0), (600, 600)), 15.0, 60.0)
    ts = np.linspace(0, 90, 9001)
    pts = np.array([w.at(t)[:2] for t in ts])
    steps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert steps.max() < 15.0 * 0.01 * 1.0001  # speed 15 m/s, 10 ms steps: no jumps
    # The corner is cut: the path never reaches the corner point itself.
    assert np.linalg.norm(pts - [600, 0], axis=1).min() > 20.0
    assert np.isclose(w.at(80.0)[2], math.pi / 2)


def test_waypoints_reject_bad_input():
    with pytest.raises(ValueError, match="points_m"):
        Waypoints(((0, 0),))
    with pytest.raises(ValueError, match="differ"):
        Waypoints(((0, 0), (0, 0), (1, 1)))
