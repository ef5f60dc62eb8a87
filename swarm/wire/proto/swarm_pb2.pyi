from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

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
    __slots__ = ("schema_version", "msg_type", "run_id", "tick", "stamp_ns", "uav_id")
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
    def __init__(self, schema_version: _Optional[int] = ..., msg_type: _Optional[_Union[MsgType, str]] = ..., run_id: _Optional[str] = ..., tick: _Optional[int] = ..., stamp_ns: _Optional[int] = ..., uav_id: _Optional[int] = ...) -> None: ...

class Envelope(_message.Message):
    __slots__ = ("header",)
    HEADER_FIELD_NUMBER: _ClassVar[int]
    header: Header
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ...) -> None: ...

class Pose2D(_message.Message):
    __slots__ = ("x_m", "y_m", "theta_rad")
    X_M_FIELD_NUMBER: _ClassVar[int]
    Y_M_FIELD_NUMBER: _ClassVar[int]
    THETA_RAD_FIELD_NUMBER: _ClassVar[int]
    x_m: float
    y_m: float
    theta_rad: float
    def __init__(self, x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., theta_rad: _Optional[float] = ...) -> None: ...

class Measurement(_message.Message):
    __slots__ = ("header", "x_m", "y_m", "theta_rad", "sim_time_s", "predecessor_id", "command_held", "applied_v_mps", "applied_omega_radps")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., theta_rad: _Optional[float] = ..., sim_time_s: _Optional[float] = ..., predecessor_id: _Optional[int] = ..., command_held: _Optional[bool] = ..., applied_v_mps: _Optional[float] = ..., applied_omega_radps: _Optional[float] = ...) -> None: ...

class Command(_message.Message):
    __slots__ = ("header", "v_mps", "omega_radps", "plan_v_mps", "plan_omega_radps", "policy_ref", "policy_e_pred", "policy_u_c", "policy_gain", "telemetry")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., v_mps: _Optional[float] = ..., omega_radps: _Optional[float] = ..., plan_v_mps: _Optional[_Iterable[float]] = ..., plan_omega_radps: _Optional[_Iterable[float]] = ..., policy_ref: _Optional[_Iterable[float]] = ..., policy_e_pred: _Optional[_Iterable[float]] = ..., policy_u_c: _Optional[_Iterable[float]] = ..., policy_gain: _Optional[_Iterable[float]] = ..., telemetry: _Optional[_Union[Telemetry, _Mapping]] = ...) -> None: ...

class AgentState(_message.Message):
    __slots__ = ("header", "x_m", "y_m", "theta_rad", "v_mps", "omega_radps", "predecessor_id", "mode", "prev_command_held", "applied_v_mps", "applied_omega_radps")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., theta_rad: _Optional[float] = ..., v_mps: _Optional[float] = ..., omega_radps: _Optional[float] = ..., predecessor_id: _Optional[int] = ..., mode: _Optional[_Union[Mode, str]] = ..., prev_command_held: _Optional[bool] = ..., applied_v_mps: _Optional[float] = ..., applied_omega_radps: _Optional[float] = ...) -> None: ...

class Reference(_message.Message):
    __slots__ = ("x_m", "y_m", "theta_rad", "v_mps", "omega_radps")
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
    def __init__(self, x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., theta_rad: _Optional[float] = ..., v_mps: _Optional[float] = ..., omega_radps: _Optional[float] = ...) -> None: ...

class TrackingError(_message.Message):
    __slots__ = ("xe_m", "ye_m", "thetae_rad")
    XE_M_FIELD_NUMBER: _ClassVar[int]
    YE_M_FIELD_NUMBER: _ClassVar[int]
    THETAE_RAD_FIELD_NUMBER: _ClassVar[int]
    xe_m: float
    ye_m: float
    thetae_rad: float
    def __init__(self, xe_m: _Optional[float] = ..., ye_m: _Optional[float] = ..., thetae_rad: _Optional[float] = ...) -> None: ...

class Telemetry(_message.Message):
    __slots__ = ("header", "reference", "error", "u", "u_c", "d_hat", "solver_status", "solver_iterations", "solver_residual", "solve_time_ns", "step_time_ns", "mode", "staleness_ticks", "messages_dropped_malformed")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., reference: _Optional[_Union[Reference, _Mapping]] = ..., error: _Optional[_Union[TrackingError, _Mapping]] = ..., u: _Optional[_Iterable[float]] = ..., u_c: _Optional[_Iterable[float]] = ..., d_hat: _Optional[_Iterable[float]] = ..., solver_status: _Optional[_Union[SolverStatus, str]] = ..., solver_iterations: _Optional[int] = ..., solver_residual: _Optional[float] = ..., solve_time_ns: _Optional[int] = ..., step_time_ns: _Optional[int] = ..., mode: _Optional[_Union[Mode, str]] = ..., staleness_ticks: _Optional[int] = ..., messages_dropped_malformed: _Optional[int] = ...) -> None: ...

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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., n_iterations: _Optional[int] = ..., n_states: _Optional[int] = ..., values: _Optional[_Iterable[float]] = ...) -> None: ...

