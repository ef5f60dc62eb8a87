"""The Docker Compose deployment on a real Docker engine.

Builds the image from the locally made base (docker/build-image.sh: Debian packages via
debootstrap, wheels downloaded on the host; both cached), then runs compose projects
with the test override (the router is the project's image running `swarm router`, as no
registry serves eclipse/zenoh here):

- the paper scenario with `--scale follower=3` runs to completion, the plant's summary
  shows 4 converged UAVs, the MCAP lands in the bound recordings folder, readable by the
  invoking user, and `down` leaves no container, network or volume behind;
- scaling a running swarm up adds followers at the tail, a crashed follower is restarted
  by its policy and rejoins, scaling down removes followers and the chain re-links.

Every project has a unique name and is always taken down (`down -v --remove-orphans`).
Skipped only where no Docker engine answers.
"""

from __future__ import annotations

import json
import os
import re
import secrets
import shutil
import subprocess
import time
import urllib.request
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
COMPOSE_FILES = [f"--file={ROOT / f}" for f in ("docker-compose.yml", "docker-compose.test.yml")]
IMAGE = os.environ.get("SWARM_TEST_IMAGE", "swarm:test")
BASE_IMAGE = os.environ.get("SWARM_BASE_IMAGE", "swarm-base:test")
CONVERGED_M = 0.05  # second-half RMS tracking error of a converged UAV
RELINKED_M = 0.1  # final tracking error of a follower that re-linked and converged
CLOSING_M = 2.0  # ... or one still converging at the end of the run


def _engine_problem() -> str | None:
    """Why no Docker engine can be used here, or None if one answers."""
    if shutil.which("docker") is None:
        return "no `docker` client on PATH"
    try:
        out = subprocess.run(
            ["docker", "info", "--format", "{{.ServerVersion}}"],
            capture_output=True, text=True, timeout=30,
        )  # fmt: skip
    except subprocess.TimeoutExpired:
        return "`docker info` did not answer within 30 s"
    if out.returncode != 0 or not out.stdout.strip():
        return f"no Docker engine answers (`docker info`: {out.stderr.strip()[:200]})"
    return None


_PROBLEM = _engine_problem()
pytestmark = [
    pytest.mark.docker,
    pytest.mark.timeout(1800),
    pytest.mark.skipif(_PROBLEM is not None, reason=_PROBLEM or ""),
]


def _compose_cmd() -> list[str]:
    """docker-compose (v1, Debian's package here) or the `docker compose` plugin."""
    if shutil.which("docker-compose"):
        return ["docker-compose"]
    if subprocess.run(["docker", "compose", "version"], capture_output=True).returncode == 0:
        return ["docker", "compose"]
    pytest.fail("a Docker engine answers but neither docker-compose nor `docker compose` exists")


def run(cmd: list[str], *, env=None, timeout: float = 300, check: bool = True):
    out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    if check and out.returncode != 0:
        tail = f"{out.stdout[-3000:]}\n{out.stderr[-3000:]}"
        pytest.fail(f"`{' '.join(cmd)}` exited {out.returncode}:\n{tail}")
    return out


def inspect(name: str, kind: str = "container") -> dict:
    """``docker inspect`` of one container (or, with ``kind``, network, image, volume)."""
    return json.loads(run(["docker", "inspect", "--type", kind, name]).stdout)[0]


@pytest.fixture(scope="module")
def image() -> str:
    """The project image, built from the local base by docker/build-image.sh."""
    env = {**os.environ, "SWARM_IMAGE": IMAGE, "SWARM_BASE_IMAGE": BASE_IMAGE}
    t0 = time.monotonic()
    run(["bash", str(ROOT / "docker" / "build-image.sh")], env=env, timeout=1500)
    print(f"\nimage {IMAGE} built (or found cached) in {time.monotonic() - t0:.0f} s")
    return IMAGE


