"""docker-compose.secure.yml, statically: the override merged onto docker-compose.yml.

No Docker engine needed. The merge follows Compose's override rules (mappings merge,
``command`` replaces, ``volumes`` merge by container path); where the `docker-compose` tool
is installed its own merge (`docker-compose config`) is compared with this one. Each
service's command is parsed by the real CLI, and its mounts are checked against a real
credential set made by ``swarm.security.credentials``: every process reads only the CA
certificate and its own role's directory, and those are enough for its config.
"""

from __future__ import annotations

import copy
import os
import shutil
import stat
import subprocess
import tomllib
from pathlib import Path

import pytest
import yaml
from test_compose import COMPOSE, ROOT, interpolate, load, parse_command, validate

SECURE = ROOT / "docker-compose.secure.yml"
MOUNT = Path("/credentials")  # where every service sees its credentials
# The services that run no Zenoh session of the project's (the Rerun viewer) or that are
# off by default (profiles): checked apart.
NOT_ZENOH = ("viewer",)
PROFILED = ("follower", "zenohd")


# ---- Compose's merge ---------------------------------------------------------------


def _target(volume: str) -> str:
    """The container path of a short-syntax volume ``SRC:DST[:MODE]``."""
    return volume.split(":")[1]


def _merge(base, over, key: str = ""):
    if isinstance(base, dict) and isinstance(over, dict):
        out = dict(base)
        for k, v in over.items():
            out[k] = _merge(base[k], v, k) if k in base else copy.deepcopy(v)
        return out
    if key == "volumes" and isinstance(base, list):
        by_target = {_target(v): v for v in base}
        by_target.update({_target(v): v for v in over})
        return list(by_target.values())
    if key in ("ports", "expose") and isinstance(base, list):
        return base + [v for v in over if v not in base]
    return copy.deepcopy(over)  # command, entrypoint, profiles, healthcheck.test, scalars


def merged(env: dict[str, str] | None = None) -> dict:
    """docker-compose.yml with docker-compose.secure.yml on top, interpolated with ``env``."""
    raw_base, raw_over = (yaml.safe_load(p.read_text()) for p in (COMPOSE, SECURE))
    doc = _merge(raw_base, raw_over)
    return interpolate(doc, env or {})


def default_services(doc: dict) -> dict[str, dict]:
    """The services `up` starts without --profile."""
    return {n: s for n, s in doc["services"].items() if not s.get("profiles")}


# ---- the checks of one service -------------------------------------------------------


def credential_mounts(svc: dict) -> dict[str, str]:
    """container path -> ``SRC:DST:MODE`` of the service's mounts under MOUNT."""
    return {_target(v): v for v in svc.get("volumes", []) if Path(_target(v)).is_relative_to(MOUNT)}


def problems_of(name: str, svc: dict, monkeypatch) -> list[str]:
    """What is wrong with a Zenoh service of the merged file (empty: nothing)."""
    found = []
    args = parse_command(svc["command"], svc.get("environment", {}), monkeypatch)
    role = getattr(args, "credentials_role", None)
    if getattr(args, "credentials", None) != MOUNT or not role:
        return [f"{name}: no --credentials {MOUNT} --credentials-role ROLE"]
    if args.command != "router":
        if args.connect != ["tls/router:7447"]:
            found.append(f"{name}: connects to {args.connect}, not tls/router:7447")
        if args.mode != "client":
            found.append(f"{name}: mode {args.mode}, not client")
    if args.command == "agent":
        k = 1 if args.role == "leader" else args.id
        if role != f"uav-{k}":
            found.append(f"{name}: flies UAV {k} with the credentials of {role}")
    want = {str(MOUNT / "ca.pem"), str(MOUNT / role)}
    mounts = credential_mounts(svc)
    if set(mounts) != want:
        found.append(f"{name}: mounts {sorted(mounts)}, want exactly {sorted(want)}")
    if not all(v.endswith(":ro") for v in mounts.values()):
        found.append(f"{name}: credentials not read-only: {sorted(mounts.values())}")
    if svc.get("user") != "1000:1000":  # SWARM_UID:SWARM_GID, unset here
        found.append(f"{name}: runs as {svc.get('user')!r}, not the keys' owner")
    return found


