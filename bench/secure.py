"""Secure bus benchmark: lockstep tick with TLS, mTLS and the router's ACL vs plain TCP.

    python bench/secure.py [--sizes 3 50] [--repeats 3] [--json bench-secure.json]

For each fleet size N, `swarm up paper --followers N-1 --mode client --no-record` with
``--insecure`` and with ``--secure``, interleaved (the same machine load for both), ``--repeats``
times (``--repeats-large`` for N > 10, whose runs are long). Every process is a Zenoh client of
the router in both, so the difference is TLS, client certificates and the access-control
check on every message. The tick is the plant's, as in bench/distributed.py: from publishing
tick k's measurements to the last command for k in (``tick_time_p50_s`` of the summary).
Also timed: making a credential set in process (`swarm.security.credentials.init_credentials`,
N UAV roles, ECDSA P-256), and each run's wall time including every process's start.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarm.processes.launcher import swarm_cmd as swarm
from swarm.security.credentials import init_credentials

ROOT = Path(__file__).resolve().parents[1]


def run_up(n: int, secure: bool, duration_s: float) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "summary.json"
        cmd = swarm(
            "up", "paper", "--followers", str(n - 1), "--mode", "client", "--no-record",
            "--secure" if secure else "--insecure", "--set", f"scenario.duration_s={duration_s}",
            "--json", str(out), "--timeout", "1800",
        )  # fmt: skip
        r = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT)
        if r.returncode != 0:  # kept as a failed run: the table says how many failed
            tail = r.stderr.strip().splitlines()[-3:]
            print(f"  N={n} secure={secure} failed: {' | '.join(tail)}", file=sys.stderr)
            return {"n": n, "secure": secure, "error": "\n".join(tail)}
        s = json.loads(out.read_text())
    return {
        "n": n,
        "secure": secure,
        "tick_p50_ms": s["tick_time_p50_s"] * 1e3,
        "tick_p99_ms": s["tick_time_p99_s"] * 1e3,
        "command_misses": s["command_misses"],
        "up_wall_s": s["launcher_wall_time_s"],
        "credential_setup_s": s.get("credential_setup_s"),
    }


def setup_time(n: int, repeats: int) -> float:
    """Median seconds to write a credential set with ``n`` UAV roles."""
    times = []
    for _ in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            init_credentials(Path(tmp) / "c", n)
            times.append(time.perf_counter() - t0)
    return statistics.median(times)


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--sizes", type=int, nargs="+", default=[3, 50])
    ap.add_argument("--duration-s", type=float, default=60.0, help="sim seconds per run")
    ap.add_argument("--repeats", type=int, default=3, help="runs per N <= 10 and setting")
    ap.add_argument("--repeats-large", type=int, default=1, help="runs per N > 10 and setting")
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    setup = {n: setup_time(n, 5) for n in a.sizes}
    rows = []
    for n in a.sizes:
        for _ in range(a.repeats if n <= 10 else a.repeats_large):
            for secure in (False, True):
                rows.append(run_up(n, secure, a.duration_s))
                r = rows[-1]
                if "error" in r:
                    continue
                print(
                    f"  N={n} {'secure' if secure else 'insecure'}: tick p50 "
                    f"{r['tick_p50_ms']:.2f} ms, up {r['up_wall_s']:.1f} s",
                    file=sys.stderr,
                    flush=True,
                )
    print(
        f"{'N':>4} {'bus':>8} {'runs':>4} {'tick p50 [ms] median':>21} {'range [ms]':>14} "
        f"{'p99 [ms]':>9} {'misses':>6} {'up wall [s]':>11} {'secure/insecure':>15} failed"
    )
    medians = []
    for n in a.sizes:
        med = {}
        for secure in (False, True):
            failed = sum(1 for r in rows if r["n"] == n and r["secure"] == secure and "error" in r)
            rs = [r for r in rows if r["n"] == n and r["secure"] == secure and "error" not in r]
            if not rs:
                print(f"{n:>4} {'secure' if secure else 'insecure':>8} {0:>4} (every run failed)")
                med[secure] = float("nan")
                continue
            p50 = sorted(r["tick_p50_ms"] for r in rs)
            med[secure] = statistics.median(p50)
            ratio = f"{med[True] / med[False]:>15.2f}" if secure else f"{'':>15}"
            print(
                f"{n:>4} {'secure' if secure else 'insecure':>8} {len(rs):>4} {med[secure]:>21.2f} "
                f"{p50[0]:>6.2f}-{p50[-1]:<7.2f} "
                f"{statistics.median(r['tick_p99_ms'] for r in rs):>9.2f} "
                f"{sum(r['command_misses'] for r in rs):>6} "
                f"{statistics.median(r['up_wall_s'] for r in rs):>11.1f} {ratio} {failed}"
            )
            medians.append(
                {"n": n, "secure": secure, "runs": len(rs), "tick_p50_ms_median": med[secure],
                 "tick_p50_ms_range": [p50[0], p50[-1]],
                 "up_wall_s_median": statistics.median(r["up_wall_s"] for r in rs)}
            )  # fmt: skip
        if medians and medians[-1]["n"] == n and medians[-1]["secure"]:
            medians[-1]["secure_over_insecure"] = med[True] / med[False]
    for n, t in setup.items():
        print(f"credential set with {n} UAV roles: {t * 1e3:.0f} ms (median of 5, in process)")
    if a.json:
        out = {"runs": rows, "medians": medians, "setup_s": setup, "cpus": os.cpu_count()}
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
