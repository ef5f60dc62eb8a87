"""Wire schema: round trips, every rejection path of `decode`, helpers, generated code in sync."""

from __future__ import annotations

import logging
import math
import os
import re
import subprocess
import sys
import threading
import tomllib
from pathlib import Path

import pytest
from google.protobuf import descriptor_pb2
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.message import Message
from message_paths import leaf_paths, set_path

from swarm.recording import foxglove as fp
from swarm.wire import messages as sm
from swarm.wire.examples import example
from swarm.wire.keys import Topic
from swarm.wire.proto import swarm_pb2

ROOT = Path(__file__).resolve().parents[1]
ALL = sm.MESSAGE_CLASSES
ids = [c.__name__ for c in ALL]


def _raw(msg: Message) -> bytes:
    """The wire payload of a message that `encode` would refuse (sealed with its CRC)."""
    return sm.seal(msg.SerializeToString())


# --- round trips --------------------------------------------------------------------------------


@pytest.mark.parametrize("cls", ALL, ids=ids)
def test_round_trip_every_message(cls: type[Message]) -> None:
    msg = example(cls)
    # every field of the example is set, so the round trip covers the whole message
    set_names = {f.name for f, _ in msg.ListFields()}
    assert set_names == {f.name for f in cls.DESCRIPTOR.fields}
    payload = sm.encode(msg)
    assert isinstance(payload, bytes)
    back = sm.decode(cls, payload)
    assert type(back) is cls
    assert back == msg
    assert back.header.schema_version == sm.SCHEMA_VERSION == 2
    assert back.header.msg_type == sm.msg_type_of(cls)
    # bytearray / memoryview payloads (e.g. from zenoh buffers) decode the same
    assert sm.decode(cls, bytearray(payload)) == msg
    assert sm.decode(cls, memoryview(payload)) == msg


def test_round_trip_extreme_header_values() -> None:
    msg = sm.new(sm.Command, "r", 2**64 - 1, -(2**63), 2**32 - 1, v_mps=-1e308, omega_radps=5e-324)
    assert sm.decode(sm.Command, sm.encode(msg)) == msg


def test_every_message_kind_has_a_distinct_msg_type() -> None:
    values = [sm.msg_type_of(c) for c in ALL]
    assert len(set(values)) == len(values) == len(sm.MsgType.values()) - 1
    assert 0 not in values  # 0 = unspecified is never a valid kind


def test_new_and_make_header() -> None:
    reply = sm.new(sm.JoinReply, "run-1", 5, 123, 0, uav_id=4, run_id="run-1", accepted=True)
    assert reply.header.run_id == "run-1" and reply.header.tick == 5
    assert reply.header.stamp_ns == 123 and reply.header.uav_id == 0
    assert reply.uav_id == 4  # the message's own field, not the header's
    h = sm.make_header(sm.Telemetry, run_id="r", tick=1, stamp_ns=2, uav_id=3)
    assert h.msg_type == swarm_pb2.MSG_TYPE_TELEMETRY and h.schema_version == 2
    with pytest.raises(TypeError):
        sm.make_header(sm.Header, run_id="r", tick=1, stamp_ns=2)


def test_message_class_per_topic() -> None:
    assert sm.message_class(Topic.MEASUREMENT) is sm.Measurement
    assert sm.message_class(Topic.COMMAND) is sm.Command
    assert sm.message_class(Topic.STATE) is sm.AgentState
    assert sm.message_class(Topic.TELEMETRY) is sm.Telemetry
    assert sm.message_class(Topic.TRACE) is sm.NetworkTrace
    assert sm.message_class(Topic.PLANT_STATE) is sm.PlantState
    assert sm.message_class(Topic.TOPOLOGY) is sm.Topology
    assert sm.message_class(Topic.SUMMARY) is sm.RunSummary
    assert sm.message_class(Topic.FAULTS) is sm.FaultCounters
    for t in (Topic.JOIN, Topic.ALIVE_UAV, Topic.ALIVE_PLANT):
        assert sm.message_class(t) is None


