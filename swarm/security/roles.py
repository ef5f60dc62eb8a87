"""Credential roles and options of the processes, with no cryptography import (cheap to load).

- :func:`role_config`: a role's Zenoh config from a set made by ``swarm credentials init``
  (:mod:`swarm.security.credentials`), its file paths pointing into the set as it is now;
- :func:`apply_credentials`: ``--credentials DIR [--credentials-role ROLE]`` of a process
  turned into its ``--zenoh-config`` and client mode;
- :func:`add_parser`: the ``swarm credentials`` subcommand's arguments.
"""

from __future__ import annotations

import argparse
import atexit
import contextlib
import json
import os
import re
import shutil
import tempfile
from pathlib import Path
from typing import Any, Final

from swarm.security.policy import uav_role

__all__ = [
    "DEFAULT_DAYS",
    "MAX_DAYS",
    "MAX_UAVS",
    "ROUTER_PORT",
    "CredentialError",
    "add_parser",
    "apply_credentials",
    "default_role",
    "role_config",
    "uav_id_of_role",
    "uav_range_of_role",
    "write_role_config",
]

MAX_UAVS: Final = 1000
"""Most UAV roles in one set: the router's ACL grows by four rules per UAV."""
MAX_DAYS: Final = 3650
DEFAULT_DAYS: Final = 365
ROUTER_PORT: Final = 7447
EXIT_USAGE: Final = 2


class CredentialError(ValueError):
    """Bad arguments or a credential directory that cannot be used; one line, the field named."""


_UAV_ROLE_RE: Final = re.compile(r"uav-([1-9][0-9]*)")
_GROUP_ROLE_RE: Final = re.compile(r"uavs-([1-9][0-9]*)-([1-9][0-9]*)")


def default_role(command: str, uav_id: int = 0, agent_role: str = "follower") -> str:
    """The credential role a command uses when none is given.

    plant -> plant, record -> recorder, router -> router; agent -> uav-<--id> (the leader is
    UAV 1). Raises CredentialError for a follower without an id: a UAV's credentials admit
    only its own keys, so the id must be known before the join."""
    if command in ("plant", "router"):
        return command
    if command == "record":
        return "recorder"
    if command == "agent":
        if uav_id:
            return uav_role(uav_id)
        if agent_role == "leader":
            return uav_role(1)
        raise CredentialError(
            "--credentials: a follower needs --id K (its credentials are uav-K's) or "
            "--credentials-role uav-K"
        )
    raise CredentialError(f"--credentials: no credential role for 'swarm {command}'")


def uav_id_of_role(role: str) -> int | None:
    """K for ``uav-K``, None for any other role."""
    m = _UAV_ROLE_RE.fullmatch(role)
    return int(m.group(1)) if m else None


def uav_range_of_role(role: str) -> tuple[int, int] | None:
    """(i, j) for the group role ``uavs-i-j`` (one process flying UAVs i..j), None for any
    other role or an empty range."""
    m = _GROUP_ROLE_RE.fullmatch(role)
    if m is None or int(m.group(1)) > int(m.group(2)):
        return None
    return int(m.group(1)), int(m.group(2))


_TLS_FILES: Final = {
    "root_ca_certificate": "ca.pem",
    "listen_certificate": "{role}/cert.pem",
    "listen_private_key": "{role}/key.pem",
    "connect_certificate": "{role}/cert.pem",
    "connect_private_key": "{role}/key.pem",
}


