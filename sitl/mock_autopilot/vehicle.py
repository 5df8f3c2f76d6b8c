"""One mock PX4 multicopter: commander, navigator and failsafes, without sockets.

The vehicle is a state machine fed with data: every method takes the simulation time
``now_s`` explicitly, and the kinematic state (``pos``, ``vel``, ``acc``, local NED with the
origin at home on the ground) is written by :class:`~sitl.mock_autopilot.fleet.Fleet` after
each dynamics step. The vehicle decides what the position controller should track
(:meth:`Vehicle.control`) and reacts to what happened (:meth:`Vehicle.after_step`). Messages
for the ground (STATUSTEXT) are queued in :attr:`Vehicle.outbox`; MAVLink encoding lives
elsewhere.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from enum import Enum

import numpy as np
from pymavlink.dialects.v20 import common as mav

from sitl.mock_autopilot import px4_modes as modes
from sitl.mock_autopilot.params import DYNAMICS_PARAM_NAMES, ParamStore
from sitl.mock_autopilot.px4_modes import Px4Mode

log = logging.getLogger(__name__)

GRAVITY_M_S2 = 9.80665
_NAN3 = np.full(3, np.nan)

# Type mask bits of SET_POSITION_TARGET_*.
_IGNORE_POS = (1, 2, 4)
_IGNORE_VEL = (8, 16, 32)
_IGNORE_ACC = (64, 128, 256)
_IGNORE_YAW = 1024
_IGNORE_YAW_RATE = 2048
_FORCE_SET = 512
REJECTED = mav.MAV_RESULT_TEMPORARILY_REJECTED
"""What PX4's Commander answers a refused arm, disarm, take-off or mode change with
(``Commander.cpp``, ``handle_command``)."""
_LIFTOFF_ALT_M = 0.15
_ACCEPT_RADIUS_M = 0.3


def _masked(values: tuple[float, float, float], mask: int, bits: tuple[int, ...]) -> np.ndarray:
    """The components of ``values`` whose ignore bit is clear; NaN where it is set."""
    return np.array([np.nan if mask & b else x for b, x in zip(bits, values, strict=True)], float)


OFFBOARD_LOSS_ACTIONS: dict[int, str] = {
    3: "Return", 4: "Land", 5: "Hold", 6: "Terminate", 7: "Disarm",
}  # fmt: skip
"""``COM_OBL_RC_ACT`` values PX4 takes as they are; 0-2 (manual modes) end in Return."""


@dataclass(frozen=True)
class StatusText:
    severity: int
    text: str


@dataclass(frozen=True)
class Setpoint:
    """An offboard setpoint in the vehicle's local NED frame; NaN = not controlled."""

    pos: np.ndarray
    vel: np.ndarray
    acc: np.ndarray
    yaw: float
    yaw_rate: float
    t_s: float


class RtlPhase(Enum):
    CLIMB = "climb"
    RETURN = "return"
    LAND = "land"


@dataclass
class Failures:
    gps_off: bool = False
    motor_off: bool = False
    link_off: bool = False


@dataclass
class Battery:
    capacity_mah: float
    consumed_mah: float = 0.0
    cells: int = 4

    @property
    def remaining(self) -> float:
        if self.capacity_mah <= 0:
            return 1.0
        return float(np.clip(1.0 - self.consumed_mah / self.capacity_mah, 0.0, 1.0))

    @property
    def voltage_v(self) -> float:
        return self.cells * (3.5 + 0.7 * self.remaining)

    def drain(self, current_a: float, dt_s: float) -> None:
        self.consumed_mah += current_a * dt_s / 3.6


