import numpy as np

from swarm.control.observer import PAPER_GAIN, DisturbanceObserver, compensation
from swarm.model.tracking import discrete_error_model


def test_paper_gain_pole_is_half():
    assert np.isclose(DisturbanceObserver(PAPER_GAIN, 0.5, np.full(2, 1.0)).pole_radius(), 0.5)


def test_estimate_converges_geometrically_on_the_linear_model():
    # Plant e(k+1) = A e + B u_c + B d with constant d: e_d(k) = 0.5^k e_d(0) (maths §7).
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


def test_kernels_match_eq_27_and_28_as_matrix_products():
    """The compiled steps against eq 27-28 written with the matrices of the error model, for a
    general gain L (no zeros) and random states."""
    rng = np.random.default_rng(7)
    dt = 0.5
    gain = rng.normal(size=(2, 3))
    d_max = np.array([0.3, 0.2])
    obs = DisturbanceObserver(gain, dt, d_max)
    for _ in range(50):
        z, e, u_c, d_hat = (
            rng.normal(size=2),
            rng.normal(size=3),
            rng.normal(size=2),
            rng.normal(size=2),
        )
        v_r, w_r = rng.uniform(0, 20), rng.uniform(-0.5, 0.5)
        obs.z = z
        want = np.clip(z + gain @ e, -d_max, d_max)
        assert np.allclose(obs.estimate(e), want, rtol=1e-14, atol=1e-15)
        a, b = discrete_error_model(v_r, w_r, dt)
        want = (np.eye(2) - gain @ b) @ d_hat - gain @ (a @ e + b @ u_c)
        obs.advance(d_hat, e, u_c, v_r, w_r)
        assert np.allclose(obs.z, want, rtol=1e-13, atol=1e-14)


def test_advance_by_hand_for_the_paper_gain():
    """One step of eq 28 worked by hand: L = [[1, 0, 0], [0, 0, 1]], dt = 0.5, v_r = 2,
    w_r = 0.1, e = (1, 2, 0.5), u_c = (0.2, -0.4), d_hat = (0.3, -0.1).
    A_bar e = (1 + 0.05 * 2, 2 - 0.05 * 1 + 1 * 0.5, 0.5) = (1.1, 2.45, 0.5);
    B_bar u_c = (0.1, 0, -0.2); L B_bar = 0.5 I, so z = 0.5 d_hat - (1.2, 0.3)
    = (0.15 - 1.2, -0.05 - 0.3) = (-1.05, -0.35)."""
    obs = DisturbanceObserver(PAPER_GAIN, 0.5, np.full(2, 10.0))
    obs.advance(np.array([0.3, -0.1]), np.array([1.0, 2.0, 0.5]), np.array([0.2, -0.4]), 2.0, 0.1)
    assert np.allclose(obs.z, [-1.05, -0.35], rtol=0, atol=1e-15)


def test_a_nan_error_gives_a_nan_estimate_not_a_bound():
    """As np.clip: a NaN must not be clipped into a plausible-looking disturbance."""
    obs = DisturbanceObserver(PAPER_GAIN, 0.5, np.array([0.2, 0.1]))
    obs.estimate(np.zeros(3))
    assert np.isnan(obs.estimate(np.array([np.nan, 0.0, np.nan]))).all()
