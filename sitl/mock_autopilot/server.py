"""The mock autopilot process: N vehicles, their UDP links, one loop.

One thread runs everything: it waits on all vehicle sockets until the next physics tick,
handles what arrived, steps the :class:`~sitl.mock_autopilot.fleet.Fleet` at a fixed
simulation rate (``speedup`` times faster than the wall clock), and sends each vehicle's due
telemetry as one datagram per destination, as PX4 batches its MAVLink output.
"""

from __future__ import annotations

import contextlib
import logging
import selectors
import socket
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from flightsw.adsb import ADSB_REPORT_PERIOD_S
from flightsw.px4_ports import api_port, local_port
from sitl.mock_autopilot.endpoint import Outgoing, VehicleEndpoint
from sitl.mock_autopilot.fleet import Fleet
from sitl.mock_autopilot.geodesy import FleetGeodesy
from sitl.mock_autopilot.link import FrameDecoder, LinkCounters, UdpLink, split_frames
from sitl.mock_autopilot.params import ParamStore
from sitl.mock_autopilot.signing import VehicleSigning
from sitl.mock_autopilot.telemetry import Position
from sitl.mock_autopilot.traffic import AdsbTraffic
from sitl.mock_autopilot.truth import (
    TRUTH_SCHEMA_VERSION,
    NullTruthPublisher,
    TruthMsg,
    TruthPublisher,
)
from sitl.mock_autopilot.vehicle import Vehicle

log = logging.getLogger(__name__)

_MAX_CATCHUP_STEPS = 10


@dataclass(frozen=True)
class ServerConfig:
    spawn_ne_m: np.ndarray
    origin_lla: tuple[float, float, float]
    base_port: int = 14540
    local_base_port: int | None = None
    """Vehicle i listens on this + i (PX4's 14580 + i); None: any free port."""
    gcs_port: int | None = 14550
    host: str = "127.0.0.1"
    swarm: str = "mock"
    speedup: float = 1.0
    physics_rate_hz: float = 100.0
    truth_rate_hz: float = 25.0
    gps_fix_delay_s: float = 2.0
    param_overrides: dict[str, float] = field(default_factory=dict)
    signing_dir: Path | None = None
    """Where each vehicle keeps its MAVLink signing key (``vehicleN.key``); None: in memory."""

    @property
    def count(self) -> int:
        return len(self.spawn_ne_m)


