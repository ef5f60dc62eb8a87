"""Simulate the paper's scenario and plot every UAV's tracking errors (paper Figs 6-8).

Run it as ``python examples/simulate_paper.py --out errors.png``.
"""

import argparse
import os
import tempfile
from pathlib import Path

import matplotlib

import swarm


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default = Path(tempfile.gettempdir()) / "swarm-paper-errors.png"
    ap.add_argument("--out", type=Path, default=default, help=f"PNG to write ({default})")
    args = ap.parse_args()

    # The shipped scenario: three UAVs, a 500 m circle, 200 s at dt = 0.5 s.
    res = swarm.simulate(swarm.load_scenario("paper"))

    # The summary: exactly what `swarm sim paper --json FILE` writes.
    s = res.summary()
    print(f"{s['scenario']}: {s['ticks']} ticks, min separation {s['min_separation_m']:.2f} m")
    print("uav  rms [m]  rms 2nd half [m]  final [m]  max iterations")
    for u in s["uavs"]:
        rms, half, final = u["rms_error_m"], u["rms_error_second_half_m"], u["final_error_m"]
        print(f"{u['id']:>3}  {rms:7.4f}  {half:16.3e}  {final:9.3e}  {u['solver_iterations_max']}")

    # Plot without a display (a server, CI) through the Agg backend.
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(7, 6))
    # err: (K, N, 3) body-frame errors [x_e m, y_e m, theta_e rad] at the tick times t_s (K,).
    for ax, j, label in zip(axes, range(3), ("x_e [m]", "y_e [m]", "θ_e [rad]"), strict=True):
        for i, uid in enumerate(res.uav_ids):
            ax.plot(res.t_s, res.err[:, i, j], label=f"UAV {uid}")
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="upper right")
    axes[-1].set_xlabel("t [s]")
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=100)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
