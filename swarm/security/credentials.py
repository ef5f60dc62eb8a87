"""``swarm credentials init``: a certificate authority, one certificate per role, Zenoh configs.

Layout of a credential directory ``DIR`` (``swarm credentials init DIR --uavs N``)::

    DIR/ca.pem                    the CA certificate (every process trusts it)
    DIR/ca-key.pem                the CA private key (0600; only needed to issue more)
    DIR/<role>/cert.pem           the role's certificate, CN = role, signed by the CA
    DIR/<role>/key.pem            the role's private key (0600)
    DIR/<role>/zenoh.json5        the role's Zenoh config (TLS, mTLS; the router's: the ACL)

for role in router, plant, recorder, viewer, uav-1 .. uav-N (``swarm up --uavs-per-agent M``
issues group roles ``uavs-i-j`` instead, one per agent process: :func:`init_credentials`'s
``groups``). Keys are ECDSA P-256 (PKCS#8);
certificates are X.509 v3 made with the ``cryptography`` package. The router's certificate
names localhost, 127.0.0.1, ::1, ``router`` (the compose service) and every ``--host``. The
configs hold the absolute paths of the files as written: Zenoh reads a relative path from the
process's working directory, not from the config's, so a moved ``DIR`` needs a new ``init``
(:func:`role_config` says so instead of letting Zenoh fail on a missing file).

Only ``swarm.wire.keys`` is imported of the swarm (run-id validation); no zenoh.
"""

from __future__ import annotations

import argparse
import datetime as dt
import ipaddress
import json
import os
import re
import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from swarm.security.policy import ROLES_FIXED, access_control, group_role, uav_role
from swarm.security.roles import (
    DEFAULT_DAYS,
    EXIT_USAGE,
    MAX_DAYS,
    MAX_UAVS,
    ROUTER_PORT,
    CredentialError,
)
from swarm.wire import keys

__all__ = [
    "DEFAULT_DAYS",
    "MAX_DAYS",
    "MAX_UAVS",
    "ROUTER_PORT",
    "CredentialError",
    "CredentialSet",
    "init_credentials",
    "main",
    "roles_of",
    "zenoh_config",
]

# A host name (RFC 1123 labels) or an IP address; no wildcards, no ports.
_HOST_RE: Final = re.compile(
    r"(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?"
    r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9-]{0,61}[A-Za-z0-9])?)*"
)
ROUTER_NAMES: Final = ("localhost", "127.0.0.1", "::1", "router")


@dataclass(frozen=True)
class CredentialSet:
    """What :func:`init_credentials` wrote: the directory, its roles and the router's names."""

    root: Path
    roles: tuple[str, ...]
    run: str
    router_names: tuple[str, ...]


def roles_of(uavs: int) -> tuple[str, ...]:
    """Every role of a set with ``uavs`` UAVs: router, plant, recorder, viewer, uav-1..uav-N."""
    return (*ROLES_FIXED, *(uav_role(u) for u in range(1, uavs + 1)))


def _check_uavs(uavs: int) -> int:
    if isinstance(uavs, bool) or not isinstance(uavs, int) or not 1 <= uavs <= MAX_UAVS:
        raise CredentialError(f"--uavs: got {uavs!r}; allowed range [1, {MAX_UAVS}]")
    return uavs


def _check_days(days: int) -> int:
    if isinstance(days, bool) or not isinstance(days, int) or not 1 <= days <= MAX_DAYS:
        raise CredentialError(f"--days: got {days!r}; allowed range [1, {MAX_DAYS}]")
    return days


def _check_run(run: str) -> str:
    if run == "*":
        return run
    try:
        return keys.validate_run_id(run)
    except keys.InvalidKeyError as exc:
        raise CredentialError(f"--run: {exc} (or '*' for every run)") from None


def _check_host(host: str) -> str:
    try:
        return str(ipaddress.ip_address(host))
    except ValueError:
        pass
    if not isinstance(host, str) or _HOST_RE.fullmatch(host) is None:
        raise CredentialError(
            f"--host: got {host!r}; allowed a DNS name (letters, digits, '-', dots) or an "
            "IP address"
        )
    return host.lower()


