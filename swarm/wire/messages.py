"""Typed helpers around the protobuf wire schema (`swarm/wire/proto/swarm.proto`).

One schema serves the Zenoh wire and the MCAP files. Every top-level message carries a
`Header` (schema version, message kind, run id, tick, integer-nanosecond stamp, UAV id).

- `encode(msg)` validates and serialises; it raises `EncodeError` for a message we must not send.
- `decode(cls, payload)` checks the payload's CRC-32 trailer, parses and validates; it raises
  exactly one error type, `DecodeError`, for anything malformed: a corrupted payload (checksum),
  unparsable bytes, a missing header, the wrong message kind, an unknown schema version, a
  non-finite float, an undefined enum value or a wrong-sized array.
- `DropCounter` counts malformed messages per kind and tells the caller when to log (once per
  kind), so a flood of garbage costs a counter increment, not a log line per message.
- `swarm.recording.foxglove` builds the `foxglove.*` pose messages that Rerun and Foxglove display
  natively; `swarm.wire.examples.example` a valid instance of every message.

Pure python: no zenoh, rerun or mcap import here (agents import this module).
"""

from __future__ import annotations

import logging
import math
import struct
import threading
import zlib
from collections.abc import Iterable, Sequence
from typing import Any, Final, TypeVar

import numpy as np
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from google.protobuf.message import Message

from swarm.wire.checks import all_valid, first_problem
from swarm.wire.keys import Topic
from swarm.wire.proto import swarm_pb2 as pb

__all__ = [
    "MAX_PAYLOAD_BYTES",
    "MESSAGE_CLASSES",
    "NO_SAMPLES",
    "SCHEMA_VERSION",
    "SOLVER_STATUS_BY_NAME",
    "SUPPORTED_SCHEMA_VERSIONS",
    "UAV_MESSAGE_CLASSES",
    "AgentState",
    "Command",
    "CommandPolicy",
    "DecodeError",
    "DropCounter",
    "EncodeError",
    "Envelope",
    "FaultCounters",
    "FaultRule",
    "FrameTransform",
    "Header",
    "JoinReply",
    "JoinRequest",
    "Link",
    "Measurement",
    "Mode",
    "MsgType",
    "NetworkTrace",
    "PlantState",
    "Pose2D",
    "PoseInFrame",
    "Reference",
    "Role",
    "RunSummary",
    "ScenarioInfo",
    "SolverStatus",
    "Telemetry",
    "Topology",
    "TrackingError",
    "UavSummary",
    "UavTruth",
    "add_uav_summary",
    "class_of",
    "command_and_state",
    "decode",
    "encode",
    "make_header",
    "message_class",
    "metric_from_wire",
    "metric_to_wire",
    "msg_type_of",
    "new",
    "peek_header",
    "policy_of",
    "seal",
    "try_decode",
    "validate",
]

# --- schema -------------------------------------------------------------------------------------

SCHEMA_VERSION: Final = 2
"""Version written by this code; bump on an incompatible change of swarm.proto or the wire
(2: every wire payload ends with a CRC-32 trailer)."""

SUPPORTED_SCHEMA_VERSIONS: Final = frozenset({2})
"""Versions `decode` accepts."""

# Re-exported so callers need not import the generated module.
Header = pb.Header
Envelope = pb.Envelope
Pose2D = pb.Pose2D
Measurement = pb.Measurement
Command = pb.Command
AgentState = pb.AgentState
Reference = pb.Reference
TrackingError = pb.TrackingError
Telemetry = pb.Telemetry
NetworkTrace = pb.NetworkTrace
UavTruth = pb.UavTruth
PlantState = pb.PlantState
JoinRequest = pb.JoinRequest
JoinReply = pb.JoinReply
Link = pb.Link
Topology = pb.Topology
UavSummary = pb.UavSummary
RunSummary = pb.RunSummary
FaultRule = pb.FaultRule
FaultCounters = pb.FaultCounters
ScenarioInfo = pb.ScenarioInfo
MsgType = pb.MsgType
Mode = pb.Mode
SolverStatus = pb.SolverStatus
Role = pb.Role

# The wire's SolverStatus by the name of the swarm.qp.problem.QPStatus it reports (the names are the
# same, tests/test_messages.py): for an agent's telemetry and a simulated run's recording.
SOLVER_STATUS_BY_NAME: Final[dict[str, int]] = {
    name.removeprefix("SOLVER_STATUS_"): value for name, value in pb.SolverStatus.items()
}

