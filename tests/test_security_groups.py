"""Group roles (``uavs-i-j``): one certificate for an agent process that flies UAVs i..j.

``swarm up --uavs-per-agent M`` (secure, the default) issues one per agent process; the router
lets it put on exactly its UAVs' keys and hands it exactly their measurements.
"""

from __future__ import annotations

import contextlib
import json
import queue
import re
import tempfile
import time
from pathlib import Path

import pytest
from conftest import start, stop
from test_security_bus import _bus, _line

from swarm import config, sim
from swarm.cli import ZENOH_RUNTIMES
from swarm.cli import main as swarm_main
from swarm.processes.launcher import free_port
from swarm.security.credentials import init_credentials
from swarm.security.policy import access_control
from swarm.security.roles import CredentialError, uav_range_of_role

pytestmark = [pytest.mark.security]

RUN = "groups"


def _k(suffix: str) -> str:
    return f"swarm/{RUN}/{suffix}"


def test_group_role_names():
    assert uav_range_of_role("uavs-3-5") == (3, 5)
    assert uav_range_of_role("uavs-7-7") == (7, 7)
    for other in ("uavs-5-3", "uavs-0-2", "uav-3", "uavs-3", "uavs-3-5x", "plant"):
        assert uav_range_of_role(other) is None, other


def test_a_group_policy_names_exactly_its_uavs_keys():
    acl = access_control("r", [], {"uavs-3-4": [3, 4]})
    rules = {r["id"]: r for r in acl["rules"]}
    # Written out by hand from the policy table: uav-k's rights for k = 3 and 4.
    assert rules["uavs-3-4-put-in"]["key_exprs"] == [
        "swarm/r/uav/3/command", "swarm/r/uav/3/state", "swarm/r/uav/3/trace",
        "swarm/r/uav/4/command", "swarm/r/uav/4/state", "swarm/r/uav/4/trace",
        "swarm/r/faults",
    ]  # fmt: skip
    assert rules["uavs-3-4-token-in"]["key_exprs"] == ["swarm/r/alive/uav/3", "swarm/r/alive/uav/4"]
    measurements = ["swarm/r/uav/3/measurement", "swarm/r/uav/4/measurement"]
    assert rules["uavs-3-4-sub-in"]["key_exprs"] == measurements
    assert rules["uavs-3-4-put-out"]["key_exprs"] == measurements
    assert rules["uavs-3-4-put-out"]["flows"] == ["egress"]
    (policy,) = [p for p in acl["policies"] if p["id"] == "uavs-3-4"]
    assert policy["subjects"] == ["uavs-3-4"]
    assert not any(re.match(r"uav-\d", r) for r in rules)  # no single UAV roles asked for
    assert {"id": "uavs-3-4", "cert_common_names": ["uavs-3-4"]} in acl["subjects"]


def test_a_group_outside_the_fleet_is_refused(tmp_path):
    with pytest.raises(CredentialError, match=r"groups: got UAVs 3\.\.5; allowed"):
        init_credentials(tmp_path / "c", 4, groups=[(3, 5)])
    with pytest.raises(CredentialError, match="groups"):
        init_credentials(tmp_path / "d", 4, groups=[(2, 1)])


def test_a_set_with_groups_has_their_roles_only(tmp_path):
    cs = init_credentials(tmp_path / "c", 5, groups=[(1, 2), (3, 5)], uav_roles=False)
    assert cs.roles == ("router", "plant", "recorder", "viewer", "uavs-1-2", "uavs-3-5")
    assert sorted(p.name for p in cs.root.iterdir() if p.is_dir()) == sorted(cs.roles)


@pytest.fixture(scope="module")
def group_creds(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("groups") / "set"
    init_credentials(root, 4, groups=[(1, 2), (3, 4)], uav_roles=False)
    return root


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        (["--role", "leader", "--uavs", "3"], "--uavs: got 3; --credentials-role uavs-1-2 flies"),
        (["--role", "follower", "--uavs", "2"], "the leader is UAV 1"),
        (["--role", "leader", "--uavs", "2", "--id", "2"], "--id 2 does not match"),
    ],
)
def test_an_agent_with_a_group_role_that_does_not_fit_is_refused(
    group_creds, capsys, monkeypatch, argv, needle
):
    monkeypatch.setenv("ZENOH_RUNTIME", ZENOH_RUNTIMES["agent"])  # main sets it otherwise
    code = swarm_main(
        ["agent", *argv, "--credentials", str(group_creds), "--credentials-role", "uavs-1-2"]
    )
    err = capsys.readouterr().err
    assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, err


