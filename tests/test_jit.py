"""The kernels compiled ahead of time (swarm.runtime.jit): same results as numba's JIT, no numba in the
process, clear errors for a bad setting. The suite builds the module in conftest."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm.processes.launcher import swarm_cmd
from swarm.runtime import jit

ROOT = Path(__file__).resolve().parents[1]

# A short run of every solver on two scenarios, every array saved: the JIT's and the AOT
# module's must be equal bit for bit (the same LLVM code, no fast-math).
RUN_ALL = """
import sys, numpy as np
from swarm import config
from swarm.runtime import jit
from swarm import sim
out = {"mode": np.array(jit.active_mode())}
for scn in ("paper-disturbed", "figure-eight"):
    for solver in ("dnn", "pdnn", "exact"):
        r = sim.run(config.load(scn, ["scenario.duration_s=30"]), solver)
        for name in ("pose", "cmd", "d_hat", "iterations", "residual", "status"):
            out[f"{scn}/{solver}/{name}"] = getattr(r, name)
np.savez(sys.argv[1], **out)
"""


def _python(code: str, *args: str, kernels: str, timeout_s: float = 600) -> str:
    env = dict(os.environ, SWARM_KERNELS=kernels)
    done = subprocess.run([sys.executable, "-c", code, *args], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=timeout_s)  # fmt: skip
    assert done.returncode == 0, done.stderr[-3000:]
    return done.stdout


@pytest.fixture(scope="module")
def built() -> Path:
    path = jit.ensure_built()
    if path is None:
        pytest.fail("the AOT kernels could not be built here (see the warning above)")
    return path


def test_aot_results_equal_the_jit_bit_for_bit(built, tmp_path):
    _python(RUN_ALL, str(tmp_path / "aot.npz"), kernels="aot")
    _python(RUN_ALL, str(tmp_path / "jit.npz"), kernels="jit")
    aot, jitted = np.load(tmp_path / "aot.npz"), np.load(tmp_path / "jit.npz")
    assert str(aot["mode"]) == "aot" and str(jitted["mode"]) == "jit"
    for name in aot.files:
        if name != "mode":
            np.testing.assert_array_equal(aot[name], jitted[name], err_msg=name)


def test_an_aot_process_never_imports_numba(built):
    # What an agent and the plant run: the agent's warm-up (a controller step and the traced
    # network solve), then a controller flying a UAV integrated by the plant's kernel.
    code = """
import sys, numpy as np
import swarm.agents.agent, plant.plant
from swarm import config
from swarm.runtime import jit
from swarm.control import pilot
from swarm.sim import faulted as simnet
from swarm.control.controller import Controller
from swarm.model.unicycle import rk4_step_all
from swarm.model.reference import trajectory_of
agents.agent.warm_up(None)
sc = config.load("paper")
ctrl = Controller(sc)
states = np.array(sc.fleet.initial_poses[:1], dtype=float)
for k in range(40):
    s = ctrl.step(states[0], trajectory_of(sc).at(k * sc.scenario.dt_s))
    rk4_step_all(states, np.array([s.v_mps]), np.array([s.omega_radps]), sc.scenario.dt_s, 10)
print(jit.active_mode(), "numba" in sys.modules, "llvmlite" in sys.modules)
"""
    assert _python(code, kernels="auto").split() == ["aot", "False", "False"]


def test_an_internal_kernel_called_from_python_under_aot_is_jit_compiled(built):
    # cholesky has no export signature; a test calling it must still get numba's answer.
    code = """
