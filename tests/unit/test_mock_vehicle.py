"""The mock vehicle's state machine on simulated time, without sockets or MAVLink framing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from sitl.mock_autopilot import px4_modes as modes
from sitl.mock_autopilot.fleet import Fleet
from sitl.mock_autopilot.params import ParamStore
from sitl.mock_autopilot.vehicle import Vehicle

DT = 0.01
POS_ONLY = 0b0000_1101_1111_1000  # ignore velocity, acceleration and yaw rate
VEL_ONLY = 0b0000_1101_1100_0111


class Sim:
    """A fleet stepped on simulated time; ``t`` is the time passed to every call."""

    def __init__(
        self, n: int = 1, fix_delay_s: float = 0.5, gcs: bool = True, **params: float
    ) -> None:
        self.vehicles = [
            Vehicle(i + 1, ParamStore(dict(params)), gps_fix_delay_s=fix_delay_s) for i in range(n)
        ]
        self.fleet = Fleet(self.vehicles)
        self.t = 0.0
        self.gcs = gcs
        """Whether a ground station's heartbeat arrives once a second (MAVSDK sends one)."""

    @property
    def v(self) -> Vehicle:
        return self.vehicles[0]

    def run(self, seconds: float, until=None) -> bool:
        for _ in range(round(seconds / DT)):
            self.t += DT
            if self.gcs and round(self.t / DT) % round(1.0 / DT) == 1:
                for v in self.vehicles:
                    v.gcs_heartbeat(self.t)
            self.fleet.step(self.t, DT)
            if until is not None and until():
                return True
        return until is None

    def setpoint(self, v: Vehicle, pos=(0, 0, 0), vel=(0, 0, 0), mask=POS_ONLY, frame=1):
        assert v.on_local_setpoint(self.t, frame, mask, pos, vel, (0, 0, 0), 0.0, 0.0)

    def hold_setpoint(self, v: Vehicle, pos, seconds: float, mask=POS_ONLY, vel=(0, 0, 0)):
        """Stream a setpoint at 20 Hz for ``seconds`` (as MAVSDK does)."""
        for _ in range(round(seconds * 20)):
            self.setpoint(v, pos, vel, mask)
            self.run(0.05)

    def airborne(self, alt: float | None = None) -> Vehicle:
        self.run(1.0)
        assert self.v.arm(self.t) == mav.MAV_RESULT_ACCEPTED
        assert self.v.takeoff(self.t) == mav.MAV_RESULT_ACCEPTED
        assert self.run(15, lambda: self.v.mode == modes.HOLD)
        return self.v


def texts(v: Vehicle) -> list[str]:
    return [st.text for st in v.outbox]


