import numpy as np

from swarm.errors import discrete_error_model
from swarm.observer import PAPER_GAIN, DisturbanceObserver, compensation


def test_paper_gain_pole_is_half():
    assert np.isclose(DisturbanceObserver(PAPER_GAIN, 0.5, np.full(2, 1.0)).pole_radius(), 0.5)


def test_estimate_converges_geometrically_on_the_linear_model():
    # Plant e(k+1) = A e + B u_c + B d with constant d: e_d(k) = 0.5^k e_d(0) (SPEC §7).
    dt, v_r, w_r = 0.5, 15.7, 0.0314
    a, b = discrete_error_model(v_r, w_r, dt)
    obs = DisturbanceObserver(PAPER_GAIN, dt, np.full(2, 10.0))
    d = np.array([0.08, -0.05])
    e = np.array([1.0, -0.5, 0.02])
    rng = np.random.default_rng(0)
    errs = []
    for _ in range(12):
        d_hat = obs.estimate(e)
        errs.append(np.abs(d_hat - d).max())
        u_c = rng.normal(scale=0.1, size=2)
        obs.advance(d_hat, e, u_c, v_r, w_r)
        e = a @ e + b @ u_c + b @ d
    assert errs[0] == np.abs(d).max()  # d_hat(0) = 0 by the initialisation
    for k in range(1, 12):
        assert np.isclose(errs[k], 0.5**k * errs[0], rtol=1e-9, atol=1e-15)


def test_estimate_is_clipped_and_compensation_is_minus_identity():
    obs = DisturbanceObserver(PAPER_GAIN, 0.5, np.array([0.2, 0.1]))
    obs.estimate(np.zeros(3))
    assert np.allclose(obs.estimate(np.array([5.0, 0.0, -5.0])), [0.2, -0.1])
    assert np.allclose(compensation(np.array([0.3, -0.2])), [-0.3, 0.2])
