"""The scenario's obstacles as each vehicle's ADS-B receiver hears them: ADSB_VEHICLE.

An obstacle that broadcasts ADS-B (a crewed aircraft, or a drone with Remote ID over ADS-B)
reports its position, course and speed about twice a second; PX4 forwards what its receiver
hears on the offboard link as ADSB_VEHICLE (``mavlink_main.cpp`` streams it in onboard mode
at full rate). The obstacles move on the mission clock, which starts at the ground station's
``start`` epoch, as the world's do (:mod:`sitl.world`); before it they have not set off.
"""

from __future__ import annotations

import math

import pymap3d

from flightsw.adsb import AdsbReport
from sitl.obstacles import ObstacleWorld

ICAO_BASE = 0xF00000
"""Obstacle k broadcasts ICAO address ``ICAO_BASE + k`` (a block no real registry uses)."""


class AdsbTraffic:
    """Reports of every obstacle at mission time ``t_s``, at ``altitude_m`` above the
    origin (the obstacles share the swarm's altitude: the grid is 2-D)."""

    def __init__(
        self, obstacles: ObstacleWorld, origin_lla: tuple[float, float, float], altitude_m: float
    ) -> None:
        self.obstacles = obstacles
        self.origin_lla = origin_lla
        self.altitude_m = altitude_m
        self.epoch_unix_s: float | None = None

    def start(self, epoch_unix_s: float) -> None:
        if self.epoch_unix_s is None:
            self.epoch_unix_s = epoch_unix_s

    def reports(self, now_unix_s: float) -> list[AdsbReport]:
        t_s = 0.0 if self.epoch_unix_s is None else max(0.0, now_unix_s - self.epoch_unix_s)
        pos = self.obstacles.positions_ne_m(t_s)
        vel = self.obstacles.velocities_ne_m_s(t_s)
        lat0, lon0, h0 = self.origin_lla
        out = []
        for k in range(len(self.obstacles)):
            lat, lon, alt = pymap3d.ned2geodetic(
                float(pos[k, 0]), float(pos[k, 1]), -self.altitude_m, lat0, lon0, h0
            )
            vn, ve = float(vel[k, 0]), float(vel[k, 1])
            moving = self.epoch_unix_s is not None
            out.append(
                AdsbReport(
                    icao_address=ICAO_BASE + k,
                    lat_deg=float(lat),
                    lon_deg=float(lon),
                    alt_amsl_m=float(alt),
                    heading_deg=math.degrees(math.atan2(ve, vn)) % 360.0 if moving else 0.0,
                    horizontal_speed_m_s=math.hypot(vn, ve) if moving else 0.0,
                    callsign=f"OBST{k + 1}",
                )
            )
        return out
