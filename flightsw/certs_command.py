"""``flightsw certs``: a CA and one certificate per participant of a swarm, with each
participant's Zenoh config for the authenticated bus (:mod:`flightsw.secure_bus`).

For tests and first deployments. ``ca.key`` signs every certificate: keep it off the
vehicles (only ``ca.pem``, a participant's own ``.pem``/``.key`` and its config go onto its
computer). Rotating means running this again and replacing the files on every participant.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from flightsw.errors import UsageError
from flightsw.secure_bus import (
    ground_name,
    participant_config,
    participant_names,
    vehicle_name,
    world_name,
)
from flightsw.zenoh_config import DEFAULT_BASE_PORT, Participants, dialled


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--swarm", required=True, help="the swarm's name (the scenario's name)")
    parser.add_argument("--vehicles", type=int, required=True, help="how many vehicles")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR")
    parser.add_argument("--days", type=int, default=365, help="how long the certificates last")
    parser.add_argument(
        "--host",
        default="127.0.0.1",
        help="where every participant listens, for the configs written "
        "(one machine; edit the endpoints for several)",
    )
    parser.add_argument(
        "--base-port",
        type=int,
        default=DEFAULT_BASE_PORT,
        help="participant k listens on this + k, as on loopback",
    )


def run(args: argparse.Namespace) -> int:
    if not 1 <= args.vehicles <= 256:
        raise UsageError(f"--vehicles {args.vehicles}: must be in 1..256")
    if not 1 <= args.days <= 3650:
        raise UsageError(f"--days {args.days}: must be in 1..3650")
    written = write_swarm(args.out, args.swarm, args.vehicles, args.days, args.host, args.base_port)
    print(f"wrote {len(written)} files to {args.out} (keep ca.key off the vehicles)")
    return 0


def write_swarm(
    out: Path,
    swarm: str,
    vehicles: int,
    days: int = 365,
    host: str = "127.0.0.1",
    base_port: int = DEFAULT_BASE_PORT,
) -> list[Path]:
    """The CA, every participant's key and certificate, and its Zenoh config."""
    out.mkdir(parents=True, exist_ok=True)
    ca_key, ca_cert = make_ca(f"flightsw CA {swarm}", days)
    written = [_write_key(out / "ca.key", ca_key), _write(out / "ca.pem", _pem_cert(ca_cert))]
    numbers = Participants(vehicles)
    number = {vehicle_name(swarm, i): numbers.agent(i) for i in range(1, vehicles + 1)}
    number[ground_name(swarm)] = numbers.ground_station
    number[world_name(swarm)] = numbers.world
    for name in [*participant_names(swarm, vehicles), f"router.{swarm}"]:  # and a zenohd's
        key, cert = make_certificate(name, ca_key, ca_cert, days)
        written.append(_write_key(out / f"{name}.key", key))
        written.append(_write(out / f"{name}.pem", _pem_cert(cert)))
    for name, k in number.items():
        listen = [f"tls/{host}:{base_port + k}"]
        connect = [f"tls/{host}:{base_port + j}" for j in dialled(k, list(number.values()))]
        conf = participant_config(
            swarm=swarm, vehicles=vehicles, name=name, certs_dir=out, listen=listen, connect=connect
        )
        written.append(_write(out / "zenoh" / f"{name}.json5", json.dumps(conf, indent=2)))
    return written


def make_ca(name: str, days: int):
    key = ec.generate_private_key(ec.SECP256R1())
    subject = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)])
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(subject)
        .issuer_name(subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(
                digital_signature=True,
                key_cert_sign=True,
                crl_sign=True,
                content_commitment=False,
                key_encipherment=False,
                data_encipherment=False,
                key_agreement=False,
                encipher_only=False,
                decipher_only=False,
            ),
            critical=True,
        )
        .sign(key, hashes.SHA256())
    )
    return key, cert


def make_certificate(name: str, ca_key, ca_cert, days: int):
    """A key and a certificate with common name ``name`` (also its DNS name), for both ends
    of a TLS link, signed by the CA."""
    key = ec.generate_private_key(ec.SECP256R1())
    now = datetime.datetime.now(datetime.UTC)
    cert = (
        x509.CertificateBuilder()
        .subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, name)]))
        .issuer_name(ca_cert.subject)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(now - datetime.timedelta(minutes=5))
        .not_valid_after(now + datetime.timedelta(days=days))
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(x509.SubjectAlternativeName([x509.DNSName(name)]), critical=False)
        .add_extension(
            x509.ExtendedKeyUsage(
                [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
            ),
            critical=False,
        )
        .sign(ca_key, hashes.SHA256())
    )
    return key, cert


def _pem_cert(cert) -> str:
    return cert.public_bytes(serialization.Encoding.PEM).decode()


def _write_key(path: Path, key) -> Path:
    pem = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(pem)
    return path


def _write(path: Path, text: str) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text)
    return path