# Top-level (headed) message classes and the Header.msg_type each must carry.
_MSG_TYPES: Final[dict[type[Message], int]] = {
    Measurement: pb.MSG_TYPE_MEASUREMENT,
    Command: pb.MSG_TYPE_COMMAND,
    AgentState: pb.MSG_TYPE_AGENT_STATE,
    Telemetry: pb.MSG_TYPE_TELEMETRY,
    NetworkTrace: pb.MSG_TYPE_NETWORK_TRACE,
    PlantState: pb.MSG_TYPE_PLANT_STATE,
    JoinRequest: pb.MSG_TYPE_JOIN_REQUEST,
    JoinReply: pb.MSG_TYPE_JOIN_REPLY,
    Topology: pb.MSG_TYPE_TOPOLOGY,
    RunSummary: pb.MSG_TYPE_RUN_SUMMARY,
    FaultCounters: pb.MSG_TYPE_FAULT_COUNTERS,
    ScenarioInfo: pb.MSG_TYPE_SCENARIO_INFO,
}

_CLASSES_BY_TYPE: Final[dict[int, type[Message]]] = {v: k for k, v in _MSG_TYPES.items()}

MESSAGE_CLASSES: Final[tuple[type[Message], ...]] = tuple(_MSG_TYPES)
"""Every top-level message class, i.e. every class `encode`/`decode` accept."""

UAV_MESSAGE_CLASSES: Final[frozenset[type[Message]]] = frozenset(
    {Measurement, Command, AgentState, Telemetry, NetworkTrace}
)
"""Messages about one UAV: their `header.uav_id` must be non-zero."""

_TOPIC_CLASSES: Final[dict[Topic, type[Message]]] = {
    Topic.MEASUREMENT: Measurement,
    Topic.COMMAND: Command,
    Topic.STATE: AgentState,
    Topic.TELEMETRY: Telemetry,
    Topic.TRACE: NetworkTrace,
    Topic.PLANT_STATE: PlantState,
    Topic.TOPOLOGY: Topology,
    Topic.SUMMARY: RunSummary,
    Topic.FAULTS: FaultCounters,
    Topic.SCENARIO: ScenarioInfo,
}


# The largest payload of a class on the wire [bytes], checked before anything is parsed (and by
# swarm.wire.transport before a sample is copied out of Zenoh); a class not listed may be as large
# as the link allows (swarm.wire.transport.DEFAULT_MAX_MESSAGE_BYTES: PlantState, Topology and
# RunSummary grow with the chain, a NetworkTrace with the QP). Each is the largest real message
# with room to spare (measured; docs/security.md, "Sizes"): a Command at horizon 100 (plan and
# policy of 100 ticks, telemetry) is 15 KB; a Measurement, AgentState, Telemetry or JoinRequest
# with a 64-character run id under 0.5 KB; a JoinReply or ScenarioInfo carries the scenario's
# TOML (1.5 KB for the paper); FaultCounters lists the fault rules.
MAX_PAYLOAD_BYTES: Final[dict[type[Message], int]] = {
    Measurement: 4 << 10,
    AgentState: 4 << 10,
    Telemetry: 4 << 10,
    JoinRequest: 4 << 10,
    Command: 64 << 10,
    JoinReply: 1 << 20,
    ScenarioInfo: 1 << 20,
    FaultCounters: 1 << 20,
}


def message_class(topic: Topic) -> type[Message] | None:
    """The message class published on `topic` (see swarm.wire.keys), or None for topics without a
    single published type: the join queryable (JoinRequest in, JoinReply out) and liveliness."""
    return _TOPIC_CLASSES.get(topic)


# Repeated fields with a fixed length (message class -> field name -> length).
_FIXED_LENGTHS: Final[dict[type[Message], dict[str, int]]] = {
    Telemetry: {"u": 2, "u_c": 2, "d_hat": 2},
}

M = TypeVar("M", bound=Message)


# --- errors -------------------------------------------------------------------------------------


class _MessageError(ValueError):
    """Common base: `kind` is a short machine-readable reason, `msg_name` the expected class."""

    def __init__(self, msg_name: str, kind: str, detail: str) -> None:
        super().__init__(f"{msg_name}: {kind}: {detail}")
        self.msg_name = msg_name
        self.kind = kind
        self.detail = detail