def zenoh_services(doc: dict) -> dict[str, dict]:
    return {n: s for n, s in default_services(doc).items() if n not in NOT_ZENOH}


# ---- the file ------------------------------------------------------------------------


def test_secure_override_validates_against_the_schema():
    validate(load(SECURE))
    validate(merged())


def test_merge_follows_compose():
    base = {"services": {"a": {"command": ["x"], "environment": {"A": "1", "B": "2"},
                               "volumes": ["/h:/c", "/r:/r"], "ports": ["1:1"]}}}  # fmt: skip
    over = {"services": {"a": {"command": ["y"], "environment": {"B": "3"},
                               "volumes": ["/h2:/c:ro"], "ports": ["2:2"]}, "b": {}}}  # fmt: skip
    out = _merge(base, over)["services"]
    assert out["a"] == {
        "command": ["y"],
        "environment": {"A": "1", "B": "3"},
        "volumes": ["/h2:/c:ro", "/r:/r"],
        "ports": ["1:1", "2:2"],
    }
    assert out["b"] == {}


@pytest.mark.skipif(shutil.which("docker-compose") is None, reason="no docker-compose tool")
def test_merge_agrees_with_docker_compose_config(tmp_path):
    # The tool's own merge (no engine needed): same commands, environments, users and mounts.
    env = {
        k: v for k, v in os.environ.items() if not k.startswith(("SWARM_", "COMPOSE_", "ZENOH_"))
    }
    env["SWARM_CREDENTIALS"] = str(tmp_path)
    out = subprocess.run(
        ["docker-compose", "-f", str(COMPOSE), "-f", str(SECURE), "config"],
        capture_output=True, text=True, timeout=60, env=env, cwd=ROOT,
    )  # fmt: skip
    assert out.returncode == 0, out.stderr
    theirs = yaml.safe_load(out.stdout)["services"]
    ours = merged({"SWARM_CREDENTIALS": str(tmp_path)})["services"]
    assert set(theirs) == set(ours)
    for name, svc in ours.items():
        t = theirs[name]
        assert t.get("command") == svc.get("command"), name
        assert t.get("user") == svc.get("user"), name
        assert t.get("profiles") == svc.get("profiles"), name
        env_t = {k: ("" if v is None else str(v)) for k, v in (t.get("environment") or {}).items()}
        assert env_t == {k: str(v) for k, v in (svc.get("environment") or {}).items()}, name
        vols = [(v.split(":")[0], _target(v), v.endswith(":ro")) for v in svc.get("volumes", [])]
        vols_t = [
            (v["source"], v["target"], bool(v.get("read_only"))) if isinstance(v, dict)
            else (v.split(":")[0], _target(v), v.endswith(":ro"))
            for v in t.get("volumes", [])
        ]  # fmt: skip
        # The tool makes relative sources absolute (from the project directory).
        assert sorted((str(ROOT / s), d, ro) for s, d, ro in vols) == sorted(
            (str(Path(s)), d, ro) for s, d, ro in vols_t
        ), name


def test_every_process_is_a_tls_client_with_a_role_of_its_own(monkeypatch):
    services = zenoh_services(merged())
    assert set(services) == {
        "router", "recorder", "plant", "leader", "follower-2", "follower-3",
    }  # fmt: skip
    problems = [p for name, svc in services.items() for p in problems_of(name, svc, monkeypatch)]
    assert problems == []
    roles = [
        parse_command(s["command"], s.get("environment", {}), monkeypatch).credentials_role
        for s in services.values()
    ]
    assert len(set(roles)) == len(roles), f"a role used twice: {roles}"


