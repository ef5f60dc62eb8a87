"""The functions of ``import swarm``: :func:`load_scenario`, :func:`simulate`, :func:`solve_qp`,
:func:`sweep`.

This module imports nothing heavy at import time: the numeric kernels are imported inside
:func:`simulate` and :func:`solve_qp`, after :func:`swarm.runtime.jit.ensure_built` (as
``swarm sim`` does). Use them through the package front (``swarm.simulate``). ``swarm sim``
runs :func:`dispatch`, the body of :func:`simulate`, and writes
:meth:`~swarm.sim.result.SimResult.summary` as its JSON: the command line and the API cannot
drift apart.
"""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from swarm.config.scenario import SOLVER_KINDS, ConfigError, Scenario
from swarm.config.scenario import load as _load

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from swarm.faults.injector import Rule
    from swarm.qp.problem import QPResult
    from swarm.sim.result import SimResult
    from swarm.sweeps import SweepResult

__all__ = ["load_scenario", "simulate", "solve_qp", "sweep"]


_kernels_ready = False


def ensure_kernels() -> None:
    """Build the AOT kernel module if it is missing, or settle for numba's JIT, as the
    command line does before ``swarm sim`` (:func:`swarm.runtime.jit.ensure_built`; once per
    process). Call it before the first import of a kernel module."""
    global _kernels_ready
    if not _kernels_ready:
        from swarm.runtime import jit

        jit.ensure_built()
        _kernels_ready = True


def _override_items(overrides: Mapping[str, Any] | Iterable[str] | str | None) -> list[str]:
    """``--set`` strings from a mapping ``{"fleet.count": 5}`` or a sequence of strings."""
    if overrides is None:
        return []
    if isinstance(overrides, str):
        return [overrides]
    if isinstance(overrides, Mapping):
        from swarm.config.scenario import toml_value

        items = []
        for key, value in overrides.items():
            if not isinstance(key, str):
                raise ConfigError(f"override key {key!r}: expected a dotted string such as "
                                  "'fleet.count'")  # fmt: skip
            if hasattr(value, "tolist"):  # numpy scalars and arrays
                value = value.tolist()
            try:
                text = toml_value(value)
            except TypeError as exc:
                raise ConfigError(f"{key}: got {value!r}; {exc}") from None
            items.append(f"{key}={text}")
        return items
    items = list(overrides)
    for item in items:
        if not isinstance(item, str):
            raise ConfigError(f"override {item!r}: expected a 'section.key=value' string")
    return items


def load_scenario(
    name_or_path: str | os.PathLike[str],
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
) -> Scenario:
    """Load a shipped scenario or a TOML file, apply overrides and validate every value.

    Parameters
    ----------
    name_or_path : str or path-like
        A shipped scenario (``"paper"``, ``"paper-disturbed"``, ``"paper-constant"``,
        ``"figure-eight"``, ``"line-gust"``, ``"waypoints"``) or a ``.toml`` file.
    overrides : mapping or sequence of str, optional
        Values set on top of the file, by dotted key: a mapping such as
        ``{"fleet.count": 5, "observer.enabled": False}`` (Python values), or strings
        ``"section.key=value"`` with TOML values, as ``swarm sim --set`` takes them.

    Returns
    -------
    Scenario
        The validated scenario (a frozen dataclass; change it with
        :func:`swarm.config.replace` or :func:`swarm.config.with_overrides`).

    Raises
    ------
    ConfigError
        The scenario is not found, or a value is invalid; the message names the field and
        its allowed range (``mpc.horizon_predict: got 0; allowed range ...``).

    Examples
    --------
    >>> import swarm
    >>> sc = swarm.load_scenario("paper", {"fleet.count": 5})
    >>> sc.fleet.count, sc.ticks
    (5, 400)
    >>> swarm.load_scenario("paper", ["scenario.duration_s=10"]).ticks
    20
    """
    return _load(os.fspath(name_or_path), _override_items(overrides))


def _rules(faults: Iterable[str | Rule] | str) -> list[Rule]:
    from swarm.faults.injector import Rule, parse_rule

    if isinstance(faults, str):
        faults = [faults]
    rules = []
    for item in faults:
        if isinstance(item, Rule):
            rules.append(item)
        elif isinstance(item, str):
            rules.append(parse_rule(item))
        else:
            raise TypeError(f"faults: expected rule strings or Rule objects, got {item!r}")
    return rules


