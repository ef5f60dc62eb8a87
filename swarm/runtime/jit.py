"""The compiled kernels: numba's JIT, or the same functions compiled ahead of time (AOT).

Every numeric kernel of ``swarm`` is decorated with :func:`njit` from here, not numba's.
Importing numba costs a process ≈ 65 MB (LLVM) and loading the JIT's cached kernels as much
again: an agent process was 180 MB, ten agents on a laptop 1.8 GB. The kernels that Python
calls (those with an ``export`` signature) can instead be compiled once per machine into one
extension module (``swarm kernels build``, numba's ``pycc``); a process that loads it never
imports numba (an agent runs in 70 MB), with the same arithmetic (the same LLVM code, generic
x86-64/aarch64 target: results are bit-identical to the JIT's, tested).

``SWARM_KERNELS`` selects: ``auto`` (default: the AOT module if built for these sources,
numba and numpy, else the JIT), ``jit`` or ``aot`` (the module is required: ``swarm up`` and
``swarm sim`` build it if missing, and fail if they cannot). The module lives
in ``SWARM_KERNELS_DIR`` (default ``$XDG_CACHE_HOME/swarm`` or ``~/.cache/swarm``), named by a
hash of the kernel sources and versions, so that an edit or an upgrade never loads stale code.
It is built on first use, not at install time (docs/design.md, "Kernels: built on first use").
A failed build leaves a marker beside the module, ``<module name>.failed`` (its cause and the
compiler's log), under the same hash: until the sources, numba, numpy or Python change, ``auto``
runs the JIT without building again; ``swarm kernels build`` always retries.
A kernel without an export signature, called from Python while AOT is in use (tests do),
is compiled by numba on its first call.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.machinery
import importlib.metadata
import importlib.util
import os
import platform
import re
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import ModuleType
from typing import TextIO

# The modules holding kernels, in an order in which they import each other.
KERNEL_MODULES = (
    "model.unicycle",
    "model.tracking",
    "control.observer",
    "qp.problem",
    "control.mpc",
    "qp.workspace",
    "qp.active_set",
    "control.kernels",
    "qp.dual",
    "qp.primal_dual",
)
MODES = ("auto", "jit", "aot")

_exports: dict[str, tuple[str, str, str]] = {}  # symbol -> (module, function, signature)
# Every kernel: (what the decorator returned, the Python function, numba's options).
_kernels: list[tuple[object, Callable, dict]] = []
_state: dict[str, object] = {}  # "mode", "module": resolved once per process


class KernelError(RuntimeError):
    """The kernels cannot be loaded or built as configured."""


def mode() -> str:
    """The ``SWARM_KERNELS`` setting, validated."""
    value = os.environ.get("SWARM_KERNELS", "auto").strip().lower() or "auto"
    if value not in MODES:
        raise KernelError(f"SWARM_KERNELS={value!r}: allowed values are {', '.join(MODES)}")
    return value


def cache_dir() -> Path:
    """Where the AOT module is built and looked for."""
    explicit = os.environ.get("SWARM_KERNELS_DIR")
    if explicit:
        return Path(explicit)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "swarm"


def module_name() -> str:
    """The AOT module's name: a hash of the kernel sources, numba, numpy, Python and machine."""
    h = hashlib.sha256()
    package = Path(__file__).parents[1]
    for name in (*KERNEL_MODULES, "runtime.jit"):
        h.update((package / f"{name.replace('.', '/')}.py").read_bytes())
    for dist in ("numba", "numpy", "llvmlite"):
        h.update(f"{dist}={importlib.metadata.version(dist)};".encode())
    h.update(f"{sys.version_info[:2]};{sys.implementation.cache_tag};{platform.machine()}".encode())
    return f"swarm_kernels_{h.hexdigest()[:16]}"


def module_path() -> Path:
    """The AOT module's file (it may not exist)."""
    return cache_dir() / (module_name() + importlib.machinery.EXTENSION_SUFFIXES[0])


def marker_path(directory: Path | None = None) -> Path:
    """The marker of a failed build of this module (it may not exist): beside the module and
    named by the same hash, so that new sources, numba, numpy or Python invalidate it."""
    return (directory or cache_dir()) / (module_name() + ".failed")


