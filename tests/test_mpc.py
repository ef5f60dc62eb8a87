import math

import daqp
import numpy as np
import pytest

from swarm.control.mpc import (
    MpcProblem,
    MpcWeights,
    augmented_model,
    constraint_matrix,
    first_move_gain,
    prediction_matrices,
    shift_row_multipliers,
)


def _weights(n_p=5, n_c=5, **kw):
    base = dict(
        n_p=n_p,
        n_c=n_c,
        dt_s=0.5,
        q_w=np.full(3, 5.0),
        r_w=np.ones(2),
        rho=np.full(2, 10.0),
        u_min=np.array([-30, -math.pi / 4]),
        u_max=np.array([30, math.pi / 4]),
        du_min=np.array([-5, -math.pi / 10]),
        du_max=np.array([5, math.pi / 10]),
        v1max=np.full(2, 0.5),
        v2max=np.full(2, 0.1),
        eps_max=1.0,
    )
    base.update(kw)
    return MpcWeights(**base)


def test_phi_theta_against_brute_force_rollout():
    rng = np.random.default_rng(1)
    for n_p, n_c in [(5, 5), (8, 3), (4, 1), (1, 1)]:
        v_r, w_r = rng.uniform(5, 20), rng.uniform(-0.2, 0.2)
        phi, theta = prediction_matrices(v_r, w_r, 0.5, n_p, n_c)
        at, bt = augmented_model(v_r, w_r, 0.5)
        x0 = rng.normal(size=5)
        du = rng.normal(size=2 * n_c)
        x, ys = x0.copy(), []
        for j in range(n_p):
            step = du[2 * j : 2 * j + 2] if j < n_c else np.zeros(2)  # input held after Nc
            x = at @ x + bt @ step
            ys.append(x[:3])
        assert np.allclose(phi @ x0 + theta @ du, np.concatenate(ys), atol=1e-12)


def test_augmented_model_structure():
    at, bt = augmented_model(15.0, 0.1, 0.5)
    assert np.allclose(at[:3, :3], [[1, 0.05, 0], [-0.05, 1, 7.5], [0, 0, 1]])
    assert np.allclose(at[:3, 3:], [[0.5, 0], [0, 0], [0, 0.5]])
    assert np.allclose(at[3:], np.hstack([np.zeros((2, 3)), np.eye(2)]))
    assert np.allclose(bt, [[0.5, 0], [0, 0], [0, 0.5], [1, 0], [0, 1]])


def _solve_exact(prob):
    bu = np.r_[prob.ub, prob.h]
    bl = np.r_[prob.lb, np.full(prob.m, -1e30)]
    x, _, flag, _ = daqp.solve(prob.P, prob.q, prob.G, np.minimum(bu, 1e30), np.maximum(bl, -1e30))
    assert flag == 1
    return x


def test_one_mpc_step_by_hand_unconstrained():
    # Np = Nc = 1, v_r = w_r = 0: W = tau^2 q I + r I = 2.25 I, b = tau q [e1, e3] = [2.5, 0].
    prob = MpcProblem(_weights(1, 1))
    prob.update(0.0, 0.0, np.array([1.0, 0.0, 0.0]), np.zeros(2))
    assert np.allclose(prob.P, np.diag([2.25, 2.25, 10.0, 10.0]))
    assert np.allclose(prob.q, [2.5, 0.0, 0.0, 0.0])
    zeta = _solve_exact(prob)
    assert np.allclose(zeta, [-2.5 / 2.25, 0.0, 0.0, 0.0], atol=1e-9)


def test_one_mpc_step_by_hand_with_slack():
    # Same, du_max = 0.5: du1 = -0.5 - 0.1 eps2 with eps2 minimising
    # 1/2 2.25 (0.5 + 0.1 e)^2 - 2.5 (0.5 + 0.1 e) + 5 e^2  ->  e = 0.1375 / 10.0225.
    w = _weights(1, 1, du_max=np.array([0.5, 0.5]), du_min=np.array([-0.5, -0.5]))
    prob = MpcProblem(w)
    prob.update(0.0, 0.0, np.array([1.0, 0.0, 0.0]), np.zeros(2))
    zeta = _solve_exact(prob)
    eps2 = 0.1375 / 10.0225
    assert np.allclose(zeta, [-0.5 - 0.1 * eps2, 0.0, 0.0, eps2], atol=1e-9)


def test_constraint_rows_have_corrected_signs():
    g = constraint_matrix(2, np.array([0.5, 0.5]), np.array([0.1, 0.1]))
    assert g.shape == (16, 6)
    assert np.allclose(g[:4, :4], np.kron(np.tril(np.ones((2, 2))), np.eye(2)))
    assert np.allclose(g[4:8, :4], -np.kron(np.tril(np.ones((2, 2))), np.eye(2)))
    assert np.allclose(g[:8, 4], -0.5) and np.allclose(g[:8, 5], 0.0)
    assert np.allclose(g[8:12, :4], np.eye(4)) and np.allclose(g[12:, :4], -np.eye(4))
    assert np.allclose(g[8:, 5], -0.1) and np.allclose(g[8:, 4], 0.0)  # maths §5: -V2, not +V2


