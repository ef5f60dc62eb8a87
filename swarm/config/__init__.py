"""Scenarios: frozen dataclasses validated at the boundary, the shipped TOML files, overrides.

``load(name_or_path, overrides)`` reads a shipped scenario (``swarm/config/scenarios``) or a
TOML file; ``loads`` a TOML string; ``dumps`` writes one back. Every bad value raises
:class:`ConfigError` naming the field and its allowed range.
"""

from swarm.config.scenario import (
    INF,
    SCENARIO_DIR,
    SOLVER_KINDS,
    ApproachSection,
    ConfigError,
    DisturbanceSection,
    FleetSection,
    FormationSection,
    MpcSection,
    ObserverSection,
    PlantSection,
    ReferenceSection,
    Scenario,
    ScenarioSection,
    SolverSection,
    VehicleSection,
    apply_overrides,
    dumps,
    from_dict,
    load,
    loads,
    replace,
    resolve_path,
    with_overrides,
)

__all__ = [
    "INF",
    "SCENARIO_DIR",
    "SOLVER_KINDS",
    "ApproachSection",
    "ConfigError",
    "DisturbanceSection",
    "FleetSection",
    "FormationSection",
    "MpcSection",
    "ObserverSection",
    "PlantSection",
    "ReferenceSection",
    "Scenario",
    "ScenarioSection",
    "SolverSection",
    "VehicleSection",
    "apply_overrides",
    "dumps",
    "from_dict",
    "load",
    "loads",
    "replace",
    "resolve_path",
    "with_overrides",
]
