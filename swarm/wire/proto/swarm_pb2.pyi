from collections.abc import Iterable as _Iterable
from collections.abc import Mapping as _Mapping
from typing import ClassVar as _ClassVar

from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper

DESCRIPTOR: _descriptor.FileDescriptor

class MsgType(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    MSG_TYPE_UNSPECIFIED: _ClassVar[MsgType]
    MSG_TYPE_MEASUREMENT: _ClassVar[MsgType]
    MSG_TYPE_COMMAND: _ClassVar[MsgType]
    MSG_TYPE_AGENT_STATE: _ClassVar[MsgType]
    MSG_TYPE_TELEMETRY: _ClassVar[MsgType]
    MSG_TYPE_NETWORK_TRACE: _ClassVar[MsgType]
    MSG_TYPE_PLANT_STATE: _ClassVar[MsgType]
    MSG_TYPE_JOIN_REQUEST: _ClassVar[MsgType]
    MSG_TYPE_JOIN_REPLY: _ClassVar[MsgType]
    MSG_TYPE_TOPOLOGY: _ClassVar[MsgType]
    MSG_TYPE_RUN_SUMMARY: _ClassVar[MsgType]
    MSG_TYPE_FAULT_COUNTERS: _ClassVar[MsgType]
    MSG_TYPE_SCENARIO_INFO: _ClassVar[MsgType]

class Mode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    MODE_UNSPECIFIED: _ClassVar[Mode]
    MODE_NORMAL: _ClassVar[Mode]
    MODE_DEAD_RECKONING: _ClassVar[Mode]
    MODE_SAFE: _ClassVar[Mode]
    MODE_APPROACH: _ClassVar[Mode]

class SolverStatus(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    SOLVER_STATUS_UNSPECIFIED: _ClassVar[SolverStatus]
    SOLVER_STATUS_SOLVED: _ClassVar[SolverStatus]
    SOLVER_STATUS_MAX_ITER: _ClassVar[SolverStatus]
    SOLVER_STATUS_PRIMAL_INFEASIBLE: _ClassVar[SolverStatus]
    SOLVER_STATUS_NUMERICAL_ERROR: _ClassVar[SolverStatus]
    SOLVER_STATUS_INVALID_INPUT: _ClassVar[SolverStatus]
    SOLVER_STATUS_NOT_RUN: _ClassVar[SolverStatus]

class Role(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ROLE_UNSPECIFIED: _ClassVar[Role]
    ROLE_LEADER: _ClassVar[Role]
    ROLE_FOLLOWER: _ClassVar[Role]

MSG_TYPE_UNSPECIFIED: MsgType
MSG_TYPE_MEASUREMENT: MsgType
MSG_TYPE_COMMAND: MsgType
MSG_TYPE_AGENT_STATE: MsgType
MSG_TYPE_TELEMETRY: MsgType
MSG_TYPE_NETWORK_TRACE: MsgType
MSG_TYPE_PLANT_STATE: MsgType
MSG_TYPE_JOIN_REQUEST: MsgType
MSG_TYPE_JOIN_REPLY: MsgType
MSG_TYPE_TOPOLOGY: MsgType
MSG_TYPE_RUN_SUMMARY: MsgType
MSG_TYPE_FAULT_COUNTERS: MsgType
MSG_TYPE_SCENARIO_INFO: MsgType
MODE_UNSPECIFIED: Mode
MODE_NORMAL: Mode
MODE_DEAD_RECKONING: Mode
MODE_SAFE: Mode
MODE_APPROACH: Mode
SOLVER_STATUS_UNSPECIFIED: SolverStatus
SOLVER_STATUS_SOLVED: SolverStatus
SOLVER_STATUS_MAX_ITER: SolverStatus
SOLVER_STATUS_PRIMAL_INFEASIBLE: SolverStatus
SOLVER_STATUS_NUMERICAL_ERROR: SolverStatus
SOLVER_STATUS_INVALID_INPUT: SolverStatus
SOLVER_STATUS_NOT_RUN: SolverStatus
ROLE_UNSPECIFIED: Role
ROLE_LEADER: Role
ROLE_FOLLOWER: Role

class Header(_message.Message):
    __slots__ = ("msg_type", "run_id", "schema_version", "stamp_ns", "tick", "uav_id")
    SCHEMA_VERSION_FIELD_NUMBER: _ClassVar[int]
    MSG_TYPE_FIELD_NUMBER: _ClassVar[int]
    RUN_ID_FIELD_NUMBER: _ClassVar[int]
    TICK_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    UAV_ID_FIELD_NUMBER: _ClassVar[int]
    schema_version: int
    msg_type: MsgType
    run_id: str
    tick: int
    stamp_ns: int
    uav_id: int
    def __init__(
        self,
        schema_version: int | None = ...,
        msg_type: MsgType | str | None = ...,
        run_id: str | None = ...,
        tick: int | None = ...,
        stamp_ns: int | None = ...,
        uav_id: int | None = ...,
    ) -> None: ...

class Envelope(_message.Message):
    __slots__ = ("header",)
    HEADER_FIELD_NUMBER: _ClassVar[int]
    header: Header
    def __init__(self, header: Header | _Mapping | None = ...) -> None: ...

class Pose2D(_message.Message):
    __slots__ = ("theta_rad", "x_m", "y_m")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    THETA_RAD_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    theta_rad: float
    def __init__(
        self, x_m: float | None = ..., y_m: float | None = ..., theta_rad: float | None = ...
    ) -> None: ...

class Measurement(_message.Message):
    __slots__ = (
        "applied_omega_radps",
        "applied_v_mps",
        "command_held",
        "header",
        "predecessor_id",
        "sim_time_s",
        "theta_rad",
        "x_m",
        "y_m",
    )
    HEADER_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    THETA_RAD_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_S_FIELD_NUMBER: _ClassVar[int]
    PREDECESSOR_ID_FIELD_NUMBER: _ClassVar[int]
    COMMAND_HELD_FIELD_NUMBER: _ClassVar[int]
    APPLIED_V_MPS_FIELD_NUMBER: _ClassVar[int]
    APPLIED_OMEGA_RADPS_FIELD_NUMBER: _ClassVar[int]
    header: Header
    x_m: float
    y_m: float
    theta_rad: float
    sim_time_s: float
    predecessor_id: int
    command_held: bool
    applied_v_mps: float
    applied_omega_radps: float
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        x_m: float | None = ...,
        y_m: float | None = ...,
        theta_rad: float | None = ...,
        sim_time_s: float | None = ...,
        predecessor_id: int | None = ...,
        command_held: bool | None = ...,
        applied_v_mps: float | None = ...,
        applied_omega_radps: float | None = ...,
    ) -> None: ...

class Command(_message.Message):
    __slots__ = (
        "header",
        "omega_radps",
        "plan_omega_radps",
        "plan_v_mps",
        "policy_e_pred",
        "policy_gain",
        "policy_ref",
        "policy_u_c",
        "telemetry",
        "v_mps",
    )
    HEADER_FIELD_NUMBER: _ClassVar[int]
    V_MPS_FIELD_NUMBER: _ClassVar[int]
    OMEGA_RADPS_FIELD_NUMBER: _ClassVar[int]
    PLAN_V_MPS_FIELD_NUMBER: _ClassVar[int]
    PLAN_OMEGA_RADPS_FIELD_NUMBER: _ClassVar[int]
    POLICY_REF_FIELD_NUMBER: _ClassVar[int]
    POLICY_E_PRED_FIELD_NUMBER: _ClassVar[int]
    POLICY_U_C_FIELD_NUMBER: _ClassVar[int]
    POLICY_GAIN_FIELD_NUMBER: _ClassVar[int]
    TELEMETRY_FIELD_NUMBER: _ClassVar[int]
    header: Header
    v_mps: float
    omega_radps: float
    plan_v_mps: _containers.RepeatedScalarFieldContainer[float]
    plan_omega_radps: _containers.RepeatedScalarFieldContainer[float]
    policy_ref: _containers.RepeatedScalarFieldContainer[float]
    policy_e_pred: _containers.RepeatedScalarFieldContainer[float]
    policy_u_c: _containers.RepeatedScalarFieldContainer[float]
    policy_gain: _containers.RepeatedScalarFieldContainer[float]
    telemetry: Telemetry
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        v_mps: float | None = ...,
        omega_radps: float | None = ...,
        plan_v_mps: _Iterable[float] | None = ...,
        plan_omega_radps: _Iterable[float] | None = ...,
        policy_ref: _Iterable[float] | None = ...,
        policy_e_pred: _Iterable[float] | None = ...,
        policy_u_c: _Iterable[float] | None = ...,
        policy_gain: _Iterable[float] | None = ...,
        telemetry: Telemetry | _Mapping | None = ...,
    ) -> None: ...

class AgentState(_message.Message):
    __slots__ = (
        "applied_omega_radps",
        "applied_v_mps",
        "header",
        "mode",
        "omega_radps",
        "predecessor_id",
        "prev_command_held",
        "theta_rad",
        "v_mps",
        "x_m",
        "y_m",
    )
    HEADER_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    THETA_RAD_FIELD_NUMBER: _ClassVar[int]
    V_MPS_FIELD_NUMBER: _ClassVar[int]
    OMEGA_RADPS_FIELD_NUMBER: _ClassVar[int]
    PREDECESSOR_ID_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    PREV_COMMAND_HELD_FIELD_NUMBER: _ClassVar[int]
    APPLIED_V_MPS_FIELD_NUMBER: _ClassVar[int]
    APPLIED_OMEGA_RADPS_FIELD_NUMBER: _ClassVar[int]
    header: Header
    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float
    omega_radps: float
    predecessor_id: int
    mode: Mode
    prev_command_held: bool
    applied_v_mps: float
    applied_omega_radps: float
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        x_m: float | None = ...,
        y_m: float | None = ...,
        theta_rad: float | None = ...,
        v_mps: float | None = ...,
        omega_radps: float | None = ...,
        predecessor_id: int | None = ...,
        mode: Mode | str | None = ...,
        prev_command_held: bool | None = ...,
        applied_v_mps: float | None = ...,
        applied_omega_radps: float | None = ...,
    ) -> None: ...

