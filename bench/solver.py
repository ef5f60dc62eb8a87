"""QP solver benchmark: dnn (maths §6b) vs pdnn (maths §6) vs daqp vs OSQP, one run.

    python bench/solver.py [--scenario paper] [--json PATH] [--hard 300] [--random 200]
                           [--larger 120] [--larger-sets cart:16,lipm:25] [--only-larger]

Sections, every backend timed on the same QP in the same loop (order rotated per QP):
  1. paper  — the scenario's QPs (swarm.sim.inprocess.collect_qps) in closed-loop order, one solver
              object per UAV, update(P, q, h) + solve(y0 = shifted multipliers) per tick,
              exactly as the controller calls it (warm start);
  2. hard   — MPC-structured QPs (swarm.qp.problem.mpc_qp) with tight bounds and large tracking
              errors (many active rows), cold start (warm state reset) per QP;
  3. random — dense random strictly convex QPs of several sizes, cold start;
  4. larger MPC QPs — generated plants (a cart / double integrator, a wheeled balancing
              robot, a quadrotor axis and two axes, a walking robot's LIPM / ZMP preview),
              condensed over horizons 16–25 (16×32 … 50×100), along a closed loop (daqp's
              u₀ applied, process noise): "warm" = update(q, h) + solve(y0 = multipliers
              shifted one step), as a controller calls it; "oneshot" = a new solver object
              + setup + solve per QP, as solve_qp (and daqp.solve) do. Per size: median /
              p99 time, ratio to the faster daqp call, sweeps, polish count, objective gap
              (--larger T ticks per plant, --larger-sets plant:N,..., --only-larger).
Backends: "dnn", "pdnn" (with polish), "daqp" = daqp.Model update + solve, "daqp1" =
one-shot daqp.solve() per QP (measured the faster of the two here, so the ratios are
against it; "×Model" against daqp.Model), both called directly without a certificate
inside the timing; "exact" = our certified daqp adapter; "osqp" (eps 1e-9, polish).
Time is perf_counter_ns around the update + solve calls (setup excluded unless the QP's G
changes); one untimed warm-up pass first, then --repeat passes, per-QP minimum (the
passes do identical work, the minimum removes preemption by other processes). Objective
gap |J − J_daqp| / (1 + |J_daqp|); residual = swarm.qp.problem.kkt_residual (original coords).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import sys
import time
from collections.abc import Iterator

import numpy as np

from swarm.qp.problem import kkt_residual, mpc_qp, random_qp
from swarm.qp.solvers import make_solver

BACKENDS = ("dnn", "pdnn", "daqp", "daqp1", "exact", "osqp")


@contextlib.contextmanager
def quiet_stdout() -> Iterator[None]:
    """Silence C-level stdout (OSQP prints 'Polishing not needed' even with verbose off)."""
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, 1)
    try:
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


class RawDaqp:
    """daqp.Model with the solver-object calls, timed without our adapter's certificate."""

    def __init__(self, n: int, m: int, tol: float) -> None:
        import daqp

        self.n, self.m = n, m
        self.model = daqp.Model()
        self.bu = np.empty(n + m)
        self.bl = np.full(n + m, -np.inf)
        self.tol = tol
        self.sense = np.zeros(n + m, dtype=np.int32)

    def setup(self, P, q, G, h, lb, ub) -> None:
        self.bu[: self.n], self.bu[self.n :], self.bl[: self.n] = ub, h, lb
        self.model.setup(P, q, G, self.bu, self.bl)
        self.model.settings = {"primal_tol": min(1e-6, 0.01 * self.tol)}

    def update(self, P, q, h, lb=None, ub=None) -> None:
        self.bu[self.n :] = h
        if ub is not None:
            self.bu[: self.n] = ub
        if lb is not None:
            self.bl[: self.n] = lb
        self.model.update(H=P, f=q, bupper=self.bu, blower=self.bl)

    def cold(self) -> None:
        self.sense[:] = 0
        self.model.update(sense=self.sense)

    def solve(self, y0=None):
        if y0 is not None:
            self.sense[:] = 0
            self.sense[self.n :][y0 > 0.0] = 1
            self.model.update(sense=self.sense)
        return self.model.solve()


