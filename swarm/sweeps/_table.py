"""The sweep's table: one row per run x UAV, parameters and every metric of the summary.

A run's :meth:`~swarm.sim.result.SimResult.summary` is flattened generically, whatever keys it
has: each dict in ``uavs`` gives the per-UAV columns (``id`` as ``uav_id``), every other
scalar the per-run columns (repeated on each UAV's row), nested dicts with dotted names
(``faults.injected.dropped``). A list of N numbers beside ``uavs`` is a per-UAV column, a
list of N - 1 (one per link of the chain) goes on each link's downstream UAV (the leader's
row null); other lists (the per-injector detail) are left out. The roles of the columns are
kept in the Parquet schema's metadata (``swarm.sweep``), so readers need not guess.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from swarm.config.scenario import ConfigError

META_KEY = b"swarm.sweep"
ROLES = ("params", "per_run", "per_uav")
INDEX_COLUMNS = ("run_id", "uav_index", "uav_id")


def is_timing(column: str) -> bool:
    """A wall-clock measurement (``wall_time_s``, ``solve_time_p50_s``): the one kind of
    column that differs between two runs of the same job."""
    return "time" in column and column.endswith("_s")


def _scalar(v: Any) -> bool:
    return v is None or isinstance(v, bool | int | float | str)


def _flatten(prefix: str, value: Any, out: dict[str, Any], lists: dict[str, list]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out, lists)
    elif isinstance(value, list | tuple):
        if all(_scalar(v) and not isinstance(v, str) for v in value):
            lists[prefix] = list(value)
    elif _scalar(value):
        out[prefix] = value


def rows_of(
    params: dict[str, Any], run_id: str, summary: dict[str, Any]
) -> tuple[list[dict], dict]:
    """The table rows of one run (one per UAV, chain order) and the roles of its columns."""
    uavs = list(summary.get("uavs") or [])
    n = len(uavs)
    run_cols: dict[str, Any] = {}
    run_lists: dict[str, list] = {}
    for key, value in summary.items():
        if key != "uavs":
            _flatten(key, value, run_cols, run_lists)
    per_uav: list[dict[str, Any]] = []
    for u in uavs:
        flat: dict[str, Any] = {}
        _flatten("", u, flat, {})
        flat["uav_id"] = flat.pop("id", None)
        per_uav.append(flat)
    for key, seq in run_lists.items():
        if len(seq) == n:
            for row, v in zip(per_uav, seq, strict=True):
                row[key] = v
        elif n > 1 and len(seq) == n - 1:  # one value per link: on the downstream UAV
            per_uav[0][key] = None
            for row, v in zip(per_uav[1:], seq, strict=True):
                row[key] = v
    taken = {*params, *INDEX_COLUMNS}
    named_run: dict[str, Any] = {}
    for key, value in run_cols.items():
        if key in params and params[key] == value:
            continue  # the summary's scenario name and solver: already parameters
        named_run[f"run.{key}" if key in taken else key] = value
    rows = []
    for i, u in enumerate(per_uav):
        row = {"run_id": run_id, **params, "uav_index": i, "uav_id": u.pop("uav_id")}
        row.update({(f"uav.{k}" if k in taken or k in named_run else k): v for k, v in u.items()})
        row.update(named_run)
        rows.append(row)
    skip = {*params, *named_run, *INDEX_COLUMNS}
    uav_keys = [k for k in rows[0] if k not in skip] if rows else []
    roles = {"params": list(params), "per_run": list(named_run), "per_uav": uav_keys}
    return rows, roles


def merge_roles(a: dict, b: dict) -> dict:
    return {r: list(dict.fromkeys([*a.get(r, []), *b.get(r, [])])) for r in ROLES}


def to_table(rows: Sequence[dict], roles: dict) -> pa.Table:
    """Rows (dicts, keys in any subset) as one Arrow table, the columns in first-seen order."""
    names = list(dict.fromkeys(k for r in rows for k in r))
    cols = {}
    for name in names:
        values = [r.get(name) for r in rows]
        try:
            cols[name] = pa.array(values)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: kept as text
            cols[name] = pa.array([None if v is None else str(v) for v in values])
    table = pa.table(cols) if cols else pa.table({"run_id": pa.array([], pa.string())})
    return with_roles(table, roles)


def with_roles(table: pa.Table, roles: dict) -> pa.Table:
    return table.replace_schema_metadata({META_KEY: json.dumps(roles).encode()})


def roles_of(table: pa.Table) -> dict:
    """The column roles (``params``, ``per_run``, ``per_uav``) kept in the schema metadata."""
    meta = (table.schema.metadata or {}).get(META_KEY)
    roles = json.loads(meta) if meta else {}
    return {r: [c for c in roles.get(r, []) if c in table.column_names] for r in ROLES}


def concat(tables: Iterable[pa.Table]) -> pa.Table:
    tables = [t for t in tables if t.num_rows]
    if not tables:
        return pa.table({"run_id": pa.array([], pa.string())})
    roles: dict = {}
    for t in tables:
        roles = merge_roles(roles, roles_of(t))
    out = pa.concat_tables(
        [t.replace_schema_metadata(None) for t in tables], promote_options="permissive"
    )
    return with_roles(out, roles)


class TableStore:
    """The sweep's rows in memory, and in ``path`` (Parquet) when given: rows already there
    are read at the start (their run ids are skipped), new ones written with
    :meth:`flush` (the whole file rewritten and renamed into place: never half a file)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self._old = pa.table({"run_id": pa.array([], pa.string())})
        if path is not None and path.exists():
            try:
                self._old = pq.read_table(path)
            except (OSError, pa.ArrowException) as exc:
                raise ConfigError(f"--out: {str(path)!r} is not a readable table: {exc}") from None
            if "run_id" not in self._old.column_names:
                raise ConfigError(f"--out: {str(path)!r} is not a sweep table (no run_id column)")
        self._new: list[dict] = []
        self._roles = roles_of(self._old)
        self._dirty = False

    def run_ids(self) -> set[str]:
        return set(self._old.column("run_id").to_pylist()) if self._old.num_rows else set()

    def add(self, rows: list[dict], roles: dict) -> None:
        self._new.extend(rows)
        self._roles = merge_roles(self._roles, roles)
        self._dirty = True

    def order(self, run_order: Sequence[str]) -> None:
        """Put the new rows in the sweep's order (they arrive as runs finish)."""
        rank = {rid: i for i, rid in enumerate(run_order)}
        self._new.sort(key=lambda r: (rank.get(r["run_id"], len(rank)), r["uav_index"]))
        self._dirty = self._dirty or bool(self._new)

    def table(self) -> pa.Table:
        """Every row: those read from the file, then the new ones."""
        return concat([with_roles(self._old, self._roles), to_table(self._new, self._roles)])

    def flush(self) -> None:
        if self.path is None or not self._dirty:
            return
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_name(self.path.name + ".tmp")
        pq.write_table(self.table(), tmp)
        os.replace(tmp, self.path)
        self._dirty = False


def select(table: pa.Table, run_order: Sequence[str]) -> pa.Table:
    """The rows of the given runs, in that order (and chain order within a run)."""
    if not table.num_rows:
        return table
    rank = {rid: i for i, rid in enumerate(run_order)}
    ids = table.column("run_id").to_pylist()
    idx = table.column("uav_index").to_pylist()
    keep = sorted(
        (k for k, rid in enumerate(ids) if rid in rank), key=lambda k: (rank[ids[k]], idx[k])
    )
    return table.take(pa.array(keep, pa.int64()))