def test_the_checks_can_fail(monkeypatch):
    doc = merged()
    bad = copy.deepcopy(doc["services"]["follower-2"])
    bad["volumes"] = [v.replace("/uav-2", "/uav-3") for v in bad["volumes"]]
    assert any("mounts" in p for p in problems_of("follower-2", bad, monkeypatch))
    bad = copy.deepcopy(doc["services"]["follower-2"])
    bad["volumes"].append("./credentials:/credentials/all:ro")  # every key in one container
    assert any("mounts" in p for p in problems_of("follower-2", bad, monkeypatch))
    bad = copy.deepcopy(doc["services"]["follower-3"])
    bad["command"] = [a.replace("--id=3", "--id=2") for a in bad["command"]]
    assert any("flies UAV 2" in p for p in problems_of("follower-3", bad, monkeypatch))
    bad = copy.deepcopy(doc["services"]["plant"])
    bad["environment"]["SWARM_CONNECT"] = "tcp/router:7447"
    assert any("connects to" in p for p in problems_of("plant", bad, monkeypatch))
    bad = copy.deepcopy(doc["services"]["plant"])
    bad["environment"]["SWARM_ZENOH_MODE"] = "peer"
    assert any("mode peer" in p for p in problems_of("plant", bad, monkeypatch))
    bad = copy.deepcopy(doc["services"]["recorder"])
    bad["volumes"] = [v.removesuffix(":ro") for v in bad["volumes"]]
    assert any("read-only" in p for p in problems_of("recorder", bad, monkeypatch))


def test_the_agents_fly_the_paper_fleet(monkeypatch):
    # One UAV role per UAV of the default scenario, each flown by exactly one service.
    scenario = tomllib.loads((ROOT / "swarm/config/scenarios/paper.toml").read_text())
    n = scenario["fleet"]["count"]
    services = zenoh_services(merged())
    ids = []
    for svc in services.values():
        args = parse_command(svc["command"], svc.get("environment", {}), monkeypatch)
        if args.command == "agent":
            ids.append(1 if args.role == "leader" else args.id)
    assert sorted(ids) == list(range(1, n + 1))


def test_follower_services_are_the_base_follower_but_secure():
    doc = merged()
    base = load(COMPOSE)["services"]["follower"]
    for name in ("follower-2", "follower-3"):
        svc = doc["services"][name]
        for key in ("image", "build", "init", "depends_on", "restart"):
            assert svc[key] == base[key], (name, key)
        changed = {"SWARM_CONNECT": "tls/router:7447", "SWARM_ZENOH_MODE": "client"}
        assert svc["environment"] == {**base["environment"], **changed}, name
        assert "deploy" not in svc and "container_name" not in svc and "ports" not in svc


def test_the_scalable_follower_is_off():
    # Its replicas would share one definition, so one certificate: not one UAV's.
    doc = merged()
    assert doc["services"]["follower"]["profiles"] == ["no-credentials"]
    assert "follower" not in default_services(doc)


def test_configuration_flows_in():
    env = {"SWARM_CREDENTIALS": "/srv/creds", "SWARM_UID": "1234", "SWARM_GID": "5678",
           "SWARM_CONNECT": "tls/10.0.0.1:7447", "SWARM_SCENARIO": "figure-eight"}  # fmt: skip
    services = zenoh_services(merged(env))
    for name, svc in services.items():
        assert svc["user"] == "1234:5678", name
        for v in credential_mounts(svc).values():
            assert v.startswith("/srv/creds/"), (name, v)
        if name != "router":
            assert svc["environment"]["SWARM_CONNECT"] == "tls/10.0.0.1:7447", name
            assert svc["environment"]["SWARM_SCENARIO"] == "figure-eight", name
    # A peer would bypass the router's access control: the mode is not configurable.
    assert (
        merged({"SWARM_ZENOH_MODE": "peer"})["services"]["plant"]["environment"]["SWARM_ZENOH_MODE"]
        == "client"
    )


