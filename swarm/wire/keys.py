"""Zenoh key expressions of the swarm, built and parsed in this one module.

Layout (every key is scoped by the run id, so concurrent runs never see each other):

    swarm/<run>/uav/<id>/measurement    plant -> agent: measured pose           (Measurement)
    swarm/<run>/uav/<id>/command        agent -> plant: command for a tick      (Command,
                                        with its policy, plan and Telemetry)
    swarm/<run>/uav/<id>/state          agent -> follower: broadcast state      (AgentState)
    swarm/<run>/uav/<id>/telemetry      Telemetry; the agents send theirs in the command, the
                                        recordings keep it on this channel
    swarm/<run>/uav/<id>/trace          agent -> recorder: network trajectory   (NetworkTrace)
    swarm/<run>/plant/state             plant truth, all UAVs                   (PlantState)
    swarm/<run>/plant/join              plant queryable: JoinRequest -> JoinReply
    swarm/<run>/plant/topology          chain after a membership change         (Topology)
    swarm/<run>/plant/summary           end-of-run summary                      (RunSummary)
    swarm/<run>/faults                  fault-injector counters                 (FaultCounters)
    swarm/<run>/alive/uav/<id>          liveliness token of an agent
    swarm/<run>/alive/plant             liveliness token of the plant

Run ids: 1 to 64 characters from A-Z a-z 0-9 _ . - , starting with a letter or a digit (so a run
id is one key chunk, a safe file name, and never a Zenoh wildcard). UAV ids: 1 to 2**32 - 1
(0 means "none" in message headers, so it is never a key).

Pure python: no zenoh import (zenoh accepts these strings as key expressions).
"""

from __future__ import annotations

import functools
import re
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

__all__ = [
    "MAX_UAV_ID",
    "PLANT_TOPICS",
    "PREFIX",
    "UAV_TOPICS",
    "InvalidKeyError",
    "ParsedKey",
    "Topic",
    "alive_plant_key",
    "alive_uav_key",
    "alive_wildcard",
    "all_runs_wildcard",
    "command_key",
    "faults_key",
    "join_key",
    "key",
    "mcap_topic",
    "measurement_key",
    "parse_key",
    "plant_state_key",
    "run_wildcard",
    "scenario_key",
    "state_key",
    "summary_key",
    "telemetry_key",
    "topology_key",
    "trace_key",
    "uav_topic_wildcard",
    "validate_run_id",
    "validate_uav_id",
]

PREFIX: Final = "swarm"
"""First chunk of every key."""

MAX_UAV_ID: Final = 2**32 - 1
"""UAV ids travel as uint32."""

_RUN_ID_RE: Final = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}")
_RUN_ID_RULE: Final = (
    "a run id is 1-64 characters from A-Z a-z 0-9 _ . - (starting with a letter or digit)"
)
# Canonical decimal only (no sign, no leading zero), so that parse(build(x)) == x and back.
_UAV_ID_RE: Final = re.compile(r"[1-9][0-9]*")


class Topic(StrEnum):
    """What a key carries; the value is the key's suffix after `swarm/<run>/` (ids elided)."""

    MEASUREMENT = "measurement"
    COMMAND = "command"
    STATE = "state"
    TELEMETRY = "telemetry"
    TRACE = "trace"
    PLANT_STATE = "plant/state"
    JOIN = "plant/join"
    TOPOLOGY = "plant/topology"
    SUMMARY = "plant/summary"
    SCENARIO = "plant/scenario"
    FAULTS = "faults"
    ALIVE_UAV = "alive/uav"
    ALIVE_PLANT = "alive/plant"


UAV_TOPICS: Final = frozenset(
    {Topic.MEASUREMENT, Topic.COMMAND, Topic.STATE, Topic.TELEMETRY, Topic.TRACE}
)
"""Topics under `swarm/<run>/uav/<id>/`."""

PLANT_TOPICS: Final = frozenset(
    {Topic.PLANT_STATE, Topic.JOIN, Topic.TOPOLOGY, Topic.SUMMARY, Topic.SCENARIO}
)
"""Topics under `swarm/<run>/plant/`."""

_PER_UAV: Final = UAV_TOPICS | {Topic.ALIVE_UAV}


class InvalidKeyError(ValueError):
    """A run id, UAV id or key expression that does not fit the swarm layout."""