class OneShotDaqp(RawDaqp):
    """daqp.solve() called afresh each tick (no workspace reuse, no warm start)."""

    def setup(self, P, q, G, h, lb, ub) -> None:
        self.bu[: self.n], self.bu[self.n :], self.bl[: self.n] = ub, h, lb
        self.P, self.q, self.G = P, q, G

    def update(self, P, q, h, lb=None, ub=None) -> None:
        if P is not None:
            self.P = P
        self.q = q
        self.bu[self.n :] = h
        if ub is not None:
            self.bu[: self.n] = ub
        if lb is not None:
            self.bl[: self.n] = lb

    def cold(self) -> None:
        pass

    def solve(self, y0=None):
        import daqp

        return daqp.solve(self.P, self.q, self.G, self.bu, self.bl,
                          primal_tol=min(1e-6, 0.01 * self.tol))  # fmt: skip


def _unpack_raw(out, n: int, m: int):
    x, _fval, flag, info = out
    lam = np.asarray(info["lam"], dtype=float)
    return (np.asarray(x, dtype=float), np.maximum(lam[n:], 0.0), np.maximum(-lam[:n], 0.0),
            np.maximum(lam[:n], 0.0), int(info["iterations"]), flag in (1, 2))  # fmt: skip


def _polish_count(s) -> int:
    """Polish attempts (factorised candidate sets) of a network's last solve, else 0."""
    iw = getattr(s, "_iw", None)
    if iw is None:
        inner = getattr(s, "_inner", None)  # auto / equality wrappers
        iw = getattr(inner, "_iw", None)
    if iw is None:
        return 0
    from swarm.qp.workspace import I_POLISH

    return int(iw[I_POLISH])


def _shift(y: np.ndarray, n_c: int) -> np.ndarray:
    """The controller's warm start (swarm.control.mpc.shift_row_multipliers) if available."""
    try:
        from swarm.control.mpc import shift_row_multipliers
    except ImportError:
        return y
    return shift_row_multipliers(y, n_c)