@dataclass
class Vehicle:
    """The flight logic of one vehicle. ``sysid`` is its MAVLink system id."""

    sysid: int
    params: ParamStore
    boot_s: float = 0.0
    gps_fix_delay_s: float = 2.0
    pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel: np.ndarray = field(default_factory=lambda: np.zeros(3))
    acc: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self) -> None:
        self.log = logging.getLogger(f"{__name__}.{self.sysid}")
        self.armed = False
        self.mode: Px4Mode = modes.HOLD
        self.landed = True
        self.failures = Failures()
        self.battery = Battery(self.params["BAT1_CAPACITY"])
        self.yaw = 0.0
        self.yaw_rate = 0.0
        self.outbox: list[StatusText] = []
        self.dynamics_dirty = False
        self.setpoint: Setpoint | None = None
        self.home_set = False
        self._target = np.zeros(3)
        self._yaw_target = 0.0
        self._rtl_phase = RtlPhase.CLIMB
        self._armed_at_s = 0.0
        self._took_off_since_arming = False
        self._ground_since_s: float | None = None
        self._landed_at_s: float | None = None
        self._falling = False
        self._last_position_valid = False
        self._gnss_lost_s: float | None = None
        """When the fix was lost with a valid position (the start of dead reckoning)."""
        self._gcs_seen_s = -math.inf
        self.peak_offboard_acc_m_s2 = 0.0
        """The largest horizontal acceleration flown in offboard (the model's, exact)."""
        self._frame_warned_s: dict[str, float] = {}

    # ------------------------------------------------------------------ status
    def say(self, severity: int, text: str) -> None:
        self.log.info("%s", text)
        self.outbox.append(StatusText(severity, text))

    def gnss_fix(self, now_s: float) -> bool:
        """Whether the GNSS receiver has a fix."""
        return not self.failures.gps_off and now_s - self.boot_s >= self.gps_fix_delay_s

    def position_valid(self, now_s: float) -> bool:
        """Whether the estimator has a global (and hence local) position: with a GNSS fix,
        and in the air for ``EKF2_NOAID_TOUT`` after losing it, while EKF2 dead-reckons on the
        IMU (``src/modules/ekf2/ekf2_params.c``; the mock's estimate stays the truth
        meanwhile). On the ground it goes with the fix."""
        if self.gnss_fix(now_s):
            return True
        lost = self._gnss_lost_s
        return lost is not None and now_s - lost < self.params["EKF2_NOAID_TOUT"] / 1e6

    def preflight_failure(self, now_s: float) -> str | None:
        """Why arming would be refused now, or None when ready."""
        if not self.position_valid(now_s):
            return "Arming denied: no valid global position"
        if self.failures.motor_off:
            return "Arming denied: motor failure"
        if self.battery.remaining < 0.07:
            return "Arming denied: battery critically low"
        if self.mode == modes.OFFBOARD and not self._offboard_signal(now_s):
            return "Arming denied: no offboard signal"
        if not self.gcs_connected(now_s):
            # A mock vehicle never has RC, so it needs a data link (rcAndDataLinkCheck.cpp).
            return "Preflight Fail: No connection to the ground control station"
        return None

    def gcs_heartbeat(self, now_s: float) -> None:
        """A HEARTBEAT of type MAV_TYPE_GCS arrived (MAVSDK configured as a ground station
        sends one a second)."""
        self._gcs_seen_s = now_s

    def gcs_connected(self, now_s: float) -> bool:
        """A GCS heartbeat within ``COM_DL_LOSS_T``: PX4's data link (Commander's
        ``dataLinkCheck``)."""
        return now_s - self._gcs_seen_s <= self.params["COM_DL_LOSS_T"]

    def landed_state(self) -> int:
        if self.landed:
            return mav.MAV_LANDED_STATE_ON_GROUND
        if self.mode == modes.TAKEOFF:
            return mav.MAV_LANDED_STATE_TAKEOFF
        if self.mode == modes.LAND or (self.mode == modes.RTL and self._rtl_phase == RtlPhase.LAND):
            return mav.MAV_LANDED_STATE_LANDING
        return mav.MAV_LANDED_STATE_IN_AIR

    def system_status(self) -> int:
        if self._falling:
            return mav.MAV_STATE_CRITICAL
        return mav.MAV_STATE_ACTIVE if self.armed else mav.MAV_STATE_STANDBY

    def current_a(self) -> float:
        if not self.armed:
            return 0.3
        return 2.0 if self.landed else 15.0

    # ---------------------------------------------------------------- commands
    def arm(self, now_s: float) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM from MAVLink. The preflight checks run even when it is
        forced (21196): PX4 skips them only for commands from inside the autopilot
        (``Commander.cpp``: ``arm(reason, cmd.from_external || !forced)``)."""
        if self.armed:
            return mav.MAV_RESULT_ACCEPTED
        reason = self.preflight_failure(now_s)
        if reason is not None:
            self.say(mav.MAV_SEVERITY_CRITICAL, reason)
            return REJECTED
        self.armed = True
        self._armed_at_s = now_s
        self._took_off_since_arming = not self.landed
        self._landed_at_s = None
        if self.landed:
            self._target = self.pos.copy()
        self.say(mav.MAV_SEVERITY_INFO, "Armed by external command")
        return mav.MAV_RESULT_ACCEPTED

    def disarm(self, now_s: float, force: bool = False, reason: str = "external command") -> int:
        if not self.armed:
            return mav.MAV_RESULT_ACCEPTED
        if not self.landed and not force:
            self.say(mav.MAV_SEVERITY_CRITICAL, "Disarming denied: not landed")
            return REJECTED
        self.armed = False
        if not self.landed:
            self._falling = True
        self.say(mav.MAV_SEVERITY_INFO, f"Disarmed by {reason}")
        return mav.MAV_RESULT_ACCEPTED

    def takeoff(self, now_s: float, alt_amsl_m: float = math.nan, home_alt_m: float = 0.0) -> int:
        """MAV_CMD_NAV_TAKEOFF: climb to ``alt_amsl_m`` (NaN: MIS_TAKEOFF_ALT) and hold."""
        if not self.armed:
            self.say(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: vehicle not armed")
            return REJECTED
        if not self.position_valid(now_s):
            self.say(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: no valid global position")
            return REJECTED
        alt = self.params["MIS_TAKEOFF_ALT"] if math.isnan(alt_amsl_m) else alt_amsl_m - home_alt_m
        if not 0.0 <= alt <= 1000.0:
            self.say(mav.MAV_SEVERITY_CRITICAL, "Takeoff denied: invalid altitude")
            return REJECTED
        alt = max(alt, 0.5)
        self._target = np.array([self.pos[0], self.pos[1], -alt])
        self._enter(modes.TAKEOFF, now_s)
        return mav.MAV_RESULT_ACCEPTED

    def set_mode(self, mode: Px4Mode, now_s: float) -> int:
        """DO_SET_MODE with PX4's main/sub mode."""
        if mode == self.mode:
            return mav.MAV_RESULT_ACCEPTED
        if mode not in modes.SUPPORTED_MODES:
            self.say(mav.MAV_SEVERITY_WARNING, f"Switching to {mode} is not supported")
            return mav.MAV_RESULT_UNSUPPORTED
        if mode == modes.TAKEOFF:
            return self.takeoff(now_s)
        if mode == modes.OFFBOARD:
            if not self._offboard_signal(now_s):
                self.say(mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard denied: no setpoints")
                return REJECTED
            if not self.position_valid(now_s):
                self.say(mav.MAV_SEVERITY_CRITICAL, "Switching to Offboard denied: no position")
                return REJECTED
        elif mode != modes.LAND and not self.position_valid(now_s):
            self.say(mav.MAV_SEVERITY_CRITICAL, f"Switching to {mode} denied: no position")
            return REJECTED
        self._enter(mode, now_s)
        return mav.MAV_RESULT_ACCEPTED

    def _enter(self, mode: Px4Mode, now_s: float) -> None:
        if mode in (modes.HOLD, modes.POSCTL):
            # Brake and hold where the vehicle will come to rest.
            self._target = self.pos.copy() if self.landed else self._stopping_point()
        elif mode == modes.LAND:
            self._target = self.pos.copy()
        elif mode == modes.RTL:
            self._rtl_phase = RtlPhase.LAND if self.landed else RtlPhase.CLIMB
            self._target = self.pos.copy()
        self._yaw_target = self.yaw
        if mode != self.mode:
            self.log.info("mode %s -> %s", self.mode, mode)
        self.mode = mode

    def _stopping_point(self) -> np.ndarray:
        acc = max(self.params["MPC_ACC_HOR"], 0.5)
        speed = float(np.hypot(self.vel[0], self.vel[1]))
        target = self.pos.copy()
        if speed > 1e-3:
            target[:2] += self.vel[:2] / speed * speed**2 / (2 * acc)
        target[2] = self.pos[2] + self.vel[2] * abs(self.vel[2]) / (2 * 3.0)
        return target

    def inject_failure(self, unit: int, failure_type: int) -> int:
        """MAV_CMD_INJECT_FAILURE (GPS, motor and MAVLink link, 'off' and 'ok')."""
        if int(self.params["SYS_FAILURE_EN"]) != 1:
            self.say(mav.MAV_SEVERITY_WARNING, "Failure injection disabled (SYS_FAILURE_EN=0)")
            return mav.MAV_RESULT_DENIED
        attr = {
            mav.FAILURE_UNIT_SENSOR_GPS: "gps_off",
            mav.FAILURE_UNIT_SYSTEM_MOTOR: "motor_off",
            mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL: "link_off",
        }.get(unit)
        if attr is None or failure_type not in (mav.FAILURE_TYPE_OK, mav.FAILURE_TYPE_OFF):
            return mav.MAV_RESULT_UNSUPPORTED
        off = failure_type == mav.FAILURE_TYPE_OFF
        setattr(self.failures, attr, off)
        what = {"gps_off": "GPS", "motor_off": "motor", "link_off": "MAVLink link"}[attr]
        self.say(mav.MAV_SEVERITY_WARNING, f"Failure injected: {what} {'off' if off else 'ok'}")
        if attr == "motor_off" and off and self.armed and not self.landed:
            self._falling = True
            self.say(mav.MAV_SEVERITY_EMERGENCY, "Motor failure: vehicle uncontrollable")
        return mav.MAV_RESULT_ACCEPTED

    def set_param(self, name: str, value: float, param_type: int | None = None) -> float:
        """Set a parameter (raises :class:`~sitl.mock_autopilot.params.ParamError`)."""
        stored = self.params.set(name, value, param_type)
        if name in DYNAMICS_PARAM_NAMES:
            self.dynamics_dirty = True
        return stored

    # --------------------------------------------------------------- setpoints
    def on_local_setpoint(
        self,
        now_s: float,
        frame: int,
        type_mask: int,
        pos: tuple[float, float, float],
        vel: tuple[float, float, float],
        acc: tuple[float, float, float],
        yaw: float,
        yaw_rate: float,
    ) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED; returns False if the setpoint cannot be used.

        As PX4's receiver (``mavlink_receiver.cpp``,
        ``handle_message_set_position_target_local_ned``): LOCAL_NED takes position,
        velocity and acceleration; BODY_NED only velocity and acceleration, rotated into the
        local frame (its position is ignored); any other frame, and a force setpoint, is
        rejected with a STATUSTEXT."""
        if frame not in (mav.MAV_FRAME_LOCAL_NED, mav.MAV_FRAME_BODY_NED):
            self.reject_frame(now_s, f"SET_POSITION_TARGET_LOCAL_NED frame {frame} unsupported")
            return False
        p = _masked(pos, type_mask, _IGNORE_POS)
        v = _masked(vel, type_mask, _IGNORE_VEL)
        a = _masked(acc, type_mask, _IGNORE_ACC)
        if frame == mav.MAV_FRAME_BODY_NED:
            p = _NAN3.copy()
        if not np.isnan(a).all() and type_mask & _FORCE_SET:
            self.reject_frame(now_s, "SET_POSITION_TARGET_LOCAL_NED force not supported")
            return False
        if np.isnan(p).all() and np.isnan(v).all() and np.isnan(a).all():
            return False
        if np.isinf(p).any() or np.isinf(v).any() or np.isinf(a).any():
            return False
        if math.isinf(yaw) or math.isinf(yaw_rate):
            return False
        if frame == mav.MAV_FRAME_BODY_NED:
            c, s = math.cos(self.yaw), math.sin(self.yaw)
            rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            v, a = rot @ v, rot @ a
        self.setpoint = Setpoint(
            pos=p,
            vel=v,
            acc=a,
            yaw=math.nan if type_mask & _IGNORE_YAW else yaw,
            yaw_rate=math.nan if type_mask & _IGNORE_YAW_RATE else yaw_rate,
            t_s=now_s,
        )
        return True

    def reject_frame(self, now_s: float, text: str) -> None:
        """A rejected setpoint's STATUSTEXT, at most once a second per cause (a stream of
        them would otherwise fill the link)."""
        if now_s - self._frame_warned_s.get(text, -math.inf) >= 1.0:
            self._frame_warned_s[text] = now_s
            self.say(mav.MAV_SEVERITY_CRITICAL, text)

    def _offboard_signal(self, now_s: float) -> bool:
        sp = self.setpoint
        return sp is not None and now_s - sp.t_s <= self.params["COM_OF_LOSS_T"]

    # ------------------------------------------------------------------ control
    def control(self, now_s: float, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Setpoints ``(pos, vel_ff, acc_ff)`` for the position controller (NaN allowed)."""
        self._failsafes(now_s)
        if not self.armed or self._falling or (self.landed and not self._wants_liftoff(now_s)):
            self.yaw_rate = 0.0
            return self.pos.copy(), np.zeros(3), np.zeros(3)
        mode = self.mode
        if mode == modes.OFFBOARD and self.setpoint is not None:
            return self._offboard_control(dt_s)
        self._track_yaw(self._yaw_target, math.nan, dt_s)
        if not self.position_valid(now_s):
            return self._descend()
        if mode == modes.TAKEOFF:
            return self._climb_to(self._target, self.params["MPC_TKO_SPEED"])
        if mode == modes.LAND:
            return self._land_at(self._target)
        if mode == modes.RTL:
            return self._rtl()
        return self._target.copy(), np.zeros(3), np.zeros(3)

    def _wants_liftoff(self, now_s: float) -> bool:
        if self.mode == modes.TAKEOFF:
            return True
        if self.mode == modes.OFFBOARD and self.setpoint is not None:
            sp = self.setpoint
            return bool(sp.pos[2] < -_LIFTOFF_ALT_M or sp.vel[2] < -0.1 or sp.acc[2] < -0.1)
        return False

    def flying_offboard(self) -> bool:
        """In offboard with a setpoint: PX4 flies it without its trajectory generator, so
        without ``MPC_ACC_HOR`` (:meth:`sitl.dynamics.Multicopter.step_offboard`)."""
        return self.mode == modes.OFFBOARD and self.setpoint is not None and self.armed

    def _offboard_control(self, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        sp = self.setpoint
        assert sp is not None
        self._track_yaw(sp.yaw, sp.yaw_rate, dt_s)
        pos, vel, acc = sp.pos.copy(), sp.vel.copy(), sp.acc.copy()
        # Acceleration-only axes: feed the current velocity forward so the velocity loop
        # does not fight the commanded acceleration.
        acc_only = np.isnan(pos) & np.isnan(vel) & ~np.isnan(acc)
        vel[acc_only] = self.vel[acc_only]
        return pos, vel, acc

    def _track_yaw(self, yaw_sp: float, yaw_rate_sp: float, dt_s: float) -> None:
        max_rate = math.radians(self.params["MPC_YAWRAUTO_MAX"])
        if not math.isnan(yaw_sp):
            err = (yaw_sp - self.yaw + math.pi) % (2 * math.pi) - math.pi
            rate = float(np.clip(2.0 * err, -max_rate, max_rate))
        elif not math.isnan(yaw_rate_sp):
            rate = float(np.clip(yaw_rate_sp, -max_rate, max_rate))
        else:
            rate = 0.0
        self.yaw_rate = rate
        self.yaw = (self.yaw + rate * dt_s + math.pi) % (2 * math.pi) - math.pi

    def _climb_to(
        self, target: np.ndarray, climb_speed: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        err = target[2] - self.pos[2]
        vz = float(np.clip(self.params["MPC_Z_P"] * err, -climb_speed, climb_speed))
        return np.array([target[0], target[1], np.nan]), np.array([0.0, 0.0, vz]), np.zeros(3)

    def _descent_speed(self) -> float:
        alt = -self.pos[2]
        slow, fast = self.params["MPC_LAND_SPEED"], self.params["MPC_Z_VEL_MAX_DN"]
        alt1, alt2 = self.params["MPC_LAND_ALT1"], self.params["MPC_LAND_ALT2"]
        if alt <= alt2 or alt1 <= alt2:
            return slow
        if alt >= alt1:
            return fast
        return slow + (fast - slow) * (alt - alt2) / (alt1 - alt2)

    def _descend(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """PX4's Descend (``flight_mode_manager/tasks/Descend/FlightTaskDescend.cpp``): down at
        ``MPC_LAND_SPEED``, level, no horizontal control ("stay level to minimize horizontal
        drift"): the vehicle coasts on at its speed (the model has no drag, so this is the
        furthest it can drift)."""
        vel = np.array([self.vel[0], self.vel[1], self.params["MPC_LAND_SPEED"]])
        return _NAN3.copy(), vel, np.array([0.0, 0.0, np.nan])

    def _land_at(self, target: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (
            np.array([target[0], target[1], np.nan]),
            np.array([0.0, 0.0, self._descent_speed()]),
            np.zeros(3),
        )

    def _rtl(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return_alt = max(self.params["RTL_RETURN_ALT"], -self._target[2])
        if self._rtl_phase == RtlPhase.CLIMB:
            target = np.array([self._target[0], self._target[1], -return_alt])
            if abs(self.pos[2] - target[2]) < _ACCEPT_RADIUS_M or self.pos[2] < target[2]:
                self._rtl_phase = RtlPhase.RETURN
                self._target = np.array([self.pos[0], self.pos[1], min(self.pos[2], target[2])])
                self.say(mav.MAV_SEVERITY_INFO, "RTL: return at altitude")
            return self._climb_to(target, self.params["MPC_Z_VEL_MAX_UP"])
        if self._rtl_phase == RtlPhase.RETURN:
            err = -self.pos[:2]  # home is the local origin
            dist = float(np.hypot(*err))
            if dist < _ACCEPT_RADIUS_M:
                self._rtl_phase = RtlPhase.LAND
                self._target = np.array([0.0, 0.0, self.pos[2]])
                self.say(mav.MAV_SEVERITY_INFO, "RTL: landing at home")
            cruise = self.params["MPC_XY_CRUISE"]
            speed = min(cruise, self.params["MPC_XY_P"] * dist)
            vel_xy = err / max(dist, 1e-9) * speed
            return (
                np.array([np.nan, np.nan, self._target[2]]),
                np.array([vel_xy[0], vel_xy[1], 0.0]),
                np.zeros(3),
            )
        return self._land_at(np.zeros(3))

    # ------------------------------------------------------------- after a step
    def after_step(self, now_s: float, dt_s: float) -> None:
        """Ground contact, land detection, auto-disarm and battery, after the dynamics."""
        self.battery.drain(self.current_a(), dt_s)
        if self.flying_offboard():
            acc = math.hypot(float(self.acc[0]), float(self.acc[1]))
            self.peak_offboard_acc_m_s2 = max(self.peak_offboard_acc_m_s2, acc)
        if self._falling or (not self.armed and not self.landed):
            self._ballistic(dt_s)
        elif not self.armed:
            self.vel[:] = 0.0
            self.acc[:] = 0.0
        on_ground = self.pos[2] >= -0.01
        if on_ground:
            self.pos[2] = 0.0
            self.vel[2] = min(self.vel[2], 0.0)
            self.acc[2] = min(self.acc[2], 0.0)
        if self.landed:
            if self.armed and self.pos[2] < -_LIFTOFF_ALT_M:
                self.landed = False
                self._took_off_since_arming = True
                self._ground_since_s = None
                self.log.info("takeoff detected")
            else:
                self.vel[:2] = 0.0
                self.acc[:2] = 0.0
        elif on_ground:
            if self._ground_since_s is None:
                self._ground_since_s = now_s
            if now_s - self._ground_since_s >= self.params["LNDMC_TRIG_TIME"] or self._falling:
                self._touchdown(now_s)
        else:
            self._ground_since_s = None
        self._auto_disarm(now_s)

    def _ballistic(self, dt_s: float) -> None:
        self.acc[:] = (0.0, 0.0, GRAVITY_M_S2)
        self.vel[2] += GRAVITY_M_S2 * dt_s
        self.pos[:] += self.vel * dt_s

    def _touchdown(self, now_s: float) -> None:
        impact = self._falling
        self.landed = True
        self._landed_at_s = now_s
        self._ground_since_s = None
        self.vel[:] = 0.0
        self.acc[:] = 0.0
        if impact:
            self._falling = False
            if self.armed:
                self.armed = False
                self.say(mav.MAV_SEVERITY_EMERGENCY, "Vehicle crashed: disarmed")
            else:
                self.say(mav.MAV_SEVERITY_EMERGENCY, "Vehicle hit the ground")
        else:
            self.say(mav.MAV_SEVERITY_INFO, "Landing detected")
            if self.mode in (modes.TAKEOFF,):
                self._enter(modes.HOLD, now_s)

    def _auto_disarm(self, now_s: float) -> None:
        if not self.armed or not self.landed:
            return
        if self._took_off_since_arming and self._landed_at_s is not None:
            delay = self.params["COM_DISARM_LAND"]
            if delay > 0 and now_s - self._landed_at_s >= delay:
                self.disarm(now_s, reason="auto disarm on land")
        elif not self._took_off_since_arming:
            delay = self.params["COM_DISARM_PRFLT"]
            if delay > 0 and now_s - self._armed_at_s >= delay:
                self.disarm(now_s, reason="auto preflight disarming")

    def _failsafes(self, now_s: float) -> None:
        fix = self.gnss_fix(now_s)
        if fix:
            self._gnss_lost_s = None
        elif self._gnss_lost_s is None and self._last_position_valid and not self.landed:
            self._gnss_lost_s = now_s
            self.say(mav.MAV_SEVERITY_WARNING, "GNSS lost: dead reckoning")
        valid = self.position_valid(now_s)
        if not self._last_position_valid and valid and not self.home_set:
            self.home_set = True
            self.say(mav.MAV_SEVERITY_INFO, "Home position set")
        if self._last_position_valid and not valid:
            self._position_lost(now_s)
        self._last_position_valid = valid
        if self.mode == modes.OFFBOARD and not self._offboard_signal(now_s):
            self._offboard_lost(now_s)
        reached = abs(self.pos[2] - self._target[2]) < 0.1
        if self.mode == modes.TAKEOFF and not self.landed and reached:
            target = self._target.copy()
            self._enter(modes.HOLD, now_s)
            self._target = target

    def _position_lost(self, now_s: float) -> None:
        """PX4 without a position estimate. Offboard position control needs one, so the
        offboard signal counts as lost (``src/modules/commander/HealthAndArmingChecks/checks/
        offboardCheck.cpp``); the offboard-loss action and every other mode that needs a
        position cannot run, and the failsafe falls through Hold, Return and Land to Descend
        (``src/modules/commander/failsafe/framework.cpp``; mode requirements in
        ``ModeUtil/mode_requirements.cpp``), which MAVLink reports as Land (AUTO.LAND). The
        descent is :meth:`_descend`."""
        self.say(mav.MAV_SEVERITY_CRITICAL, "Global position lost")
        if self.armed and not self.landed:
            self.say(mav.MAV_SEVERITY_CRITICAL, "Failsafe: no position estimate, descending")
            self.setpoint = None
            self._enter(modes.LAND, now_s)

    def _offboard_lost(self, now_s: float) -> None:
        """PX4's offboard-loss failsafe (``failsafe.cpp``, ``fromOffboardLossActParam`` and
        ``checkModeFallback``): ``COM_OBL_RC_ACT`` 0, 1 and 2 ask for Position, Altitude or
        Stabilized mode, which need manual control; a vehicle without RC (a mock vehicle
        never has any) falls back down that chain, none of which can run, and ends in
        Return. 3 Return, 4 Land, 5 Hold, 6 Terminate and 7 Disarm are taken as they are."""
        action = int(self.params["COM_OBL_RC_ACT"])
        manual = {0: "Position", 1: "Altitude", 2: "Stabilized"}.get(action)
        name = OFFBOARD_LOSS_ACTIONS.get(action, "Return")
        self.say(mav.MAV_SEVERITY_CRITICAL, f"Failsafe: no offboard signal, switching to {name}")
        if manual:
            self.say(mav.MAV_SEVERITY_WARNING, f"{manual} mode needs RC: falling back to Return")
        self.setpoint = None
        if name == "Return":
            self._enter(modes.RTL, now_s)
        elif name == "Land":
            self._enter(modes.LAND, now_s)
        elif name == "Hold":
            self._enter(modes.HOLD, now_s)
        else:  # Terminate, Disarm: motors off
            self._enter(modes.HOLD, now_s)
            self.disarm(now_s, force=True, reason="offboard loss failsafe")

    # ---------------------------------------------------------------- attitude
    def attitude(self) -> tuple[float, float, float]:
        """(roll, pitch, yaw) [rad] of a multicopter producing the current acceleration."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        ax, ay, az = float(self.acc[0]), float(self.acc[1]), float(self.acc[2])
        lift = max(GRAVITY_M_S2 - az, 0.1)
        fwd = c * ax + s * ay
        right = -s * ax + c * ay
        pitch = math.atan2(-fwd, lift)
        roll = math.atan2(right * math.cos(pitch), lift)
        if not self.armed and self.landed:
            roll = pitch = 0.0
        return roll, pitch, self.yaw