def failed_build(directory: Path | None = None) -> str | None:
    """The cause (one line) of the remembered failed build of this module, or None."""
    try:
        text = marker_path(directory).read_text(errors="replace")
    except OSError:
        return None
    return text.splitlines()[0] if text.strip() else "unknown cause"


def _load(path: Path) -> ModuleType:
    spec = importlib.util.spec_from_file_location(path.name.split(".")[0], path)
    if spec is None or spec.loader is None:
        raise KernelError(f"{path}: not an extension module")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def aot_module() -> ModuleType | None:
    """The AOT module in use in this process, or None (the JIT is)."""
    if "mode" not in _state:
        chosen = mode()
        _state["mode"], _state["module"] = "jit", None
        if chosen != "jit":
            path = module_path()
            if path.exists():
                _state["mode"], _state["module"] = "aot", _load(path)
            elif chosen == "aot":
                raise KernelError(
                    f"SWARM_KERNELS=aot but {path} is not built: run `swarm kernels build`"
                )
    return _state["module"]  # type: ignore[return-value]


def active_mode() -> str:
    """'aot' or 'jit': what this process runs."""
    aot_module()
    return str(_state["mode"])


def _to_jit() -> None:
    """Replace every kernel, wherever a ``swarm`` module holds it (its own module or one that
    imported it), by numba's dispatcher: a kernel without an export signature was called from
    Python while the AOT module is in use (tests do). All at once, because a kernel compiled
    now resolves the kernels it calls through its globals, and numba can call neither a
    Python proxy nor an AOT function."""
    if _state.get("jitted"):
        return
    _state["jitted"] = True
    import numba

    jitted = {id(obj): numba.njit(**options)(fn) for obj, fn, options in _kernels}
    for name, module in list(sys.modules.items()):
        if name == "swarm" or name.startswith("swarm."):
            space = vars(module)
            for attr, value in list(space.items()):
                if id(value) in jitted:
                    space[attr] = jitted[id(value)]


class _Internal:
    """An internal kernel under AOT: numba's JIT on its first call from Python."""

    def __init__(self, fn: Callable) -> None:
        self.py_func, self.__name__, self.__doc__ = fn, fn.__name__, fn.__doc__

    def __call__(self, *args):
        _to_jit()
        return vars(sys.modules[self.py_func.__module__])[self.__name__](*args)


def symbol(module: str, function: str) -> str:
    """The AOT module's name for ``module.function``."""
    return f"{module.rsplit('.', 1)[-1]}__{function}"


def njit(export: str | None = None, **options) -> Callable[[Callable], Callable]:
    """numba's ``njit(**options)``; ``export`` is the numba signature under which the
    function is compiled ahead of time (given for the kernels Python calls)."""
    options.setdefault("cache", True)

    def decorate(fn: Callable) -> Callable:
        name = symbol(fn.__module__, fn.__name__)
        if export is not None:
            _exports[name] = (fn.__module__, fn.__name__, export)
        module = aot_module()
        if module is None:
            import numba

            return numba.njit(**options)(fn)
        if export is not None:
            compiled = getattr(module, name, None)
            if compiled is None:
                raise KernelError(f"{module.__file__} lacks {name}: rebuild it")
        else:
            compiled = _Internal(fn)
        _kernels.append((compiled, fn, options))
        return compiled

    return decorate


def build(verbose: bool = False, workdir: Path | None = None) -> Path:
    """Compile every exported kernel into the AOT module at :func:`module_path` (≈ 35-45 s of
    one core's time), in this process, which must run the JIT (``SWARM_KERNELS=jit``); returns
    its path. Written under a temporary name and renamed: concurrent builds never load a torn
    file. ``workdir``: where every temporary file goes (pycc's, the C compiler's), for a caller
    that deletes it even if this process is killed; it must be on the module's file system."""
    if active_mode() != "jit":
        raise KernelError(
            "build the AOT kernels in a process that runs the JIT (SWARM_KERNELS=jit)"
        )
    import importlib
    import tempfile

    from numba.pycc import CC

    for name in KERNEL_MODULES:
        importlib.import_module(f"swarm.{name}")
    final = module_path()
    final.parent.mkdir(parents=True, exist_ok=True)
    name = module_name()
    if workdir is not None:
        workdir.mkdir(exist_ok=True)
        tempfile.tempdir = os.environ["TMPDIR"] = str(workdir)
    with tempfile.TemporaryDirectory(dir=workdir or final.parent, prefix=".build-") as tmp:
        cc = CC(name)
        cc.output_dir = tmp
        cc.verbose = verbose
        if not _exports:
            raise KernelError("no kernel registered an export signature")
        for sym, (mod, func, sig) in sorted(_exports.items()):
            dispatcher = getattr(sys.modules[mod], func)
            cc.export(sym, sig)(dispatcher.py_func)
        cc.compile()
        (built,) = Path(tmp).glob(name + ".*")
        os.replace(built, final)
    return final