def _key() -> ec.EllipticCurvePrivateKey:
    return ec.generate_private_key(ec.SECP256R1())


def _name(cn: str) -> x509.Name:
    return x509.Name(
        [
            x509.NameAttribute(NameOID.ORGANIZATION_NAME, "swarm"),
            x509.NameAttribute(NameOID.COMMON_NAME, cn),
        ]
    )


def _sans(names: Iterable[str]) -> list[x509.GeneralName]:
    out: list[x509.GeneralName] = []
    for n in names:
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(n)))
        except ValueError:
            out.append(x509.DNSName(n))
    return out


def _certificate(
    cn: str,
    key: ec.EllipticCurvePrivateKey,
    issuer: x509.Name,
    issuer_key: ec.EllipticCurvePrivateKey,
    days: int,
    *,
    ca: bool = False,
    dns: Sequence[str] = (),
) -> x509.Certificate:
    now = dt.datetime.now(dt.UTC)
    b = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(issuer)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        # An hour back: a host whose clock is a little behind still accepts a fresh set.
        .not_valid_before(now - dt.timedelta(hours=1))
        .not_valid_after(now + dt.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=ca, path_length=0 if ca else None), critical=True)
        .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
    )
    b = b.add_extension(
        x509.KeyUsage(
            digital_signature=True, content_commitment=False, key_encipherment=False,
            data_encipherment=False, key_agreement=False, key_cert_sign=ca, crl_sign=ca,
            encipher_only=False, decipher_only=False,
        ),
        critical=True,
    )  # fmt: skip
    if not ca:
        usages = [ExtendedKeyUsageOID.CLIENT_AUTH, ExtendedKeyUsageOID.SERVER_AUTH]
        b = b.add_extension(x509.ExtendedKeyUsage(usages), critical=False)
        b = b.add_extension(
            x509.AuthorityKeyIdentifier.from_issuer_public_key(issuer_key.public_key()),
            critical=False,
        )
        if dns:
            b = b.add_extension(x509.SubjectAlternativeName(_sans(dns)), critical=False)
    return b.sign(issuer_key, hashes.SHA256())


def _write(path: Path, data: bytes, mode: int) -> None:
    # Created with its final mode: a private key is never readable by others, not even briefly.
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, mode)  # the umask may have removed bits of a public file's mode


def _pem_key(key: ec.EllipticCurvePrivateKey) -> bytes:
    return key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )


def _pem_cert(cert: x509.Certificate) -> bytes:
    return cert.public_bytes(serialization.Encoding.PEM)


def zenoh_config(
    root: Path,
    role: str,
    run: str,
    uav_ids: list[int],
    groups: dict[str, list[int]] | None = None,
) -> dict[str, Any]:
    """The Zenoh config of ``role`` in the set at ``root`` (absolute paths inside); the
    router's admits ``uav_ids`` (a role each) and ``groups`` (role -> its UAV ids)."""
    d = root / role
    tls: dict[str, Any] = {"root_ca_certificate": str(root / "ca.pem"), "enable_mtls": True}
    conf: dict[str, Any] = {
        "scouting": {"multicast": {"enabled": False}},
        # TLS only: a plain tcp endpoint given by mistake fails instead of going unencrypted.
        "transport": {"link": {"protocols": ["tls"], "tls": tls}},
    }
    if role == "router":
        conf["mode"] = "router"
        conf["listen"] = {"endpoints": [f"tls/[::]:{ROUTER_PORT}"]}
        tls.update(
            listen_certificate=str(d / "cert.pem"),
            listen_private_key=str(d / "key.pem"),
            verify_name_on_connect=True,
        )
        conf["access_control"] = access_control(run, uav_ids, groups)
    else:
        # A client: every message crosses the router and its access control (a peer's direct
        # links to other peers would not).
        conf["mode"] = "client"
        conf["connect"] = {"endpoints": [f"tls/localhost:{ROUTER_PORT}"]}
        tls.update(
            connect_certificate=str(d / "cert.pem"),
            connect_private_key=str(d / "key.pem"),
            verify_name_on_connect=True,
        )
    return conf


