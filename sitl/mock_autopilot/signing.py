"""MAVLink 2 message signing, as PX4 does it.

Modelled on PX4's ``src/modules/mavlink/mavlink_sign_control.cpp`` (the spec-aligned signing
of PX4 v1.18, which replaced ``MAV_SIGN_CFG``):

- Without a key everything is accepted, signed or not, and nothing is signed.
- A ``SETUP_SIGNING`` addressed to the vehicle sets the key and initial timestamp (trust on
  first use: with no key active it may come unsigned). The key is stored, 32 bytes of key
  and 8 of timestamp (PX4's unversioned record), so it survives a restart.
- With a key active the vehicle signs what it sends and rejects every unsigned message
  except ``HEARTBEAT`` and ``RADIO_STATUS`` (``ADSB_VEHICLE`` and ``COLLISION`` too, on a
  link configured for a traffic receiver, which the mock does not have). A bad signature,
  or a timestamp older than the stream's last, is rejected like an unsigned message.
  Changing the key then takes a signed ``SETUP_SIGNING``: an unsigned one is rejected on
  arrival like any other unsigned message.
- A blank key (all zeros, timestamp 0) turns signing off; from an active key only when
  signed, for the same reason.

Signature checking, timestamps and the per-stream replay window are pymavlink's
(``MAVLink.check_signature``), the same algorithm as the C library PX4 links.
"""

from __future__ import annotations

import logging
import os
import struct
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

log = logging.getLogger(__name__)

KEY_LENGTH = 32
UNSIGNED_ACCEPTED = frozenset({mav.MAVLINK_MSG_ID_HEARTBEAT, mav.MAVLINK_MSG_ID_RADIO_STATUS})
"""What PX4 takes unsigned on every link while signing is on (``unsigned_messages``)."""


class VehicleSigning:
    """One vehicle's signing: its key (stored in ``key_file`` if given), and the two
    pymavlink objects it configures, the one that decodes what arrives and the one that
    packs what the vehicle sends."""

    def __init__(self, sysid: int, key_file: Path | None = None) -> None:
        self.sysid = sysid
        self.key_file = key_file
        self.key = bytes(KEY_LENGTH)
        self.timestamp = 0
        self._decoder: mav.MAVLink | None = None
        self._encoder: mav.MAVLink | None = None
        if key_file is not None and key_file.exists():
            record = key_file.read_bytes()
            if len(record) == KEY_LENGTH + 8:
                self.key = record[:KEY_LENGTH]
                (self.timestamp,) = struct.unpack("<Q", record[KEY_LENGTH:])
            else:
                log.error("vehicle %d: signing key file %s is not a key record", sysid, key_file)

    @property
    def active(self) -> bool:
        return self.timestamp != 0 or any(self.key)

    def attach(self, decoder: mav.MAVLink, encoder: mav.MAVLink) -> None:
        self._decoder, self._encoder = decoder, encoder
        self._apply()

    def setup(self, msg: mav.MAVLink_setup_signing_message) -> str:
        """Handle a ``SETUP_SIGNING`` that reached the vehicle (so it passed the signing
        checks: unsigned only if no key was active). Returns what happened."""
        self.key = bytes(msg.secret_key)[:KEY_LENGTH].ljust(KEY_LENGTH, b"\0")
        self.timestamp = int(msg.initial_timestamp)
        self._store()
        self._apply()
        result = "key accepted" if self.active else "disabled"  # a blank key turns it off
        log.info("vehicle %d: MAVLink signing %s", self.sysid, result)
        return result

    def _apply(self) -> None:
        """Checks on what arrives (the decoder), signatures on what is sent (the encoder)."""
        for m in (self._decoder, self._encoder):
            if m is None:
                continue
            signing = m.signing
            signing.secret_key = self.key if self.active else None
            signing.allow_unsigned_callback = _accept_unsigned if self.active else None
            signing.timestamp = max(signing.timestamp, self.timestamp)
            signing.link_id = 0
            signing.sign_outgoing = self.active and m is self._encoder

    def _store(self) -> None:
        if self.key_file is None:
            return
        self.key_file.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.key_file.with_suffix(".tmp")
        fd = os.open(tmp, os.O_CREAT | os.O_WRONLY | os.O_TRUNC, 0o600)
        with os.fdopen(fd, "wb") as f:
            f.write(self.key + struct.pack("<Q", self.timestamp))
        tmp.replace(self.key_file)


def _accept_unsigned(_mav: mav.MAVLink, msg_id: int) -> bool:
    return msg_id in UNSIGNED_ACCEPTED
