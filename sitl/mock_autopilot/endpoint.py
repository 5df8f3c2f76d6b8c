"""The MAVLink side of one vehicle: incoming messages to vehicle calls, replies and streams.

Sockets stay out of here: :meth:`VehicleEndpoint.handle` takes a decoded message and
returns the frames to send back, :meth:`VehicleEndpoint.telemetry` the frames that are due.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

from pymavlink.dialects.v20 import common as mav

from sitl.mock_autopilot.params import ParamError, decode_bytewise
from sitl.mock_autopilot.px4_modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Px4Mode
from sitl.mock_autopilot.signing import VehicleSigning
from sitl.mock_autopilot.telemetry import (
    MAV_COMP_ID_AUTOPILOT1,
    REQUESTABLE,
    Position,
    StreamSchedule,
    TelemetryEncoder,
)
from sitl.mock_autopilot.vehicle import Vehicle

log = logging.getLogger(__name__)

_FORCE_MAGIC = 21196.0
_GLOBAL_FRAMES = {
    mav.MAV_FRAME_GLOBAL_INT: "amsl",
    mav.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: "rel",
    mav.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: "rel",  # flat ground: terrain = home altitude
}
"""The frames PX4's receiver takes in SET_POSITION_TARGET_GLOBAL_INT
(``handle_message_set_position_target_global_int``); the others it rejects."""


@dataclass
class Outgoing:
    """Frames for the sender of the message (``reply``) and for every peer (``broadcast``)."""

    reply: list[bytes] = field(default_factory=list)
    broadcast: list[bytes] = field(default_factory=list)


@dataclass(frozen=True)
class Command:
    command: int
    params: tuple[float, float, float, float, float, float, float]
    source_system: int
    source_component: int


class VehicleEndpoint:
    """One vehicle's MAVLink protocol handling (commands, params, setpoints, streams)."""

    def __init__(self, vehicle: Vehicle, geodesy, index: int, now_wall_s: float) -> None:
        self.vehicle = vehicle
        self.geodesy = geodesy
        self.index = index
        self.enc = TelemetryEncoder(vehicle)
        self.streams = StreamSchedule(now_wall_s)
        self.unhandled = 0
        self.rejected_setpoints = 0
        self.signing: VehicleSigning | None = None
        self.log = logging.getLogger(f"{__name__}.{vehicle.sysid}")

    @property
    def sysid(self) -> int:
        return self.vehicle.sysid

    def addressed_to_us(self, msg: mav.MAVLink_message) -> bool:
        target = getattr(msg, "target_system", 0)
        comp = getattr(msg, "target_component", 0)
        return target in (0, self.sysid) and comp in (0, MAV_COMP_ID_AUTOPILOT1)

    # --------------------------------------------------------------- incoming
    def handle(self, msg: mav.MAVLink_message, now_s: float, wall_s: float) -> Outgoing:
        out = Outgoing()
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            cmd = Command(
                msg.command,
                (msg.param1, msg.param2, msg.param3, msg.param4, *_p567(msg)),
                msg.get_srcSystem(),
                msg.get_srcComponent(),
            )
            self._command(cmd, now_s, wall_s, out)
        elif kind == "COMMAND_INT":
            cmd = Command(
                msg.command,
                (msg.param1, msg.param2, msg.param3, msg.param4, *_xyz(msg)),
                msg.get_srcSystem(),
                msg.get_srcComponent(),
            )
            self._command(cmd, now_s, wall_s, out)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            accepted = self.vehicle.on_local_setpoint(
                now_s,
                msg.coordinate_frame,
                msg.type_mask,
                (msg.x, msg.y, msg.z),
                (msg.vx, msg.vy, msg.vz),
                (msg.afx, msg.afy, msg.afz),
                msg.yaw,
                msg.yaw_rate,
            )
            self._setpoint_result(accepted)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            self._global_setpoint(msg, now_s)
        elif kind == "PARAM_REQUEST_LIST":
            params = self.vehicle.params
            out.reply.extend(self.enc.param_value(params, n) for n in params.names)
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(msg, out)
        elif kind == "PARAM_SET":
            self._param_set(msg, out)
        elif kind == "PING":
            if msg.target_system == 0:
                out.reply.append(
                    self.enc.ping_reply(
                        msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()
                    )
                )
        elif kind == "HEARTBEAT":
            if msg.type == mav.MAV_TYPE_GCS:
                self.vehicle.gcs_heartbeat(now_s)
        elif kind == "SETUP_SIGNING" and self.signing is not None:
            self.signing.setup(msg)
        else:
            self.unhandled += 1
        return out

    # --------------------------------------------------------------- commands
    def _command(self, cmd: Command, now_s: float, wall_s: float, out: Outgoing) -> None:
        v = self.vehicle
        p = cmd.params
        extra: list[bytes] = []
        c = cmd.command
        if c == mav.MAV_CMD_COMPONENT_ARM_DISARM:
            force = abs(p[1] - _FORCE_MAGIC) < 0.5  # disarms in the air; arms with checks
            result = v.arm(now_s) if p[0] >= 0.5 else v.disarm(now_s, force)
        elif c == mav.MAV_CMD_NAV_TAKEOFF:
            result = v.takeoff(now_s, p[6], float(self.geodesy.home_alt[self.index]))
        elif c == mav.MAV_CMD_NAV_LAND:
            result = v.set_mode(Px4Mode(4, 6), now_s)
        elif c == mav.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            result = v.set_mode(Px4Mode(4, 5), now_s)
        elif c == mav.MAV_CMD_NAV_LOITER_UNLIM:
            result = v.set_mode(Px4Mode(4, 3), now_s)
        elif c == mav.MAV_CMD_DO_SET_MODE:
            if _as_int(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
                result = v.set_mode(Px4Mode.from_set_mode(p[1], p[2]), now_s)
            else:
                result = mav.MAV_RESULT_UNSUPPORTED
        elif c == mav.MAV_CMD_REQUEST_MESSAGE:
            result = self._request_message(_as_int(p[0]), now_s, extra)
        elif c == mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
            result = mav.MAV_RESULT_ACCEPTED
            extra.append(self.enc.autopilot_version())
        elif c == mav.MAV_CMD_SET_MESSAGE_INTERVAL:
            ok = math.isfinite(p[1]) and self.streams.set_interval(_as_int(p[0]), p[1], wall_s)
            result = mav.MAV_RESULT_ACCEPTED if ok else mav.MAV_RESULT_DENIED
        elif c == mav.MAV_CMD_GET_MESSAGE_INTERVAL:
            msg_id = _as_int(p[0])
            if 0 <= msg_id <= 0xFFFF:  # MESSAGE_INTERVAL's message_id is a uint16
                interval = min(self.streams.interval_us(msg_id), 2**31 - 1)  # an int32
                extra.append(self.enc.message_interval(msg_id, interval))
                result = mav.MAV_RESULT_ACCEPTED
            else:
                result = mav.MAV_RESULT_DENIED
        elif c == mav.MAV_CMD_INJECT_FAILURE:
            result = v.inject_failure(_as_int(p[0]), _as_int(p[1]))
        else:
            result = mav.MAV_RESULT_UNSUPPORTED
        self.log.debug("command %d -> result %d", c, result)
        out.reply.append(self.enc.command_ack(c, result, cmd.source_system, cmd.source_component))
        out.reply.extend(extra)

    def _request_message(self, msg_id: int, now_s: float, extra: list[bytes]) -> int:
        if msg_id not in REQUESTABLE:
            return mav.MAV_RESULT_UNSUPPORTED
        frame = self.build(msg_id, now_s, self.position())
        if frame is None:
            return mav.MAV_RESULT_DENIED  # e.g. HOME_POSITION before home is set
        extra.append(frame)
        return mav.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------- setpoints
    def _global_setpoint(self, msg: mav.MAVLink_message, now_s: float) -> None:
        alt_kind = _GLOBAL_FRAMES.get(msg.coordinate_frame)
        if alt_kind is None:
            self.vehicle.reject_frame(
                now_s, f"SET_POSITION_TARGET_GLOBAL_INT frame {msg.coordinate_frame} invalid"
            )
            self.rejected_setpoints += 1
            return
        lat, lon, alt = msg.lat_int * 1e-7, msg.lon_int * 1e-7, msg.alt
        if not (abs(lat) <= 90.0 and abs(lon) <= 180.0 and math.isfinite(alt)):
            self.rejected_setpoints += 1
            return
        if alt_kind == "rel":
            alt += float(self.geodesy.home_alt[self.index])
        local = self.geodesy.lla_to_local(self.index, lat, lon, alt)
        self._setpoint_result(
            self.vehicle.on_local_setpoint(
                now_s,
                mav.MAV_FRAME_LOCAL_NED,
                msg.type_mask,
                (float(local[0]), float(local[1]), float(local[2])),
                (msg.vx, msg.vy, msg.vz),
                (msg.afx, msg.afy, msg.afz),
                msg.yaw,
                msg.yaw_rate,
            )
        )

    def _setpoint_result(self, accepted: bool) -> None:
        if not accepted:
            self.rejected_setpoints += 1

    # ------------------------------------------------------------ parameters
    def _param_read(self, msg: mav.MAVLink_message, out: Outgoing) -> None:
        params = self.vehicle.params
        name = _param_name(msg.param_id)
        if msg.param_index >= 0:
            name = params.name_at(msg.param_index)
        if name is not None and name in params:
            out.reply.append(self.enc.param_value(params, name))

    def _param_set(self, msg: mav.MAVLink_message, out: Outgoing) -> None:
        params = self.vehicle.params
        name = _param_name(msg.param_id)
        if name not in params:
            self.log.info("PARAM_SET of unknown parameter %r ignored", name)
            return
        try:
            value = decode_bytewise(msg.param_type, msg.param_value)
            stored = self.vehicle.set_param(name, value, msg.param_type)
            self.log.info("param %s = %g", name, stored)
        except ParamError as exc:
            self.log.warning("PARAM_SET refused: %s", exc)
        # PX4 answers with the value now in force, to every link.
        out.broadcast.append(self.enc.param_value(params, name))

    # -------------------------------------------------------------- streaming
    def position(self) -> Position:
        g, i = self.geodesy, self.index
        lat, lon, alt = g.local_to_lla_one(i, self.vehicle.pos)
        return Position(
            lat,
            lon,
            alt,
            float(g.home_lat[i]),
            float(g.home_lon[i]),
            float(g.home_alt[i]),
        )

    def build(self, msg_id: int, now_s: float, pos: Position | None) -> bytes | None:
        """One message of this vehicle, or None if it has nothing to say (e.g. no fix)."""
        v, enc = self.vehicle, self.enc
        valid = v.position_valid(now_s)
        if msg_id == mav.MAVLINK_MSG_ID_HEARTBEAT:
            return enc.heartbeat()
        if msg_id == mav.MAVLINK_MSG_ID_SYS_STATUS:
            return enc.sys_status(now_s)
        if msg_id == mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE:
            return enc.extended_sys_state()
        if msg_id == mav.MAVLINK_MSG_ID_BATTERY_STATUS:
            return enc.battery_status()
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE:
            return enc.attitude(now_s)
        if msg_id == mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION:
            return enc.attitude_quaternion(now_s)
        if msg_id == mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return enc.autopilot_version()
        if msg_id == mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED:
            return enc.local_position_ned(now_s) if valid else None
        if pos is None:
            return None
        if msg_id == mav.MAVLINK_MSG_ID_GPS_RAW_INT:
            return enc.gps_raw_int(now_s, pos)
        if msg_id == mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT:
            return enc.global_position_int(now_s, pos) if valid else None
        if msg_id == mav.MAVLINK_MSG_ID_HOME_POSITION:
            return enc.home_position(pos) if v.home_set else None
        return None

    def telemetry(self, now_s: float, wall_s: float, pos: Position | None) -> list[bytes]:
        """Frames of the streams due now, then queued STATUSTEXTs."""
        frames = []
        for msg_id in self.streams.due(wall_s):
            frame = self.build(msg_id, now_s, pos)
            if frame is not None:
                frames.append(frame)
        frames.extend(self.drain_statustext())
        return frames

    def drain_statustext(self) -> list[bytes]:
        out = [self.enc.statustext(st) for st in self.vehicle.outbox]
        self.vehicle.outbox.clear()
        return out


def _as_int(x: float) -> int:
    """A command parameter as an integer id; -1 for NaN or infinity."""
    return int(x) if math.isfinite(x) else -1


def _param_name(raw: bytes | str) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


def _p567(msg: mav.MAVLink_command_long_message) -> tuple[float, float, float]:
    return msg.param5, msg.param6, msg.param7


def _xyz(msg: mav.MAVLink_command_int_message) -> tuple[float, float, float]:
    """COMMAND_INT's x/y (degE7) and z as the param5-7 of the equivalent COMMAND_LONG."""
    return msg.x * 1e-7, msg.y * 1e-7, msg.z