def exported() -> dict[str, tuple[str, str, str]]:
    """symbol -> (module, function, signature) of every kernel compiled ahead of time (the
    kernel modules must be imported)."""
    return dict(_exports)


def _build_command(workdir: Path) -> list[str]:
    """The command that builds the module, its temporary files in ``workdir`` (tests replace
    it)."""
    return [sys.executable, "-m", "swarm.runtime.jit", str(workdir)]


# A Python exception's first line, as a traceback ends: "RuntimeError: ...", "a.b.CompileError".
_EXCEPTION = re.compile(r"[A-Za-z_][\w.]*(Error|Exception|Exit|Interrupt)\b(:.*)?")


def _cause(log: str) -> str:
    """One line naming why a build failed: the compiler's last error line (gcc, clang, ld),
    else the exception that ended the build (its first line: numba's messages go on with
    advice), else the log's last line."""
    lines = [line.strip() for line in log.splitlines() if line.strip()]
    if not lines:
        return "no output"
    errors = [line for line in lines if re.search(r"\berror\b:", line)]
    exceptions = [line for line in lines if _EXCEPTION.fullmatch(line)]
    if errors:
        cause = re.sub(r"^\S*/", "", errors[-1])  # the compiler's path to the source: noise
    else:
        cause = exceptions[-1] if exceptions else lines[-1]
        cause = re.sub(r"(?<=\.)\s+[^.]*:$", "", cause)  # "... present. If using conda try:"
    return cause if len(cause) <= 300 else cause[:297] + "..."


class _Ticker:
    """Progress of a build on ``stream``: on a terminal, an elapsed-seconds counter rewritten
    in place; otherwise (a log, a pipe) nothing until :meth:`done` prints one plain line."""

    def __init__(self, stream: TextIO) -> None:
        self.stream, self.t0, self.shown = stream, time.monotonic(), False
        try:
            self.tty = stream.isatty()
        except (AttributeError, ValueError):
            self.tty = False

    def elapsed(self) -> float:
        return time.monotonic() - self.t0

    def tick(self) -> None:
        if self.tty:
            spin = "|/-\\"[int(self.elapsed() * 4) % 4]
            self.stream.write(f"\rswarm: compiling the kernels {spin} {self.elapsed():.0f} s")
            self.stream.flush()
            self.shown = True

    def done(self, ok: bool) -> None:
        if self.shown:
            self.stream.write("\r\x1b[K")
        if ok:
            self.stream.write(f"swarm: kernels compiled in {self.elapsed():.1f} s\n")
        self.stream.flush()


def _remember(marker: Path, cause: str, log: str) -> bool:
    """Write the marker of a failed build; False if it cannot be written."""
    try:
        marker.parent.mkdir(parents=True, exist_ok=True)
        tmp = marker.with_name(f".{marker.name}.{os.getpid()}")
        tail = "\n".join(log.splitlines()[-200:])
        tmp.write_text(f"{cause}\n\n{tail}\n")
        os.replace(tmp, marker)
        return True
    except OSError:
        return False


