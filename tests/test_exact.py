"""The exact reference backends ("exact" = daqp, "osqp") and the solver-object API
shared by every backend (make_solver / setup / update / solve, swarm.qp.solvers.solve_qp)."""

from __future__ import annotations

import numpy as np
import pytest
import quadprog

from swarm.qp.backends import DaqpSolver, solve_daqp, solve_osqp
from swarm.qp.problem import QPStatus, kkt_residual, mpc_qp, random_qp
from swarm.qp.solvers import SOLVER_NAMES, make_solver, solve_qp


def quadprog_ref(P, q, G, h, lb, ub):
    n = q.size
    fu, fl = np.isfinite(ub), np.isfinite(lb)
    A = np.vstack([G, np.eye(n)[fu], -np.eye(n)[fl]])
    b = np.concatenate([h, ub[fu], -lb[fl]])
    x = quadprog.solve_qp(P, -q, -A.T, -b, 0)[0]
    return x, float(0.5 * x @ P @ x + q @ x)


@pytest.mark.parametrize("solve", [solve_daqp, solve_osqp], ids=["daqp", "osqp"])
def test_exact_backends_match_quadprog(solve):
    rng = np.random.default_rng(40)
    for k in range(60):
        qp = random_qp(rng, 8, 20, cond=1e2) if k % 2 else mpc_qp(rng, q_scale=20.0)
        res = solve(*qp)
        _, j_ref = quadprog_ref(*qp)
        assert res.status is QPStatus.SOLVED
        assert kkt_residual(*qp, res.x, res.y, res.y_lb, res.y_ub) <= 1e-6
        assert abs(res.objective - j_ref) <= 1e-6 * (1.0 + abs(j_ref))


@pytest.mark.parametrize("name", ["exact", "osqp"])
def test_exact_lifecycle_update_and_warm_start(name):
    rng = np.random.default_rng(41)
    P, q, G, h, lb, ub = mpc_qp(rng, q_scale=15.0)
    s = make_solver(name, 12, 40)
    s.setup(P, q, G, h, lb, ub)
    prev = s.solve()
    for k in range(8):
        P2, q2, _, h2, _, _ = mpc_qp(rng, q_scale=15.0, v_r=12.0 + k)
        s.update(P=P2, q=q2, h=h2)
        res = s.solve(y0=prev.y)
        _, j_ref = quadprog_ref(P2, q2, G, h2, lb, ub)
        assert res.solved and abs(res.objective - j_ref) <= 1e-6 * (1 + abs(j_ref))
        prev = res


def test_infeasible_qp_is_reported():
    P, q = np.eye(2), np.ones(2)
    G, h = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([-1.0, -1.0])
    assert solve_daqp(P, q, G, h).status is QPStatus.PRIMAL_INFEASIBLE
    assert solve_osqp(P, q, G, h).status is QPStatus.PRIMAL_INFEASIBLE


def test_exact_certifies_its_answer():
    # a daqp "optimal" looser than tol must not come back SOLVED
    rng = np.random.default_rng(42)
    seen = set()
    for _ in range(10):
        qp = mpc_qp(rng, q_scale=30.0, bound_scale=0.3)  # multipliers ~1e3: round-off ~1e-12
        s = DaqpSolver(12, 40, tol=1e-13)
        s.setup(*qp)
        out = s.solve()
        assert (out.status is QPStatus.SOLVED) == (out.residual <= 1e-13)
        assert out.status in (QPStatus.SOLVED, QPStatus.NUMERICAL_ERROR)
        seen.add(out.status)
    assert QPStatus.NUMERICAL_ERROR in seen


@pytest.mark.parametrize("name", SOLVER_NAMES)
def test_every_backend_same_answer_and_api(name):
    rng = np.random.default_rng(43)
    P, q, G, h, lb, ub = mpc_qp(rng, q_scale=20.0, bound_scale=0.5)
    _, j_ref = quadprog_ref(P, q, G, h, lb, ub)
    res = solve_qp(P, q, G, h, lb, ub, solver=name, max_iter=50000)
    assert res.solved and abs(res.objective - j_ref) <= 1e-6 * (1 + abs(j_ref))
    assert res.x.shape == (12,) and res.y.shape == (40,) and res.y_lb.shape == (12,)
    assert res.solve_time_s > 0 and res.iterations >= 0
    s = make_solver(name, 12, 40)
    with pytest.raises(RuntimeError):
        s.solve()
    with pytest.raises(ValueError, match=r"q must have shape \(n,\)"):
        s.setup(P, q[:4], G, h, lb, ub)
    s.setup(P, q, G, h, lb, ub)
    with pytest.raises(ValueError, match=r"h must have shape \(m,\) = \(40,\)"):
        s.update(h=np.ones(7))
    with pytest.raises(ValueError, match=r"y0 must have shape \(m,\) = \(40,\)"):
        s.solve(y0=np.ones(3))