def test_arming_refused_until_position_valid_then_accepted():
    sim = Sim(fix_delay_s=2.0)
    assert sim.v.arm(sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Arming denied: no valid global position" in texts(sim.v)
    assert not sim.v.armed
    sim.run(2.0)
    assert sim.v.preflight_failure(sim.t) is None
    assert sim.v.arm(sim.t) == mav.MAV_RESULT_ACCEPTED and sim.v.armed
    assert sim.v.home_set


def test_takeoff_climbs_to_mis_takeoff_alt_then_holds():
    sim = Sim(MIS_TAKEOFF_ALT=3.0)
    assert sim.v.takeoff(sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # not armed
    v = sim.airborne()
    assert -v.pos[2] == pytest.approx(3.0, abs=0.1)
    assert v.landed_state() == mav.MAV_LANDED_STATE_IN_AIR
    sim.run(3.0)
    assert -v.pos[2] == pytest.approx(3.0, abs=0.05)
    assert np.linalg.norm(v.vel) < 0.05


def test_takeoff_climb_rate_follows_mpc_tko_speed():
    sim = Sim(MPC_TKO_SPEED=1.0, MIS_TAKEOFF_ALT=5.0)
    sim.run(1.0)
    sim.v.arm(sim.t)
    sim.v.takeoff(sim.t)
    top = 0.0
    for _ in range(300):
        sim.run(DT)
        top = max(top, -sim.v.vel[2])
    assert 0.9 < top <= 1.02


def test_offboard_needs_fresh_setpoints_and_valid_position():
    sim = Sim(fix_delay_s=1.0)
    v = sim.v
    assert v.set_mode(modes.OFFBOARD, sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # no setpoint
    sim.setpoint(v)
    assert (
        v.set_mode(modes.OFFBOARD, sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    )  # no position yet
    sim.run(1.0)
    sim.setpoint(v)
    assert v.set_mode(modes.OFFBOARD, sim.t) == mav.MAV_RESULT_ACCEPTED


def test_offboard_loss_holds_after_com_of_loss_t_with_statustext():
    sim = Sim(COM_OF_LOSS_T=0.8, COM_OBL_RC_ACT=5)
    v = sim.airborne()
    sim.setpoint(v, (2.0, 0.0, v.pos[2]))
    assert v.set_mode(modes.OFFBOARD, sim.t) == mav.MAV_RESULT_ACCEPTED
    sim.hold_setpoint(v, (2.0, 0.0, -2.5), 4.0)
    last = sim.t - 0.05
    v.outbox.clear()
    assert sim.run(2.0, lambda: v.mode != modes.OFFBOARD)
    assert sim.t - last == pytest.approx(0.8, abs=0.06)
    assert v.mode == modes.HOLD
    assert any("no offboard signal" in t for t in texts(v))
    here = v.pos.copy()
    sim.run(3.0)
    assert np.linalg.norm(v.pos - here) < 0.3


@pytest.mark.parametrize(
    ("action", "mode"),
    [(0, modes.RTL), (1, modes.RTL), (2, modes.RTL), (3, modes.RTL), (4, modes.LAND),
     (5, modes.HOLD)],
)  # fmt: skip
def test_offboard_loss_action_follows_com_obl_rc_act(action, mode):
    """0-2 ask for a manual mode, which cannot run without RC: PX4 falls back to Return."""
    sim = Sim(COM_OBL_RC_ACT=action)
    v = sim.airborne()
    sim.setpoint(v, (0.0, 0.0, -2.5))
    v.set_mode(modes.OFFBOARD, sim.t)
    assert sim.run(2.0, lambda: v.mode != modes.OFFBOARD)
    assert v.mode == mode
    if action <= 2:
        assert any("mode needs RC: falling back to Return" in t for t in texts(v))


@pytest.mark.parametrize("action", [6, 7])
def test_offboard_loss_terminate_and_disarm_stop_the_motors(action):
    sim = Sim(COM_OBL_RC_ACT=action)
    v = sim.airborne()
    sim.setpoint(v, (0.0, 0.0, -2.5))
    v.set_mode(modes.OFFBOARD, sim.t)
    assert sim.run(2.0, lambda: not v.armed)


def test_offboard_loss_at_px4_default_climbs_to_return_alt_before_turning_home():
    """COM_OBL_RC_ACT = 0 (PX4's default) without RC: Return, which first climbs to
    RTL_RETURN_ALT where the vehicle is, then flies home: through the rest of a swarm."""
    sim = Sim(RTL_RETURN_ALT=8.0, MPC_XY_CRUISE=3.0)
    v = sim.airborne()
    sim.setpoint(v, (10.0, 0.0, -2.5))
    v.set_mode(modes.OFFBOARD, sim.t)
    sim.hold_setpoint(v, (10.0, 0.0, -2.5), 8.0)
    assert sim.run(3.0, lambda: v.mode != modes.OFFBOARD)  # the stream stopped
    assert v.mode == modes.RTL
    alt_when_turning = None

    def home_bound() -> bool:
        nonlocal alt_when_turning
        if alt_when_turning is None and v.pos[0] < 9.5:
            alt_when_turning = -v.pos[2]
        return not v.armed

    assert sim.run(60, home_bound)
    assert alt_when_turning == pytest.approx(8.0, abs=0.3)
    assert np.hypot(v.pos[0], v.pos[1]) < 0.3


def test_velocity_only_setpoints_and_body_frame():
    sim = Sim()
    v = sim.airborne()
    sim.setpoint(v, vel=(1.0, 0.0, 0.0), mask=VEL_ONLY)
    v.set_mode(modes.OFFBOARD, sim.t)
    sim.hold_setpoint(v, (0, 0, 0), 3.0, mask=VEL_ONLY, vel=(1.0, 0.0, 0.0))
    # PX4's velocity PID: its integral overshoots a step by about a tenth, then settles.
    assert v.vel[0] == pytest.approx(1.0, abs=0.12)
    # Body frame: with the vehicle yawed 90 deg, "forward" is east.
    v.yaw = math.pi / 2
    for _ in range(60):
        v.on_local_setpoint(
            sim.t,
            mav.MAV_FRAME_BODY_NED,
            VEL_ONLY | 1024,
            (0, 0, 0),
            (1.0, 0.0, 0.0),
            (0, 0, 0),
            0.0,
            0.0,
        )
        sim.run(0.05)
    assert v.vel[1] == pytest.approx(1.0, abs=0.12) and abs(v.vel[0]) < 0.12


def test_land_touchdown_then_auto_disarm_after_com_disarm_land():
    sim = Sim(COM_DISARM_LAND=1.5)
    v = sim.airborne()
    assert v.disarm(sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED  # in the air
    assert v.set_mode(modes.LAND, sim.t) == mav.MAV_RESULT_ACCEPTED
    assert v.landed_state() == mav.MAV_LANDED_STATE_LANDING
    assert sim.run(20, lambda: v.landed)
    assert v.armed and v.pos[2] == 0.0
    landed_at = sim.t
    assert sim.run(3, lambda: not v.armed)
    assert sim.t - landed_at == pytest.approx(1.5, abs=0.05)
    assert "Disarmed by auto disarm on land" in texts(v)


def test_preflight_auto_disarm_after_com_disarm_prflt():
    sim = Sim(COM_DISARM_PRFLT=2.0)
    sim.run(1.0)
    sim.v.arm(sim.t)
    armed_at = sim.t
    assert sim.run(5, lambda: not sim.v.armed)
    assert sim.t - armed_at == pytest.approx(2.0, abs=0.05)
    assert sim.v.landed and sim.v.pos[2] == 0.0


def test_rtl_climbs_to_return_alt_flies_home_and_lands():
    sim = Sim(RTL_RETURN_ALT=6.0, MPC_XY_CRUISE=3.0)
    v = sim.airborne()
    sim.setpoint(v, (8.0, -4.0, -2.5))
    v.set_mode(modes.OFFBOARD, sim.t)
    sim.hold_setpoint(v, (8.0, -4.0, -2.5), 8.0)
    assert v.set_mode(modes.RTL, sim.t) == mav.MAV_RESULT_ACCEPTED
    top_alt, top_speed = 0.0, 0.0

    def done():
        nonlocal top_alt, top_speed
        top_alt = max(top_alt, -v.pos[2])
        top_speed = max(top_speed, float(np.hypot(v.vel[0], v.vel[1])))
        return not v.armed

    assert sim.run(60, done)
    assert top_alt == pytest.approx(6.0, abs=0.3)
    assert top_speed <= 3.05
    assert np.hypot(v.pos[0], v.pos[1]) < 0.3


def test_mpc_params_change_only_that_vehicles_dynamics():
    sim = Sim(n=2)
    for v in sim.vehicles:
        sim.run(1.0)
        v.arm(sim.t)
        v.takeoff(sim.t)
    assert sim.run(15, lambda: all(v.mode == modes.HOLD for v in sim.vehicles))
    slow = sim.vehicles[0]
    slow.set_param("MPC_XY_VEL_MAX", 1.5)
    for v in sim.vehicles:
        sim.setpoint(v, (30.0, 0.0, -2.5))
        v.set_mode(modes.OFFBOARD, sim.t)
    tops = [0.0, 0.0]
    for _ in range(200):
        for v in sim.vehicles:
            sim.setpoint(v, (30.0, 0.0, -2.5))
        sim.run(0.05)
        for i, v in enumerate(sim.vehicles):
            tops[i] = max(tops[i], float(np.hypot(v.vel[0], v.vel[1])))
    assert tops[0] <= 1.5 * 1.12  # the velocity PID's overshoot of its clamped setpoint
    assert tops[1] > 5.0


def test_failure_injection_is_gated_by_sys_failure_en():
    sim = Sim()
    v = sim.v
    assert v.inject_failure(mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF) == 2  # denied
    v.set_param("SYS_FAILURE_EN", 1)
    assert v.inject_failure(mav.FAILURE_UNIT_SENSOR_GYRO, mav.FAILURE_TYPE_OFF) == 3
    assert v.inject_failure(mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_STUCK) == 3
    assert v.inject_failure(mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, mav.FAILURE_TYPE_OFF) == 0
    assert v.failures.link_off
    assert v.inject_failure(mav.FAILURE_UNIT_SYSTEM_MAVLINK_SIGNAL, mav.FAILURE_TYPE_OK) == 0
    assert not v.failures.link_off


def test_gps_loss_in_flight_dead_reckons_then_descends_and_blocks_arming():
    sim = Sim(SYS_FAILURE_EN=1, EKF2_NOAID_TOUT=2_000_000)
    v = sim.airborne()
    mode_before = v.mode
    assert v.inject_failure(mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF) == 0
    sim.run(0.1)
    lost_s = sim.t
    assert not v.gnss_fix(sim.t) and v.position_valid(sim.t)  # EKF2 dead-reckons
    assert v.mode == mode_before
    assert sim.run(3.0, lambda: not v.position_valid(sim.t))
    assert 1.9 <= sim.t - lost_s <= 2.1  # EKF2_NOAID_TOUT
    assert v.mode == modes.LAND  # PX4's Descend, reported as Land
    assert "Failsafe: no position estimate, descending" in texts(v)
    assert sim.run(30, lambda: not v.armed)
    assert v.arm(sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_descend_without_a_position_coasts_level_instead_of_braking():
    sim = Sim(SYS_FAILURE_EN=1, EKF2_NOAID_TOUT=500_000)
    v = sim.airborne()
    v.inject_failure(mav.FAILURE_UNIT_SENSOR_GPS, mav.FAILURE_TYPE_OFF)
    assert sim.run(1.0, lambda: v.mode == modes.LAND)
    v.vel[:2] = [2.0, 0.0]  # flying north at 2 m/s as it begins to descend
    north0, alt0 = float(v.pos[0]), -float(v.pos[2])
    sim.run(2.0)
    assert v.vel[0] == pytest.approx(2.0, abs=0.1)  # no horizontal control: it coasts
    assert float(v.pos[0]) - north0 == pytest.approx(4.0, abs=0.3)
    assert alt0 - (-float(v.pos[2])) == pytest.approx(2 * 0.7, abs=0.3)  # MPC_LAND_SPEED


def test_motor_failure_in_flight_falls_and_disarms_on_impact():
    sim = Sim(SYS_FAILURE_EN=1)
    v = sim.airborne()
    v.inject_failure(mav.FAILURE_UNIT_SYSTEM_MOTOR, mav.FAILURE_TYPE_OFF)
    assert v.system_status() == mav.MAV_STATE_CRITICAL
    assert sim.run(3, lambda: v.landed)
    assert not v.armed
    assert "Vehicle crashed: disarmed" in texts(v)
    assert v.preflight_failure(sim.t) == "Arming denied: motor failure"


def test_battery_drains_faster_in_flight():
    sim = Sim()
    sim.run(10.0)
    idle = sim.v.battery.consumed_mah
    sim.airborne()
    before = sim.v.battery.consumed_mah
    sim.run(10.0)
    assert sim.v.battery.consumed_mah - before > 10 * idle
    assert 0.0 < sim.v.battery.remaining < 1.0


def test_arming_needs_a_ground_station_heartbeat_within_com_dl_loss_t():
    """Without RC, PX4 arms only with a data link: a MAV_TYPE_GCS heartbeat no older than
    COM_DL_LOSS_T (rcAndDataLinkCheck.cpp). MAVSDK as a ground station sends one a second."""
    sim = Sim(gcs=False, COM_DL_LOSS_T=5)
    sim.run(1.0)
    v = sim.v
    assert v.arm(sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED
    assert "Preflight Fail: No connection to the ground control station" in texts(v)
    v.gcs_heartbeat(sim.t)
    sim.run(4.9)
    assert v.arm(sim.t) == mav.MAV_RESULT_ACCEPTED
    assert v.disarm(sim.t) == mav.MAV_RESULT_ACCEPTED
    sim.run(0.2)  # the heartbeat is now older than COM_DL_LOSS_T
    assert v.arm(sim.t) == mav.MAV_RESULT_TEMPORARILY_REJECTED


def test_setpoint_frames_as_px4_takes_them():
    """LOCAL_NED takes everything; BODY_NED ignores the position; the offset frames and a
    force setpoint are rejected, with one STATUSTEXT a second (mavlink_receiver.cpp)."""
    sim = Sim()
    v = sim.airborne()
    here = tuple(v.pos)
    zero = (0.0, 0.0, 0.0)
    both = 0b0000_1101_1100_0000  # position and velocity
    assert v.on_local_setpoint(
        sim.t, mav.MAV_FRAME_BODY_NED, both, (5, 0, 0), (1, 0, 0), zero, 0, 0
    )
    assert np.isnan(v.setpoint.pos).all() and v.setpoint.vel[0] == pytest.approx(1.0)
    v.outbox.clear()
    rejected = [mav.MAV_FRAME_LOCAL_OFFSET_NED, mav.MAV_FRAME_BODY_OFFSET_NED, mav.MAV_FRAME_GLOBAL]
    for frame in rejected:
        for _ in range(5):
            assert not v.on_local_setpoint(sim.t, frame, POS_ONLY, here, zero, zero, 0.0, 0.0)
    assert texts(v) == [f"SET_POSITION_TARGET_LOCAL_NED frame {f} unsupported" for f in rejected]
    force = 0b0000_1110_0011_1111  # acceleration as force
    assert not v.on_local_setpoint(
        sim.t, mav.MAV_FRAME_LOCAL_NED, force, zero, zero, (1, 0, 0), 0, 0
    )
    assert texts(v)[-1] == "SET_POSITION_TARGET_LOCAL_NED force not supported"


@pytest.mark.parametrize("trig_s", [0.5, 2.0])
def test_land_detection_takes_lndmc_trig_time_on_the_ground(trig_s):
    sim = Sim(LNDMC_TRIG_TIME=trig_s, COM_DISARM_LAND=-1.0)
    v = sim.airborne()
    v.set_mode(modes.LAND, sim.t)
    assert sim.run(20, lambda: v.pos[2] >= -0.01)
    touched = sim.t
    assert sim.run(5, lambda: v.landed)
    assert sim.t - touched == pytest.approx(trig_s, abs=0.03)


def test_offboard_acceleration_is_limited_by_tilt_not_mpc_acc_hor():
    """PX4 flies offboard setpoints without its trajectory generator: a far position
    setpoint accelerates the vehicle well past MPC_ACC_HOR (PositionControl.cpp), up to the
    tilt limit g * tan(MPC_TILTMAX_AIR); Hold, an auto mode, keeps to MPC_ACC_HOR."""
    sim = Sim(MPC_ACC_HOR=2.0, MPC_TILTMAX_AIR=30.0)
    v = sim.airborne()
    sim.setpoint(v, (40.0, 0.0, -2.5))
    v.set_mode(modes.OFFBOARD, sim.t)
    peak = 0.0
    for _ in range(40):
        sim.setpoint(v, (40.0, 0.0, -2.5))
        sim.run(0.05)
        peak = max(peak, float(np.hypot(v.acc[0], v.acc[1])))
    assert 4.0 < peak <= 9.80665 * math.tan(math.radians(30.0)) + 0.05
    v.set_mode(modes.HOLD, sim.t)
    sim.run(0.3)  # the attitude's response to the last offboard command (tau 0.1 s)
    braking = 0.0
    for _ in range(60):
        sim.run(0.05)
        braking = max(braking, float(np.hypot(v.acc[0], v.acc[1])))
    assert braking <= 2.0 + 0.05