class Reference(_message.Message):
    __slots__ = ("omega_radps", "theta_rad", "v_mps", "x_m", "y_m")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    THETA_RAD_FIELD_NUMBER: _ClassVar[int]
    V_MPS_FIELD_NUMBER: _ClassVar[int]
    OMEGA_RADPS_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    theta_rad: float
    v_mps: float
    omega_radps: float
    def __init__(
        self,
        x_m: float | None = ...,
        y_m: float | None = ...,
        theta_rad: float | None = ...,
        v_mps: float | None = ...,
        omega_radps: float | None = ...,
    ) -> None: ...

class TrackingError(_message.Message):
    __slots__ = ("thetae_rad", "xe_m", "ye_m")
    XE_M_FIELD_NUMBER: _ClassVar[int]
    YE_M_FIELD_NUMBER: _ClassVar[int]
    THETAE_RAD_FIELD_NUMBER: _ClassVar[int]
    xe_m: float
    ye_m: float
    thetae_rad: float
    def __init__(
        self, xe_m: float | None = ..., ye_m: float | None = ..., thetae_rad: float | None = ...
    ) -> None: ...

class Telemetry(_message.Message):
    __slots__ = (
        "d_hat",
        "error",
        "header",
        "messages_dropped_malformed",
        "mode",
        "reference",
        "solve_time_ns",
        "solver_iterations",
        "solver_residual",
        "solver_status",
        "staleness_ticks",
        "step_time_ns",
        "u",
        "u_c",
    )
    HEADER_FIELD_NUMBER: _ClassVar[int]
    REFERENCE_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    U_FIELD_NUMBER: _ClassVar[int]
    U_C_FIELD_NUMBER: _ClassVar[int]
    D_HAT_FIELD_NUMBER: _ClassVar[int]
    SOLVER_STATUS_FIELD_NUMBER: _ClassVar[int]
    SOLVER_ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    SOLVER_RESIDUAL_FIELD_NUMBER: _ClassVar[int]
    SOLVE_TIME_NS_FIELD_NUMBER: _ClassVar[int]
    STEP_TIME_NS_FIELD_NUMBER: _ClassVar[int]
    MODE_FIELD_NUMBER: _ClassVar[int]
    STALENESS_TICKS_FIELD_NUMBER: _ClassVar[int]
    MESSAGES_DROPPED_MALFORMED_FIELD_NUMBER: _ClassVar[int]
    header: Header
    reference: Reference
    error: TrackingError
    u: _containers.RepeatedScalarFieldContainer[float]
    u_c: _containers.RepeatedScalarFieldContainer[float]
    d_hat: _containers.RepeatedScalarFieldContainer[float]
    solver_status: SolverStatus
    solver_iterations: int
    solver_residual: float
    solve_time_ns: int
    step_time_ns: int
    mode: Mode
    staleness_ticks: int
    messages_dropped_malformed: int
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        reference: Reference | _Mapping | None = ...,
        error: TrackingError | _Mapping | None = ...,
        u: _Iterable[float] | None = ...,
        u_c: _Iterable[float] | None = ...,
        d_hat: _Iterable[float] | None = ...,
        solver_status: SolverStatus | str | None = ...,
        solver_iterations: int | None = ...,
        solver_residual: float | None = ...,
        solve_time_ns: int | None = ...,
        step_time_ns: int | None = ...,
        mode: Mode | str | None = ...,
        staleness_ticks: int | None = ...,
        messages_dropped_malformed: int | None = ...,
    ) -> None: ...

