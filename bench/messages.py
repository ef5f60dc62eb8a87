"""Message codec benchmark: encode, parse, check and decode per message type.

    python bench/messages.py [--json bench-messages.json]

For each of the messages a tick moves (Measurement, Command with policy and telemetry,
AgentState, PlantState of 50 UAVs): microseconds per call of ``encode`` (unchecked, as the hot
paths send), protobuf's parse alone, the field checks of :mod:`swarm.wire.checks`: the
generated yes/no check every decode runs (``all_valid``), the check that names the field
(``first_problem``, run when that says no) and the same checks by walking ``ListFields()`` and
the descriptors on every message (the first implementation, kept here as the reference), and
the whole ``decode`` (CRC, parse, checks):
the best of 5 repeats each (the machine is shared). Last, the decode right after 1 ms of sleep,
as a process of the swarm runs it (it wakes for each message): on this 2-core VM that call is
about 10x slower than in a hot loop (the median of 300).
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import time
import timeit
from pathlib import Path

from google.protobuf.descriptor import FieldDescriptor

from swarm.runtime.cpu_latency import cpu_latency_request
from swarm.wire import messages as msg
from swarm.wire.checks import all_valid, first_problem
from swarm.wire.examples import example

_FLOATS = frozenset({FieldDescriptor.CPPTYPE_DOUBLE, FieldDescriptor.CPPTYPE_FLOAT})


def walk_check(m, path: str = ""):
    """The reference: the field checks by ListFields() and the descriptors, per message."""
    for field, value in m.ListFields():
        name = f"{path}{field.name}"
        if field.cpp_type in _FLOATS:
            if not all(map(math.isfinite, value if field.is_repeated else (value,))):
                return "non_finite", name
        elif field.cpp_type == FieldDescriptor.CPPTYPE_ENUM:
            for v in value if field.is_repeated else (value,):
                if v not in field.enum_type.values_by_number:
                    return "invalid_enum", name
        elif field.cpp_type == FieldDescriptor.CPPTYPE_MESSAGE:
            for i, sub in enumerate(value if field.is_repeated else (value,)):
                problem = walk_check(sub, f"{name}[{i}]." if field.is_repeated else f"{name}.")
                if problem is not None:
                    return problem
    return None


def flight_command() -> msg.Command:
    """A Command as an agent sends it: Nc - 1 = 3 plan and policy ticks, with telemetry."""
    c = example(msg.Command)
    c.plan_v_mps[:] = [1.0] * 3
    c.plan_omega_radps[:] = [0.1] * 3
    c.policy_ref[:], c.policy_e_pred[:] = [0.5] * 15, [0.01] * 9
    c.policy_u_c[:], c.policy_gain[:] = [0.2] * 6, [0.3] * 18
    return c


def plant_state(n: int) -> msg.PlantState:
    s = example(msg.PlantState)
    one = s.uavs[0]
    del s.uavs[:]
    for i in range(n):
        s.uavs.add().CopyFrom(one)
        s.uavs[-1].uav_id = i + 1
    return s


def per_call_us(fn, number: int) -> float:
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def after_idle_us(fn, idle_s: float = 1e-3, samples: int = 300) -> float:
    """Median time of one call right after the thread slept ``idle_s``: a process of the swarm
    runs each tick's code just after waking up, with caches a halted CPU lost."""
    times = []
    for _ in range(samples):
        time.sleep(idle_s)
        t = time.perf_counter_ns()
        fn()
        times.append(time.perf_counter_ns() - t)
    return statistics.median(times) * 1e-3


def measure(name: str, m, number: int) -> dict:
    cls = type(m)
    wire = msg.encode(m)
    body = wire[: -len(msg.CRC_TAG) - 4]
    # A valid message: every check passes.
    assert all_valid(m) and first_problem(m) is None and walk_check(m) is None
    return {
        "message": name,
        "bytes": len(wire),
        "encode_us": per_call_us(lambda: msg.encode(m, check=False), number),
        "parse_us": per_call_us(lambda: cls().ParseFromString(body), number),
        "check_us": per_call_us(lambda: all_valid(m), number),
        "named_check_us": per_call_us(lambda: first_problem(m), number),
        "walk_check_us": per_call_us(lambda: walk_check(m), number),
        "decode_us": per_call_us(lambda: msg.decode(cls, wire), number),
        "decode_after_idle_us": after_idle_us(lambda: msg.decode(cls, wire)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--json", type=Path)
    ap.add_argument("--number", type=int, default=2000, help="calls per repeat")
    a = ap.parse_args()
    cases = [
        ("Measurement", example(msg.Measurement)),
        ("Command (policy, telemetry)", flight_command()),
        ("AgentState", example(msg.AgentState)),
        ("PlantState (50 UAVs)", plant_state(50)),
    ]
    rows = [measure(name, m, a.number) for name, m in cases]
    with cpu_latency_request(0, who="bench") as held:  # the idle cores poll: a warm wake
        for r, (_name, m) in zip(rows, cases, strict=True):
            wire = msg.encode(m)
            r["decode_after_idle_cpu_latency_0_us"] = (
                after_idle_us(lambda: msg.decode(type(m), wire)) if held else None  # noqa: B023
            )
    print(f"{'message':30} {'bytes':>6} {'encode':>7} {'parse':>7} {'check':>7} {'named':>7} "
          f"{'walk':>7} "
          f"{'ratio':>6} {'decode':>7} {'idle 1ms+decode':>16} {'same, PM QoS 0':>15}"
          "   [us per call]")  # fmt: skip
    for r in rows:
        print(
            f"{r['message']:30} {r['bytes']:>6} {r['encode_us']:>7.2f} {r['parse_us']:>7.2f} "
            f"{r['check_us']:>7.2f} {r['named_check_us']:>7.2f} {r['walk_check_us']:>7.2f} "
            f"{r['walk_check_us'] / r['check_us']:>5.1f}x {r['decode_us']:>7.2f}"
            f" {r['decode_after_idle_us']:>16.2f}"
            f" {r['decode_after_idle_cpu_latency_0_us'] or float('nan'):>15.2f}"
        )
    if a.json:
        a.json.write_text(json.dumps({"rows": rows}, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
