"""The kernels compiled ahead of time (swarm.runtime.jit): same results as numba's JIT, no numba in
the process, one-line errors for a bad setting or a failed build, a failed build remembered until
its inputs change, progress while building. The suite builds the module in conftest."""

from __future__ import annotations

import ast
import io
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swarm import cli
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
import swarm.agents.agent, swarm.plant.plant
from swarm import config
from swarm.runtime import jit
from swarm.control import pilot
from swarm.sim import faulted as simnet
from swarm.control.controller import Controller
from swarm.model.unicycle import rk4_step_all
from swarm.model.reference import trajectory_of
swarm.agents.agent.warm_up(None)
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
               for p in (ROOT / d).rglob("*.py")]  # fmt: skip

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
    for name in jit.KERNEL_MODULES:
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


def _one_error_line(stderr: str) -> str:
    assert "Traceback" not in stderr, stderr
    errors = [line for line in stderr.splitlines() if line.startswith("swarm: error:")]
    assert len(errors) == 1, stderr
    return errors[0]


def test_a_build_that_fails_is_one_line_naming_the_cause_and_exit_2(tmp_path):
    # A real failure of the build process: the module's directory cannot be made.
    (tmp_path / "file").write_text("not a directory")
    env = {"SWARM_KERNELS_DIR": str(tmp_path / "file" / "kernels")}
    for kernels, args in (
        ("auto", ("kernels", "build")),
        ("aot", ("sim", "paper", "--no-record")),
        ("aot", ("up", "paper", "--no-record")),
    ):
        done = _cli({**env, "SWARM_KERNELS": kernels}, *args)
        assert done.returncode == 2, (args, done.stderr)
        line = _one_error_line(done.stderr)
        assert line.startswith("swarm: error: building the AOT kernels failed: NotADirectory")
        assert "Not a directory" in line


def test_auto_falls_back_to_the_jit_when_the_build_fails(tmp_path):
    (tmp_path / "file").write_text("not a directory")
    env = {"SWARM_KERNELS_DIR": str(tmp_path / "file" / "kernels"), "SWARM_KERNELS": "auto"}
    done = _cli(env, "sim", "paper", "--no-record", "--quiet", "--set", "scenario.duration_s=5")
    assert done.returncode == 0, done.stderr
    assert "Traceback" not in done.stderr
    (warning,) = [line for line in done.stderr.splitlines() if "warning" in line]
    assert "running numba's JIT instead" in warning and "`swarm kernels build`" in warning


# Stand-ins for the build process (``python -m swarm.runtime.jit``), fast: one that fails as a
# missing C header makes pycc fail, one that "builds" an empty module where the real one goes.
FAILING_BUILD = """
import sys
print("Traceback (most recent call last):", file=sys.stderr)
print("/tmp/x/modulemixin.c:1:10: fatal error: Python.h: No such file or directory",
      file=sys.stderr)
print("compilation terminated.", file=sys.stderr)
sys.exit("distutils.errors.CompileError: command '/usr/bin/gcc' failed with exit code 1")
"""
SUCCEEDING_BUILD = """
from swarm.runtime import jit
path = jit.module_path()
path.parent.mkdir(parents=True, exist_ok=True)
path.write_bytes(b"")
print(path)
"""
COMPILER_ERROR = "modulemixin.c:1:10: fatal error: Python.h: No such file or directory"


@pytest.fixture
def kernels_dir(monkeypatch, tmp_path) -> Path:
    """A private SWARM_KERNELS_DIR, SWARM_KERNELS=auto."""
    monkeypatch.setenv("SWARM_KERNELS_DIR", str(tmp_path / "kernels"))
    monkeypatch.setenv("SWARM_KERNELS", "auto")
    return tmp_path / "kernels"


def _fake_build(monkeypatch, tmp_path: Path, script: str) -> Path:
    """Build with ``python -c script`` from now on; returns the file counting its runs."""
    runs = tmp_path / "runs"
    runs.write_text("")
    code = f"open({str(runs)!r}, 'a').write('x')\n{script}"
    monkeypatch.setattr(jit, "_build_command", lambda workdir: [sys.executable, "-c", code])
    return runs


def test_a_compiler_error_is_one_line_and_remembered_until_the_sources_change(
    kernels_dir, monkeypatch, tmp_path, capsys
):
    runs = _fake_build(monkeypatch, tmp_path, FAILING_BUILD)
    assert cli.main(["kernels", "build"]) == 2
    line = _one_error_line(capsys.readouterr().err)
    assert line == (
        f"swarm: error: building the AOT kernels failed: {COMPILER_ERROR} "
        f"(log: {jit.marker_path()})"
    )
    assert jit.marker_path().parent == kernels_dir
    assert jit.failed_build() == COMPILER_ERROR
    assert "compilation terminated." in jit.marker_path().read_text()  # the log is kept
    assert runs.read_text() == "x"
    assert cli.main(["kernels", "status"]) == 0
    assert f"its last build failed: {COMPILER_ERROR}" in capsys.readouterr().out

    # Remembered: `swarm sim` under auto runs the JIT, says so in one line, builds nothing.
    assert jit.ensure_built() is None
    notice = capsys.readouterr().err
    assert notice.count("\n") == 1 and COMPILER_ERROR in notice
    assert "retry with `swarm kernels build`" in notice
    assert runs.read_text() == "x"
    # Under aot a missing module stays an error, one line, without another build.
    monkeypatch.setenv("SWARM_KERNELS", "aot")
    with pytest.raises(jit.KernelError, match="swarm kernels build") as error:
        jit.ensure_built()
    assert "\n" not in str(error.value) and runs.read_text() == "x"
    monkeypatch.setenv("SWARM_KERNELS", "auto")

    # Other sources (or numba, numpy, Python): another hash, the marker no longer applies.
    old_marker = jit.marker_path()
    real = Path.read_bytes
    monkeypatch.setattr(
        Path, "read_bytes", lambda p: real(p) + (b"#" if p.name == "mpc.py" else b"")
    )
    assert jit.marker_path() != old_marker and jit.failed_build() is None
    assert jit.ensure_built() is None  # built again (and failed again)
    assert runs.read_text() == "xx" and jit.failed_build() == COMPILER_ERROR


