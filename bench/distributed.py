"""Distributed benchmark (issue 3): lockstep tick round trip, `swarm up` vs `swarm sim`, RSS.

    python bench/distributed.py [--sizes 1 3 10 30 50] [--json bench-distributed.json]

For each fleet size N: a router, the plant and N agents on loopback, lockstep, the paper
scenario (N UAVs). The plant measures each tick from publishing the measurements to the
last command in. RSS (and USS, the memory unique to the process) of every agent is sampled
near the end of the run. Then `swarm up paper` against `swarm sim paper`, wall time each.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from swarm.launcher import free_port
from swarm.launcher import swarm_cmd as swarm

ROOT = Path(__file__).resolve().parents[1]


def memory_mb(pid: int) -> tuple[float, float]:
    """(RSS, USS) in MB from /proc (USS = private clean + private dirty)."""
    try:
        text = Path(f"/proc/{pid}/smaps_rollup").read_text()
    except OSError:
        return float("nan"), float("nan")
    kb = {ln.split(":")[0]: int(ln.split()[1]) for ln in text.splitlines()[1:] if ":" in ln}
    return kb["Rss"] / 1024, (kb["Private_Clean"] + kb["Private_Dirty"]) / 1024


def run_size(n: int, duration_s: float) -> dict:
    ep = f"tcp/127.0.0.1:{free_port()}"
    rid = f"bench{n}"
    procs = [subprocess.Popen(swarm("router", "--listen", ep), stdout=subprocess.DEVNULL)]
    time.sleep(0.5)
    plant = subprocess.Popen(
        swarm(
            "plant",
            "paper",
            "--set",
            f"fleet.count={n}",
            "--set",
            f"scenario.duration_s={duration_s}",
            "--connect",
            ep,
            "--run-id",
            rid,
            "--join-timeout",
            "600",
        ),
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    agents = [
        subprocess.Popen(
            swarm(
                "agent",
                "--role",
                "leader" if i == 0 else "follower",
                "--connect",
                ep,
                "--run-id",
                rid,
                "--join-timeout",
                "600",
            ),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=ROOT,
        )
        for i in range(n)
    ]
    summary = None
    for line in plant.stdout:
        if line.startswith("SUMMARY "):
            summary = json.loads(line[len("SUMMARY ") :])
    plant.wait()
    # The agents wait for the summary before exiting: sample their memory now.
    mem = [memory_mb(a.pid) for a in agents if a.poll() is None]
    for a in agents:
        try:
            a.wait(timeout=20)
        except subprocess.TimeoutExpired:
            a.kill()
    for p in procs:
        p.terminate()
        p.wait()
    rss = [m[0] for m in mem]
    uss = [m[1] for m in mem]
    return {
        "n": n,
        "tick_p50_ms": summary["tick_time_p50_s"] * 1e3,
        "tick_p99_ms": summary["tick_time_p99_s"] * 1e3,
        "command_misses": summary["command_misses"],
        "rss_mb_max": max(rss) if rss else None,
        "uss_mb_max": max(uss) if uss else None,
    }


def timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return time.perf_counter() - t


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 10, 30, 50])
    ap.add_argument("--duration-s", type=float, default=60.0, help="sim seconds per size")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    rows = [run_size(n, a.duration_s) for n in a.sizes]
    up = timed(swarm("up", "paper", "--no-record"))
    sim = timed(swarm("sim", "paper", "--no-record", "--quiet"))
    print(
        f"{'N':>4} {'tick p50 [ms]':>14} {'tick p99 [ms]':>14} {'misses':>7} "
        f"{'RSS/agent [MB]':>15} {'USS/agent [MB]':>15}"
    )
    for r in rows:
        print(
            f"{r['n']:>4} {r['tick_p50_ms']:>14.2f} {r['tick_p99_ms']:>14.2f} "
            f"{r['command_misses']:>7} "
            f"{r['rss_mb_max'] or float('nan'):>15.1f} {r['uss_mb_max'] or float('nan'):>15.1f}"
        )
    print(
        f"paper scenario: swarm up {up:.2f} s wall (incl. process start), swarm sim {sim:.2f} s, "
        f"ratio {up / sim:.2f}"
    )
    out = {
        "sizes": rows,
        "up_wall_s": up,
        "sim_wall_s": sim,
        "up_over_sim": up / sim,
        "cpus": os.cpu_count(),
    }
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