def test_image_builds_from_the_local_base(image):
    img, base = inspect(image, kind="image"), inspect(BASE_IMAGE, kind="image")
    # The image's bottom layer is the debootstrapped base's.
    assert img["RootFS"]["Layers"][0] == base["RootFS"]["Layers"][0]
    assert img["Config"]["User"] == "1000:1000", "the image runs as a non-root user"
    assert img["Config"]["Entrypoint"] == ["swarm"]
    # The CLI works in the image, as the non-root user, for every process kind.
    for cmd in ("router", "plant", "agent", "record"):
        run(["docker", "run", "--rm", image, cmd, "--help"], timeout=120)
    out = run(["docker", "run", "--rm", "--entrypoint", "sh", image, "-c",
               "id -u; python -V; test -w \"$NUMBA_CACHE_DIR\" && echo writable; "
               "swarm kernels status | tail -n 1"])  # fmt: skip
    uid, version, writable, kernels = out.stdout.split("\n")[:4]
    assert uid == "1000"
    assert version.startswith("Python 3.11")
    assert writable == "writable", "numba's cache dir must be writable by the non-root user"
    # The local base has a C compiler: the image's processes run the AOT kernels, no numba.
    assert kernels == "this install runs: aot", out.stdout


class Project:
    """One compose project with a unique name, its recordings in a temp dir."""

    def __init__(self, image: str, recordings: Path, **env: str):
        self.name = f"swarmtest{secrets.token_hex(4)}"
        self.recordings = recordings
        # The recorder runs as the invoking user; as root, as the image's user instead
        # (so that "readable by the invoking user" is not vacuous), owning the folder.
        self.uid, self.gid = (os.getuid(), os.getgid()) if os.getuid() else (1000, 1000)
        os.chown(recordings, self.uid, self.gid)
        self.env = {
            **{k: v for k, v in os.environ.items() if not k.startswith(("SWARM_", "COMPOSE_"))},
            "SWARM_IMAGE": image,
            "SWARM_BASE_IMAGE": BASE_IMAGE,
            "SWARM_RUN_ID": self.name,
            "SWARM_RECORDINGS": str(recordings),
            "SWARM_ROUTER_PUBLISH": "127.0.0.1:",  # an ephemeral host port: runs in parallel
            "SWARM_UID": str(self.uid),
            "SWARM_GID": str(self.gid),
            **env,
        }
        self.compose_cmd = [*_compose_cmd(), "-p", self.name, *COMPOSE_FILES]

    def compose(self, *args: str, timeout: float = 300, check: bool = True):
        return run([*self.compose_cmd, *args], env=self.env, timeout=timeout, check=check)

    def containers(self, service: str | None = None, all_: bool = True) -> list[str]:
        label = f"label=com.docker.compose.project={self.name}"
        cmd = ["docker", "ps", "-q", "--no-trunc", "--filter", label]
        if all_:
            cmd.append("-a")
        if service:
            cmd += ["--filter", f"label=com.docker.compose.service={service}"]
        return run(cmd).stdout.split()

    def logs(self, service: str) -> str:
        return self.compose("logs", "--no-color", service).stdout

    def leftovers(self) -> dict[str, list[str]]:
        label = f"label=com.docker.compose.project={self.name}"
        return {
            "containers": run(["docker", "ps", "-aq", "--filter", label]).stdout.split(),
            "networks": run(["docker", "network", "ls", "-q", "--filter", label]).stdout.split(),
            "volumes": run(["docker", "volume", "ls", "-q", "--filter", label]).stdout.split(),
        }

    def down(self) -> None:
        self.compose("down", "-v", "--remove-orphans", "--timeout", "20", timeout=300, check=False)


@pytest.fixture
def project(image, tmp_path):
    made: list[Project] = []

    def make(**env: str) -> Project:
        rec = tmp_path / f"recordings{len(made)}"
        rec.mkdir()
        p = Project(image, rec, **env)
        made.append(p)
        return p

    yield make
    for p in made:
        p.down()


def wait_until(predicate, timeout: float, what: str, interval: float = 1.0):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval)
    pytest.fail(f"timed out after {timeout:.0f} s waiting for {what}")


def wait_exit(container: str, timeout: float) -> int:
    cmd = ["timeout", str(int(timeout)), "docker", "wait", container]
    out = run(cmd, timeout=timeout + 30, check=False)
    if out.returncode != 0:
        pytest.fail(f"container {container[:12]} still running after {timeout:.0f} s")
    return int(out.stdout.strip())


