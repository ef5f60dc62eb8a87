"""Fault injection on the transport (issue 6). Placeholder until the fault layer lands."""

from __future__ import annotations

from typing import Any

from swarm.config import ConfigError


def parse_rules(items: list[str]) -> list:
    if items:
        raise ConfigError("--fault: fault injection is not available yet")
    return []


def injector_from_args(args: Any, sc: Any, role: str) -> Any:
    """The process's fault injector, or None when no fault is configured."""
    rules = parse_rules(list(getattr(args, "faults", []) or []))
    return None if not rules else rules
