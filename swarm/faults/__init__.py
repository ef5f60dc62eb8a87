"""Fault injection: message faults on the transport, and process chaos for ``swarm up``.

- :mod:`swarm.faults.injector`: the rule grammar (``--fault RULE``) and the
  :class:`FaultInjector` between a process and the wire.
- :mod:`swarm.faults.chaos`: kill, stop and restart agent processes (``--chaos``).
"""

from swarm.faults.injector import (
    COUNTERS,
    KINDS,
    FaultInjector,
    Rule,
    injector_from_args,
    parse_rule,
    parse_rules,
    rules_of_scenario,
)

__all__ = [
    "COUNTERS",
    "KINDS",
    "FaultInjector",
    "Rule",
    "injector_from_args",
    "parse_rule",
    "parse_rules",
    "rules_of_scenario",
]