# --- rejections ---------------------------------------------------------------------------------


def _rejects(cls: type[Message], payload: bytes, kind: str, **kw: object) -> sm.DecodeError:
    with pytest.raises(sm.DecodeError) as info:
        sm.decode(cls, payload, **kw)
    err = info.value
    assert isinstance(err, ValueError)
    assert err.kind == kind, str(err)
    assert err.msg_name == cls.__name__
    return err


@pytest.mark.parametrize("cls", ALL, ids=ids)
@pytest.mark.parametrize(
    "payload",
    [b"\xff", b"\x0a\x05\x08", b"\x08\x96", b"\x0a\xff\xff\xff\xff\x0f", b"\x07" * 5],
    ids=["bad-tag", "truncated-submessage", "truncated-varint", "huge-length", "bad-wire-type"],
)
def test_unparsable_bytes(cls: type[Message], payload: bytes) -> None:
    _rejects(cls, sm.seal(payload), "unparsable")
    _rejects(cls, payload, "checksum")  # unsealed: no CRC trailer


@pytest.mark.parametrize("cls", ALL, ids=ids)
def test_every_single_bit_flip_is_caught_by_the_crc(cls: type[Message]) -> None:
    """CRC-32 detects every single-bit error (a closed-form property of the code): a corrupted
    payload never reaches the parser, even one that would still parse."""
    payload = sm.encode(example(cls))
    assert payload[-6:-4] == sm.CRC_TAG
    for i in range(len(payload) * 8):
        data = bytearray(payload)
        data[i // 8] ^= 1 << (i % 8)
        _rejects(cls, bytes(data), "checksum")


def test_crc_trailer_is_an_unknown_field_to_protobuf() -> None:
    """Standard protobuf parsers read a wire payload as the message (the trailer is skipped)."""
    payload = sm.encode(example(sm.Command))
    parsed = sm.Command.FromString(payload)
    parsed.DiscardUnknownFields()
    assert parsed == example(sm.Command)
    assert payload[:-6] == example(sm.Command).SerializeToString()


@pytest.mark.parametrize("cls", ALL, ids=ids)
def test_missing_header(cls: type[Message]) -> None:
    msg = example(cls)
    msg.ClearField("header")
    _rejects(cls, _raw(msg), "missing_header")
    _rejects(cls, sm.seal(b""), "missing_header")
    with pytest.raises(sm.EncodeError):
        sm.encode(msg)


@pytest.mark.parametrize("cls", ALL, ids=ids)
def test_wrong_msg_type(cls: type[Message]) -> None:
    for other in ALL:
        if other is not cls:
            # Same field numbers would often parse: only the header's kind tells them apart.
            err = _rejects(cls, sm.encode(example(other)), "wrong_msg_type")
            assert sm.MsgType.Name(sm.msg_type_of(other)) in str(err)
    msg = example(cls)
    msg.header.msg_type = 0
    _rejects(cls, _raw(msg), "wrong_msg_type")
    msg.header.msg_type = 999  # undefined number on an open enum
    _rejects(cls, _raw(msg), "wrong_msg_type")


@pytest.mark.parametrize("cls", ALL, ids=ids)
@pytest.mark.parametrize("version", [0, 1, 3, 2**32 - 1])
def test_unknown_schema_version(cls: type[Message], version: int) -> None:
    msg = example(cls)
    msg.header.schema_version = version
    _rejects(cls, _raw(msg), "schema_version")
    with pytest.raises(sm.EncodeError):
        sm.encode(msg)


@pytest.mark.parametrize("cls", ALL, ids=ids)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf], ids=["nan", "inf", "-inf"])
def test_non_finite_floats_anywhere(cls: type[Message], bad: float) -> None:
    paths = leaf_paths(example(cls), FieldDescriptor.CPPTYPE_DOUBLE)
    if cls not in (sm.JoinRequest, sm.Topology, sm.FaultCounters, sm.ScenarioInfo):  # no floats
        assert paths
    for path in paths:
        msg = example(cls)
        set_path(msg, path, bad)
        _rejects(cls, _raw(msg), "non_finite")
        with pytest.raises(sm.EncodeError) as info:
            sm.encode(msg)
        assert info.value.kind == "non_finite"


