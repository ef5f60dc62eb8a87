"""Shared fixtures. Processes started by tests are tracked so that none outlives the suite."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest

from swarm.runtime import jit

# Before any kernel is imported: the suite and every process it starts run the kernels compiled
# ahead of time, as `swarm up` makes them (built once into SWARM_KERNELS_DIR, about a minute).
# Run the suite with SWARM_KERNELS=jit to test numba's JIT everywhere instead.
jit.ensure_built()

from swarm.processes.launcher import free_port, swarm_cmd  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
STARTED: list[subprocess.Popen] = []
# Every process the suite starts inherits this marker, so tests/test_zz_leftovers.py can find
# any survivor (grandchildren of `swarm up` included) by scanning /proc.
SESSION_MARKER = f"swarm-tests-{os.getpid()}-{time.time_ns()}"
os.environ["SWARM_TEST_SESSION"] = SESSION_MARKER


def _own_resource_tracker(d: Path, stat: str) -> bool:
    """multiprocessing's resource tracker of this process (started by the spawn workers of a
    sweep or a Dask cluster): it lives as long as this process does, and ends with it."""
    parent = int(stat.rsplit(")", 1)[1].split()[1])
    return (
        parent == os.getpid()
        and b"multiprocessing.resource_tracker" in (d / "cmdline").read_bytes()
    )


def marked_processes() -> list[int]:
    """Pids (other than this one) whose environment carries this session's marker."""
    needle = f"SWARM_TEST_SESSION={SESSION_MARKER}".encode()
    pids = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit() or int(d.name) == os.getpid():
            continue
        try:
            if needle in (d / "environ").read_bytes().split(b"\0"):
                stat = (d / "stat").read_text()
                if ") Z" in stat:  # zombies hold no resources and are reaped by init
                    continue
                if _own_resource_tracker(d, stat):
                    continue
                pids.append(int(d.name))
        except OSError:
            continue
    return pids


def start(*args: str, prefix: tuple[str, ...] = (), **kw) -> subprocess.Popen:
    """Start ``swarm ARGS`` as a child of the test process (tracked, killed at the end);
    ``prefix``: a command that runs it, e.g. ``("ip", "netns", "exec", NS)``."""
    kw.setdefault("stdout", subprocess.PIPE)
    kw.setdefault("stderr", subprocess.PIPE)
    kw.setdefault("text", True)
    proc = subprocess.Popen([*prefix, *swarm_cmd(*args)], cwd=ROOT, start_new_session=True, **kw)
    STARTED.append(proc)
    return proc


def proc_status_kib(pid: int, field: str = "VmRSS") -> int:
    """A memory field of a process's /proc/<pid>/status [KiB] (VmRSS now, VmHWM its peak)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(f"{field}:"):
            return int(line.split()[1])
    raise AssertionError(f"no {field} for {pid}")


def wait_all(procs, timeout_s: float) -> list[int | None]:
    """Each process's exit code, waiting up to ``timeout_s`` for each (stopped after it)."""
    codes = []
    for p in procs:
        try:
            p.communicate(timeout=timeout_s)
        except Exception:
            stop(p)
        codes.append(p.returncode)
    return codes


def stop(proc: subprocess.Popen, timeout_s: float = 5.0) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()


@pytest.fixture
def router():
    """A ``swarm router`` on a free loopback port; yields its endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    proc = start("router", "--listen", endpoint)
    time.sleep(0.5)
    yield endpoint
    stop(proc)


def pytest_sessionstart(session):
    """Under the JIT (SWARM_KERNELS=jit, or no C compiler) compile the numba kernels once, here,
    into their on-disk cache: on a fresh checkout the processes the tests start would otherwise
    all compile at once and miss real-time ticks. Under AOT these runs take a second."""
    from swarm import config, sim

    for solver in ("dnn", "pdnn", "exact"):
        sim.run(config.load("paper", ["scenario.duration_s=2"]), solver)


def pytest_sessionfinish(session, exitstatus):
    for proc in STARTED:
        if proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
