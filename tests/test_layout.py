"""The package's layout is its architecture: one subpackage per layer, imports only downward,
no import cycle, the maths free of I/O, and an installed tree that matches the folders.

The graph is read from the source (every ``import``, also those inside functions), so a lazy
import cannot hide a cycle or a layer violation.
"""

from __future__ import annotations

import ast
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# Source folder -> the package it installs as (pyproject's package-dir).
SOURCES = {"swarm": ROOT / "swarm", "swarm.agents": ROOT / "agents", "swarm.plant": ROOT / "plant"}
IO_LIBRARIES = {"zenoh", "rerun", "mcap", "mcap_protobuf", "matplotlib"}
VIEW_LIBRARIES = {"rerun", "matplotlib"}

# What each layer may import of swarm (besides itself). Processes and the command line sit on
# top and may import any layer.
LAYERS: dict[str, set[str]] = {
    "runtime": set(),
    "config": set(),
    "model": {"runtime", "config"},
    "qp": {"runtime"},
    "control": {"runtime", "config", "model", "qp"},
    "wire": {"config"},
    "faults": {"config", "control", "wire"},
    "sim": {"runtime", "config", "model", "qp", "control", "wire", "faults"},
    "recording": {"config", "model", "qp", "wire", "faults"},
    "sweeps": {"runtime", "config", "model", "faults", "sim", "recording"},
    "viz": {"config", "model", "qp", "wire", "recording"},
    "security": {"wire"},
}
TOP = {"processes", "agents", "plant", "cli", "__init__", "__main__", "api"}
MATHS = ("model", "control", "qp")


def _modules() -> dict[str, Path]:
    """Dotted module name -> file, for every module that installs under swarm."""
    out = {}
    for package, folder in SOURCES.items():
        for path in folder.rglob("*.py"):
            if "_pb2" in path.name:
                continue
            parts = list(path.relative_to(folder).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts.pop()
            if package == "swarm" and parts[:1] in (["agents"], ["plant"]):
                continue
            out[".".join([package, *parts])] = path
    return out


MODULES = _modules()


def _imports(path: Path, name: str) -> set[str]:
    """Every module of swarm, and every top-level library, that ``path`` imports."""
    tree = ast.parse(path.read_text(), str(path))
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                up = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*up, base] if base else up)
            for alias in node.names:
                sub = f"{base}.{alias.name}"
                found.add(sub if sub in MODULES else base)
    resolved = set()
    for target in found:
        while target and target.startswith("swarm") and target not in MODULES:
            target = target.rpartition(".")[0]
        resolved.add(target if target.startswith("swarm") else target.split(".")[0])
    resolved.discard(name)
    return resolved


GRAPH = {name: _imports(path, name) for name, path in MODULES.items()}


def _layer(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def _reachable(start: str) -> set[str]:
    seen, todo = set(), [start]
    while todo:
        for nxt in GRAPH.get(todo.pop(), ()):
            if nxt not in seen:
                seen.add(nxt)
                todo.append(nxt)
    return seen


def find_cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` as a list of nodes (first == last), or None."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return [*stack[stack.index(nxt) :], nxt]
            if nxt in graph and nxt not in state and (cycle := visit(nxt)):
                return cycle
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (cycle := visit(node)):
            return cycle
    return None


def test_find_cycle_finds_a_planted_cycle():
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert find_cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_no_import_cycle_between_modules():
    assert find_cycle(GRAPH) is None, " -> ".join(find_cycle(GRAPH) or [])


def test_no_import_cycle_between_subpackages():
    layers: dict[str, set[str]] = {}
    for mod, targets in GRAPH.items():
        layers.setdefault(_layer(mod), set()).update(
            _layer(t) for t in targets if t.startswith("swarm") and _layer(t) != _layer(mod)
        )
    assert find_cycle(layers) is None, " -> ".join(find_cycle(layers) or [])


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) not in TOP))
def test_each_layer_imports_only_the_layers_below_it(module):
    layer = _layer(module)
    assert layer in LAYERS, f"{module}: a new subpackage needs its place in LAYERS"
    above = {
        t
        for t in GRAPH[module]
        if t.startswith("swarm") and _layer(t) not in {layer, *LAYERS[layer]}
    }
    assert not above, f"{module} ({layer}) imports {sorted(above)}"


@pytest.mark.parametrize("module", sorted(m for m in MODULES if _layer(m) in MATHS))
def test_the_maths_reaches_no_io_library_nor_the_wire(module):
    reach = _reachable(module)
    bad = {r for r in reach if r in IO_LIBRARIES or _layer(r) in {"wire", "faults"}}
    assert not bad, f"{module} reaches {sorted(bad)}"


@pytest.mark.parametrize("process", ["swarm.agents.agent", "swarm.plant.plant"])
def test_agents_and_plant_never_import_a_viewer(process):
    bad = {r for r in _reachable(process) if r in VIEW_LIBRARIES or _layer(r) == "viz"}
    assert not bad, f"{process} reaches {sorted(bad)}"


def test_importing_the_maths_loads_no_io_library():
    code = (
        "import sys, swarm.sim, swarm.control.controller, swarm.config, swarm.qp;"
        f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({sorted(IO_LIBRARIES)!r})))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_pyproject_lists_every_subpackage():
    listed = set(
        tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"]
    )
    on_disk = {m for m, p in MODULES.items() if p.name == "__init__.py"}
    assert listed == on_disk


def test_the_wheel_installs_agents_and_plant_inside_swarm(tmp_path):
    """agents/ and plant/ become swarm.agents and swarm.plant; nothing else is top level."""
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q",
         "-w", str(tmp_path), str(ROOT)],
        check=True, capture_output=True, timeout=300,
    )  # fmt: skip
    (wheel,) = tmp_path.glob("swarm-*.whl")
    names = zipfile.ZipFile(wheel).namelist()
    top = {n.split("/")[0] for n in names if not n.split("/")[0].endswith(".dist-info")}
    assert top == {"swarm"}
    expected = ("swarm/agents/agent.py", "swarm/plant/plant.py", "swarm/py.typed",
                "swarm/config/scenarios/paper.toml", "swarm/wire/proto/swarm.proto")  # fmt: skip
    assert set(expected) <= set(names)
