"""swarm: a leader-follower chain of UAVs under MPC, each QP solved by a projection network.

Every UAV tracks its predecessor's broadcast state (the leader a virtual reference) with a
model predictive controller whose quadratic program is solved by a dynamic projection
neural network, and a disturbance observer compensates the input disturbance. ``swarm up``
runs one process per UAV over Zenoh; :func:`simulate` (``swarm sim``) runs the same steps
in one process.

How to use it
-------------
The names below are available after::

    >>> import swarm

Importing ``swarm`` is light (no numba, Zenoh, Rerun or MCAP): each name is imported on
first use. What needs the numeric kernels (a call of :func:`simulate` or :func:`solve_qp`;
the classes :class:`SimResult`, :class:`QPResult`, :class:`QPStatus`) first builds their
ahead-of-time module if it is missing, once per install, as ``swarm sim`` does. A run::

    >>> res = swarm.simulate(swarm.load_scenario("paper-disturbed", {"fleet.count": 4}))
    >>> res.err.shape                               # (K, N, 3) tracking errors [m, m, rad]
    (400, 4, 3)
    >>> [u["rms_error_second_half_m"] for u in res.summary()["uavs"]]   # doctest: +SKIP

One QP::

    >>> r = swarm.solve_qp(P, q, G, h)              # doctest: +SKIP
    >>> r.status is swarm.QPStatus.SOLVED           # doctest: +SKIP

Public names
------------
load_scenario   a shipped scenario or a TOML file, with overrides -> :class:`Scenario`
simulate        run a scenario in process (with fault rules) -> :class:`SimResult`
SimResult       the per-tick arrays of a run, :meth:`SimResult.summary`, ``save_npz``
solve_qp        solve one QP with a projection network, daqp or OSQP -> :class:`QPResult`
QPResult        a QP's solution, multipliers, residual, iterations
QPStatus        SOLVED, MAX_ITER, PRIMAL_INFEASIBLE, NUMERICAL_ERROR, INVALID_INPUT, NOT_RUN
sweep           many runs over seeds, grid values and faults -> one table (``swarm sweep``)
Scenario        a validated scenario (frozen dataclasses, one per TOML table)
ConfigError     a bad scenario value; the message names the field
__version__     the package version

Subpackages
-----------
Each is imported on first access (``swarm.config``) or with ``import swarm.<name>``.

config      scenarios: frozen dataclasses, the shipped TOML files, ``--set`` overrides
model       the unicycle, tracking errors, references, disturbances, the world, metrics
control     the MPC, the disturbance observer, the controller step, formation, pilot
qp          QPs and their solvers: the dual and primal-dual networks, daqp, OSQP
faults      the fault-rule grammar, the injector, process chaos
sim         in-process runs (``swarm sim``), faulted runs, :class:`SimResult`
sweeps      Monte-Carlo sweeps (``swarm sweep``, :func:`sweep`): grid, workers, the table
wire        Zenoh key expressions and the protobuf messages
recording   MCAP recording, reading, recovery, ``swarm sim`` outputs
viz         Rerun replay and the paper's figures (``swarm report``)
processes   the launcher (``swarm up``), router, recorder
runtime     the compiled kernels (numba JIT or AOT), progress bar, CPU latency
cli         the ``swarm`` command line
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.2.0"

__all__ = [
    "ConfigError",
    "QPResult",
    "QPStatus",
    "Scenario",
    "SimResult",
    "__version__",
    "load_scenario",
    "simulate",
    "solve_qp",
    "sweep",
]

if TYPE_CHECKING:
    from swarm.api import load_scenario, simulate, solve_qp, sweep
    from swarm.config.scenario import ConfigError, Scenario
    from swarm.qp.problem import QPResult, QPStatus
    from swarm.sim.result import SimResult

# name -> (module, attribute, needs the numeric kernels)
_LAZY = {
    "load_scenario": ("swarm.api", "load_scenario", False),
    "simulate": ("swarm.api", "simulate", False),  # settles the kernels itself
    "Scenario": ("swarm.config.scenario", "Scenario", False),
    "ConfigError": ("swarm.config.scenario", "ConfigError", False),
    "SimResult": ("swarm.sim.result", "SimResult", True),
    "solve_qp": ("swarm.api", "solve_qp", False),  # settles the kernels on its first call
    "sweep": ("swarm.api", "sweep", False),  # settles the kernels itself
    "QPResult": ("swarm.qp.problem", "QPResult", True),
    "QPStatus": ("swarm.qp.problem", "QPStatus", True),
}
_SUBPACKAGES = ("config", "model", "control", "qp", "faults", "sim", "sweeps", "wire",
                "recording", "viz", "processes", "runtime", "cli")  # fmt: skip
_LIGHT_SUBPACKAGES = ("config", "runtime", "cli")  # no kernel module among their imports


def __getattr__(name: str) -> Any:  # PEP 562: import on first use
    if name in _LAZY:
        module, attr, kernels = _LAZY[name]
    elif name in _SUBPACKAGES:
        module, attr, kernels = f"swarm.{name}", None, name not in _LIGHT_SUBPACKAGES
    else:
        raise AttributeError(f"module 'swarm' has no attribute {name!r}")
    if kernels:  # build the AOT kernels (or settle for the JIT) before importing any
        from swarm.api import ensure_kernels

        ensure_kernels()
    value = importlib.import_module(module)
    if attr is not None:
        value = getattr(value, attr)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*__all__, *_SUBPACKAGES})