def validate_run_id(run_id: str) -> str:
    """Return `run_id` if valid, else raise InvalidKeyError naming the allowed characters."""
    if not isinstance(run_id, str) or _RUN_ID_RE.fullmatch(run_id) is None:
        raise InvalidKeyError(f"invalid run id {run_id!r}: {_RUN_ID_RULE}")
    return run_id


def validate_uav_id(uav_id: int) -> int:
    """Return `uav_id` if it is an int in 1..2**32-1, else raise InvalidKeyError."""
    # bool is an int subclass; True as a UAV id is always a bug.
    if isinstance(uav_id, bool) or not isinstance(uav_id, int) or not 1 <= uav_id <= MAX_UAV_ID:
        raise InvalidKeyError(f"invalid UAV id {uav_id!r}: an integer in 1..{MAX_UAV_ID}")
    return uav_id


def _topic(topic: Topic | str) -> Topic:
    try:
        return Topic(topic)
    except ValueError:
        allowed = ", ".join(t.value for t in Topic)
        raise InvalidKeyError(f"unknown topic {topic!r} ({allowed})") from None


def key(run_id: str, topic: Topic | str, uav_id: int | None = None) -> str:
    """The key of `topic` in run `run_id`; `uav_id` is required exactly for per-UAV topics."""
    try:
        return _cached_key(run_id, topic, uav_id)
    except TypeError:  # an unhashable argument: validated (and refused) uncached
        return _key(run_id, topic, uav_id)


def _key(run_id: str, topic: Topic | str, uav_id: int | None = None) -> str:
    run = validate_run_id(run_id)
    topic = _topic(topic)
    if topic in _PER_UAV:
        if uav_id is None:
            raise InvalidKeyError(f"topic {topic.value!r} needs a UAV id")
        uid = validate_uav_id(uav_id)
        if topic is Topic.ALIVE_UAV:
            return f"{PREFIX}/{run}/alive/uav/{uid}"
        return f"{PREFIX}/{run}/uav/{uid}/{topic.value}"
    if uav_id is not None:
        raise InvalidKeyError(f"topic {topic.value!r} takes no UAV id (got {uav_id!r})")
    return f"{PREFIX}/{run}/{topic.value}"


# The plant and every agent build the same few keys every tick (validation and formatting
# were 3 % of an agent's Python per tick, py-spy). typed: True must not hit the entry of 1.
_cached_key = functools.lru_cache(maxsize=4096, typed=True)(_key)


def measurement_key(run_id: str, uav_id: int) -> str:
    """`swarm/<run>/uav/<id>/measurement`."""
    return key(run_id, Topic.MEASUREMENT, uav_id)


def command_key(run_id: str, uav_id: int) -> str:
    """`swarm/<run>/uav/<id>/command`."""
    return key(run_id, Topic.COMMAND, uav_id)


def state_key(run_id: str, uav_id: int) -> str:
    """`swarm/<run>/uav/<id>/state`."""
    return key(run_id, Topic.STATE, uav_id)


def telemetry_key(run_id: str, uav_id: int) -> str:
    """`swarm/<run>/uav/<id>/telemetry`."""
    return key(run_id, Topic.TELEMETRY, uav_id)


def trace_key(run_id: str, uav_id: int) -> str:
    """`swarm/<run>/uav/<id>/trace`."""
    return key(run_id, Topic.TRACE, uav_id)


def plant_state_key(run_id: str) -> str:
    """`swarm/<run>/plant/state`."""
    return key(run_id, Topic.PLANT_STATE)


def join_key(run_id: str) -> str:
    """`swarm/<run>/plant/join` (the plant's queryable)."""
    return key(run_id, Topic.JOIN)


def topology_key(run_id: str) -> str:
    """`swarm/<run>/plant/topology`."""
    return key(run_id, Topic.TOPOLOGY)


def summary_key(run_id: str) -> str:
    """`swarm/<run>/plant/summary`."""
    return key(run_id, Topic.SUMMARY)


def scenario_key(run_id: str) -> str:
    """`swarm/<run>/plant/scenario`."""
    return key(run_id, Topic.SCENARIO)


def faults_key(run_id: str) -> str:
    """`swarm/<run>/faults`."""
    return key(run_id, Topic.FAULTS)