@pytest.mark.parametrize(
    ("cls", "field"),
    [
        (sm.AgentState, "mode"),
        (sm.Telemetry, "mode"),
        (sm.Telemetry, "solver_status"),
        (sm.JoinRequest, "role"),
        (sm.JoinReply, "role"),
    ],
)
def test_undefined_enum_value(cls: type[Message], field: str) -> None:
    msg = example(cls)
    setattr(msg, field, 77)
    _rejects(cls, _raw(msg), "invalid_enum")


@pytest.mark.parametrize("name", ["u", "u_c", "d_hat"])
@pytest.mark.parametrize("length", [0, 1, 3])
def test_telemetry_vectors_have_two_entries(name: str, length: int) -> None:
    msg = example(sm.Telemetry)
    msg.ClearField(name)
    getattr(msg, name).extend([0.5] * length)
    _rejects(sm.Telemetry, _raw(msg), "invalid_value")


def test_command_policy_round_trip() -> None:
    """command_and_state encodes a policy; policy_of gives back the same arrays (floats exact)."""
    import numpy as np

    m = example(sm.Measurement)
    ref = np.array([1.5, -2.0, 0.3, 15.7, 0.0314])
    e = np.array([0.02, -0.01, 0.004])
    u_c = np.array([-0.05, 0.01])
    gain = np.array([[-2.03, -0.024, -0.058], [0.006, -0.227, -4.705]])
    cmd, _ = sm.command_and_state("r", m, 15.0, 0.03, [(15.1, 0.03)], 1, [(ref, e, u_c, gain)])
    got = sm.decode(sm.Command, sm.encode(cmd))
    [(r2, e2, u2, k2)] = sm.policy_of(got)
    assert np.array_equal(r2, ref) and np.array_equal(e2, e)
    assert np.array_equal(u2, u_c) and np.array_equal(k2, gain)
    plain, _ = sm.command_and_state("r", m, 15.0, 0.03, [], 1)  # an agent without a policy
    assert len(sm.policy_of(sm.decode(sm.Command, sm.encode(plain)))) == 0


@pytest.mark.parametrize("name", ["policy_ref", "policy_e_pred", "policy_u_c", "policy_gain"])
def test_command_policy_fields_must_agree_on_the_number_of_ticks(name: str) -> None:
    msg = example(sm.Command)
    getattr(msg, name).append(1.0)
    _rejects(sm.Command, _raw(msg), "invalid_value")
    msg = example(sm.Command)
    msg.ClearField(name)
    _rejects(sm.Command, _raw(msg), "invalid_value")


def test_the_telemetry_a_command_carries_is_validated_as_telemetry() -> None:
    msg = example(sm.Command)
    assert msg.HasField("telemetry") and sm.decode(sm.Command, sm.encode(msg)) == msg
    msg.telemetry.u.append(0.5)  # three values of a 2-vector
    err = _rejects(sm.Command, _raw(msg), "invalid_value")
    assert "telemetry: u has 3 values" in str(err)
    msg = example(sm.Command)
    msg.telemetry.header.msg_type = sm.msg_type_of(sm.Command)
    _rejects(sm.Command, _raw(msg), "wrong_msg_type")
    msg = example(sm.Command)
    msg.telemetry.error.xe_m = float("nan")
    _rejects(sm.Command, _raw(msg), "non_finite")


@pytest.mark.parametrize(("field", "value"), [("tick", 8), ("uav_id", 4)])
def test_a_commands_telemetry_is_of_its_tick_and_uav(field: str, value: int) -> None:
    msg = example(sm.Command, tick=7, uav_id=3)
    setattr(msg.telemetry.header, field, value)
    err = _rejects(sm.Command, _raw(msg), "invalid_value")
    assert "telemetry of tick" in str(err)


