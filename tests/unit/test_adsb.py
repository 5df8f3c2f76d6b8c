"""ADS-B traffic: the mock's ADSB_VEHICLE for a scenario's obstacles, and the agent's
conversion of a report into a return of its own sensor."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mav

from flightsw.adsb import AdsbReport, adsb_detection, intruder_ne_m
from flightsw.core.config import ObstacleConfig
from flightsw.core.validate import check_own_detection
from sitl.mock_autopilot.params import ParamStore
from sitl.mock_autopilot.telemetry import TelemetryEncoder
from sitl.mock_autopilot.traffic import ICAO_BASE, AdsbTraffic
from sitl.mock_autopilot.vehicle import Vehicle
from sitl.obstacles import ObstacleWorld

ORIGIN = (47.397742, 8.545594, 488.0)


def _traffic() -> AdsbTraffic:
    obstacles = [ObstacleConfig(start_ne_m=[-1.0, 65.0], velocity_ne_m_s=[0.0, -1.0])]
    return AdsbTraffic(ObstacleWorld.from_config(obstacles), ORIGIN, altitude_m=10.0)


def test_obstacles_stand_until_the_start_then_move_on_the_mission_clock():
    traffic = _traffic()
    before = traffic.reports(1000.0)[0]
    assert before.horizontal_speed_m_s == 0.0
    traffic.start(1000.0)
    traffic.start(2000.0)  # a repeated start does not move the clock
    r = traffic.reports(1010.0)[0]
    assert r.icao_address == ICAO_BASE and r.callsign == "OBST1"
    assert intruder_ne_m(r, ORIGIN) == pytest.approx((-1.0, 55.0), abs=0.01)  # 10 s west
    assert r.heading_deg == pytest.approx(270.0) and r.horizontal_speed_m_s == pytest.approx(1.0)
    assert r.alt_amsl_m == pytest.approx(498.0, abs=0.01)


def test_adsb_vehicle_carries_the_report_as_pymavlink_decodes_it():
    r = _traffic().reports(0.0)[0]
    enc = TelemetryEncoder(Vehicle(1, ParamStore()))
    msg = mav.MAVLink(None).decode(bytearray(enc.adsb_vehicle(r)))
    assert msg.get_type() == "ADSB_VEHICLE" and msg.ICAO_address == ICAO_BASE
    assert msg.lat == round(r.lat_deg * 1e7) and msg.altitude == round(r.alt_amsl_m * 1000)
    assert msg.flags & mav.ADSB_FLAGS_VALID_COORDS and msg.callsign == "OBST1"


def test_a_report_becomes_a_return_from_the_own_position_with_the_configured_radius():
    traffic = _traffic()
    traffic.start(0.0)
    report = traffic.reports(5.0)[0]  # the obstacle at (-1, 60)
    det = adsb_detection(report, ORIGIN, t_s=5.0, observer_id=2, seq=7, observer_ne_m=(-1.0, 40.0),
                         observer_vel_ne_m_s=(0.0, 2.0), radius_m=3.0)  # fmt: skip
    assert det is not None and det.sender_id == 2 and det.t_s == 5.0
    assert det.range_m == pytest.approx(20.0, abs=0.01)
    assert det.bearing_rad == pytest.approx(math.pi / 2, abs=1e-3)  # due east
    half = math.asin(3.0 / 20.0)
    assert det.right_edge_rad - det.left_edge_rad == pytest.approx(2 * half, abs=1e-6)
    assert check_own_detection(det, swarm_size=3, own_id=2) is None
    assert check_own_detection(det, swarm_size=3, own_id=1) == "impersonation"


def test_an_unusable_report_is_no_return():
    bad = AdsbReport(1, float("nan"), 8.5, 500.0, 0.0, 0.0, received_s=0.0)
    kw = dict(t_s=1.0, observer_id=1, seq=1, observer_ne_m=(0.0, 0.0),
              observer_vel_ne_m_s=(0.0, 0.0), radius_m=3.0)  # fmt: skip
    assert adsb_detection(bad, ORIGIN, **kw) is None
    here = AdsbReport(1, ORIGIN[0], ORIGIN[1], 500.0, 0.0, 0.0, received_s=0.0)
    assert adsb_detection(here, ORIGIN, **kw) is None
    assert np.isfinite(ORIGIN).all()