class MockAutopilotServer:
    """Hosts ``config.count`` vehicles; :meth:`run` until :meth:`request_stop`."""

    def __init__(
        self,
        config: ServerConfig,
        truth: TruthPublisher | None = None,
        clock: Callable[[], float] = time.monotonic,
        traffic: AdsbTraffic | None = None,
    ) -> None:
        self.config = config
        self.clock = clock
        self.traffic = traffic
        """The obstacles' ADS-B broadcasts, forwarded by every vehicle (None: no traffic)."""
        self.truth = truth if truth is not None else NullTruthPublisher()
        self.geodesy = FleetGeodesy(config.origin_lla, config.spawn_ne_m)
        wall = clock()
        vehicles = []
        for i in range(config.count):
            overrides = {**config.param_overrides, "MAV_SYS_ID": i + 1}
            vehicles.append(
                Vehicle(i + 1, ParamStore(overrides), gps_fix_delay_s=config.gps_fix_delay_s)
            )
        self.fleet = Fleet(vehicles)
        self.endpoints = [VehicleEndpoint(v, self.geodesy, i, wall) for i, v in enumerate(vehicles)]
        self.links = [
            UdpLink(
                config.host,
                api_port(i, config.base_port),
                config.gcs_port,
                0 if config.local_base_port is None else local_port(i, config.local_base_port),
            )
            for i in range(config.count)
        ]
        self._decoders = [FrameDecoder() for _ in range(config.count)]
        for i, (ep, decoder) in enumerate(zip(self.endpoints, self._decoders, strict=True)):
            key_file = (
                None if config.signing_dir is None else config.signing_dir / f"vehicle{i + 1}.key"
            )
            ep.signing = VehicleSigning(i + 1, key_file)
            ep.signing.attach(decoder.mav, ep.enc.mav)
        self._dt = 1.0 / config.physics_rate_hz
        self.sim_time_s = 0.0
        self.steps = 0
        self._stop = False
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._next_heartbeat_gcs = wall
        self._next_truth = wall
        self._next_traffic = wall
        for i, link in enumerate(self.links):
            log.info(
                "vehicle %d: sysid %d, local %s:%d -> offboard %s:%d, gcs %s",
                i,
                i + 1,
                *link.local_address,
                *link.primary,
                link.gcs,
            )

    # ------------------------------------------------------------------ control
    def request_stop(self) -> None:
        """Ask :meth:`run` to return; safe to call from a signal handler."""
        self._stop = True
        with contextlib.suppress(OSError):
            self._wake_w.send(b"x")

    def close(self) -> None:
        for link in self.links:
            link.close()
        self._wake_r.close()
        self._wake_w.close()
        self.truth.close()

    def counters_summary(self) -> list[str]:
        lines = []
        for ep, link in zip(self.endpoints, self.links, strict=True):
            c = link.counters
            c.unhandled_msg = ep.unhandled
            c.rejected_setpoints = ep.rejected_setpoints
            lines.append(f"vehicle {ep.sysid} link: {c.summary()}")
            peak = ep.vehicle.peak_offboard_acc_m_s2
            lines.append(f"vehicle {ep.sysid}: peak offboard acceleration {peak:.3f} m/s^2")
        return lines

    # --------------------------------------------------------------------- loop
    def run(self) -> None:
        sel = selectors.DefaultSelector()
        for i, link in enumerate(self.links):
            sel.register(link.sock, selectors.EVENT_READ, i)
        sel.register(self._wake_r, selectors.EVENT_READ, -1)
        period = self._dt / self.config.speedup
        next_tick = self.clock()
        try:
            while not self._stop:
                timeout = max(0.0, next_tick - self.clock())
                for key, _ in sel.select(timeout):
                    if key.data < 0:
                        self._drain_wakeup()
                    else:
                        self._receive(key.data)
                now = self.clock()
                steps = 0
                while now >= next_tick and steps < _MAX_CATCHUP_STEPS:
                    self.steps += 1
                    self.sim_time_s = self.steps * self._dt
                    self.fleet.step(self.sim_time_s, self._dt)
                    next_tick += period
                    steps += 1
                if steps == _MAX_CATCHUP_STEPS and now >= next_tick:
                    next_tick = now + period  # too slow: drop sim time rather than spiral
                if steps:
                    self._send_telemetry(now)
        finally:
            sel.close()

    def _drain_wakeup(self) -> None:
        try:
            while self._wake_r.recv(64):
                pass
        except BlockingIOError:
            pass

    def _receive(self, i: int) -> None:
        link, ep, decoder = self.links[i], self.endpoints[i], self._decoders[i]
        wall = self.clock()
        for data, addr in link.receive():
            for out in handle_datagram(ep, decoder, link.counters, data, self.sim_time_s, wall):
                link.note_peer(addr, wall)
                if out is None or ep.vehicle.failures.link_off:
                    continue
                if out.reply:
                    link.send(b"".join(out.reply), [addr])
                if out.broadcast:
                    dests = link.peers(wall)
                    if addr not in dests:
                        dests.append(addr)
                    link.send(b"".join(out.broadcast), dests)

    def _send_telemetry(self, wall: float) -> None:
        now = self.sim_time_s
        lat, lon, alt = self.geodesy.local_to_lla(self.fleet.state.pos_ned_m)
        g = self.geodesy
        gcs_heartbeat = wall >= self._next_heartbeat_gcs
        if gcs_heartbeat:
            self._next_heartbeat_gcs = max(self._next_heartbeat_gcs + 1.0, wall - 1.0)
        traffic = []
        if self.traffic is not None and wall >= self._next_traffic:
            self._next_traffic = max(self._next_traffic + ADSB_REPORT_PERIOD_S, wall)
            traffic = self.traffic.reports(time.time())
        for i, (ep, link) in enumerate(zip(self.endpoints, self.links, strict=True)):
            pos = Position(
                float(lat[i]),
                float(lon[i]),
                float(alt[i]),
                float(g.home_lat[i]),
                float(g.home_lon[i]),
                float(g.home_alt[i]),
            )
            texts = ep.drain_statustext()
            frames = ep.telemetry(now, wall, pos)
            frames.extend(ep.enc.adsb_vehicle(r) for r in traffic)
            if ep.vehicle.failures.link_off:
                continue
            frames.extend(texts)
            if frames:
                link.send(b"".join(frames), link.peers(wall))
            if link.gcs is not None and (gcs_heartbeat or texts):
                gcs_frames = [ep.enc.heartbeat()] if gcs_heartbeat else []
                gcs_frames.extend(texts)
                if link.gcs not in link.peers(wall):
                    link.send(b"".join(gcs_frames), [link.gcs])
        if wall >= self._next_truth:
            self._next_truth = max(self._next_truth + 1.0 / self.config.truth_rate_hz, wall)
            self._publish_truth(lat, lon, alt)

    def _publish_truth(self, lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> None:
        swarm_pos = self.geodesy.lla_to_swarm(lat, lon, alt)
        vel = self.fleet.state.vel_ned_m_s
        for i, v in enumerate(self.fleet.vehicles):
            self.truth.publish(
                TruthMsg(
                    v=TRUTH_SCHEMA_VERSION,
                    id=v.sysid,
                    t_s=round(self.sim_time_s, 6),
                    pos_ned_m=(
                        float(swarm_pos[i, 0]),
                        float(swarm_pos[i, 1]),
                        float(swarm_pos[i, 2]),
                    ),
                    vel_ned_m_s=(float(vel[i, 0]), float(vel[i, 1]), float(vel[i, 2])),
                )
            )


def handle_datagram(
    ep: VehicleEndpoint,
    decoder: FrameDecoder,
    counters: LinkCounters,
    data: bytes,
    now_s: float,
    wall_s: float,
) -> Iterator[Outgoing | None]:
    """Handle one received datagram for vehicle ``ep``: per message addressed to it, what
    to send (None: dropped). Frames that do not decode, messages for others and well-formed
    messages with contents the vehicle cannot use (a ``ValueError``, ``OverflowError`` or
    ``ArithmeticError`` in :meth:`VehicleEndpoint.handle`) are counted in ``counters``;
    nothing else may escape (``tests/unit/test_fuzz_mock_mavlink.py``)."""
    for frame in split_frames(data, counters):
        msg = decoder.decode(frame, counters)
        if msg is None:
            continue
        if not ep.addressed_to_us(msg):
            counters.other_system += 1
            continue
        out: Outgoing | None = None
        try:
            out = ep.handle(msg, now_s, wall_s)
        except (ValueError, OverflowError, ArithmeticError) as exc:
            counters.malformed += 1
            log.debug("vehicle %d: %s dropped: %s", ep.sysid, msg.get_type(), exc)
        yield out
