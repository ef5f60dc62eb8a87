"""Trajectories are bit-identical to the recorded reference for every shipped scenario, every
solver, and a faulted run per solver.

``tests/data/golden_trajectories.json`` holds a sha256 per run of its arrays' bytes, made by
the code before the package was split into subpackages: a refactoring that changes one bit of
one trajectory fails here. A deliberate change of behaviour regenerates it with
``python tests/test_trajectories.py --write`` and says why in CHANGELOG.md.
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm import config
from swarm.faults import parse_rules
from swarm.sim import faulted, inprocess

GOLDEN = Path(__file__).parent / "data" / "golden_trajectories.json"
FIELDS = ("pose", "ref", "err", "cmd", "applied", "d", "d_hat", "u", "u_c", "status",
          "iterations", "residual")  # fmt: skip
SCENARIOS = ("paper", "paper-constant", "paper-disturbed", "figure-eight", "line-gust",
             "waypoints")  # fmt: skip
SOLVERS = ("dnn", "pdnn", "exact", "osqp")
FAULT = "drop:state:p=0.2"


def digest(res) -> str:
    """sha256 over every trajectory array: name, dtype, shape and bytes."""
    h = hashlib.sha256()
    for name in FIELDS:
        a = np.ascontiguousarray(getattr(res, name))
        for part in (name, str(a.dtype), str(a.shape)):
            h.update(part.encode())
        h.update(a.tobytes())
    return h.hexdigest()


def run(key: str):
    case, solver = key.split("/")
    if "+" in case:
        name, rule = case.split("+")
        return faulted.run(config.load(name), solver, rules=parse_rules([rule]))
    return inprocess.run(config.load(case), solver)


KEYS = [f"{s}/{v}" for s in SCENARIOS for v in SOLVERS] + [
    f"paper-disturbed+{FAULT}/{v}" for v in SOLVERS
]


def test_every_shipped_scenario_is_covered():
    shipped = {p.stem for p in config.SCENARIO_DIR.glob("*.toml")}
    assert shipped == set(SCENARIOS)
    assert set(json.loads(GOLDEN.read_text())) == set(KEYS)


def test_digest_sees_one_bit():
    res = run("waypoints/dnn")
    before = digest(res)
    res.pose[-1, -1, 0] = np.nextafter(res.pose[-1, -1, 0], np.inf)
    assert digest(res) != before


@pytest.mark.parametrize("key", KEYS)
def test_trajectory_is_bit_identical(key):
    assert digest(run(key)) == json.loads(GOLDEN.read_text())[key]


if __name__ == "__main__" and sys.argv[1:] == ["--write"]:
    GOLDEN.write_text(
        json.dumps({k: digest(run(k)) for k in KEYS}, indent=1, sort_keys=True) + "\n"
    )