class NetworkTrace(_message.Message):
    __slots__ = ("header", "n_iterations", "n_states", "values")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    N_ITERATIONS_FIELD_NUMBER: _ClassVar[int]
    N_STATES_FIELD_NUMBER: _ClassVar[int]
    VALUES_FIELD_NUMBER: _ClassVar[int]
    header: Header
    n_iterations: int
    n_states: int
    values: _containers.RepeatedScalarFieldContainer[float]
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        n_iterations: int | None = ...,
        n_states: int | None = ...,
        values: _Iterable[float] | None = ...,
    ) -> None: ...

class UavTruth(_message.Message):
    __slots__ = (
        "command_missed",
        "d_omega",
        "d_v",
        "omega_applied_radps",
        "theta_rad",
        "uav_id",
        "v_applied_mps",
        "x_m",
        "y_m",
    )
    UAV_ID_FIELD_NUMBER: _ClassVar[int]
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    THETA_RAD_FIELD_NUMBER: _ClassVar[int]
    V_APPLIED_MPS_FIELD_NUMBER: _ClassVar[int]
    OMEGA_APPLIED_RADPS_FIELD_NUMBER: _ClassVar[int]
    D_V_FIELD_NUMBER: _ClassVar[int]
    D_OMEGA_FIELD_NUMBER: _ClassVar[int]
    COMMAND_MISSED_FIELD_NUMBER: _ClassVar[int]
    uav_id: int
    x_m: float
    y_m: float
    theta_rad: float
    v_applied_mps: float
    omega_applied_radps: float
    d_v: float
    d_omega: float
    command_missed: bool
    def __init__(
        self,
        uav_id: int | None = ...,
        x_m: float | None = ...,
        y_m: float | None = ...,
        theta_rad: float | None = ...,
        v_applied_mps: float | None = ...,
        omega_applied_radps: float | None = ...,
        d_v: float | None = ...,
        d_omega: float | None = ...,
        command_missed: bool | None = ...,
    ) -> None: ...

