"""Run metrics: tracking-error RMS, separation, violations, solver statistics.

Pure functions of per-tick arrays, so the same numbers come from a live run, the in-process
simulation or a recording.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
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

    @property
    def string_stability_ratios(self) -> list[float]:
        """(N - 1,) RMS error ratio of each follower to its predecessor (see
        :func:`string_stability_ratios`), over `uavs` in their order (the chain's for a run
        whose membership does not change)."""
        return string_stability_ratios([u.rms_error_m for u in self.uavs])

    @property
    def string_stability_max_ratio(self) -> float:
        """The largest of :attr:`string_stability_ratios` (NaN for fewer than 2 UAVs)."""
        return max_string_ratio(self.string_stability_ratios)

    def to_dict(self) -> dict:
        """The fields as a JSON-ready dict, plus the derived ``string_stability_ratios``
        and ``string_stability_max_ratio``."""
        out = asdict(self)
        out["string_stability_ratios"] = self.string_stability_ratios
        out["string_stability_max_ratio"] = self.string_stability_max_ratio
        return out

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


# Below this many UAVs all pairs of a tick are compared at once; above, a KD-tree per tick
# finds the candidate pairs (the all-pairs array is K N^2: 2 GB for N = 1000, K = 240).
_BRUTE_FORCE_MAX_N = 64


def string_stability_ratios(rms_error_m: Sequence[float]) -> list[float]:
    """RMS tracking-error ratio between consecutive UAVs along the chain.

    In the leader-follower chain each follower i tracks the broadcast state of its
    predecessor i - 1 (the leader tracks the mission trajectory), so a tracking error of
    UAV i - 1 is a disturbance on UAV i's reference. The chain is *string stable* when such
    errors are not amplified as they propagate down the chain: ‖e_i‖ <= ‖e_{i-1}‖ for every
    i, in some signal norm of the position tracking error e_i(t) = (x_e, y_e) of UAV i (the
    paper's eq 6 in the body frame). The norm here is the RMS over the run's ticks,
    ``rms_error_m`` of :class:`UavMetrics` (sqrt(mean_k ‖e_i(k)‖²), the discrete L2 norm
    divided by sqrt(K)), and the measure is

        r_i = rms_i / rms_{i-1},   i = 2..N (chain positions, 1 the leader),

    r_i <= 1 for all i meaning no growth along the chain; the maximum of r_i is the worst
    amplification (:func:`max_string_ratio`). A ratio over a zero RMS is inf (0/0: NaN).

    Parameters
    ----------
    rms_error_m : (N,) float [m]
        Each UAV's RMS position error, in chain order.

    Returns
    -------
    list of float, length max(N - 1, 0)
        r_2 .. r_N (dimensionless).
    """
    rms = np.asarray(rms_error_m, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        return [float(r) for r in rms[1:] / rms[:-1]]


def max_string_ratio(ratios: Sequence[float]) -> float:
    """The largest string-stability ratio (NaN ones ignored); NaN if there is none."""
    vals = [r for r in ratios if not math.isnan(r)]
    return max(vals) if vals else float("nan")


def min_separation(positions_m: np.ndarray) -> float:
    """Smallest distance between any two UAVs at any tick. positions_m : (K, N, 2) [m]
    (NaN where a UAV is absent).

    Each distance is ``np.hypot`` of the coordinate differences, so the value is the same
    whether all pairs are compared (N <= 64) or a KD-tree picks the candidate pairs: per tick
    every pair within the tree's nearest-neighbour distance (plus a relative 1e-9, more than
    the tree's rounding) is measured with hypot and the smallest taken."""
    n = positions_m.shape[1]
    if n < 2:
        return float("inf")
    if n <= _BRUTE_FORCE_MAX_N:
        return _min_separation_pairs(positions_m)
    from scipy.spatial import cKDTree

    best = float("inf")
    for p in positions_m:
        p = p[np.isfinite(p).all(axis=1)]
        if len(p) < 2:
            continue
        tree = cKDTree(p)
        d, _ = tree.query(p, k=2)
        nearest = float(d[:, 1].min())
        if not np.isfinite(nearest):
            continue
        pairs = tree.query_pairs(nearest * (1 + 1e-9) + 1e-300, output_type="ndarray")
        diff = p[pairs[:, 0]] - p[pairs[:, 1]]
        best = min(best, float(np.hypot(diff[:, 0], diff[:, 1]).min()))
    return best


def _min_separation_pairs(positions_m: np.ndarray) -> float:
    """min_separation comparing all pairs of every tick (a block of ticks at a time)."""
    n = positions_m.shape[1]
    iu = np.triu_indices(n, 1)
    best = float("inf")
    step = max(1, 2_000_000 // (n * n))
    for k0 in range(0, positions_m.shape[0], step):
        block = positions_m[k0 : k0 + step]
        diff = block[:, :, None, :] - block[:, None, :, :]
        vals = np.hypot(diff[..., 0], diff[..., 1])[:, iu[0], iu[1]]
        if np.isfinite(vals).any():
            best = min(best, float(np.nanmin(vals)))
    return best


def format_table(summary: RunSummary) -> str:
    """The summary as a fixed-width text table; ``rms/pred``: the string-stability ratio
    (:func:`string_stability_ratios`) of each follower."""
    head = (
        f"scenario {summary.scenario}  solver {summary.solver}  ticks {summary.ticks}  "
        f"wall {summary.wall_time_s:.3f} s  min separation {summary.min_separation_m:.2f} m  "
        f"max string ratio {summary.string_stability_max_ratio:.3f}\n"
    )
    cols = (
        "uav  rms [m]   rms 2nd half [m]  final [m]   max u viol  iters p50/p99/max"
        "   solve p50/p99 [us]  rms/pred"
    )
    lines = [head + cols]
    ratios = ["", *(f"{r:8.3f}" for r in summary.string_stability_ratios)]
    for u, ratio in zip(summary.uavs, ratios, strict=True):
        line = (
            f"{u.id:>3}  {u.rms_error_m:8.4f}  {u.rms_error_second_half_m:16.3e}  "
            f"{u.final_error_m:9.3e}  {u.max_u_violation:10.2e}  "
            f"{u.solver_iterations_p50:5.0f}/{u.solver_iterations_p99:5.0f}/{u.solver_iterations_max:<6d}"
            f"  {u.solve_time_p50_s * 1e6:7.1f}/{u.solve_time_p99_s * 1e6:7.1f}  {ratio:>8}"
        )
        lines.append(line.rstrip())
    return "\n".join(lines)
