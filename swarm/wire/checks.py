"""Field checks of a decoded message: every float finite, every enum value defined, recursively.

protobuf parses a NaN, an infinity or an undefined enum number (proto3 enums are open) without
complaint; :mod:`swarm.wire.messages` rejects such payloads with these checks. What to check is
worked out once per message type from its descriptor (:func:`_plan_of`), so a check reads only
the fields that can be wrong, through C-level getters: walking ``ListFields()`` and the field
descriptors on every message cost 41 us of a Command's 45 us decode, the plant's largest cost
per tick at N = 50 (measured: ``python bench/messages.py``).

:func:`all_valid` is the hot path: one function per message type, generated from its descriptor
(:func:`_fast_check_of`), that adds up every float of the message and its submessages and
tests the sum once (a sum is finite only if every term is: NaN and infinities propagate; an
overflow of finite terms only sends the message down the slow path) and looks every enum value
up in its set. It answers only yes or no; :func:`first_problem` names the field for the
message that is not (or overflowed). A Command's check takes 5-7 us against 17 us for
:func:`first_problem`, and its decode 12 us instead of 32 (``python bench/messages.py``).

Pure python: no zenoh, rerun or mcap import here.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

from google.protobuf.descriptor import Descriptor, FieldDescriptor
from google.protobuf.message import Message

_FLOATS = frozenset({FieldDescriptor.CPPTYPE_DOUBLE, FieldDescriptor.CPPTYPE_FLOAT})
Problem = tuple[str, str]  # (kind, detail), the DecodeError/EncodeError fields


@dataclass(frozen=True)
class _Plan:
    """What to check in a message of one type (field names in field-number order)."""

    floats: tuple[str, ...]  # singular float/double fields
    get_floats: Callable[[Message], tuple] | None  # their values at once
    float_lists: tuple[str, ...]  # repeated float/double fields
    enums: tuple[tuple[str, frozenset[int], str, bool], ...]  # name, defined, type, repeated
    subs: tuple[tuple[str, bool], ...]  # message fields: name, repeated


def _getter(names: tuple[str, ...]) -> Callable[[Message], tuple] | None:
    if not names:
        return None
    if len(names) == 1:  # attrgetter of one name returns the value, not a 1-tuple
        name = names[0]
        return lambda m: (getattr(m, name),)
    return operator.attrgetter(*names)


@cache
def _plan_of(desc: Descriptor) -> _Plan:
    floats, float_lists, enums, subs = [], [], [], []
    for f in sorted(desc.fields, key=lambda f: f.number):
        repeated = f.is_repeated
        if f.cpp_type in _FLOATS:
            (float_lists if repeated else floats).append(f.name)
        elif f.cpp_type == FieldDescriptor.CPPTYPE_ENUM:
            defined = frozenset(f.enum_type.values_by_number)
            enums.append((f.name, defined, f.enum_type.name, repeated))
        elif f.cpp_type == FieldDescriptor.CPPTYPE_MESSAGE:
            subs.append((f.name, repeated))
    return _Plan(tuple(floats), _getter(tuple(floats)), tuple(float_lists), tuple(enums),
                 tuple(subs))  # fmt: skip


def first_problem(msg: Message, path: str = "") -> Problem | None:
    """The first non-finite float or undefined enum value in ``msg`` and its submessages, as
    (kind, detail) naming the field (e.g. ``telemetry.error.xe_m``), or None."""
    plan = _plan_of(msg.DESCRIPTOR)
    isfinite = math.isfinite
    if plan.get_floats is not None and not all(map(isfinite, plan.get_floats(msg))):
        for name in plan.floats:
            if not isfinite(getattr(msg, name)):
                return "non_finite", f"{path}{name} holds a NaN or infinity"
    for name in plan.float_lists:
        if not all(map(isfinite, getattr(msg, name))):
            return "non_finite", f"{path}{name} holds a NaN or infinity"
    for name, defined, type_name, repeated in plan.enums:
        value: Any = getattr(msg, name)
        for v in value if repeated else (value,):
            if v not in defined:
                return "invalid_enum", f"{path}{name}={v} is not a {type_name} value"
    for name, repeated in plan.subs:
        if repeated:
            for i, sub in enumerate(getattr(msg, name)):
                problem = first_problem(sub, f"{path}{name}[{i}].")
                if problem is not None:
                    return problem
        elif msg.HasField(name):
            problem = first_problem(getattr(msg, name), f"{path}{name}.")
            if problem is not None:
                return problem
    return None


def all_valid(msg: Message) -> bool:
    """True if every float of ``msg`` and its submessages is finite and every enum value is
    defined (then :func:`first_problem` is None); False if not, or if the finite floats'
    sum overflowed (then ask :func:`first_problem`)."""
    return _fast_check_of(msg.DESCRIPTOR)(msg)


@cache
def _fast_check_of(desc: Descriptor) -> Callable[[Message], bool]:
    """The generated check of messages of type ``desc`` (see the module docstring). proto3: an
    unset submessage reads as its defaults (zeros, enum value 0, which proto3 requires to be
    defined), so submessages are read without HasField."""
    env: dict[str, Any] = {"isfinite": math.isfinite}
    try:
        src = _source(desc, env)
    except RecursionError:  # a type that contains itself cannot be unrolled (swarm's do not)
        return lambda msg: False  # always the slow path
    exec(compile(src, f"<check of {desc.full_name}>", "exec"), env)
    return env["check"]


def _source(desc: Descriptor, env: dict) -> str:
    """The generated check's source (kept for reading: ``_source(pb.Command.DESCRIPTOR, {})``)."""
    body: list[str] = []
    _emit(desc, "m", body, env, depth=0, seen=())
    return "def check(m):\n    s = 0.0\n" + "".join(body) + "    return isfinite(s)\n"