def alive_uav_key(run_id: str, uav_id: int) -> str:
    """`swarm/<run>/alive/uav/<id>` (liveliness token of an agent)."""
    return key(run_id, Topic.ALIVE_UAV, uav_id)


def alive_plant_key(run_id: str) -> str:
    """`swarm/<run>/alive/plant` (liveliness token of the plant)."""
    return key(run_id, Topic.ALIVE_PLANT)


# --- wildcards (for subscribers) ----------------------------------------------------------------


def run_wildcard(run_id: str) -> str:
    """`swarm/<run>/**`: everything of one run (the recorder's subscription)."""
    return f"{PREFIX}/{validate_run_id(run_id)}/**"


def all_runs_wildcard() -> str:
    """`swarm/**`: everything of every run."""
    return f"{PREFIX}/**"


def uav_topic_wildcard(run_id: str, topic: Topic | str) -> str:
    """`swarm/<run>/uav/*/<topic>`: one per-UAV topic of every UAV (e.g. all commands)."""
    topic = _topic(topic)
    if topic not in UAV_TOPICS:
        raise InvalidKeyError(f"{topic.value!r} is not a per-UAV topic")
    return f"{PREFIX}/{validate_run_id(run_id)}/uav/*/{topic.value}"


def alive_wildcard(run_id: str) -> str:
    """`swarm/<run>/alive/**`: liveliness tokens of the plant and every agent."""
    return f"{PREFIX}/{validate_run_id(run_id)}/alive/**"


# --- parsing ------------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ParsedKey:
    """A concrete swarm key split into its parts; `uav_id` is None for non-UAV topics."""

    run_id: str
    topic: Topic
    uav_id: int | None = None

    @property
    def key(self) -> str:
        """The key expression again."""
        return key(self.run_id, self.topic, self.uav_id)


def parse_key(key_expr: str) -> ParsedKey:
    """Split a concrete key (no wildcards) into (run id, topic, UAV id).

    Raises InvalidKeyError saying what is wrong for anything outside the layout.
    """
    if not isinstance(key_expr, str):
        raise InvalidKeyError(f"a key is a string, not {type(key_expr).__name__}")
    parts = key_expr.split("/")
    if len(parts) < 3 or parts[0] != PREFIX:
        raise InvalidKeyError(f"key {key_expr!r} is not of the form {PREFIX}/<run>/<topic>...")
    try:
        run = validate_run_id(parts[1])
    except InvalidKeyError as exc:
        raise InvalidKeyError(f"key {key_expr!r}: {exc}") from None
    rest = parts[2:]
    if len(rest) == 3 and rest[0] == "uav":
        uid = _parse_uav_id(key_expr, rest[1])
        try:
            topic = Topic(rest[2])
        except ValueError:
            topic = None
        if topic is None or topic not in UAV_TOPICS:
            allowed = ", ".join(sorted(t.value for t in UAV_TOPICS))
            raise InvalidKeyError(f"key {key_expr!r}: unknown UAV topic {rest[2]!r} ({allowed})")
        return ParsedKey(run, topic, uid)
    if len(rest) == 3 and rest[:2] == ["alive", "uav"]:
        return ParsedKey(run, Topic.ALIVE_UAV, _parse_uav_id(key_expr, rest[2]))
    suffix = "/".join(rest)
    try:
        topic = Topic(suffix)
    except ValueError:
        topic = None
    if topic is None or topic in _PER_UAV:
        raise InvalidKeyError(f"key {key_expr!r}: unknown topic {suffix!r}")
    return ParsedKey(run, topic)


def _parse_uav_id(key_expr: str, text: str) -> int:
    if _UAV_ID_RE.fullmatch(text) is None or int(text) > MAX_UAV_ID:
        raise InvalidKeyError(
            f"key {key_expr!r}: UAV id {text!r} is not a decimal integer in 1..{MAX_UAV_ID}"
        )
    return int(text)


def mcap_topic(parsed: ParsedKey) -> str:
    """MCAP topic (Rerun entity path) for a key: the key without `swarm/<run>`, e.g.
    `/uav/3/state`, `/plant/state`; a recording holds one run, whose id is in its metadata."""
    if parsed.topic is Topic.ALIVE_UAV:
        return f"/alive/uav/{parsed.uav_id}"
    if parsed.topic in UAV_TOPICS:
        return f"/uav/{parsed.uav_id}/{parsed.topic.value}"
    return f"/{parsed.topic.value}"
