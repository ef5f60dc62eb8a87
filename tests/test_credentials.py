"""``swarm credentials init``: the files, their modes, the certificate chain, the configs."""

from __future__ import annotations

import ipaddress
import json
import stat
import subprocess
from pathlib import Path

import pytest
import zenoh
from conftest import ROOT
from cryptography import x509
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm.processes.launcher import swarm_cmd
from swarm.security.credentials import init_credentials
from swarm.security.roles import (
    CredentialError,
    apply_credentials,
    default_role,
    role_config,
    write_role_config,
)

pytestmark = [pytest.mark.security, pytest.mark.zenoh]

ROLES = ["router", "plant", "recorder", "viewer", "uav-1", "uav-2", "uav-3"]


@pytest.fixture(scope="module")
def creds(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("creds") / "set"
    init_credentials(root, 3, run="*", hosts=["swarm.example.org", "10.0.0.7"], days=30)
    return root


def _cert(path: Path) -> x509.Certificate:
    return x509.load_pem_x509_certificate(path.read_bytes())


def _mode(path: Path) -> int:
    return stat.S_IMODE(path.stat().st_mode)


def test_layout_and_modes(creds):
    assert sorted(p.name for p in creds.iterdir()) == sorted(["ca.pem", "ca-key.pem", *ROLES])
    assert _mode(creds) == 0o700
    assert _mode(creds / "ca-key.pem") == 0o600
    for role in ROLES:
        assert sorted(p.name for p in (creds / role).iterdir()) == [
            "cert.pem",
            "key.pem",
            "zenoh.json5",
        ]
        assert _mode(creds / role / "key.pem") == 0o600
        assert _mode(creds / role) == 0o700


def test_chain_common_names_and_keys(creds):
    ca = _cert(creds / "ca.pem")
    assert ca.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
    ca.verify_directly_issued_by(ca)  # self-signed
    for role in ROLES:
        cert = _cert(creds / role / "cert.pem")
        cert.verify_directly_issued_by(ca)  # raises unless the CA's key signed it
        cns = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)
        assert [a.value for a in cns] == [role]
        assert not cert.extensions.get_extension_for_class(x509.BasicConstraints).value.ca
        eku = cert.extensions.get_extension_for_class(x509.ExtendedKeyUsage).value
        assert ExtendedKeyUsageOID.CLIENT_AUTH in eku
        days = (cert.not_valid_after_utc - cert.not_valid_before_utc).days
        assert 30 <= days <= 31  # 30 days from an hour ago
        from cryptography.hazmat.primitives import serialization

        key = serialization.load_pem_private_key((creds / role / "key.pem").read_bytes(), None)
        assert isinstance(key, ec.EllipticCurvePrivateKey) and key.curve.name == "secp256r1"
        assert key.public_key().public_numbers() == cert.public_key().public_numbers()


def test_router_names(creds):
    san = _cert(creds / "router" / "cert.pem").extensions.get_extension_for_class(
        x509.SubjectAlternativeName
    )
    dns = set(san.value.get_values_for_type(x509.DNSName))
    ips = set(san.value.get_values_for_type(x509.IPAddress))
    assert dns == {"localhost", "router", "swarm.example.org"}
    assert ips == {ipaddress.ip_address(a) for a in ("127.0.0.1", "::1", "10.0.0.7")}
    with pytest.raises(x509.ExtensionNotFound):  # a client's certificate names no host
        _cert(creds / "plant" / "cert.pem").extensions.get_extension_for_class(
            x509.SubjectAlternativeName
        )


def test_configs_parse_in_zenoh(creds):
    for role in ROLES:
        path = creds / role / "zenoh.json5"
        conf = json.loads(path.read_text())
        zenoh.Config.from_file(str(path))  # the real parser accepts every key
        tls = conf["transport"]["link"]["tls"]
        assert tls["enable_mtls"] is True and tls["verify_name_on_connect"] is True
        assert tls["root_ca_certificate"] == str(creds / "ca.pem")
        side = "listen" if role == "router" else "connect"
        assert tls[f"{side}_certificate"] == str(creds / role / "cert.pem")
        assert tls[f"{side}_private_key"] == str(creds / role / "key.pem")
        assert conf["transport"]["link"]["protocols"] == ["tls"]
        if role == "router":
            assert conf["mode"] == "router"
            assert conf["listen"]["endpoints"] == ["tls/[::]:7447"]
        else:
            assert conf["mode"] == "client"
            assert conf["connect"]["endpoints"] == ["tls/localhost:7447"]
            assert "access_control" not in conf