class UavTruth(_message.Message):
    __slots__ = ("uav_id", "x_m", "y_m", "theta_rad", "v_applied_mps", "omega_applied_radps", "d_v", "d_omega", "command_missed")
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
    def __init__(self, uav_id: _Optional[int] = ..., x_m: _Optional[float] = ..., y_m: _Optional[float] = ..., theta_rad: _Optional[float] = ..., v_applied_mps: _Optional[float] = ..., omega_applied_radps: _Optional[float] = ..., d_v: _Optional[float] = ..., d_omega: _Optional[float] = ..., command_missed: _Optional[bool] = ...) -> None: ...

class PlantState(_message.Message):
    __slots__ = ("header", "uavs", "sim_time_s")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    UAVS_FIELD_NUMBER: _ClassVar[int]
    SIM_TIME_S_FIELD_NUMBER: _ClassVar[int]
    header: Header
    uavs: _containers.RepeatedCompositeFieldContainer[UavTruth]
    sim_time_s: float
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., uavs: _Optional[_Iterable[_Union[UavTruth, _Mapping]]] = ..., sim_time_s: _Optional[float] = ...) -> None: ...

class JoinRequest(_message.Message):
    __slots__ = ("header", "requested_id", "role", "agent_name", "pid")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., requested_id: _Optional[int] = ..., role: _Optional[_Union[Role, str]] = ..., agent_name: _Optional[str] = ..., pid: _Optional[int] = ...) -> None: ...

class JoinReply(_message.Message):
    __slots__ = ("header", "accepted", "reason", "uav_id", "role", "predecessor_id", "spawn", "scenario_toml", "run_id")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., accepted: _Optional[bool] = ..., reason: _Optional[str] = ..., uav_id: _Optional[int] = ..., role: _Optional[_Union[Role, str]] = ..., predecessor_id: _Optional[int] = ..., spawn: _Optional[_Union[Pose2D, _Mapping]] = ..., scenario_toml: _Optional[str] = ..., run_id: _Optional[str] = ...) -> None: ...

class Link(_message.Message):
    __slots__ = ("uav_id", "predecessor_id", "agent_name")
    UAV_ID_FIELD_NUMBER: _ClassVar[int]
    PREDECESSOR_ID_FIELD_NUMBER: _ClassVar[int]
    AGENT_NAME_FIELD_NUMBER: _ClassVar[int]
    uav_id: int
    predecessor_id: int
    agent_name: str
    def __init__(self, uav_id: _Optional[int] = ..., predecessor_id: _Optional[int] = ..., agent_name: _Optional[str] = ...) -> None: ...

class Topology(_message.Message):
    __slots__ = ("header", "links", "departed", "joined", "reason")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., links: _Optional[_Iterable[_Union[Link, _Mapping]]] = ..., departed: _Optional[_Iterable[int]] = ..., joined: _Optional[_Iterable[int]] = ..., reason: _Optional[str] = ...) -> None: ...

class UavSummary(_message.Message):
    __slots__ = ("uav_id", "rms_error_m", "rms_error_second_half_m", "final_error_m", "max_u_violation", "solver_iterations_p50", "solver_iterations_p99", "solver_iterations_max", "solve_time_p50_s", "solve_time_p99_s")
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
    def __init__(self, uav_id: _Optional[int] = ..., rms_error_m: _Optional[float] = ..., rms_error_second_half_m: _Optional[float] = ..., final_error_m: _Optional[float] = ..., max_u_violation: _Optional[float] = ..., solver_iterations_p50: _Optional[float] = ..., solver_iterations_p99: _Optional[float] = ..., solver_iterations_max: _Optional[int] = ..., solve_time_p50_s: _Optional[float] = ..., solve_time_p99_s: _Optional[float] = ...) -> None: ...

class RunSummary(_message.Message):
    __slots__ = ("header", "scenario", "solver", "ticks", "wall_time_s", "min_separation_m", "uavs", "command_misses", "departures")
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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., scenario: _Optional[str] = ..., solver: _Optional[str] = ..., ticks: _Optional[int] = ..., wall_time_s: _Optional[float] = ..., min_separation_m: _Optional[float] = ..., uavs: _Optional[_Iterable[_Union[UavSummary, _Mapping]]] = ..., command_misses: _Optional[int] = ..., departures: _Optional[int] = ...) -> None: ...

class FaultRule(_message.Message):
    __slots__ = ("rule", "key_expr", "dropped", "delayed", "duplicated", "reordered", "corrupted", "partitioned")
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
    def __init__(self, rule: _Optional[str] = ..., key_expr: _Optional[str] = ..., dropped: _Optional[int] = ..., delayed: _Optional[int] = ..., duplicated: _Optional[int] = ..., reordered: _Optional[int] = ..., corrupted: _Optional[int] = ..., partitioned: _Optional[int] = ...) -> None: ...

class FaultCounters(_message.Message):
    __slots__ = ("header", "rules")
    HEADER_FIELD_NUMBER: _ClassVar[int]
    RULES_FIELD_NUMBER: _ClassVar[int]
    header: Header
    rules: _containers.RepeatedCompositeFieldContainer[FaultRule]
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., rules: _Optional[_Iterable[_Union[FaultRule, _Mapping]]] = ...) -> None: ...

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
    def __init__(self, header: _Optional[_Union[Header, _Mapping]] = ..., name: _Optional[str] = ..., scenario_toml: _Optional[str] = ..., seed: _Optional[int] = ...) -> None: ...
