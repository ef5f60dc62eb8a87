"""The CPU wake-up latency request: its bytes, its lifetime, its errors, the real device."""

from __future__ import annotations

import json
import logging
import os
import struct
import subprocess
import sys
import time

import pytest

from swarm.cli import parse_args
from swarm.runtime.cpu_latency import DEVICE, MAX_US, check_us, cpu_latency_request, current_us


def _open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


def test_request_writes_a_native_s32_and_closes_the_file_on_exit(tmp_path):
    dev = tmp_path / "cpu_dma_latency"
    dev.write_bytes(b"")
    before = _open_fds()
    with cpu_latency_request(7, device=dev) as held:
        assert held is True
        assert len(_open_fds() - before) == 1  # the request lives as long as the open file
    assert dev.read_bytes() == (7).to_bytes(4, sys.byteorder, signed=True)
    assert _open_fds() - before == set()


def test_no_request_opens_nothing(tmp_path, caplog):
    before = _open_fds()
    with caplog.at_level(logging.WARNING), cpu_latency_request(None, device=tmp_path) as held:
        assert held is False and _open_fds() == before
    assert caplog.records == []


def test_an_unopenable_device_is_a_warning_naming_it_and_the_run_goes_on(tmp_path, caplog):
    missing = tmp_path / "no" / "device"
    with caplog.at_level(logging.WARNING), cpu_latency_request(0, device=missing) as held:
        assert held is False
    (rec,) = caplog.records
    text = rec.getMessage()
    assert "--cpu-latency-us 0 not applied" in text and str(missing) in text
    assert "No such file" in text


@pytest.mark.parametrize("bad", [-1, MAX_US + 1, 1.5, "0", True, None])
def test_check_names_the_field_and_the_range(bad):
    with pytest.raises(ValueError) as exc:
        check_us(bad)
    assert f"--cpu-latency-us must be an integer in [0, {MAX_US}] microseconds" in str(exc.value)


@pytest.mark.parametrize("good", [0, 1, MAX_US])
def test_check_accepts_the_range_ends(good):
    assert check_us(good) == good


def test_the_real_device_holds_the_limit_only_while_the_request_is_open(caplog):
    """On Linux as root (CI here) the kernel's limit reads back as requested while held and
    as before once released; without write access the warning path is taken."""
    if os.geteuid() == 0 and DEVICE.exists():
        before = current_us()
        with cpu_latency_request(3) as held:
            assert held is True
            assert current_us() == min(3, before)
        assert current_us() == before
    else:
        with caplog.at_level(logging.WARNING), cpu_latency_request(3) as held:
            assert held is False
        assert "not applied" in caplog.text


def test_current_us_reads_a_native_s32(tmp_path):
    f = tmp_path / "dev"
    f.write_bytes(struct.pack("=i", 123))
    assert current_us(f) == 123


def test_cli_option_and_environment_default(monkeypatch):
    for cmd in (["plant"], ["agent"], ["up"]):
        assert parse_args([*cmd, "--cpu-latency-us", "0"]).cpu_latency_us == 0
        assert parse_args(cmd).cpu_latency_us is None
    monkeypatch.setenv("SWARM_CPU_LATENCY_US", "50")
    assert parse_args(["plant"]).cpu_latency_us == 50


@pytest.mark.parametrize(
    "argv, env",
    [(["--cpu-latency-us", "-1"], {}), (["--cpu-latency-us", "2000000001"], {}),
     ([], {"SWARM_CPU_LATENCY_US": "fast"})],
)  # fmt: skip
def test_cli_rejects_a_bad_value_with_the_range(argv, env):
    out = subprocess.run(
        [sys.executable, "-m", "swarm.cli", "plant", *argv],
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, **env},
    )
    assert out.returncode == 2
    assert "--cpu-latency-us" in out.stderr and "[0, 2000000000]" in out.stderr


@pytest.mark.zenoh
def test_swarm_up_holds_the_request_for_its_run_and_releases_it(tmp_path):
    """`swarm up --cpu-latency-us 0`: as root the machine's limit reads 0 while the swarm flies
    and what it was once it is done; without the permission the run completes with a warning."""
    from conftest import start

    root = os.geteuid() == 0 and DEVICE.exists()
    before = current_us() if root else None
    out = tmp_path / "up.json"
    proc = start("up", "paper", "--no-record", "--cpu-latency-us", "0", "--json", str(out))
    seen = set()
    while proc.poll() is None and root:
        seen.add(current_us())
        time.sleep(0.02)
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    assert len(json.loads(out.read_text())["uavs"]) == 3
    if root:
        assert 0 in seen and "idle cores wake within 0 us" in err
        assert current_us() == before
    else:
        assert "--cpu-latency-us 0 not applied" in err