class DecodeError(_MessageError):
    """A payload could not be decoded into a valid message.

    Attributes: `msg_name` (expected message class name, e.g. "Command"), `kind` (one of
    "too_large", "checksum", "unparsable", "missing_header", "wrong_msg_type", "schema_version",
    "run_id", "non_finite", "invalid_enum", "invalid_value") and `detail` (human-readable).
    """


class EncodeError(_MessageError):
    """A message is not valid for sending (same `kind` values as `DecodeError`)."""


# --- construction -------------------------------------------------------------------------------


def msg_type_of(cls: type[Message]) -> int:
    """The `Header.msg_type` value of a top-level message class (raises TypeError otherwise)."""
    try:
        return _MSG_TYPES[cls]
    except KeyError:
        raise TypeError(f"{cls.__name__} is not a top-level swarm message") from None


# A RunSummary metric without samples (a UAV gone before the second half: NaN) goes on the wire
# as this: the wire carries no NaN (receivers reject it), and every metric is >= 0 otherwise.
NO_SAMPLES: Final = -1.0


def metric_to_wire(x: float) -> float:
    """A metric for a RunSummary: ``x``, or :data:`NO_SAMPLES` for NaN or infinity."""
    return x if math.isfinite(x) else NO_SAMPLES


def metric_from_wire(x: float) -> float:
    """A RunSummary's metric as a number: NaN for :data:`NO_SAMPLES`."""
    return float("nan") if x < 0 else x


_UAV_SUMMARY_METRICS: Final = (
    "rms_error_m", "rms_error_second_half_m", "final_error_m", "max_u_violation",
    "solver_iterations_p50", "solver_iterations_p99", "solve_time_p50_s", "solve_time_p99_s",
)  # fmt: skip


def add_uav_summary(summary: pb.RunSummary, u: Any) -> None:
    """Append one UAV's metrics ``u`` (a swarm.model.metrics.UavMetrics) to ``summary``, each as the
    wire carries it (:func:`metric_to_wire`); the plant and `swarm sim` both send them so."""
    summary.uavs.add(
        uav_id=u.id,
        solver_iterations_max=u.solver_iterations_max,
        **{name: metric_to_wire(getattr(u, name)) for name in _UAV_SUMMARY_METRICS},
    )


def make_header(
    cls: type[Message], *, run_id: str, tick: int, stamp_ns: int, uav_id: int = 0
) -> pb.Header:
    """A Header for a message of class `cls`, current schema version.

    `tick`: simulation tick; `stamp_ns`: integer nanoseconds; `uav_id`: 0 = none.
    """
    return pb.Header(
        schema_version=SCHEMA_VERSION,
        msg_type=msg_type_of(cls),
        run_id=run_id,
        tick=tick,
        stamp_ns=stamp_ns,
        uav_id=uav_id,
    )


def new(
    cls: type[M], run_id: str, tick: int, stamp_ns: int, uav_id: int = 0, /, **fields: Any
) -> M:
    """Construct a message of class `cls` with a filled header and the given fields.

    The header arguments are positional-only so they never clash with message fields of the
    same name (JoinReply has its own `uav_id` and `run_id`). Example:
    `new(Command, "r1", tick, stamp_ns, 2, v_mps=1.0, omega_radps=0.1)`.
    """
    header = make_header(cls, run_id=run_id, tick=tick, stamp_ns=stamp_ns, uav_id=uav_id)
    return cls(header=header, **fields)