def init_credentials(
    root: Path,
    uavs: int,
    run: str = "*",
    hosts: Sequence[str] = (),
    days: int = DEFAULT_DAYS,
    config_root: Path | None = None,
    groups: Sequence[tuple[int, int]] = (),
    uav_roles: bool = True,
) -> CredentialSet:
    """Write a new credential set to ``root`` (which must not exist or be empty).

    Parameters
    ----------
    root : Path
        The directory to create (0700).
    uavs : int
        UAV roles uav-1..uav-``uavs``, in [1, MAX_UAVS].
    run : str
        The run id the router's policy admits (``*``: every run).
    hosts : sequence of str
        Extra names (DNS or IP) of the router for its certificate.
    days : int
        Validity of every certificate, in [1, MAX_DAYS] days.
    config_root : Path, optional
        The absolute path ``root`` has where the processes run (a container's mount point),
        used for the file paths in the configs; default ``root``.
    groups : sequence of (int, int)
        UAV ranges (first, last), 1 <= first <= last <= ``uavs``, each a group role
        ``uavs-<first>-<last>`` for one process flying those UAVs (``swarm up
        --uavs-per-agent``).
    uav_roles : bool
        Issue uav-1..uav-``uavs`` (False: only the groups' roles fly UAVs).
    """
    _check_uavs(uavs)
    _check_days(days)
    run = _check_run(run)
    names = list(dict.fromkeys([*ROUTER_NAMES, *(_check_host(h) for h in hosts)]))
    root = Path(root).absolute()
    if config_root is not None and not Path(config_root).is_absolute():
        raise CredentialError(f"--config-root: got {str(config_root)!r}; an absolute path")
    written_root = Path(config_root) if config_root is not None else root
    if root.exists() and (not root.is_dir() or any(root.iterdir())):
        raise CredentialError(
            f"{root} exists and is not an empty directory; refusing to overwrite credentials "
            "(choose a new directory)"
        )
    root.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(root, 0o700)
    ca_key = _key()
    ca_name = _name("swarm CA")
    ca = _certificate("swarm CA", ca_key, ca_name, ca_key, days, ca=True)
    _write(root / "ca.pem", _pem_cert(ca), 0o644)
    _write(root / "ca-key.pem", _pem_key(ca_key), 0o600)
    group_ids: dict[str, list[int]] = {}
    for first, last in groups:
        if not 1 <= first <= last <= uavs:
            raise CredentialError(
                f"groups: got UAVs {first}..{last}; allowed 1 <= first <= last <= {uavs}"
            )
        group_ids[group_role(first, last)] = list(range(first, last + 1))
    uav_ids = list(range(1, uavs + 1)) if uav_roles else []
    roles = (*ROLES_FIXED, *(uav_role(u) for u in uav_ids), *group_ids)
    for role in roles:
        d = root / role
        d.mkdir(mode=0o700)
        key = _key()
        cert = _certificate(role, key, ca_name, ca_key, days, dns=names if role == "router" else ())
        _write(d / "key.pem", _pem_key(key), 0o600)
        _write(d / "cert.pem", _pem_cert(cert), 0o644)
        conf = zenoh_config(written_root, role, run, uav_ids, group_ids)
        # JSON is JSON5: one file that zenohd, zenoh.Config.from_file and json.loads all read.
        _write(d / "zenoh.json5", (json.dumps(conf, indent=2) + "\n").encode(), 0o644)
    return CredentialSet(root, roles, run, tuple(names))


# --- command line -------------------------------------------------------------------------------


def main(args: argparse.Namespace) -> int:
    """``swarm credentials init``: write the set, print what was written."""
    try:
        cs = init_credentials(args.dir, args.uavs, args.run, args.host, args.days, args.config_root)
    except CredentialError as exc:
        print(f"swarm: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    print(
        f"swarm credentials: wrote {len(cs.roles)} roles to {cs.root} (run {cs.run!r}; router "
        f"names {', '.join(cs.router_names)}); keep ca-key.pem offline, copy DIR/<role> and "
        "ca.pem to the host of each role"
    )
    return 0