class PlantState(_message.Message):
    __slots__ = ("header", "sim_time_s", "uavs")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    UAVS_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_S_FIELD_NUMBER: _ClassVar[int]
    header: Header
    uavs: _containers.RepeatedCompositeFieldContainer[UavTruth]
    sim_time_s: float
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        uavs: _Iterable[UavTruth | _Mapping] | None = ...,
        sim_time_s: float | None = ...,
    ) -> None: ...

class JoinRequest(_message.Message):
    __slots__ = ("agent_name", "header", "pid", "requested_id", "role")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    REQUESTED_ID_FIELD_NUMBER: _ClassVar[int]
    ROLE_FIELD_NUMBER: _ClassVar[int]
    AGENT_NAME_FIELD_NUMBER: _ClassVar[int]
    PID_FIELD_NUMBER: _ClassVar[int]
    header: Header
    requested_id: int
    role: Role
    agent_name: str
    pid: int
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        requested_id: int | None = ...,
        role: Role | str | None = ...,
        agent_name: str | None = ...,
        pid: int | None = ...,
    ) -> None: ...

class JoinReply(_message.Message):
    __slots__ = (
        "accepted",
        "header",
        "predecessor_id",
        "reason",
        "role",
        "run_id",
        "scenario_toml",
        "spawn",
        "uav_id",
    )
    HEADER_FIELD_NUMBER: _ClassVar[int]
    ACCEPTED_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    UAV_ID_FIELD_NUMBER: _ClassVar[int]
    ROLE_FIELD_NUMBER: _ClassVar[int]
    PREDECESSOR_ID_FIELD_NUMBER: _ClassVar[int]
    SPAWN_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_TOML_FIELD_NUMBER: _ClassVar[int]
    RUN_ID_FIELD_NUMBER: _ClassVar[int]
    header: Header
    accepted: bool
    reason: str
    uav_id: int
    role: Role
    predecessor_id: int
    spawn: Pose2D
    scenario_toml: str
    run_id: str
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        accepted: bool | None = ...,
        reason: str | None = ...,
        uav_id: int | None = ...,
        role: Role | str | None = ...,
        predecessor_id: int | None = ...,
        spawn: Pose2D | _Mapping | None = ...,
        scenario_toml: str | None = ...,
        run_id: str | None = ...,
    ) -> None: ...

