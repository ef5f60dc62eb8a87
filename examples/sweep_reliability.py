"""Sweep the state-message drop rate and the chain length: a reliability curve, string stability.

Run it as ``python examples/sweep_reliability.py`` (small: seconds) or with ``--full`` (drop
rate 0, 0.1, ..., 0.5 x 50 seeds of paper-disturbed; chains of 3 to 100 UAVs through
line-gust's gust: minutes), which writes docs/figures/sweep_{reliability,chain_length}.png.
"""

import argparse
import tempfile
from pathlib import Path

import swarm
from swarm.viz.sweep_plots import error_along_chain, error_vs_parameter

FIGURES = Path(__file__).resolve().parents[1] / "docs" / "figures"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full", action="store_true", help=f"the full size, figures to {FIGURES}")
    full = ap.parse_args().full
    out = FIGURES if full else Path(tempfile.gettempdir())
    short = {} if full else {"scenario.duration_s": 20}  # the default: 20 s runs
    workers = None if full else 1  # None: one worker process per CPU

    # One run per seed and drop rate: seeds 0-49 seed the fault streams (the sinusoid is fixed).
    rates = "0,0.1,0.2,0.3,0.4,0.5" if full else "0,0.25,0.5"
    rel = swarm.sweep("paper-disturbed", seeds="0:50" if full else "0:2", overrides=short,
                      grid={"fault": f"drop:state:p={rates}"}, workers=workers)  # fmt: skip
    print(rel.format(["rms_error_second_half_m"]))
    path = error_vs_parameter(rel.table, out / "sweep_reliability.png", "drop:state:p",
                              grid=["drop:state:p"])  # fmt: skip
    print(f"wrote {path}")

    # line-gust is deterministic: one run per chain length. A string-stable chain does not
    # amplify the gust's error from UAV to UAV. UAV i spawns i x 25 m behind: a 400 s run, the
    # gust at 340 s, so the second half (the metric's) holds the gust, not the catching up.
    counts = [3, 5, 10, 20, 50, 100] if full else [3, 6]
    late = {"scenario.duration_s": 400.0, "disturbance.gust_start_s": 340.0}
    gust = late if full else {**short, "disturbance.gust_start_s": 10.0}
    chain = swarm.sweep("line-gust", grid={"fleet.count": counts}, overrides=gust,
                        workers=workers)  # fmt: skip
    print(chain.format(["rms_error_second_half_m"]))  # the second half: the gust's
    path = error_along_chain(chain.table, out / "sweep_chain_length.png", grid=["fleet.count"])
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
