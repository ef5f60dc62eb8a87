"""The paper's primal-dual network (maths §6, solver "pdnn"): accuracy against quadprog,
planted solutions, the recorded trajectory (paper Fig 9), honesty of the status."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from swarm.qp.primal_dual import PrimalDualNetworkSolver, solve_pdnn, solve_with_trajectory
from swarm.qp.problem import QPStatus, kkt_residual, mpc_qp, natural_residual, random_qp
from swarm.qp.solvers import solve_qp

TOL = 1e-6


def quadprog_ref(P, q, G, h, lb, ub):
    """Independent reference (Goldfarb-Idnani): x*, J*, row multipliers; bounds as rows."""
    n, m = q.size, h.size
    fu, fl = np.isfinite(ub), np.isfinite(lb)
    A = np.vstack([G, np.eye(n)[fu], -np.eye(n)[fl]])
    b = np.concatenate([h, ub[fu], -lb[fl]])
    sol = quadprog.solve_qp(P, -q, -A.T, -b, 0)
    x = sol[0]
    return x, float(0.5 * x @ P @ x + q @ x), sol[4][:m]


FAMILIES = {
    "random 3x5": (lambda r: random_qp(r, 3, 5), 100),
    "random 3x6 tight, large q": (
        lambda r: random_qp(r, 3, 6, cond=10.0, tight=0.3, q_scale=10.0),
        100,
    ),
    "random 6x15": (lambda r: random_qp(r, 6, 15, cond=30.0), 100),
    "MPC 12x40": (lambda r: mpc_qp(r, q_scale=10.0), 100),
    "MPC 12x40 tight bounds, many active": (
        lambda r: mpc_qp(r, q_scale=10.0, bound_scale=0.5),
        100,
    ),
    "MPC 12x40 tighter": (lambda r: mpc_qp(r, q_scale=5.0, bound_scale=0.5), 100),
}


@pytest.mark.parametrize("family", list(FAMILIES))
def test_pdnn_matches_quadprog_on_random_qps(family):
    make, count = FAMILIES[family]
    rng = np.random.default_rng(20 + list(FAMILIES).index(family))
    actives = []
    for _ in range(count):
        P, q, G, h, lb, ub = make(rng)
        res = solve_qp(P, q, G, h, lb, ub, solver="pdnn", tol=TOL, max_iter=50000)
        _, j_ref, _ = quadprog_ref(P, q, G, h, lb, ub)
        assert res.status is QPStatus.SOLVED
        r = kkt_residual(P, q, G, h, lb, ub, res.x, res.y, res.y_lb, res.y_ub)
        assert r <= TOL and res.residual == pytest.approx(r, rel=1e-6, abs=1e-9)
        # maths §6's own form of the certificate, bounds by projection, is small too
        assert natural_residual(P, q, G, h, lb, ub, res.x, res.y) <= 10 * TOL
        assert abs(res.objective - j_ref) <= 1e-6 * (1.0 + abs(j_ref))
        actives.append(int(np.sum(res.y > 0) + np.sum(res.y_lb > 0) + np.sum(res.y_ub > 0)))
    if "many active" in family:
        assert np.mean(actives) >= 8


def test_pdnn_recovers_planted_solution():
    rng = np.random.default_rng(31)
    n, m = 6, 12
    for _ in range(10):
        P = np.diag(rng.uniform(1.0, 10.0, n))
        x = rng.standard_normal(n)
        G = rng.standard_normal((m, n))
        act = rng.choice(m, 4, replace=False)
        y = np.zeros(m)
        y[act] = rng.uniform(0.5, 2.0, 4)
        slack = rng.uniform(0.2, 1.0, m)
        slack[act] = 0.0
        h = G @ x + slack
        q = -(P @ x + G.T @ y)
        res = solve_pdnn(P, q, G, h, tol=1e-9, max_iter=50000)
        assert res.solved
        assert np.allclose(res.x, x, atol=1e-8) and np.allclose(res.y, y, atol=1e-7)


def test_trajectory_is_the_state_in_original_coordinates():
    rng = np.random.default_rng(32)
    P, q, G, h, lb, ub = mpc_qp(rng, q_scale=5.0)
    res = solve_pdnn(P, q, G, h, lb, ub, record_trajectory=True, polish=False, max_iter=50000)
    assert res.solved and res.iterations > 10
    tr = res.trajectory
    assert tr.shape == (res.iterations + 1, 12 + 40)
    # cold start: λ0 = 0 and x0 the Lagrangian minimiser −P⁻¹q
    assert np.allclose(tr[0, :12], np.linalg.solve(P, -q)) and np.all(tr[0, 12:] == 0)
    # the last state is the certified answer (the network's state, not projected)
    assert np.allclose(tr[-1, :12], res.x, atol=1e-12)
    assert np.allclose(np.maximum(tr[-1, 12:], 0.0), res.y, atol=1e-12)
    x_ref, _, y_ref = quadprog_ref(P, q, G, h, lb, ub)
    d = np.linalg.norm(tr[:, :12] - x_ref, axis=1)
    assert d[-1] < 1e-5 and d[-1] < 1e-3 * d[0]
    assert np.allclose(tr[-1, 12:], y_ref, atol=1e-4)


def test_solve_with_trajectory_and_polished_trajectory():
    rng = np.random.default_rng(33)
    P, q, G, h, lb, ub = mpc_qp(rng, q_scale=10.0)
    tr = solve_with_trajectory(P, q, G, h, lb, ub, max_iter=50000)
    x_ref, _, _ = quadprog_ref(P, q, G, h, lb, ub)
    assert tr.ndim == 2 and tr.shape[1] == 52 and np.allclose(tr[-1, :12], x_ref, atol=1e-5)
    res = solve_pdnn(P, q, G, h, lb, ub, record_trajectory=True)  # polish on
    assert res.solved and np.allclose(res.trajectory[-1, :12], res.x)


def test_plain_network_converges_and_polish_only_shortens():
    rng = np.random.default_rng(34)
    for _ in range(20):
        P, q, G, h, lb, ub = random_qp(rng, 4, 8)
        # a residual of 1e-6 can still leave an objective gap of |y|·1e-6: ask for 1e-9
        plain = solve_pdnn(P, q, G, h, lb, ub, polish=False, max_iter=200000, tol=1e-9)
        fast = solve_pdnn(P, q, G, h, lb, ub, tol=1e-9)
        _, j_ref, _ = quadprog_ref(P, q, G, h, lb, ub)
        assert plain.solved and fast.solved and fast.iterations <= plain.iterations
        assert abs(plain.objective - j_ref) <= 1e-6 * (1 + abs(j_ref))


def test_cut_off_network_reports_max_iter():
    rng = np.random.default_rng(35)
    for _ in range(5):
        P, q, G, h, lb, ub = mpc_qp(rng, q_scale=30.0, bound_scale=0.3)
        res = solve_pdnn(P, q, G, h, lb, ub, max_iter=1)
        assert res.status is QPStatus.MAX_ITER
        r = kkt_residual(P, q, G, h, lb, ub, res.x, res.y, res.y_lb, res.y_ub)
        assert r > TOL and res.residual == pytest.approx(r, rel=1e-6)


def test_warm_start_and_exact_start():
    rng = np.random.default_rng(36)
    P, q0, G, h, lb, ub = mpc_qp(rng, q_scale=10.0)
    s = PrimalDualNetworkSolver(12, 40)
    s.setup(P, q0, G, h, lb, ub)
    first = s.solve()
    n_warm = n_cold = 0
    for _ in range(10):
        q = q0 * (1.0 + 1e-3 * rng.standard_normal(12))
        s.update(q=q)
        rw = s.solve()
        s.reset()
        rc = s.solve()
        assert rw.solved and rc.solved
        n_warm, n_cold = n_warm + rw.iterations, n_cold + rc.iterations
    assert first.solved and n_warm < 0.5 * n_cold
    # started at the exact solution (no bounds, so y0 holds all multipliers): 0 steps
    P, q, G, h, _, _ = random_qp(rng, 6, 15, bounds=False)
    x_ref, _, y_ref = quadprog_ref(P, q, G, h, np.full(6, -np.inf), np.full(6, np.inf))
    res = solve_qp(P, q, G, h, solver="pdnn", x0=x_ref, y0=y_ref)
    assert res.solved and res.iterations == 0


def test_invalid_parameters_and_shapes():
    with pytest.raises(ValueError, match="gamma"):
        PrimalDualNetworkSolver(3, 2, gamma=2.5)
    s = PrimalDualNetworkSolver(3, 2)
    s.setup(np.eye(3), np.ones(3), np.ones((2, 3)), np.ones(2))
    with pytest.raises(ValueError, match=r"x0 must have shape \(n,\) = \(3,\)"):
        s.solve(x0=np.ones(2))
    with pytest.raises(ValueError, match=r"q must have shape \(n,\) = \(3,\)"):
        s.update(q=np.ones(4))
    assert s.solve().solved
