"""A ground station on the GCS port, speaking MAVLink through a plain UDP socket: for
commands MAVSDK has no call for, such as a failure injected into a running stack
(:mod:`sitl.launcher`) and the mock autopilot's tests."""

from __future__ import annotations

import collections
import socket
import time
from collections.abc import Callable

from pymavlink.dialects.v20 import common as mav

from sitl.mock_autopilot.params import decode_bytewise, encode_bytewise


class GcsLink:
    """A ground station on the GCS port, speaking MAVLink through a plain UDP socket.

    Vehicles' heartbeats arrive here from each vehicle's own socket; the station remembers
    that address per system id and sends to it.
    """

    def __init__(self, port: int, sysid: int = 255) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=190)
        self.mav.robust_parsing = True
        self.addr: dict[int, tuple[str, int]] = {}
        self._pending: collections.deque[mav.MAVLink_message] = collections.deque()

    def close(self) -> None:
        self.sock.close()

    def pump(self, duration_s: float = 0.1) -> list[mav.MAVLink_message]:
        """Receive for ``duration_s``; the messages are queued for :meth:`wait`."""
        got = []
        end = time.monotonic() + duration_s
        while time.monotonic() < end:
            try:
                data, addr = self.sock.recvfrom(65535)
            except TimeoutError:
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_type() == "BAD_DATA":
                    continue
                self.addr.setdefault(msg.get_srcSystem(), addr)
                got.append(msg)
        self._pending.extend(got)
        return got

    def wait(
        self, pred: Callable[[mav.MAVLink_message], bool], timeout_s: float, what: str
    ) -> mav.MAVLink_message:
        end = time.monotonic() + timeout_s
        while True:
            while self._pending:
                msg = self._pending.popleft()
                if pred(msg):
                    return msg
            if time.monotonic() >= end:
                raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")
            self.pump(0.05)

    def forget(self) -> None:
        """Drop the messages received so far (so a wait sees only newer ones)."""
        self.pump(0.0)
        self._pending.clear()

    def wait_vehicle(self, sysid: int, timeout_s: float = 10.0) -> tuple[str, int]:
        self.wait(
            lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid,
            timeout_s,
            f"heartbeat of system {sysid}",
        )
        return self.addr[sysid]

    def send(self, sysid: int, msg: mav.MAVLink_message) -> None:
        self.sock.sendto(msg.pack(self.mav), self.addr[sysid])
        self.mav.seq = (self.mav.seq + 1) % 256

    def heartbeat(self, sysid: int) -> None:
        """A ground station's HEARTBEAT (MAV_TYPE_GCS) to ``sysid``, which PX4 needs to arm."""
        self.send(sysid, self.mav.heartbeat_encode(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID,
                                                   0, 0, mav.MAV_STATE_ACTIVE))  # fmt: skip

    def send_raw(self, sysid: int, data: bytes) -> None:
        self.sock.sendto(data, self.addr[sysid])

    def command(self, sysid: int, command: int, *params: float, target: int | None = None):
        """COMMAND_LONG to ``sysid``; returns its COMMAND_ACK."""
        p = [*params, *([0.0] * (7 - len(params)))]
        self.send(
            sysid,
            self.mav.command_long_encode(sysid if target is None else target, 1, command, 0, *p),
        )
        return self.wait(
            lambda m: (
                m.get_type() == "COMMAND_ACK"
                and m.get_srcSystem() == sysid
                and m.command == command
            ),
            3.0,
            f"COMMAND_ACK of {command} from {sysid}",
        )

    def set_param(self, sysid: int, name: str, value: float, param_type: int) -> float:
        """PARAM_SET to ``sysid`` (integers bytewise, as PX4 reads them); returns the value
        its PARAM_VALUE reports."""
        wire = encode_bytewise(param_type, value)
        self.send(sysid, self.mav.param_set_encode(sysid, 1, name.encode(), wire, param_type))
        reply = self.wait(
            lambda m: (
                m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == sysid and m.param_id == name
            ),
            3.0,
            f"PARAM_VALUE of {name} from {sysid}",
        )
        return decode_bytewise(reply.param_type, reply.param_value)
