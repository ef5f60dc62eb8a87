"""Degenerate QP data: numerically zero rows, round-off crossings, tiny / duplicated rows.

A feasible QP reported PRIMAL_INFEASIBLE is a wrong answer. Every presolve test is
tol-scaled (swarm.qp.problem.feas_threshold), so an all-zero row of G with h_r = −1e-16
(round-off for 0) is satisfied and dropped, while h_r = −1e-3 proves infeasibility.
References come from daqp called directly (not through swarm's adapter) on the QP without
the degenerate rows, never from the code under test.
"""

from __future__ import annotations

import daqp
import numpy as np
import pytest

from swarm.qp.problem import QPStatus, kkt_residual, mpc_qp, objective
from swarm.qp.solvers import SOLVER_NAMES, make_solver, solve_qp

TOL = 1e-6


def daqp_reference(P, q, G, h, lb, ub):
    """x of raw daqp (its own Model, our adapter bypassed); asserts daqp's optimality."""
    n = q.size
    bu = np.concatenate([ub, h])
    bl = np.concatenate([lb, np.full(h.size, -np.inf)])
    model = daqp.Model()
    flag, _ = model.setup(np.array(P), np.array(q), np.array(G), bu, bl)
    assert flag >= 0, flag
    model.settings = {"primal_tol": 1e-9}
    x, _f, flag, _info = model.solve()
    assert flag in (1, 2), flag
    x = np.asarray(x, dtype=float)
    assert x.shape == (n,)
    return x


def with_zero_row(G, h, at, value):
    n = G.shape[1]
    return np.insert(G, at, np.zeros(n), axis=0), np.insert(h, at, value)


@pytest.fixture(scope="module")
def mpc():
    # q_scale 40: several rows of the §5 MPC QP are active at the optimum
    return mpc_qp(np.random.default_rng(7), q_scale=40.0)


@pytest.mark.parametrize("name", SOLVER_NAMES)
@pytest.mark.parametrize("hz", [-1e-16, 1e-16, -2.8e-17])
def test_zero_row_with_round_off_h_is_solved(name, hz, mpc):
    P, q, G, h, lb, ub = mpc
    x_ref = daqp_reference(P, q, G, h, lb, ub)
    active = int(np.sum(G @ x_ref >= h - 1e-7))
    assert active >= 2  # the reference really is constrained
    G2, h2 = with_zero_row(G, h, 5, hz)
    res = solve_qp(P, q, G2, h2, lb, ub, solver=name, tol=TOL)
    assert res.status is QPStatus.SOLVED, (name, res.status, res.iterations)
    assert kkt_residual(P, q, G2, h2, lb, ub, res.x, res.y, res.y_lb, res.y_ub) <= TOL
    np.testing.assert_allclose(res.x, x_ref, atol=1e-5, rtol=0)
    assert abs(res.y[5]) <= TOL  # the dropped row carries no multiplier


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_zero_row_with_negative_h_is_infeasible(name, mpc):
    P, q, G, h, lb, ub = mpc
    G2, h2 = with_zero_row(G, h, 5, -1e-3)  # 0ᵀx <= −1e-3: no x, closed form
    res = solve_qp(P, q, G2, h2, lb, ub, solver=name, tol=TOL)
    assert res.status is QPStatus.PRIMAL_INFEASIBLE, (name, res.status)


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_unconstrained_zero_rows(name):
    # closed form: x = −P⁻¹q; the only rows are zero rows with round-off right-hand sides
    rng = np.random.default_rng(3)
    a = rng.standard_normal((5, 5))
    P = a @ a.T + 5 * np.eye(5)
    q = rng.standard_normal(5)
    G = np.zeros((3, 5))
    h = np.array([-3e-17, 0.0, 2e-16])
    res = solve_qp(P, q, G, h, solver=name, tol=TOL)
    assert res.status is QPStatus.SOLVED, (name, res.status)
    np.testing.assert_allclose(res.x, -np.linalg.solve(P, q), atol=1e-6)
    h[1] = -1e-2
    assert solve_qp(P, q, G, h, solver=name, tol=TOL).status is QPStatus.PRIMAL_INFEASIBLE


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_bounds_crossing_by_round_off(name, mpc):
    P, q, G, h, lb, ub = mpc
    n = q.size
    lb, ub = lb.copy(), ub.copy()
    i = 2  # fix ΔU_2 at 0.3 (an active "bound pair")
    lb[i] = ub[i] = 0.3
    x_ref = daqp_reference(P, q, G, h, lb, ub)
    lb2 = lb.copy()
    lb2[i] = np.nextafter(np.nextafter(0.3, 1.0), 1.0)  # lb > ub by 2 ulp
    res = solve_qp(P, q, G, h, lb2, ub, solver=name, tol=TOL)
    assert res.status is QPStatus.SOLVED, (name, res.status)
    assert kkt_residual(P, q, G, h, lb2, ub, res.x, res.y, res.y_lb, res.y_ub) <= TOL
    np.testing.assert_allclose(res.x, x_ref, atol=1e-5, rtol=0)
    lb2[i] = 0.3 + 1e-3
    res = solve_qp(P, q, G, h, lb2, ub, solver=name, tol=TOL)
    assert res.status is QPStatus.PRIMAL_INFEASIBLE, (name, res.status)
    assert n == q.size


