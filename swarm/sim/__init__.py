"""Runs in one process, no network: the same controller and plant steps as the processes.

- :mod:`swarm.sim.inprocess`: :func:`run`, tick by tick in chain order (``swarm sim``);
  a scenario with fault rules goes through :mod:`swarm.sim.faulted` instead.
- :mod:`swarm.sim.faulted`: every message encoded and passed through the fault injector, as
  on the wire, with the onboard pilot and the plant's command hold.
- :mod:`swarm.sim.result`: :class:`SimResult`, the arrays both return.
"""

from swarm.sim.inprocess import collect_qps, run
from swarm.sim.result import SimResult, TickLog, summarize

__all__ = ["SimResult", "TickLog", "collect_qps", "run", "summarize"]
