"""solver="auto": the size rule of swarm.qp.solvers.auto_backend, and that auto's results
are those of the backend it picks (it returns that backend's object)."""

from __future__ import annotations

import numpy as np
import pytest

from swarm.qp import SOLVER_CHOICES, SOLVER_NAMES, auto_backend, make_solver, solve_qp
from swarm.qp.backends import DaqpSolver
from swarm.qp.dual import DualNetworkSolver
from swarm.qp.problem import mpc_qp, random_qp
from swarm.qp.solvers import AUTO_DNN_MAX_M, AUTO_DNN_MAX_N


@pytest.mark.parametrize(
    ("n", "m", "backend"),
    [
        (1, 0, "dnn"),
        (5, 10, "dnn"),
        (12, 40, "dnn"),  # the paper's QPs (Nc = 5)
        (12, 48, "dnn"),
        (13, 40, "exact"),
        (12, 49, "exact"),
        (16, 32, "exact"),  # the sizes
        (24, 48, "exact"),
        (50, 100, "exact"),
        (200, 800, "exact"),
    ],
)
def test_auto_picks_by_size(n, m, backend):
    assert auto_backend(n, m) == backend
    cls = DualNetworkSolver if backend == "dnn" else DaqpSolver
    assert type(make_solver("auto", n, m)) is cls


def test_rule_constants_and_names():
    assert (AUTO_DNN_MAX_N, AUTO_DNN_MAX_M) == (12, 48)
    assert "auto" in SOLVER_CHOICES and "auto" not in SOLVER_NAMES
    assert set(SOLVER_NAMES) < set(SOLVER_CHOICES)
    with pytest.raises(ValueError, match="auto"):
        make_solver("fastest", 3, 2)


def _same(a, b):
    assert a.status is b.status and a.iterations == b.iterations
    for f in ("x", "y", "y_lb", "y_ub"):
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f
    assert a.residual == b.residual or (np.isnan(a.residual) and np.isnan(b.residual))


def _qps():
    rng = np.random.default_rng(7)
    out = [mpc_qp(rng, q_scale=30.0, bound_scale=0.3) for _ in range(5)]  # 12 × 40: dnn
    out += [random_qp(rng, 16, 32, tight=0.5) for _ in range(3)]  # exact
    out += [random_qp(rng, 50, 100, tight=0.5) for _ in range(2)]  # exact
    return out


@pytest.mark.parametrize("k", range(10))
def test_auto_result_equals_the_chosen_backend(k):
    P, q, G, h, lb, ub = _qps()[k]
    chosen = auto_backend(q.size, h.size)
    assert chosen == ("dnn" if q.size <= 12 else "exact")
    ra = solve_qp(P, q, G, h, lb, ub, solver="auto", tol=1e-6)
    rc = solve_qp(P, q, G, h, lb, ub, solver=chosen, tol=1e-6)
    assert ra.solved
    _same(ra, rc)


def test_auto_warm_lifecycle_equals_the_chosen_backend():
    """setup once, then update + solve(y0) per tick, as a controller calls it."""
    rng = np.random.default_rng(3)
    for n, m in ((12, 40), (16, 32)):
        qps = [random_qp(rng, n, m, tight=0.5) for _ in range(2)]
        P, _, G, _, lb, ub = qps[0]
        a = make_solver("auto", n, m, tol=1e-6)
        c = make_solver(auto_backend(n, m), n, m, tol=1e-6)
        y = None
        for t in range(6):
            q, h = qps[t % 2][1] * (1 + 0.1 * t), qps[t % 2][3]
            for s in (a, c):
                if t == 0:
                    s.setup(P, q, G, h, lb, ub)
                else:
                    s.update(q=q, h=h)
            ra, rc = a.solve(y0=y), c.solve(y0=y)
            _same(ra, rc)
            y = ra.y


@pytest.mark.parametrize(("n", "m", "p"), [(8, 10, 2), (20, 30, 2)])
def test_auto_with_equality_rows_picks_on_the_reduced_qp(n, m, p):
    """A x = b is eliminated first; auto picks on the reduced QP (n − p variables, the
    m rows and the 2n bound rows)."""
    rng = np.random.default_rng(11)
    P, q, G, h, lb, ub = random_qp(rng, n, m, tight=0.5)
    A = rng.standard_normal((p, n))
    b = A @ solve_qp(P, q, G, h, lb, ub, solver="exact").x
    chosen = auto_backend(n - p, m + 2 * n)
    assert chosen == ("dnn" if n == 8 else "exact")
    ra = solve_qp(P, q, G, h, lb, ub, solver="auto", A=A, b=b)
    rc = solve_qp(P, q, G, h, lb, ub, solver=chosen, A=A, b=b)
    assert ra.solved
    _same(ra, rc)
    assert np.array_equal(ra.y_eq, rc.y_eq)
