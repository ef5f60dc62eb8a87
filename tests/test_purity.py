"""The core maths is pure: numpy in, numpy out, no zenoh / rerun / mcap anywhere in it."""

import ast
import subprocess
import sys
from pathlib import Path

import pytest

SWARM = Path(__file__).resolve().parents[1] / "swarm"
CORE = [
    "model",
    "errors",
    "mpc",
    "observer",
    "reference",
    "trajectories",
    "disturbance",
    "config",
    "formation",
    "world",
    "controller",
    "metrics",
    "sim",
    "qp",
    "dnn",
    "pdnn",
    "exact",
    "solvers",
    "messages",
    "keys",
    "pilot",
    "command_hold",
    "simnet",
    "faults",
]
FORBIDDEN = ("zenoh", "rerun", "mcap", "mcap_protobuf")


def _imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text())
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names.update(a.name.split(".")[0] for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.split(".")[0])
    return names


@pytest.mark.parametrize("module", [m for m in CORE if (SWARM / f"{m}.py").exists()])
def test_core_module_imports_no_io_library(module):
    bad = _imports(SWARM / f"{module}.py") & set(FORBIDDEN)
    assert not bad, f"swarm/{module}.py imports {bad}"


def test_importing_the_core_loads_no_io_library():
    code = (
        "import sys, swarm.sim, swarm.controller, swarm.config;"
        f"print([m for m in sys.modules if m.split('.')[0] in {FORBIDDEN!r}])"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"