def summary_of(plant_logs: str) -> dict:
    lines = [ln for ln in plant_logs.splitlines() if "SUMMARY {" in ln]
    assert lines, f"the plant printed no SUMMARY line:\n{plant_logs[-3000:]}"
    return json.loads(lines[-1].split("SUMMARY ", 1)[1])


def joined(plant_logs: str) -> list[int]:
    return [int(m) for m in re.findall(r"UAV (\d+) joined as", plant_logs)]


def departed(plant_logs: str) -> list[int]:
    return [int(m) for m in re.findall(r"UAV (\d+) departed", plant_logs)]


def check_recording(p: Project, n_uavs: int) -> Path:
    """The run's MCAP is in the bound folder, the invoking user's, and holds the run."""
    from mcap.reader import make_reader

    path = p.recordings / f"{p.name}.mcap"
    assert path.is_file(), f"no {path.name} in {sorted(x.name for x in p.recordings.iterdir())}"
    st = path.stat()
    assert (st.st_uid, st.st_gid) == (p.uid, p.gid), "the recording belongs to the invoking user"
    assert os.access(path, os.R_OK)
    with path.open("rb") as f:
        topics = {ch.topic for _, ch, _ in make_reader(f).iter_messages(log_time_order=False)}
    measured = {t for t in topics if re.fullmatch(r"/uav/\d+/measurement", t)}
    assert len(measured) == n_uavs, f"every UAV is in the recording: {sorted(topics)}"
    assert "/plant/summary" in topics
    return path


def published(p: Project, service: str, port: int) -> str:
    """host:port that `service`'s container `port` is published on (ephemeral here)."""
    return p.compose("port", service, str(port)).stdout.strip()


def established_to(container: str, port: int) -> bool:
    """Whether the container holds an established TCP connection to `port`."""
    src = (
        "import sys; rows = [r.split() for r in open('/proc/net/tcp').readlines()[1:]]; "
        f"sys.exit(0 if any(r[2].endswith(':{port:04X}') and r[3] == '01' for r in rows) else 1)"
    )
    return run(["docker", "exec", container, "python", "-c", src], check=False).returncode == 0


def test_paper_scenario_with_three_followers(project):
    # With the viewer profile, the recorder streaming to it; its ports ephemeral (0).
    p = project(
        SWARM_MIN_AGENTS="4",
        COMPOSE_PROFILES="viewer",
        SWARM_RERUN_URL="rerun+http://viewer:9876/proxy",
        SWARM_VIEWER_PORT="0",
        SWARM_VIEWER_GRPC_PORT="0",
    )
    t0 = time.monotonic()
    try:
        p.compose("up", "-d", "--no-build", "--scale", "follower=3", timeout=600)
        plant = p.containers("plant")
        assert len(plant) == 1
        code = wait_exit(plant[0], timeout=900)
        logs = p.logs("plant")
        assert code == 0, f"the plant exited {code}:\n{logs[-3000:]}"
        summary = summary_of(logs)
        print(f"\npaper run, 4 UAVs, in {time.monotonic() - t0:.0f} s (up to the plant's exit)")

        uavs = summary["uavs"]
        assert len(uavs) == 4, f"4 UAVs flew: {[u['id'] for u in uavs]}"
        rms = {u["id"]: u["rms_error_second_half_m"] for u in uavs}
        assert all(v < CONVERGED_M for v in rms.values()), f"second-half RMS per UAV: {rms}"

        # The agents end with the run (exit 0: their restart policy leaves them down).
        for service in ("leader", "follower"):
            for c in p.containers(service):
                assert wait_exit(c, timeout=60) == 0, p.logs(service)[-3000:]

        # The viewer serves the web app on its published port; the recorder streams to
        # its gRPC proxy (9876) besides its Zenoh session (7447).
        (recorder,) = p.containers("recorder")
        assert established_to(recorder, 7447)
        assert established_to(recorder, 9876), p.logs("recorder")[-2000:]
        web = published(p, "viewer", 9090)
        assert web.startswith("127.0.0.1:"), web
        with urllib.request.urlopen(f"http://{web}/", timeout=10) as page:
            assert page.status == 200
            assert b"rerun" in page.read().lower()

        # The recorder finalises its file on SIGTERM.
        p.compose("stop", "--timeout", "20", "recorder")
        assert "RECORDED {" in p.logs("recorder")
        check_recording(p, n_uavs=4)
    finally:
        p.down()
    assert p.leftovers() == {"containers": [], "networks": [], "volumes": []}


