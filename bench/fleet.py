"""Large-fleet benchmark: the simulation's cost per UAV-step and `swarm sim`'s outputs.

    python bench/fleet.py [--sizes 10,100,1000,3000] [--cli-count 1000] [--json bench-fleet.json]

1. `swarm.sim.inprocess.run` of line-gust with N UAVs (N = 3000 is past the scenario's limit
   of 1000: the fleet is set on the validated scenario, for this measurement only), the
   duration shortened for large N so that each size runs about N x ticks = 24,000-36,000
   UAV-steps, after one warm-up run (kernels, imports): wall and CPU time per UAV-step of the
   tick loop (ticks 1..K-1, timed by the on_tick hook) and of the whole run (set-up of N
   controllers and the summary included, O(N) once per run: with few ticks they weigh more
   per step), and the ratio of each to N = 100's (flat: within 1.5x from 100 to 3000). The
   CPU time is the better figure on a shared machine.
2. `swarm sim line-gust --set fleet.count=C --out DIR --quiet` as a child process: the
   command's wall time, and the split into simulation and outputs that the same steps give
   in process (`inprocess.run`, then `write_outputs`: the .npz and the MCAP), with the
   MCAP's size and message count; the outputs' ratio to the simulation (target <= 1).
Prints a table, writes JSON with --json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from mcap.reader import make_reader

from swarm import config
from swarm.recording.outputs import write_mcap
from swarm.sim import inprocess

UAV_STEPS = 24_000  # per size, about


def _scenario(n: int, duration_s: float) -> config.Scenario:
    sc = config.load("line-gust", [f"scenario.duration_s={duration_s:g}"])
    return dataclasses.replace(sc, fleet=dataclasses.replace(sc.fleet, count=n))


def per_uav_step(sizes: list[int]) -> list[dict]:
    inprocess.run(_scenario(10, 5.0))  # warm-up: JIT or compiled kernels loaded, imports
    rows = []
    for n in sizes:
        dt = 0.5
        ticks = max(6, min(240, round(UAV_STEPS / n)))
        sc = _scenario(n, ticks * dt)
        marks: list[tuple[float, float]] = []

        def on_tick(k, steps, world, marks=marks):
            marks.append((time.perf_counter(), time.process_time()))

        w0, c0 = time.perf_counter(), time.process_time()
        res = inprocess.run(sc, on_tick=on_tick)
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
        steps = n * len(res.t_s)
        # the loop alone, ticks 1..K-1 (set-up and the summary are O(N) once per run)
        loop = n * (len(marks) - 1)
        rows.append({
            "n": n, "ticks": len(res.t_s), "uav_steps": steps, "wall_s": wall, "cpu_s": cpu,
            "wall_us_per_uav_step": wall / steps * 1e6, "cpu_us_per_uav_step": cpu / steps * 1e6,
            "loop_wall_us_per_uav_step": (marks[-1][0] - marks[0][0]) / loop * 1e6,
            "loop_cpu_us_per_uav_step": (marks[-1][1] - marks[0][1]) / loop * 1e6,
        })  # fmt: skip
        r = rows[-1]
        print(f"  N={n}: loop {r['loop_cpu_us_per_uav_step']:.1f} us/UAV-step CPU, whole run "
              f"{r['cpu_us_per_uav_step']:.1f}", flush=True)  # fmt: skip
    ref = next((r for r in rows if r["n"] == 100), rows[0])
    for r in rows:
        for key in ("wall", "cpu", "loop_wall", "loop_cpu"):
            r[f"{key}_vs_100"] = r[f"{key}_us_per_uav_step"] / ref[f"{key}_us_per_uav_step"]
    return rows


def cli_run(count: int, tmp: Path) -> dict:
    out = tmp / "cli"
    cmd = [sys.executable, "-m", "swarm", "sim", "line-gust", "--set", f"fleet.count={count}",
           "--out", str(out), "--quiet"]  # fmt: skip
    t0 = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, timeout=3600)
    whole = time.perf_counter() - t0
    # the same steps in process, timed apart
    sc = config.load("line-gust", [f"fleet.count={count}"])
    w0, c0 = time.perf_counter(), time.process_time()
    res = inprocess.run(sc)
    sim_wall, sim_cpu = time.perf_counter() - w0, time.process_time() - c0
    w0, c0 = time.perf_counter(), time.process_time()
    npz = res.save_npz(tmp / "run.npz")
    npz_wall = time.perf_counter() - w0
    mcap = write_mcap(res, tmp / "run.mcap")
    out_wall, out_cpu = time.perf_counter() - w0, time.process_time() - c0
    with open(mcap, "rb") as f:
        stats = make_reader(f).get_summary().statistics
    return {
        "count": count, "command_wall_s": whole, "sim_wall_s": sim_wall, "sim_cpu_s": sim_cpu,
        "outputs_wall_s": out_wall, "outputs_cpu_s": out_cpu, "npz_wall_s": npz_wall,
        "mcap_wall_s": out_wall - npz_wall, "outputs_vs_sim_wall": out_wall / sim_wall,
        "outputs_vs_sim_cpu": out_cpu / sim_cpu, "mcap_bytes": mcap.stat().st_size,
        "npz_bytes": npz.stat().st_size, "mcap_messages": stats.message_count,
        "mcap_chunks": stats.chunk_count,
    }  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", default="10,100,1000,3000")
    ap.add_argument("--cli-count", type=int, default=1000, help="0: skip part 2")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",") if s]
    print("1. time per UAV-step (line-gust, in process)", flush=True)
    rows = per_uav_step(sizes)
    print(f"{'N':>6} {'ticks':>6} {'loop cpu us':>12} {'vs N=100':>9} {'loop wall us':>13} "
          f"{'run cpu us':>11} {'vs N=100':>9}")  # fmt: skip
    for r in rows:
        print(f"{r['n']:>6} {r['ticks']:>6} {r['loop_cpu_us_per_uav_step']:>12.1f} "
              f"{r['loop_cpu_vs_100']:>9.2f} {r['loop_wall_us_per_uav_step']:>13.1f} "
              f"{r['cpu_us_per_uav_step']:>11.1f} {r['cpu_vs_100']:>9.2f}")  # fmt: skip
    result: dict = {"per_uav_step": rows}
    if args.cli_count:
        with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
            c = cli_run(args.cli_count, Path(tmp))
        result["cli"] = c
        print(f"2. swarm sim line-gust --set fleet.count={c['count']} --out DIR --quiet: "
              f"{c['command_wall_s']:.1f} s in all")  # fmt: skip
        print(f"   in process: simulation {c['sim_wall_s']:.1f} s wall ({c['sim_cpu_s']:.1f} CPU), "
              f"outputs {c['outputs_wall_s']:.1f} s wall ({c['outputs_cpu_s']:.1f} CPU; npz "
              f"{c['npz_wall_s']:.1f} s, mcap {c['mcap_wall_s']:.1f} s); outputs / "
              f"simulation {c['outputs_vs_sim_wall']:.2f} wall, "
              f"{c['outputs_vs_sim_cpu']:.2f} CPU")  # fmt: skip
        print(f"   MCAP {c['mcap_bytes'] / 2**20:.1f} MiB, {c['mcap_messages']} messages, "
              f"{c['mcap_chunks']} chunks; npz {c['npz_bytes'] / 2**20:.1f} MiB")  # fmt: skip
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
