"""Process faults for ``swarm up --chaos``: parse the actions, say when they are due.

kill:UAV@T[+restart:D]   SIGKILL the agent flying UAV at sim time T [s]; restart it D wall
                         seconds later, asking for its old id (it rejoins at the tail)
stop:UAV@T1-T2           SIGSTOP the agent at sim time T1, SIGCONT at T2 (a hang)
router@T                 kill the router at sim time T and start it again on its endpoint

The same actions in a scenario: ``[faults] crash = ["kill:3@40+restart:3"]``, or tables::

    [[faults.crash]]
    kind = "kill"          # kill | stop | router
    uav = 3
    at_s = 40.0
    restart_after_s = 3.0  # kill only; stop takes until_s
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from swarm.config.scenario import ConfigError

_KILL = re.compile(r"kill:(\d+)@(\d+(?:\.\d*)?)(?:\+restart:(\d+(?:\.\d*)?))?")
_STOP = re.compile(r"stop:(\d+)@(\d+(?:\.\d*)?)-(\d+(?:\.\d*)?)")
_ROUTER = re.compile(r"router@(\d+(?:\.\d*)?)")
GRAMMAR = "kill:UAV@T[+restart:D], stop:UAV@T1-T2 or router@T (T in sim seconds)"


@dataclass(frozen=True)
class ChaosAction:
    kind: str  # "kill" | "stop" | "router"
    at_s: float  # sim time
    uav_id: int = 0
    until_s: float | None = None  # stop: SIGCONT at this sim time
    restart_after_s: float | None = None  # kill: restart after this many wall seconds


def parse_chaos(items: list[str]) -> list[ChaosAction]:
    """Parse ``--chaos`` items; a bad one raises ConfigError naming it and the grammar."""
    out = []
    for item in items:
        text = item.strip()
        if m := _KILL.fullmatch(text):
            restart = float(m[3]) if m[3] is not None else None
            out.append(ChaosAction("kill", float(m[2]), int(m[1]), restart_after_s=restart))
        elif m := _STOP.fullmatch(text):
            if float(m[3]) <= float(m[2]):
                raise ConfigError(
                    f"--chaos {item!r}: the SIGCONT time must follow the SIGSTOP time"
                )
            out.append(ChaosAction("stop", float(m[2]), int(m[1]), until_s=float(m[3])))
        elif m := _ROUTER.fullmatch(text):
            out.append(ChaosAction("router", float(m[1])))
        else:
            raise ConfigError(f"--chaos {item!r}: expected {GRAMMAR}")
        if out[-1].kind != "router" and out[-1].uav_id < 1:
            raise ConfigError(f"--chaos {item!r}: UAV ids start at 1")
    return out


_TABLE_KEYS = {"kind", "uav", "at_s", "until_s", "restart_after_s"}


def _from_table(i: int, t: dict) -> str:
    """One ``[[faults.crash]]`` table as the --chaos text it stands for."""
    where = f"faults.crash[{i}]"
    unknown = set(t) - _TABLE_KEYS
    if unknown:
        raise ConfigError(
            f"{where}: unknown key(s) {sorted(unknown)} (allowed: {', '.join(sorted(_TABLE_KEYS))})"
        )
    kind = t.get("kind")
    if kind not in ("kill", "stop", "router"):
        raise ConfigError(f"{where}.kind: got {kind!r}; allowed kill, stop, router")
    for key in ("uav", "at_s", "until_s", "restart_after_s"):
        v = t.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int | float) or v < 0):
            raise ConfigError(f"{where}.{key}: expected a non-negative number, got {v!r}")
    if "at_s" not in t:
        raise ConfigError(f"{where}.at_s: missing (the sim time of the action)")
    if kind == "router":
        return f"router@{t['at_s']}"
    if "uav" not in t or int(t["uav"]) != t["uav"]:
        raise ConfigError(f"{where}.uav: expected the UAV id (an integer >= 1)")
    if kind == "stop":
        if "until_s" not in t:
            raise ConfigError(f"{where}.until_s: missing (the sim time of the SIGCONT)")
        return f"stop:{t['uav']}@{t['at_s']}-{t['until_s']}"
    restart = f"+restart:{t['restart_after_s']}" if "restart_after_s" in t else ""
    return f"kill:{t['uav']}@{t['at_s']}{restart}"


def chaos_of_scenario(sc) -> list[str]:
    """The ``--chaos`` items of a scenario's ``[faults] crash`` list: each a string of the
    --chaos grammar, or a ``[[faults.crash]]`` table (kind, uav, at_s, until_s,
    restart_after_s)."""
    items = dict(getattr(sc, "faults", None) or {}).get("crash", [])
    if not isinstance(items, list):
        raise ConfigError(f"faults.crash: expected a list of actions, got {items!r}")
    out = []
    for i, item in enumerate(items):
        if isinstance(item, str):
            out.append(item)
        elif isinstance(item, dict):
            out.append(_from_table(i, item))
        else:
            raise ConfigError(f"faults.crash[{i}]: expected a string ({GRAMMAR}) or a table")
    return out