def command_and_state(
    run_id: str,
    m: pb.Measurement,
    v_mps: float,
    omega_radps: float,
    plan: Any,
    mode: int,
    policy: Iterable[Any] = (),
) -> tuple[pb.Command, pb.AgentState]:
    """An agent's Command (for the plant) and AgentState (for its follower) answering the
    Measurement ``m``: the same tick, stamp and UAV; plan (M, 2) [m/s, rad/s] for the ticks
    after, policy for them (a swarm.control.command_hold.Policy, or its (ref (5,), e_pred (3,), u_c
    (2,), gain (2, 3)) samples, swarm.control.command_hold.PolicySample); the state repeats whether
    the plant flew another command over the last tick."""
    h = m.header
    steps = np.asarray(plan, dtype=float).reshape(-1, 2)
    plan_v, plan_w = steps[:, 0].tolist(), steps[:, 1].tolist()
    flat: tuple[list[float], ...]  # ref, e_pred, u_c, gain of every tick
    if hasattr(policy, "gains"):  # a swarm.control.command_hold.Policy: its arrays, row after row
        p: Any = policy
        flat = tuple(a.ravel().tolist() for a in (p.refs, p.e_pred, p.u_c, p.gains))
    else:
        flat = ([], [], [], [])
        for sample in policy:  # a loop of tolist()s: 3x faster than concatenating (measured)
            for field, values in zip(flat, sample, strict=True):
                field.extend(np.ravel(values).tolist())
    cmd = new(
        Command, run_id, h.tick, h.stamp_ns, h.uav_id, v_mps=v_mps, omega_radps=omega_radps,
        plan_v_mps=plan_v, plan_omega_radps=plan_w, policy_ref=flat[0], policy_e_pred=flat[1],
        policy_u_c=flat[2], policy_gain=flat[3],
    )  # fmt: skip
    state = new(
        AgentState, run_id, h.tick, h.stamp_ns, h.uav_id, x_m=m.x_m, y_m=m.y_m,
        theta_rad=m.theta_rad, v_mps=v_mps, omega_radps=omega_radps,
        predecessor_id=m.predecessor_id, mode=mode, prev_command_held=m.command_held,
        applied_v_mps=m.applied_v_mps, applied_omega_radps=m.applied_omega_radps,
    )  # fmt: skip
    return cmd, state


class CommandPolicy(Sequence):
    """A decoded Command's policy, tick after tick: item j is (ref (5,), e_pred (3,), u_c (2,),
    gain (2, 3)) arrays for tick k+1+j (the fields of swarm.control.command_hold.PolicySample).
    Lazy:
    the plant keeps every command's policy and needs one only when a command is lost
    (converting each on receipt cost 14 us per command, measured)."""

    __slots__ = ("_c", "_m")

    def __init__(self, c: pb.Command) -> None:
        self._c, self._m = c, len(c.policy_u_c) // 2

    def __len__(self) -> int:
        return self._m

    def __getitem__(self, j):  # type: ignore[override]
        if isinstance(j, slice):
            return [self[i] for i in range(*j.indices(self._m))]
        if not -self._m <= j < self._m:
            raise IndexError(j)
        j %= self._m
        c = self._c
        return (
            np.array(c.policy_ref[5 * j : 5 * j + 5], dtype=float),
            np.array(c.policy_e_pred[3 * j : 3 * j + 3], dtype=float),
            np.array(c.policy_u_c[2 * j : 2 * j + 2], dtype=float),
            np.array(c.policy_gain[6 * j : 6 * j + 6], dtype=float).reshape(2, 3),
        )


def policy_of(c: pb.Command) -> CommandPolicy:
    """A decoded Command's policy (:class:`CommandPolicy`, a lazy sequence; empty if none)."""
    return CommandPolicy(c)


# --- validation ---------------------------------------------------------------------------------