def simulate(
    scenario: Scenario | str | os.PathLike[str],
    *,
    solver: str | None = None,
    faults: Iterable[str | Rule] = (),
    progress: bool = False,
) -> SimResult:
    """Run a scenario in one process, tick by tick, as ``swarm sim`` does.

    Every UAV's controller (MPC, its QP solved by the projection network, the disturbance
    observer) and the plant run in this process, without a network. With fault rules
    (``faults``, or a ``[faults]`` table in the scenario) every message goes through the
    fault injector as on the wire (:mod:`swarm.sim.faulted`), with the same rules and random
    seed as ``swarm sim --fault RULE``: the same scenario and rules give the same result.

    Before the first kernel import this builds the ahead-of-time kernel module when it is
    missing (once per install, about a minute, with progress on stderr), or falls back to
    numba's JIT when it cannot be built, as ``swarm sim`` does (``SWARM_KERNELS`` selects, see
    ``swarm kernels --help``).

    Parameters
    ----------
    scenario : Scenario, str or path-like
        A :class:`Scenario` (from :func:`load_scenario`), or a shipped scenario name or a
        ``.toml`` path, loaded with :func:`load_scenario`.
    solver : {"dnn", "pdnn", "exact"}, optional
        The QP solver of every controller: the dual projection network, the paper's
        primal-dual network, or daqp. Default: the scenario's ``solver.kind``.
    faults : sequence of str or Rule, optional
        Message faults, in the grammar of ``swarm sim --fault`` (``"drop:state:p=0.2"``),
        or rules parsed by :func:`swarm.faults.parse_rules`.
    progress : bool, default False
        Show the command line's progress bar on stderr (from one second into the run on).

    Returns
    -------
    SimResult
        The per-tick arrays; :meth:`SimResult.summary` gives the JSON summary of
        ``swarm sim --json``, fault counters included for a run with faults.

    Raises
    ------
    ConfigError
        The scenario cannot be loaded, or a fault rule is malformed.
    ValueError
        ``solver`` is not one of ``"dnn"``, ``"pdnn"``, ``"exact"``.
    TypeError
        ``scenario`` or a fault is of another type.
    swarm.runtime.jit.KernelError
        ``SWARM_KERNELS`` is invalid, or ``aot`` and the kernel module cannot be built.

    Examples
    --------
    >>> import swarm
    >>> res = swarm.simulate("paper")
    >>> res.pose.shape  # (K+1, N, 3): 400 ticks of 0.5 s, three UAVs
    (401, 3, 3)
    >>> res.summary()["min_separation_m"] > 15
    True
    >>> hit = swarm.simulate("paper-disturbed", faults=["drop:state:p=0.2"])
    >>> hit.summary()["faults"]["injected"]["dropped"] > 0
    True
    """
    if isinstance(scenario, Scenario):
        sc = scenario
    elif isinstance(scenario, str | os.PathLike):
        sc = load_scenario(scenario)
    else:
        raise TypeError(f"scenario: expected a Scenario, a name or a path, got {scenario!r}")
    if solver is not None and solver not in SOLVER_KINDS:
        raise ValueError(f"solver must be one of {SOLVER_KINDS} or None; got {solver!r}")
    ensure_kernels()  # before any kernel module is imported, as `swarm sim`
    return dispatch(sc, solver, _rules(faults), progress=progress)


# From this fleet size on, a plain run steps all its controllers in one compiled call per tick
# (swarm.sim.batch, the same arithmetic: bit-identical trajectories), since per-UAV Python
# dominates the step (docs/performance.md#sweeps-and-large-fleets). Its step and solve times
# are then the tick's mean per UAV; smaller fleets keep the serial loop's per-UAV timings.
BATCHED_FLEET = 64


def dispatch(sc: Scenario, solver: str | None, rules: list[Rule], *, progress: bool) -> SimResult:
    """:func:`simulate` once the kernels are settled and the rules parsed (``swarm sim``
    calls this: ``swarm.runtime.jit.ensure_built`` ran in the CLI's ``main``)."""
    from swarm.runtime.progress import Progress

    with Progress(sc.ticks, enabled=progress) as bar:
        if rules:
            from swarm.sim import faulted

            return faulted.run(sc, solver, rules=rules, progress=bar.update)
        from swarm.faults.injector import rules_of_scenario

        if sc.fleet.count >= BATCHED_FLEET and not rules_of_scenario(sc)[0]:
            from swarm.sim import batch

            return batch.run_batch([(sc, [])], solver, tick_progress=bar.update)[0]
        from swarm.sim import inprocess  # hands a scenario with a [faults] table to faulted.run

        return inprocess.run(sc, solver, progress=bar.update)