def _stop(proc) -> None:
    """End a build process: SIGINT first, so that it deletes its temporary directory."""
    import signal
    import subprocess

    proc.send_signal(signal.SIGINT)
    try:
        proc.wait(timeout=5.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()


def build_in_subprocess(
    directory: Path | None = None, timeout_s: float = 1800.0, stream: TextIO | None = None
) -> Path:
    """:func:`build` in a fresh interpreter that runs the JIT (this one may run the AOT
    module already); returns the module's path. Always builds, even after a remembered
    failure; a failure is remembered (:func:`marker_path`), a success clears it. Progress goes
    to ``stream`` (default stderr). Raises :class:`KernelError` with a one-line message."""
    import shutil
    import subprocess
    import tempfile

    stream = stream or sys.stderr
    marker = marker_path(directory)
    env = dict(os.environ, SWARM_KERNELS="jit")
    if directory is not None:
        env["SWARM_KERNELS_DIR"] = str(directory)
    target = marker.with_name(module_path().name)
    stream.write(f"swarm: compiling the kernels ahead of time into {target} (~1 min)\n")
    stream.flush()
    ticker = _Ticker(stream)
    # Deleted here whatever happens to the build: a killed build leaves no .o files behind.
    workdir = target.with_name(f".build-{os.getpid()}-{time.monotonic_ns()}")
    with (
        tempfile.TemporaryFile("w+") as out,
        tempfile.TemporaryFile("w+") as err,
        contextlib.ExitStack() as cleanup,
    ):
        cleanup.callback(shutil.rmtree, workdir, ignore_errors=True)
        try:
            proc = subprocess.Popen(
                _build_command(workdir), env=env, stdin=subprocess.DEVNULL, stdout=out, stderr=err,
                text=True,
            )  # fmt: skip
        except OSError as exc:
            raise KernelError(f"building the AOT kernels failed: {exc}") from exc
        failure = None
        try:
            while proc.poll() is None:
                ticker.tick()
                try:
                    proc.wait(timeout=0.25)
                except subprocess.TimeoutExpired:
                    if ticker.elapsed() > timeout_s:
                        _stop(proc)
                        failure = f"took over {timeout_s:.0f} s"
        except BaseException:  # Ctrl-C: no build survives, nothing is remembered
            _stop(proc)
            ticker.done(ok=False)
            raise
        out.seek(0)
        err.seek(0)
        stdout, log = out.read(), err.read()
    if failure is None and proc.returncode != 0:
        failure = _cause(log or stdout)
    built = Path(stdout.strip().splitlines()[-1]) if stdout.strip() else None
    if failure is None and (built is None or not built.exists()):
        failure = f"the build printed no module path ({stdout.strip()[-200:]!r})"
    ticker.done(ok=failure is None)
    if failure is not None:
        where = f" (log: {marker})" if _remember(marker, failure, log + stdout) else ""
        raise KernelError(f"building the AOT kernels failed: {failure}{where}")
    marker.unlink(missing_ok=True)
    return built  # type: ignore[return-value]


def ensure_built(announce: Callable[[str], None] | None = None) -> Path | None:
    """The AOT module, built now if it is missing (``swarm up`` and ``swarm sim`` call this
    before any kernel is imported); None when the JIT is to be used: ``SWARM_KERNELS=jit``, or
    under ``auto`` a build that failed, now or before (remembered: not retried until its
    inputs change), which ``announce`` is told in one line. Under ``aot`` either failure
    raises :class:`KernelError`."""
    say = announce or (lambda text: print(text, file=sys.stderr, flush=True))
    chosen = mode()
    if chosen == "jit":
        return None
    path = module_path()
    if path.exists():
        return path
    cause = failed_build()
    if cause is not None:
        if chosen == "aot":
            raise KernelError(
                f"SWARM_KERNELS=aot but the kernels failed to build: {cause} (log: "
                f"{marker_path()}); fix that, then run `swarm kernels build`"
            )
        say(
            f"swarm: running numba's JIT: the kernels failed to compile ahead of time "
            f"({cause}); retry with `swarm kernels build`"
        )
        return None
    try:
        return build_in_subprocess()
    except KernelError as exc:
        if chosen == "aot":
            raise
        say(
            f"swarm: warning: {exc}; running numba's JIT instead (retry with `swarm kernels build`)"
        )
        return None


# python -m swarm.runtime.jit [WORKDIR]: build into SWARM_KERNELS_DIR, print the path.
if __name__ == "__main__":
    # Through the importable module: the kernel modules register their exports there, not in
    # this __main__.
    from swarm.runtime import jit as _jit

    print(_jit.build(workdir=Path(sys.argv[1]) if len(sys.argv) > 1 else None))
