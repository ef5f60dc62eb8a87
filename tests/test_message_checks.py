"""swarm.wire.checks: the generated yes/no check (all_valid) agrees with the check that names
the field (first_problem) on every float and every enum of every message, nested ones too, and
an overflowing sum of finite floats only takes the slow path."""

from __future__ import annotations

import math

import pytest
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message
from message_paths import leaf_paths, set_path

from swarm.wire import messages as sm
from swarm.wire.checks import _source, all_valid, first_problem
from swarm.wire.examples import example

ALL = sm.MESSAGE_CLASSES
ids = [c.__name__ for c in ALL]


@pytest.mark.parametrize("cls", ALL, ids=ids)
def test_every_example_is_valid_both_ways(cls: type[Message]) -> None:
    msg = example(cls)
    assert all_valid(msg) and first_problem(msg) is None
    assert all_valid(cls())  # unset submessages read as their defaults: zeros, enum 0


@pytest.mark.parametrize("cls", ALL, ids=ids)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_a_non_finite_float_anywhere_fails_both(cls: type[Message], bad: float) -> None:
    for path in leaf_paths(example(cls), FieldDescriptor.CPPTYPE_DOUBLE):
        msg = example(cls)
        set_path(msg, path, bad)
        assert not all_valid(msg), path
        assert first_problem(msg)[0] == "non_finite", path


@pytest.mark.parametrize("cls", ALL, ids=ids)
def test_an_undefined_enum_value_anywhere_fails_both(cls: type[Message]) -> None:
    paths = leaf_paths(example(cls), FieldDescriptor.CPPTYPE_ENUM)
    assert paths  # every message has its header's msg_type at least
    for path in paths:
        msg = example(cls)
        set_path(msg, path, 77)
        assert not all_valid(msg), path
        assert first_problem(msg)[0] == "invalid_enum", path


def test_an_overflowing_sum_of_finite_floats_is_left_to_the_slow_path() -> None:
    cmd = example(sm.Command)
    cmd.v_mps = cmd.omega_radps = 1e308  # finite, their sum is not
    assert not all_valid(cmd)
    assert first_problem(cmd) is None
    back = sm.decode(sm.Command, sm.seal(cmd.SerializeToString()))
    assert back.v_mps == 1e308


def test_the_generated_check_reads_nested_and_repeated_fields() -> None:
    src = _source(sm.Command.DESCRIPTOR, {})
    assert "sum(m.policy_gain[:])" in src and ".reference" in src and ".error" in src
    assert "for " in _source(sm.PlantState.DESCRIPTOR, {})  # its repeated UAVs
    compile(_source(sm.Topology.DESCRIPTOR, {}), "<t>", "exec")  # links: nothing to check