@pytest.mark.parametrize("name", ["dnn", "pdnn", "exact"])
def test_opposite_rows_crossing_by_round_off(name, mpc):
    # g x <= c and −g x <= −c − 1e-16: an equality that crosses by round-off. Without a
    # tol term the dual network's Farkas test "proves" it infeasible (Dₙᵀv = 0).
    P, q, G, h, lb, ub = mpc
    g = G[0].copy()
    c = 0.2
    G2 = np.vstack([G, g, -g])
    h2 = np.concatenate([h, [c, -c - 1e-16]])
    x_ref = daqp_reference(P, q, np.vstack([G, g, -g]), np.concatenate([h, [c, -c]]), lb, ub)
    res = solve_qp(P, q, G2, h2, lb, ub, solver=name, tol=TOL)
    assert res.status is QPStatus.SOLVED, (name, res.status, res.iterations)
    np.testing.assert_allclose(res.x, x_ref, atol=1e-5, rtol=0)


# ---------------------------------------------------------------------------------------
# Property test: planted feasible point, planted degenerate rows
# ---------------------------------------------------------------------------------------


def planted_qp(rng):
    """(planted QP, base QP): feasible by construction at x_f; the planted QP adds
    zero rows (h = ±round-off), rows of norm 1e-20 (numerically zero), duplicated rows,
    rows scaled by 1e-12 and bounds crossing by 1 ulp. The base QP is the same problem
    without the numerically zero rows (their violation is <= 1e-20 |x|, far below tol),
    written plainly (no duplicates, no scaling, lb = ub instead of the crossing)."""
    n = int(rng.integers(3, 13))
    m = int(rng.integers(2, 16))
    a = rng.standard_normal((n, n))
    P = a @ a.T + 0.5 * np.eye(n)
    xf = rng.standard_normal(n)
    q = 10.0 * rng.standard_normal(n)
    G = rng.standard_normal((m, n))
    slack = rng.uniform(0.0, 0.5, m) * (rng.uniform(size=m) < 0.7)  # some active at x_f
    h = G @ xf + slack
    lb = np.where(rng.uniform(size=n) < 0.3, xf - rng.uniform(0.0, 1.0, n), -np.inf)
    ub = np.where(rng.uniform(size=n) < 0.3, xf + rng.uniform(0.0, 1.0, n), np.inf)
    base = (P, q, G.copy(), h.copy(), lb.copy(), ub.copy())
    rows, rhs = [G], [h]
    scale = float(np.max(np.abs(h), initial=1.0))
    for _ in range(int(rng.integers(1, 4))):  # zero rows, h = round-off of either sign
        rows.append(np.zeros((1, n)))
        rhs.append(np.array([rng.uniform(-3.0, 3.0) * 1e-16 * scale]))
    if rng.uniform() < 0.5:  # numerically zero: norm 1e-20, satisfied at x_f
        g = 1e-20 * rng.standard_normal(n)
        rows.append(g[None, :])
        rhs.append(np.array([g @ xf + 1e-21 * rng.uniform()]))
    for r in rng.choice(m, size=min(m, 2), replace=False):  # duplicates
        rows.append(G[r][None, :])
        rhs.append(h[r : r + 1])
    if rng.uniform() < 0.5:  # a row and its h scaled by 1e-12 (same constraint)
        r = int(rng.integers(m))
        rows.append(1e-12 * G[r][None, :])
        rhs.append(1e-12 * h[r : r + 1])
    lb2, ub2 = lb.copy(), ub.copy()
    P2, q2 = P.copy(), q.copy()
    if rng.uniform() < 0.3:  # a variable fixed at x_f, its bounds crossing by 1 ulp
        i = int(rng.integers(n))
        lb[i] = ub[i] = xf[i]
        base = (P, q, base[2], base[3], lb.copy(), ub.copy())
        ub2[i] = xf[i]
        lb2[i] = np.nextafter(xf[i], np.inf)
    G2 = np.vstack(rows)
    h2 = np.concatenate(rhs)
    perm = rng.permutation(G2.shape[0])
    return (P2, q2, G2[perm], h2[perm], lb2, ub2), base


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_planted_degenerate_qps_never_infeasible(name):
    rng = np.random.default_rng(20261220)
    n_cases = 300 if name in ("dnn", "exact") else 120
    solved = 0
    for case in range(n_cases):
        (P, q, G, h, lb, ub), base = planted_qp(rng)
        res = solve_qp(P, q, G, h, lb, ub, solver=name, tol=TOL)
        assert res.status is not QPStatus.PRIMAL_INFEASIBLE, (name, case)
        if res.status is not QPStatus.SOLVED:
            continue
        solved += 1
        kkt = kkt_residual(P, q, G, h, lb, ub, res.x, res.y, res.y_lb, res.y_ub)
        assert kkt <= TOL, (name, case, kkt)
        x_ref = daqp_reference(*base)
        f_ref = objective(base[0], base[1], x_ref)
        assert abs(res.objective - f_ref) <= 1e-6 * max(1.0, abs(f_ref)), (name, case)
    # uncertified answers are allowed (MAX_ITER), wrong ones are not; but they stay rare
    assert solved >= 0.95 * n_cases, (name, solved, n_cases)


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_lifecycle_update_in_and_out_of_infeasibility(name, mpc):
    # setup/update/solve: the zero row's h and a bound crossing change per tick; the
    # zero-row classification is made at setup (G is fixed), the tests at every solve.
    P, q, G, h, lb, ub = mpc
    x_ref = daqp_reference(P, q, G, h, lb, ub)
    G2, h_bad = with_zero_row(G, h, 0, -1e-3)
    s = make_solver(name, q.size, G2.shape[0], tol=TOL)
    s.setup(P, q, G2, h_bad, lb, ub)
    assert s.solve().status is QPStatus.PRIMAL_INFEASIBLE
    h_ok = h_bad.copy()
    h_ok[0] = -1e-16
    s.update(h=h_ok)
    res = s.solve()
    assert res.status is QPStatus.SOLVED, (name, res.status)
    np.testing.assert_allclose(res.x, x_ref, atol=1e-5, rtol=0)
    ub2 = ub.copy()
    ub2[-1] = np.nextafter(lb[-1], -np.inf)  # ε in [0, −1 ulp]: crossing by round-off
    s.update(ub=ub2)
    res = s.solve()
    assert res.status is QPStatus.SOLVED, (name, res.status)
    assert kkt_residual(P, q, G2, h_ok, lb, ub2, res.x, res.y, res.y_lb, res.y_ub) <= TOL
    ub2[-1] = -1e-3
    s.update(ub=ub2)
    assert s.solve().status is QPStatus.PRIMAL_INFEASIBLE
    s.update(h=h_bad, ub=ub)
    assert s.solve().status is QPStatus.PRIMAL_INFEASIBLE
    s.update(h=h_ok)
    res = s.solve()
    assert res.status is QPStatus.SOLVED, (name, res.status)
    np.testing.assert_allclose(res.x, x_ref, atol=1e-5, rtol=0)


