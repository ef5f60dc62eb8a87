"""The secured bus on loopback: a real ``swarm router --credentials`` and real processes.

Who may connect (only holders of a certificate from the set's CA), and what each role's
credentials let through the router's access control (docs/security.md's policy table).
"""

from __future__ import annotations

import contextlib
import json
import queue
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import start, stop

from swarm import config, sim
from swarm.processes.launcher import free_port
from swarm.security.credentials import init_credentials
from swarm.security.roles import write_role_config
from swarm.wire import keys
from swarm.wire import messages as msg
from swarm.wire.examples import example
from swarm.wire.transport import Bus, TransportError

pytestmark = [pytest.mark.security, pytest.mark.zenoh]

REFUSED = "refused this process's credentials"
DURATION_S = 20.0  # 40 lockstep ticks of the paper scenario


@pytest.fixture(scope="module")
def creds(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("secure") / "set"
    init_credentials(root, 3)
    return root


@pytest.fixture(scope="module")
def conf_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("confs")


@pytest.fixture(scope="module")
def secure_router(creds):
    """``swarm router --credentials`` on a free loopback port; yields its tls endpoint."""
    endpoint = f"tls/127.0.0.1:{free_port()}"
    proc = start("router", "--credentials", str(creds), "--listen", endpoint)
    line = _line(proc, "swarm router: listening", 60.0)
    assert line is not None, proc.stderr.read() if proc.poll() is not None else "no output"
    yield endpoint
    stop(proc)


def _line(proc, prefix: str, timeout_s: float) -> str | None:
    """The first stdout line of ``proc`` starting with ``prefix`` (None: none in time)."""
    out: queue.SimpleQueue = queue.SimpleQueue()

    def read() -> None:
        for ln in proc.stdout:
            if ln.startswith(prefix):
                out.put(ln)
                return
        out.put(None)

    threading.Thread(target=read, daemon=True).start()
    try:
        return out.get(timeout=timeout_s)
    except queue.Empty:
        return None


def _bus(creds: Path, role: str, endpoint: str, conf_dir: Path, timeout_s: float = 20.0) -> Bus:
    """A client session holding ``role``'s credentials (one config file per call)."""
    d = conf_dir / f"{role}-{time.monotonic_ns()}"
    d.mkdir()
    return Bus(
        mode="client",
        connect=[endpoint],
        config_file=write_role_config(creds, role, d),
        connect_timeout_s=timeout_s,
    )


# --- who may connect ----------------------------------------------------------------------------


def test_no_credentials_are_refused_with_the_credentials_message(secure_router):
    with pytest.raises(TransportError) as exc, Bus(
        mode="client", connect=[secure_router], connect_timeout_s=2.0
    ):  # fmt: skip
        pass
    assert REFUSED in str(exc.value) and "docs/security.md" in str(exc.value)


def test_a_certificate_from_another_ca_is_refused(secure_router, tmp_path):
    init_credentials(tmp_path / "other", 3)  # the same roles, another CA
    other = _bus(tmp_path / "other", "plant", secure_router, tmp_path, timeout_s=2.0)
    with pytest.raises(TransportError, match=REFUSED), other:
        pass


def test_plain_tcp_to_the_tls_router_is_refused(secure_router):
    tcp = secure_router.replace("tls/", "tcp/")
    bus = Bus(mode="client", connect=[tcp], connect_timeout_s=2.0)
    with pytest.raises(TransportError, match=REFUSED), bus:
        pass


def test_no_router_still_says_no_router():
    endpoint = f"tls/127.0.0.1:{free_port()}"  # nothing listens there
    bus = Bus(mode="client", connect=[endpoint], connect_timeout_s=1.0)
    with pytest.raises(TransportError) as exc, bus:
        pass
    assert REFUSED not in str(exc.value) and "listening there?" in str(exc.value)


def test_agent_with_another_sets_credentials_exits_with_the_message(secure_router, tmp_path):
    init_credentials(tmp_path / "other", 3)
    agent = start(
        "agent", "--credentials", str(tmp_path / "other"), "--id", "2",
        "--connect", secure_router, "--join-timeout", "3",
    )  # fmt: skip
    _, err = agent.communicate(timeout=90)
    assert agent.returncode == 2
    assert REFUSED in err and "Traceback" not in err


def test_the_sets_own_credentials_connect(secure_router, creds, conf_dir):
    with _bus(creds, "viewer", secure_router, conf_dir) as bus:
        assert bus.session.info.zid() is not None


# --- what each role may do ----------------------------------------------------------------------

RUN = "acl"


def _k(suffix: str) -> str:
    return f"swarm/{RUN}/{suffix}"


# (publisher's role, key suffix, delivered?) - the policy table of swarm.security.policy.
PUTS = [
    ("uav-2", "uav/2/command", True),
    ("uav-2", "uav/2/state", True),
    ("uav-2", "uav/2/trace", True),
    ("uav-2", "uav/3/command", False),
    ("uav-2", "uav/3/state", False),
    ("uav-2", "uav/2/measurement", False),
    ("uav-2", "plant/summary", False),
    ("uav-2", "plant/topology", False),
    ("uav-2", "plant/state", False),
    ("uav-3", "uav/3/measurement", False),
    ("plant", "uav/3/measurement", True),
    ("plant", "plant/summary", True),
    ("plant", "uav/3/command", False),
    ("plant", "uav/3/state", False),
    ("recorder", "uav/1/command", False),
    ("recorder", "plant/summary", False),
    ("recorder", "uav/1/measurement", False),
    ("viewer", "uav/1/state", False),
    ("viewer", "plant/state", False),
]


def test_each_role_puts_only_its_own_keys(secure_router, creds, conf_dir):
    got: queue.SimpleQueue = queue.SimpleQueue()
    roles = sorted({r for r, _, _ in PUTS})
    with _bus(creds, "recorder", secure_router, conf_dir) as observer:
        observer.subscribe(_k("**"), lambda k, p: got.put((k, p)))
        buses = {r: _bus(creds, r, secure_router, conf_dir) for r in roles}
        try:
            for b in buses.values():
                b.__enter__()
            time.sleep(1.0)  # every subscription known to every publisher's router face
            for i, (role, suffix, _) in enumerate(PUTS):
                buses[role].put(_k(suffix), f"{i}:{role}".encode())
            expected = {(_k(s), f"{i}:{r}".encode()) for i, (r, s, ok) in enumerate(PUTS) if ok}
            seen: set = set()
            t_end = time.monotonic() + 20.0
            while not expected <= seen and time.monotonic() < t_end:
                with contextlib.suppress(queue.Empty):
                    seen.add(got.get(timeout=0.2))
            time.sleep(1.0)  # what was denied would have come with or before the allowed
            while not got.empty():
                seen.add(got.get())
        finally:
            for b in buses.values():
                b.close()
    assert expected <= seen, f"allowed puts missing: {sorted(expected - seen)}"
    denied = {(_k(s), f"{i}:{r}".encode()) for i, (r, s, ok) in enumerate(PUTS) if not ok}
    assert not (seen & denied), f"denied puts delivered: {sorted(seen & denied)}"


def test_the_recorders_put_never_reaches_the_plant(secure_router, creds, conf_dir):
    got: queue.SimpleQueue = queue.SimpleQueue()
    with (
        _bus(creds, "plant", secure_router, conf_dir) as plant,
        _bus(creds, "recorder", secure_router, conf_dir) as recorder,
        _bus(creds, "uav-1", secure_router, conf_dir) as uav1,
    ):
        plant.subscribe(_k("uav/*/command"), lambda k, p: got.put(p))
        time.sleep(1.0)
        recorder.put(_k("uav/1/command"), b"from the recorder")
        uav1.put(_k("uav/1/command"), b"from uav-1")  # the control: the subscriber works
        received = [got.get(timeout=20.0)]
        time.sleep(1.0)
        while not got.empty():
            received.append(got.get())
    assert b"from uav-1" in received and b"from the recorder" not in received


def test_tokens_and_queryables_of_another_role_are_not_seen(secure_router, creds, conf_dir):
    alive: queue.SimpleQueue = queue.SimpleQueue()
    with (
        _bus(creds, "plant", secure_router, conf_dir) as plant,
        _bus(creds, "uav-2", secure_router, conf_dir) as uav2,
        _bus(creds, "uav-3", secure_router, conf_dir) as uav3,
    ):
        plant.watch_liveliness(_k("alive/**"), lambda k, up: alive.put((k, up)))
        plant.queryable(_k("plant/join"), lambda p: b"plant")
        uav2.queryable(_k("plant/join"), lambda p: b"impostor")  # denied at the router
        uav2.token(_k("alive/uav/3"))  # denied: uav-3's token
        uav2.token(_k("alive/plant"))  # denied: the plant's token
        uav2.token(_k("alive/uav/2"))  # its own
        time.sleep(1.0)
        replies = uav3.query(_k("plant/join"), b"", timeout_s=3.0)
        seen = [alive.get(timeout=20.0)]
        time.sleep(1.0)
        while not alive.empty():
            seen.append(alive.get())
    assert replies == [b"plant"]
    assert {k for k, up in seen if up} == {_k("alive/uav/2")}


# --- a run under attack -------------------------------------------------------------------------


def _flood(bus: Bus, run_id: str, stop_flood: threading.Event, sent: list[int]) -> None:
    """uav-2's credentials pushing valid messages as UAV 3 and as the plant, every tick."""
    summary = msg.encode(example(msg.RunSummary, run_id=run_id, tick=1))
    ticks = round(DURATION_S / 0.5)
    while not stop_flood.is_set():
        for k in range(ticks + 1):
            cmd = example(msg.Command, run_id=run_id, tick=k, uav_id=3)
            state = example(msg.AgentState, run_id=run_id, tick=k, uav_id=3)
            bus.put(keys.command_key(run_id, 3), msg.encode(cmd))
            bus.put(keys.state_key(run_id, 3), msg.encode(state))
            bus.put(keys.summary_key(run_id), summary)
            bus.put(keys.trace_key(run_id, 2), b"intruder")  # allowed: proves it is connected
            sent[0] += 4
        time.sleep(0.05)


def _secure_run(creds, endpoint, conf_dir, tmp_path, run_id: str, intruder: bool):
    """Plant + 3 agents with their credentials, lockstep; (summary, ids, poses, intruder
    trace samples seen by an observer)."""
    traj = tmp_path / f"{run_id}.npz"
    c = ["--credentials", str(creds), "--connect", endpoint, "--run-id", run_id]
    plant = start(
        "plant", "paper", "--set", f"scenario.duration_s={DURATION_S}", *c,
        "--trajectory", str(traj), "--join-timeout", "120",
    )  # fmt: skip
    seen: list[bytes] = []
    stop_flood, sent = threading.Event(), [0]
    with (
        _bus(creds, "recorder", endpoint, conf_dir) as observer,
        _bus(creds, "uav-2", endpoint, conf_dir) as bad,
    ):
        observer.subscribe(keys.trace_key(run_id, 2), lambda k, p: seen.append(p))
        flood = threading.Thread(target=_flood, args=(bad, run_id, stop_flood, sent))
        if intruder:
            flood.start()
        agents = []
        try:
            # One after the other, so that each UAV's id is its chain position.
            for uav in (1, 2, 3):
                role = ["--role", "leader"] if uav == 1 else ["--id", str(uav)]
                agents.append(start("agent", *role, *c, "--join-timeout", "120"))
                assert _line(agents[-1], f"swarm agent: UAV {uav} ", 120.0), f"UAV {uav}"
            out, err = plant.communicate(timeout=180)
            assert plant.returncode == 0, err[-3000:]
            for a in agents:
                a.communicate(timeout=30)
            codes = [a.returncode for a in agents]
        finally:
            stop_flood.set()
            if intruder:
                flood.join(timeout=10)
            for a in agents:
                stop(a)
    assert codes == [0, 0, 0]
    summary = json.loads(next(ln for ln in out.splitlines() if ln.startswith("SUMMARY "))[8:])
    got = np.load(traj)
    return summary, got["uav_ids"], got["pose"], seen, sent[0]


def test_uav2s_credentials_cannot_steer_uav3_or_end_the_run(
    secure_router, creds, conf_dir, tmp_path
):
    clean = _secure_run(creds, secure_router, conf_dir, tmp_path, "clean", intruder=False)
    attacked = _secure_run(creds, secure_router, conf_dir, tmp_path, "attacked", intruder=True)
    s_clean, ids_clean, pose_clean, _, _ = clean
    s, ids, pose, seen, sent = attacked
    assert sent > 1000 and b"intruder" in seen  # the intruder was connected and flooding
    assert ids.tolist() == ids_clean.tolist() == [1, 2, 3]
    # UAV 3 (and every UAV) flew exactly as without the intruder: bit for bit.
    assert np.array_equal(pose[:, 2], pose_clean[:, 2])
    assert np.array_equal(pose, pose_clean)
    # and as the in-process simulation does (an independent reference)
    ref = sim.run(config.load("paper", [f"scenario.duration_s={DURATION_S}"]))
    assert np.abs(pose - ref.pose[: ref.scenario.ticks]).max() <= 1e-9
    # The forged RunSummary ended no follower: every tick flown, every command in time.
    assert s["ticks"] == s_clean["ticks"] == ref.scenario.ticks
    assert s["command_misses"] == 0
    assert s["commands_rejected"] == 0 and not s["malformed_dropped"]


def test_up_secure_runs_and_cleans_up(tmp_path):
    import tempfile

    before = set(Path(tempfile.gettempdir()).glob("swarm-up-credentials-*"))
    up = start(
        "up", "paper", "--secure", "--set", "scenario.duration_s=10", "--no-record",
        "--json", str(tmp_path / "s.json"),
    )  # fmt: skip
    _, err = up.communicate(timeout=300)
    assert up.returncode == 0, err[-3000:]
    s = json.loads((tmp_path / "s.json").read_text())
    ref = sim.run(config.load("paper", ["scenario.duration_s=10"]))
    assert s["secure"] is True and s["command_misses"] == 0
    for u, r in zip(s["uavs"], ref.metrics.uavs, strict=True):
        assert u["rms_error_m"] == pytest.approx(r.rms_error_m, rel=1e-9)
    assert set(Path(tempfile.gettempdir()).glob("swarm-up-credentials-*")) <= before
