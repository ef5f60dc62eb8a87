"""Reliability figures in process: each fault of the README's table on `swarm sim`.

    python bench/faults.py [--seeds 5] [--json bench-faults.json] [--only command]
                           [--compare-plan]

For every fault: the second-half RMS tracking error of each UAV of `paper-disturbed` (median
and worst over seeds 0..S-1 of the fault's random stream), its ratio to the fault-free run
(worst, and median), the minimum separation, and what was injected (messages lost).
Partitions also report the RMS error from 20 s after the partition's end on. --only keeps the
faults whose rule contains the text; --compare-plan runs each fault a second time with the
plant flying the plan alone for a lost command, never the policy (`simnet.run(policy=False)`),
and prints that row below. Deterministic: the same figures every run.
"""

from __future__ import annotations

import argparse
import itertools
import json
import logging
from pathlib import Path

import numpy as np

from swarm import config, sim
from swarm.faults.injector import parse_rules
from swarm.sim import faulted as simnet

FAULTS = [
    ("drop:state:p=0.3", None),
    ("burst:state:p_bad=0.05,p_good=0.3", None),
    ("corrupt:state:p=0.2", None),
    ("drop:command:p=0.2", None),
    ("drop:measurement:p=0.2", None),
    ("drop:uav/1/measurement:p=0.2", None),
    ("delay:state:ms=600", None),
    ("partition:uav/2/state:from_s=60,to_s=70", 70.0),
    ("partition:uav=2:from_s=60,to_s=70", 70.0),
    ("partition:uav/1/measurement:from_s=60,to_s=70", 70.0),
]


def window_rms(res, lo_s: float) -> np.ndarray:
    m = res.t_s >= lo_s
    return np.sqrt((np.linalg.norm(res.err[m, :, :2], axis=2) ** 2).mean(axis=0))


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--seeds", type=int, default=5)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--only", default="", help="only the faults whose rule contains this text")
    ap.add_argument(
        "--compare-plan", action="store_true", help="also run each fault with the plan alone"
    )
    a = ap.parse_args()
    logging.disable(logging.WARNING)  # safe-mode notices, once per UAV and run
    sc = config.load("paper-disturbed")
    base = sim.run(sc)
    base_rms = np.array([u.rms_error_second_half_m for u in base.metrics.uavs])
    rows = []
    variants = [True, False] if a.compare_plan else [True]
    for (rule, end_s), policy in itertools.product(FAULTS, variants):
        if a.only not in rule:
            continue
        runs = [
            simnet.run(sc, rules=parse_rules([f"{rule},seed={s}"]), policy=policy)
            for s in range(a.seeds)
        ]
        rms = np.array([[u.rms_error_second_half_m for u in r.metrics.uavs] for r in runs])
        row = {
            "fault": rule if policy else f"{rule} (plan alone)",
            "policy": policy,
            "rms_median_m": np.median(rms, axis=0).tolist(),
            "rms_worst_m": rms.max(axis=0).tolist(),
            "ratio_worst": (rms.max(axis=0) / base_rms).tolist(),
            "ratio_median": (np.median(rms, axis=0) / base_rms).tolist(),
            "min_separation_m": min(r.metrics.min_separation_m for r in runs),
            "injected_median": {
                k: int(np.median([r.faults.totals()[k] for r in runs]))
                for k in runs[0].faults.totals()
                if any(r.faults.totals()[k] for r in runs)
            },
        }
        if end_s is not None:
            late = np.array([window_rms(r, end_s + 20.0) for r in runs]).max(axis=0)
            row["rms_from_20s_after_end_worst_m"] = late.tolist()
            row["ratio_from_20s_after_end"] = (late / window_rms(base, end_s + 20.0)).tolist()
        rows.append(row)
    print(f"paper-disturbed, fault-free second-half RMS: {np.round(base_rms, 3).tolist()} m")
    print(
        f"{'fault':52s} {'worst RMS 2nd half [m]':>26s} {'worst ratio':>18s} "
        f"{'median ratio':>18s} {'sep [m]':>8s}"
    )
    for r in rows:
        rms = "/".join(f"{x:.3f}" for x in r["rms_worst_m"])
        ratio = "/".join(f"{x:.2f}" for x in r["ratio_worst"])
        med = "/".join(f"{x:.2f}" for x in r["ratio_median"])
        print(f"{r['fault']:52s} {rms:>26s} {ratio:>18s} {med:>18s} {r['min_separation_m']:8.1f}")
        if "ratio_from_20s_after_end" in r:
            late = "/".join(f"{x:.1f}" for x in r["ratio_from_20s_after_end"])
            print(f"{'  from 20 s after the end (ratio)':52s} {'':>26s} {late:>18s}")
    out = {"fault_free_rms_m": base_rms.tolist(), "seeds": a.seeds, "faults": rows}
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
