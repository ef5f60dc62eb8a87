"""Figures of a sweep's table (``swarm sweep``): error distributions, error against a grid
parameter, error along the chain.

Each takes the table (:class:`pyarrow.Table`, one row per run x UAV, as
``pyarrow.parquet.read_table("DIR/runs.parquet")`` gives it) and writes one PNG.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import matplotlib
import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
from matplotlib.figure import Figure  # no pyplot: no backend chosen, no global figure state
from matplotlib.ticker import MaxNLocator

DEFAULT_METRIC = "rms_error_second_half_m"
MAX_LINES = 10


def _col(table: pa.Table, name: str) -> np.ndarray:
    return np.asarray(table.column(name).to_pylist(), dtype=object)


def _num(table: pa.Table, name: str) -> np.ndarray:
    return np.asarray(
        [np.nan if v is None else v for v in table.column(name).to_pylist()], dtype=float
    )


def _groups(table: pa.Table, columns: Sequence[str]) -> list[tuple[str, np.ndarray]]:
    keys = list(zip(*(table.column(c).to_pylist() for c in columns), strict=True))
    if not columns:
        return [("all runs", np.arange(table.num_rows))]
    out: dict[tuple, list[int]] = {}
    for i, k in enumerate(keys):
        out.setdefault(k, []).append(i)
    return [
        (" ".join(f"{c}={v}" for c, v in zip(columns, k, strict=True)), np.asarray(ix))
        for k, ix in out.items()
    ]


def _log_if_wide(ax, values: np.ndarray) -> None:
    v = values[np.isfinite(values) & (values > 0)]
    if len(v) and v.max() / v.min() > 100:
        ax.set_yscale("log")


def _save(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def error_distribution(
    table: pa.Table, path: Path, *, grid: Sequence[str] = (), metric: str = DEFAULT_METRIC
) -> Path:
    """Box plot of ``metric`` over runs x followers per grid point (the leader tracks its
    virtual reference and hears no predecessor)."""
    followers = table.filter(pc.greater(table.column("uav_index"), 0))
    if followers.num_rows == 0:
        followers = table
    groups = _groups(followers, grid)
    values = _num(followers, metric)
    data = [values[ix][np.isfinite(values[ix])] for _, ix in groups]
    fig = Figure(figsize=(max(5.0, 0.8 * len(groups) + 2), 4.0))
    ax = fig.subplots()
    ax.boxplot(data, showfliers=True)
    ax.set_xticks(
        range(1, len(groups) + 1),
        [g for g, _ in groups],
        rotation=30 if len(groups) > 4 else 0,
        ha="right" if len(groups) > 4 else "center",
    )
    ax.set_ylabel(f"{metric} (followers)")
    ax.set_title("Error distribution per grid point")
    _log_if_wide(ax, values)
    fig.tight_layout()
    return _save(fig, path)


def error_vs_parameter(
    table: pa.Table,
    path: Path,
    parameter: str,
    *,
    grid: Sequence[str] = (),
    metric: str = DEFAULT_METRIC,
    worst: bool = True,
) -> Path:
    """``metric`` against a numeric grid parameter: the median and the p5-p95 band over the
    runs, one line per combination of the other grid columns. ``worst``: each run's worst
    UAV (a reliability curve), else every UAV's row."""
    others = [c for c in grid if c != parameter]
    fig = Figure(figsize=(6.0, 4.0))
    ax = fig.subplots()
    run_ids = _col(table, "run_id")
    for label, ix in _groups(table, others)[:MAX_LINES]:
        x, y = _num(table, parameter)[ix], _num(table, metric)[ix]
        if worst:  # one value per run: its worst UAV
            best: dict[str, tuple[float, float]] = {}
            for rid, xi, yi in zip(run_ids[ix], x, y, strict=True):
                if rid not in best or yi > best[rid][1]:
                    best[rid] = (xi, yi)
            x, y = np.array([v[0] for v in best.values()]), np.array([v[1] for v in best.values()])
        xs = np.unique(x[np.isfinite(x)])
        rows = [y[(x == xv) & np.isfinite(y)] for xv in xs]
        keep = [i for i, r in enumerate(rows) if len(r)]
        xs = xs[keep]
        med = np.array([np.median(rows[i]) for i in keep])
        lo = np.array([np.percentile(rows[i], 5) for i in keep])
        hi = np.array([np.percentile(rows[i], 95) for i in keep])
        (line,) = ax.plot(xs, med, "o-", label=f"median {label}" if others else "median")
        ax.fill_between(
            xs, lo, hi, color=line.get_color(), alpha=0.2, label="p5-p95" if not others else None
        )
    ax.set_xlabel(parameter)
    ax.set_ylabel(f"{metric} ({'worst UAV of each run' if worst else 'each UAV'})")
    ax.set_title(f"{metric} against {parameter}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    _log_if_wide(ax, _num(table, metric))
    fig.tight_layout()
    return _save(fig, path)


def error_along_chain(
    table: pa.Table, path: Path, *, grid: Sequence[str] = (), metric: str = DEFAULT_METRIC
) -> Path:
    """``metric`` against the UAV's place in the chain (0 the leader): the median and the
    p5-p95 band over runs, one line per grid point. A string-stable chain keeps it flat."""
    fig = Figure(figsize=(6.5, 4.0))
    ax = fig.subplots()
    idx_all, y_all = _num(table, "uav_index"), _num(table, metric)
    groups = _groups(table, grid)
    colors = matplotlib.colormaps["viridis"](np.linspace(0, 0.9, min(len(groups), MAX_LINES)))
    step = max(1, int(np.ceil(len(groups) / MAX_LINES)))
    for color, (label, ix) in zip(colors, groups[::step], strict=False):
        idx, y = idx_all[ix], y_all[ix]
        xs = np.unique(idx)
        rows = [y[(idx == i) & np.isfinite(y)] for i in xs]
        keep = [i for i, r in enumerate(rows) if len(r)]
        xs = xs[keep]
        med = np.array([np.median(rows[i]) for i in keep])
        ax.plot(xs, med, "-", color=color, label=label, marker="o" if len(xs) < 30 else None)
        if any(len(rows[i]) > 1 for i in keep):
            ax.fill_between(
                xs,
                [np.percentile(rows[i], 5) for i in keep],
                [np.percentile(rows[i], 95) for i in keep],
                color=color,
                alpha=0.15,
            )
    ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    ax.set_xlabel("UAV index along the chain (0: leader)")
    ax.set_ylabel(metric)
    ax.set_title(f"{metric} along the chain")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    _log_if_wide(ax, y_all)
    fig.tight_layout()
    return _save(fig, path)


def write_figures(
    table: pa.Table, out_dir: Path, *, grid: Sequence[str] = (), metric: str = DEFAULT_METRIC
) -> list[Path]:
    """Every figure of a sweep into ``out_dir``: ``error_distribution.png``,
    ``error_vs_<column>.png`` for each numeric grid column, ``error_along_chain.png``."""
    if table.num_rows == 0 or metric not in table.column_names:
        return []
    out_dir = Path(out_dir)
    paths = [
        error_distribution(table, out_dir / "error_distribution.png", grid=grid, metric=metric)
    ]
    for col in grid:
        kind = table.schema.field(col).type
        if (pa.types.is_floating(kind) or pa.types.is_integer(kind)) and len(
            set(table.column(col).to_pylist())
        ) > 1:
            safe = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in col)
            paths.append(
                error_vs_parameter(
                    table, out_dir / f"error_vs_{safe}.png", col, grid=grid, metric=metric
                )
            )
    paths.append(
        error_along_chain(table, out_dir / "error_along_chain.png", grid=grid, metric=metric)
    )
    return paths
