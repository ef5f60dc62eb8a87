"""Poses as foxglove messages (``foxglove.PoseInFrame``, ``foxglove.FrameTransform``), so that
standard viewers show a recording's UAVs. Pure python."""

from __future__ import annotations

import math
from typing import Final

from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

WORLD_FRAME: Final = "world"
"""Frame id of the world (the plant's inertial frame)."""


def uav_frame_id(uav_id: int) -> str:
    """Frame id of a UAV's body frame, e.g. "uav3"."""
    return f"uav{uav_id}"


def yaw_to_quaternion(theta_rad: float) -> tuple[float, float, float, float]:
    """Quaternion (x, y, z, w) of a rotation by `theta_rad` about +z."""
    half = 0.5 * theta_rad
    return 0.0, 0.0, math.sin(half), math.cos(half)


def pose_in_frame(
    x_m: float, y_m: float, theta_rad: float, stamp_ns: int, frame_id: str = WORLD_FRAME
) -> PoseInFrame:
    """A `foxglove.PoseInFrame` for a planar pose (z = 0) in `frame_id`, stamped `stamp_ns`."""
    msg = PoseInFrame(frame_id=frame_id)
    msg.timestamp.FromNanoseconds(stamp_ns)
    msg.pose.position.x = x_m
    msg.pose.position.y = y_m
    qx, qy, qz, qw = yaw_to_quaternion(theta_rad)
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = qx, qy, qz, qw
    return msg


def frame_transform(
    x_m: float,
    y_m: float,
    theta_rad: float,
    stamp_ns: int,
    uav_id: int,
    parent_frame_id: str = WORLD_FRAME,
) -> FrameTransform:
    """A `foxglove.FrameTransform` from `parent_frame_id` to the body frame `uav<uav_id>`."""
    msg = FrameTransform(parent_frame_id=parent_frame_id, child_frame_id=uav_frame_id(uav_id))
    msg.timestamp.FromNanoseconds(stamp_ns)
    msg.translation.x = x_m
    msg.translation.y = y_m
    qx, qy, qz, qw = yaw_to_quaternion(theta_rad)
    r = msg.rotation
    r.x, r.y, r.z, r.w = qx, qy, qz, qw
    return msg
