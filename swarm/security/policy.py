"""The bus's access-control policy: which role may send and receive what, as Zenoh ACL JSON.

The router enforces it (``access_control`` in the router's config), per transport, on the
certificate common name (CN) of the client at the other end. Every process is a Zenoh client
of the router, so every message crosses it; the default is deny.

A role's rights, with ``R`` the run id (``*``: any run) and ``k`` a UAV id:

=========  ==================================================  ==================================
role       may send (ingress at the router)                     may receive (egress)
=========  ==================================================  ==================================
plant      put ``uav/*/measurement``, ``plant/{state,topology,  put ``uav/*/command``; queries on
           summary,scenario}``, ``faults``; queryables and      ``plant/{join,topology}``
           replies on ``plant/{join,topology}``; token
           ``alive/plant``; subscribe ``uav/*/command``
uav-k      put ``uav/k/{command,state,trace}``, ``faults``;     put ``uav/k/measurement``,
           token ``alive/uav/k``; subscribe                     ``uav/*/state``,
           ``uav/k/measurement``, ``uav/*/state``,              ``plant/{topology,summary}``;
           ``plant/{topology,summary}``; query                  replies on ``plant/{join,topology}``
           ``plant/{join,topology}``
recorder,  subscribe ``swarm/R/**``                             put ``swarm/R/**``
viewer
=========  ==================================================  ==================================

A group role ``uavs-i-j`` (one agent process flying UAVs i..j, issued by ``swarm up
--uavs-per-agent``) has uav-k's rights for each k in i..j at once.

Every role may also subscribe to liveliness on ``alive/**`` and see every token, and is told
of every subscriber and queryable of its run (declarations are metadata: without them a
client's publisher does not know that anyone listens). Nothing else passes: no ``delete``, no
liveliness queries, nothing outside ``swarm/R/``.

Pure Python (no zenoh import): :func:`access_control` returns the dict the router's JSON5
config holds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, Final

__all__ = ["ROLES_FIXED", "access_control", "group_role", "uav_role"]

ROLES_FIXED: Final = ("router", "plant", "recorder", "viewer")
"""The roles besides the UAVs (``uav-1`` .. ``uav-N``)."""


def uav_role(uav_id: int) -> str:
    """The role (and certificate CN) of UAV ``uav_id``: ``uav-<id>``."""
    return f"uav-{uav_id}"


def group_role(first: int, last: int) -> str:
    """The role (and certificate CN) of one process flying UAVs ``first``..``last``:
    ``uavs-<first>-<last>``."""
    return f"uavs-{first}-{last}"


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rule_id,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": key_exprs,
    }


_UAV_RULES: Final = ("put-in", "token-in", "sub-in", "put-out")


def _uav_rules(p: str, role: str, uav_ids: list[int]) -> list[dict[str, Any]]:
    """The rules of a role that flies ``uav_ids``: their keys, and no other UAV's."""
    us = [f"{p}/uav/{uid}" for uid in uav_ids]
    puts = [f"{u}/{leaf}" for u in us for leaf in ("command", "state", "trace")]
    tokens = [f"{p}/alive/uav/{uid}" for uid in uav_ids]
    measurements = [f"{u}/measurement" for u in us]
    return [
        _rule(f"{role}-put-in", "ingress", ["put"], [*puts, f"{p}/faults"]),
        _rule(f"{role}-token-in", "ingress", ["liveliness_token"], tokens),
        _rule(f"{role}-sub-in", "ingress", ["declare_subscriber"], measurements),
        _rule(f"{role}-put-out", "egress", ["put"], measurements),
    ]


def access_control(
    run: str, uav_ids: list[int], groups: Mapping[str, Sequence[int]] | None = None
) -> dict[str, Any]:
    """The router's ``access_control`` section for run pattern ``run`` and these UAVs.

    Parameters
    ----------
    run : str
        A run id, or ``*`` for every run (already validated by the caller).
    uav_ids : list of int
        The UAV ids that get a role ``uav-<id>`` of their own.
    groups : mapping of str to sequence of int, optional
        Group roles (:func:`group_role`) and the UAV ids each flies: one agent process with
        several UAVs (``swarm up --uavs-per-agent``) holds one certificate for all of them,
        admitted to exactly their keys.
    """
    groups = dict(groups or {})
    p = f"swarm/{run}"
    plant_q = [f"{p}/plant/join", f"{p}/plant/topology"]
    # What every role is told about: declarations and liveliness of its run.
    meta = [
        _rule("meta-out-decl", "egress", ["declare_subscriber", "declare_queryable"], [f"{p}/**"]),
        _rule("alive-out", "egress", ["liveliness_token"], [f"{p}/alive/**"]),
        _rule("alive-sub-in", "ingress", ["declare_liveliness_subscriber"], [f"{p}/alive/**"]),
    ]
    rules = [*meta]
    rules += [
        _rule(
            "plant-put-in",
            "ingress",
            ["put"],
            [
                f"{p}/uav/*/measurement",
                f"{p}/plant/state",
                f"{p}/plant/topology",
                f"{p}/plant/summary",
                f"{p}/plant/scenario",
                f"{p}/faults",
            ],
        ),
        _rule("plant-serve-in", "ingress", ["declare_queryable", "reply"], plant_q),
        _rule("plant-token-in", "ingress", ["liveliness_token"], [f"{p}/alive/plant"]),
        _rule("plant-sub-in", "ingress", ["declare_subscriber"], [f"{p}/uav/*/command"]),
        _rule("plant-put-out", "egress", ["put"], [f"{p}/uav/*/command"]),
        _rule("plant-query-out", "egress", ["query"], plant_q),
        _rule("watch-sub-in", "ingress", ["declare_subscriber"], [f"{p}/**"]),
        _rule("watch-put-out", "egress", ["put"], [f"{p}/**"]),
        # Shared by every UAV: what a follower reads of the others, and the plant's answers.
        _rule(
            "uav-sub-in",
            "ingress",
            ["declare_subscriber"],
            [f"{p}/uav/*/state", f"{p}/plant/topology", f"{p}/plant/summary"],
        ),
        _rule(
            "uav-put-out",
            "egress",
            ["put"],
            [f"{p}/uav/*/state", f"{p}/plant/topology", f"{p}/plant/summary"],
        ),
        _rule("uav-query-in", "ingress", ["query"], plant_q),
        _rule("uav-reply-out", "egress", ["reply"], plant_q),
    ]
    subjects = [{"id": role, "cert_common_names": [role]} for role in ROLES_FIXED[1:]]
    policies = [
        {
            "id": "plant",
            "subjects": ["plant"],
            "rules": [
                *(r["id"] for r in meta),
                "plant-put-in",
                "plant-serve-in",
                "plant-token-in",
                "plant-sub-in",
                "plant-put-out",
                "plant-query-out",
            ],
        },
        {
            "id": "watchers",
            "subjects": ["recorder", "viewer"],
            "rules": [*(r["id"] for r in meta), "watch-sub-in", "watch-put-out"],
        },
    ]
    shared = [*(r["id"] for r in meta), "uav-sub-in", "uav-put-out", "uav-query-in"]
    shared.append("uav-reply-out")
    singles = [(uav_role(uid), [uid]) for uid in uav_ids]
    for role, ids in [*singles, *((g, list(u)) for g, u in groups.items())]:
        rules += _uav_rules(p, role, ids)
        subjects.append({"id": role, "cert_common_names": [role]})
        policies.append(
            {
                "id": role,
                "subjects": [role],
                "rules": [*shared, *(f"{role}-{r}" for r in _UAV_RULES)],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }
