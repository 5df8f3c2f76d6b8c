"""Traffic from the autopilot's ADS-B receiver as returns of the vehicle's own sensor.

PX4 forwards what its ADS-B receiver hears as ADSB_VEHICLE; MAVSDK's transponder plugin
hands each report over with the intruder's WGS-84 position, course over ground and speed.
An agent whose scenario says ``sensor.source = "adsb"`` turns each report into a
:class:`~flightsw.core.messages.DetectionMsg` seen from its own position: range and bearing of
the intruder's reported centre, and edges for ``sensor.adsb_radius_m`` (ADS-B carries no
size). From there the returns take the same path as any other sensor's: the same validation,
the same counting, the same tracker.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import pymap3d

from flightsw.core.messages import DetectionMsg

ADSB_REPORT_PERIOD_S = 0.5
"""ADS-B position messages come about twice a second (1090ES: 2 Hz)."""


@dataclass(frozen=True)
class AdsbReport:
    """One ADSB_VEHICLE: as MAVSDK hands it to the agent, or as the mock sends it."""

    icao_address: int
    lat_deg: float
    lon_deg: float
    alt_amsl_m: float
    heading_deg: float
    """Course over ground, degrees clockwise from north."""
    horizontal_speed_m_s: float
    received_s: float = 0.0
    """When the report arrived (monotonic clock; the agent's side only)."""
    callsign: str = ""


def intruder_ne_m(
    report: AdsbReport, origin_lla: tuple[float, float, float]
) -> tuple[float, float]:
    """Where the intruder is in the swarm frame (north, east metres from ``origin_lla``)."""
    lat0, lon0, h0 = origin_lla
    n, e, _ = pymap3d.geodetic2ned(
        report.lat_deg, report.lon_deg, report.alt_amsl_m, lat0, lon0, h0
    )
    return float(n), float(e)


def adsb_detection(
    report: AdsbReport,
    origin_lla: tuple[float, float, float],
    *,
    t_s: float,
    observer_id: int,
    seq: int,
    observer_ne_m: tuple[float, float],
    observer_vel_ne_m_s: tuple[float, float],
    radius_m: float,
) -> DetectionMsg | None:
    """``report`` as a return of vehicle ``observer_id``'s sensor at mission time ``t_s``,
    or None when the intruder is where the vehicle is (no bearing) or its numbers are not
    finite."""
    if not all(math.isfinite(x) for x in (report.lat_deg, report.lon_deg, report.alt_amsl_m)):
        return None
    n, e = intruder_ne_m(report, origin_lla)
    dn, de = n - observer_ne_m[0], e - observer_ne_m[1]
    range_m = math.hypot(dn, de)
    if range_m <= 1e-3:
        return None
    bearing = math.atan2(de, dn)
    half = math.asin(min(1.0, radius_m / range_m))
    wrap = 2.0 * math.pi
    return DetectionMsg(
        sender_id=observer_id,
        seq=seq,
        t_s=t_s,
        observer_ne_m=(float(observer_ne_m[0]), float(observer_ne_m[1])),
        observer_vel_ne_m_s=(float(observer_vel_ne_m_s[0]), float(observer_vel_ne_m_s[1])),
        range_m=range_m,
        bearing_rad=math.remainder(bearing, wrap),
        left_edge_rad=math.remainder(bearing - half, wrap),
        right_edge_rad=math.remainder(bearing + half, wrap),
    )
