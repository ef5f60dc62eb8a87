"""The secure Compose deployment (docker-compose.secure.yml) on a real Docker engine.

Credentials are made as the README says, by the image (``docker run -u UID:GID -v
DIR:/credentials IMAGE credentials init /credentials --uavs 3``) or on the host (``swarm
credentials init DIR --uavs 3 --config-root /credentials``), owned by the user the services
run as; every service mounts the CA certificate and its own role's directory, read-only.
Then:

- the paper scenario flies to the end over mutual TLS, through the router's access control:
  3 UAVs converge, the MCAP lands in the recordings folder; meanwhile containers on the
  project's network without credentials, over plain TCP, or with a certificate of another
  CA are refused (and never join);
- the many-hosts recipe: host A (router published, recorder, plant, leader) and host B
  (another compose project on a network of its own, only followers, with only ca.pem and
  its UAVs' directories) fly one swarm across a routed hop over tls/; a stranger with a
  certificate of its own CA, on host B's side, is refused.

The image and the compose helpers are tests/test_docker.py's (the image is built once per
module, cached across modules by docker/build-image.sh). Every wait is bounded; every
project is taken down (``down -v --remove-orphans``) and every extra container removed.
"""

from __future__ import annotations

import os
import secrets
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
import test_docker as td

SECURE_FILES = [
    f"--file={td.ROOT / f}" for f in ("docker-compose.yml", "docker-compose.secure.yml")
]
FOLLOWERS = ("follower-2", "follower-3")
REFUSED = "cannot open a Zenoh session"  # swarm agent's line when the router turns it away
pytestmark = [
    pytest.mark.docker,
    pytest.mark.security,
    pytest.mark.timeout(1800),
    pytest.mark.skipif(td._PROBLEM is not None, reason=td._PROBLEM or ""),
]


@pytest.fixture(scope="module")
def swarm_image() -> str:
    """The project image, as tests/test_docker.py builds it (cached: seconds when built)."""
    env = {**os.environ, "SWARM_IMAGE": td.IMAGE, "SWARM_BASE_IMAGE": td.BASE_IMAGE}
    t0 = time.monotonic()
    td.run(["bash", str(td.ROOT / "docker" / "build-image.sh")], env=env, timeout=1500)
    print(f"\nimage {td.IMAGE} built (or found cached) in {time.monotonic() - t0:.0f} s")
    return td.IMAGE


class SecureProject(td.Project):
    """A compose project of docker-compose.yml + docker-compose.secure.yml."""

    def __init__(self, image: str, recordings: Path, credentials: Path, **env: str):
        super().__init__(image, recordings, SWARM_CREDENTIALS=str(credentials), **env)
        self.compose_cmd = [*td._compose_cmd(), "-p", self.name, *SECURE_FILES]


def make_credentials(path: Path, uavs: int, *hosts: str, owner: tuple[int, int]) -> Path:
    """``swarm credentials init PATH --uavs N --config-root /credentials [--host H ...]``,
    then owned by ``owner`` (the services' uid:gid: the keys are 0600)."""
    cmd = [sys.executable, "-m", "swarm", "credentials", "init", str(path), "--uavs", str(uavs),
           "--config-root", "/credentials", *(a for h in hosts for a in ("--host", h))]  # fmt: skip
    td.run(cmd, timeout=120)
    for p in [path, *path.rglob("*")]:
        os.chown(p, *owner)
    return path


def make_credentials_in_image(image: str, path: Path, uavs: int, owner: tuple[int, int]) -> Path:
    """The README's way without the CLI on the host: ``docker run ... IMAGE credentials init
    /credentials --uavs N``, as ``owner``, into ``path`` (made first, owned by ``owner``)."""
    path.mkdir()
    os.chown(path, *owner)
    td.run(["docker", "run", "--rm", "--user", f"{owner[0]}:{owner[1]}", "-v",
            f"{path}:/credentials", image, "credentials", "init", "/credentials", "--uavs",
            str(uavs)], timeout=120)  # fmt: skip
    return path


def copy_roles(src: Path, dst: Path, roles: list[str]) -> Path:
    """What one host gets: ca.pem and its roles' directories (modes kept), never ca-key.pem."""
    dst.mkdir(mode=0o700)
    shutil.copy2(src / "ca.pem", dst / "ca.pem")
    for role in roles:
        shutil.copytree(src / role, dst / role)
    st = src.stat()
    for p in [dst, *dst.rglob("*")]:
        os.chown(p, st.st_uid, st.st_gid)
    return dst


