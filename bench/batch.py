"""Batched lockstep runs (swarm.sim.batch.run_batch) against the serial path: a table and JSON.

    python bench/batch.py [--runs 1000] [--serial-runs 50] [--rule drop:state:p=0.2]
                          [--scenario paper-disturbed] [--json bench/results/batch.json]

RUNS faulted runs of SCENARIO with RULE, ``scenario.seed`` = 0 .. RUNS-1, batched in one process
and in two worker processes (ProcessPoolExecutor, spawn, RUNS / 2 each); the serial path
(swarm.api.dispatch per run) is timed on the first SERIAL_RUNS seeds and scaled to RUNS (said
so in the table). Times are wall clock and CPU (process time) of this process or, for the
workers, the slowest worker's own. The ratio compares within this one invocation (the
machine is shared: absolute times vary).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path


def _jobs(scenario: str, rule: str, seeds: range):
    from swarm import config as cfg
    from swarm.faults.injector import parse_rules

    rules = parse_rules([rule]) if rule else []
    return [(cfg.load(scenario, [f"scenario.seed={s}"]), rules) for s in seeds]


def _worker(scenario: str, rule: str, lo: int, hi: int) -> dict:
    """One worker: its share of the seeds in one run_batch call (after a warm-up run)."""
    from swarm.runtime import jit

    jit.ensure_built()
    from swarm.sim.batch import STATS, run_batch

    run_batch(_jobs(scenario, rule, range(lo, lo + 1)))  # loads the kernels
    jobs = _jobs(scenario, rule, range(lo, hi))
    w0, c0 = time.perf_counter(), time.process_time()
    run_batch(jobs)
    return {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0,
            "runs": hi - lo, "serial_fallbacks": STATS.serial}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--serial-runs", type=int, default=50)
    ap.add_argument("--rule", default="drop:state:p=0.2")
    ap.add_argument("--scenario", default="paper-disturbed")
    ap.add_argument("--json", type=Path, default=Path("bench/results/batch.json"))
    a = ap.parse_args()
    from swarm.runtime import jit

    jit.ensure_built()
    from swarm.api import dispatch
    from swarm.sim.batch import STATS, run_batch

    n, ns = a.runs, min(a.serial_runs, a.runs)
    run_batch(_jobs(a.scenario, a.rule, range(1)))  # warm-up: kernels loaded
    jobs = _jobs(a.scenario, a.rule, range(n))
    w0, c0 = time.perf_counter(), time.process_time()
    run_batch(jobs)
    one = {"wall_s": time.perf_counter() - w0, "cpu_s": time.process_time() - c0}
    half = n // 2
    ctx = get_context("spawn")
    w0 = time.perf_counter()
    with ProcessPoolExecutor(2, mp_context=ctx) as pool:
        futs = [pool.submit(_worker, a.scenario, a.rule, 0, half),
                pool.submit(_worker, a.scenario, a.rule, half, n)]  # fmt: skip
        parts = [f.result() for f in futs]
    two = {"wall_s": time.perf_counter() - w0,
           "batch_wall_s": max(p["wall_s"] for p in parts),
           "cpu_s": sum(p["cpu_s"] for p in parts)}  # fmt: skip
    w0, c0 = time.perf_counter(), time.process_time()
    for sc, rules in jobs[:ns]:
        dispatch(sc, None, list(rules), progress=False)
    ser_wall = (time.perf_counter() - w0) / ns
    ser_cpu = (time.process_time() - c0) / ns
    rows = [
        (f"serial (scaled from {ns} runs)", ser_wall * n, ser_cpu * n),
        ("batched, 1 process", one["wall_s"], one["cpu_s"]),
        ("batched, 2 processes (incl. spawn)", two["wall_s"], two["cpu_s"]),
        ("batched, 2 processes (batch only)", two["batch_wall_s"], two["cpu_s"]),
    ]
    print(f"{n} runs of {a.scenario}, rule {a.rule!r}, {os.cpu_count()} cores")
    print(f"{'path':40s} {'wall s':>9s} {'cpu s':>9s} {'cpu ms/run':>11s} {'x serial (cpu)':>15s}")
    for name, wall, cpu in rows:
        print(f"{name:40s} {wall:9.2f} {cpu:9.2f} {cpu / n * 1e3:11.2f} {ser_cpu * n / cpu:15.2f}")
    out = {
        "runs": n, "scenario": a.scenario, "rule": a.rule, "serial_runs_timed": ns,
        "serial_per_run": {"wall_s": ser_wall, "cpu_s": ser_cpu},
        "batched_1proc": one, "batched_2proc": two,
        "ratio_cpu_1proc": ser_cpu * n / one["cpu_s"],
        "ratio_wall_2proc": ser_wall * n / two["wall_s"],
        "serial_fallbacks": STATS.serial + sum(p["serial_fallbacks"] for p in parts),
        "load_avg": os.getloadavg(),
    }  # fmt: skip
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"ratio (cpu, 1 process) {out['ratio_cpu_1proc']:.1f}x; "
          f"(wall, 2 processes vs serial in 1) {out['ratio_wall_2proc']:.1f}x; "
          f"serial fallbacks {out['serial_fallbacks']}; load avg {out['load_avg'][0]:.1f}; "
          f"JSON {a.json}")  # fmt: skip


if __name__ == "__main__":
    main()