import numpy as np
from swarm.runtime import jit
from swarm.qp import problem as qp
a = np.array([[4.0, 2.0, 0.4], [2.0, 5.0, 1.0], [0.4, 1.0, 3.0]])
L = np.zeros((3, 3))
qp.cholesky(a, L, 3)
print(jit.active_mode(), float(np.abs(L - np.linalg.cholesky(a)).max()))
"""
    mode, err = _python(code, kernels="aot").split()
    assert mode == "aot" and float(err) < 1e-14


def _kernels_called_from_python() -> set[str]:
    """Names of the @njit functions of swarm/ that code outside any kernel calls (swarm/,
    agents/, plant/), found in the sources."""
    kernels, called = set(), set()
    sources = [ast.parse(p.read_text()) for d in ("swarm", "agents", "plant")
               for p in (ROOT / d).glob("*.py")]  # fmt: skip

    def is_kernel(node: ast.AST) -> bool:
        return isinstance(node, ast.FunctionDef) and any(
            "njit" in ast.unparse(d) for d in node.decorator_list
        )

    def visit(node: ast.AST, inside: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.Call) and not inside:
                f = child.func
                called.add(f.attr if isinstance(f, ast.Attribute) else getattr(f, "id", ""))
            visit(child, inside or is_kernel(child))

    for tree in sources:
        kernels |= {n.name for n in ast.walk(tree) if is_kernel(n)}
        visit(tree, False)
    return kernels & called


def test_every_kernel_python_calls_is_exported():
    # An agent under AOT calls only exported kernels, or it would import numba after all.
    for name in ("model", "errors", "mpc", "qp", "dnn", "pdnn", "solvers"):
        __import__(f"swarm.{name}")
    exported = {function for _, function, _ in jit.exported().values()}
    called = _kernels_called_from_python()
    assert {"dnn_kernel", "fill_qp", "tracking_error", "wrap_angle"} <= called  # the scan works
    assert called <= exported, sorted(called - exported)


def _cli(env: dict[str, str], *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(swarm_cmd(*args), cwd=ROOT, env={**os.environ, **env},
                          capture_output=True, text=True, timeout=300)  # fmt: skip


def test_a_bad_setting_is_a_clear_cli_error():
    done = _cli({"SWARM_KERNELS": "fast"}, "sim", "paper", "--no-record")
    assert done.returncode == 2
    assert "SWARM_KERNELS='fast': allowed values are auto, jit, aot" in done.stderr


def test_aot_that_cannot_be_built_is_an_error_and_auto_falls_back_to_the_jit(tmp_path):
    (tmp_path / "file").write_text("not a directory")
    env = {"SWARM_KERNELS_DIR": str(tmp_path / "file" / "kernels")}
    done = _cli({**env, "SWARM_KERNELS": "aot"}, "sim", "paper", "--no-record")
    assert done.returncode == 2, done.stderr
    assert "building the AOT kernels failed" in done.stderr
    done = _cli({**env, "SWARM_KERNELS": "auto"}, "sim", "paper", "--no-record",
                "--set", "scenario.duration_s=5")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "running numba's JIT instead" in done.stderr and "ticks 10" in done.stdout


def test_kernels_status_names_the_module_and_what_runs(built):
    done = _cli({"SWARM_KERNELS": "auto"}, "kernels", "status")
    assert done.returncode == 0 and str(built) in done.stdout and "runs: aot" in done.stdout


def test_the_module_is_named_by_its_sources_and_looked_for_in_the_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("SWARM_KERNELS_DIR", str(tmp_path))
    path = jit.module_path()
    assert path.parent == tmp_path and path.name.startswith(jit.module_name())
    real = Path.read_bytes
    monkeypatch.setattr(
        Path, "read_bytes", lambda p: real(p) + (b"#" if p.name == "dnn.py" else b"")
    )
    assert jit.module_name() != path.name.split(".")[0]  # an edited kernel: another module


def test_only_swarm_jit_imports_numba():
    # A kernel decorated with numba's own njit would load LLVM into every agent under AOT.
    offenders = []
    for d in ("swarm", "agents", "plant"):
        for path in (ROOT / d).glob("*.py"):
            if path.name == "jit.py":
                continue
            for node in ast.walk(ast.parse(path.read_text())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom):
                    names = [node.module or ""]
                if any(n == "numba" or n.startswith("numba.") for n in names):
                    offenders.append(f"{d}/{path.name}:{node.lineno}")
    assert offenders == []
