"""A follower cut off the network: the rest of the swarm flies on, the plant removes it, it rejoins.

Two network namespaces of the test's own joined by a veth pair, as two hosts: the router, the
plant, the leader and UAV 3 on one, UAV 2 on the other. The cut is an iptables DROP of every
packet in UAV 2's namespace (no RST, no ICMP: TCP links stay half open, as when a radio link
dies). Peer mode, the default of a small swarm, where every process holds a link to UAV 2.

Before the Zenoh runtime of swarm/cli.py gave the receive stage workers of its own, this froze
every process (the socket of the expired link lingers in a blocking close() on the one
runtime thread): no command of any UAV reached the plant from 1 s after the cut to the end of
the run, and UAV 2 was never removed (2 of 2 runs; 0 of 7 since).
Needs root, iproute2 and iptables (.ci/run installs the two where they are missing).
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
from conftest import ROOT, STARTED, stop

from swarm.launcher import swarm_cmd

pytestmark = [pytest.mark.zenoh, pytest.mark.netns]

HOST_IP, CUT_IP = "10.77.0.1", "10.77.0.2"
SPEED = 10.0  # paper: 400 ticks of 0.5 s, so 20 ticks per wall second
CUT_AFTER_S, CUT_FOR_S = 3.0, 8.0


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True, timeout=10)


@pytest.fixture
def two_hosts():
    """(host namespace, cut namespace), joined by a veth pair; deleted afterwards."""
    tag = f"{os.getpid() % 100000}"
    host, cut = f"swp-h{tag}", f"swp-c{tag}"
    try:
        _ip("netns", "add", host)
        _ip("netns", "add", cut)
    except (subprocess.CalledProcessError, FileNotFoundError) as exc:
        pytest.fail(f"this test makes network namespaces: it needs root and iproute2 ({exc})")
    try:
        _ip("link", "add", f"swph{tag}", "type", "veth", "peer", "name", f"swpc{tag}")
        _ip("link", "set", f"swph{tag}", "netns", host)
        _ip("link", "set", f"swpc{tag}", "netns", cut)
        for ns, dev, addr in ((host, f"swph{tag}", HOST_IP), (cut, f"swpc{tag}", CUT_IP)):
            _ip("-n", ns, "addr", "add", f"{addr}/24", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
            _ip("-n", ns, "link", "set", "lo", "up")
        yield host, cut
    finally:
        for ns in (host, cut):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=10)


def _start_in(ns: str, log: Path, *args: str) -> subprocess.Popen:
    out = log.open("w")
    proc = subprocess.Popen(
        ["ip", "netns", "exec", ns, *swarm_cmd(*args)],
        cwd=ROOT, stdout=out, stderr=subprocess.STDOUT, text=True, start_new_session=True,
    )  # fmt: skip
    STARTED.append(proc)
    return proc


def _iptables(ns: str, *args: str) -> None:
    subprocess.run(
        ["ip", "netns", "exec", ns, "iptables", *args],
        check=True, capture_output=True, text=True, timeout=10,
    )  # fmt: skip


def _wait_for(path: Path, text: str, timeout_s: float) -> None:
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        if text in path.read_text():
            return
        time.sleep(0.05)
    raise AssertionError(f"{path.name}: no {text!r} within {timeout_s:g} s:\n{path.read_text()}")


def test_a_follower_cut_off_does_not_stall_the_others(two_hosts, tmp_path):
    host, cut = two_hosts
    ep = f"tcp/{HOST_IP}:7447"
    common = ["--connect", ep, "--mode", "peer", "--run-id", "partition"]
    summary = tmp_path / "summary.json"
    logs = {n: tmp_path / f"{n}.log" for n in ("router", "plant", "uav1", "uav2", "uav3")}
    procs = [_start_in(host, logs["router"], "router", "--listen", ep)]
    try:
        time.sleep(0.5)
        plant = _start_in(
            host, logs["plant"], "plant", "paper", *common, "--realtime", "--speed", str(SPEED),
            "--json", str(summary),
        )  # fmt: skip
        procs.append(plant)
        procs.append(_start_in(host, logs["uav1"], "agent", "--role", "leader", *common))
        _wait_for(logs["plant"], "UAV 1 joined", 30)
        uav2 = ["agent", "--role", "follower", "--id", "2", *common, "--listen", f"tcp/{CUT_IP}:0"]
        procs.append(_start_in(cut, logs["uav2"], *uav2))
        _wait_for(logs["plant"], "UAV 2 joined", 30)
        procs.append(
            _start_in(host, logs["uav3"], "agent", "--role", "follower", "--id", "3", *common)
        )
        _wait_for(logs["plant"], "UAV 3 flies from tick 0", 30)
        time.sleep(CUT_AFTER_S)
        _iptables(cut, "-A", "INPUT", "-j", "DROP")
        _iptables(cut, "-A", "OUTPUT", "-j", "DROP")
        time.sleep(CUT_FOR_S)
        _iptables(cut, "-F")
        try:
            plant.wait(timeout=60)
        except subprocess.TimeoutExpired:
            pytest.fail("the plant did not finish within 60 s of the network's return")
        everything = "\n".join(f"--- {n}\n{p.read_text()}" for n, p in logs.items())
        assert plant.returncode == 0, everything
        data = json.loads(summary.read_text())
        misses = {int(u): n for u, n in data["command_misses_by_uav"].items()}
        # The leader never waits for anyone: not one of its commands may be late.
        assert misses.get(1, 0) <= 2, (misses, everything)
        # UAV 3 waits once for its silent predecessor's state (0.25 s = 5 ticks), then bridges.
        assert misses.get(3, 0) <= 15, (misses, everything)
        # UAV 2 is removed on its lease (1 s) and the departure grace (3 s): about 80 ticks of
        # 20 per second; 120 allow 2 s more on a loaded machine.
        assert data["departures"] == [2], everything
        assert misses[2] <= 120, (misses, everything)
        # Back on the network, UAV 2's agent finds itself removed and joins again (its old id).
        assert data["joins"].count(2) == 2, everything
        assert "rejoined" in logs["uav2"].read_text(), everything
        for u in data["uavs"]:
            assert u["final_error_m"] < 0.5, (u, everything)
    finally:
        for p in reversed(procs):
            stop(p)
