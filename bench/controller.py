"""Controller step breakdown (issue 2): QP build, solve, observer and the whole step.

    python bench/controller.py [--json PATH]

The paper scenario's closed loop in process; each part of every controller step is timed
with perf_counter_ns, the QP build (numba-compiled, eq 12-18) against the solve (SPEC §6b).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from swarm import config, sim
from swarm.controller import Controller


class TimedController(Controller):
    """The controller, with its QP build and solve timed."""

    build_ns: list[int]

    def __init__(self, *a, **kw) -> None:
        super().__init__(*a, **kw)
        self.build_ns = []
        update = self.problem.update

        def timed_update(*args):
            t = time.perf_counter_ns()
            update(*args)
            self.build_ns.append(time.perf_counter_ns() - t)

        self.problem.update = timed_update


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    sc = config.load("paper-disturbed")
    sim.run(sc)  # warm-up: compile / load the numba cache
    ctrls: list[TimedController] = []
    orig = sim.Controller
    sim.Controller = lambda *args, **kw: ctrls.append(TimedController(*args, **kw)) or ctrls[-1]
    try:
        t = time.perf_counter()
        res = sim.run(sc)
        wall = time.perf_counter() - t
    finally:
        sim.Controller = orig
    build = np.concatenate([c.build_ns for c in ctrls]) * 1e-3
    solve = res.solve_time_s.ravel() * 1e6
    step = res.step_time_s.ravel() * 1e6
    rows = {"QP build": build, "QP solve (dnn)": solve, "whole step": step}
    print(f"{'part [us]':<16} {'median':>8} {'p99':>8} {'max':>8}")
    out = {"run_wall_s": wall}
    for name, v in rows.items():
        print(f"{name:<16} {np.median(v):>8.1f} {np.percentile(v, 99):>8.1f} {v.max():>8.1f}")
        out[name] = {"median_us": float(np.median(v)), "p99_us": float(np.percentile(v, 99))}
    print(f"paper-disturbed, 200 s, 3 UAVs in process: {wall:.3f} s wall")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
