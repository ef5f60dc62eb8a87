"""Sweep throughput and scaling in the fleet size.

    python bench/sweep.py [--runs 1000] [--serial 20] [--workers 2] [--json bench-sweep.json]
                          [--only a,b,c]

(a) ``--runs`` faulted runs (paper-disturbed, drop:state:p=0.2, seeds 0..runs-1) through
    ``swarm.sweep`` with ``--workers`` workers, against serial ``swarm.simulate`` of the same
    jobs: the serial time is measured on the first ``--serial`` seeds and scaled to ``--runs``
    (said in the output). Target: a ratio >= 9.
(b) Time per UAV-step of the batched engine (what ``swarm.simulate`` runs from 64 UAVs on) on
    line-gust with fleet.count = 10, 100, 1000, 3000, over ticks 1 .. K - 1 (shorter runs for
    larger fleets). Target: flat within 1.5x from 100 to 3000.
(c) ``swarm sim line-gust --set fleet.count=1000 --out DIR`` as a subprocess, outputs
    included. Target: <= 20 s.
"""

from __future__ import annotations

import argparse
import json
import logging
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import swarm
from swarm.config.scenario import ConfigError

RULE = "drop:state:p=0.2"
FLEETS = [(10, 120.0), (100, 60.0), (1000, 20.0), (3000, 20.0)]  # (fleet.count, duration_s)


def bench_sweep(runs: int, serial: int, workers: int) -> dict:
    swarm.simulate("paper-disturbed", faults=[RULE])  # kernels loaded, caches warm
    t = time.perf_counter()
    for seed in range(serial):
        swarm.simulate(
            swarm.load_scenario("paper-disturbed", {"scenario.seed": seed}), faults=[RULE]
        )
    per_run = (time.perf_counter() - t) / serial
    with tempfile.TemporaryDirectory() as out:
        t = time.perf_counter()
        res = swarm.sweep(
            "paper-disturbed",
            seeds=f"0:{runs}",
            faults=[RULE],
            workers=workers,
            out=out,
            figures=False,
        )
        sweep_s = time.perf_counter() - t
    assert res.executed == runs and not res.failed, (res.executed, res.failed[:3])
    serial_s = per_run * runs
    return {
        "runs": runs,
        "workers": workers,
        "serial_measured_runs": serial,
        "serial_s_per_run": per_run,
        "serial_s_scaled": serial_s,
        "sweep_s": sweep_s,
        "ratio": serial_s / sweep_s,
        "target_ratio": 9.0,
    }


def bench_fleets() -> list[dict]:
    """Time per UAV-step of the batched engine (what `swarm sim` runs for 64 UAVs or more),
    over ticks 1 .. K - 1: tick 0 steps the chain one position at a time and the set-up
    (one controller per UAV) is once per run, neither part of the per-tick cost."""
    from swarm.sim.batch import run_batch

    rows = []
    for n, duration in FLEETS:
        try:
            sc = swarm.load_scenario(
                "line-gust", {"fleet.count": n, "scenario.duration_s": duration}
            )
        except ConfigError as exc:  # fleet.count's allowed range
            rows.append({"fleet": n, "error": str(exc)})
            continue
        marks: dict[int, float] = {}

        def mark(k: int, _total: int, marks: dict[int, float] = marks) -> None:
            marks[k] = time.perf_counter()

        t = time.perf_counter()
        run_batch([(sc, [])], tick_progress=mark)
        total = time.perf_counter() - t
        loop = marks[sc.ticks] - marks[1]  # ticks 1 .. K - 1
        steps = (sc.ticks - 1) * n
        rows.append(
            {
                "fleet": n,
                "ticks": sc.ticks,
                "wall_s": total,
                "loop_s": loop,
                "us_per_uav_step": 1e6 * loop / steps,
            }
        )
    return rows


def bench_cli() -> dict:
    with tempfile.TemporaryDirectory() as out:
        cmd = [
            sys.executable,
            "-m",
            "swarm",
            "sim",
            "line-gust",
            "--set",
            "fleet.count=1000",
            "--out",
            out,
            "--quiet",
        ]
        t = time.perf_counter()
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=1800)
        wall = time.perf_counter() - t
        files = sorted(p.name for p in Path(out).iterdir())
    return {
        "command": "swarm sim line-gust --set fleet.count=1000 --out DIR",
        "wall_s": wall,
        "exit": done.returncode,
        "files": files,
        "target_s": 20.0,
    }


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--runs", type=int, default=1000)
    ap.add_argument("--serial", type=int, default=20, help="serial runs measured (then scaled)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--only", default="a,b,c", help="which parts: a, b, c")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    logging.disable(logging.WARNING)  # safe-mode notices, once per UAV and run
    out: dict = {"engine": f"{swarm.sweeps.engine().__module__}.{swarm.sweeps.engine().__name__}"}
    parts = set(a.only.split(","))
    if "a" in parts:
        s = out["sweep"] = bench_sweep(a.runs, a.serial, a.workers)
        print(f"(a) {s['runs']} runs of paper-disturbed, {RULE}; engine {out['engine']}")
        print(
            f"    serial swarm.simulate: {s['serial_s_per_run']:.3f} s/run (measured on "
            f"{s['serial_measured_runs']} runs) x {s['runs']} = {s['serial_s_scaled']:.1f} s"
        )
        print(
            f"    swarm.sweep, {s['workers']} workers: {s['sweep_s']:.1f} s; ratio "
            f"{s['ratio']:.2f}x (target >= 9x)"
        )
    if "b" in parts:
        rows = out["fleets"] = bench_fleets()
        print(
            "(b) line-gust, swarm.sim.batch (ticks 1..K-1)\n"
            "    fleet  ticks   wall [s]   loop [s]  us/UAV-step"
        )
        for r in rows:
            if "error" in r:
                print(f"    {r['fleet']:>5}  not run: {r['error']}")
            else:
                print(
                    f"    {r['fleet']:>5}  {r['ticks']:>5}  {r['wall_s']:9.2f}  {r['loop_s']:9.2f}"
                    f"  {r['us_per_uav_step']:11.1f}"
                )
        per = {r["fleet"]: r["us_per_uav_step"] for r in rows if "error" not in r}
        big = [per[n] for n in per if n >= 100]
        if len(big) > 1:
            out["flatness_100_up"] = max(big) / min(big)
            print(
                f"    max/min us per UAV-step from 100 UAVs up: {out['flatness_100_up']:.2f}"
                " (target <= 1.5)"
            )
    if "c" in parts:
        c = out["cli"] = bench_cli()
        print(
            f"(c) {c['command']}: {c['wall_s']:.1f} s (target <= 20 s), exit {c['exit']}, "
            f"wrote {', '.join(c['files'])}"
        )
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
