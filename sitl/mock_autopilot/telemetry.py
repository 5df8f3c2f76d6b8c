"""MAVLink encoding of one vehicle's state, and the schedule of its telemetry streams."""

from __future__ import annotations

import math
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mav

from flightsw.adsb import AdsbReport
from sitl.mock_autopilot import px4_modes
from sitl.mock_autopilot.params import ParamStore
from sitl.mock_autopilot.vehicle import StatusText, Vehicle

MAV_COMP_ID_AUTOPILOT1 = 1

# PX4 v1.15.0 release as AUTOPILOT_VERSION.flight_sw_version encodes it.
PX4_FLIGHT_SW_VERSION = (1 << 24) | (15 << 16) | (0 << 8) | 0xFF

CAPABILITIES = (
    mav.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mav.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | mav.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mav.MAV_PROTOCOL_CAPABILITY_FTP
    | mav.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mav.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mav.MAV_PROTOCOL_CAPABILITY_RESERVED3  # SET_ACTUATOR_TARGET, as PX4 still names it
    | mav.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mav.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
"""PX4's (``mavlink_main.cpp``, ``send_autopilot_capabilities``), though the mock serves no
mission, FTP, attitude or actuator target: a client that relies on the bits behaves as with
PX4 and finds those requests unanswered. PX4 sets no PARAM_ENCODE_BYTEWISE bit; MAVSDK
decodes PX4's parameters bytewise by its autopilot type."""

_SENSORS = (
    mav.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mav.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mav.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mav.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mav.MAV_SYS_STATUS_SENSOR_GPS
    | mav.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mav.MAV_SYS_STATUS_SENSOR_YAW_POSITION
    | mav.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | mav.MAV_SYS_STATUS_AHRS
    | mav.MAV_SYS_STATUS_SENSOR_BATTERY
    | mav.MAV_SYS_STATUS_PREARM_CHECK
)

DEFAULT_RATES_HZ: dict[int, float] = {
    mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mav.MAVLINK_MSG_ID_SYS_STATUS: 5.0,
    mav.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 5.0,
    mav.MAVLINK_MSG_ID_GPS_RAW_INT: 10.0,
    mav.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 50.0,
    mav.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 30.0,
    mav.MAVLINK_MSG_ID_ATTITUDE: 50.0,
    mav.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 50.0,
    mav.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
    mav.MAVLINK_MSG_ID_BATTERY_STATUS: 0.5,
}
"""Streams on the offboard link: PX4's onboard mode (``mavlink_main.cpp``,
``configure_streams_to_default``, ``MAVLINK_MODE_ONBOARD``) for what MAVSDK's telemetry,
action and offboard plugins read. GPS_RAW_INT goes at the simulated GPS's 10 Hz (PX4 sends it
as each fix arrives); ATTITUDE at 50 Hz, not PX4's 100 Hz, to spare the mock's CPU (the agent
does not read it)."""

REQUESTABLE = frozenset(DEFAULT_RATES_HZ) | {mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION}


class _Capture:
    """A file-like sink for :class:`pymavlink` that keeps the last packed frame."""

    def __init__(self) -> None:
        self.frame = b""

    def write(self, data: bytes) -> None:
        self.frame = bytes(data)


@dataclass
class Position:
    """Geodetic position of the vehicle (deg, deg, m AMSL) and of its home."""

    lat: float
    lon: float
    alt: float
    home_lat: float
    home_lon: float
    home_alt: float


class StreamSchedule:
    """Per-message intervals as SET_MESSAGE_INTERVAL sets them, and which are due."""

    def __init__(self, now_s: float, rates_hz: dict[int, float] | None = None) -> None:
        self._default = dict(rates_hz or DEFAULT_RATES_HZ)
        self._interval = {m: 1.0 / hz for m, hz in self._default.items() if hz > 0}
        self._next = dict.fromkeys(self._interval, now_s)

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL.interval_us: -1 disabled, 0 not available."""
        if msg_id not in self._default:
            return 0
        interval = self._interval.get(msg_id)
        return -1 if interval is None else round(interval * 1e6)

    def set_interval(self, msg_id: int, interval_us: float, now_s: float) -> bool:
        """Apply SET_MESSAGE_INTERVAL (0 = default rate, -1 = stop); False if not streamable."""
        if msg_id not in self._default or math.isnan(interval_us):
            return False
        if interval_us < 0:
            self._interval.pop(msg_id, None)
            self._next.pop(msg_id, None)
            return True
        if interval_us == 0:
            hz = self._default[msg_id]
            if hz <= 0:
                self._interval.pop(msg_id, None)
                return True
            interval = 1.0 / hz
        else:
            interval = max(interval_us * 1e-6, 0.005)
        self._interval[msg_id] = interval
        self._next[msg_id] = min(self._next.get(msg_id, now_s), now_s + interval)
        return True

    def due(self, now_s: float) -> list[int]:
        out = []
        for msg_id, t_next in self._next.items():
            if now_s >= t_next:
                interval = self._interval[msg_id]
                # Keep the phase, but do not burst after a stall.
                self._next[msg_id] = max(t_next + interval, now_s - interval)
                out.append(msg_id)
        return out


class TelemetryEncoder:
    """Packs one vehicle's MAVLink messages (system id = vehicle, component 1)."""

    def __init__(self, vehicle: Vehicle) -> None:
        self.vehicle = vehicle
        self._sink = _Capture()
        self.mav = mav.MAVLink(self._sink, srcSystem=vehicle.sysid, srcComponent=1)

    def pack(self, msg: mav.MAVLink_message) -> bytes:
        self.mav.send(msg)
        return self._sink.frame

    # ------------------------------------------------------------- identity
    def heartbeat(self) -> bytes:
        v = self.vehicle
        return self.pack(
            self.mav.heartbeat_encode(
                mav.MAV_TYPE_QUADROTOR,
                mav.MAV_AUTOPILOT_PX4,
                px4_modes.base_mode(v.armed),
                v.mode.custom_mode,
                v.system_status(),
            )
        )

    def adsb_vehicle(self, report: AdsbReport) -> bytes:
        """ADSB_VEHICLE as PX4 forwards it from its receiver (geometric altitude)."""
        flags = (
            mav.ADSB_FLAGS_VALID_COORDS | mav.ADSB_FLAGS_VALID_ALTITUDE
            | mav.ADSB_FLAGS_VALID_HEADING | mav.ADSB_FLAGS_VALID_VELOCITY
            | mav.ADSB_FLAGS_VALID_CALLSIGN
        )  # fmt: skip
        return self.pack(
            self.mav.adsb_vehicle_encode(
                report.icao_address,
                round(report.lat_deg * 1e7),
                round(report.lon_deg * 1e7),
                mav.ADSB_ALTITUDE_TYPE_GEOMETRIC,
                round(report.alt_amsl_m * 1000.0),
                round(report.heading_deg * 100.0) % 36000,
                round(report.horizontal_speed_m_s * 100.0),
                0,
                report.callsign.encode("ascii")[:9],
                mav.ADSB_EMITTER_TYPE_UAV,
                0,
                flags,
                0,
            )
        )

    def autopilot_version(self) -> bytes:
        return self.pack(
            self.mav.autopilot_version_encode(
                CAPABILITIES,
                PX4_FLIGHT_SW_VERSION,
                0,
                0,
                0,
                [0] * 8,
                [0] * 8,
                [0] * 8,
                0,
                0,
                0x4D4F434B00000000 | self.vehicle.sysid,  # "MOCK" + system id
            )
        )

    # --------------------------------------------------------------- health
    def sys_status(self, now_s: float) -> bytes:
        v = self.vehicle
        health = _SENSORS
        if not v.gnss_fix(now_s):
            health &= ~mav.MAV_SYS_STATUS_SENSOR_GPS
        if v.failures.motor_off:
            health &= ~mav.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        if v.battery.remaining < 0.15:
            health &= ~mav.MAV_SYS_STATUS_SENSOR_BATTERY
        if v.preflight_failure(now_s) is not None:
            health &= ~mav.MAV_SYS_STATUS_PREARM_CHECK
        return self.pack(
            self.mav.sys_status_encode(
                _SENSORS,
                _SENSORS,
                health,
                150,
                round(v.battery.voltage_v * 1000),
                round(v.current_a() * 100),
                round(v.battery.remaining * 100),
                0,
                0,
                0,
                0,
                0,
                0,
            )
        )

    def extended_sys_state(self) -> bytes:
        return self.pack(
            self.mav.extended_sys_state_encode(
                mav.MAV_VTOL_STATE_UNDEFINED, self.vehicle.landed_state()
            )
        )

    def battery_status(self) -> bytes:
        b = self.vehicle.battery
        cell_mv = round(b.voltage_v / b.cells * 1000)
        voltages = [cell_mv] * b.cells + [65535] * (10 - b.cells)
        return self.pack(
            self.mav.battery_status_encode(
                0,
                mav.MAV_BATTERY_FUNCTION_ALL,
                mav.MAV_BATTERY_TYPE_LIPO,
                32767,
                voltages,
                round(self.vehicle.current_a() * 100),
                round(b.consumed_mah),
                -1,
                round(b.remaining * 100),
            )
        )

    # ------------------------------------------------------------- position
    def gps_raw_int(self, now_s: float, p: Position) -> bytes:
        v = self.vehicle
        fix = v.gnss_fix(now_s)
        speed = math.hypot(v.vel[0], v.vel[1])
        cog = math.degrees(math.atan2(v.vel[1], v.vel[0])) % 360.0 if speed > 0.1 else 0.0
        return self.pack(
            self.mav.gps_raw_int_encode(
                round(now_s * 1e6),
                mav.GPS_FIX_TYPE_3D_FIX if fix else mav.GPS_FIX_TYPE_NO_FIX,
                round(p.lat * 1e7) if fix else 0,
                round(p.lon * 1e7) if fix else 0,
                round(p.alt * 1000) if fix else 0,
                80 if fix else 65535,
                120 if fix else 65535,
                round(speed * 100) if fix else 65535,
                round(cog * 100) if fix else 65535,
                12 if fix else 0,
            )
        )

    def global_position_int(self, now_s: float, p: Position) -> bytes:
        v = self.vehicle
        hdg = round(math.degrees(v.yaw) % 360.0 * 100) % 36000
        return self.pack(
            self.mav.global_position_int_encode(
                round(now_s * 1000) & 0xFFFFFFFF,
                round(p.lat * 1e7),
                round(p.lon * 1e7),
                round(p.alt * 1000),
                round(-v.pos[2] * 1000),
                round(v.vel[0] * 100),
                round(v.vel[1] * 100),
                round(v.vel[2] * 100),
                hdg,
            )
        )

    def local_position_ned(self, now_s: float) -> bytes:
        v = self.vehicle
        return self.pack(
            self.mav.local_position_ned_encode(
                round(now_s * 1000) & 0xFFFFFFFF,
                float(v.pos[0]),
                float(v.pos[1]),
                float(v.pos[2]),
                float(v.vel[0]),
                float(v.vel[1]),
                float(v.vel[2]),
            )
        )

    def home_position(self, p: Position) -> bytes:
        return self.pack(
            self.mav.home_position_encode(
                round(p.home_lat * 1e7),
                round(p.home_lon * 1e7),
                round(p.home_alt * 1000),
                0.0,
                0.0,
                0.0,
                [1.0, 0.0, 0.0, 0.0],
                0.0,
                0.0,
                0.0,
            )
        )

    def attitude(self, now_s: float) -> bytes:
        roll, pitch, yaw = self.vehicle.attitude()
        return self.pack(
            self.mav.attitude_encode(
                round(now_s * 1000) & 0xFFFFFFFF, roll, pitch, yaw, 0.0, 0.0, self.vehicle.yaw_rate
            )
        )

    def attitude_quaternion(self, now_s: float) -> bytes:
        roll, pitch, yaw = self.vehicle.attitude()
        q = _quaternion(roll, pitch, yaw)
        return self.pack(
            self.mav.attitude_quaternion_encode(
                round(now_s * 1000) & 0xFFFFFFFF, *q, 0.0, 0.0, self.vehicle.yaw_rate
            )
        )

    # ------------------------------------------------------------ protocols
    def statustext(self, st: StatusText) -> bytes:
        text = st.text.encode("ascii", "replace")[:50]
        return self.pack(self.mav.statustext_encode(st.severity, text))

    def command_ack(self, command: int, result: int, target_sys: int, target_comp: int) -> bytes:
        return self.pack(
            self.mav.command_ack_encode(
                command, result, 0, 0, target_system=target_sys, target_component=target_comp
            )
        )

    def param_value(self, params: ParamStore, name: str) -> bytes:
        value, ptype = params.wire(name)
        return self.pack(
            self.mav.param_value_encode(
                name.encode("ascii"), value, ptype, len(params), params.index(name)
            )
        )

    def message_interval(self, msg_id: int, interval_us: int) -> bytes:
        return self.pack(self.mav.message_interval_encode(msg_id, interval_us))

    def ping_reply(self, time_usec: int, seq: int, target_sys: int, target_comp: int) -> bytes:
        return self.pack(self.mav.ping_encode(time_usec, seq, target_sys, target_comp))


def _quaternion(roll: float, pitch: float, yaw: float) -> tuple[float, float, float, float]:
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )
