"""Ground truth of the mock vehicles on Zenoh: ``sim/<swarm>/truth/<id>``.

Each sample is a JSON :class:`TruthMsg` (schema version :data:`TRUTH_SCHEMA_VERSION`): the
vehicle's true position and velocity in the swarm frame (local NED at the scenario origin),
unaffected by injected sensor failures. The session's config comes from
:func:`flightsw.zenoh_config.endpoints_config`: peer mode without scouting, talking only to
the endpoints it is given, unless a config file says otherwise.
"""

from __future__ import annotations

import logging
from typing import Protocol

import msgspec

from flightsw.keys import truth_key

log = logging.getLogger(__name__)

TRUTH_SCHEMA_VERSION = 1


class TruthMsg(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    v: int
    id: int
    t_s: float
    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]


_encoder = msgspec.json.Encoder()
_decoder = msgspec.json.Decoder(TruthMsg)


def encode_truth(msg: TruthMsg) -> bytes:
    return _encoder.encode(msg)


def decode_truth(payload: bytes) -> TruthMsg:
    """Parse and validate a truth sample (raises :class:`msgspec.ValidationError`)."""
    msg = _decoder.decode(payload)
    if msg.v != TRUTH_SCHEMA_VERSION:
        raise msgspec.ValidationError(f"truth schema v{msg.v}, expected v{TRUTH_SCHEMA_VERSION}")
    return msg


class TruthPublisher(Protocol):
    def publish(self, msg: TruthMsg) -> None: ...

    def close(self) -> None: ...


class NullTruthPublisher:
    def publish(self, msg: TruthMsg) -> None:
        return None

    def close(self) -> None:
        return None


class ZenohTruthPublisher:
    """One Zenoh session, one publisher per vehicle key."""

    def __init__(self, swarm: str, vehicle_ids: list[int], config) -> None:
        import zenoh

        self._session = zenoh.open(config)
        self._pubs = {
            vid: self._session.declare_publisher(truth_key(swarm, vid)) for vid in vehicle_ids
        }
        self._subs: list = []
        log.info("publishing ground truth on %s", truth_key(swarm, "*"))

    def publish(self, msg: TruthMsg) -> None:
        self._pubs[msg.id].put(encode_truth(msg))

    def on_start(self, swarm: str, callback) -> None:
        """Call ``callback(epoch_unix_s)`` when the ground station's ``start`` command comes
        (the mission clock of the ADS-B traffic); other commands and garbage are ignored."""
        from flightsw.keys import command_key
        from flightsw.wire import CommandMsg, decode_command

        def on_command(sample) -> None:
            cmd = decode_command(bytes(sample.payload.to_bytes()))
            if isinstance(cmd, CommandMsg) and cmd.command == "start" and cmd.epoch_unix_s:
                callback(cmd.epoch_unix_s)

        self._subs.append(self._session.declare_subscriber(command_key(swarm), on_command))

    def close(self) -> None:
        for sub in self._subs:
            sub.undeclare()
        for pub in self._pubs.values():
            pub.undeclare()
        self._pubs.clear()
        self._session.close()