def _crash(container: str) -> None:
    """A crash, as Docker sees one: the process dies, not a `docker kill`.

    `docker kill` marks the container as stopped by the user, and no restart policy
    restarts a container stopped by the user (checked on this engine). Killing the
    process inside (all processes but tini, PID 1, which then exits 137) is a crash.
    """
    run(["docker", "exec", container, "sh", "-c", "kill -KILL -1"], check=False)


def test_scaling_and_crash_restart(project):
    # Real time (2x, 100 s): long enough to scale the swarm while it flies, and for the
    # survivors to re-link and converge afterwards. At 3x (67 s) a loaded CI machine once
    # rejoined the crashed follower so late that it ended 650 m off (alone: converged).
    p = project(SWARM_MIN_AGENTS="4", SWARM_REALTIME="1", SWARM_SPEED="2")
    try:
        p.compose("up", "-d", "--no-build", "--scale", "follower=3", timeout=600)
        plant = p.containers("plant")[0]
        wait_until(lambda: len(joined(p.logs("plant"))) >= 4, 180, "4 agents to join")

        # Scale up while running: two more followers join, at the tail.
        p.compose("up", "-d", "--no-build", "--no-recreate", "--scale", "follower=5", timeout=300)
        assert len(p.containers("follower", all_=False)) == 5
        wait_until(lambda: len(joined(p.logs("plant"))) >= 6, 120, "the new followers to join")
        assert len(set(joined(p.logs("plant")))) == 6, "every join got its own UAV id"

        # A follower crashes: its policy restarts it and it rejoins under a new join.
        victim = sorted(p.containers("follower", all_=False))[0]
        before = inspect(victim)["RestartCount"]
        _crash(victim)
        wait_until(lambda: inspect(victim)["RestartCount"] > before, 60, "the restart policy")
        wait_until(lambda: len(joined(p.logs("plant"))) >= 7, 120, "the restarted one to rejoin")
        assert inspect(victim)["State"]["Running"]

        # Scale down while running: three followers leave and the chain re-links.
        n_departed = len(departed(p.logs("plant")))
        p.compose("up", "-d", "--no-build", "--no-recreate", "--scale", "follower=2", timeout=300)
        assert len(p.containers("follower")) == 2, "scaled-down followers are removed"
        wait_until(lambda: len(departed(p.logs("plant"))) >= n_departed + 3, 60,
                   "three departures")  # fmt: skip
        logs = p.logs("plant")
        assert "re-links" in logs

        code = wait_exit(plant, timeout=600)
        logs = p.logs("plant")
        assert code == 0, logs[-3000:]
        summary = summary_of(logs)
        assert len(summary["joins"]) >= 7
        assert len(summary["departures"]) >= 4
        # The chain re-linked: the UAVs still flying at the end track their (new)
        # predecessors: converged, or still closing in on them (a follower re-linked late,
        # several places up the chain, may need longer than the run has left). A follower
        # that lost its predecessor and did not re-link ends hundreds of metres off.
        survivors = set(summary["joins"]) - set(summary["departures"])
        errors = {
            u["id"]: (u["final_error_m"], u["rms_error_second_half_m"])
            for u in summary["uavs"]
            if u["id"] in survivors
        }
        timeline = re.findall(r"UAV \d+ (?:flies from|departed at) tick \d+", logs)
        # What the plant saw and what each surviving agent re-linked to, and when: a failure
        # must say why.
        story = (
            f"joins {summary['joins']}, departures {summary['departures']}, survivors "
            f"(final, 2nd-half RMS) [m] {errors}; {timeline}; agents: "
            f"{re.findall(r'UAV [0-9]+ follows .*', p.logs('follower'))}; plant: "
            + "; ".join(
                re.findall(r"UAV \d+ (?:departed|joined as|removed).*|.*never showed.*", logs)
            )
        )
        print(f"\nscaling run: {story}")
        assert len(survivors) == 3, f"the leader and two followers remain: {story}"
        for uav, (final, rms) in errors.items():
            assert final < RELINKED_M or final < min(rms, CLOSING_M), f"UAV {uav}: {story}"
    finally:
        p.down()
    assert p.leftovers() == {"containers": [], "networks": [], "volumes": []}


