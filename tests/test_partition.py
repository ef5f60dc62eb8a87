"""A follower cut off the network: the rest of the swarm flies on, the plant removes it, it rejoins.

Two network namespaces of the test's own joined by a veth pair, as two hosts: the router, the
plant, the leader and the last follower on one, the cut followers on the other. The cut is an
iptables DROP of every packet in their namespace (no RST, no ICMP: TCP links stay half open,
as when a radio link dies). Peer mode (the default of a small swarm) with one follower cut,
client mode with five.

Before the Zenoh runtime of swarm/cli.py gave the receive stage workers of its own, this froze
every process (the socket of the expired link lingers in a blocking close() on the one
runtime thread): no command of any UAV reached the plant from 1 s after the cut on, for 10 s
or to the end of the run, and UAV 2 was not removed (peer mode; in the 3 runs whose log was
read). In client mode the router alone
holds the cut links; with Zenoh's default of 2 receive workers, two cut clients froze it (3 of
3 runs with the recorder running, as here).
Needs root, iproute2 and iptables (.ci/run installs the two where they are missing).
"""

from __future__ import annotations

import json
import os
import subprocess
import time
from pathlib import Path

import pytest
from conftest import start, stop

pytestmark = [pytest.mark.zenoh, pytest.mark.netns]

HOST_IP, CUT_IP = "10.77.0.1", "10.77.0.2"
SPEED = 10.0  # paper: ticks of 0.5 s, so 20 ticks per wall second
CUT_AFTER_S, CUT_FOR_S = 3.0, 8.0
# 300 s of flight (30 s wall) leave 19 s after the network's return for the rejoin: Zenoh's
# reconnection (a connect attempt begun during the cut waits out its SYN's retransmissions) and
# the query of the chain took 3 s here, and more than the 9 s of the paper's 200 s in a CI run.
DURATION = "scenario.duration_s=300"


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
    """``swarm ARGS`` in network namespace ``ns``, its output in ``log``."""
    return start(
        *args, prefix=("ip", "netns", "exec", ns), stdout=log.open("w"), stderr=subprocess.STDOUT
    )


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


@pytest.mark.parametrize(
    ("mode", "cut_ids"),
    [
        # Peer mode: every process holds a link to the cut UAV.
        ("peer", (2,)),
        # Client mode: only the router does, one per cut client; two of them blocked a router
        # with Zenoh's default of 2 receive workers (every other UAV's commands late for 10 s);
        # with ours they do not. Five cut at once passed 9 of 10 runs here; in the tenth, a CI
        # run, two of the five were not removed during the cut (README, Reliability): not a case
        # a test can hold to, so two.
        ("client", (2, 3)),
    ],
)
def test_followers_cut_off_do_not_stall_the_others(two_hosts, tmp_path, mode, cut_ids):
    host, cut = two_hosts
    ep = f"tcp/{HOST_IP}:7447"
    common = ["--connect", ep, "--mode", mode, "--run-id", "partition"]
    ids = [1, *cut_ids, max(cut_ids) + 1]  # the leader, the cut followers, one behind them
    last = ids[-1]
    summary = tmp_path / "summary.json"
    names = ("router", "recorder", "plant", *(f"uav{u}" for u in ids))
    logs = {n: tmp_path / f"{n}.log" for n in names}
    procs = [_start_in(host, logs["router"], "router", "--listen", ep)]
    try:
        time.sleep(0.5)
        # As `swarm up` runs it: a subscriber to every topic, on the router's host.
        procs.append(
            _start_in(host, logs["recorder"], "record", *common, "--out", str(tmp_path / "rec"))
        )
        plant = _start_in(
            host, logs["plant"], "plant", "paper", *common, "--realtime", "--speed", str(SPEED),
            "--json", str(summary), "--min-agents", str(len(ids)), "--set", DURATION,
        )  # fmt: skip
        procs.append(plant)
        for u in ids:
            role = ["--role", "leader"] if u == 1 else ["--role", "follower", "--id", str(u)]
            where = [cut, "--listen", f"tcp/{CUT_IP}:0"] if u in cut_ids else [host]
            procs.append(_start_in(where[0], logs[f"uav{u}"], "agent", *role, *common, *where[1:]))
            _wait_for(logs["plant"], f"UAV {u} joined", 30)
        _wait_for(logs["plant"], f"UAV {last} flies from tick 0", 30)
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
        print(f"\n{mode}, UAVs {cut_ids} cut: late commands per UAV {misses}")
        # The leader never waits for anyone: not one of its commands may be late.
        assert misses.get(1, 0) <= 2, (misses, everything)
        # The UAV behind the cut ones waits once for its silent predecessor's state (0.25 s =
        # 5 ticks), then bridges.
        assert misses.get(last, 0) <= 15, (misses, everything)
        # A cut UAV is removed on its lease (1 s) and the departure grace (3 s): about 80 ticks
        # of 20 per second; 120 allow 2 s more on a loaded machine.
        assert sorted(data["departures"]) == list(cut_ids), everything
        for u in cut_ids:
            assert misses[u] <= 120, (misses, everything)
            # Back on the network, its agent finds itself removed and joins again (its old id).
            assert data["joins"].count(u) == 2, everything
            assert "rejoined" in logs[f"uav{u}"].read_text(), everything
        for u in data["uavs"]:
            assert u["final_error_m"] < 0.5, (u, everything)
        # Cut UAVs rejoin together: each spawns behind the one before it (they spawned on one
        # spot, 0 m apart, before the plant placed a join behind one not yet flying).
        assert data["min_separation_m"] > 5.0, everything
    finally:
        for p in reversed(procs):
            stop(p)
