"""The fast dual network (maths §6b, solver "dnn"): accuracy against quadprog and OSQP,
planted solutions, honesty of the status, validation, warm start, lifecycle."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from swarm.qp.dual import DualNetworkSolver
from swarm.qp.problem import QPStatus, kkt_residual, mpc_qp, random_qp
from swarm.qp.solvers import make_solver, solve_qp

TOL = 1e-6


def quadprog_ref(P, q, G, h, lb, ub):
    """Independent reference (Goldfarb-Idnani): x*, J*; bounds as extra rows."""
    n = q.size
    fu, fl = np.isfinite(ub), np.isfinite(lb)
    A = np.vstack([G, np.eye(n)[fu], -np.eye(n)[fl]])
    b = np.concatenate([h, ub[fu], -lb[fl]])
    x = quadprog.solve_qp(P, -q, -A.T, -b, 0)[0]
    return x, float(0.5 * x @ P @ x + q @ x)


# family name -> (QP generator, count); 600 QPs in all, seeded
FAMILIES = {
    "random 3x5": (lambda r: random_qp(r, 3, 5), 100),
    "random 8x20": (lambda r: random_qp(r, 8, 20, cond=1e2), 100),
    "random 8x20 tight, large q": (
        lambda r: random_qp(r, 8, 20, cond=1e2, tight=0.3, q_scale=30.0),
        100,
    ),
    "random 12x40": (lambda r: random_qp(r, 12, 40, cond=1e2, q_scale=10.0), 100),
    "MPC 12x40": (lambda r: mpc_qp(r, q_scale=10.0), 100),
    "MPC 12x40 tight bounds, many active": (
        lambda r: mpc_qp(r, q_scale=30.0, bound_scale=0.3),
        100,
    ),
}


def n_active(res) -> int:
    return int(np.sum(res.y > 0) + np.sum(res.y_lb > 0) + np.sum(res.y_ub > 0))


@pytest.mark.parametrize("family", list(FAMILIES))
def test_dnn_matches_quadprog_on_random_qps(family):
    make, count = FAMILIES[family]
    rng = np.random.default_rng(10 + list(FAMILIES).index(family))
    actives = []
    for _ in range(count):
        P, q, G, h, lb, ub = make(rng)
        res = solve_qp(P, q, G, h, lb, ub, solver="dnn", tol=TOL, max_iter=20000)
        _, j_ref = quadprog_ref(P, q, G, h, lb, ub)
        assert res.status is QPStatus.SOLVED
        # the certificate, recomputed from the returned point (not the solver's number)
        r = kkt_residual(P, q, G, h, lb, ub, res.x, res.y, res.y_lb, res.y_ub)
        assert r <= TOL and res.residual == pytest.approx(r, rel=1e-6, abs=1e-9)
        assert abs(res.objective - j_ref) <= 1e-6 * (1.0 + abs(j_ref))
        assert np.all(res.y >= 0) and np.all(res.y_lb >= 0) and np.all(res.y_ub >= 0)
        actives.append(n_active(res))
    if "many active" in family:
        assert np.mean(actives) >= 8  # the family really is constrained


def test_dnn_matches_osqp_tight_on_mpc_qps():
    from swarm.qp.backends import solve_osqp

    rng = np.random.default_rng(7)
    for _ in range(20):
        P, q, G, h, lb, ub = mpc_qp(rng, q_scale=20.0, bound_scale=0.5)
        res = solve_qp(P, q, G, h, lb, ub)
        ref = solve_osqp(P, q, G, h, lb, ub)
        assert res.solved and ref.solved
        assert abs(res.objective - ref.objective) <= 1e-6 * (1.0 + abs(ref.objective))


def planted_qp(rng, n, m, k_rows, k_lb, k_ub):
    """A QP whose solution and multipliers are chosen first (KKT holds by construction)."""
    u, _ = np.linalg.qr(rng.standard_normal((n, n)))
    P = (u * np.logspace(0, 2, n)) @ u.T
    P = 0.5 * (P + P.T)
    x = rng.standard_normal(n)
    G = rng.standard_normal((m, n))
    y = np.zeros(m)
    rows = rng.choice(m, k_rows, replace=False)
    y[rows] = rng.uniform(0.5, 2.0, k_rows)
    slack = rng.uniform(0.1, 1.0, m)
    slack[rows] = 0.0
    h = G @ x + slack
    lb, ub = np.full(n, -np.inf), np.full(n, np.inf)
    ylb, yub = np.zeros(n), np.zeros(n)
    var = rng.permutation(n)
    at_lb, at_ub, free = var[:k_lb], var[k_lb : k_lb + k_ub], var[k_lb + k_ub :]
    lb[at_lb], ylb[at_lb] = x[at_lb], rng.uniform(0.5, 2.0, k_lb)
    ub[at_ub], yub[at_ub] = x[at_ub], rng.uniform(0.5, 2.0, k_ub)
    lb[free[::2]] = x[free[::2]] - rng.uniform(0.1, 1.0, free[::2].size)
    ub[free[1::2]] = x[free[1::2]] + rng.uniform(0.1, 1.0, free[1::2].size)
    q = -(P @ x + G.T @ y - ylb + yub)
    return (P, q, G, h, lb, ub), (x, y, ylb, yub)


@pytest.mark.parametrize(("k_rows", "k_lb", "k_ub"), [(0, 0, 0), (3, 0, 0), (4, 2, 2), (8, 1, 1)])
def test_dnn_recovers_planted_solution(k_rows, k_lb, k_ub):
    rng = np.random.default_rng(100 + k_rows)
    for _ in range(10):
        qp, (x, y, ylb, yub) = planted_qp(rng, 10, 25, k_rows, k_lb, k_ub)
        res = solve_qp(*qp, tol=1e-9, max_iter=20000)
        assert res.status is QPStatus.SOLVED
        assert np.allclose(res.x, x, atol=1e-7)
        assert np.allclose(res.y, y, atol=1e-6)
        assert np.allclose(res.y_lb, ylb, atol=1e-6) and np.allclose(res.y_ub, yub, atol=1e-6)


def test_unconstrained_optimum_is_the_mu_zero_shortcut():
    rng = np.random.default_rng(2)
    P, _, G, h, lb, ub = mpc_qp(rng)
    q = 1e-3 * rng.standard_normal(12)  # tiny gradient: ΔU ≈ 0 is far from every row
    q[10:] = -1e-3  # ε = 1e-4 lies inside its box (0, 1)
    res = solve_qp(P, q, G, h, lb, ub)
    assert res.solved and res.iterations == 0
    assert np.allclose(res.x, np.linalg.solve(P, -q), atol=1e-12)
    assert np.all(res.y == 0)


def test_cut_off_network_reports_max_iter_not_solved():
    rng = np.random.default_rng(3)
    for _ in range(10):
        P, q, G, h, lb, ub = mpc_qp(rng, q_scale=30.0, bound_scale=0.3)
        res = solve_qp(P, q, G, h, lb, ub, max_iter=1)
        assert res.status is QPStatus.MAX_ITER
        r = kkt_residual(P, q, G, h, lb, ub, res.x, res.y, res.y_lb, res.y_ub)
        assert r > TOL and res.residual == pytest.approx(r, rel=1e-6)
        x_ref, _ = quadprog_ref(P, q, G, h, lb, ub)
        assert np.max(np.abs(res.x - x_ref)) > 1e-6  # it really is not the answer


def test_infeasible_and_invalid_values_are_statuses():
    P, q = np.eye(2), np.ones(2)
    G = np.array([[1.0, 0.0], [-1.0, 0.0]])
    res = solve_qp(P, q, G, np.array([-1.0, -1.0]))  # x0 <= -1 and x0 >= 1
    assert res.status is QPStatus.PRIMAL_INFEASIBLE
    res = solve_qp(P, q, lb=np.array([1.0, 0.0]), ub=np.array([0.0, 1.0]))
    assert res.status is QPStatus.PRIMAL_INFEASIBLE
    assert solve_qp(P, np.array([np.nan, 1.0])).status is QPStatus.INVALID_INPUT
    assert solve_qp(-np.eye(2), q).status is QPStatus.INVALID_INPUT  # not SPD
    assert solve_qp(np.array([[1.0, 0.5], [0.0, 1.0]]), q).status is QPStatus.INVALID_INPUT
    res = solve_qp(P, q, np.zeros((1, 2)), np.array([-1.0]))  # 0 <= -1
    assert res.status is QPStatus.PRIMAL_INFEASIBLE


def test_bad_shapes_raise_value_error_naming_the_argument():
    P, q, G, h, lb, ub = mpc_qp(np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"q must have shape \(n,\) = \(12,\)"):
        solve_qp(P, q[:5], G, h, lb, ub)
    s = make_solver("dnn", 12, 40)
    with pytest.raises(ValueError, match=r"G must have shape \(m, n\) = \(40, 12\)"):
        s.setup(P, q, G[:30], h[:30], lb, ub)
    s.setup(P, q, G, h, lb, ub)
    with pytest.raises(ValueError, match=r"h must have shape \(m,\) = \(40,\)"):
        s.update(h=h[:3])
    with pytest.raises(ValueError, match=r"P must have shape \(n, n\) = \(12, 12\)"):
        s.update(P=P[:3, :3])
    with pytest.raises(ValueError, match=r"y0 must have shape \(m,\) = \(40,\)"):
        s.solve(y0=np.zeros(3))
    with pytest.raises(ValueError, match="solver must be one of"):
        make_solver("nope", 12, 40)
    with pytest.raises(RuntimeError, match="setup"):
        make_solver("dnn", 12, 40).solve()


def test_warm_start_reduces_sweeps():
    rng = np.random.default_rng(5)
    P, q0, G, h, lb, ub = mpc_qp(rng, q_scale=20.0, bound_scale=0.5)
    warm, cold = make_solver("dnn", 12, 40), make_solver("dnn", 12, 40)
    warm.setup(P, q0, G, h, lb, ub)
    cold.setup(P, q0, G, h, lb, ub)
    prev = warm.solve()
    n_warm = n_cold = n_y0 = 0
    for _ in range(20):
        q = q0 * (1.0 + 1e-3 * rng.standard_normal(12))  # the next tick: a nearby QP
        warm.update(q=q)
        cold.update(q=q)
        cold.reset()
        rw, rc = warm.solve(), cold.solve()
        cold.reset()
        ry = cold.solve(y0=prev.y)  # the controller's path: explicit row multipliers
        assert rw.solved and rc.solved and ry.solved
        assert abs(rw.objective - rc.objective) <= 1e-9 * (1 + abs(rc.objective))
        n_warm, n_cold, n_y0 = n_warm + rw.iterations, n_cold + rc.iterations, n_y0 + ry.iterations
        prev = rw
    assert n_warm < 0.5 * n_cold and n_y0 < 0.5 * n_cold


def test_lifecycle_updates_match_fresh_solves():
    rng = np.random.default_rng(6)
    s = DualNetworkSolver(12, 40)
    P, q, G, h, lb, ub = mpc_qp(rng, q_scale=15.0)
    s.setup(P, q, G, h, lb, ub)
    s.solve()
    for k in range(10):
        P2, q2, _, h2, _, _ = mpc_qp(rng, q_scale=15.0, v_r=10.0 + k, omega_r=0.01 * k)
        lb2, ub2 = lb.copy(), ub.copy()
        if k % 2:  # bounds whose finiteness changes rebuild the rows
            lb2[0], ub2[1] = -0.5, 0.5
        s.update(P=P2, q=q2, h=h2, lb=lb2, ub=ub2)
        res = s.solve()
        _, j_ref = quadprog_ref(P2, q2, G, h2, lb2, ub2)
        assert res.solved and abs(res.objective - j_ref) <= 1e-6 * (1 + abs(j_ref))


def test_problems_without_rows_or_bounds():
    rng = np.random.default_rng(8)
    P, q, *_ = random_qp(rng, 6, 1)
    res = solve_qp(P, q)
    assert res.solved and np.allclose(res.x, np.linalg.solve(P, -q))
    res = solve_qp(P, q, lb=np.zeros(6), ub=np.full(6, 0.1))
    _, j_ref = quadprog_ref(P, q, np.zeros((0, 6)), np.zeros(0), np.zeros(6), np.full(6, 0.1))
    assert res.solved and abs(res.objective - j_ref) <= 1e-6 * (1 + abs(j_ref))


def test_workspace_layout_matches_the_kernel_views():
    from swarm.qp.workspace import FIELDS, K_INFO, make_workspace, views

    fw, iw, named = make_workspace(5, 7)
    kernel = views(fw, iw, 5, 7)
    assert len(kernel) == len(FIELDS) and [f[0] for f in FIELDS].index("info") == K_INFO
    for (name, _, _), arr in zip(FIELDS, kernel, strict=True):
        assert arr.shape == named[name].shape and np.shares_memory(arr, named[name])
        assert arr.ctypes.data == named[name].ctypes.data
