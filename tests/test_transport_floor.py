"""Smoke test of bench/transport_floor.py: the echo plant and agents over a loopback router."""

from __future__ import annotations

import importlib.util
import math
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest


def _load_bench(name: str):
    """bench/<name>.py as a module, without putting bench/ on sys.path (where its
    distributed.py would shadow Dask's `distributed` in every process spawned later)."""
    path = Path(__file__).resolve().parents[1] / "bench" / f"{name}.py"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses resolve their module by name
    spec.loader.exec_module(module)
    return module


_floor = _load_bench("transport_floor")
run_floor, rust_agent = _floor.run_floor, _floor.rust_agent

pytestmark = pytest.mark.zenoh


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def test_floor_of_two_agents_in_peer_mode():
    t0 = time.monotonic()
    r = run_floor(2, 30, "peer")
    assert time.monotonic() - t0 < 60
    assert r["misses"] == 0 and r["warmup_misses"] == 0
    assert 0 < r["tick_p50_ms"] <= r["tick_p99_ms"] and math.isfinite(r["tick_p99_ms"])
    cpu = r["cpu_ms_per_tick"]
    for k in ("plant", "router", "agent_median", "agent_max", "agents_sum", "total"):
        assert math.isfinite(cpu[k]) and cpu[k] >= 0, (k, cpu[k])
    assert cpu["plant"] > 0 and cpu["agent_median"] > 0
    assert 0 < r["cpu_bound_ms"] == pytest.approx(cpu["total"] / os.cpu_count())
    assert r["plant_cpu_ms_per_tick_self"] > 0
    # Everyone exited on their own (the agents on the plant's "done"), and nobody is left.
    assert r["killed"] == 0 and r["agent_exit_codes"] == [0, 0]
    assert len(r["pids"]) == 4  # router, plant, two agents
    assert [p for p in r["pids"] if _alive(p)] == []


@pytest.mark.timeout(1800)  # the first cargo build of the Rust echo agent: about 4 min
@pytest.mark.skipif(  # as the Docker tests without an engine; .ci/run requires cargo
    shutil.which("cargo") is None, reason="no cargo on PATH: the Rust echo agent cannot be built"
)
def test_floor_of_two_rust_agents_in_client_mode():
    """The Rust echo agent (bench/floor_rs) speaks the Python plant's protocol on Zenoh's own
    crate: every command in, every agent gone on the plant's summary."""
    binary = rust_agent()
    bad = subprocess.run([str(binary), "--uav", "0"], capture_output=True, text=True, timeout=10)
    assert bad.returncode == 2 and '--uav: got "0"; allowed: an integer >= 1' in bad.stderr
    r = run_floor(2, 30, "client", language="rust")
    assert r["agents"] == "rust"
    assert r["misses"] == 0 and r["warmup_misses"] == 0
    assert 0 < r["tick_p50_ms"] <= r["tick_p99_ms"] and math.isfinite(r["tick_p99_ms"])
    assert r["cpu_ms_per_tick"]["agent_median"] > 0
    assert r["killed"] == 0 and r["agent_exit_codes"] == [0, 0]
    assert [p for p in r["pids"] if _alive(p)] == []


def test_floor_refuses_an_unknown_language():
    with pytest.raises(ValueError, match="language: got 'go'; allowed: python, rust"):
        run_floor(2, 30, "peer", language="go")