def test_network_trace_shape_must_match() -> None:
    msg = example(sm.NetworkTrace)
    msg.values.append(1.0)
    _rejects(sm.NetworkTrace, _raw(msg), "invalid_value")
    msg = example(sm.NetworkTrace)
    msg.n_states += 1
    _rejects(sm.NetworkTrace, _raw(msg), "invalid_value")
    empty = sm.new(sm.NetworkTrace, "r", 0, 0, 1)
    assert sm.decode(sm.NetworkTrace, sm.encode(empty)) == empty


@pytest.mark.parametrize("cls", sorted(sm.UAV_MESSAGE_CLASSES, key=lambda c: c.__name__))
def test_per_uav_messages_need_a_uav_id(cls: type[Message]) -> None:
    msg = example(cls)
    msg.header.uav_id = 0
    _rejects(cls, _raw(msg), "invalid_value")


def test_run_id_check() -> None:
    payload = sm.encode(example(sm.Command, run_id="run-a"))
    assert sm.decode(sm.Command, payload, run_id="run-a").header.run_id == "run-a"
    _rejects(sm.Command, payload, "run_id", run_id="run-b")


def test_unknown_fields_are_tolerated() -> None:
    """A newer sender within schema version 1 may add fields: receivers ignore them."""
    body = example(sm.Command).SerializeToString() + b"\xa8\x06\x01"  # field 101, varint 1
    back = sm.decode(sm.Command, sm.seal(body))
    assert back.SerializeToString() == body  # kept, so a relay forwards them unchanged
    back.DiscardUnknownFields()
    assert back == example(sm.Command)


def test_programming_errors_are_type_errors() -> None:
    with pytest.raises(TypeError):
        sm.decode(sm.Header, b"")
    with pytest.raises(TypeError):
        sm.decode(sm.Command, "not bytes")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        sm.encode(sm.Header())


def test_encode_without_check_sends_anything() -> None:
    msg = example(sm.Command)
    msg.v_mps = math.nan
    payload = sm.encode(msg, check=False)
    _rejects(sm.Command, payload, "non_finite")


# --- DropCounter / try_decode -------------------------------------------------------------------


def test_drop_counter_reports_first_of_each_kind() -> None:
    drops = sm.DropCounter()
    assert drops.record("Command") is True
    assert drops.record("Command") is False
    assert drops.record("AgentState") is True
    err = sm.DecodeError("Command", "unparsable", "x")
    assert drops.record(err) is False
    assert drops.count("Command") == 3
    assert drops.count("Telemetry") == 0
    assert drops.total == 4
    assert drops.as_dict() == {"Command": 3, "AgentState": 1}


