"""Shared QP types, validation, the KKT certificate and the test-problem generators.

References are hand calculations or numpy/quadprog, never the code under test.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import quadprog

from swarm.qp.problem import (
    QPResult,
    QPStatus,
    kkt_residual,
    kkt_residual_nb,
    make_result,
    mpc_qp,
    natural_residual,
    objective,
    random_qp,
    validate_qp,
)


def quadprog_solve(P, q, G, h, lb, ub):
    """Independent reference: quadprog (Goldfarb-Idnani), bounds as extra rows."""
    n = q.size
    fu, fl = np.isfinite(ub), np.isfinite(lb)
    A = np.vstack([G, np.eye(n)[fu], -np.eye(n)[fl]])
    b = np.concatenate([h, ub[fu], -lb[fl]])
    x = quadprog.solve_qp(P, -q, -A.T, -b, 0)[0]
    return x


# ---------------------------------------------------------------------------------------
# kkt_residual by hand
# ---------------------------------------------------------------------------------------

P1 = np.array([[1.0]])
Q1 = np.array([-1.0])
G1 = np.array([[1.0]])
H1 = np.array([0.5])  # min ½x² − x s.t. x <= 0.5: x* = 0.5, y* = 0.5


def test_kkt_residual_zero_at_hand_solution():
    assert kkt_residual(P1, Q1, G1, H1, None, None, [0.5], [0.5], None, None) == 0.0


@pytest.mark.parametrize(
    ("x", "y", "expected"),
    [
        ([0.5], [0.0], 0.5),  # stationarity: 0.5 − 1 + 0 = −0.5
        ([1.0], [0.0], 0.5),  # infeasible by 0.5 (stationarity 0 there)
        ([0.5], [-0.25], 0.75),  # negative multiplier: |min(−0.25, 0)| and stat −0.75
        ([0.25], [0.75], 0.25),  # complementarity: min(0.75, 0.25) = 0.25
    ],
)
def test_kkt_residual_hand_values(x, y, expected):
    assert kkt_residual(P1, Q1, G1, H1, None, None, x, y, None, None) == pytest.approx(expected)


def test_kkt_residual_bounds_and_infinite_bounds():
    # min ½x² − x, 0 <= x <= 0.25: x* = 0.25, y_ub = 0.75; the lower bound is inactive.
    lb, ub = np.array([0.0]), np.array([0.25])
    r = kkt_residual(P1, Q1, None, None, lb, ub, [0.25], None, [0.0], [0.75])
    assert r == 0.0
    # a multiplier on an infinite bound is a violation (min(y, inf) = y)
    r = kkt_residual(P1, Q1, None, None, None, ub, [0.25], None, [0.1], [0.85])
    assert r == pytest.approx(0.1)


def test_kkt_residual_nan_is_inf():
    assert kkt_residual(P1, Q1, G1, H1, None, None, [np.nan], [0.5], None, None) == np.inf


def test_compiled_residual_matches_numpy():
    rng = np.random.default_rng(3)
    for _ in range(50):
        P, q, G, h, lb, ub = random_qp(rng, 6, 9)
        x, y = rng.standard_normal(6), np.abs(rng.standard_normal(9))
        ylb, yub = np.abs(rng.standard_normal(6)), np.abs(rng.standard_normal(6))
        ylb[~np.isfinite(lb)] = 0.0
        yub[~np.isfinite(ub)] = 0.0
        want = kkt_residual(P, q, G, h, lb, ub, x, y, ylb, yub)
        got = kkt_residual_nb(P, q, G, h, lb, ub, x, y, ylb, yub, np.zeros(6))
        assert got == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_natural_residual_projection_form_hand_values():
    # maths §6 e(ξ) with the bound handled by projection: x* = 0.25 on ub, no rows.
    ub = np.array([0.25])
    assert natural_residual(P1, Q1, None, None, None, ub, [0.25], None) == 0.0
    # x = 0: e_x = 0 − clip(0 − (0 − 1), −inf, 0.25) = −0.25
    assert natural_residual(P1, Q1, None, None, None, ub, [0.0], None) == pytest.approx(0.25)
    # rows: λ − max(0, λ − (h − Gx)) at x = 0.5, λ = 0.5 is 0
    assert natural_residual(P1, Q1, G1, H1, None, None, [0.5], [0.5]) == 0.0


def test_objective_hand_value():
    assert objective(P1, Q1, np.array([0.5])) == pytest.approx(-0.375)


# ---------------------------------------------------------------------------------------
# validation
# ---------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"P": np.ones((2, 3))}, r"P must be a square 2-D array of shape \(n, n\)"),
        ({"P": np.ones(3)}, r"P must be a square"),
        ({"q": np.ones(3)}, r"q must have shape \(n,\) = \(2,\)"),
        ({"q": np.ones((2, 1))}, r"q must have shape \(n,\)"),
        ({"G": np.ones((4, 3))}, r"G must have shape \(m, n\) with n = 2"),
        ({"h": np.ones(5)}, r"h must have shape \(m,\) = \(4,\)"),
        ({"h": None}, r"h must have shape \(m,\)"),
        ({"lb": np.ones(3)}, r"lb must have shape \(n,\) = \(2,\)"),
        ({"ub": np.ones((2, 2))}, r"ub must have shape \(n,\)"),
    ],
)
def test_validate_names_argument_and_shape(kwargs, match):
    args = {
        "P": np.eye(2),
        "q": np.ones(2),
        "G": np.ones((4, 2)),
        "h": np.ones(4),
        "lb": None,
        "ub": None,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        validate_qp(args["P"], args["q"], args["G"], args["h"], args["lb"], args["ub"])


def test_validate_h_without_g_and_defaults():
    with pytest.raises(ValueError, match="h was given without G"):
        validate_qp(np.eye(2), np.ones(2), None, np.ones(3))
    _, q, G, h, lb, ub = validate_qp(np.eye(2), [1, 2])
    assert G.shape == (0, 2) and h.shape == (0,)
    assert np.all(lb == -np.inf) and np.all(ub == np.inf)
    assert q.dtype == np.float64 and q.flags.c_contiguous


# ---------------------------------------------------------------------------------------
# result type
# ---------------------------------------------------------------------------------------


def test_result_is_frozen_and_fast_constructor_equivalent():
    a = np.arange(3.0)
    r1 = QPResult(a, QPStatus.SOLVED, 2, 1e-9, -1.0, a, a, a, 1e-6)
    r2 = make_result(a, QPStatus.SOLVED, 2, 1e-9, -1.0, a, a, a, 1e-6)
    for f in dataclasses.fields(QPResult):
        assert getattr(r1, f.name) is getattr(r2, f.name)
    assert r2.solved and r2.trajectory is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        r2.iterations = 3  # type: ignore[misc]
    assert {s.name for s in QPStatus} == {
        "SOLVED",
        "MAX_ITER",
        "PRIMAL_INFEASIBLE",
        "NUMERICAL_ERROR",
        "INVALID_INPUT",
        "NOT_RUN",  # the controller's approach law flew the sample (no solver returns it)
    }


# ---------------------------------------------------------------------------------------
# generators
# ---------------------------------------------------------------------------------------


def test_mpc_qp_structure_matches_spec_5():
    rng = np.random.default_rng(0)
    P, _, G, h, lb, ub = mpc_qp(rng)
    assert P.shape == (12, 12) and G.shape == (40, 12) and h.shape == (40,)
    assert np.allclose(P, P.T)
    w = P[:10, :10]
    assert 1e3 < np.linalg.cond(w) < 1e6  # maths §6: cond(W) ≈ 1e4
    assert np.allclose(P[10:, 10:], 10 * np.eye(2)) and np.all(P[:10, 10:] == 0)
    # Ĩ: block lower triangular of I2 blocks; V1 = 0.5, V2 = 0.1 (maths §5 signs)
    assert np.all(G[4, :10] == [1, 0, 1, 0, 1, 0, 0, 0, 0, 0]) and G[4, 10] == -0.5
    assert np.all(G[14, :10] == -G[4, :10]) and G[14, 10] == -0.5
    assert G[23, 3] == 1 and G[23, 11] == -0.1 and G[33, 3] == -1 and G[33, 11] == -0.1
    assert np.all(h >= 0)  # ζ = 0 is feasible
    assert np.all(h[20:30] == np.tile([5.0, np.pi / 10], 5))
    assert np.all(lb[10:] == 0) and np.all(ub[10:] == 1) and np.all(np.isinf(lb[:10]))


def test_random_qp_is_feasible_and_strictly_convex():
    rng = np.random.default_rng(1)
    for _ in range(20):
        P, q, G, h, lb, ub = random_qp(rng, 7, 15, tight=0.1)
        assert np.all(np.linalg.eigvalsh(P) > 0)
        x = quadprog_solve(P, q, G, h, lb, ub)  # raises ValueError if infeasible
        assert np.all(G @ x <= h + 1e-9)
