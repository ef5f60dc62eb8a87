"""``swarm report RUN.mcap --out DIR``: the paper's figures and a metrics table from a recording.

Figures (PNG, matplotlib Agg), from the recorded messages only:
- `fig06_trajectories.png`: x-y paths of every UAV and the leader's reference, start and end
  poses (paper Fig 6);
- `fig07_control_inputs.png`: commanded v and omega per UAV (Fig 7);
- `fig08_tracking_errors.png`: x_e, y_e, theta_e per UAV (Fig 8);
- `fig09_network_convergence.png`: the network's state trajectory of the traced tick (Fig 9;
  from the NetworkTrace; a recording without one shows the solver residual per tick instead);
- `fig10_control_inputs_disturbance.png`: v, omega with the disturbance d and its estimate
  d_hat per UAV (Fig 10: meaningful for a disturbed scenario such as paper-disturbed);
- `fig11_tracking_errors_disturbance.png`: tracking distance (log scale) and the estimation
  error d - d_hat per UAV (Fig 11, same remark);
- `solver.png`: iterations, residual and solve time per tick;
- `string_stability.png` (STRING_FIGURE): each UAV's RMS error along the chain and the ratio
  to its predecessor's (`swarm.model.metrics.string_stability_ratios`; <= 1: no growth).
`metrics.md`: the metrics recomputed from the recording (`swarm.model.metrics`), next to the
run's own RunSummary when the recording holds one.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np

from swarm.recording.arrays import Recording, load_recording, recompute_summary
from swarm.recording.reader import RecordingError, cli_reading
from swarm.wire import messages as msg

__all__ = ["FIGURES", "STRING_FIGURE", "main", "metrics_markdown", "write_report"]

FIGURES = (
    "fig06_trajectories.png",
    "fig07_control_inputs.png",
    "fig08_tracking_errors.png",
    "fig09_network_convergence.png",
    "fig10_control_inputs_disturbance.png",
    "fig11_tracking_errors_disturbance.png",
    "solver.png",
)
STRING_FIGURE = "string_stability.png"
"""The string-stability figure, written after FIGURES."""


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _plt().close(fig)
    return path


def _label(rec: Recording, j: int) -> str:
    uid = rec.uav_ids[j]
    return "UAV 1 (leader)" if j == 0 else f"UAV {uid}"


def _fig_trajectories(rec: Recording, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 7))
    pose = rec.pose if np.isfinite(rec.pose[..., 0]).any() else rec.meas
    if rec.uav_ids:
        ref = rec.ref[:, 0, :2]
        ok = np.isfinite(ref).all(axis=1)
        ax.plot(ref[ok, 0], ref[ok, 1], "k--", lw=1, label="reference")
    for j in range(len(rec.uav_ids)):
        xy = pose[:, j, :2]
        ok = np.isfinite(xy).all(axis=1)
        if not ok.any():
            continue
        (line,) = ax.plot(xy[ok, 0], xy[ok, 1], lw=1.2, label=_label(rec, j))
        first, last = np.flatnonzero(ok)[[0, -1]]
        for k, marker in ((first, "o"), (last, ">")):
            ax.plot(*xy[k], marker, color=line.get_color())
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(f"Trajectories ({rec.run_id})")
    return _save(fig, path)


def _per_uav(ax, rec: Recording, values: np.ndarray, t: np.ndarray, ylabel: str, **kw) -> None:
    for j in range(len(rec.uav_ids)):
        v = values[:, j]
        ok = np.isfinite(v)
        ax.plot(t[ok], v[ok], lw=1, label=_label(rec, j), **kw)
    ax.set_ylabel(ylabel)
    ax.grid(True, alpha=0.3)


def _fig_inputs(rec: Recording, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    _per_uav(axes[0], rec, rec.cmd[..., 0], rec.t_s, "v [m/s]")
    _per_uav(axes[1], rec, rec.cmd[..., 1], rec.t_s, "omega [rad/s]")
    axes[1].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Control inputs")
    return _save(fig, path)


def _fig_errors(rec: Recording, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    for i, name in enumerate(("x_e [m]", "y_e [m]", "theta_e [rad]")):
        _per_uav(axes[i], rec, rec.err[..., i], rec.t_s, name)
    axes[2].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Tracking errors")
    return _save(fig, path)


def _fig_network(rec: Recording, path: Path) -> Path:
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 5))
    if rec.trace is not None and rec.trace.size:
        it = np.arange(rec.trace.shape[0])
        ax.plot(it, rec.trace, lw=0.8, marker="." if len(it) < 50 else None)
        ax.set_xlabel("network iteration")
        ax.set_ylabel("state")
        ax.set_title(
            f"Network state trajectory, UAV {rec.trace_uav} tick {rec.trace_tick} "
            f"({rec.trace.shape[1]} states, {rec.trace.shape[0]} iterations)"
        )
    else:
        _per_uav(ax, rec, rec.residual, rec.t_s, "solver residual")
        ax.set_yscale("symlog", linthresh=1e-12)
        ax.set_xlabel("t [s]")
        ax.set_title("No NetworkTrace recorded: solver residual per tick")
        ax.legend(fontsize=8)
    ax.grid(True, alpha=0.3)
    return _save(fig, path)


def _fig_inputs_disturbance(rec: Recording, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(8, 10), sharex=True)
    _per_uav(axes[0], rec, rec.cmd[..., 0], rec.t_s, "v [m/s]")
    _per_uav(axes[1], rec, rec.cmd[..., 1], rec.t_s, "omega [rad/s]")
    d = rec.d[: rec.ticks]  # a sim's extra final PlantState has no disturbance
    td = np.arange(d.shape[0]) * rec.dt_s
    for i, name in enumerate(("d_v [m/s]", "d_omega [rad/s]")):
        ax = axes[2 + i]
        for j in range(len(rec.uav_ids)):
            (line,) = ax.plot(td, d[:, j, i], lw=1, label=f"d {_label(rec, j)}")
            ax.plot(rec.t_s, rec.d_hat[:, j, i], ":", lw=1.2, color=line.get_color(), label="d_hat")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    axes[2].legend(fontsize=7, ncol=2)
    axes[0].legend(fontsize=8)
    axes[3].set_xlabel("t [s]")
    axes[0].set_title("Control inputs under disturbance; d (solid) and d_hat (dotted)")
    return _save(fig, path)


def _fig_errors_disturbance(rec: Recording, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    dist = np.hypot(rec.err[..., 0], rec.err[..., 1])
    _per_uav(axes[0], rec, np.maximum(dist, 1e-16), rec.t_s, "|(x_e, y_e)| [m]")
    axes[0].set_yscale("log")
    k = min(rec.d.shape[0], rec.ticks)
    est = rec.d[:k] - rec.d_hat[:k]
    _per_uav(axes[1], rec, est[..., 0], rec.t_s[:k], "d_v - d_hat_v [m/s]")
    _per_uav(axes[2], rec, est[..., 1], rec.t_s[:k], "d_omega - d_hat_omega [rad/s]")
    axes[2].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Tracking error and disturbance estimation error")
    return _save(fig, path)


def _fig_solver(rec: Recording, path: Path) -> Path:
    plt = _plt()
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    _per_uav(axes[0], rec, rec.iterations, rec.t_s, "iterations")
    _per_uav(axes[1], rec, np.maximum(rec.residual, 1e-18), rec.t_s, "residual")
    axes[1].set_yscale("log")
    _per_uav(axes[2], rec, rec.solve_time_s * 1e3, rec.t_s, "solve time [ms]")
    axes[2].set_xlabel("t [s]")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Solver")
    return _save(fig, path)


def _fig_string_stability(rec: Recording, path: Path) -> Path:
    s = recompute_summary(rec)
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    pos = np.arange(1, len(s.uavs) + 1)
    axes[0].plot(pos, [u.rms_error_m for u in s.uavs], "o-")
    axes[0].set_ylabel("RMS error [m]")
    axes[0].set_title(f"String stability: max ratio {_fmt(s.string_stability_max_ratio)}")
    axes[1].plot(pos[1:], s.string_stability_ratios, "o-", label="rms_i / rms_(i-1)")
    axes[1].axhline(1.0, color="k", ls="--", lw=0.8, label="1: no growth")
    axes[1].set_ylabel("ratio")
    axes[1].set_xlabel("position in the chain (1 = leader)")
    axes[1].legend(fontsize=8)
    return _save(fig, path)


def _fmt(x: float) -> str:
    if isinstance(x, int):
        return str(x)
    if not math.isfinite(x):
        return "n/a"
    return f"{x:.4g}"


def _same(recomputed: float, recorded: float) -> bool:
    """One metric, recomputed and as the run reported it (both missing counts as the same)."""
    got, want = recomputed, msg.metric_from_wire(recorded)
    if math.isnan(got) or math.isnan(want):
        return math.isnan(got) and math.isnan(want)
    return math.isclose(got, want, rel_tol=1e-9, abs_tol=1e-12)


def metrics_markdown(rec: Recording) -> str:
    """The recomputed metrics as a markdown table (and the recorded RunSummary's, if any)."""
    s = recompute_summary(rec)
    lines = [
        f"# Run {rec.run_id}",
        "",
        f"scenario `{s.scenario}`, solver `{s.solver}`, {s.ticks} ticks, "
        f"min separation {_fmt(s.min_separation_m)} m, recording `{rec.path.name}`",
        "",
        f"String stability (RMS error ratio to the predecessor, <= 1: no growth along the "
        f"chain): max {_fmt(s.string_stability_max_ratio)}.",
        "",
        "Recomputed from the recording (swarm.model.metrics):",
        "",
        "| UAV | RMS error [m] | RMS 2nd half [m] | final [m] | max u violation "
        "| iters p50 / p99 / max | solve p50 / p99 [us] | RMS / predecessor |",
        "|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    # The leader has no predecessor; a recording with no UAV at all has no row.
    ratios = ["-", *(_fmt(r) for r in s.string_stability_ratios)][: len(s.uavs)]
    for u, ratio in zip(s.uavs, ratios, strict=True):
        lines.append(
            f"| {u.id} | {_fmt(u.rms_error_m)} | {_fmt(u.rms_error_second_half_m)} "
            f"| {_fmt(u.final_error_m)} | {_fmt(u.max_u_violation)} "
            f"| {_fmt(u.solver_iterations_p50)} / {_fmt(u.solver_iterations_p99)} / "
            f"{u.solver_iterations_max} | {_fmt(u.solve_time_p50_s * 1e6)} / "
            f"{_fmt(u.solve_time_p99_s * 1e6)} | {ratio} |"
        )
    if rec.summary is not None:
        rs = rec.summary
        lines += [
            "",
            f"The run's own RunSummary: {rs.ticks} ticks, min separation "
            f"{_fmt(rs.min_separation_m)} m, command misses {rs.command_misses}, "
            f"departures {rs.departures}, wall time {_fmt(rs.wall_time_s)} s.",
            "",
            "| UAV | RMS error [m] | RMS 2nd half [m] | final [m] | matches recomputed |",
            "|---:|---:|---:|---:|:---:|",
        ]
        mine = {u.id: u for u in s.uavs}
        for u in rs.uavs:
            m = mine.get(u.uav_id)
            same = m is not None and all(
                _same(a, b)
                for a, b in (
                    (m.rms_error_m, u.rms_error_m),
                    (m.rms_error_second_half_m, u.rms_error_second_half_m),
                    (m.final_error_m, u.final_error_m),
                )
            )
            rms, half, final = (
                _fmt(msg.metric_from_wire(x))
                for x in (u.rms_error_m, u.rms_error_second_half_m, u.final_error_m)
            )
            lines.append(f"| {u.uav_id} | {rms} | {half} | {final} | {'yes' if same else 'NO'} |")
    counts = ", ".join(f"`{t}` {n}" for t, n in sorted(rec.counts.items()))
    lines += ["", f"Messages per topic: {counts}", ""]
    return "\n".join(lines)


def write_report(path: Path, out_dir: Path) -> list[Path]:
    """Every figure of FIGURES, STRING_FIGURE and metrics.md for the recording at `path`, in
    `out_dir`."""
    rec = load_recording(path)
    if not rec.uav_ids:
        raise ValueError("the recording holds no UAV messages")
    out_dir.mkdir(parents=True, exist_ok=True)
    makers = (
        _fig_trajectories, _fig_inputs, _fig_errors, _fig_network, _fig_inputs_disturbance,
        _fig_errors_disturbance, _fig_solver,
    )  # fmt: skip
    paths = [make(rec, out_dir / name) for make, name in zip(makers, FIGURES, strict=True)]
    paths.append(_fig_string_stability(rec, out_dir / STRING_FIGURE))
    md = out_dir / "metrics.md"
    md.write_text(metrics_markdown(rec))
    return [*paths, md]


def main(args: argparse.Namespace) -> int:
    path = Path(args.file)
    if not path.is_file():
        print(f"swarm report: error: no such file: {path}", file=sys.stderr)
        return 2
    try:
        with cli_reading("swarm report"):  # a file cut short: one warning line, then the report
            paths = write_report(path, Path(args.out))
    except RecordingError as exc:  # corrupt or hostile: its message names the file and byte
        print(f"swarm report: error: {exc}", file=sys.stderr)
        return 2
    except ValueError as exc:
        print(f"swarm report: error: {path}: {exc}", file=sys.stderr)
        return 2
    for p in paths:
        print(f"wrote {p}")
    return 0