def _host_address() -> str:
    """The Docker host's IPv4 address on the default bridge (docker0's): containers of every
    network reach the host there."""
    opts = inspect("bridge", kind="network")["Options"]
    dev = opts.get("com.docker.network.bridge.name", "docker0")
    out = run(["ip", "-4", "-o", "addr", "show", "dev", dev]).stdout.split()
    assert "inet" in out, f"{dev} has no IPv4 address: {out}"
    return out[out.index("inet") + 1].split("/")[0]


def networks_of(container: str) -> set[str]:
    return set(inspect(container)["NetworkSettings"]["Networks"])


def test_two_hosts_one_swarm(project):
    """README "Docker Compose", many hosts: host A runs router, recorder, plant and leader with
    the router published; host B, another compose project on a network of its own, runs only
    followers (`--no-deps`, Zenoh clients) pointed at host A's published router by address.
    B's containers share no network with A's: the run crosses a routed hop (B's bridge, the
    Docker host, A's port mapping), as between two machines."""
    # Host A's router published on the Docker host's address on the default bridge, an
    # ephemeral port: an address B's containers reach through their own gateway.
    host_a = _host_address()
    a = project(SWARM_MIN_AGENTS="3", SWARM_ROUTER_PUBLISH=f"{host_a}:")
    b = None
    try:
        a.compose("up", "-d", "--no-build", "router", "recorder", "plant", "leader", timeout=600)
        assert a.containers("follower") == [], "host A runs no follower"
        router_ep = published(a, "router", 7447)
        assert router_ep.startswith(f"{host_a}:"), router_ep
        # Zenoh clients: host A's processes cannot reach host B's network, so B's agents talk
        # through the router (as peers they wait for the plant in vain: tried).
        b = project(
            SWARM_CONNECT=f"tcp/{router_ep}", SWARM_RUN_ID=a.name, SWARM_ZENOH_MODE="client"
        )
        b.compose("up", "-d", "--no-build", "--no-deps", "--scale", "follower=2", "follower",
                  timeout=300)  # fmt: skip
        followers = b.containers("follower")
        assert len(followers) == 2 and b.containers("router") == [] and b.containers("plant") == []
        nets_a = networks_of(a.containers("router")[0])
        for c in followers:
            assert not networks_of(c) & nets_a, "host B shares no network with host A"

        plant = a.containers("plant")[0]
        code = wait_exit(plant, timeout=900)
        logs = a.logs("plant")
        host_b = b.logs("follower")[-3000:]
        assert code == 0, f"the plant exited {code}:\n{logs[-3000:]}\nhost B:\n{host_b}"
        summary = summary_of(logs)
        uavs = summary["uavs"]
        assert sorted(u["id"] for u in uavs) == [1, 2, 3], summary["joins"]
        rms = {u["id"]: u["rms_error_second_half_m"] for u in uavs}
        assert all(v < CONVERGED_M for v in rms.values()), f"second-half RMS per UAV: {rms}"
        for c in followers:  # host B's agents end with the run, as host A's leader
            assert wait_exit(c, timeout=60) == 0, b.logs("follower")[-3000:]
        a.compose("stop", "--timeout", "20", "recorder")
        check_recording(a, n_uavs=3)  # host A's recorder saw host B's UAVs
    finally:
        for p in (b, a):
            if p is not None:
                p.down()
    assert a.leftovers() == {"containers": [], "networks": [], "volumes": []}
    assert b is not None and b.leftovers() == {"containers": [], "networks": [], "volumes": []}