# (publisher's role, key suffix, delivered?): a group's keys are its UAVs', no one else's.
PUTS = [
    ("uavs-1-2", "uav/1/command", True),
    ("uavs-1-2", "uav/2/command", True),
    ("uavs-1-2", "uav/2/state", True),
    ("uavs-1-2", "uav/1/trace", True),
    ("uavs-1-2", "uav/3/command", False),
    ("uavs-1-2", "uav/4/state", False),
    ("uavs-1-2", "uav/1/measurement", False),
    ("uavs-1-2", "plant/summary", False),
    ("uavs-3-4", "uav/4/command", True),
    ("uavs-3-4", "uav/2/command", False),
    ("uavs-3-4", "uav/1/state", False),
]


@pytest.mark.zenoh
def test_a_group_role_puts_and_reads_exactly_its_uavs_keys(group_creds, tmp_path):
    endpoint = f"tls/127.0.0.1:{free_port()}"
    router = start("router", "--credentials", str(group_creds), "--listen", endpoint)
    try:
        line = _line(router, "swarm router: listening", 60.0)
        assert line is not None, router.stderr.read() if router.poll() is not None else "silent"
        seen, measured = _exchange(group_creds, endpoint, tmp_path)
    finally:
        stop(router)
    expected = {(_k(s), f"{i}:{r}".encode()) for i, (r, s, ok) in enumerate(PUTS) if ok}
    denied = {(_k(s), f"{i}:{r}".encode()) for i, (r, s, ok) in enumerate(PUTS) if not ok}
    assert expected <= seen, f"allowed puts missing: {sorted(expected - seen)}"
    assert not (seen & denied), f"denied puts delivered: {sorted(seen & denied)}"
    # The plant measured all four UAVs; the group uavs-1-2 hears UAVs 1 and 2 only.
    assert measured == {_k("uav/1/measurement"), _k("uav/2/measurement")}


def _exchange(creds: Path, endpoint: str, conf_dir: Path) -> tuple[set, set]:
    """The PUTS as the recorder sees them, and the measurement keys uavs-1-2 receives."""
    got: queue.SimpleQueue = queue.SimpleQueue()
    measured: queue.SimpleQueue = queue.SimpleQueue()
    roles = ["plant", "uavs-1-2", "uavs-3-4"]
    buses = {r: _bus(creds, r, endpoint, conf_dir) for r in roles}
    with _bus(creds, "recorder", endpoint, conf_dir) as observer, contextlib.ExitStack() as stack:
        observer.subscribe(_k("**"), lambda k, p: got.put((k, p)))
        for b in buses.values():
            stack.enter_context(b)
        for u in (1, 2, 3, 4):  # one each: its rule admits no wildcard subscription
            buses["uavs-1-2"].subscribe(_k(f"uav/{u}/measurement"), lambda k, p: measured.put(k))
        time.sleep(1.0)  # every subscription known to every publisher's router face
        for i, (role, suffix, _) in enumerate(PUTS):
            buses[role].put(_k(suffix), f"{i}:{role}".encode())
        for u in (1, 2, 3, 4):
            buses["plant"].put(_k(f"uav/{u}/measurement"), b"m")
        want = sum(ok for _, _, ok in PUTS) + 4  # the recorder sees the measurements too
        seen: set = set()
        t_end = time.monotonic() + 20.0
        while len(seen) < want and time.monotonic() < t_end:
            with contextlib.suppress(queue.Empty):
                seen.add(got.get(timeout=0.2))
        time.sleep(1.0)  # what was denied would have come with or before the allowed
        while not got.empty():
            seen.add(got.get())
    keys_measured = set()
    while not measured.empty():
        keys_measured.add(measured.get())
    return seen, keys_measured


@pytest.mark.zenoh
def test_up_with_several_uavs_per_agent_is_secure_and_reproduces_sim(tmp_path):
    """5 UAVs in agent processes of 2, 2 and 1 (roles uavs-1-2, uavs-3-4, uavs-5-5): the run is
    the in-process simulation's, and the run's credential set is gone afterwards."""
    before = set(Path(tempfile.gettempdir()).glob("swarm-up-credentials-*"))
    out = tmp_path / "s.json"
    up = start(
        "up", "paper", "--followers", "4", "--uavs-per-agent", "2", "--no-record",
        "--set", "scenario.duration_s=10", "--json", str(out), "--timeout", "240",
    )  # fmt: skip
    _, err = up.communicate(timeout=300)
    assert up.returncode == 0, err[-3000:]
    s = json.loads(out.read_text())
    assert s["secure"] is True and s["command_misses"] == 0
    ref = sim.run(config.load("paper", ["scenario.duration_s=10", "fleet.count=5"]))
    assert [u["id"] for u in s["uavs"]] == [1, 2, 3, 4, 5]
    for u, r in zip(s["uavs"], ref.metrics.uavs, strict=True):
        assert u["rms_error_m"] == pytest.approx(r.rms_error_m, rel=1e-9)
    assert set(Path(tempfile.gettempdir()).glob("swarm-up-credentials-*")) <= before