class Link(_message.Message):
    __slots__ = ("agent_name", "predecessor_id", "uav_id")
    UAV_ID_FIELD_NUMBER: _ClassVar[int]
    PREDECESSOR_ID_FIELD_NUMBER: _ClassVar[int]
    AGENT_NAME_FIELD_NUMBER: _ClassVar[int]
    uav_id: int
    predecessor_id: int
    agent_name: str
    def __init__(
        self,
        uav_id: int | None = ...,
        predecessor_id: int | None = ...,
        agent_name: str | None = ...,
    ) -> None: ...

class Topology(_message.Message):
    __slots__ = ("departed", "header", "joined", "links", "reason")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    LINKS_FIELD_NUMBER: _ClassVar[int]
    DEPARTED_FIELD_NUMBER: _ClassVar[int]
    JOINED_FIELD_NUMBER: _ClassVar[int]
    REASON_FIELD_NUMBER: _ClassVar[int]
    header: Header
    links: _containers.RepeatedCompositeFieldContainer[Link]
    departed: _containers.RepeatedScalarFieldContainer[int]
    joined: _containers.RepeatedScalarFieldContainer[int]
    reason: str
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        links: _Iterable[Link | _Mapping] | None = ...,
        departed: _Iterable[int] | None = ...,
        joined: _Iterable[int] | None = ...,
        reason: str | None = ...,
    ) -> None: ...

class UavSummary(_message.Message):
    __slots__ = (
        "final_error_m",
        "max_u_violation",
        "rms_error_m",
        "rms_error_second_half_m",
        "solve_time_p50_s",
        "solve_time_p99_s",
        "solver_iterations_max",
        "solver_iterations_p50",
        "solver_iterations_p99",
        "uav_id",
    )
    UAV_ID_FIELD_NUMBER: _ClassVar[int]
    RMS_ERROR_M_FIELD_NUMBER: _ClassVar[int]
    RMS_ERROR_SECOND_HALF_M_FIELD_NUMBER: _ClassVar[int]
    FINAL_ERROR_M_FIELD_NUMBER: _ClassVar[int]
    MAX_U_VIOLATION_FIELD_NUMBER: _ClassVar[int]
    SOLVER_ITERATIONS_P50_FIELD_NUMBER: _ClassVar[int]
    SOLVER_ITERATIONS_P99_FIELD_NUMBER: _ClassVar[int]
    SOLVER_ITERATIONS_MAX_FIELD_NUMBER: _ClassVar[int]
    SOLVE_TIME_P50_S_FIELD_NUMBER: _ClassVar[int]
    SOLVE_TIME_P99_S_FIELD_NUMBER: _ClassVar[int]
    uav_id: int
    rms_error_m: float
    rms_error_second_half_m: float
    final_error_m: float
    max_u_violation: float
    solver_iterations_p50: float
    solver_iterations_p99: float
    solver_iterations_max: int
    solve_time_p50_s: float
    solve_time_p99_s: float
    def __init__(
        self,
        uav_id: int | None = ...,
        rms_error_m: float | None = ...,
        rms_error_second_half_m: float | None = ...,
        final_error_m: float | None = ...,
        max_u_violation: float | None = ...,
        solver_iterations_p50: float | None = ...,
        solver_iterations_p99: float | None = ...,
        solver_iterations_max: int | None = ...,
        solve_time_p50_s: float | None = ...,
        solve_time_p99_s: float | None = ...,
    ) -> None: ...