def _problem(
    msg: Message, expected: type[Message], run_id: str | None, fields: bool = True
) -> tuple[str, str] | None:
    """First reason why `msg` is not a valid `expected` message, as (kind, detail), or None.
    ``fields`` False: its floats and enums were already checked (a submessage)."""
    if not msg.HasField("header"):
        return "missing_header", "no header"
    header: pb.Header = msg.header  # type: ignore[attr-defined]
    if header.schema_version not in SUPPORTED_SCHEMA_VERSIONS:
        return "schema_version", (
            f"schema_version {header.schema_version} not in {sorted(SUPPORTED_SCHEMA_VERSIONS)}"
        )
    want = _MSG_TYPES[expected]
    if header.msg_type != want:
        return "wrong_msg_type", (
            f"header.msg_type is {_msg_type_name(header.msg_type)}, expected {_msg_type_name(want)}"
        )
    if run_id is not None and header.run_id != run_id:
        return "run_id", f"header.run_id {header.run_id!r} != {run_id!r}"
    if expected in UAV_MESSAGE_CLASSES and header.uav_id == 0:
        return "invalid_value", "header.uav_id is 0 on a per-UAV message"
    problem = first_problem(msg) if fields and not all_valid(msg) else None
    if problem is not None:
        return problem
    for name, length in _FIXED_LENGTHS.get(expected, {}).items():
        n = len(getattr(msg, name))
        if n != length:
            return "invalid_value", f"{name} has {n} values, expected {length}"
    if expected is Command:
        c: Any = msg
        if len(c.plan_v_mps) != len(c.plan_omega_radps):
            return "invalid_value", "plan_v_mps and plan_omega_radps differ in length"
        m = len(c.policy_u_c) // 2
        got = (len(c.policy_ref), len(c.policy_e_pred), len(c.policy_u_c), len(c.policy_gain))
        if got != (5 * m, 3 * m, 2 * m, 6 * m):
            return "invalid_value", (
                f"policy_ref/e_pred/u_c/gain have {got} values, not 5/3/2/6 per tick"
            )
        if c.HasField("telemetry"):
            problem = _problem(c.telemetry, Telemetry, run_id, fields=False)
            if problem is not None:
                return problem[0], f"telemetry: {problem[1]}"
            th, ch = c.telemetry.header, c.header
            if (th.tick, th.uav_id) != (ch.tick, ch.uav_id):
                return "invalid_value", (
                    f"telemetry of tick {th.tick} UAV {th.uav_id} in the command of tick "
                    f"{ch.tick} UAV {ch.uav_id}"
                )
    if expected is NetworkTrace:
        n = len(msg.values)  # type: ignore[attr-defined]
        rows, cols = msg.n_iterations, msg.n_states  # type: ignore[attr-defined]
        if n != rows * cols:
            return "invalid_value", f"values has {n} entries, expected {rows}x{cols}"
    return None


def _msg_type_name(value: int) -> str:
    return pb.MsgType.Name(value) if value in pb.MsgType.values() else str(value)


def _peek_msg_type(data: bytes) -> int | None:
    """Header.msg_type of any top-level payload, or None if even the header is unreadable."""
    env = pb.Envelope()
    try:
        env.ParseFromString(data)
    except Exception:
        return None
    return env.header.msg_type if env.HasField("header") else None


def peek_header(payload: bytes | bytearray | memoryview) -> pb.Header:
    """The header of any top-level payload, without knowing its type (e.g. to route it).

    Raises DecodeError (msg_name "Envelope") if the payload has no readable header.
    """
    env = pb.Envelope()
    try:
        env.ParseFromString(bytes(payload))
    except Exception as exc:
        raise DecodeError("Envelope", "unparsable", f"{type(exc).__name__}: {exc}") from None
    if not env.HasField("header"):
        raise DecodeError("Envelope", "missing_header", "no header")
    return env.header


def class_of(msg_type: int) -> type[Message] | None:
    """The top-level message class of a `Header.msg_type` value (None if undefined)."""
    return _CLASSES_BY_TYPE.get(msg_type)


def validate(msg: Message, *, run_id: str | None = None) -> None:
    """Raise `EncodeError` unless `msg` is a valid top-level message (same rules as `decode`)."""
    cls = type(msg)
    if cls not in _MSG_TYPES:
        raise TypeError(f"{cls.__name__} is not a top-level swarm message")
    problem = _problem(msg, cls, run_id)
    if problem is not None:
        raise EncodeError(cls.__name__, *problem)


# --- wire ---------------------------------------------------------------------------------------


# The wire's integrity check: protobuf has none, and a corrupted payload that still parses
# carries wrong numbers (a flipped bit in a pose flew a follower 1e10 m off in the in-process
# fault simulation). Every payload on the wire ends with its CRC-32 as protobuf field 100
# (fixed32), which any protobuf parser skips as an unknown field. Files do not carry it: MCAP
# checks its chunks itself.
CRC_TAG: Final = b"\xa5\x06"  # (100 << 3) | 5 as a varint: field 100, wire type fixed32
_CRC_LEN: Final = len(CRC_TAG) + 4


def seal(body: bytes) -> bytes:
    """``body`` (serialised protobuf) with its CRC-32 trailer appended."""
    return body + CRC_TAG + struct.pack("<I", zlib.crc32(body))


def _unseal(name: str, data: bytes) -> bytes:
    if len(data) < _CRC_LEN or data[-_CRC_LEN:-4] != CRC_TAG:
        raise DecodeError(name, "checksum", "no CRC-32 trailer (field 100) at the end")
    body = data[:-_CRC_LEN]
    if zlib.crc32(body) != struct.unpack("<I", data[-4:])[0]:
        raise DecodeError(name, "checksum", "CRC-32 mismatch: the payload was corrupted")
    return body