@pytest.fixture
def secure(swarm_image, tmp_path):
    """Makes SecureProjects; takes each down, and removes the strangers' containers."""
    made: list[SecureProject] = []
    strangers: list[str] = []

    def make(credentials: Path, **env: str) -> SecureProject:
        rec = tmp_path / f"recordings{len(made)}"
        rec.mkdir()
        p = SecureProject(swarm_image, rec, credentials, **env)
        made.append(p)
        return p

    make.strangers = strangers  # type: ignore[attr-defined]
    yield make
    for name in strangers:
        td.run(["docker", "rm", "-f", name], check=False, timeout=60)
    for p in made:
        p.down()


def network_of(container: str) -> str:
    (net,) = td.networks_of(container)
    return net


def start_stranger(
    secure,
    image: str,
    network: str,
    connect: str,
    run_id: str,
    owner: tuple[int, int],
    credentials: Path | None = None,
) -> subprocess.Popen:
    """A follower container on ``network`` dialing ``connect``, as UAV 4 (with
    ``credentials``: that set's uav-4 role, mounted as the services mount theirs); the
    `docker run` in the foreground, so its exit code and output are the agent's."""
    name = f"swarmstranger{secrets.token_hex(4)}"
    secure.strangers.append(name)
    vols, cred_args = [], []
    if credentials is not None:
        vols = ["-v", f"{credentials}/ca.pem:/credentials/ca.pem:ro",
                "-v", f"{credentials}/uav-4:/credentials/uav-4:ro"]  # fmt: skip
        cred_args = ["--credentials", "/credentials", "--credentials-role", "uav-4"]
    cmd = ["docker", "run", "--rm", "--name", name, "--network", network,
           "--user", f"{owner[0]}:{owner[1]}", *vols, image,
           "agent", "--role", "follower", "--id", "4", "--mode", "client",
           "--connect", connect, "--run-id", run_id, "--join-timeout", "20",
           *cred_args]  # fmt: skip
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def refused(proc: subprocess.Popen, what: str, timeout: float = 180) -> str:
    """The stranger's output, after checking that the router turned it away."""
    try:
        out, _ = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        pytest.fail(f"{what}: still running after {timeout:.0f} s")
    assert proc.returncode != 0, f"{what} was let in:\n{out[-2000:]}"
    assert REFUSED in out, f"{what}: not refused by the router:\n{out[-2000:]}"
    return out


def test_secure_paper_scenario(secure, swarm_image, tmp_path):
    t0 = time.monotonic()
    owner = (os.getuid(), os.getgid()) if os.getuid() else (1000, 1000)
    creds = make_credentials_in_image(swarm_image, tmp_path / "credentials", 3, owner)
    stranger_creds = make_credentials(tmp_path / "stranger", 4, owner=owner)
    p = secure(creds, SWARM_MIN_AGENTS="3")
    try:
        p.compose("up", "-d", "--no-build", timeout=600)
        assert p.containers("follower") == [], "the scalable follower is off"
        assert p.containers("zenohd") == [], "the official router is a profile"
        for name in FOLLOWERS:
            assert len(p.containers(name)) == 1, name
        plant = p.containers("plant")[0]
        net = network_of(p.containers("router")[0])

        # Strangers on the swarm's own network, while it flies: no credentials (tls/, no
        # certificate, no CA), plain TCP, and a complete set of another CA.
        runs = {
            "no credentials": start_stranger(
                secure, swarm_image, net, "tls/router:7447", p.name, owner
            ),
            "plain tcp": start_stranger(secure, swarm_image, net, "tcp/router:7447", p.name, owner),
            "another CA": start_stranger(
                secure, swarm_image, net, "tls/router:7447", p.name, owner, stranger_creds
            ),
        }
        for what, proc in runs.items():
            refused(proc, what)

        code = td.wait_exit(plant, timeout=900)
        logs = p.logs("plant")
        assert code == 0, f"the plant exited {code}:\n{logs[-3000:]}"
        summary = td.summary_of(logs)
        print(f"\nsecure paper run, 3 UAVs, in {time.monotonic() - t0:.0f} s (to the plant's exit)")
        uavs = summary["uavs"]
        assert sorted(u["id"] for u in uavs) == [1, 2, 3], summary["joins"]
        assert sorted(td.joined(logs)) == [1, 2, 3], "no stranger joined"
        rms = {u["id"]: u["rms_error_second_half_m"] for u in uavs}
        assert all(v < td.CONVERGED_M for v in rms.values()), f"second-half RMS per UAV: {rms}"
        for service in ("leader", *FOLLOWERS):
            for c in p.containers(service):
                assert td.wait_exit(c, timeout=60) == 0, p.logs(service)[-3000:]

        # Each container holds only the CA certificate and its own role's files.
        for service, role in (("plant", "plant"), ("follower-2", "uav-2")):
            (c,) = p.containers(service)
            user = f"{owner[0]}:{owner[1]}"
            listing = td.run(["docker", "run", "--rm", "--volumes-from", c, "--user", user,
                              "--entrypoint", "find", swarm_image, "/credentials", "-type",
                              "f"]).stdout.split()  # fmt: skip
            assert sorted(listing) == sorted(
                ["/credentials/ca.pem"]
                + [f"/credentials/{role}/{f}" for f in ("cert.pem", "key.pem", "zenoh.json5")]
            ), listing

        p.compose("stop", "--timeout", "20", "recorder")
        assert "RECORDED {" in p.logs("recorder")
        td.check_recording(p, n_uavs=3)
    finally:
        p.down()
    assert p.leftovers() == {"containers": [], "networks": [], "volumes": []}


