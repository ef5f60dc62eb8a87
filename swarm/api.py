"""The functions of ``import swarm``: :func:`load_scenario`, :func:`simulate`, :func:`solve_qp`.

This module imports nothing heavy at import time: the numeric kernels are imported inside
:func:`simulate` and :func:`solve_qp`, after :func:`swarm.runtime.jit.ensure_built` (as
``swarm sim`` does). Use them through the package front (``swarm.simulate``). ``swarm sim``
runs :func:`dispatch`, the body of :func:`simulate`, and writes
:meth:`~swarm.sim.result.SimResult.summary` as its JSON: the command line and the API cannot
drift apart.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from swarm.config.scenario import SOLVER_KINDS, ConfigError, Scenario
from swarm.config.scenario import load as _load

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

    from swarm.faults.injector import Rule
    from swarm.qp.problem import QPResult
    from swarm.sim.result import SimResult

__all__ = ["load_scenario", "simulate", "solve_qp"]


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


def dispatch(sc: Scenario, solver: str | None, rules: list[Rule], *, progress: bool) -> SimResult:
    """:func:`simulate` once the kernels are settled and the rules parsed (``swarm sim``
    calls this: ``swarm.runtime.jit.ensure_built`` ran in the CLI's ``main``)."""
    from swarm.runtime.progress import Progress

    with Progress(sc.ticks, enabled=progress) as bar:
        if rules:
            from swarm.sim import faulted

            return faulted.run(sc, solver, rules=rules, progress=bar.update)
        from swarm.sim import inprocess  # hands a scenario with a [faults] table to faulted.run

        return inprocess.run(sc, solver, progress=bar.update)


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