def sweep(
    scenario: Scenario | str | os.PathLike[str],
    *,
    seeds: str | int | Iterable[int] | None = None,
    grid: Mapping[str, Any] | Iterable[str] | None = None,
    faults: Iterable[str] = (),
    solver: str | None = None,
    overrides: Mapping[str, Any] | Iterable[str] | None = None,
    workers: int | None = None,
    cluster: str | None = None,
    out: str | os.PathLike[str] | None = None,
    record: bool = False,
    figures: bool = True,
    progress: bool = False,
) -> SweepResult:
    """Run a scenario over seeds, grid values and fault rules, as ``swarm sweep`` does.

    Every run is :func:`simulate` of one job (the scenario with its grid values and
    ``scenario.seed``, which seeds the fault rules' streams and a random disturbance), so a
    run is deterministic from its parameters. A grid point whose runs do not depend on the
    seed (no random disturbance, no fault rule) runs once instead of once per seed
    (``result.notes`` says so). The runs go in chunks to ``workers`` local processes, or to a
    Dask cluster. With ``out`` the table is ``out/runs.parquet``: a later sweep with the same
    ``out`` skips the runs it holds (a run's id hashes its effective scenario, rules, solver
    and the package version) and appends the new ones.

    Parameters
    ----------
    scenario : Scenario, str or path-like
        A :class:`Scenario`, a shipped scenario name or a ``.toml`` path.
    seeds : str, int or iterable of int, optional
        ``"A:B"`` (seeds A..B-1), one seed, or the seeds. Default: the scenario's own seed.
    grid : mapping or iterable of str, optional
        Grid axes: ``{"fleet.count": [3, 5, 10], "fault": "drop:state:p=0,0.1,0.2"}`` (a
        scenario key and its values; ``"fault"`` a rule whose parameter takes each of the
        values, or a list of rule strings), or the ``--grid`` strings
        ``["fleet.count=3,5,10"]``. The runs are their Cartesian product.
    faults : iterable of str, optional
        Fault rules of every run (``"drop:state:p=0.2"``, as ``swarm sim --fault``).
    solver : {"dnn", "pdnn", "exact"}, optional
        The QP solver of every run. Default: the scenario's ``solver.kind``.
    overrides : mapping or iterable of str, optional
        Scenario values of every run, as for :func:`load_scenario`.
    workers : int, optional
        Local worker processes (1: in this process). Default: ``os.cpu_count()``.
    cluster : str, optional
        A Dask scheduler address (``"tcp://HOST:8786"``); default ``DASK_SCHEDULER_ADDRESS``
        when set, else local workers. Needs ``pip install 'swarm[cluster]'``.
    out : str or path-like, optional
        The output directory: ``runs.parquet``, the figures (``*.png``), with ``record``
        ``runs/<run_id>.mcap``. None: the table stays in memory (no resume, no files).
    record : bool, default False
        Write each run's MCAP recording (needs ``out``).
    figures : bool, default True
        Write the figures into ``out`` (:mod:`swarm.viz.sweep_plots`).
    progress : bool, default False
        A progress bar with the time left, and the notes, on stderr.

    Returns
    -------
    SweepResult
        ``table`` (:class:`pyarrow.Table`, one row per run x UAV: ``run_id``, ``scenario``,
        ``seed``, each grid column, ``faults``, ``solver``, ``uav_index``, ``uav_id``, then
        every metric of :meth:`SimResult.summary`), ``path``, the counts ``runs``,
        ``executed``, ``skipped``, ``failed``, and ``format()``: the median, p95 and max of
        the error metrics per grid point.

    Raises
    ------
    ConfigError
        A scenario value, grid key or value, seed range, fault rule, worker count or
        cluster address is invalid; the message names it.

    Examples
    --------
    >>> import swarm
    >>> res = swarm.sweep("paper-disturbed", seeds="0:2", faults=["drop:state:p=0.2"],
    ...                   grid={"fleet.count": [3, 4]}, overrides={"scenario.duration_s": 10},
    ...                   workers=1)
    >>> res.runs, res.table.num_rows            # 2 counts x 2 seeds; 3 + 4 UAVs per seed
    (4, 14)
    >>> sorted(set(res.table.column("fleet.count").to_pylist()))
    [3, 4]
    >>> print(res.format())                     # doctest: +SKIP
    grid point     metric                   runs   n  median  p95  max
    fleet.count=3  rms_error_second_half_m     2   6  ...
    """
    from swarm.sweeps import run_sweep

    ensure_kernels()  # before any kernel import, here or in a worker
    if isinstance(scenario, str | os.PathLike):
        scenario = load_scenario(scenario)
    elif not isinstance(scenario, Scenario):
        raise TypeError(f"scenario: expected a Scenario, a name or a path, got {scenario!r}")
    say = (lambda text: print(f"swarm sweep: {text}", file=sys.stderr)) if progress else None
    with _sweep_progress(progress) as bar:
        res = run_sweep(
            scenario, seeds=seeds, grid=grid, solver=solver,
            faults=[faults] if isinstance(faults, str) else list(faults),
            overrides=_override_items(overrides), workers=workers, cluster=cluster, out=out,
            record=record, progress=bar, say=say,
        )  # fmt: skip
    if figures and out is not None and res.table.num_rows:
        from swarm.sweeps._summary import grid_columns
        from swarm.viz.sweep_plots import write_figures

        res.figures = write_figures(res.table, Path(out), grid=grid_columns(res.table))
    return res