def _policy(creds: Path) -> dict:
    return json.loads((creds / "router" / "zenoh.json5").read_text())["access_control"]


def _allowed(acl: dict, role: str, flow: str, message: str) -> set[str]:
    rules = {r["id"]: r for r in acl["rules"]}
    subjects = {s["id"] for s in acl["subjects"] if role in s["cert_common_names"]}
    out: set[str] = set()
    for pol in acl["policies"]:
        if subjects & set(pol["subjects"]):
            for rid in pol["rules"]:
                r = rules[rid]
                if flow in r["flows"] and message in r["messages"]:
                    assert r["permission"] == "allow"
                    out.update(r["key_exprs"])
    return out


def test_policy_structure(creds):
    acl = _policy(creds)
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    ids = [r["id"] for r in acl["rules"]]
    assert len(ids) == len(set(ids))
    assert {s["id"] for s in acl["subjects"]} == set(ROLES) - {"router"}
    # What each role may publish, written out by hand from swarm/wire/keys.py's layout.
    p = "swarm/*"
    assert _allowed(acl, "plant", "ingress", "put") == {
        f"{p}/uav/*/measurement",
        f"{p}/plant/state",
        f"{p}/plant/topology",
        f"{p}/plant/summary",
        f"{p}/plant/scenario",
        f"{p}/faults",
    }
    assert _allowed(acl, "uav-2", "ingress", "put") == {
        f"{p}/uav/2/command",
        f"{p}/uav/2/state",
        f"{p}/uav/2/trace",
        f"{p}/faults",
    }
    assert _allowed(acl, "recorder", "ingress", "put") == set()
    assert _allowed(acl, "viewer", "ingress", "put") == set()
    assert _allowed(acl, "uav-3", "ingress", "liveliness_token") == {f"{p}/alive/uav/3"}
    assert _allowed(acl, "plant", "ingress", "declare_queryable") == {
        f"{p}/plant/join",
        f"{p}/plant/topology",
    }
    assert _allowed(acl, "uav-1", "ingress", "declare_queryable") == set()
    assert _allowed(acl, "uav-1", "ingress", "reply") == set()
    assert _allowed(acl, "uav-2", "egress", "put") == {
        f"{p}/uav/2/measurement",
        f"{p}/uav/*/state",
        f"{p}/plant/topology",
        f"{p}/plant/summary",
    }
    for role in ROLES[1:]:
        assert _allowed(acl, role, "ingress", "delete") == set()


def test_run_scoped_policy(tmp_path):
    init_credentials(tmp_path / "c", 1, run="demo-7")
    keys = {k for r in _policy(tmp_path / "c")["rules"] for k in r["key_exprs"]}
    assert keys and all(k.startswith("swarm/demo-7/") for k in keys)


@pytest.mark.parametrize(
    ("kwargs", "field"),
    [
        ({"uavs": 0}, "--uavs"),
        ({"uavs": 1001}, "--uavs"),
        ({"uavs": 2, "days": 0}, "--days"),
        ({"uavs": 2, "run": "a/b"}, "--run"),
        ({"uavs": 2, "run": "**"}, "--run"),
        ({"uavs": 2, "hosts": ["bad host"]}, "--host"),
        ({"uavs": 2, "hosts": ["*.example.org"]}, "--host"),
    ],
)
def test_bad_arguments_are_refused(tmp_path, kwargs, field):
    with pytest.raises(CredentialError, match=f"^{field}"):
        init_credentials(tmp_path / "c", **kwargs)
    assert not (tmp_path / "c").exists()


