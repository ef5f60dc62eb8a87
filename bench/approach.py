"""Far starts: the MPC alone against the MPC with the approach law (swarm.control.approach).

    python bench/approach.py [--starts 200] [--min-m 20] [--max-m 300] [--seed 7] [--json PATH]

One follower on the paper scenario's circle (the mission trajectory as its reference, no
disturbance, the RK4 plant), started --min-m .. --max-m away in a uniformly random direction
with a uniformly random heading at a random time of the lap, flown 200 s by the controller
with ``approach.enabled`` true and false on the same starts. A start "circles" when it ends
more than 0.1 m off; "settle" is the time after which the error stays below 1 m. Not a timed
benchmark: the figures are the closed loop's, the same on any machine.
"""

from __future__ import annotations

import argparse
import json
import math

import numpy as np

from swarm import config as cfg
from swarm.control.controller import Controller
from swarm.model.reference import trajectory_of
from swarm.model.unicycle import rk4_step

TICKS = 400  # 200 s at dt = 0.5 s


def starts(n: int, lo_m: float, hi_m: float, seed: int) -> list[tuple[float, np.ndarray]]:
    """(t0 [s], pose (3,) [m, m, rad]) per start, on the paper's circle."""
    sc = cfg.load("paper")
    traj, dt = trajectory_of(sc), sc.scenario.dt_s
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        t0 = round(rng.uniform(0.0, sc.scenario.duration_s) / dt) * dt
        r0 = traj.at(t0)
        dist, bearing = rng.uniform(lo_m, hi_m), rng.uniform(-math.pi, math.pi)
        pose = np.array(
            [r0[0] + dist * math.cos(bearing), r0[1] + dist * math.sin(bearing),
             rng.uniform(-math.pi, math.pi)]
        )  # fmt: skip
        out.append((t0, pose))
    return out


def fly(sc: cfg.Scenario, t0: float, pose: np.ndarray) -> np.ndarray:
    """(TICKS,) position error [m] of one follower from ``pose`` at ``t0``."""
    traj, dt = trajectory_of(sc), sc.scenario.dt_s
    ctrl, x = Controller(sc), pose.copy()
    k0 = round(t0 / dt)
    errs = np.empty(TICKS)
    for i in range(TICKS):
        st = ctrl.step(x, traj.at((k0 + i) * dt))
        errs[i] = math.hypot(st.e[0], st.e[1])
        x = rk4_step(x, st.v_mps, st.omega_radps, dt)
    return errs


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--starts", type=int, default=200)
    ap.add_argument("--min-m", type=float, default=20.0)
    ap.add_argument("--max-m", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", help="write the results here")
    a = ap.parse_args()
    if a.starts < 1 or not 0.0 <= a.min_m <= a.max_m:
        ap.error("--starts must be >= 1 and 0 <= --min-m <= --max-m")
    dt = 0.5
    rows = {}
    for enabled in (False, True):
        sc = cfg.load("paper", [f"approach.enabled={str(enabled).lower()}"])
        circling, settle, final = 0, [], []
        for t0, pose in starts(a.starts, a.min_m, a.max_m, a.seed):
            errs = fly(sc, t0, pose)
            final.append(errs[-1])
            if errs[-1] > 0.1:
                circling += 1
                continue
            above = np.nonzero(errs > 1.0)[0]
            settle.append((above[-1] + 1) * dt if len(above) else 0.0)
        s = np.array(settle)
        rows["MPC + approach law" if enabled else "MPC alone"] = {
            "circling": circling,
            "starts": a.starts,
            "settle_p50_s": float(np.percentile(s, 50)) if len(s) else None,
            "settle_p90_s": float(np.percentile(s, 90)) if len(s) else None,
            "settle_max_s": float(s.max()) if len(s) else None,
            "circling_final_error_m": sorted(round(float(f), 1) for f in final if f > 0.1),
        }
    print(f"{a.starts} starts {a.min_m:g}-{a.max_m:g} m off, any heading, paper circle, 200 s")
    print(f"{'controller':<20} {'circling':>9} {'settle p50':>11} {'p90':>7} {'max':>7}")
    for name, r in rows.items():
        fmt = lambda v: "-" if v is None else f"{v:.1f} s"  # noqa: E731
        print(
            f"{name:<20} {r['circling']:>4}/{r['starts']:<4} {fmt(r['settle_p50_s']):>11} "
            f"{fmt(r['settle_p90_s']):>7} {fmt(r['settle_max_s']):>7}"
        )
    if a.json:
        with open(a.json, "w") as f:
            json.dump({"args": vars(a), "results": rows}, f, indent=2)


if __name__ == "__main__":
    main()
