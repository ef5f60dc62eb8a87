"""Monte-Carlo sweeps: many runs of a scenario over seeds, grid values and fault rules.

``swarm sweep`` and :func:`swarm.sweep` expand the grid into jobs (:func:`expand`), skip the
runs the output table already holds, run the rest in worker processes or on a Dask cluster
and write one table, one row per run x UAV (``DIR/runs.parquet``). The modules behind these
names are private: the grid (``_grid``), the workers (``_runner``), the table (``_table``),
the printed summary (``_summary``), the whole sweep (``_sweep``). (The package is
``sweeps``, not ``sweep``: importing a subpackage ``swarm.sweep`` would rebind the name
``swarm.sweep`` from the function to the module.)
"""

from swarm.sweeps._grid import Job, expand, parse_grid, parse_seeds, seed_dependent
from swarm.sweeps._runner import engine
from swarm.sweeps._sweep import TABLE_NAME, SweepResult, run_sweep
from swarm.sweeps._table import is_timing, roles_of

__all__ = [
    "TABLE_NAME",
    "Job",
    "SweepResult",
    "engine",
    "expand",
    "is_timing",
    "parse_grid",
    "parse_seeds",
    "roles_of",
    "run_sweep",
    "seed_dependent",
]
