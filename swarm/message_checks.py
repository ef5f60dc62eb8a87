"""Field checks of a decoded message: every float finite, every enum value defined, recursively.

protobuf parses a NaN, an infinity or an undefined enum number (proto3 enums are open) without
complaint; :mod:`swarm.messages` rejects such payloads with these checks. What to check is
worked out once per message type from its descriptor (:func:`_plan_of`), so a check reads only
the fields that can be wrong, through C-level getters: walking ``ListFields()`` and the field
descriptors on every message cost 41 us of a Command's 45 us decode, the plant's largest cost
per tick at N = 50 (measured: ``python bench/messages.py``).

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
