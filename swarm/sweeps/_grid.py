"""Seeds, grid axes and their expansion into jobs: one job per grid point and seed.

A grid axis is a scenario key with its values (``fleet.count=3,5,10``, the ``--set`` grammar,
TOML values) or a fault rule with swept parameters (``fault=drop:state:p=0,0.1,0.2``: a
parameter followed by bare values takes each in turn). The jobs are the Cartesian product
of the axes (the first axis outermost), each run for every seed (innermost). A grid point
whose result does not depend on the seed (no random disturbance, no fault rule drawing from
``scenario.seed``) runs once, with the first seed.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import sys
import tomllib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from swarm import config as cfg
from swarm.config.scenario import SOLVER_KINDS, ConfigError, Scenario, toml_value
from swarm.faults.injector import Rule, parse_rule, parse_rules, rules_of_scenario

SEED_MAX = 2**63 - 1
MAX_SEEDS = 1_000_000  # a sweep's seeds are held as a list
FAULT_KEY = "fault"
_SEED_KEYS = ("scenario.seed", "seed")


@dataclass(frozen=True)
class Axis:
    """One grid axis: its table columns and, per point, the column values, ``--set`` items
    and fault rule texts it adds."""

    columns: tuple[str, ...]
    values: tuple[tuple[Any, ...], ...]  # per point, one value per column
    overrides: tuple[tuple[str, ...], ...]  # per point
    rules: tuple[tuple[str, ...], ...]  # per point

    def __len__(self) -> int:
        return len(self.values)


@dataclass(frozen=True)
class Job:
    """One run: a scenario (its seed set), fault rules and the solver, with the table's
    parameter columns. ``run_id`` is a stable hash of all that and the code version."""

    run_id: str
    scenario: Scenario
    rules: tuple[Rule, ...]
    solver: str | None  # as given to the sweep (None: each scenario's solver.kind)
    params: dict[str, Any] = field(default_factory=dict)
    point: int = 0  # index of the grid point


def parse_seeds(spec: str | int | range | Iterable[int] | None) -> list[int] | None:
    """``"A:B"`` (the half-open range A..B-1), ``"N"``, an int, a range or integers.

    None: no seed sweep (each grid point runs with its scenario's own seed).
    """
    if spec is None:
        return None
    what = f"--seeds {spec!r}"
    allowed = f"expected A:B with 0 <= A < B <= {SEED_MAX} (seeds A..B-1), e.g. 0:200, or N"
    if isinstance(spec, str):
        lo, sep, hi = spec.strip().partition(":")
        try:
            a = int(lo)
            b = int(hi) if sep else a + 1
        except ValueError:
            raise ConfigError(f"{what}: {allowed}") from None
        if not 0 <= a < b <= SEED_MAX + 1:
            raise ConfigError(f"{what}: {allowed}")
        if b - a > MAX_SEEDS:
            raise ConfigError(f"{what}: {b - a} seeds; at most {MAX_SEEDS} in one sweep")
        return list(range(a, b))
    if isinstance(spec, bool):
        raise ConfigError(f"seeds: got {spec!r}; {allowed}")
    if isinstance(spec, int):
        spec = [spec]
    seeds = []
    for s in spec:
        if isinstance(s, bool) or not isinstance(s, int) or not 0 <= s <= SEED_MAX:
            raise ConfigError(f"seeds: got {s!r}; each seed an integer in [0, {SEED_MAX}]")
        seeds.append(int(s))
    if not seeds:
        raise ConfigError("seeds: empty; give at least one seed")
    if len(set(seeds)) != len(seeds):
        raise ConfigError("seeds: a seed is given twice")
    return seeds


def split_values(text: str) -> list[str]:
    """Split ``V1,V2,...`` on the commas outside brackets and quotes (``[1, 2],[3, 4]``)."""
    out, depth, quote, cur = [], 0, "", []
    for ch in text:
        if quote:
            quote = "" if ch == quote else quote
        elif ch in "\"'":
            quote = ch
        elif ch in "[{":
            depth += 1
        elif ch in "]}":
            depth -= 1
        elif ch == "," and depth == 0:
            out.append("".join(cur).strip())
            cur = []
            continue
        cur.append(ch)
    out.append("".join(cur).strip())
    return out


def _toml(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word is a string, as for --set: disturbance.model=random


def _column_value(value: Any, text: str) -> Any:
    return value if isinstance(value, bool | int | float | str) else text


def _key_axis(item: str, key: str, texts: list[str]) -> Axis:
    if key in _SEED_KEYS:
        raise ConfigError(f"--grid {item!r}: the seed is swept with --seeds A:B, not --grid")
    parts = key.split(".")
    if len(parts) < 2 or not all(p.strip() for p in parts) or any(c.isspace() for c in key):
        raise ConfigError(
            f"--grid {item!r}: {key!r} is not a dotted scenario key such as fleet.count "
            f"(or {FAULT_KEY}=RULE)"
        )
    if any(not t for t in texts):
        raise ConfigError(f"--grid {item!r}: an empty value; expected {key}=V1,V2,...")
    values = [_toml(t) for t in texts]
    return Axis(
        columns=(key,),
        values=tuple((_column_value(v, t),) for v, t in zip(values, texts, strict=True)),
        overrides=tuple((f"{key}={t}",) for t in texts),
        rules=tuple(() for _ in texts),
    )


def _fault_axis(item: str, template: str) -> Axis:
    """``KIND:TARGET:NAME=V1,V2,...[,NAME2=W1,W2]``: every combination of the values."""
    pieces = template.strip().split(":")
    if len(pieces) != 3 or not pieces[2]:
        rule = parse_rule(template)  # a rule without a swept parameter: one value
        return Axis((FAULT_KEY,), ((rule.text,),), ((),), ((rule.text,),))
    kind, target, params = pieces
    swept: list[tuple[str, list[str]]] = []
    for piece in params.split(","):
        name, eq, value = piece.partition("=")
        if eq:
            swept.append((name.strip(), [value.strip()]))
        elif swept and piece.strip():
            swept[-1][1].append(piece.strip())
        else:
            raise ConfigError(
                f"--grid {item!r}: {piece!r} is neither NAME=VALUE nor a further value of "
                "the parameter before it (e.g. fault=drop:state:p=0,0.1,0.2)"
            )
    names = [n for n, vs in swept if len(vs) > 1]
    columns = tuple(f"{kind}:{target}:{n}" for n in names) or (FAULT_KEY,)
    values, rules = [], []
    for combo in itertools.product(*(vs for _, vs in swept)):
        text = f"{kind}:{target}:" + ",".join(
            f"{n}={v}" for (n, _), v in zip(swept, combo, strict=True)
        )
        try:
            rule = parse_rule(text)
        except ConfigError as exc:
            raise ConfigError(f"--grid {item!r}: {exc}") from None
        picked = dict(zip((n for n, _ in swept), combo, strict=True))
        values.append(tuple(float(picked[n]) for n in names) if names else (rule.text,))
        rules.append((rule.text,))
    return Axis(columns, tuple(values), tuple(() for _ in values), tuple(rules))


def parse_grid_item(item: str) -> Axis:
    """One ``--grid`` argument: ``KEY=V1,V2,...`` or ``fault=KIND:TARGET:NAME=V1,V2,...``."""
    if not isinstance(item, str):
        raise ConfigError(f"--grid {item!r}: expected a 'KEY=V1,V2,...' string")
    key, sep, rest = item.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise ConfigError(
            f"--grid {item!r}: expected KEY=V1,V2,... (e.g. fleet.count=3,5,10) or "
            f"{FAULT_KEY}=RULE with swept values (e.g. fault=drop:state:p=0,0.1,0.2)"
        )
    if key == FAULT_KEY:
        return _fault_axis(item, rest)
    return _key_axis(item, key, split_values(rest))


def parse_grid(
    grid: Sequence[str] | Mapping[str, Any] | None,
) -> list[Axis]:
    """Grid axes from ``--grid`` strings or a mapping ``{key: [values]}``.

    In a mapping a scenario key takes a list of Python values (``{"fleet.count": [3, 5]}``),
    ``"fault"`` a rule template string (``"drop:state:p=0,0.1"``) or a list of rule strings.
    """
    if grid is None:
        return []
    axes: list[Axis] = []
    if isinstance(grid, str):
        grid = [grid]
    if isinstance(grid, Mapping):
        for key, values in grid.items():
            if not isinstance(key, str):
                raise ConfigError(f"grid key {key!r}: expected a dotted string")
            if key == FAULT_KEY and isinstance(values, str):
                axes.append(_fault_axis(f"{key}={values}", values))
            elif key == FAULT_KEY:
                rules = [parse_rule(v) for v in _as_list(key, values)]
                axes.append(
                    Axis(
                        (FAULT_KEY,),
                        tuple((r.text,) for r in rules),
                        tuple(() for _ in rules),
                        tuple((r.text,) for r in rules),
                    )
                )
            else:
                texts = [_text(key, v) for v in _as_list(key, values)]
                axes.append(_key_axis(f"{key}=...", key, texts))
    else:
        axes = [parse_grid_item(item) for item in grid]
    seen: set[str] = set()
    for axis in axes:
        for col in axis.columns:
            if col in seen:
                raise ConfigError(f"--grid {col}: given twice; give each key's values once")
            seen.add(col)
    return axes


def _as_list(key: str, values: Any) -> list:
    if isinstance(values, str) or not isinstance(values, Iterable):
        raise ConfigError(f"grid {key}: expected a list of values, got {values!r}")
    values = list(values)
    if not values:
        raise ConfigError(f"grid {key}: no values")
    return values


def _text(key: str, value: Any) -> str:
    if hasattr(value, "tolist"):  # numpy scalars
        value = value.tolist()
    try:
        return toml_value(value)
    except TypeError as exc:
        raise ConfigError(f"grid {key}: got {value!r}; {exc}") from None


def seed_dependent(sc: Scenario, rules: Sequence[Rule]) -> bool:
    """Whether a run of ``sc`` with ``rules`` depends on ``scenario.seed``: a random
    disturbance, or a fault rule (the command line's or the scenario's) without a seed of its
    own while the scenario's ``[faults]`` table sets none."""
    if sc.disturbance.model == "random":
        return True
    sc_rules, table_seed = rules_of_scenario(sc)
    return table_seed is None and any(r.seed is None for r in [*rules, *sc_rules])


def run_key(sc: Scenario, rules: Sequence[Rule], solver: str | None) -> str:
    """A stable hash of the effective scenario (its seed included), the rules, the solver
    and the code version: the run's id in the table (resume skips ids already there)."""
    doc = {
        "scenario": cfg.dumps(sc),
        "rules": [r.text for r in rules],
        "solver": solver or sc.solver.kind,
        "version": sys.modules["swarm"].__version__,  # the package front (a layer above)
    }
    return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()[:16]


def expand(
    scenario: str | Scenario,
    *,
    seeds: list[int] | None = None,
    axes: Sequence[Axis] = (),
    faults: Sequence[str] = (),
    solver: str | None = None,
    overrides: Sequence[str] = (),
) -> tuple[list[Job], int]:
    """Every job of a sweep, in order (first axis outermost, seeds innermost), and the number
    of grid points that do not depend on the seed (run once each)."""
    if solver is not None and solver not in SOLVER_KINDS:
        raise ConfigError(f"--solver {solver!r}: allowed: {', '.join(SOLVER_KINDS)}")
    base_rules = parse_rules(list(faults))
    jobs: list[Job] = []
    fixed = 0
    grid_cols = [c for a in axes for c in a.columns]
    for point, combo in enumerate(itertools.product(*(range(len(a)) for a in axes))):
        ovs = list(overrides) + [
            o for a, i in zip(axes, combo, strict=True) for o in a.overrides[i]
        ]
        if isinstance(scenario, Scenario):
            sc0 = cfg.with_overrides(scenario, ovs)
        else:
            sc0 = cfg.load(scenario, ovs)
        extra = [parse_rule(t) for a, i in zip(axes, combo, strict=True) for t in a.rules[i]]
        rules = tuple(base_rules + extra)
        sc_rules, _ = rules_of_scenario(sc0)  # the scenario's [faults] table checked here
        values = [v for a, i in zip(axes, combo, strict=True) for v in a.values[i]]
        point_seeds = seeds if seeds is not None else [sc0.scenario.seed]
        if len(point_seeds) > 1 and not seed_dependent(sc0, rules):
            point_seeds, fixed = point_seeds[:1], fixed + 1
        for seed in point_seeds:
            # The seed's --set item is recorded as with_overrides would (parse_seeds checked
            # its range); copying the dataclass skips re-parsing the TOML per seed.
            sc = dataclasses.replace(
                sc0,
                scenario=dataclasses.replace(sc0.scenario, seed=seed),
                overrides=(*sc0.overrides, f"scenario.seed={seed}"),
            )
            params = {"scenario": sc.scenario.name, "seed": seed}
            params.update(zip(grid_cols, values, strict=True))
            params["faults"] = "; ".join(r.text for r in [*rules, *sc_rules])
            params["solver"] = solver or sc.solver.kind
            jobs.append(Job(run_key(sc, rules, solver), sc, rules, solver, params, point))
    return jobs, fixed
