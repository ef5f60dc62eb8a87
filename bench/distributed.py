"""Distributed benchmark: lockstep tick round trip, `swarm up` vs `swarm sim`, RSS.

    python bench/distributed.py [--sizes 1 3 10 30 50] [--json bench-distributed.json]

For each fleet size N: a router, the plant and N agents on loopback, lockstep, the paper
scenario (N UAVs). The plant measures each tick from publishing the measurements to the
last command in. RSS (and USS, the memory unique to the process) of every agent is sampled
at ticks 20 and K-10 and at the last tick (K ticks; the agents exit on the summary, before the
plant does). CPU time per tick of the plant, the router and the agents is read from /proc (ns,
every thread) at ticks 20 and K-10: on a shared 2-core machine it is steadier than the
wall-clock tick times. /proc is read at those ticks only, so as not to load the cores measured.
Right after each N, the transport floor of that N (bench/transport_floor.py: the same
processes and messages, agents that compute nothing), and the ratio of the two ticks.
Each N runs twice by default (``--cpu-latency both``): as is, then with this process holding a
CPU wake-up latency request of 0 us (``swarm.runtime.cpu_latency``, what ``--cpu-latency-us 0``
does in the swarm): the idle cores poll instead of halting, and each thread wakes warm.
With ``--repeats R`` every N and setting runs R times, interleaved, and a second table gives
the median and the range of the R tick p50s (one run's p50 moves by 10-20 % on this machine).
Then `swarm up paper` against `swarm sim paper`, wall time each (and with the request).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

from swarm.processes.launcher import free_port
from swarm.processes.launcher import swarm_cmd as swarm
from swarm.runtime.cpu_latency import cpu_latency_request

ROOT = Path(__file__).resolve().parents[1]
PAPER_DT_S = 0.5  # the paper scenario's tick
sys.path.insert(0, str(ROOT / "bench"))
from transport_floor import cpu_s, run_floor  # noqa: E402  (bench/ is not a package)


def memory_mb(pid: int) -> tuple[float, float]:
    """(RSS, USS) in MB from /proc (USS = private clean + private dirty)."""
    try:
        text = Path(f"/proc/{pid}/smaps_rollup").read_text()
    except OSError:
        return float("nan"), float("nan")
    kb = {ln.split(":")[0]: int(ln.split()[1]) for ln in text.splitlines()[1:] if ":" in ln}
    return kb["Rss"] / 1024, (kb["Private_Clean"] + kb["Private_Dirty"]) / 1024


def run_size(
    n: int,
    duration_s: float,
    mode: str = "peer",
    per_agent: int = 1,
    agent_faults: tuple[str, ...] = (),
) -> dict:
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
            "--mode",
            mode,
            "--progress",
        ),
        stdout=subprocess.PIPE,
        text=True,
        cwd=ROOT,
    )
    counts = [min(per_agent, n - i) for i in range(0, n, per_agent)]  # UAVs per process
    agents = [
        subprocess.Popen(
            swarm(
                "agent",
                "--role",
                "leader" if i == 0 else "follower",
                "--uavs",
                str(c),
                "--connect",
                ep,
                "--run-id",
                rid,
                "--join-timeout",
                "600",
                "--mode",
                mode,
                *(x for rule in agent_faults for x in ("--fault", rule)),
            ),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            cwd=ROOT,
        )
        for i, c in enumerate(counts)
    ]
    # Memory of each agent, sampled while the plant ticks (the last sample at the last tick):
    # the agents exit as soon as the summary arrives, usually before the plant's own exit,
    # and run the Fig 9 trace before that.
    last_mem: dict[int, tuple[float, float]] = {}

    def sample() -> None:
        for a in agents:
            m = memory_mb(a.pid)
            if m[0] == m[0]:  # not NaN (the process may just have exited)
                last_mem[a.pid] = m

    ticks = round(duration_s / PAPER_DT_S)
    # CPU is read at two ticks only, memory there and at the end: reading every process's
    # /proc every 10 ticks and smaps every 0.5 s took 5 % of the machine at N = 50 (perf), on
    # the cores the swarm needs. The plant prints PROGRESS every 10 ticks.
    first_mark, last_mark = 20, max(20, (ticks - 10) // 10 * 10)
    marks = []  # (tick, {process: cpu s})
    summary = None
    for line in plant.stdout:
        if line.startswith("PROGRESS "):
            k = int(line.split()[1])
            if k in (first_mark, last_mark) and (not marks or k > marks[0][0]):
                cpu = {"plant": cpu_s(plant.pid), "router": cpu_s(procs[0].pid)}
                cpu.update({a.pid: cpu_s(a.pid) for a in agents})
                marks.append((k, cpu))
            if k in (first_mark, last_mark) or k >= ticks:
                sample()
        elif line.startswith("SUMMARY "):
            summary = json.loads(line[len("SUMMARY ") :])
    plant.wait()
    mem = list(last_mem.values())
    cpu_ms: dict[str, float | None] = dict.fromkeys(("plant", "router", "agent_median"))
    if len(marks) == 2 and marks[1][0] > marks[0][0]:
        (k0, c0), (k1, c1) = marks
        per_tick = {p: (c1[p] - c0[p]) * 1e3 / (k1 - k0) for p in c0}
        cpu_ms["plant"], cpu_ms["router"] = per_tick.pop("plant"), per_tick.pop("router")
        cpu_ms["agent_median"] = statistics.median(per_tick.values()) if per_tick else None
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
        "rss_mb_median": statistics.median(rss) if rss else None,
        "uss_mb_median": statistics.median(uss) if uss else None,
        "cpu_ms_per_tick": cpu_ms,
        "mode": mode,
        "uavs_per_agent": per_agent,
        "agent_faults": list(agent_faults),
        "agent_processes": len(counts),
        "rss_mb_per_uav": sum(rss) / n if rss and len(rss) == len(counts) else None,
    }


def timed(cmd: list[str]) -> float:
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return time.perf_counter() - t


def summarize(rows: list[dict], sizes: list[int], settings: list[int | None]) -> list[dict]:
    """The median and range of the tick p50 over the repeats of each N and setting; printed."""
    out = []
    print(f"{'N':>4} {'lat':>4} {'median of the tick p50s [ms]':>29} {'range [ms]':>14}")
    for n in sizes:
        for req in settings:
            p50 = sorted(
                r["tick_p50_ms"] for r in rows
                if r["n"] == n and r["cpu_latency_requested_us"] == req
            )  # fmt: skip
            med = statistics.median(p50)
            lat = "-" if req is None else str(req)
            print(f"{n:>4} {lat:>4} {med:>29.2f} {p50[0]:>7.2f}-{p50[-1]:<6.2f} ({len(p50)} runs)")
            out.append(
                {"n": n, "cpu_latency_requested_us": req, "runs": len(p50),
                 "tick_p50_ms_median": med, "tick_p50_ms_range": [p50[0], p50[-1]]}
            )  # fmt: skip
    return out


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[1, 3, 10, 30, 50])
    ap.add_argument("--duration-s", type=float, default=60.0, help="sim seconds per size")
    ap.add_argument("--json", type=Path)
    ap.add_argument(
        "--mode", choices=("peer", "client"), default="peer", help="Zenoh mode of plant and agents"
    )
    ap.add_argument("--no-up", action="store_true", help="skip the swarm up / swarm sim timing")
    ap.add_argument("--no-floor", action="store_true", help="skip the transport floor runs")
    ap.add_argument(
        "--uavs-per-agent",
        type=int,
        default=1,
        metavar="M",
        help="UAVs per agent process (default 1: one process per UAV, the architecture)",
    )
    ap.add_argument(
        "--agent-fault",
        action="append",
        default=[],
        metavar="RULE",
        help="a fault rule for every agent (swarm agent --fault), for ablations: with "
        "drop:state:p=1 no follower hears its predecessor and each flies its safe-mode command "
        "(no reference: no MPC, no telemetry), so the tick is the agents' I/O alone",
    )
    ap.add_argument(
        "--cpu-latency",
        choices=("off", "on", "both"),
        default="both",
        help="run each N without (off) and/or with (on) a PM QoS request of 0 us held by this "
        "process (swarm --cpu-latency-us 0: idle cores poll; needs root), default both",
    )
    ap.add_argument(
        "--repeats",
        type=int,
        default=1,
        metavar="R",
        help="run each N and setting R times, interleaved, and add the median tick of the R "
        "runs (the machine is shared: one run's p50 moves by 10-20 %%)",
    )
    a = ap.parse_args()
    settings = {"off": [None], "on": [0], "both": [None, 0]}[a.cpu_latency]
    rows = []
    for n in a.sizes:
        for rep in range(a.repeats):
            for latency_us in settings:  # back to back: the same machine load for all
                with cpu_latency_request(latency_us, who="bench") as held:
                    rows.append(
                        run_size(n, a.duration_s, a.mode, a.uavs_per_agent, tuple(a.agent_fault))
                    )
                    if not a.no_floor:
                        rows[-1]["floor"] = run_floor(n, round(a.duration_s / PAPER_DT_S), a.mode)
                rows[-1].update(
                    cpu_latency_requested_us=latency_us,
                    cpu_latency_us=latency_us if held else None,
                    repeat=rep,
                )
    nan = float("nan")
    print(
        f"{'N':>4} {'lat':>4} {'tick p50 [ms]':>14} {'tick p99 [ms]':>14} {'misses':>7} "
        f"{'RSS/agent [MB]':>15} {'USS/agent [MB]':>15} {'CPU/tick [ms] plant router agent':>34}"
        f" {'RSS/UAV [MB]':>13} {'floor p50 [ms]':>15} {'tick/floor':>10}"
    )
    for r in rows:
        c = {k: nan if v is None else v for k, v in r["cpu_ms_per_tick"].items()}
        fl = r["floor"]["tick_p50_ms"] if "floor" in r else nan
        lat = "-" if r["cpu_latency_us"] is None else str(r["cpu_latency_us"])
        print(
            f"{r['n']:>4} {lat:>4} {r['tick_p50_ms']:>14.2f} {r['tick_p99_ms']:>14.2f} "
            f"{r['command_misses']:>7} "
            f"{r['rss_mb_max'] or nan:>15.1f} {r['uss_mb_max'] or nan:>15.1f} "
            f"{c['plant']:>16.2f} {c['router']:>6.2f} {c['agent_median']:>5.2f}"
            f" {r['rss_mb_per_uav'] or nan:>13.1f}"
            f" {fl:>15.2f} {r['tick_p50_ms'] / fl:>10.2f}"
        )
    medians = summarize(rows, a.sizes, settings) if a.repeats > 1 else []
    out = {
        "sizes": rows,
        "medians": medians,
        "mode": a.mode,
        "uavs_per_agent": a.uavs_per_agent,
        "cpus": os.cpu_count(),
    }
    if not a.no_up:
        # The plain bus (peer links) the tables of docs/performance.md were measured on;
        # bench/secure.py compares it with the secured one.
        up = timed(swarm("up", "paper", "--insecure", "--no-record"))
        up_lat = timed(swarm("up", "paper", "--insecure", "--no-record", "--cpu-latency-us", "0"))
        sim = timed(swarm("sim", "paper", "--no-record", "--quiet"))
        print(
            f"paper scenario: swarm up {up:.2f} s wall (incl. process start; "
            f"{up_lat:.2f} s with --cpu-latency-us 0), swarm sim {sim:.2f} s, ratio {up / sim:.2f}"
        )
        out.update(up_wall_s=up, up_latency_0_wall_s=up_lat, sim_wall_s=sim, up_over_sim=up / sim)
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
