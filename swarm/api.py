"""The functions behind ``import swarm``: :func:`load_scenario` and :func:`simulate`.

This module imports nothing heavy at import time: the numeric kernels are imported inside
:func:`simulate`, after :func:`swarm.runtime.jit.ensure_built` (what ``swarm sim`` does).
Use them through the package front (``swarm.simulate``); ``swarm sim`` runs
:func:`simulate` too, so the command line and the API cannot drift apart.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any

from swarm.config.scenario import ConfigError, Scenario
from swarm.config.scenario import load as _load

if TYPE_CHECKING:
    from swarm.faults.injector import Rule
    from swarm.sim.result import SimResult

__all__ = ["load_scenario", "simulate"]

SOLVERS = ("dnn", "pdnn", "exact")  # the choices of `swarm sim --solver`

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
        from swarm.config.scenario import _toml_value

        items = []
        for key, value in overrides.items():
            if not isinstance(key, str):
                raise ConfigError(f"override key {key!r}: expected a dotted string such as "
                                  "'fleet.count'")  # fmt: skip
            if hasattr(value, "tolist"):  # numpy scalars and arrays
                value = value.tolist()
            try:
                text = _toml_value(value)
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
    missing (once per install, ~30 s, announced on stderr), or falls back to numba's JIT
    when it cannot be built, as ``swarm sim`` does (``SWARM_KERNELS`` selects, see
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
        ``SWARM_KERNELS=aot`` and the kernel module cannot be built.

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
    if solver is not None and solver not in SOLVERS:
        raise ValueError(f"solver must be one of {SOLVERS} or None; got {solver!r}")
    ensure_kernels()  # before any kernel module is imported, as `swarm sim`
    return dispatch(sc, solver, _rules(faults), progress=progress)


def dispatch(sc: Scenario, solver: str | None, rules: list[Rule], *, progress: bool) -> SimResult:
    """:func:`simulate` once the kernels are settled and the rules parsed (``swarm sim``
    calls this: ``swarm.runtime.jit.ensure_built`` ran in the CLI's ``main``)."""
    from swarm.faults.injector import rules_of_scenario
    from swarm.runtime.progress import Progress

    with Progress(sc.ticks, enabled=progress) as bar:
        if rules or rules_of_scenario(sc)[0]:
            from swarm.sim import faulted

            return faulted.run(sc, solver, rules=rules, progress=bar.update)
        from swarm.sim import inprocess

        return inprocess.run(sc, solver, progress=bar.update)