def role_config(root: Path, role: str) -> dict[str, Any]:
    """The Zenoh config of ``role`` in the set at ``root``, its file paths pointing into
    ``root`` as it is now (so a copied or moved set works for the swarm's processes).

    Raises CredentialError with one line naming what is missing."""
    root = Path(root).absolute()
    if not root.is_dir():
        raise CredentialError(f"--credentials {root}: no such directory")
    if not (root / "ca.pem").is_file():
        raise CredentialError(
            f"--credentials {root}: no credential set there (no ca.pem); make one with "
            "`swarm credentials init DIR --uavs N`"
        )
    conf_path = root / role / "zenoh.json5"
    if not conf_path.is_file():
        have = sorted(p.name for p in root.iterdir() if (p / "zenoh.json5").is_file())
        shown = ", ".join(have[:8]) + (", ..." if len(have) > 8 else "")
        raise CredentialError(f"--credentials-role: {role!r} is not a role of {root} ({shown})")
    try:
        conf = json.loads(conf_path.read_text())
        tls = conf["transport"]["link"]["tls"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CredentialError(f"--credentials: {conf_path} is not readable: {exc}") from None
    for field, rel in _TLS_FILES.items():
        if field in tls:
            path = root / rel.format(role=role)
            if not path.is_file():
                raise CredentialError(f"--credentials: {path} is missing ({field} of {role})")
            tls[field] = str(path)
    return conf


def write_role_config(root: Path, role: str, out_dir: Path) -> Path:
    """:func:`role_config` written to ``out_dir/<role>.json5`` (0600), for a process's
    ``--zenoh-config``; the file names the key's path, not the key."""
    path = Path(out_dir) / f"{role}.json5"
    with contextlib.suppress(FileNotFoundError):
        path.unlink()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(json.dumps(role_config(root, role), indent=2) + "\n")
    return path


def apply_credentials(args: argparse.Namespace, command: str) -> None:
    """``--credentials DIR [--credentials-role ROLE]`` of a process, turned into what it
    runs with: ``args.zenoh_config`` (the role's config, its paths in ``DIR``), client mode
    (a peer's direct links would bypass the router's access control; the router stays a
    router), no listen endpoint of a client's own. An agent's ``--id`` is its role's UAV id.

    Raises CredentialError (one line) for a missing directory or role, a role that does not
    fit the command, a plain tcp endpoint, or ``--uavs`` > 1 with a UAV's role (one UAV's
    certificate is one UAV; a group role ``uavs-i-j`` flies exactly ``--uavs`` j - i + 1)."""
    root = getattr(args, "credentials", None)
    if root is None:
        return
    if getattr(args, "zenoh_config", None) is not None:
        raise CredentialError("--credentials and --zenoh-config exclude each other")
    for opt in ("connect", "listen"):
        for e in getattr(args, opt, None) or []:
            if not e.startswith("tls/"):
                raise CredentialError(
                    f"--{opt} {e}: with --credentials every endpoint is tls/<host>:<port>"
                )
    role = getattr(args, "credentials_role", None) or default_role(
        command, getattr(args, "id", 0), getattr(args, "role", "follower")
    )
    if command == "agent" and (span := uav_range_of_role(role)) is not None:
        first, last = span
        if int(getattr(args, "uavs", 1) or 1) != last - first + 1:
            raise CredentialError(
                f"--uavs: got {getattr(args, 'uavs', 1)}; --credentials-role {role} flies "
                f"UAVs {first}..{last} (--uavs {last - first + 1})"
            )
        if args.id and args.id != first:
            raise CredentialError(f"--id {args.id} does not match --credentials-role {role}")
        if (args.role == "leader") != (first == 1):
            raise CredentialError(
                f"--credentials-role {role}: the leader is UAV 1 (a group from 1 is the "
                "leader's), a follower group starts later"
            )
        # The first asks for its id; the rest ask first+1, ... (a leader's: the plant's next,
        # 2, 3, ... when no other agent joins meanwhile, as under `swarm up`).
        args.id = 0 if first == 1 else first
    elif command == "agent":
        uid = uav_id_of_role(role)
        if uid is None:
            raise CredentialError(
                f"--credentials-role: got {role!r}; an agent flies with a UAV's role, uav-K "
                "(or a group's, uavs-I-J)"
            )
        if int(getattr(args, "uavs", 1) or 1) > 1:
            raise CredentialError(
                "--uavs: got more than 1 with --credentials; one UAV's credentials admit only "
                "its own keys (start one agent process per UAV)"
            )
        if args.id and args.id != uid:
            raise CredentialError(f"--id {args.id} does not match --credentials-role {role}")
        if (args.role == "leader") != (uid == 1):
            raise CredentialError(
                f"--credentials-role {role}: the leader is UAV 1 (uav-1), a follower any other"
            )
        args.id = 0 if uid == 1 else uid  # the plant refuses a requested id 1
    elif command == "router" and role != "router":
        raise CredentialError(f"--credentials-role: got {role!r}; the router's role is router")
    elif command != "router" and role == "router":
        raise CredentialError("--credentials-role router is the router's, not a client's")
    try:
        tmp = Path(tempfile.mkdtemp(prefix="swarm-credentials-"))  # 0700
    except OSError as exc:
        raise CredentialError(f"--credentials: no private temporary directory: {exc}") from None
    atexit.register(shutil.rmtree, tmp, True)
    args.zenoh_config = write_role_config(root, role, tmp)
    args.credentials_role = role
    if command != "router":
        args.mode = "client"
        args.listen = []


def add_parser(sub: Any) -> None:
    """``swarm credentials init DIR ...`` on the CLI's subparsers."""
    p = sub.add_parser(
        "credentials",
        help="make a certificate authority, per-role certificates and Zenoh configs (TLS, ACL)",
        description="Issue the credentials of a secured bus (docs/security.md): a CA, a "
        "certificate and key per role and each role's Zenoh config; the router's enforces "
        "which role may publish and read what.",
    )
    p.add_argument("action", choices=("init",), help="init: write a new credential set")
    p.add_argument("dir", type=Path, metavar="DIR", help="new (or empty) directory")
    p.add_argument("--uavs", type=int, required=True, metavar="N", help=f"UAVs (1..{MAX_UAVS})")
    p.add_argument("--run", default="*", metavar="RUN_ID", help="admitted run id (default '*')")
    p.add_argument(
        "--host",
        action="append",
        default=[],
        metavar="NAME",
        help="another name or address of the router for its certificate (repeatable)",
    )
    p.add_argument(
        "--days", type=int, default=DEFAULT_DAYS, help=f"validity in days (1..{MAX_DAYS})"
    )
    p.add_argument(
        "--config-root",
        type=Path,
        metavar="PATH",
        help="absolute path of DIR where the processes run (e.g. a container's mount point), "
        "for the file paths in the zenoh.json5 files (default: DIR)",
    )
