"""Loopback subprocess tests of the distributed swarm: plant + agents over a Zenoh router."""

from __future__ import annotations

import json
import signal
import subprocess
import threading
import time

import numpy as np
import pytest
from conftest import start, stop, wait_all

from swarm import config, sim
from swarm.wire import keys
from swarm.wire.transport import Bus

pytestmark = pytest.mark.zenoh


def _summary(proc, timeout_s: float) -> dict:
    out, err = proc.communicate(timeout=timeout_s)
    assert proc.returncode == 0, f"plant failed ({proc.returncode}):\n{err[-3000:]}"
    line = next(ln for ln in out.splitlines() if ln.startswith("SUMMARY "))
    return json.loads(line[len("SUMMARY ") :])


def _agents(endpoint: str, run_id: str, n: int, *extra: str):
    roles = ["leader"] + ["follower"] * (n - 1)
    return [
        start("agent", "--role", r, "--connect", endpoint, "--run-id", run_id, *extra)
        for r in roles
    ]


def test_lockstep_reproduces_in_process_sim(router, tmp_path):
    traj = tmp_path / "traj.npz"
    plant = start(
        "plant", "paper", "--connect", router, "--run-id", "repro", "--trajectory", str(traj)
    )
    agents = _agents(router, "repro", 3)
    summary = _summary(plant, 120)
    assert wait_all(agents, 20.0) == [0, 0, 0]
    ref = sim.run(config.load("paper"))
    got = np.load(traj)
    assert got["uav_ids"].tolist() == [1, 2, 3]
    assert np.abs(got["pose"] - ref.pose[: ref.scenario.ticks]).max() <= 1e-9
    assert summary["command_misses"] == 0
    for u, r in zip(summary["uavs"], ref.metrics.uavs, strict=True):
        assert u["id"] == r.id
        assert u["rms_error_m"] == pytest.approx(r.rms_error_m, rel=1e-9)
        assert u["rms_error_second_half_m"] == pytest.approx(
            r.rms_error_second_half_m, rel=1e-6, abs=1e-12
        )
    assert summary["min_separation_m"] == pytest.approx(ref.metrics.min_separation_m, rel=1e-9)


def test_several_uavs_per_agent_process_reproduce_sim(router, tmp_path):
    """Six UAVs in two agent processes (`--uavs 3`): each still has its own controller and
    chain place; the run is the in-process sim's, and the plant saw six joins."""
    traj = tmp_path / "traj.npz"
    plant = start(
        "plant", "paper", "--set", "fleet.count=6", "--connect", router, "--run-id", "multi",
        "--trajectory", str(traj),
    )  # fmt: skip
    agents = [
        start("agent", "--role", role, "--uavs", "3", "--connect", router, "--run-id", "multi")
        for role in ("leader", "follower")
    ]
    summary = _summary(plant, 120)
    assert wait_all(agents, 20.0) == [0, 0]
    assert sorted(summary["joins"]) == [1, 2, 3, 4, 5, 6]
    ref = sim.run(config.load("paper", ["fleet.count=6"]))
    got = np.load(traj)
    # Join order decides the chain; the leader's process joins UAV 1 first.
    assert got["uav_ids"].tolist() == [1, 2, 3, 4, 5, 6]
    assert np.abs(got["pose"] - ref.pose[: ref.scenario.ticks]).max() <= 1e-9


@pytest.mark.parametrize(
    "bus", [["--insecure", "--mode", "auto"], ["--insecure", "--mode", "client"], []]
)
def test_up_with_ten_followers_converges(tmp_path, bus):
    """Insecure peer mode (auto picks it for 11 processes), insecure client mode (every
    message through the router, auto's pick from 20 processes on) and the default: secure, every
    process a TLS client of the router."""
    out = tmp_path / "up.json"
    proc = start("up", "paper", "--followers", "10", "--no-record", "--json", str(out),
                 "--timeout", "240", *bus)  # fmt: skip
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err[-3000:]
    summary = json.loads(out.read_text())
    assert summary["secure"] is ("--insecure" not in bus)
    assert len(summary["uavs"]) == 11
    for u in summary["uavs"]:
        assert u["rms_error_second_half_m"] < 0.05, u
    assert summary["min_separation_m"] > 10.0


