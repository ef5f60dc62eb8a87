"""A valid example of every swarm message, every field set (for tests, fuzzers and docs)."""

from __future__ import annotations

from typing import Any

from google.protobuf.message import Message

from swarm.wire.messages import (
    UAV_MESSAGE_CLASSES,
    AgentState,
    Command,
    FaultCounters,
    FaultRule,
    JoinReply,
    JoinRequest,
    Link,
    M,
    Measurement,
    NetworkTrace,
    PlantState,
    Pose2D,
    Reference,
    RunSummary,
    ScenarioInfo,
    Telemetry,
    Topology,
    TrackingError,
    UavSummary,
    UavTruth,
    new,
)
from swarm.wire.proto import swarm_pb2 as pb


def example(cls: type[M], *, run_id: str = "example", tick: int = 7, uav_id: int = 3) -> M:
    """A valid message of class `cls` with every field set to a non-default value.

    For tests, docs and benchmarks of code that moves messages around (`uav_id` is forced to 0
    for messages not about one UAV).
    """
    uid = uav_id if cls in UAV_MESSAGE_CLASSES else 0
    stamp_ns = 1_700_000_000_123_456_789
    ref = Reference(x_m=1.5, y_m=-2.0, theta_rad=0.3, v_mps=1.0, omega_radps=0.05)
    fields: dict[type[Message], dict[str, Any]] = {
        Measurement: {
            "x_m": 1.25,
            "y_m": -0.5,
            "theta_rad": 0.75,
            "sim_time_s": 0.35,
            "predecessor_id": 2,
            "command_held": True,
            "applied_v_mps": 15.5,
            "applied_omega_radps": 0.03,
        },
        Command: {
            "v_mps": 1.1,
            "omega_radps": -0.2,
            "plan_v_mps": [1.0, 0.9],
            "plan_omega_radps": [-0.1, 0.0],
            "policy_ref": [1.5, -2.0, 0.3, 1.0, 0.05],
            "policy_e_pred": [0.02, -0.01, 0.004],
            "policy_u_c": [-0.05, 0.01],
            "policy_gain": [-2.0, -0.02, -0.06, 0.01, -0.23, -4.7],
        },
        AgentState: {
            "x_m": 1.0,
            "y_m": 2.0,
            "theta_rad": -0.1,
            "v_mps": 0.9,
            "omega_radps": 0.01,
            "predecessor_id": 2,
            "mode": pb.MODE_DEAD_RECKONING,
            "prev_command_held": True,
            "applied_v_mps": 0.8,
            "applied_omega_radps": 0.02,
        },
        Telemetry: {
            "reference": ref,
            "error": TrackingError(xe_m=0.01, ye_m=-0.02, thetae_rad=0.003),
            "u": [1.0, 0.1],
            "u_c": [0.98, 0.11],
            "d_hat": [0.02, -0.01],
            "solver_status": pb.SOLVER_STATUS_MAX_ITER,
            "solver_iterations": 42,
            "solver_residual": 1e-6,
            "solve_time_ns": 120_000,
            "step_time_ns": 250_000,
            "mode": pb.MODE_NORMAL,
            "staleness_ticks": 1,
            "messages_dropped_malformed": 5,
        },
        NetworkTrace: {
            "n_iterations": 3,
            "n_states": 2,
            "values": [0.0, 1.0, 0.5, 0.25, 0.1, -0.1],
        },
        PlantState: {
            "uavs": [
                UavTruth(
                    uav_id=i,
                    x_m=float(i),
                    y_m=-float(i),
                    theta_rad=0.1 * i,
                    v_applied_mps=1.0,
                    omega_applied_radps=0.02,
                    d_v=0.01,
                    d_omega=-0.003,
                    command_missed=i == 2,
                )
                for i in (1, 2, 3)
            ],
            "sim_time_s": 0.35,
        },
        JoinRequest: {
            "requested_id": 4,
            "role": pb.ROLE_FOLLOWER,
            "agent_name": "agent-4",
            "pid": 4242,
        },
        JoinReply: {
            "accepted": True,
            "reason": "ok",
            "uav_id": 4,
            "role": pb.ROLE_FOLLOWER,
            "predecessor_id": 3,
            "spawn": Pose2D(x_m=-3.0, y_m=0.5, theta_rad=0.2),
            "scenario_toml": 'name = "example"\n',
            "run_id": run_id,
        },
        Topology: {
            "links": [
                Link(uav_id=1),
                Link(uav_id=2, predecessor_id=1),
                Link(uav_id=4, predecessor_id=2),
            ],
            "departed": [3],
            "joined": [4],
            "reason": "uav 3 left",
        },
        RunSummary: {
            "scenario": "paper_circle",
            "solver": "dnn",
            "ticks": 400,
            "wall_time_s": 12.5,
            "min_separation_m": 0.8,
            "uavs": [
                UavSummary(
                    uav_id=1,
                    rms_error_m=0.05,
                    rms_error_second_half_m=0.01,
                    final_error_m=0.004,
                    max_u_violation=0.0,
                    solver_iterations_p50=30.0,
                    solver_iterations_p99=80.0,
                    solver_iterations_max=95,
                    solve_time_p50_s=1e-4,
                    solve_time_p99_s=4e-4,
                )
            ],
            "command_misses": 2,
            "departures": 1,
        },
        FaultCounters: {
            "rules": [
                FaultRule(
                    rule="drop-state",
                    key_expr="swarm/example/uav/*/state",
                    dropped=10,
                    delayed=2,
                    duplicated=1,
                    reordered=3,
                    corrupted=4,
                    partitioned=5,
                )
            ]
        },
        ScenarioInfo: {"name": "paper", "scenario_toml": "[scenario]\nname = 'paper'\n", "seed": 7},
    }
    m = new(cls, run_id, tick, stamp_ns, uid, **fields[cls])
    if cls is Command:  # the telemetry it carries, of the same run, tick and UAV
        m.telemetry.CopyFrom(example(Telemetry, run_id=run_id, tick=tick, uav_id=uav_id))
    return m