class RunSummary(_message.Message):
    __slots__ = (
        "command_misses",
        "departures",
        "header",
        "min_separation_m",
        "scenario",
        "solver",
        "ticks",
        "uavs",
        "wall_time_s",
    )
    HEADER_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_FIELD_NUMBER: _ClassVar[int]
    SOLVER_FIELD_NUMBER: _ClassVar[int]
    TICKS_FIELD_NUMBER: _ClassVar[int]
    WALL_TIME_S_FIELD_NUMBER: _ClassVar[int]
    MIN_SEPARATION_M_FIELD_NUMBER: _ClassVar[int]
    UAVS_FIELD_NUMBER: _ClassVar[int]
    COMMAND_MISSES_FIELD_NUMBER: _ClassVar[int]
    DEPARTURES_FIELD_NUMBER: _ClassVar[int]
    header: Header
    scenario: str
    solver: str
    ticks: int
    wall_time_s: float
    min_separation_m: float
    uavs: _containers.RepeatedCompositeFieldContainer[UavSummary]
    command_misses: int
    departures: int
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        scenario: str | None = ...,
        solver: str | None = ...,
        ticks: int | None = ...,
        wall_time_s: float | None = ...,
        min_separation_m: float | None = ...,
        uavs: _Iterable[UavSummary | _Mapping] | None = ...,
        command_misses: int | None = ...,
        departures: int | None = ...,
    ) -> None: ...

class FaultRule(_message.Message):
    __slots__ = (
        "corrupted",
        "delayed",
        "dropped",
        "duplicated",
        "key_expr",
        "partitioned",
        "reordered",
        "rule",
    )
    RULE_FIELD_NUMBER: _ClassVar[int]
    KEY_EXPR_FIELD_NUMBER: _ClassVar[int]
    DROPPED_FIELD_NUMBER: _ClassVar[int]
    DELAYED_FIELD_NUMBER: _ClassVar[int]
    DUPLICATED_FIELD_NUMBER: _ClassVar[int]
    REORDERED_FIELD_NUMBER: _ClassVar[int]
    CORRUPTED_FIELD_NUMBER: _ClassVar[int]
    PARTITIONED_FIELD_NUMBER: _ClassVar[int]
    rule: str
    key_expr: str
    dropped: int
    delayed: int
    duplicated: int
    reordered: int
    corrupted: int
    partitioned: int
    def __init__(
        self,
        rule: str | None = ...,
        key_expr: str | None = ...,
        dropped: int | None = ...,
        delayed: int | None = ...,
        duplicated: int | None = ...,
        reordered: int | None = ...,
        corrupted: int | None = ...,
        partitioned: int | None = ...,
    ) -> None: ...

class FaultCounters(_message.Message):
    __slots__ = ("header", "rules")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    RULES_FIELD_NUMBER: _ClassVar[int]
    header: Header
    rules: _containers.RepeatedCompositeFieldContainer[FaultRule]
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        rules: _Iterable[FaultRule | _Mapping] | None = ...,
    ) -> None: ...

class ScenarioInfo(_message.Message):
    __slots__ = ("header", "name", "scenario_toml", "seed")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    NAME_FIELD_NUMBER: _ClassVar[int]
    SCENARIO_TOML_FIELD_NUMBER: _ClassVar[int]
    SEED_FIELD_NUMBER: _ClassVar[int]
    header: Header
    name: str
    scenario_toml: str
    seed: int
    def __init__(
        self,
        header: Header | _Mapping | None = ...,
        name: str | None = ...,
        scenario_toml: str | None = ...,
        seed: int | None = ...,
    ) -> None: ...
