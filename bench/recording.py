"""Recording benchmark: overhead of recording, replay of a large recording.

    python bench/recording.py [--pairs 3] [--json bench-recording.json]

1. `swarm up paper` with and without the recorder, interleaved pairs in one run: the ratio
   of the plant's wall time (the run itself) and of the whole command (process start too).
2. A 50-UAV, 200 s recording at 10 Hz (the in-process simulation of the paper circle with 50
   UAVs and tau = 0.1 s, written through the recorder's MCAP writer) replayed into an .rrd
   with `swarm replay --save`: wall time of the replay.
The recorder keeping up with 50 UAVs at 10 Hz in real time is a test:
tests/test_recorder.py (no loss at ~2,000 messages/s).
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swarm.processes.launcher import swarm_cmd as swarm

ROOT = Path(__file__).resolve().parents[1]


def up(tmp: Path, record: bool, i: int) -> tuple[float, float]:
    js = tmp / f"up-{record}-{i}.json"
    cmd = swarm("up", "paper", "--json", str(js), "--out", str(tmp / "rec"))
    if not record:
        cmd.append("--no-record")
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    whole = time.perf_counter() - t
    return json.loads(js.read_text())["wall_time_s"], whole


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()
    out: dict = {}
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        runs = {True: [], False: []}
        for i in range(a.pairs):
            for rec in (False, True):
                runs[rec].append(up(tmp, rec, i))
        plant_ratio = statistics.median(r[0] for r in runs[True]) / statistics.median(
            r[0] for r in runs[False]
        )
        whole_ratio = statistics.median(r[1] for r in runs[True]) / statistics.median(
            r[1] for r in runs[False]
        )
        out["up_plant_wall_s"] = {
            "record": [r[0] for r in runs[True]],
            "no_record": [r[0] for r in runs[False]],
        }
        out["up_whole_wall_s"] = {
            "record": [r[1] for r in runs[True]],
            "no_record": [r[1] for r in runs[False]],
        }
        out["overhead_ratio_plant"], out["overhead_ratio_whole"] = plant_ratio, whole_ratio

        from swarm import config, sim
        from swarm.recording.outputs import write_mcap
        from swarm.viz.replay import replay

        sc = config.load("paper", ["fleet.count=50", "scenario.dt_s=0.1", "solver.trace_tick=-1"])
        t = time.perf_counter()
        res = sim.run(sc)
        out["sim_50_uav_s"] = time.perf_counter() - t
        mcap = write_mcap(res, tmp / "fifty.mcap")
        out["mcap_mb"] = mcap.stat().st_size / 1e6
        t = time.perf_counter()
        replay(mcap, save=tmp / "fifty.rrd")
        out["replay_50_uav_s"] = time.perf_counter() - t
    print(f"{'measure':<52} {'value':>10}")
    print(f"{'swarm up paper: plant wall, recorded / not (median)':<52} {plant_ratio:>10.3f}")
    print(f"{'swarm up paper: whole command, recorded / not':<52} {whole_ratio:>10.3f}")
    print(f"{'50 UAVs x 200 s at 10 Hz: MCAP size [MB]':<52} {out['mcap_mb']:>10.1f}")
    print(f"{'50 UAVs x 200 s at 10 Hz: replay into .rrd [s]':<52} {out['replay_50_uav_s']:>10.2f}")
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
