"""The sweep's printed summary: median, p95 and max of the error metrics per grid point."""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np
import pyarrow as pa

from swarm.sweeps._table import is_timing, roles_of

_ERROR = re.compile(r"error|(^|[._])ratio([._]|$)")  # not "iterations", "separation"


def error_metrics(table: pa.Table) -> list[str]:
    """The numeric metric columns named for an error or a ratio (per UAV first, then per
    run), wall-clock columns left out."""
    roles = roles_of(table)
    out = []
    for name in [*roles["per_uav"], *roles["per_run"]]:
        if _ERROR.search(name) and not is_timing(name):
            kind = table.schema.field(name).type
            if pa.types.is_floating(kind) or pa.types.is_integer(kind):
                out.append(name)
    return out


def grid_columns(table: pa.Table) -> list[str]:
    """The parameter columns that vary over the table (seed excepted): the grid's."""
    roles = roles_of(table)
    return [
        c
        for c in roles["params"]
        if c not in ("seed", "faults") and len(set(table.column(c).to_pylist())) > 1
    ]


def groups(table: pa.Table, columns: Sequence[str]) -> list[tuple[tuple, np.ndarray]]:
    """(values of ``columns``, row indices) per grid point, in first-seen order."""
    keys = list(zip(*(table.column(c).to_pylist() for c in columns), strict=True))
    if not columns:
        return [((), np.arange(table.num_rows))] if table.num_rows else []
    order: dict[tuple, list[int]] = {}
    for i, k in enumerate(keys):
        order.setdefault(k, []).append(i)
    return [(k, np.asarray(v)) for k, v in order.items()]


def label(columns: Sequence[str], key: tuple) -> str:
    return " ".join(f"{c}={v}" for c, v in zip(columns, key, strict=True)) or "(all runs)"


def stats(table: pa.Table, metrics: Sequence[str] | None = None) -> list[dict]:
    """Per grid point and metric: runs, values, median, p95 and max (NaN-free values; a
    per-UAV metric over runs x UAVs, a per-run metric over runs)."""
    metrics = error_metrics(table) if metrics is None else list(metrics)
    per_run = set(roles_of(table)["per_run"])
    cols = grid_columns(table)
    first_row = np.asarray(table.column("uav_index").to_pylist()) == 0
    out = []
    for key, idx in groups(table, cols):
        runs = int(first_row[idx].sum())
        for m in metrics:
            sel = idx[first_row[idx]] if m in per_run else idx
            v = np.asarray(table.column(m).take(pa.array(sel)).to_pylist(), dtype=float)
            v = v[np.isfinite(v)]
            q = (np.median(v), np.percentile(v, 95), v.max()) if len(v) else (np.nan,) * 3
            out.append(
                {
                    "point": label(cols, key),
                    "metric": m,
                    "runs": runs,
                    "n": len(v),
                    "median": q[0],
                    "p95": q[1],
                    "max": q[2],
                }
            )
    return out


def format_stats(rows: Sequence[dict]) -> str:
    """The stats as a fixed-width text table."""
    if not rows:
        return "no runs"
    w_point = max(10, *(len(r["point"]) for r in rows))
    w_metric = max(6, *(len(r["metric"]) for r in rows))
    head = (
        f"{'grid point':<{w_point}}  {'metric':<{w_metric}}  {'runs':>5}  {'n':>6}  "
        f"{'median':>10}  {'p95':>10}  {'max':>10}"
    )
    lines = [head]
    for r in rows:
        lines.append(
            f"{r['point']:<{w_point}}  {r['metric']:<{w_metric}}  {r['runs']:>5}  {r['n']:>6}  "
            f"{r['median']:10.4g}  {r['p95']:10.4g}  {r['max']:10.4g}"
        )
    return "\n".join(lines)