def test_qp_bounds_and_h_follow_u_prev():
    prob = MpcProblem(_weights(5, 5))
    u_prev = np.array([2.0, -0.1])
    prob.update(15.7, 0.0314, np.zeros(3), u_prev)
    nu = 10
    assert np.allclose(prob.h[:nu:2], 30 - 2.0) and np.allclose(prob.h[1:nu:2], math.pi / 4 + 0.1)
    assert np.allclose(prob.h[nu : 2 * nu : 2], 30 + 2.0)
    assert np.allclose(prob.h[2 * nu :: 2], 5.0)
    assert np.allclose(prob.lb[-2:], 0) and np.allclose(prob.ub[-2:], 1.0)
    assert np.all(np.isinf(prob.lb[:nu]))
    # W is symmetric positive definite.
    assert np.allclose(prob.P, prob.P.T) and np.linalg.eigvalsh(prob.P).min() > 0


def test_shift_row_multipliers():
    y = np.arange(40, dtype=float)
    s = shift_row_multipliers(y, 5)
    for g in range(4):
        blk = y[g * 10 : (g + 1) * 10]
        assert np.allclose(s[g * 10 : g * 10 + 8], blk[2:])
        assert np.allclose(s[g * 10 + 8 : (g + 1) * 10], blk[8:])


def test_qp_build_matches_the_independent_numpy_assembly():
    # swarm.qp.problem.mpc_qp assembles the same QP densely with numpy (written separately, for the
    # solver tests): the compiled incremental build must agree with it.
    from swarm.qp.problem import mpc_qp

    for seed in range(5):
        P, q, G, h, lb, ub = mpc_qp(np.random.default_rng(seed), v_r=12.0 + seed, omega_r=0.05)
        rng = np.random.default_rng(seed)  # replay the generator's draws of u(k-1) and e
        u_prev = rng.uniform(-1.0, 1.0, 2) * np.array([30.0, math.pi / 4])
        e = np.array(
            [10.0 * rng.standard_normal(), 10.0 * rng.standard_normal(), rng.uniform(-0.5, 0.5)]
        )
        prob = MpcProblem(_weights(5, 5))
        prob.update(12.0 + seed, 0.05, e, u_prev)
        assert np.allclose(prob.P, P, rtol=1e-12, atol=1e-10)
        assert np.allclose(prob.q, q, rtol=1e-12, atol=1e-9)
        assert np.array_equal(prob.G, G) and np.allclose(prob.h, h)
        assert np.array_equal(prob.lb, lb) and np.array_equal(prob.ub, ub)


def test_first_move_gain_by_hand():
    # Np = Nc = 1, v_r = w_r = 0 (see above): du = -W^-1 b with W = 2.25 I and
    # b = tau q (e1 + tau u1, e3 + tau u2): d du1/d e1 = -2.5/2.25, d du1/d u1 = -1.25/2.25.
    k = first_move_gain(_weights(1, 1), 0.0, 0.0)
    want = np.array([[-2.5, 0, 0, -1.25, 0], [0, 0, -2.5, 0, -1.25]]) / 2.25
    assert np.allclose(k, want, atol=1e-12)


def test_first_move_gain_matches_finite_differences_of_the_exact_qp():
    """The gain is the sensitivity of the QP's first move (exact solver, constraints inactive,
    slacks at zero) to e and u(k-1), at the paper's weights and a few reference speeds."""
    w = _weights()
    rng = np.random.default_rng(3)
    for v_r, w_r in [(15.7, 2 * math.pi / 200), (10.0, -0.1), (20.0, 0.0)]:
        prob = MpcProblem(w)
        x0 = np.r_[rng.normal(scale=0.1, size=3), rng.normal(scale=0.05, size=2)]

        def first_move(x, prob=prob, v_r=v_r, w_r=w_r):
            prob.update(v_r, w_r, x[:3].copy(), x[3:].copy())
            zeta = _solve_exact(prob)
            assert np.all(zeta[-2:] < 1e-9)  # no slack: the unconstrained law holds
            return zeta[:2]

        h = 1e-4
        fd = np.column_stack(
            [(first_move(x0 + h * d) - first_move(x0 - h * d)) / (2 * h) for d in np.eye(5)]
        )
        assert np.allclose(fd, first_move_gain(w, v_r, w_r), atol=1e-6)


@pytest.mark.parametrize(("n_p", "n_c"), [(5, 5), (8, 3), (3, 5), (10, 10), (1, 1)])
def test_block_sums_equal_the_dense_products(n_p: int, n_c: int) -> None:
    # fill_qp sums Theta' Qbar Theta and Theta' Qbar free over Theta's nonzero blocks only; the
    # dense products of Theta (checked against a roll-out above) must give the same numbers,
    # including Nc > Np (columns of Theta that are zero) and Nc < Np (the input held).
    from swarm.control.mpc import hessian_gradient, impulse_response

    rng = np.random.default_rng(n_p * 10 + n_c)
    v_r, w_r, q_w = 14.0, 0.07, np.array([5.0, 2.0, 7.0])
    phi, theta = prediction_matrices(v_r, w_r, 0.5, n_p, n_c)
    phi2, blocks = np.empty((3 * n_p, 5)), np.empty((n_p, 3, 2))
    impulse_response(v_r, w_r, 0.5, n_p, phi2, blocks)
    np.testing.assert_array_equal(phi2, phi)
    free = rng.standard_normal(3 * n_p)
    qbar = np.diag(np.tile(q_w, n_p))
    hess, grad = np.empty((2 * n_c, 2 * n_c)), np.empty(2 * n_c)
    hessian_gradient(blocks, q_w, free, n_c, hess, grad)
    np.testing.assert_allclose(hess, theta.T @ qbar @ theta, rtol=1e-13, atol=1e-13)
    np.testing.assert_allclose(grad, theta.T @ qbar @ free, rtol=1e-13, atol=1e-13)
    assert np.array_equal(hess, hess.T)
