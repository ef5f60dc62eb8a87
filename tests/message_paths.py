"""Test helpers: paths to the fields of a message (and its submessages), and setting one."""

from __future__ import annotations

from google.protobuf.message import Message


def leaf_paths(msg: Message, cpp_type: int, prefix: tuple = ()) -> list[tuple]:
    """Paths (field names, or (name, index) in repeated fields) to every set field of C++ type
    ``cpp_type`` (a FieldDescriptor.CPPTYPE_*) in ``msg`` and its submessages."""
    paths = []
    for field, value in msg.ListFields():
        if field.cpp_type == cpp_type:
            if field.is_repeated:
                paths += [(*prefix, (field.name, i)) for i in range(len(value))]
            else:
                paths.append((*prefix, field.name))
        elif field.cpp_type == field.CPPTYPE_MESSAGE:
            subs = value if field.is_repeated else [value]
            for i, sub in enumerate(subs):
                step = (field.name, i) if field.is_repeated else field.name
                paths += leaf_paths(sub, cpp_type, (*prefix, step))
    return paths


def set_path(msg: Message, path: tuple, value: object) -> None:
    """Set the field at ``path`` (as :func:`leaf_paths` gives it) to ``value``."""
    target = msg
    for step in path[:-1]:
        target = (
            getattr(target, step[0])[step[1]] if isinstance(step, tuple) else getattr(target, step)
        )
    last = path[-1]
    if isinstance(last, tuple):
        getattr(target, last[0])[last[1]] = value
    else:
        setattr(target, last, value)