def _emit(desc: Descriptor, var: str, body: list[str], env: dict, depth: int, seen: tuple) -> None:
    if desc.full_name in seen:
        raise RecursionError(f"{desc.full_name} contains itself")
    plan = _plan_of(desc)
    pad = "    " * (depth + 1)
    terms = [f"{var}.{name}" for name in plan.floats]
    terms += [f"sum({var}.{name}[:])" for name in plan.float_lists]  # a slice: 3x faster
    if terms:
        body.append(f"{pad}s += {' + '.join(terms)}\n")
    for name, defined, _type_name, repeated in plan.enums:
        key = f"E{len(env)}"
        env[key] = defined
        if repeated:  # none in the schema: leave any to the slow path
            body.append(f"{pad}if {var}.{name}:\n{pad}    return False\n")
        else:
            body.append(f"{pad}if {var}.{name} not in {key}:\n{pad}    return False\n")
    for name, repeated in plan.subs:
        sub = desc.fields_by_name[name].message_type
        inner = f"v{depth}_{len(body)}"
        if repeated:
            body.append(f"{pad}for {inner} in {var}.{name}:\n")
            n_lines = len(body)
            _emit(sub, inner, body, env, depth + 1, (*seen, desc.full_name))
            if len(body) == n_lines:  # nothing to check in it
                body.append(f"{pad}    pass\n")
        else:
            body.append(f"{pad}{inner} = {var}.{name}\n")
            _emit(sub, inner, body, env, depth, (*seen, desc.full_name))


# --- tick plausibility ------------------------------------------------------------------------

TICK_WINDOW = 1000
"""How far (in ticks) a tick-stamped message may be from the receiver's clock (the plant's
tick, an agent's last measured tick). Why this size: honest messages are within a few ticks
(a late command is one to a few ticks behind; an agent answers the measurement it got), and
1000 ticks is 50 s of the paper's 0.05 s ticks, longer than a departure grace or a Zenoh lease
after which the plant has removed a silent UAV anyway. Why a window at all: a forged tick of
2**63 made a receiver treat every later honest message as old (an agent's re-linking froze)
or kept a summary sample per forged tick. See :func:`tick_plausible`."""

MAX_TICKS_PER_S = 10_000
"""Ticks a plant can run per wall second at most (lockstep on loopback reaches ~1000; real time
at --speed 100 with 0.01 s ticks 10,000): a receiver that has heard nothing for ``s`` seconds
accepts a jump of ``TICK_WINDOW + MAX_TICKS_PER_S * s`` ticks ahead (an agent that was hung)."""


def tick_plausible(
    tick: int, clock: int, silent_s: float = 0.0, *, behind: int | None = TICK_WINDOW
) -> bool:
    """True if ``tick`` is within the window of ``clock``: at most ``TICK_WINDOW +
    MAX_TICKS_PER_S * silent_s`` ahead and ``behind`` ticks behind (None: any tick behind)."""
    ahead = TICK_WINDOW + MAX_TICKS_PER_S * max(0.0, silent_s)
    if tick > clock + ahead:
        return False
    return behind is None or tick >= clock - behind
