"""An authenticated, authorised swarm bus: Zenoh over mutual TLS, with access control that
every participant enforces on what it receives.

Each participant has a certificate from the swarm's CA, its common name saying who it is:
``vehicle-N.<swarm>``, ``ground.<swarm>`` (the ground station) and ``world.<swarm>`` (the
simulator's world, in simulation only). A link opens only between holders of certificates
from that CA (``enable_mtls``); a plain TCP peer or a certificate from another CA opens no
session. Then ``access_control`` (``default_permission: deny``) lets each identity put only
its own keys:

- vehicle N: ``state/N``, ``detection/N``, ``plan/N``, ``status/N``, ``perception/N`` and
  its liveliness token ``alive/N``;
- the ground station: ``command``;
- the world: its ``sim/<swarm>/**`` topics and the emulated sensor returns.

Everyone may subscribe to the swarm's keys. The rules are ingress rules, and every peer
carries them: in a peer mesh a message comes straight from its sender, so a router's rules
alone would not see it. (What a participant sends is allowed: the receiver decides.)
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from flightsw.keys import (
    alive_key,
    command_key,
    detection_key,
    perception_key,
    plan_key,
    state_key,
    status_key,
)
from flightsw.zenoh_config import CONNECT_RETRY, KEEP_ALIVES_PER_LEASE, LEASE_MS

ALL_MESSAGES = [
    "put",
    "delete",
    "declare_subscriber",
    "query",
    "reply",
    "declare_queryable",
    "liveliness_token",
    "liveliness_query",
    "declare_liveliness_subscriber",
]
LISTENING = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query", "query"]


def vehicle_name(swarm: str, vehicle_id: int) -> str:
    return f"vehicle-{vehicle_id}.{swarm}"


def ground_name(swarm: str) -> str:
    return f"ground.{swarm}"


def world_name(swarm: str) -> str:
    return f"world.{swarm}"


def participant_names(swarm: str, vehicles: int) -> list[str]:
    """Every certificate's common name: the vehicles, the ground station, the world."""
    return [
        *(vehicle_name(swarm, i) for i in range(1, vehicles + 1)),
        ground_name(swarm),
        world_name(swarm),
    ]


def access_control(swarm: str, vehicles: int) -> dict[str, Any]:
    """The ``access_control`` section every participant of ``swarm`` carries."""
    rules: list[dict[str, Any]] = [
        {
            "id": "listen",
            "messages": LISTENING,
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [f"flightsw/{swarm}/**", f"sim/{swarm}/**"],
        },
        {
            "id": "send",
            "messages": ALL_MESSAGES,
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": ["**"],
        },
        {
            "id": "ground",
            "messages": ["put"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [command_key(swarm)],
        },
        {
            "id": "world",
            "messages": ["put"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [f"sim/{swarm}/**"],
        },
    ]
    subjects: list[dict[str, Any]] = [
        {"id": "ground", "cert_common_names": [ground_name(swarm)]},
        {"id": "world", "cert_common_names": [world_name(swarm)]},
    ]
    policies: list[dict[str, Any]] = [
        {"id": "ground", "rules": ["listen", "send", "ground"], "subjects": ["ground"]},
        {"id": "world", "rules": ["listen", "send", "world"], "subjects": ["world"]},
    ]
    for i in range(1, vehicles + 1):
        own = [
            k(swarm, i) for k in (state_key, detection_key, plan_key, status_key, perception_key)
        ]
        rules.append(
            {
                "id": f"vehicle-{i}",
                "messages": ["put"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": own,
            }
        )
        rules.append(
            {
                "id": f"vehicle-{i}-alive",
                "messages": ["liveliness_token"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [alive_key(swarm, i)],
            }
        )
        subjects.append({"id": f"vehicle-{i}", "cert_common_names": [vehicle_name(swarm, i)]})
        policies.append(
            {
                "id": f"vehicle-{i}",
                "subjects": [f"vehicle-{i}"],
                "rules": ["listen", "send", f"vehicle-{i}", f"vehicle-{i}-alive"],
            }
        )
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def participant_config(
    *,
    swarm: str,
    vehicles: int,
    name: str,
    certs_dir: Path,
    listen: Sequence[str],
    connect: Sequence[str],
) -> dict[str, Any]:
    """The Zenoh config of participant ``name`` (a common name of
    :func:`participant_names`): a peer on TLS endpoints (``tls/HOST:PORT``) with mutual
    authentication by the swarm's CA, and the swarm's access control."""
    certs = certs_dir.resolve()
    key, cert = str(certs / f"{name}.key"), str(certs / f"{name}.pem")
    return {
        "mode": "peer",
        "listen": {"endpoints": list(listen)},
        "connect": {
            "endpoints": list(connect),
            "timeout_ms": -1,
            "exit_on_failure": False,
            "retry": dict(CONNECT_RETRY),
        },
        "scouting": {"delay": 0, "multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "transport": {
            "link": {
                "tx": {"lease": LEASE_MS, "keep_alive": KEEP_ALIVES_PER_LEASE},
                "tls": {
                    "root_ca_certificate": str(certs / "ca.pem"),
                    "enable_mtls": True,
                    "listen_private_key": key,
                    "listen_certificate": cert,
                    "connect_private_key": key,
                    "connect_certificate": cert,
                    "verify_name_on_connect": False,
                },
            },
            "shared_memory": {"enabled": False},
        },
        "access_control": access_control(swarm, vehicles),
    }