def test_without_a_c_compiler_the_failure_is_remembered_and_only_swarm_kernels_build_retries(
    tmp_path,
):
    # A real build that fails, fast: no C compiler (numba's pycc looks for it first).
    env = {"SWARM_KERNELS_DIR": str(tmp_path), "SWARM_KERNELS": "auto", "CC": "/no/such/cc"}
    done = _cli(env, "kernels", "build")
    assert done.returncode == 2, done.stderr
    marker = jit.marker_path(tmp_path)
    assert _one_error_line(done.stderr) == (
        "swarm: error: building the AOT kernels failed: RuntimeError: Attempted to compile AOT "
        f"function without the compiler used by `numpy.distutils` present. (log: {marker})"
    )
    written = marker.stat().st_mtime_ns

    # `swarm sim` does not build again: the JIT, one line saying so and how to retry. (A build
    # would print its start line, and rewrite the marker, this one failing in ~2 s.)
    done = _cli(env, "sim", "paper", "--no-record", "--quiet", "--set", "scenario.duration_s=5")
    assert done.returncode == 0, done.stderr
    notices = [line for line in done.stderr.splitlines() if line.startswith("swarm:")]
    assert notices == [
        "swarm: running numba's JIT: the kernels failed to compile ahead of time (RuntimeError: "
        "Attempted to compile AOT function without the compiler used by `numpy.distutils` "
        "present.); retry with `swarm kernels build`"
    ], done.stderr
    assert sorted(tmp_path.iterdir()) == [marker] and marker.stat().st_mtime_ns == written

    # `swarm kernels build` always retries (and fails again here: the marker is rewritten).
    done = _cli(env, "kernels", "build")
    assert done.returncode == 2 and "compiling the kernels ahead of time" in done.stderr
    assert marker.stat().st_mtime_ns != written


def test_swarm_kernels_build_retries_and_a_success_clears_the_failure(
    kernels_dir, monkeypatch, tmp_path, capsys
):
    kernels_dir.mkdir()
    jit.marker_path().write_text("fatal error: an old failure\n")
    runs = _fake_build(monkeypatch, tmp_path, SUCCEEDING_BUILD)
    assert cli.main(["kernels", "build"]) == 0
    assert runs.read_text() == "x" and not jit.marker_path().exists()
    out = capsys.readouterr()
    assert out.out == f"{jit.module_path()}\n"
    # Progress in a log or a pipe: a start line and a finish line with the duration, plain.
    assert re.fullmatch(
        r"swarm: compiling the kernels ahead of time into \S+\.so \(~1 min\)\n"
        r"swarm: kernels compiled in \d+\.\d s\n",
        out.err,
    ), out.err


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_a_build_shows_an_elapsed_seconds_counter_on_a_terminal(kernels_dir, monkeypatch, tmp_path):
    _fake_build(monkeypatch, tmp_path, "import time; time.sleep(1.5)\n" + SUCCEEDING_BUILD)
    term = _Terminal()
    jit.build_in_subprocess(stream=term)
    text = term.getvalue()
    first, rest = text.split("\n", 1)
    assert first.startswith("swarm: compiling the kernels ahead of time into ")
    seconds = re.findall(r"\rswarm: compiling the kernels [-|/\\] (\d+) s", rest)
    assert {"0", "1"} <= set(seconds), text  # counting up, rewritten in place
    assert re.search(r"\r\x1b\[Kswarm: kernels compiled in \d+\.\d s\n$", rest), text


def test_kernels_status_names_the_module_and_what_runs(built):
    done = _cli({"SWARM_KERNELS": "auto"}, "kernels", "status")
    assert done.returncode == 0 and str(built) in done.stdout and "runs: aot" in done.stdout


def test_the_module_is_named_by_its_sources_and_looked_for_in_the_cache_dir(monkeypatch, tmp_path):
    monkeypatch.setenv("SWARM_KERNELS_DIR", str(tmp_path))
    path = jit.module_path()
    assert path.parent == tmp_path and path.name.startswith(jit.module_name())
    real = Path.read_bytes
    monkeypatch.setattr(
        Path, "read_bytes", lambda p: real(p) + (b"#" if p.name == "dual.py" else b"")
    )
    assert jit.module_name() != path.name.split(".")[0]  # an edited kernel: another module


def test_only_swarm_jit_imports_numba():
    # A kernel decorated with numba's own njit would load LLVM into every agent under AOT.
    offenders = []
    for d in ("swarm", "agents", "plant"):
        for path in (ROOT / d).rglob("*.py"):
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