def test_join_and_sigkill_mid_run_relinks(router):
    # Real time at 20x: 300 s of flight in 15 s of wall time, so there is a "mid-run" and, even
    # when the newcomer's process is slow to start on a loaded machine (each wall second is
    # 20 s of flight), a minute and more of flight after it joins to converge.
    run_id = "members"
    plant = start(
        "plant",
        "paper",
        "--set",
        "fleet.count=4",
        "--set",
        "scenario.duration_s=300",
        "--connect",
        router,
        "--run-id",
        run_id,
        "--realtime",
        "--speed",
        "20",
        "--departure-grace",
        "0.3",
    )
    agents = _agents(router, run_id, 4)
    topologies = []
    with Bus(connect=[router]) as bus:
        bus.subscribe(keys.topology_key(run_id), lambda k, p: topologies.append(p))
        time.sleep(4.0)  # ~sim 40-60 s: everyone flying
        # The plant answers for its chain (an agent that heard nothing for a while asks).
        from swarm.wire import messages as msg

        (raw,) = bus.query(keys.topology_key(run_id), b"", timeout_s=2.0)
        asked = msg.decode(msg.Topology, raw, run_id=run_id)
        order = [ln.uav_id for ln in asked.links]
        assert asked.reason == "query" and sorted(order) == [1, 2, 3, 4] and order[0] == 1
        assert [ln.predecessor_id for ln in asked.links] == [0, *order[:-1]]
        victim = agents[2]  # UAV 3 (in the middle) unless joins raced; found from the log below
        victim.send_signal(signal.SIGKILL)
        time.sleep(1.0)
        late = start("agent", "--role", "follower", "--connect", router, "--run-id", run_id)
        summary = _summary(plant, 60)
    codes = wait_all([a for a in agents if a is not victim] + [late], 20.0)
    assert codes == [0, 0, 0, 0], codes
    topos = [msg.decode(msg.Topology, p) for p in topologies]
    departed = [d for t in topos for d in t.departed]
    joined = [j for t in topos for j in t.joined]
    assert summary["departures"] == departed and len(departed) == 1
    gone = departed[0]
    assert gone != 1
    assert 5 in joined
    join_tick = next(t.header.tick for t in topos if 5 in t.joined)
    assert join_tick <= summary["ticks"] - 120, f"the newcomer joined at tick {join_tick}: too late"
    final = {ln.uav_id: ln.predecessor_id for ln in topos[-1].links}
    assert gone not in final
    assert list(final)[-1] == 5  # the newcomer at the tail
    chain = list(final)
    for i, u in enumerate(chain):
        assert final[u] == (chain[i - 1] if i else 0)
    # Everyone still flying converges again (the newcomer joined at sim ~100-150 s).
    by_id = {u["id"]: u for u in summary["uavs"]}
    for u in chain:
        assert by_id[u]["final_error_m"] < 0.5, (by_id[u], f"newcomer joined at tick {join_tick}")


def test_malformed_payloads_are_counted_and_dropped(router):
    run_id = "garbage"
    plant = start(
        "plant", "paper", "--connect", router, "--run-id", run_id, "--set", "scenario.duration_s=60"
    )
    agents = _agents(router, run_id, 3)
    stop_flag = threading.Event()
    sent = {"n": 0}

    def saboteur():
        with Bus(connect=[router]) as bus:
            rng = np.random.default_rng(0)
            topics = [
                keys.command_key(run_id, 1),
                keys.measurement_key(run_id, 1),
                keys.state_key(run_id, 1),
                keys.topology_key(run_id),
                keys.summary_key(run_id),
            ]
            while not stop_flag.is_set():
                for t in topics:
                    bus.put(t, rng.bytes(int(rng.integers(0, 64))))
                    sent["n"] += 1
                bus.query(keys.join_key(run_id), b"\xff\x00garbage", timeout_s=0.2)
                time.sleep(0.005)

    th = threading.Thread(target=saboteur)
    th.start()
    try:
        summary = _summary(plant, 120)
    finally:
        stop_flag.set()
        th.join()
    assert wait_all(agents, 20.0) == [0, 0, 0]
    assert sent["n"] > 100
    dropped = summary["malformed_dropped"]
    assert dropped.get("Command", 0) > 0
    assert summary["ticks"] == 120
    for u in summary["uavs"]:
        assert np.isfinite(u["rms_error_m"])


def test_plant_without_agents_fails_clearly(router):
    plant = start(
        "plant", "paper", "--connect", router, "--run-id", "lonely", "--join-timeout", "1"
    )
    _, err = plant.communicate(timeout=30)
    assert plant.returncode == 3
    assert "only 0 of 3 agents joined" in err


def test_agent_without_plant_fails_clearly(router):
    agent = start(
        "agent",
        "--role",
        "leader",
        "--connect",
        router,
        "--run-id",
        "noplant",
        "--join-timeout",
        "1",
    )
    _, err = agent.communicate(timeout=30)
    assert agent.returncode == 2
    assert "no plant answered" in err


def test_agent_without_router_fails_clearly():
    agent = start("agent", "--connect", "tcp/127.0.0.1:1", "--join-timeout", "1")
    _, err = agent.communicate(timeout=30)
    assert agent.returncode == 2
    assert "cannot open a Zenoh session" in err


def test_agents_rejoin_a_restarted_plant(router):
    """The plant SIGKILLed mid-run and started again (as Docker's restart policy does): its
    ticks start again at 0 and its chain is empty. The agents find their UAVs missing from
    it and join it; the new run completes with every UAV converged. Real time at 20x."""
    run_id = "replant"
    args = ("paper", "--connect", router, "--run-id", run_id, "--realtime", "--speed", "20")
    first = start("plant", *args)
    agents = _agents(router, run_id, 3)
    flying = threading.Event()
    with Bus(connect=[router]) as bus:
        bus.subscribe(keys.measurement_key(run_id, 3), lambda k, p: flying.set() if p else None)
        assert flying.wait(60.0), "the first run did not start"
        time.sleep(1.0)  # ~20 s of flight
        first.kill()
        first.wait(10)
    second = start("plant", *args)
    try:
        summary = _summary(second, 120)
    except subprocess.TimeoutExpired:
        for p in (second, *agents):
            stop(p)
        tails = [p.communicate()[1][-1500:] for p in (second, *agents)]
        pytest.fail("the second run did not end; plant and agents said:\n" + "\n--\n".join(tails))
    codes = wait_all(agents, 20.0)
    assert codes == [0, 0, 0], codes
    assert sorted(summary["joins"]) == [1, 2, 3] and summary["ticks"] == 400
    for u in summary["uavs"]:
        assert u["rms_error_second_half_m"] < 0.05, u
