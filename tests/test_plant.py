"""plant.plant without a network: the spawn poses of UAVs that join mid-run."""

from __future__ import annotations

import math

import numpy as np
from swarm.plant.plant import Plant

from swarm import config as cfg
from swarm.wire import messages as msg
from swarm.wire.proto import swarm_pb2 as pb

RUN = "spawn"


class _Bus:
    """What the plant's membership publishes (the topology), kept and ignored."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []

    def put(self, key: str, payload: bytes) -> None:
        self.sent.append((key, payload))


def _join(plant: Plant, name: str, role: str = "follower") -> tuple[int, np.ndarray]:
    req = msg.new(
        msg.JoinRequest, RUN, 0, 1, requested_id=0, agent_name=name, pid=1,
        role=pb.ROLE_LEADER if role == "leader" else pb.ROLE_FOLLOWER,
    )  # fmt: skip
    reply = msg.decode(msg.JoinReply, plant.on_join(msg.encode(req)), run_id=RUN)
    assert reply.accepted, reply.reason
    return reply.uav_id, np.array([reply.spawn.x_m, reply.spawn.y_m, reply.spawn.theta_rad])


def _flying_plant() -> tuple[Plant, float]:
    sc = cfg.load("paper")
    plant = Plant(sc, _Bus(), RUN)
    for i in range(sc.fleet.count):
        _join(plant, f"agent-{i}", "leader" if i == 0 else "follower")
    plant._apply_membership()  # tick 0: the scenario's poses
    plant.tick = 40  # mid-run (the world's poses are what the joins are placed behind)
    return plant, sc.fleet.spawn_spacing_m


def test_one_join_mid_run_spawns_behind_the_tail_on_its_heading():
    plant, spacing = _flying_plant()
    tail = plant.world.pose(plant.chain.order[-1])
    uid, pose = _join(plant, "late")
    assert uid == plant.chain.order[-1]
    # Hand value: spacing metres back along the tail's heading, the same heading.
    expected = tail[:2] - spacing * np.array([math.cos(tail[2]), math.sin(tail[2])])
    np.testing.assert_allclose(pose[:2], expected, atol=1e-12)
    assert pose[2] == tail[2]


def test_joins_between_the_same_ticks_spawn_apart_in_chain_order():
    """Two agents joining before the plant next applies its membership (two cut-off followers
    rejoining together did) spawned on one spot: each goes behind the one before it."""
    plant, spacing = _flying_plant()
    tail = plant.world.pose(plant.chain.order[-1])
    joined = [_join(plant, name) for name in ("late-a", "late-b", "late-c")]
    back = -np.array([math.cos(tail[2]), math.sin(tail[2])])
    for j, (_, pose) in enumerate(joined, start=1):
        np.testing.assert_allclose(pose[:2], tail[:2] + j * spacing * back, atol=1e-9)
    plant._apply_membership()
    new = [u for u, _ in joined]
    assert all(u in plant.world.uav_ids for u in new)
    gaps = [  # each new UAV to every other UAV
        np.linalg.norm(plant.world.pose(u)[:2] - plant.world.pose(v)[:2])
        for u in new
        for v in plant.world.uav_ids
        if v != u
    ]
    assert min(gaps) >= spacing - 1e-9