@pytest.mark.parametrize("name", ["dnn", "pdnn", "exact"])
def test_indefinite_p_is_invalid_not_a_crash(name):
    # daqp's setup fails on it (flag −5); the adapter used to raise at solve()
    P = np.diag([1.0, -1.0])
    res = solve_qp(P, np.ones(2), np.eye(2), np.ones(2), solver=name)
    assert res.status is QPStatus.INVALID_INPUT


# ---------------------------------------------------------------------------------------
# Equality rows A x = b (eliminated by swarm.qp.solvers.EqualityQPSolver)
# ---------------------------------------------------------------------------------------


def osqp_reference(P, q, G, h, lb, ub, A, b):
    """(x, objective) of raw OSQP (not swarm's adapter), eps 1e-10 with polishing; the
    equality rows are l = u rows. Asserts OSQP's 'solved'."""
    import osqp
    from scipy import sparse

    n = q.size
    C = sparse.csc_matrix(np.vstack([G, A, np.eye(n)]))
    lo = np.concatenate([np.full(h.size, -np.inf), b, lb])
    hi = np.concatenate([h, b, ub])
    prob = osqp.OSQP()
    prob.setup(sparse.csc_matrix(np.triu(P)), q, C, lo, hi, eps_abs=1e-10, eps_rel=1e-10,
               polishing=True, verbose=False, max_iter=400000)  # fmt: skip
    r = prob.solve(raise_error=False)
    assert r.info.status_val in (1, 2), r.info.status
    return np.asarray(r.x, dtype=float), objective(P, q, np.asarray(r.x, dtype=float))