def test_secure_two_hosts_one_swarm(secure, swarm_image, tmp_path):
    """README "Docker Compose", secure, many hosts: as tests/test_docker.py's
    test_two_hosts_one_swarm, over tls/ with credentials; host B holds only ca.pem and its
    followers' roles. B's containers share no network with A's: the run crosses a routed
    hop (B's bridge, the Docker host, A's port mapping), as between two machines."""
    host_a = td._host_address()
    owner = (os.getuid(), os.getgid()) if os.getuid() else (1000, 1000)
    # The router's certificate names the address host B dials.
    creds_a = make_credentials(tmp_path / "credentials", 3, host_a, owner=owner)
    creds_b = copy_roles(creds_a, tmp_path / "host-b", ["uav-2", "uav-3"])
    assert not (creds_b / "ca-key.pem").exists() and not (creds_b / "plant").exists()
    stranger_creds = make_credentials(tmp_path / "stranger", 4, host_a, owner=owner)
    a = secure(creds_a, SWARM_MIN_AGENTS="3", SWARM_ROUTER_PUBLISH=f"{host_a}:")
    b = None
    try:
        a.compose("up", "-d", "--no-build", "router", "recorder", "plant", "leader", timeout=600)
        for name in FOLLOWERS:
            assert a.containers(name) == [], "host A runs no follower"
        router_ep = td.published(a, "router", 7447)
        assert router_ep.startswith(f"{host_a}:"), router_ep
        b = secure(creds_b, SWARM_CONNECT=f"tls/{router_ep}", SWARM_RUN_ID=a.name)
        b.compose("up", "-d", "--no-build", "--no-deps", *FOLLOWERS, timeout=300)
        followers = [c for name in FOLLOWERS for c in b.containers(name)]
        assert len(followers) == 2 and b.containers("router") == [] and b.containers("plant") == []
        nets_a = td.networks_of(a.containers("router")[0])
        for c in followers:
            assert not td.networks_of(c) & nets_a, "host B shares no network with host A"

        # A stranger on host B's network, with a set of its own CA naming host A's address.
        proc = start_stranger(
            secure, swarm_image, network_of(followers[0]), f"tls/{router_ep}", a.name, owner,
            stranger_creds,
        )  # fmt: skip
        refused(proc, "a stranger on host B")

        plant = a.containers("plant")[0]
        code = td.wait_exit(plant, timeout=900)
        logs = a.logs("plant")
        host_b = "\n".join(b.logs(n)[-1500:] for n in FOLLOWERS)
        assert code == 0, f"the plant exited {code}:\n{logs[-3000:]}\nhost B:\n{host_b}"
        summary = td.summary_of(logs)
        uavs = summary["uavs"]
        assert sorted(u["id"] for u in uavs) == [1, 2, 3], summary["joins"]
        assert sorted(td.joined(logs)) == [1, 2, 3], "no stranger joined"
        rms = {u["id"]: u["rms_error_second_half_m"] for u in uavs}
        assert all(v < td.CONVERGED_M for v in rms.values()), f"second-half RMS per UAV: {rms}"
        for c in followers:  # host B's agents end with the run, as host A's leader
            assert td.wait_exit(c, timeout=60) == 0, host_b
        a.compose("stop", "--timeout", "20", "recorder")
        td.check_recording(a, n_uavs=3)  # host A's recorder saw host B's UAVs
    finally:
        for p in (b, a):
            if p is not None:
                p.down()
    assert a.leftovers() == {"containers": [], "networks": [], "volumes": []}
    assert b is not None and b.leftovers() == {"containers": [], "networks": [], "volumes": []}