def test_drop_counter_is_thread_safe() -> None:
    drops = sm.DropCounter()
    firsts: list[bool] = []

    def worker() -> None:
        for _ in range(5000):
            if drops.record("k"):
                firsts.append(True)

    threads = [threading.Thread(target=worker) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert drops.count("k") == 20_000
    assert firsts == [True]


def test_try_decode_logs_once_per_kind(caplog: pytest.LogCaptureFixture) -> None:
    drops = sm.DropCounter()
    log = logging.getLogger("test.try_decode")
    good = sm.encode(example(sm.Command))
    with caplog.at_level(logging.WARNING, logger="test.try_decode"):
        assert sm.try_decode(sm.Command, good, drops, log=log) == example(sm.Command)
        for _ in range(3):
            assert sm.try_decode(sm.Command, b"\xff", drops, log=log) is None
        assert sm.try_decode(sm.Measurement, good, drops, log=log) is None
    assert drops.as_dict() == {"Command": 3, "Measurement": 1}
    assert len(caplog.records) == 2


# --- foxglove poses -----------------------------------------------------------------------------


@pytest.mark.parametrize("theta", [0.0, 0.5, -1.0, math.pi, 3 * math.pi / 2])
def test_yaw_to_quaternion(theta: float) -> None:
    qx, qy, qz, qw = fp.yaw_to_quaternion(theta)
    assert qx == qy == 0.0
    assert math.isclose(qz * qz + qw * qw, 1.0)
    # yaw recovered from the quaternion (z-rotation): atan2(2 w z, 1 - 2 z^2)
    yaw = math.atan2(2 * qw * qz, 1 - 2 * qz * qz)
    assert math.isclose(math.remainder(yaw - theta, 2 * math.pi), 0.0, abs_tol=1e-12)


def test_pose_in_frame_and_frame_transform() -> None:
    stamp = 1_700_000_000_123_456_789
    pose = fp.pose_in_frame(1.5, -2.0, 0.25, stamp)
    assert pose.DESCRIPTOR.full_name == "foxglove.PoseInFrame"
    assert pose.frame_id == "world"
    assert pose.timestamp.ToNanoseconds() == stamp
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == (1.5, -2.0, 0.0)
    assert math.isclose(pose.pose.orientation.z, math.sin(0.125))
    assert math.isclose(pose.pose.orientation.w, math.cos(0.125))
    assert fp.pose_in_frame(0, 0, 0, 5, frame_id="map").frame_id == "map"

    tf = fp.frame_transform(1.5, -2.0, 0.25, stamp, 7)
    assert tf.DESCRIPTOR.full_name == "foxglove.FrameTransform"
    assert (tf.parent_frame_id, tf.child_frame_id) == ("world", "uav7")
    assert tf.timestamp.ToNanoseconds() == stamp
    assert (tf.translation.x, tf.translation.y, tf.translation.z) == (1.5, -2.0, 0.0)
    assert math.isclose(tf.rotation.z, math.sin(0.125))
    assert math.isclose(tf.rotation.w, math.cos(0.125))
    assert fp.uav_frame_id(3) == "uav3"


# --- generated code -----------------------------------------------------------------------------

_VERSION_LINE = re.compile(r"^# Protobuf Python Version: .*$", re.M)
_VERSION_CALL = re.compile(r"ValidateProtobufRuntimeVersion\([^)]*\)", re.S)
_GENCODE_VERSION = re.compile(
    r"ValidateProtobufRuntimeVersion\(\s*_runtime_version\.Domain\.PUBLIC,\s*(\d+),\s*(\d+),\s*(\d+),"
)


def _normalise(text: str) -> str:
    """Generated text without the protoc version stamp (differs between grpcio-tools builds)."""
    return _VERSION_CALL.sub("ValidateProtobufRuntimeVersion(...)", _VERSION_LINE.sub("", text))


def test_generated_code_is_in_sync(tmp_path: Path) -> None:
    """Regenerating swarm_pb2.py/.pyi from swarm.proto with tools/gen_proto.sh gives the
    committed files (up to the protoc version stamp), and the same descriptor."""
    env = {**os.environ, "PYTHON": sys.executable}
    subprocess.run(["bash", str(ROOT / "tools/gen_proto.sh"), str(tmp_path)], check=True, env=env)
    for name in ("swarm_pb2.py", "swarm_pb2.pyi"):
        fresh = (tmp_path / "swarm/wire/proto" / name).read_text()
        committed = (ROOT / "swarm/wire/proto" / name).read_text()
        assert _normalise(fresh) == _normalise(committed), (
            f"swarm/wire/proto/{name} is stale: run tools/gen_proto.sh and commit the result"
        )
    # Semantic check too: protoc's own descriptor of the .proto equals the imported one.
    fds_path = tmp_path / "swarm.fds"
    subprocess.run(
        [
            sys.executable,
            "-m",
            "grpc_tools.protoc",
            f"-I{ROOT}",
            f"--descriptor_set_out={fds_path}",
            str(ROOT / "swarm/wire/proto/swarm.proto"),
        ],
        check=True,
    )
    fds = descriptor_pb2.FileDescriptorSet.FromString(fds_path.read_bytes())
    for message in fds.file[0].message_type:
        for f in message.field:
            f.ClearField("json_name")  # protoc fills it, the runtime's CopyToProto does not
    imported = descriptor_pb2.FileDescriptorProto()
    swarm_pb2.DESCRIPTOR.CopyToProto(imported)
    assert len(fds.file) == 1
    assert fds.file[0] == imported
    assert imported.name == "swarm/wire/proto/swarm.proto" and imported.package == "swarm"


def test_gencode_runs_on_the_oldest_allowed_protobuf() -> None:
    """The generated code refuses runtimes older than the protoc that made it, so pyproject's
    lower bound for protobuf must not be below that version (a fresh install must import it)."""
    text = (ROOT / "swarm/wire/proto/swarm_pb2.py").read_text()
    match = _GENCODE_VERSION.search(text)
    assert match is not None
    gencode = tuple(int(x) for x in match.groups())
    deps = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    (spec,) = [d for d in deps if re.match(r"protobuf\b", d)]
    floor = re.search(r">=\s*([\d.]+)", spec)
    assert floor is not None, spec
    lower = tuple(int(x) for x in floor.group(1).split("."))
    lower += (0,) * (3 - len(lower))
    assert gencode <= lower, f"gencode {gencode} needs protobuf>={'.'.join(map(str, gencode))}"


def test_schema_version_constant_matches_proto_comment() -> None:
    proto = (ROOT / "swarm/wire/proto/swarm.proto").read_text()
    assert re.search(r"uint32 schema_version = 1;\s*// current: 2", proto)
    assert sm.SCHEMA_VERSION == 2


def test_peek_header_and_class_of() -> None:
    for cls in ALL:
        header = sm.peek_header(sm.encode(example(cls)))
        assert sm.class_of(header.msg_type) is cls
    assert sm.class_of(0) is None and sm.class_of(999) is None
    with pytest.raises(sm.DecodeError) as info:
        sm.peek_header(b"\xff")
    assert info.value.kind == "unparsable"
    with pytest.raises(sm.DecodeError) as info:
        sm.peek_header(b"")
    assert info.value.kind == "missing_header"


def test_every_solver_status_has_its_wire_twin():
    """Agents and simulated recordings report a QPStatus by its name on the wire."""
    from swarm.qp.problem import QPStatus
    from swarm.wire.proto import swarm_pb2 as pb

    by_name = sm.SOLVER_STATUS_BY_NAME
    for s in QPStatus:
        assert by_name[s.name] == pb.SolverStatus.Value("SOLVER_STATUS_" + s.name)
    assert by_name["NOT_RUN"] == pb.SOLVER_STATUS_NOT_RUN == 6


def test_a_uav_summary_carries_a_metric_without_samples_as_no_samples() -> None:
    """NaN never goes on the wire (receivers reject it): a UAV gone before the second half has
    its second-half RMS sent as NO_SAMPLES, read back as NaN; every other value as it is."""
    from swarm.model.metrics import UavMetrics

    u = UavMetrics(7, 1.5, float("nan"), 0.25, 0.0, 3.0, 9.0, 12, 2e-5, float("inf"))
    m = sm.new(sm.RunSummary, "r", 1, 1)
    sm.add_uav_summary(m, u)
    (w,) = m.uavs
    assert (w.uav_id, w.rms_error_m, w.final_error_m, w.solver_iterations_max) == (7, 1.5, 0.25, 12)
    assert w.rms_error_second_half_m == sm.NO_SAMPLES == w.solve_time_p99_s == -1.0
    assert math.isnan(sm.metric_from_wire(w.rms_error_second_half_m))
    assert sm.metric_from_wire(w.rms_error_m) == 1.5
    assert sm.decode(sm.RunSummary, sm.encode(m), run_id="r").uavs[0] == w
