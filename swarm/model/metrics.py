"""Run metrics: tracking-error RMS, separation, violations, solver statistics.

Pure functions of per-tick arrays, so the same numbers come from a live run, the in-process
simulation or a recording.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class UavMetrics:
    id: int
    rms_error_m: float
    rms_error_second_half_m: float
    final_error_m: float
    max_u_violation: float
    solver_iterations_p50: float
    solver_iterations_p99: float
    solver_iterations_max: int
    solve_time_p50_s: float
    solve_time_p99_s: float


@dataclass(frozen=True)
class RunSummary:
    scenario: str
    solver: str
    ticks: int
    wall_time_s: float
    min_separation_m: float
    uavs: list[UavMetrics]

    def to_dict(self) -> dict:
        return asdict(self)

    def uav(self, uav_id: int) -> UavMetrics:
        return next(u for u in self.uavs if u.id == uav_id)


def _pct(a: np.ndarray, q: float) -> float:
    return float(np.percentile(a, q)) if len(a) else float("nan")


def uav_metrics(
    uav_id: int,
    t_s: np.ndarray,
    err_xy_m: np.ndarray,
    u: np.ndarray,
    u_min: np.ndarray,
    u_max: np.ndarray,
    iterations: np.ndarray,
    solve_time_s: np.ndarray,
    duration_s: float,
    mpc_ran: np.ndarray | None = None,
) -> UavMetrics:
    """Metrics of one UAV from its ticks.

    t_s : (K,) tick times [s]; err_xy_m : (K, 2) [x_e, y_e] [m]; u : (K, 2) MPC input;
    u_min, u_max : (2,); iterations : (K,); solve_time_s : (K,). The second half is
    t >= duration_s / 2 (the paper's 100-200 s). mpc_ran : (K,) bool, False where the
    approach law flew instead of the MPC (swarm.control.approach): the input violation and the
    solver's figures are the MPC's, over the other ticks (default: all).
    """
    if mpc_ran is not None:
        ran = np.asarray(mpc_ran, dtype=bool)
        u, iterations, solve_time_s = u[ran], iterations[ran], solve_time_s[ran]
    dist = np.hypot(err_xy_m[:, 0], err_xy_m[:, 1])
    half = t_s >= 0.5 * duration_s
    viol = np.maximum(np.maximum(u - u_max, u_min - u), 0.0) if len(u) else np.zeros((0, 2))
    return UavMetrics(
        id=int(uav_id),
        rms_error_m=float(np.sqrt(np.mean(dist**2))) if len(dist) else float("nan"),
        rms_error_second_half_m=(
            float(np.sqrt(np.mean(dist[half] ** 2))) if half.any() else float("nan")
        ),
        final_error_m=float(dist[-1]) if len(dist) else float("nan"),
        max_u_violation=float(viol.max()) if viol.size else 0.0,
        solver_iterations_p50=_pct(iterations, 50),
        solver_iterations_p99=_pct(iterations, 99),
        solver_iterations_max=int(iterations.max()) if len(iterations) else 0,
        solve_time_p50_s=_pct(solve_time_s, 50),
        solve_time_p99_s=_pct(solve_time_s, 99),
    )


def min_separation(positions_m: np.ndarray) -> float:
    """Smallest distance between any two UAVs at any tick. positions_m : (K, N, 2) [m]
    (NaN where a UAV is absent)."""
    n = positions_m.shape[1]
    if n < 2:
        return float("inf")
    diff = positions_m[:, :, None, :] - positions_m[:, None, :, :]
    d = np.hypot(diff[..., 0], diff[..., 1])
    iu = np.triu_indices(n, 1)
    vals = d[:, iu[0], iu[1]]
    return float(np.nanmin(vals)) if np.isfinite(vals).any() else float("inf")


def format_table(summary: RunSummary) -> str:
    """The summary as a fixed-width text table."""
    head = (
        f"scenario {summary.scenario}  solver {summary.solver}  ticks {summary.ticks}  "
        f"wall {summary.wall_time_s:.3f} s  min separation {summary.min_separation_m:.2f} m\n"
    )
    cols = (
        "uav  rms [m]   rms 2nd half [m]  final [m]   max u viol  iters p50/p99/max"
        "   solve p50/p99 [us]"
    )
    lines = [head + cols]
    for u in summary.uavs:
        lines.append(
            f"{u.id:>3}  {u.rms_error_m:8.4f}  {u.rms_error_second_half_m:16.3e}  "
            f"{u.final_error_m:9.3e}  {u.max_u_violation:10.2e}  "
            f"{u.solver_iterations_p50:5.0f}/{u.solver_iterations_p99:5.0f}/{u.solver_iterations_max:<6d}"
            f"  {u.solve_time_p50_s * 1e6:7.1f}/{u.solve_time_p99_s * 1e6:7.1f}"
        )
    return "\n".join(lines)
