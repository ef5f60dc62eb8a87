"""Fuzzing every decoder: whatever the bytes, only DecodeError may escape `decode`.

Each decoder gets >= 10,000 inputs: random bytes, and valid payloads (of its own and of other
message kinds) mutated by bit flips, byte overwrites, insertions, deletions, truncation and
splicing. Half the mutants are re-sealed with a valid CRC-32 (as a sender with a bug would send
them) so that they reach the parser and the validators, not only the checksum. A decoded message
must be of the requested class and pass validation again.
"""

from __future__ import annotations

import math
import random

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarm.wire import messages as sm
from swarm.wire.examples import example

pytestmark = pytest.mark.faults

# Valid payloads to mutate: examples of every kind, plus variants with other sizes.
# Seeds are protobuf bodies (wire payloads without their CRC trailer).
_SEEDS: list[bytes] = [sm.encode(example(cls))[:-6] for cls in sm.MESSAGE_CLASSES]
_SEEDS += [
    sm.encode(
        sm.new(sm.NetworkTrace, "fuzz", 1, 2, 5, n_iterations=4, n_states=3, values=[0.5] * 12)
    )[:-6],
    sm.encode(sm.new(sm.PlantState, "fuzz", 1, 2))[:-6],
    sm.encode(sm.new(sm.Command, "fuzz", 2**64 - 1, -(2**63), 2**32 - 1, v_mps=-1e308))[:-6],
]


def _mutate(seed_index: int, rng_seed: int) -> bytes:
    """Mutate seed payload `seed_index` with a PRNG seeded by `rng_seed` (one hypothesis draw
    per input keeps the per-example overhead low enough for 10,000 examples per decoder), then
    seal it with a valid CRC (odd seeds) or with the original payload's (even: corrupted)."""
    rng = random.Random(rng_seed)
    original = _SEEDS[seed_index]
    data = bytearray(original)
    for _ in range(rng.randint(1, 4)):
        op = rng.choice(("flip", "set", "insert", "delete", "truncate", "splice"))
        pos = rng.randrange(len(data)) if data else 0
        if op == "flip" and data:
            data[pos] ^= 1 << rng.randrange(8)
        elif op == "set" and data:
            data[pos] = rng.randrange(256)
        elif op == "insert":
            data[pos:pos] = rng.randbytes(rng.randint(1, 8))
        elif op == "delete" and data:
            del data[pos : pos + rng.randint(1, 8)]
        elif op == "truncate":
            del data[pos:]
        elif op == "splice":
            other = rng.choice(_SEEDS)
            data[pos:] = other[rng.randint(0, len(other)) :]
    if rng_seed % 2:
        return sm.seal(bytes(data))
    return bytes(data) + sm.seal(original)[-6:]


_mutated = st.builds(_mutate, st.integers(0, len(_SEEDS) - 1), st.integers(0, 2**32 - 1))
_inputs = st.one_of(st.binary(max_size=300), _mutated)


def _check_decodes_or_rejects(cls: type, payload: bytes) -> None:
    try:
        msg = sm.decode(cls, payload)
    except sm.DecodeError as err:
        assert err.msg_name == cls.__name__
        assert err.kind in {
            "checksum",
            "unparsable",
            "missing_header",
            "wrong_msg_type",
            "schema_version",
            "run_id",
            "non_finite",
            "invalid_enum",
            "invalid_value",
        }
        return
    # Accepted: it must really be a valid message of that kind.
    assert type(msg) is cls
    assert msg.header.msg_type == sm.msg_type_of(cls)
    sm.validate(msg)
    for field, value in msg.ListFields():
        if isinstance(value, float):
            assert math.isfinite(value), field.name


@pytest.mark.parametrize("cls", sm.MESSAGE_CLASSES, ids=lambda c: c.__name__)
@settings(
    max_examples=10_000,
    deadline=None,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
@given(payload=_inputs)
def test_decoder_only_raises_decode_error(cls: type, payload: bytes) -> None:
    _check_decodes_or_rejects(cls, payload)


def test_mutations_reach_the_validators() -> None:
    """The corpus is not trivially rejected: single bit flips of valid payloads exercise the
    validation paths (not only the parser), and some mutants still decode."""
    kinds: set[str] = set()
    accepted = 0
    for seed, cls in zip(_SEEDS, sm.MESSAGE_CLASSES, strict=False):
        for i in range(len(seed) * 8):
            data = bytearray(seed)
            data[i // 8] ^= 1 << (i % 8)
            try:
                sm.decode(cls, sm.seal(bytes(data)))
                accepted += 1
            except sm.DecodeError as err:
                kinds.add(err.kind)
    assert accepted > 0
    assert {"unparsable", "wrong_msg_type", "schema_version", "non_finite"} <= kinds