def test_refuses_to_overwrite(tmp_path):
    init_credentials(tmp_path / "c", 1)
    before = (tmp_path / "c" / "ca.pem").read_bytes()
    r = subprocess.run(
        swarm_cmd("credentials", "init", str(tmp_path / "c"), "--uavs", "2"),
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "refusing to overwrite" in r.stderr
    assert (tmp_path / "c" / "ca.pem").read_bytes() == before


def test_cli_init_and_bad_count(tmp_path):
    r = subprocess.run(
        swarm_cmd("credentials", "init", str(tmp_path / "c"), "--uavs", "2", "--host", "h1"),
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "c" / "uav-2" / "key.pem").is_file()
    assert not (tmp_path / "c" / "uav-3").exists()
    r = subprocess.run(
        swarm_cmd("credentials", "init", str(tmp_path / "d"), "--uavs", "5000"),
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.strip() == "swarm: error: --uavs: got 5000; allowed range [1, 1000]"


def test_moved_set_resolves_to_its_new_place(creds, tmp_path):
    moved = tmp_path / "moved"
    import shutil

    shutil.copytree(creds, moved)
    conf = role_config(moved, "uav-2")["transport"]["link"]["tls"]
    assert conf["connect_private_key"] == str(moved / "uav-2" / "key.pem")
    assert conf["root_ca_certificate"] == str(moved / "ca.pem")
    out = write_role_config(moved, "uav-2", tmp_path)
    assert _mode(out) == 0o600
    zenoh.Config.from_file(str(out))
    (moved / "uav-2" / "key.pem").unlink()
    with pytest.raises(CredentialError, match=r"key\.pem is missing"):
        role_config(moved, "uav-2")


def test_missing_directory_and_role(creds, tmp_path):
    with pytest.raises(CredentialError, match="no such directory"):
        role_config(tmp_path / "nope", "plant")
    with pytest.raises(CredentialError, match="no credential set there"):
        role_config(tmp_path, "plant")
    with pytest.raises(CredentialError, match="'uav-9' is not a role"):
        role_config(creds, "uav-9")


def test_default_roles():
    assert default_role("plant") == "plant"
    assert default_role("record") == "recorder"
    assert default_role("router") == "router"
    assert default_role("agent", 4) == "uav-4"
    assert default_role("agent", 0, "leader") == "uav-1"
    with pytest.raises(CredentialError, match="--id K"):
        default_role("agent", 0, "follower")


def _agent_args(creds: Path, **kw):
    import argparse

    base = dict(
        credentials=creds, credentials_role=None, zenoh_config=None, connect=[], listen=[],
        mode="peer", id=0, role="follower", uavs=1,
    )  # fmt: skip
    base.update(kw)
    return argparse.Namespace(**base)


def test_apply_credentials_to_an_agent(creds):
    a = _agent_args(creds, id=3, listen=["tls/127.0.0.1:0"])
    apply_credentials(a, "agent")
    assert a.mode == "client" and a.listen == [] and a.credentials_role == "uav-3"
    assert json.loads(Path(a.zenoh_config).read_text())["mode"] == "client"
    b = _agent_args(creds, credentials_role="uav-2")
    apply_credentials(b, "agent")
    assert b.id == 2
    for kw, match in [
        ({"uavs": 3, "id": 2}, "^--uavs"),
        ({"id": 2, "credentials_role": "uav-3"}, "does not match"),
        ({"role": "leader", "credentials_role": "uav-2"}, "the leader is UAV 1"),
        ({"credentials_role": "plant"}, "a UAV's role"),
        ({"id": 2, "connect": ["tcp/127.0.0.1:7447"]}, "^--connect"),
        ({"id": 2, "zenoh_config": Path("x.json5")}, "exclude each other"),
    ]:
        with pytest.raises(CredentialError, match=match):
            apply_credentials(_agent_args(creds, **kw), "agent")


def test_cli_names_a_missing_set(tmp_path):
    r = subprocess.run(
        swarm_cmd("plant", "--credentials", str(tmp_path / "none"), "--join-timeout", "1"),
        capture_output=True, text=True, cwd=ROOT, timeout=60,
    )  # fmt: skip
    assert r.returncode == 2
    assert r.stderr.startswith("swarm: error: --credentials") and "no such directory" in r.stderr
    assert "Traceback" not in r.stderr