def run_section(
    qps: list[tuple],
    streams: int,
    mode: str,
    tol: float,
    backends: tuple[str, ...],
    repeat: int,
    shift=None,
    const_p: bool = False,
) -> dict:
    """Time every backend on every QP; per-QP time is the minimum over ``repeat`` passes.

    mode "warm": update(P, q, h) + solve(y0 = shifted previous multipliers) per QP (the
    controller's calls); "cold": warm state reset, update(P, q, h, lb, ub) + solve; "setup":
    setup + solve per QP (G changes); "oneshot": a new solver object + setup + solve per QP
    (what solve_qp does, and daqp.solve). A warm-up pass is run first and not recorded; every
    pass starts from fresh solver objects, so all passes do identical work.
    shift(y) -> y0: the warm start from the previous multipliers (default: the paper
    controller's shift_row_multipliers); const_p: P is the same on every QP (an LTI MPC),
    so "warm" updates pass only q and h, as such a controller does.
    """
    n, m = qps[0][1].size, qps[0][3].size
    n_c = max(1, (n - 2) // 2)
    if shift is None:
        shift = lambda y: _shift(y, n_c)  # noqa: E731

    def make(name: str):
        if name in ("daqp", "daqp1"):
            return (RawDaqp if name == "daqp" else OneShotDaqp)(n, m, tol)
        return make_solver(name, n, m, tol=tol)

    rec: dict[str, dict[str, list]] = {}
    times = {b: np.full((repeat, len(qps)), np.inf) for b in backends}
    for p in range(-1, repeat):  # pass -1 is the warm-up
        objs = {b: [make(b) for _ in range(streams)] for b in backends}
        ready = {b: [False] * streams for b in backends}
        yprev: dict[str, list] = {b: [None] * streams for b in backends}
        rec = {b: {"it": [], "J": [], "res": [], "ok": [], "nact": [], "polish": []}
               for b in backends}  # fmt: skip
        for i, (P, q, G, h, lb, ub) in enumerate(qps):
            k = i % streams
            order = backends[i % len(backends) :] + backends[: i % len(backends)]
            for b in order:
                s = objs[b][k]
                if mode == "oneshot":  # what solve_qp / daqp.solve do: a new object per QP
                    t0 = time.perf_counter_ns()
                    s = objs[b][k] = make(b)
                    s.setup(P, q, G, h, lb, ub)
                    out = s.solve()
                    t1 = time.perf_counter_ns()
                elif mode == "setup" or not ready[b][k]:
                    t0 = time.perf_counter_ns()
                    s.setup(P, q, G, h, lb, ub)
                    out = s.solve()
                    t1 = time.perf_counter_ns()
                    if not ready[b][k] and mode != "setup":
                        t1 = t0 = 0  # first QP of a stream: setup, not timed
                    ready[b][k] = True
                elif mode == "cold":
                    s.cold() if b in ("daqp", "daqp1") else getattr(s, "reset", lambda: None)()
                    y0 = None if b == "osqp" else np.zeros(m)
                    t0 = time.perf_counter_ns()
                    s.update(P=P, q=q, h=h, lb=lb, ub=ub)
                    out = s.solve(y0=y0)
                    t1 = time.perf_counter_ns()
                else:
                    y0 = None if yprev[b][k] is None else shift(yprev[b][k])
                    t0 = time.perf_counter_ns()
                    s.update(P=None if const_p else P, q=q, h=h)
                    out = s.solve(y0=y0)
                    t1 = time.perf_counter_ns()
                if b in ("daqp", "daqp1"):
                    x, y, ylb, yub, it, ok = _unpack_raw(out, n, m)
                else:
                    x, y, ylb, yub = out.x, out.y, out.y_lb, out.y_ub
                    it, ok = out.iterations, out.solved
                yprev[b][k] = y if ok else yprev[b][k]
                if p >= 0:
                    times[b][p, i] = (t1 - t0) * 1e-3
                if p == repeat - 1:
                    r = rec[b]
                    r["it"].append(it)
                    r["J"].append(float(0.5 * x @ P @ x + q @ x))
                    r["res"].append(kkt_residual(P, q, G, h, lb, ub, x, y, ylb, yub))
                    r["ok"].append(bool(ok))
                    r["polish"].append(_polish_count(s))
                    r["nact"].append(int(np.sum(y > 1e-9) + np.sum(ylb > 1e-9)
                                         + np.sum(yub > 1e-9)))  # fmt: skip
    first = set(range(streams)) if mode not in ("setup", "oneshot") else set()
    keep = np.array([i not in first for i in range(len(qps))])
    for b in backends:
        rec[b]["t_us"] = list(times[b].min(axis=0)[keep])
        for key in ("it", "J", "res", "ok", "nact", "polish"):
            rec[b][key] = list(np.asarray(rec[b][key])[keep])
    return rec


def summarize(rec: dict, ref: str = "daqp1") -> dict:
    """Per-backend statistics and time ratios (same run) vs the faster daqp call, the
    one-shot daqp.solve ("ratio_*"), and vs the daqp.Model path ("ratio_model_*")."""
    jr = np.asarray(rec["daqp"]["J"])
    tr = np.asarray(rec[ref]["t_us"])
    tm = np.asarray(rec["daqp"]["t_us"])
    out = {}
    for b, r in rec.items():
        t = np.asarray(r["t_us"])
        it = np.asarray(r["it"], dtype=float)
        gap = np.abs(np.asarray(r["J"]) - jr) / (1.0 + np.abs(jr))
        st = {
            "n": int(t.size),
            "solved": int(np.sum(r["ok"])),
            "t_median_us": float(np.median(t)),
            "t_p99_us": float(np.percentile(t, 99)),
            "t_max_us": float(t.max()),
            "it_median": float(np.median(it)),
            "it_p99": float(np.percentile(it, 99)),
            "it_max": float(it.max()),
            "gap_max": float(np.max(gap)),
            "residual_max": float(np.max(r["res"])),
            "residual_max_solved": float(
                np.max(np.asarray(r["res"])[np.asarray(r["ok"])], initial=0.0)
            ),
        }
        for key, tref in (("", tr), ("_model", tm)):
            st[f"ratio{key}_median"] = st["t_median_us"] / float(np.median(tref))
            st[f"ratio{key}_p99"] = st["t_p99_us"] / float(np.percentile(tref, 99))
            st[f"ratio{key}_max"] = st["t_max_us"] / float(tref.max())
        out[b] = st
    return out


def print_table(title: str, stats: dict) -> None:
    print(f"\n## {title}")
    hdr = (f"{'backend':8s} {'solved':>9s} {'med µs':>8s} {'p99 µs':>9s} {'max µs':>10s} "
           f"{'×daqp1 med/p99/max':>20s} {'×Model med':>10s} {'iters med/p99/max':>18s} "
           f"{'gap max':>9s} "
           f"{'KKT max':>9s}")  # fmt: skip
    print(hdr)
    for b, s in stats.items():
        ratios = f"{s['ratio_median']:.2f}/{s['ratio_p99']:.2f}/{s['ratio_max']:.2f}"
        iters = f"{s['it_median']:.0f}/{s['it_p99']:.0f}/{s['it_max']:.0f}"
        print(f"{b:8s} {s['solved']:>4d}/{s['n']:<4d} {s['t_median_us']:8.1f} "
              f"{s['t_p99_us']:9.1f} {s['t_max_us']:10.1f} {ratios:>20s} "
              f"{s['ratio_model_median']:10.2f} {iters:>18s} "
              f"{s['gap_max']:9.1e} {s['residual_max']:9.1e}")  # fmt: skip


def paper_qps(scenario: str) -> tuple[list[tuple] | None, int, str]:
    """The scenario's QPs in closed-loop order and the number of UAV streams."""
    try:
        from swarm.sim.inprocess import collect_qps
    except ImportError as exc:
        return None, 1, f"swarm.sim.inprocess.collect_qps is not available ({exc}); section skipped"
    try:
        from swarm import config

        streams = int(config.load(scenario).fleet.count)
    except Exception:  # fall back to one stream if the config API differs
        streams = 1
    qps = collect_qps(scenario)
    return qps, streams, f"{len(qps)} QPs of scenario {scenario!r}, {streams} UAV streams"


# ---------------------------------------------------------------------------------------
# 4. larger MPC QPs: generated plants, condensed, along a closed loop
# ---------------------------------------------------------------------------------------

# (plant, horizon N) -> n × m: cart 16 -> 16×32, balbot 20 -> 20×80, quad 24 -> 24×48,
# lipm 16 -> 32×64, lipm 25 -> 50×100, quad2 25 -> 50×100.
LARGER_SETS = (("cart", 16), ("balbot", 20), ("quad", 24), ("lipm", 16), ("lipm", 25),
               ("quad2", 25))  # fmt: skip
LARGER_BACKENDS = ("dnn", "daqp", "daqp1", "exact", "osqp")


def _c2d(ac: np.ndarray, bc: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (matrix exponential of the augmented system)."""
    from scipy.linalg import expm

    nx, nu = bc.shape
    M = np.zeros((nx + nu, nx + nu))
    M[:nx, :nx], M[:nx, nx:] = ac, bc
    E = expm(M * dt)
    return E[:nx, :nx], E[:nx, nx:]


def mpc_plant(name: str) -> dict:
    """A linear plant with its MPC weights, limits and reference schedule.

    Keys: A, B (discrete), Ct (tracked outputs), Wt (their weights), Cc (constrained
    outputs), ymin/ymax (their limits; or "bounds"(t, N) -> time-varying (lo, hi)), umax
    (|u| <= umax as lb/ub), r_u (input weight), ref(t, N) -> (N, len(Wt)) references, x0,
    noise (process noise std per state and tick).

    - cart: double integrator (dt 0.1 s), position steps ±1 m every 4 s, |v| <= 0.6 m/s,
      |F/m| <= 2 m/s²;
    - balbot / balbot1: wheeled inverted pendulum linearised (4 states p, v, θ, θ̇; u = wheel
      acceleration; l 0.4 m, dt 0.05 s), position steps of 1 m, |v| <= 0.8 m/s and
      |θ| <= 0.15 rad (balbot1: only θ);
    - quad / quad2: a quadrotor's lateral axis (p, v, θ, ω; u = angular acceleration,
      dt 0.05 s), ±3 m square wave, |θ| <= 0.25 rad (quad) or both lateral axes with
      |v| <= 1.5 m/s (quad2);
    - lipm: a walking robot's LIPM / ZMP preview (CoM height 0.8 m, dt 0.05 s, x and y,
      u = CoM jerk), ZMP tracking a footstep plan (0.8 s steps, 0.2 m forward, ±0.1 m
      sideways) and constrained to the foot's ±0.1 × ±0.08 m support rectangle.
    """
    if name == "cart":
        A, B = _c2d(np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]]), 0.1)
        return dict(A=A, B=B, Ct=np.array([[1.0, 0.0]]), Wt=np.array([10.0]),
                    Cc=np.array([[0.0, 1.0]]), ymin=np.array([-0.6]), ymax=np.array([0.6]),
                    umax=np.array([2.0]), r_u=0.1, x0=np.zeros(2), noise=0.01,
                    ref=lambda t, N: np.array([[1.0 if ((t + k) // 40) % 2 == 0 else -1.0]
                                               for k in range(N)]))  # fmt: skip
    if name in ("balbot", "balbot1"):
        g, ll = 9.81, 0.4
        ac = np.array([[0, 1, 0, 0], [0, 0, 0, 0], [0, 0, 0, 1], [0, 0, g / ll, 0]], float)
        A, B = _c2d(ac, np.array([[0], [1], [0], [-1 / ll]], float), 0.05)
        cc = np.array([[0, 1.0, 0, 0], [0, 0, 1.0, 0]])
        lim = np.array([0.8, 0.15])
        sl = slice(1, 2) if name == "balbot1" else slice(0, 2)
        return dict(A=A, B=B, Ct=np.array([[1.0, 0, 0, 0], [0, 0, 1.0, 0]]),
                    Wt=np.array([10.0, 1.0]), Cc=cc[sl], ymin=-lim[sl], ymax=lim[sl],
                    umax=np.array([3.0]), r_u=0.05, x0=np.zeros(4), noise=0.001,
                    ref=lambda t, N: np.array([[1.0 if ((t + k) // 50) % 2 == 0 else 0.0, 0.0]
                                               for k in range(N)]))  # fmt: skip
    if name in ("quad", "quad2"):
        ac = np.array([[0, 1, 0, 0], [0, 0, 9.81, 0], [0, 0, 0, 1], [0, 0, 0, 0]], float)
        A1, B1 = _c2d(ac, np.array([[0], [0], [0], [1.0]]), 0.05)

        def sq(t, N, s):
            return np.array([[3.0 * np.sign(np.sin(2 * np.pi * (t + k + s) / 80.0))]
                             for k in range(N)])  # fmt: skip

        if name == "quad":
            return dict(A=A1, B=B1, Ct=np.array([[1.0, 0, 0, 0]]), Wt=np.array([10.0]),
                        Cc=np.array([[0, 0, 1.0, 0]]), ymin=np.array([-0.25]),
                        ymax=np.array([0.25]), umax=np.array([8.0]), r_u=0.01,
                        x0=np.zeros(4), noise=0.005, ref=lambda t, N: sq(t, N, 0))  # fmt: skip
        return dict(A=np.kron(np.eye(2), A1), B=np.kron(np.eye(2), B1),
                    Ct=np.kron(np.eye(2), np.array([[1.0, 0, 0, 0]])), Wt=np.array([10.0, 10.0]),
                    Cc=np.kron(np.eye(2), np.array([[0, 1.0, 0, 0]])),
                    ymin=np.array([-1.5, -1.5]), ymax=np.array([1.5, 1.5]),
                    umax=np.array([6.0, 6.0]), r_u=0.01, x0=np.zeros(8), noise=0.005,
                    ref=lambda t, N: np.hstack([sq(t, N, 0), sq(t, N, 20)]))  # fmt: skip
    if name == "lipm":
        hc, g = 0.8, 9.81
        A1, B1 = _c2d(np.array([[0, 1, 0], [0, 0, 1], [0, 0, 0]], float),
                      np.array([[0], [0], [1.0]]), 0.05)  # fmt: skip
        cz = np.kron(np.eye(2), np.array([[1.0, 0.0, -hc / g]]))

        def foot(t):
            s = t // 16
            return np.array([0.2 * s, 0.1 if s % 2 else -0.1]) if s > 0 else np.zeros(2)

        half = np.array([0.1, 0.08])
        return dict(A=np.kron(np.eye(2), A1), B=np.kron(np.eye(2), B1), Ct=cz,
                    Wt=np.array([1.0, 1.0]), Cc=cz, ymin=None, ymax=None,
                    bounds=lambda t, N: (np.array([foot(t + k) - half for k in range(N)]),
                                         np.array([foot(t + k) + half for k in range(N)])),
                    umax=np.array([100.0, 100.0]), r_u=1e-4, x0=np.zeros(6), noise=0.002,
                    ref=lambda t, N: np.array([foot(t + k) for k in range(N)]))  # fmt: skip
    raise ValueError(f"unknown plant {name!r}")


def condense(A: np.ndarray, B: np.ndarray, N: int) -> tuple[np.ndarray, np.ndarray]:
    """X = Φ x₀ + Γ U over the horizon (X = [x₁; …; x_N], U = [u₀; …; u_{N−1}])."""
    nx, nu = B.shape
    pw = [np.eye(nx)]
    for _ in range(N):
        pw.append(pw[-1] @ A)
    phi = np.vstack(pw[1:])
    gam = np.zeros((N * nx, N * nu))
    for k in range(N):
        for j in range(k + 1):
            gam[k * nx : (k + 1) * nx, j * nu : (j + 1) * nu] = pw[k - j] @ B
    return phi, gam


def closed_loop_qps(name: str, N: int, T: int, seed: int = 0) -> tuple[list[tuple], int]:
    """T condensed MPC QPs along a closed loop of plant ``name`` over horizon N.

    min ½UᵀPU + qᵀU, P = ΓₜᵀWΓₜ + r_u I, q = ΓₜᵀW(Φₜx − r); rows [C_cΓ; −C_cΓ] U <= [y_max −
    C_cΦx; C_cΦx − y_min] (side-major, then time step, then output: see shift_blocks);
    |U| <= u_max as lb/ub. daqp solves each QP, u₀ is applied, process noise is added
    (seeded); a state from which the QP is infeasible restarts the loop at x0 (that tick is
    skipped). P and G are the same on every QP (LTI plant), q and h change. Returns the QPs
    and the number of constrained outputs.
    """
    import daqp

    rng = np.random.default_rng(seed)
    p = mpc_plant(name)
    A, B, ct, cc = p["A"], p["B"], p["Ct"], p["Cc"]
    nx, nu = B.shape
    phi, gam = condense(A, B, N)
    ctg, ctp = np.kron(np.eye(N), ct) @ gam, np.kron(np.eye(N), ct) @ phi
    ccg, ccp = np.kron(np.eye(N), cc) @ gam, np.kron(np.eye(N), cc) @ phi
    W = np.diag(np.tile(p["Wt"], N))
    P = ctg.T @ W @ ctg + p["r_u"] * np.eye(N * nu)
    P = 0.5 * (P + P.T)
    G = np.vstack([ccg, -ccg])
    ub = np.tile(p["umax"], N)
    lb = -ub
    x = p["x0"].copy()
    qps = []
    for t in range(T):
        q = ctg.T @ W @ (ctp @ x - p["ref"](t, N).reshape(-1))
        if p.get("bounds") is not None:
            lo, hi = (v.reshape(-1) for v in p["bounds"](t, N))
        else:
            lo, hi = np.tile(p["ymin"], N), np.tile(p["ymax"], N)
        cx = ccp @ x
        h = np.concatenate([hi - cx, cx - lo])
        xs, _, flag, _ = daqp.solve(P, q, G, np.concatenate([ub, h]),
                                    np.concatenate([lb, np.full(h.size, -np.inf)]))  # fmt: skip
        if flag not in (1, 2):
            x = p["x0"].copy()
            continue
        qps.append((P, q, G, h, lb, ub))
        x = A @ x + B @ xs[:nu] + p["noise"] * rng.standard_normal(nx)
    return qps, cc.shape[0]


def shift_blocks(y: np.ndarray, n_out: int) -> np.ndarray:
    """The next tick's warm start: every row's multiplier moved one step earlier (the last
    step keeps its own), rows laid out as in closed_loop_qps."""
    z = y.reshape(2, -1, n_out).copy()
    z[:, :-1] = z[:, 1:]
    return z.reshape(-1)


def larger_stats(rec: dict) -> dict:
    """summarize() plus, per backend, the ratio to the faster daqp call of the section
    (by median; "ref"), polish counts and the objective gap over the certified QPs."""
    st = summarize(rec)
    jr = np.asarray(rec["daqp"]["J"])
    ref = min(("daqp", "daqp1"), key=lambda b: st[b]["t_median_us"])
    for b, s in st.items():
        s["ref"] = ref
        s["ratio_best_median"] = s["t_median_us"] / st[ref]["t_median_us"]
        s["ratio_best_p99"] = s["t_p99_us"] / st[ref]["t_p99_us"]
        ok = np.asarray(rec[b]["ok"], dtype=bool)
        gap = np.abs(np.asarray(rec[b]["J"]) - jr) / (1.0 + np.abs(jr))
        s["gap_max_solved"] = float(np.max(gap[ok], initial=0.0))
        pol = np.asarray(rec[b]["polish"], dtype=float)
        s["polish_median"], s["polish_max"] = float(np.median(pol)), int(pol.max())
        s["polish_total"] = int(pol.sum())
    return st


def print_larger(rows: list[dict], backends: tuple[str, ...]) -> None:
    """One line per (size, mode, backend)."""
    print(f"\n{'plant':7s} {'n×m':>7s} {'mode':7s} {'act':>4s} {'backend':7s} {'solved':>8s} "
          f"{'med µs':>8s} {'p99 µs':>9s} {'×daqp med':>9s} {'×daqp p99':>9s} "
          f"{'sweeps med/p99/max':>18s} {'polish med/max':>14s} {'gap max':>8s}")  # fmt: skip
    print("(gap: |J − J_daqp| / (1 + |J_daqp|) over the certified QPs; sweeps = iterations)")
    for row in rows:
        for b in backends:
            s = row["backends"][b]
            it = f"{s['it_median']:.0f}/{s['it_p99']:.0f}/{s['it_max']:.0f}"
            pol = f"{s['polish_median']:.0f}/{s['polish_max']}"
            print(f"{row['plant']:7s} {row['size']:>7s} {row['mode']:7s} "
                  f"{row['active_rows_median']:4.0f} {b:7s} {s['solved']:>3d}/{s['n']:<4d} "
                  f"{s['t_median_us']:8.1f} {s['t_p99_us']:9.1f} {s['ratio_best_median']:9.2f} "
                  f"{s['ratio_best_p99']:9.2f} {it:>18s} {pol:>14s} "
                  f"{s['gap_max_solved']:8.1e}")  # fmt: skip
        print(f"{'':7s} {'':>7s} {'':7s} {'':4s} (×daqp against {row['backends']['dnn']['ref']};"
              f" solver='auto' runs {row['auto']})")  # fmt: skip


def run_larger(sets, T: int, tol: float, backends: tuple[str, ...], repeat: int,
               modes: tuple[str, ...], seed: int) -> list[dict]:  # fmt: skip
    """Section 4: every (plant, N) of ``sets``, in each mode ("warm": the controller's
    update(q, h) + solve(shifted y0); "oneshot": new object + setup + solve, as solve_qp)."""
    rows = []
    for plant, N in sets:
        qps, n_out = closed_loop_qps(plant, N, T, seed)
        n, m = qps[0][1].size, qps[0][3].size
        for mode in modes:
            with quiet_stdout():
                rec = run_section(qps, 1, mode, tol, backends, repeat, const_p=True,
                                  shift=lambda y, k=n_out: shift_blocks(y, k))  # fmt: skip
            nact = np.asarray(rec["daqp"]["nact"])
            rows.append({"plant": plant, "horizon": N, "n": n, "m": m, "size": f"{n}×{m}",
                         "mode": mode, "qps": len(rec["daqp"]["J"]),
                         "active_rows_median": float(np.median(nact)),
                         "active_rows_max": int(nact.max()), "auto": _auto(n, m),
                         "backends": larger_stats(rec)})  # fmt: skip
    return rows


def _auto(n: int, m: int) -> str:
    """The backend solver="auto" picks for this size ("-" before it existed)."""
    try:
        from swarm.qp.solvers import auto_backend
    except ImportError:
        return "-"
    return auto_backend(n, m)


def _parse_sets(spec: str) -> tuple[tuple[str, int], ...]:
    """Parse "cart:16,quad:24" into (("cart", 16), ("quad", 24))."""
    out = []
    for item in spec.split(","):
        name, _, horizon = item.strip().partition(":")
        out.append((name, int(horizon)))
    return tuple(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenario", default="paper")
    ap.add_argument("--json", default=None, help="write all statistics to this file")
    ap.add_argument("--hard", type=int, default=300, help="hard MPC-structured QPs")
    ap.add_argument("--random", type=int, default=100, help="random QPs per size")
    ap.add_argument("--tol", type=float, default=1e-6)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--repeat", type=int, default=3, help="timed passes (per-QP minimum)")
    ap.add_argument("--skip-paper", action="store_true")
    ap.add_argument(
        "--larger",
        type=int,
        default=120,
        help="closed-loop ticks per plant of section 4 (larger MPC QPs); 0 skips it",
    )
    ap.add_argument(
        "--larger-sets",
        type=_parse_sets,
        default=LARGER_SETS,
        help="plant:horizon,... (section 4), e.g. cart:16,lipm:25",
    )
    ap.add_argument(
        "--larger-modes",
        default="warm,oneshot",
        help="section 4 modes: warm (controller), oneshot (solve_qp-like)",
    )
    ap.add_argument("--larger-pdnn", action="store_true", help="also time pdnn in section 4")
    ap.add_argument("--only-larger", action="store_true", help="run section 4 only")
    args = ap.parse_args(argv)
    if args.only_larger:
        args.skip_paper, args.hard, args.random = True, 0, 0
    rng = np.random.default_rng(args.seed)
    report: dict = {
        "command": " ".join([os.path.basename(sys.executable), *sys.argv]),
        "tol": args.tol,
        "repeat": args.repeat,
        "python": platform.python_version(),
        "machine": platform.machine(),
        "cpus": os.cpu_count(),
        "load_avg": os.getloadavg(),
        "sections": {},
    }
    sections: list[tuple[str, list[tuple], int, str]] = []
    if not args.skip_paper:
        qps, streams, msg = paper_qps(args.scenario)
        print(f"paper: {msg}")
        if qps:
            sections.append((f"1. {args.scenario} scenario, closed loop, warm start "
                             "(update + solve)", qps, streams, "warm"))  # fmt: skip
    hard = [mpc_qp(rng, q_scale=30.0, bound_scale=0.3) for _ in range(args.hard)]
    if hard:
        sections.append(("2. hard MPC-structured QPs (tight bounds, many active rows), cold "
                         "(update + solve)", hard, 1, "cold"))  # fmt: skip
    for n, m in ((5, 10), (12, 40), (30, 90)) if args.random > 0 else ():
        rq = [random_qp(rng, n, m, cond=1e2, tight=1.0, q_scale=10.0) for _ in range(args.random)]
        sections.append((f"3. random QPs n={n} m={m} (cond 1e2), cold (setup + solve)", rq, 1,
                         "setup"))  # fmt: skip
    for title, qps, streams, mode in sections:
        with quiet_stdout():
            rec = run_section(qps, streams, mode, args.tol, BACKENDS, args.repeat)
        stats = summarize(rec)
        nact = np.asarray(rec["daqp"]["nact"])
        report["sections"][title] = {
            "qps": len(qps),
            "active_rows_median": float(np.median(nact)),
            "active_rows_max": int(nact.max()),
            "frac_qps_with_active_rows": float(np.mean(nact > 0)),
            "backends": stats,
        }
        print_table(title, stats)
        print(f"(active rows per QP, daqp: median {np.median(nact):.0f}, max {nact.max()}, "
              f"{100 * np.mean(nact > 0):.1f} % of QPs have any)")  # fmt: skip
    if args.larger > 0:
        title = ("4. larger MPC QPs (generated plants, condensed, closed loop; warm: update(q, h)"
                 " + solve(shifted y0); oneshot: new object + setup + solve)")  # fmt: skip
        backends = LARGER_BACKENDS + (("pdnn",) if args.larger_pdnn else ())
        rows = run_larger(args.larger_sets, args.larger, args.tol, backends, args.repeat,
                          tuple(args.larger_modes.split(",")), args.seed)  # fmt: skip
        print(f"\n## {title}")
        print_larger(rows, backends)
        report["sections"][title] = {"ticks_per_plant": args.larger, "rows": rows}
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
