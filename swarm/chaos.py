"""Process faults for ``swarm up --chaos`` (issue 6): parse the actions, say when they are due.

kill:UAV@T[+restart:D]   SIGKILL the agent flying UAV at sim time T [s]; restart it D wall
                         seconds later, asking for its old id (it rejoins at the tail)
stop:UAV@T1-T2           SIGSTOP the agent at sim time T1, SIGCONT at T2 (a hang)
router@T                 kill the router at sim time T and start it again on its endpoint
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from swarm.config import ConfigError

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
