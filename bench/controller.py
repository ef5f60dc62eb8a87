"""Controller step breakdown: the compiled pre-step, the solve, the post-step, the step.

    python bench/controller.py [--json PATH]

The paper-disturbed closed loop in process (3 UAVs, 200 s). Each controller step
(:meth:`swarm.control.controller.Controller.step`) is two compiled calls around the solve
(:mod:`swarm.control.kernels`): the pre-step (observer eq 27-28, error eq 2, the QP build of eq
12-18 into the solver's workspace) and the post-step (eq 19, 6, saturation, the plan and the
policy roll-outs); each is timed with perf_counter_ns, and the whole step as the controller
reports it (with the timers' own cost).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from swarm import config, sim
from swarm.control import controller as controller_module


def _timed(fn, sink: list[int]):
    def run(*args):
        t = time.perf_counter_ns()
        fn(*args)
        sink.append(time.perf_counter_ns() - t)

    return run


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    sc = config.load("paper-disturbed")
    sim.run(sc)  # warm-up: compile / load the numba cache
    pre_ns: list[int] = []
    post_ns: list[int] = []
    orig = controller_module.pre_step_nb, controller_module.post_step_nb
    controller_module.pre_step_nb = _timed(orig[0], pre_ns)
    controller_module.post_step_nb = _timed(orig[1], post_ns)
    try:
        t = time.perf_counter()
        res = sim.run(sc)
        wall = time.perf_counter() - t
    finally:
        controller_module.pre_step_nb, controller_module.post_step_nb = orig
    rows = {
        "pre-step": np.array(pre_ns) * 1e-3,
        "QP solve (dnn)": res.solve_time_s.ravel() * 1e6,
        "post-step": np.array(post_ns) * 1e-3,
        "whole step": res.step_time_s.ravel() * 1e6,
    }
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
