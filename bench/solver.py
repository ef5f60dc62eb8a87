"""QP solver benchmark: dnn (maths §6b) vs pdnn (maths §6) vs daqp vs OSQP, one run.

    python bench/solver.py [--scenario paper] [--json PATH] [--hard 300] [--random 200]

Sections, every backend timed on the same QP in the same loop (order rotated per QP):
  1. paper  — the scenario's QPs (swarm.sim.inprocess.collect_qps) in closed-loop order, one solver
              object per UAV, update(P, q, h) + solve(y0 = shifted multipliers) per tick,
              exactly as the controller calls it (warm start);
  2. hard   — MPC-structured QPs (swarm.qp.problem.mpc_qp) with tight bounds and large tracking
              errors (many active rows), cold start (warm state reset) per QP;
  3. random — dense random strictly convex QPs of several sizes, cold start.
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
        self.P, self.q = P, q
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
) -> dict:
    """Time every backend on every QP; per-QP time is the minimum over ``repeat`` passes.

    mode "warm": update(P, q, h) + solve(y0 = shifted previous multipliers) per QP (the
    controller's calls); "cold": warm state reset, update(P, q, h, lb, ub) + solve; "setup":
    setup + solve per QP (G changes). A warm-up pass is run first and not recorded; every
    pass starts from fresh solver objects, so all passes do identical work.
    """
    n, m = qps[0][1].size, qps[0][3].size
    n_c = max(1, (n - 2) // 2)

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
        rec = {b: {"it": [], "J": [], "res": [], "ok": [], "nact": []} for b in backends}
        for i, (P, q, G, h, lb, ub) in enumerate(qps):
            k = i % streams
            order = backends[i % len(backends) :] + backends[: i % len(backends)]
            for b in order:
                s = objs[b][k]
                if mode == "setup" or not ready[b][k]:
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
                    y0 = None if yprev[b][k] is None else _shift(yprev[b][k], n_c)
                    t0 = time.perf_counter_ns()
                    s.update(P=P, q=q, h=h)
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
                    r["nact"].append(int(np.sum(y > 1e-9) + np.sum(ylb > 1e-9)
                                         + np.sum(yub > 1e-9)))  # fmt: skip
    first = set(range(streams)) if mode != "setup" else set()
    keep = np.array([i not in first for i in range(len(qps))])
    for b in backends:
        rec[b]["t_us"] = list(times[b].min(axis=0)[keep])
        for key in ("it", "J", "res", "ok", "nact"):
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
    args = ap.parse_args(argv)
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
    sections.append(("2. hard MPC-structured QPs (tight bounds, many active rows), cold "
                     "(update + solve)", hard, 1, "cold"))  # fmt: skip
    for n, m in ((5, 10), (12, 40), (30, 90)):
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
    if args.json:
        with open(args.json, "w") as f:
            json.dump(report, f, indent=2)
        print(f"\nwrote {args.json}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