def planted_eq_qp(rng):
    """Feasible by construction at x_f: A x_f = b (A possibly rank-deficient: a repeated
    row), G x_f <= h with some rows active at x_f, bounds around x_f."""
    n = int(rng.integers(3, 11))
    p = int(rng.integers(1, n))
    m = int(rng.integers(0, 12))
    a = rng.standard_normal((n, n))
    P = a @ a.T + 0.5 * np.eye(n)
    xf = rng.standard_normal(n)
    q = 10.0 * rng.standard_normal(n)
    A = rng.standard_normal((p, n))
    if p >= 2 and rng.uniform() < 0.2:
        A[-1] = 2.0 * A[0]  # rank-deficient, consistent
    b = A @ xf
    G = rng.standard_normal((m, n))
    h = G @ xf + rng.uniform(0.0, 0.5, m) * (rng.uniform(size=m) < 0.6)
    lb = np.where(rng.uniform(size=n) < 0.3, xf - rng.uniform(0.0, 1.0, n), -np.inf)
    ub = np.where(rng.uniform(size=n) < 0.3, xf + rng.uniform(0.0, 1.0, n), np.inf)
    return P, q, G, h, lb, ub, A, b


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_equality_rows_match_osqp(name):
    rng = np.random.default_rng(515)
    n_cases = 500
    solved = 0
    for case in range(n_cases):
        P, q, G, h, lb, ub, A, b = planted_eq_qp(rng)
        res = solve_qp(P, q, G, h, lb, ub, A=A, b=b, solver=name, tol=TOL)
        assert res.status is not QPStatus.PRIMAL_INFEASIBLE, (name, case)
        if res.status is not QPStatus.SOLVED:
            continue
        solved += 1
        kkt = kkt_residual(P, q, G, h, lb, ub, res.x, res.y, res.y_lb, res.y_ub, A=A, b=b,
                           y_eq=res.y_eq)  # fmt: skip
        assert kkt <= TOL, (name, case, kkt)
        x_ref, f_ref = osqp_reference(P, q, G, h, lb, ub, A, b)
        # A KKT residual <= tol leaves an objective gap of at most ~tol times the sizes of
        # the conjugate quantities (each residual multiplies one of them), and
        # ½‖x − x*‖²_P <= that gap (strong convexity).
        gap = 2.0 * TOL * (1.0 + sum(np.abs(v).sum() for v in (
            res.x, x_ref, res.y, res.y_lb, res.y_ub, res.y_eq)))  # fmt: skip
        assert abs(res.objective - f_ref) <= 1e-9 * max(1.0, abs(f_ref)) + gap, (name, case)
        dx = res.x - x_ref
        assert 0.5 * dx @ P @ dx <= gap + 1e-12, (name, case)
    assert solved >= (0.99 if name in ("dnn", "exact", "osqp") else 0.8) * n_cases, (
        name, solved)  # fmt: skip


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_equality_lifecycle_and_edge_cases(name):
    rng = np.random.default_rng(11)
    P, q, G, h, lb, ub, A, b = planted_eq_qp(rng)
    s = make_solver(name, q.size, h.size, p_eq=A.shape[0], tol=TOL)
    s.setup(P, q, G, h, lb, ub, A=A, b=b)
    for _ in range(3):  # per tick: new q and b (a feasible point moves: b = A x_f')
        res = s.solve()
        assert res.status is QPStatus.SOLVED, (name, res.status)
        x_ref, _ = osqp_reference(P, q, G, h, lb, ub, A, b)
        np.testing.assert_allclose(res.x, x_ref, atol=1e-3)
        assert kkt_residual(P, q, G, h, lb, ub, res.x, res.y, res.y_lb, res.y_ub, A=A, b=b,
                            y_eq=res.y_eq) <= TOL  # fmt: skip
        q = q + rng.standard_normal(q.size)
        shift = 1e-2 * rng.standard_normal(q.size)
        b = b + A @ shift
        h = h + np.abs(G) @ np.abs(shift)  # keeps x_f + shift feasible
        lb, ub = lb - np.abs(shift), ub + np.abs(shift)
        s.update(q=q, b=b, h=h, lb=lb, ub=ub)
    # inconsistent equalities (closed form: a x = 1 and a x = 2)
    a = np.ones((2, 3))
    res = solve_qp(np.eye(3), np.zeros(3), A=a, b=np.array([1.0, 2.0]), solver=name)
    assert res.status is QPStatus.PRIMAL_INFEASIBLE
    # A fixes x (closed form x = A⁻¹b); a G row then decides feasibility
    a = np.array([[2.0, 0.0], [1.0, 1.0]])
    res = solve_qp(np.eye(2), np.ones(2), np.array([[1.0, 0.0]]), np.array([1.0]), A=a,
                   b=np.array([1.0, 3.0]), solver=name)  # fmt: skip
    assert res.status is QPStatus.SOLVED
    np.testing.assert_allclose(res.x, [0.5, 2.5], atol=1e-9)
    res = solve_qp(np.eye(2), np.ones(2), np.array([[1.0, 0.0]]), np.array([0.1]), A=a,
                   b=np.array([1.0, 3.0]), solver=name)  # fmt: skip
    assert res.status is QPStatus.PRIMAL_INFEASIBLE
