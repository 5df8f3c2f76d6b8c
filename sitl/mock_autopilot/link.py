"""One vehicle's UDP link: the socket, MAVLink framing of datagrams, and drop counters.

As in PX4's multi-vehicle SITL (:mod:`flightsw.px4_ports`), instance ``i`` listens on its
own socket (``local_base_port + i``, PX4's 14580 + i), sends to the offboard API's port
``base_port + i`` (MAVSDK listens there with ``udpin://0.0.0.0:14540+i``; from instance 10
on all send to ``base_port + 9``) and heartbeats to the ground station port. Whoever sends
to the vehicle becomes a peer and gets its replies and telemetry as well (PX4 switches its
destination to the last sender instead).

Input never raises: a datagram is split into frames by their headers, and every frame that
is truncated, fails its CRC, has an unknown id or is addressed to another system is counted
and dropped.
"""

from __future__ import annotations

import errno
import logging
import socket
from collections.abc import Iterator
from dataclasses import asdict, dataclass

from pymavlink.dialects.v20 import common as mav

log = logging.getLogger(__name__)

Address = tuple[str, int]

_V2_MAGIC = 0xFD
_V1_MAGIC = 0xFE
_PEER_TIMEOUT_S = 10.0
_MAX_PEERS = 8


@dataclass
class LinkCounters:
    rx_datagrams: int = 0
    rx_messages: int = 0
    malformed: int = 0
    bad_crc: int = 0
    unknown_msg: int = 0
    rejected_unsigned: int = 0
    """Unsigned, badly signed or replayed frames refused while signing is on."""
    unhandled_msg: int = 0
    rejected_setpoints: int = 0
    other_system: int = 0
    tx_datagrams: int = 0
    tx_errors: int = 0

    @property
    def dropped(self) -> int:
        return (
            self.malformed + self.bad_crc + self.unknown_msg + self.rejected_unsigned
            + self.other_system
        )  # fmt: skip

    def summary(self) -> str:
        return " ".join(f"{k}={v}" for k, v in asdict(self).items())


def split_frames(datagram: bytes, counters: LinkCounters) -> Iterator[bytes]:
    """MAVLink v1/v2 frames in ``datagram``.

    Bytes between frames (junk, counted once per datagram) and a truncated last frame each
    count as malformed.
    """
    n = len(datagram)
    i = 0
    junk = False
    while i < n:
        magic = datagram[i]
        if magic not in (_V2_MAGIC, _V1_MAGIC):
            junk = True
            i += 1
            continue
        if magic == _V2_MAGIC:
            size = (
                10 + datagram[i + 1] + 2 + (13 if datagram[i + 2] & 0x01 else 0)
                if i + 3 <= n
                else n + 1
            )
        else:
            size = 6 + datagram[i + 1] + 2 if i + 2 <= n else n + 1
        if i + size > n:
            counters.malformed += 1  # truncated
            break
        yield datagram[i : i + size]
        i += size
    if junk:
        counters.malformed += 1


class FrameDecoder:
    """Decodes frames with pymavlink's checks (length, CRC with CRC_EXTRA)."""

    def __init__(self) -> None:
        self.mav = mav.MAVLink(None)
        self.mav.robust_parsing = True

    def decode(self, frame: bytes, counters: LinkCounters) -> mav.MAVLink_message | None:
        try:
            msg = self.mav.decode(bytearray(frame))
        except mav.MAVError as exc:
            if "signature" in str(exc):
                counters.rejected_unsigned += 1
            elif "CRC" in str(exc):
                counters.bad_crc += 1
            else:
                counters.malformed += 1
            return None
        except (ValueError, TypeError, IndexError, UnicodeDecodeError):
            counters.malformed += 1
            return None
        if isinstance(msg, mav.MAVLink_unknown) or msg.get_type() == "BAD_DATA":
            counters.unknown_msg += 1
            return None
        counters.rx_messages += 1
        return msg


class UdpLink:
    """The vehicle's socket, its fixed destinations and the peers it has heard from."""

    def __init__(
        self, host: str, primary_port: int, gcs_port: int | None, local_port: int = 0
    ) -> None:
        self.primary: Address = (host, primary_port)
        self.gcs: Address | None = (host, gcs_port) if gcs_port else None
        self.counters = LinkCounters()
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setblocking(False)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind((host, local_port))
        self._peers: dict[Address, float] = {}

    @property
    def local_address(self) -> Address:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def close(self) -> None:
        self.sock.close()

    def receive(self, limit: int = 256) -> Iterator[tuple[bytes, Address]]:
        for _ in range(limit):
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                return
            except OSError as exc:
                # ICMP port unreachable from an earlier send surfaces here on Linux.
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                raise
            self.counters.rx_datagrams += 1
            yield data, addr

    def note_peer(self, addr: Address, now_s: float) -> None:
        if addr in self._peers or len(self._peers) < _MAX_PEERS:
            self._peers[addr] = now_s

    def peers(self, now_s: float) -> list[Address]:
        """Primary destination plus peers heard from in the last few seconds."""
        stale = [a for a, t in self._peers.items() if now_s - t > _PEER_TIMEOUT_S]
        for a in stale:
            del self._peers[a]
        out = [self.primary]
        out.extend(a for a in self._peers if a != self.primary)
        return out

    def send(self, data: bytes, addrs: list[Address]) -> None:
        for addr in addrs:
            try:
                self.sock.sendto(data, addr)
                self.counters.tx_datagrams += 1
            except OSError:
                # Nobody listening (ECONNREFUSED) or a full buffer: UDP drops, so do we.
                self.counters.tx_errors += 1
