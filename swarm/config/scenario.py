"""Scenario configuration: frozen dataclasses loaded once from TOML, validated at the boundary.

Every error is a :class:`ConfigError` whose one-line message names the field, the value and
what is allowed; the CLI turns it into exit code 2. Units are in the field names.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

SCENARIO_DIR = Path(__file__).parent / "scenarios"
INF = math.inf


class ConfigError(ValueError):
    """A scenario file, key or value is not acceptable. The message is one line."""


# ---------------------------------------------------------------- memory bounds
BYTES_PER_UAV_TICK = 512
"""Bytes a run keeps per UAV and tick, the estimate the scenario is bounded with: the in-process
simulation's per-tick arrays take 220 B (swarm.sim.result.TickLog: 20 float64 columns, status,
iterations, residual, two times, the pose), a recording read back 304 B (38 float64 columns,
swarm.recording.arrays); 512 B leaves room for the copies made on the way (summary, outputs)."""

MEMORY_LIMIT_ENV = "SWARM_MEMORY_LIMIT_GIB"
"""Environment variable: the memory a run's arrays may take, in GiB (default: half the
physical memory)."""


def memory_limit_bytes() -> int:
    """The bytes a run's (or a read recording's) arrays may take: ``SWARM_MEMORY_LIMIT_GIB``
    GiB if set, else half of the physical memory (8 GiB where it cannot be read)."""
    text = os.environ.get(MEMORY_LIMIT_ENV, "").strip()
    if text:
        try:
            gib = float(text)
        except ValueError:
            gib = math.nan
        if not (math.isfinite(gib) and gib > 0):
            raise ConfigError(f"{MEMORY_LIMIT_ENV}: got {text!r}; expected a number of GiB > 0")
        return int(gib * 2**30)
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE") // 2
    except (ValueError, OSError):  # not a POSIX system that reports it
        return 8 * 2**30


def _num(x: float) -> str:
    """1000000.0 -> "1,000,000", 0.001 -> "0.001"."""
    return f"{int(x):,}" if x == int(x) and abs(x) < 1e15 else f"{x:g}"


def format_bytes(n: float) -> str:
    """1.5 GiB, 36 TiB, 512 KiB: binary units, 3 significant digits."""
    for unit, size in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def _f(default: Any, lo: float = -INF, hi: float = INF, choices: tuple = (), doc: str = ""):
    """A field with its allowed range (inclusive) or choices, checked by :func:`_build`."""
    meta = {"lo": lo, "hi": hi, "choices": choices, "doc": doc}
    if isinstance(default, list):
        return field(default_factory=lambda: list(default), metadata=meta)
    return field(default=default, metadata=meta)


@dataclass(frozen=True)
class ScenarioSection:
    name: str = _f("paper")
    description: str = _f("")
    duration_s: float = _f(200.0, 0.0, 1e6)
    dt_s: float = _f(0.5, 1e-3, 10.0)
    seed: int = _f(0, 0, 2**63 - 1)


@dataclass(frozen=True)
class ReferenceSection:
    kind: str = _f("circle", choices=("circle", "lemniscate", "line", "waypoints"))
    radius_m: float = _f(500.0, 1e-3, 1e7)
    period_s: float = _f(200.0, 1e-3, 1e7)
    start_m: tuple[float, float] = _f((0.0, 0.0))
    heading0_rad: float = _f(0.0, -2 * math.pi, 2 * math.pi)
    clockwise: bool = _f(False)
    size_m: float = _f(300.0, 1e-3, 1e7, doc="lemniscate half-width")
    speed_mps: float = _f(15.0, 0.0, 1e3, doc="line and waypoints")
    heading_rad: float = _f(0.0, -2 * math.pi, 2 * math.pi, doc="line")
    points_m: list[tuple[float, float]] = _f([(0.0, 0.0), (500.0, 0.0)], doc="waypoints")  # noqa: RUF009 (_f makes a default_factory)
    turn_radius_m: float = _f(50.0, 1e-3, 1e7, doc="waypoints fillet radius")


@dataclass(frozen=True)
class FleetSection:
    count: int = _f(3, 1, 10_000, doc="UAVs in the chain, leader included")
    initial_poses: list[tuple[float, float, float]] = _f(  # noqa: RUF009 (a default_factory)
        [(-15.0, -10.0, 0.15), (-45.0, 10.0, -0.10), (-70.0, -15.0, 0.20)],
        doc="[x_m, y_m, theta_rad] per UAV; UAVs beyond the list spawn behind the last",
    )
    spawn_spacing_m: float = _f(25.0, 0.1, 1e4)


@dataclass(frozen=True)
class FormationSection:
    time_gap_ticks: int = _f(3, 1, 1000, doc="D of maths §2")


@dataclass(frozen=True)
class MpcSection:
    horizon_predict: int = _f(5, 1, 100, doc="Np")
    horizon_control: int = _f(5, 1, 100, doc="Nc <= Np")
    q_weights: tuple[float, float, float] = _f((5.0, 5.0, 5.0), 0.0, 1e9)
    r_weights: tuple[float, float] = _f((1.0, 1.0), 1e-9, 1e9)
    rho: tuple[float, float] = _f((10.0, 10.0), 1e-9, 1e9)
    u_max: tuple[float, float] = _f((30.0, math.pi / 4), 0.0, 1e6, doc="[m/s, rad/s]")
    u_min: tuple[float, float] = _f((-30.0, -math.pi / 4), -1e6, 0.0)
    du_max: tuple[float, float] = _f((5.0, math.pi / 10), 0.0, 1e6)
    du_min: tuple[float, float] = _f((-5.0, -math.pi / 10), -1e6, 0.0)
    v1max: tuple[float, float] = _f((0.5, 0.5), 0.0, 1e6)
    v2max: tuple[float, float] = _f((0.1, 0.1), 0.0, 1e6)
    slack_max: float = _f(1.0, 0.0, 1e6, doc="eps_max")


SOLVER_KINDS = ("dnn", "pdnn", "exact")
"""The controllers' QP solvers: the dual network, the paper's primal-dual network, daqp."""


@dataclass(frozen=True)
class SolverSection:
    kind: str = _f("dnn", choices=SOLVER_KINDS)
    tol: float = _f(1e-6, 1e-12, 1e-2)
    max_iter: int = _f(20000, 1, 10_000_000)
    trace_tick: int = _f(-1, -1, 10_000_000, doc="tick whose network trajectory is kept")


@dataclass(frozen=True)
class ObserverSection:
    enabled: bool = _f(True)
    gain: list[tuple[float, float, float]] = _f(  # noqa: RUF009 (a default_factory)
        [(1.0, 0.0, 0.0), (0.0, 0.0, 1.0)], doc="L (2x3)"
    )
    d_hat_max: tuple[float, float] = _f((0.5, 0.5), 0.0, 1e6)


@dataclass(frozen=True)
class ApproachSection:
    """Far from its reference a UAV flies Kanayama's tracking law, not the MPC (whose model
    is linearised at zero error): swarm.control.approach."""

    enabled: bool = _f(True)
    enter_m: float = _f(50.0, 0.0, 1e7, doc="the law flies beyond this position error")
    exit_m: float = _f(25.0, 0.0, 1e7, doc="the MPC again below this position error ...")
    exit_heading_rad: float = _f(0.7, 0.0, math.pi, doc="... and this heading error")
    k_x: float = _f(0.4, 0.0, 1e3, doc="[1/s]")
    k_y: float = _f(1.46e-3, 0.0, 1e3, doc="[1/m^2]")
    k_theta: float = _f(0.0612, 0.0, 1e3, doc="[1/m]")


@dataclass(frozen=True)
class VehicleSection:
    v_min_mps: float = _f(0.0, 0.0, 1e4)
    v_max_mps: float = _f(50.0, 0.0, 1e4)
    omega_max_radps: float = _f(1.5, 0.0, 100.0)


@dataclass(frozen=True)
class PlantSection:
    rk4_substeps: int = _f(10, 1, 10_000)


@dataclass(frozen=True)
class DisturbanceSection:
    model: str = _f("none", choices=("none", "constant", "sinusoid", "random", "gust"))
    d_max: tuple[float, float] = _f((0.1, 0.1), 0.0, 1e3)
    constant: tuple[float, float] = _f((0.1, -0.1), -1e3, 1e3)
    constant_alternating: bool = _f(True, doc="flip the constant's sign for even UAV ids")
    amplitude: tuple[float, float] = _f((0.1, 0.1), 0.0, 1e3)
    freq_radps: tuple[float, float] = _f((0.1, 0.2), 0.0, 1e3)
    phase_rad: tuple[float, float] = _f((0.0, 0.7), -1e3, 1e3)
    phase_per_uav_rad: tuple[float, float] = _f((1.3, 2.1), -1e3, 1e3)
    gust_start_s: float = _f(60.0, 0.0, 1e7)
    gust_duration_s: float = _f(10.0, 1e-3, 1e7)


@dataclass(frozen=True)
class Scenario:
    scenario: ScenarioSection = field(default_factory=ScenarioSection)
    reference: ReferenceSection = field(default_factory=ReferenceSection)
    fleet: FleetSection = field(default_factory=FleetSection)
    formation: FormationSection = field(default_factory=FormationSection)
    mpc: MpcSection = field(default_factory=MpcSection)
    solver: SolverSection = field(default_factory=SolverSection)
    observer: ObserverSection = field(default_factory=ObserverSection)
    approach: ApproachSection = field(default_factory=ApproachSection)
    vehicle: VehicleSection = field(default_factory=VehicleSection)
    plant: PlantSection = field(default_factory=PlantSection)
    disturbance: DisturbanceSection = field(default_factory=DisturbanceSection)
    faults: dict = field(default_factory=dict)  # validated by swarm.faults.injector
    source_toml: str = ""  # the text it was loaded from (recorded, sent to agents)
    overrides: tuple[str, ...] = ()  # the --set items applied on top of source_toml

    @property
    def ticks(self) -> int:
        return round(self.scenario.duration_s / self.scenario.dt_s)


# ---------------------------------------------------------------- validation machinery
def _check_number(path: str, value: Any, kind: type, lo: float, hi: float) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{path}: got {value!r}; expected a {kind.__name__}")
    if kind is int and not isinstance(value, int):
        raise ConfigError(f"{path}: got {value!r}; expected an integer")
    if not math.isfinite(value) or not lo <= value <= hi:
        raise ConfigError(f"{path}: got {value!r}; allowed range [{lo:g}, {hi:g}]")
    return kind(value)


def _check(path: str, value: Any, tp: Any, meta: dict) -> Any:
    lo, hi, choices = meta.get("lo", -INF), meta.get("hi", INF), meta.get("choices", ())
    origin = typing.get_origin(tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{path}: got {value!r}; expected true or false")
        return value
    if tp in (int, float):
        return _check_number(path, value, tp, lo, hi)
    if tp is str:
        if not isinstance(value, str):
            raise ConfigError(f"{path}: got {value!r}; expected a string")
        if choices and value not in choices:
            raise ConfigError(f"{path}: got {value!r}; allowed: {', '.join(choices)}")
        return value
    if origin is tuple:
        args = typing.get_args(tp)
        if not isinstance(value, list | tuple) or len(value) != len(args):
            raise ConfigError(f"{path}: got {value!r}; expected a list of {len(args)} numbers")
        return tuple(
            _check(f"{path}[{i}]", v, a, meta)
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if origin is list:
        (inner,) = typing.get_args(tp)
        if not isinstance(value, list | tuple) or not value:
            raise ConfigError(f"{path}: got {value!r}; expected a non-empty list")
        return [_check(f"{path}[{i}]", v, inner, {}) for i, v in enumerate(value)]
    raise ConfigError(f"{path}: unsupported type {tp}")  # pragma: no cover


def _build_section(name: str, cls: type, raw: Any) -> Any:
    if not isinstance(raw, dict):
        raise ConfigError(f"{name}: expected a table, got {raw!r}")
    hints = typing.get_type_hints(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(raw) - set(fields))
    if unknown:
        raise ConfigError(
            f"{name}.{unknown[0]}: unknown key; allowed keys: {', '.join(sorted(fields))}"
        )
    kwargs = {k: _check(f"{name}.{k}", v, hints[k], fields[k].metadata) for k, v in raw.items()}
    return cls(**kwargs)


def from_dict(raw: dict, source_toml: str = "", overrides: tuple[str, ...] = ()) -> Scenario:
    """Validate a parsed TOML document into a :class:`Scenario` (raises ConfigError)."""
    hints = typing.get_type_hints(Scenario)
    sections = {f.name for f in dataclasses.fields(Scenario)} - {"source_toml", "overrides"}
    unknown = sorted(set(raw) - sections)
    if unknown:
        raise ConfigError(f"{unknown[0]}: unknown table; allowed: {', '.join(sorted(sections))}")
    kwargs: dict[str, Any] = {}
    for name in sections:
        if name not in raw:
            continue
        if name == "faults":
            if not isinstance(raw[name], dict):
                raise ConfigError(f"faults: expected a table, got {raw[name]!r}")
            kwargs[name] = raw[name]
            continue
        kwargs[name] = _build_section(name, hints[name], raw[name])
    sc = Scenario(**kwargs, source_toml=source_toml, overrides=tuple(overrides))
    _cross_checks(sc)
    return sc


def _cross_checks(sc: Scenario) -> None:
    m = sc.mpc
    if m.horizon_control > m.horizon_predict:
        raise ConfigError(
            f"mpc.horizon_control: got {m.horizon_control}; allowed: 1..mpc.horizon_predict "
            f"({m.horizon_predict})"
        )
    if sc.vehicle.v_min_mps > sc.vehicle.v_max_mps:
        raise ConfigError(
            f"vehicle.v_min_mps: got {sc.vehicle.v_min_mps}; allowed: <= vehicle.v_max_mps"
        )
    if sc.approach.exit_m > sc.approach.enter_m:
        raise ConfigError(
            f"approach.exit_m: got {sc.approach.exit_m}; allowed: <= approach.enter_m "
            f"({sc.approach.enter_m})"
        )
    if len(sc.observer.gain) != 2:
        raise ConfigError(f"observer.gain: got {len(sc.observer.gain)} rows; expected 2 rows of 3")
    if sc.reference.kind == "waypoints" and len(sc.reference.points_m) < 2:
        raise ConfigError("reference.points_m: expected at least 2 waypoints")
    if sc.ticks < 1:
        raise ConfigError(
            f"scenario.duration_s: got {sc.scenario.duration_s}; must be >= scenario.dt_s"
        )
    _check_memory(sc)


def _check_memory(sc: Scenario) -> None:
    """The run's per-tick arrays (ticks x UAVs x BYTES_PER_UAV_TICK) within memory_limit_bytes(),
    checked here so that a run too large fails before anything is allocated."""
    uav_ticks = sc.ticks * sc.fleet.count
    need, limit = uav_ticks * BYTES_PER_UAV_TICK, memory_limit_bytes()
    if need > limit:
        env = MEMORY_LIMIT_ENV
        how = (
            f"set by {env}"
            if os.environ.get(env, "").strip()
            else f"half the physical memory; {env} sets it"
        )
        raise ConfigError(
            f"scenario.duration_s / scenario.dt_s x fleet.count = {_num(sc.scenario.duration_s)} s"
            f" / {_num(sc.scenario.dt_s)} s x {sc.fleet.count} = {uav_ticks:.3g} UAV-ticks needs "
            f"~{format_bytes(need)} ({BYTES_PER_UAV_TICK} B each); the limit is "
            f"{format_bytes(limit)} ({how})"
        )


# ---------------------------------------------------------------- loading and overrides
def _parse_override(item: str) -> tuple[list[str], Any]:
    key, sep, text = item.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ConfigError(f"--set {item!r}: expected KEY=VALUE, e.g. observer.enabled=false")
    try:
        value = tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        value = text  # a bare word is a string: disturbance.model=constant
    return key.split("."), value


def apply_overrides(raw: dict, overrides: list[str]) -> dict:
    """Apply ``--set a.b=value`` overrides (TOML values) to a parsed document, in place."""
    for item in overrides:
        path, value = _parse_override(item)
        node = raw
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {part} is not a table")
        node[path[-1]] = value
    return raw


def resolve_path(name_or_path: str) -> Path:
    """A shipped scenario name (``paper``) or a path to a ``.toml`` file."""
    p = Path(name_or_path)
    if p.suffix == ".toml" or p.exists():
        if not p.is_file():
            raise ConfigError(f"scenario: file {str(p)!r} does not exist")
        return p
    shipped = SCENARIO_DIR / f"{name_or_path}.toml"
    if not shipped.is_file():
        names = ", ".join(sorted(q.stem for q in SCENARIO_DIR.glob("*.toml")))
        raise ConfigError(
            f"scenario: {name_or_path!r} is not a file or a shipped scenario ({names})"
        )
    return shipped


def loads(text: str, overrides: list[str] = ()) -> Scenario:
    """Parse and validate TOML text (then ``--set`` overrides)."""
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"scenario: invalid TOML: {exc}") from None
    if overrides:
        apply_overrides(raw, list(overrides))
    return from_dict(raw, source_toml=text, overrides=tuple(overrides))


def load(name_or_path: str = "paper", overrides: list[str] = ()) -> Scenario:
    """Load a shipped scenario by name or a TOML file, apply overrides, validate."""
    path = resolve_path(name_or_path)
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"scenario: cannot read {str(path)!r}: {exc}") from None
    return loads(text, overrides)


def replace(sc: Scenario, **sections: Any) -> Scenario:
    """A copy with whole sections replaced (each a frozen dataclass), validated as a file is.

    The copy's ``source_toml`` is the scenario written out (:func:`dumps`), so that a recording
    of it, the agents it is sent to and :func:`with_overrides` all see the replaced sections.
    Raises :class:`ConfigError` naming the field of a bad value.
    """
    new = dataclasses.replace(sc, **sections, source_toml="", overrides=())
    return loads(dumps(new))


def with_overrides(sc: Scenario, overrides: list[str]) -> Scenario:
    """Re-validate ``sc.source_toml`` with extra overrides appended to its own."""
    return loads(sc.source_toml, [*sc.overrides, *overrides]) if overrides else sc


# ---------------------------------------------------------------- writing
def toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        if isinstance(v, float) and not math.isfinite(v):
            return ("inf" if v > 0 else "-inf") if math.isinf(v) else "nan"
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n") + '"'
    if isinstance(v, list | tuple):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{k} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")


def dumps(sc: Scenario) -> str:
    """The effective scenario (overrides applied) as TOML text; ``loads`` inverts it.

    Floats are written with ``repr`` so every value round-trips exactly: agents that receive
    this text run bit-identical arithmetic to the plant.
    """
    lines = []
    for f in dataclasses.fields(Scenario):
        if f.name in ("source_toml", "overrides"):
            continue
        section = getattr(sc, f.name)
        if f.name == "faults":
            if section:
                lines.append(f"faults = {toml_value(section)}")
            continue
        lines.append(f"[{f.name}]")
        for sf in dataclasses.fields(section):
            lines.append(f"{sf.name} = {toml_value(getattr(section, sf.name))}")
        lines.append("")
    # Root keys must precede tables in TOML: move the faults line to the front.
    faults = [ln for ln in lines if ln.startswith("faults = ")]
    return "\n".join(faults + [ln for ln in lines if not ln.startswith("faults = ")])