@contextlib.contextmanager
def _sweep_progress(enabled: bool):
    from swarm.runtime.progress import Progress

    with Progress(1, enabled=enabled, delay_s=0.0, eta=True) as bar:
        yield bar.update


def solve_qp(
    P: ArrayLike,
    q: ArrayLike,
    G: ArrayLike | None = None,
    h: ArrayLike | None = None,
    lb: ArrayLike | None = None,
    ub: ArrayLike | None = None,
    *,
    solver: str = "dnn",
    tol: float = 1e-6,
    max_iter: int | None = None,
    x0: ArrayLike | None = None,
    y0: ArrayLike | None = None,
    A: ArrayLike | None = None,
    b: ArrayLike | None = None,
    **options: Any,
) -> QPResult:
    """Solve one quadratic program ``min ½ xᵀPx + qᵀx  s.t.  G x <= h,  A x = b,  lb <= x <= ub``.

    The convention of qpsolvers and OSQP. The answer is certified: ``SOLVED`` only when the
    ∞-norm KKT natural residual in the caller's coordinates is at most ``tol``
    (:func:`swarm.qp.kkt_residual` recomputes it). For many QPs of one shape, reuse one
    solver object from :func:`swarm.qp.make_solver` (setup / update / solve) instead.

    Parameters
    ----------
    P : (n, n) array_like
        The Hessian, symmetric positive definite.
    q : (n,) array_like
        The linear term.
    G : (m, n) array_like, optional
        The inequality rows (None: no rows).
    h : (m,) array_like, optional
        Their right-hand side, required with ``G``.
    lb, ub : (n,) array_like, optional
        Bounds on x (None: unbounded; ±inf entries allowed).
    solver : {"dnn", "pdnn", "exact", "osqp", "auto"}, default "dnn"
        The dual projection network, the paper's primal-dual projection network, daqp (an
        exact active-set solver), OSQP, or "auto": the dual network up to the paper's QP size
        (12 variables, 48 rows), daqp above (:func:`swarm.qp.solvers.auto_backend`).
    tol : float, default 1e-6
        The certificate tolerance on the KKT residual.
    max_iter : int, optional
        Sweeps (dnn), iterations (pdnn) or the exact solver's limit; None: the backend's.
    x0 : (n,) array_like, optional
        A primal warm start (the dual network ignores it: its state is the multipliers).
    y0 : (m,) array_like, optional
        A warm start of the row multipliers.
    A : (p, n) array_like, optional
        Equality rows, keyword-only (eliminated through a null-space basis).
    b : (p,) array_like, optional
        Their right-hand side, required with ``A``; the result's ``y_eq`` holds their
        multipliers.
    **options
        Backend options, e.g. ``omega`` and ``polish`` (dnn), ``gamma`` and
        ``record_trajectory`` (pdnn).

    Returns
    -------
    QPResult
        ``x`` (n,), ``status`` (:class:`QPStatus`), ``iterations``, ``residual``,
        ``objective``, multipliers ``y`` (m,), ``y_lb``, ``y_ub`` (n,), ``solve_time_s``.
        An infeasible or numerically hopeless QP is a status, not an exception.

    Raises
    ------
    ValueError
        An array has the wrong shape, or ``solver`` or an option is unknown or out of range.
    swarm.runtime.jit.KernelError
        ``SWARM_KERNELS`` is invalid, or ``aot`` and the kernel module cannot be built.

    Examples
    --------
    >>> import numpy as np, swarm
    >>> P, q = np.array([[4.0, 1.0], [1.0, 2.0]]), np.array([1.0, 1.0])
    >>> G, h = np.array([[-1.0, -1.0]]), np.array([-1.0])      # x1 + x2 >= 1
    >>> r = swarm.solve_qp(P, q, G, h, lb=[0, 0], ub=[0.7, 0.7])
    >>> r.status is swarm.QPStatus.SOLVED, np.round(r.x, 4)
    (True, array([0.3, 0.7]))
    >>> exact = swarm.solve_qp(P, q, G, h, lb=[0, 0], ub=[0.7, 0.7], solver="exact")
    >>> abs(r.objective - exact.objective) < 1e-6
    True
    """
    ensure_kernels()  # before the first import of a kernel module
    from swarm.qp.solvers import solve_qp as _solve

    return _solve(P, q, G, h, lb, ub, solver=solver, tol=tol, max_iter=max_iter, x0=x0, y0=y0,
                  A=A, b=b, **options)  # fmt: skip
