"""Solve one small QP with the dual projection network and check it against daqp.

The problem: min ½ xᵀPx + qᵀx  s.t.  G x <= h,  lb <= x <= ub (qpsolvers' convention).
"""

import numpy as np

import swarm
from swarm.qp import kkt_residual


def main() -> None:
    # Three variables, two inequality rows, box bounds: the data of the QP, by hand.
    P = np.array([[4.0, 1.0, 0.0], [1.0, 2.0, 0.5], [0.0, 0.5, 3.0]])  # SPD
    q = np.array([1.0, -6.0, 1.0])
    G = np.array([[1.0, 1.0, 1.0], [-1.0, 1.0, 0.0]])
    h = np.array([-0.2, 1.5])
    lb, ub = -np.ones(3), np.ones(3)

    # The dual projection network (the controllers' solver), then daqp, an exact solver.
    r = swarm.solve_qp(P, q, G, h, lb, ub, solver="dnn", tol=1e-9)
    exact = swarm.solve_qp(P, q, G, h, lb, ub, solver="exact")

    print(f"status    {r.status.name} after {r.iterations} sweeps")
    print(f"x         {np.array2string(r.x, precision=6)}")
    print(f"y         {np.array2string(r.y, precision=6)}  (multipliers of G x <= h)")
    # The certificate, recomputed from the answer: the ∞-norm KKT natural residual.
    res = kkt_residual(P, q, G, h, lb, ub, r.x, r.y, r.y_lb, r.y_ub)
    print(f"residual  {res:.3e} (solver reports {r.residual:.3e})")

    print(f"objective dnn   {r.objective:.12f}")
    print(f"objective exact {exact.objective:.12f} ({exact.status.name})")
    print(f"max |x_dnn - x_exact| = {np.abs(r.x - exact.x).max():.3e}")


if __name__ == "__main__":
    main()