def test_router_listens_on_tls_only(monkeypatch):
    router = merged({"SWARM_IMAGE": "swarm:x"})["services"]["router"]
    args = parse_command(router["command"], {}, monkeypatch)
    assert args.command == "router"
    assert args.listen == ["tls/0.0.0.0:7447"]
    assert router["image"] == "swarm:x"  # the project's image, not zenohd's
    test = router["healthcheck"]["test"]
    assert test[:3] == ["CMD", "python", "-c"]
    compile(test[3], "router healthcheck", "exec")


def test_official_router_profile():
    from swarm.cli import ZENOH_RUNTIMES

    doc = merged()
    z = doc["services"]["zenohd"]
    assert z["profiles"] == ["official-router"]
    # The same zenohd as docker-compose.yml's router, and the same Zenoh as zenoh-python's.
    assert z["image"] == load(COMPOSE)["services"]["router"]["image"] == "eclipse/zenoh:1.10.2"
    pin = next(
        d for d in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
        if d.startswith("eclipse-zenoh")
    )  # fmt: skip
    assert ">=1.10," in pin and "<1.11" in pin, pin
    assert z["environment"]["ZENOH_RUNTIME"] == ZENOH_RUNTIMES["router"]
    cmd = z["command"]
    assert cmd[cmd.index("-c") + 1] == str(MOUNT / "router" / "zenoh.json5")
    assert set(credential_mounts(z)) == {str(MOUNT / "ca.pem"), str(MOUNT / "router")}
    # The REST plugin answers anyone who reaches it, around the ACL: loopback only.
    assert "--rest-http-port=127.0.0.1:8000" in cmd
    assert "ports" not in z


def _container_view(host_root: Path, svc: dict, view: Path) -> Path:
    """What the service sees under MOUNT: a copy of exactly its mounted sources."""
    for v in credential_mounts(svc).values():
        src, dst = v.split(":")[:2]
        dest = view / Path(dst).relative_to(MOUNT)
        src_path = host_root / Path(src).relative_to("credentials")
        if src_path.is_dir():
            shutil.copytree(src_path, dest)
        else:
            dest.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src_path, dest)
    return view


def test_a_real_credential_set_serves_every_service(tmp_path, monkeypatch):
    """Made as the README says (``--config-root /credentials``, for zenohd's sake), the set
    has every file a service mounts, and what a service mounts is all its config needs."""
    from swarm.security.credentials import init_credentials
    from swarm.security.roles import CredentialError, role_config

    creds = tmp_path / "credentials"
    init_credentials(creds, uavs=3, hosts=["router"], config_root=MOUNT)
    doc = merged()  # SWARM_CREDENTIALS unset: the sources are under ./credentials
    sources = set()
    for name, svc in {**zenoh_services(doc), "zenohd": doc["services"]["zenohd"]}.items():
        view = _container_view(creds, svc, tmp_path / "views" / name)
        sources |= {v.split(":")[0] for v in credential_mounts(svc).values()}
        for key in view.glob("*/key.pem"):
            assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
        if name == "zenohd":
            # zenohd reads the file as written: its paths must be the mounted ones.
            import json

            conf = json.loads((view / "router" / "zenoh.json5").read_text())
            for path in conf["transport"]["link"]["tls"].values():
                if isinstance(path, str):
                    rel = Path(path).relative_to(MOUNT)
                    assert (view / rel).is_file(), path
            continue
        args = parse_command(svc["command"], svc.get("environment", {}), monkeypatch)
        conf = role_config(view, args.credentials_role)  # raises if a file is missing
        assert conf["mode"] == ("router" if name == "router" else "client")
        others = [r for r in ("plant", "recorder", "uav-1", "uav-2") if r != args.credentials_role]
        with pytest.raises(CredentialError):
            role_config(view, others[0])  # another role's files are not there
    # No service mounts the CA's key, nor the whole set.
    prefix = "./credentials"
    assert all(s.startswith(prefix + "/") for s in sources), sources
    assert f"{prefix}/ca-key.pem" not in sources


def test_private_keys_stay_out_of_the_image_and_git():
    assert "credentials" in (ROOT / ".dockerignore").read_text().split()
    assert "credentials/" in (ROOT / ".gitignore").read_text().split()
