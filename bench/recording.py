"""Recording benchmark: overhead of recording, replay of a large recording.

    python bench/recording.py [--pairs 3] [--json bench-recording.json]
    python bench/recording.py --replay-only [--mcap RUN.mcap] [--old-rev REV]

1. `swarm up paper` with and without the recorder, interleaved pairs in one run: the ratio
   of the plant's wall time (the run itself) and of the whole command (process start too).
2. A 50-UAV, 200 s recording at 10 Hz (the in-process simulation of the paper circle with 50
   UAVs and tau = 0.1 s, written through the recorder's MCAP writer; or `--mcap FILE`, e.g. from
   `swarm sim line-gust --set fleet.count=50 --set scenario.duration_s=200 --out DIR --quiet`)
   replayed into an .rrd with `swarm.viz.replay.replay(save=...)`, interleaved pairs in one run:
   the recording loader of this tree (`mcap`'s reader) against the byte-offset parser it
   replaced (`swarm/recording/arrays.py` of `--old-rev`, default the newest commit that still has
   `_decompress`, written to a temp module); the new loader as used (one reading process per
   core for a large file) and with one process. Medians and their ratios to the old.
The recorder keeping up with 50 UAVs at 10 Hz in real time is a test:
tests/test_recorder.py (no loss at ~2,000 messages/s).
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import ModuleType

import numpy as np

from swarm.processes.launcher import swarm_cmd as swarm

ROOT = Path(__file__).resolve().parents[1]


def up(tmp: Path, record: bool, i: int) -> tuple[float, float]:
    js = tmp / f"up-{record}-{i}.json"
    cmd = swarm("up", "paper", "--insecure", "--json", str(js), "--out", str(tmp / "rec"))
    if not record:
        cmd.append("--no-record")
    t = time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    whole = time.perf_counter() - t
    return json.loads(js.read_text())["wall_time_s"], whole


OLD_PATH = "swarm/recording/arrays.py"
OLD_MARK = "def _decompress("  # the byte-offset parser's chunk decompressor


def old_revision() -> str:
    """The newest commit whose `OLD_PATH` still holds the byte-offset MCAP parser."""
    revs = subprocess.run(
        ["git", "log", "--format=%H", "--", OLD_PATH],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()  # fmt: skip
    for rev in revs:
        src = subprocess.run(
            ["git", "show", f"{rev}:{OLD_PATH}"], cwd=ROOT, capture_output=True, text=True
        ).stdout
        if OLD_MARK in src:
            return rev
    raise SystemExit(f"no commit has {OLD_PATH} with {OLD_MARK!r}: pass --old-rev")


def old_loader(rev: str, tmp: Path) -> ModuleType:
    """`OLD_PATH` at `rev` as a module of its own (imports resolve against this tree)."""
    src = subprocess.run(
        ["git", "show", f"{rev}:{OLD_PATH}"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout
    if OLD_MARK not in src:
        raise SystemExit(f"{rev}:{OLD_PATH} has no {OLD_MARK!r} (not the old parser)")
    path = tmp / "old_arrays.py"
    path.write_text(src)
    spec = importlib.util.spec_from_file_location("old_arrays", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = mod  # dataclasses look their module up there
    spec.loader.exec_module(mod)
    return mod


@contextlib.contextmanager
def loader(mod: ModuleType | None, workers: int | None = None):
    """`swarm.recording.arrays.load_recording` is `mod`'s for the duration (None: this tree's,
    with `workers` reading processes; None: its default)."""
    import functools

    from swarm.recording import arrays

    new = arrays.load_recording
    if mod is not None:
        arrays.load_recording = mod.load_recording
    elif workers is not None:
        arrays.load_recording = functools.partial(new, workers=workers)
    try:
        yield
    finally:
        arrays.load_recording = new


def replay_compare(mcap: Path, tmp: Path, rev: str, pairs: int) -> dict:
    """Interleaved replays of `mcap` into an .rrd, old loader then new, `pairs` times."""
    from swarm.recording.arrays import load_recording
    from swarm.viz.replay import replay

    old = old_loader(rev, tmp)
    a, b = old.load_recording(mcap), load_recording(mcap)  # same arrays, and warm caches
    for name in ("meas", "pose", "err", "cmd", "state", "iterations"):
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    times: dict[str, list[float]] = {"old": [], "new": [], "new_1": []}
    for i in range(pairs):
        for which, mod, workers in (("old", old, None), ("new", None, None), ("new_1", None, 1)):
            with loader(mod, workers):
                t = time.perf_counter()
                replay(mcap, save=tmp / f"replay-{which}-{i}.rrd", spawn=False)
                times[which].append(time.perf_counter() - t)
    old_s, new_s = statistics.median(times["old"]), statistics.median(times["new"])
    one_s = statistics.median(times["new_1"])
    return {
        "mcap": str(mcap), "mcap_mb": mcap.stat().st_size / 1e6, "ticks": b.ticks,
        "uavs": len(b.uav_ids), "old_rev": rev, "replay_old_s": times["old"],
        "replay_new_s": times["new"], "replay_old_median_s": old_s,
        "replay_new_median_s": new_s, "replay_ratio_new_old": new_s / old_s,
        "replay_new_1_s": times["new_1"], "replay_new_1_median_s": one_s,
        "replay_ratio_new_1_old": one_s / old_s,
    }  # fmt: skip


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--replay-only", action="store_true", help="skip the swarm up pairs")
    ap.add_argument("--mcap", type=Path, help="replay this recording (default: simulate one)")
    ap.add_argument("--old-rev", help="git revision of the old loader (default: see above)")
    a = ap.parse_args()
    out: dict = {}
    rows: list[tuple[str, str]] = []
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        if not a.replay_only:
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
            rows += [
                ("swarm up paper: plant wall, recorded / not (median)", f"{plant_ratio:.3f}"),
                ("swarm up paper: whole command, recorded / not", f"{whole_ratio:.3f}"),
            ]

        mcap = a.mcap
        if mcap is None:
            from swarm import config, sim
            from swarm.recording.outputs import write_mcap

            sc = config.load(
                "paper", ["fleet.count=50", "scenario.dt_s=0.1", "solver.trace_tick=-1"]
            )
            t = time.perf_counter()
            res = sim.run(sc)
            out["sim_50_uav_s"] = time.perf_counter() - t
            mcap = write_mcap(res, tmp / "fifty.mcap")
        r = replay_compare(mcap, tmp, a.old_rev or old_revision(), a.pairs)
        out.update(r)
        what = f"{r['uavs']} UAVs x {r['ticks']} ticks"
        rows += [
            (f"{what}: MCAP size [MB]", f"{r['mcap_mb']:.1f}"),
            (f"{what}: replay into .rrd, old loader [s]", f"{r['replay_old_median_s']:.2f}"),
            (f"{what}: replay into .rrd, mcap reader [s]", f"{r['replay_new_median_s']:.2f}"),
            (f"{what}: replay new / old (median of {a.pairs})", f"{r['replay_ratio_new_old']:.3f}"),
            (f"{what}: the same, one reading process", f"{r['replay_ratio_new_1_old']:.3f}"),
        ]
    width = max(len(k) for k, _ in rows)
    print(f"{'measure':<{width}} {'value':>10}")
    for k, v in rows:
        print(f"{k:<{width}} {v:>10}")
    print(json.dumps(out))
    if a.json:
        a.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
