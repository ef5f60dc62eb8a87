"""A sweep from start to end: expand, skip what the table holds, run the rest, write."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from swarm.config.scenario import ConfigError, Scenario
from swarm.sweeps import _grid, _runner, _summary, _table

TABLE_NAME = "runs.parquet"
FLUSH_PERIOD_S = 15.0  # a crash or Ctrl-C loses at most this much of the finished runs


@dataclass
class SweepResult:
    """What a sweep ran and its table.

    Attributes
    ----------
    table : pyarrow.Table
        One row per run x UAV (chain order) of this sweep's runs, those found in the table
        of an earlier sweep included: ``run_id``, the parameters (``scenario``, ``seed``,
        each grid column, ``faults``, ``solver``), ``uav_index``, ``uav_id`` and every metric
        of :meth:`swarm.SimResult.summary` (per-UAV, then per-run columns).
    path : Path or None
        The Parquet file (``DIR/runs.parquet``), None without ``out``.
    runs : int
        Runs in the sweep (after the seed-independent grid points were cut to one run).
    executed, skipped : int
        Runs run now, and runs found in the table already (not run again).
    failed : list of (run_id, str)
        Runs that raised, with the error (not in the table: a re-run tries them again).
    seed_independent : int
        Grid points that do not depend on the seed, run once instead of once per seed.
    notes : list of str
        What the sweep said on the way (the seed-independent points).
    figures : list of Path
        The figures written (by :func:`swarm.sweep`).
    wall_time_s : float
        Wall time of the sweep [s].
    """

    table: pa.Table
    path: Path | None
    runs: int
    executed: int
    skipped: int
    failed: list[tuple[str, str]] = field(default_factory=list)
    seed_independent: int = 0
    notes: list[str] = field(default_factory=list)
    figures: list[Path] = field(default_factory=list)
    wall_time_s: float = 0.0

    def stats(self, metrics: Sequence[str] | None = None) -> list[dict]:
        """Median, p95 and max of the error metrics per grid point (list of dicts)."""
        return _summary.stats(self.table, metrics)

    def format(self, metrics: Sequence[str] | None = None) -> str:
        """:meth:`stats` as a text table."""
        return _summary.format_stats(self.stats(metrics))


def run_sweep(
    scenario: str | os.PathLike[str] | Scenario,
    *,
    seeds: Any = None,
    grid: Sequence[str] | Mapping[str, Any] | None = None,
    faults: Sequence[str] = (),
    solver: str | None = None,
    overrides: Sequence[str] = (),
    workers: int | None = None,
    cluster: str | None = None,
    out: str | os.PathLike[str] | None = None,
    record: bool = False,
    progress: Callable[[int, int], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> SweepResult:
    """The body of :func:`swarm.sweep` (no figures). See there for the parameters."""
    t0 = time.perf_counter()
    say = say or (lambda _text: None)
    if isinstance(faults, str):
        faults = [faults]
    workers = (os.cpu_count() or 1) if workers is None else workers
    if isinstance(workers, bool) or not isinstance(workers, int) or not 1 <= workers <= 1024:
        raise ConfigError(f"--workers {workers!r}: expected an integer in [1, 1024]")
    address = _runner.cluster_address(cluster)
    if record and out is None:
        raise ConfigError("--record: needs an output directory (--out DIR)")
    seed_list = _grid.parse_seeds(seeds)
    axes = _grid.parse_grid(grid)
    name = scenario if isinstance(scenario, Scenario) else os.fspath(scenario)
    jobs, fixed = _grid.expand(
        name,
        seeds=seed_list,
        axes=axes,
        faults=list(faults),
        solver=solver,
        overrides=list(overrides),
    )
    unique = list({j.run_id: j for j in jobs}.values())  # a grid value given twice runs once
    notes = []
    if fixed:
        points = len({j.point for j in jobs})
        what = (
            "the scenario does not"
            if fixed == points
            else f"{fixed} of {points} grid points do not"
        )
        notes.append(
            f"{what} depend on the seed (no random disturbance, no fault rule): one run per "
            f"such grid point instead of {len(seed_list or ())}"
        )
        for text in notes:
            say(text)
    out_dir = None if out is None else Path(out)
    store = _table.TableStore(None if out_dir is None else out_dir / TABLE_NAME)
    done = store.run_ids()
    todo = [j for j in unique if j.run_id not in done]
    record_dir = out_dir / "runs" if record and out_dir is not None else None
    by_id = {j.run_id: j for j in todo}
    failed: list[tuple[str, str]] = []
    finished = 0
    last_flush = time.monotonic()
    if progress is not None and todo:
        progress(0, len(todo))
    try:
        for outcomes in _runner.execute(
            todo, solver, workers=workers, cluster=address, record_dir=record_dir
        ):
            for run_id, summary, error in outcomes:
                finished += 1
                if summary is None:
                    failed.append((run_id, error or "unknown error"))
                    continue
                rows, roles = _table.rows_of(by_id[run_id].params, run_id, summary)
                store.add(rows, roles)
            if progress is not None:
                progress(finished, len(todo))
            if time.monotonic() - last_flush > FLUSH_PERIOD_S:
                store.flush()
                last_flush = time.monotonic()
    finally:
        store.order([j.run_id for j in unique])
        store.flush()  # also on Ctrl-C: a re-run resumes from here
    table = _table.select(store.table(), [j.run_id for j in unique])
    return SweepResult(
        table=table,
        path=store.path,
        runs=len(unique),
        executed=finished - len(failed),
        skipped=len(unique) - len(todo),
        failed=failed,
        seed_independent=fixed,
        notes=notes,
        wall_time_s=time.perf_counter() - t0,
    )