def encode(msg: Message, *, check: bool = True) -> bytes:
    """Serialise a top-level message to its wire payload: protobuf bytes + CRC-32 trailer.

    With `check` (default) the message is validated first and `EncodeError` is raised for a
    message receivers would drop (e.g. a NaN, a missing header): failing at the sender points at
    the bug, where a silent drop at every receiver would not.
    """
    if check:
        validate(msg)
    return seal(msg.SerializeToString())


def decode(
    cls: type[M], payload: bytes | bytearray | memoryview, *, run_id: str | None = None
) -> M:
    """Check the CRC-32 trailer of `payload`, parse and validate it as a `cls` message.

    `run_id`: if given, the header's run id must equal it.
    Raises `DecodeError` (and nothing else) for any malformed payload; `TypeError` if `cls` is not
    a top-level swarm message or `payload` is not bytes-like (programming errors, not bad data).
    """
    if cls not in _MSG_TYPES:
        raise TypeError(f"{cls.__name__} is not a top-level swarm message")
    if not isinstance(payload, bytes | bytearray | memoryview):
        raise TypeError(f"payload must be bytes-like, not {type(payload).__name__}")
    limit = MAX_PAYLOAD_BYTES.get(cls)
    if limit is not None and len(payload) > limit:
        detail = f"{len(payload)} bytes, at most {limit} allowed"
        raise DecodeError(cls.__name__, "too_large", detail)
    data = _unseal(cls.__name__, bytes(payload))
    msg = cls()
    try:
        msg.ParseFromString(data)
    except Exception as exc:  # protobuf raises DecodeError, but be total: bad bytes never escape
        # Another kind of message often fails to parse as `cls`: say so when its header tells.
        other = _peek_msg_type(data)
        want = _MSG_TYPES[cls]
        if other is not None and other != want:
            detail = f"payload is a {_msg_type_name(other)}, expected {_msg_type_name(want)}"
            raise DecodeError(cls.__name__, "wrong_msg_type", detail) from None
        raise DecodeError(cls.__name__, "unparsable", f"{type(exc).__name__}: {exc}") from None
    problem = _problem(msg, cls, run_id)
    if problem is not None:
        raise DecodeError(cls.__name__, *problem)
    return msg


class DropCounter:
    """Thread-safe counts of malformed messages per kind.

    `record(kind)` returns True the first time a kind is seen, so the caller logs once per kind:

        try:
            cmd = decode(Command, payload)
        except DecodeError as err:
            if drops.record(err):           # kind = err.msg_name, e.g. "Command"
                log.warning("dropping malformed %s (further ones counted): %s", err.msg_name, err)
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}

    def record(self, kind: str | DecodeError) -> bool:
        """Count one malformed message of `kind` (a name, or a DecodeError: its `msg_name`).

        Returns True if this is the first message of that kind.
        """
        key = kind.msg_name if isinstance(kind, DecodeError) else kind
        with self._lock:
            n = self._counts.get(key, 0)
            self._counts[key] = n + 1
        return n == 0

    def count(self, kind: str) -> int:
        """Messages dropped so far of `kind`."""
        with self._lock:
            return self._counts.get(kind, 0)

    @property
    def total(self) -> int:
        """Messages dropped so far, all kinds."""
        with self._lock:
            return sum(self._counts.values())

    def as_dict(self) -> dict[str, int]:
        """Snapshot of the counts per kind."""
        with self._lock:
            return dict(self._counts)

    def __repr__(self) -> str:
        return f"DropCounter({self.as_dict()})"


def try_decode(
    cls: type[M],
    payload: bytes | bytearray | memoryview,
    drops: DropCounter,
    *,
    run_id: str | None = None,
    log: logging.Logger | None = None,
) -> M | None:
    """`decode`, but a malformed payload is counted in `drops` and gives None.

    The first malformed message of each kind is logged at WARNING on `log` (if given).
    """
    try:
        return decode(cls, payload, run_id=run_id)
    except DecodeError as err:
        if drops.record(err) and log is not None:
            log.warning("dropping malformed %s (further ones only counted): %s", cls.__name__, err)
        return None
