"""Obstacle sensor emulation: what each vehicle's onboard sensor would report.

For each vehicle carrying a sensor and each obstacle whose surface is within ``range_m`` (and
inside the field of view around the vehicle's heading), one return per scan at ``rate_hz``:
range and bearing to the obstacle's centre and the bearings of its left and right edges
(the paper's D, θ_LOL, θ_LOR), with Gaussian noise. Optional, off by default: dropouts,
clutter (false returns anywhere in range) and occlusion by a nearer obstacle. Seeded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import msgspec
import numpy as np

from flightsw.adsb import ADSB_REPORT_PERIOD_S
from flightsw.core.config import SensorConfig
from flightsw.core.messages import DetectionMsg

CLUTTER = -1
"""Label of a false return in :class:`Scan`."""


@dataclass(frozen=True)
class Scan:
    """The returns of one scan of every vehicle, with the truth behind each."""

    t_s: float
    detections: list[list[DetectionMsg]]
    """Per vehicle index: its returns."""
    labels: list[list[int]]
    """Per vehicle index: the obstacle index behind each return, or CLUTTER."""


def as_emulated(config: SensorConfig) -> SensorConfig:
    """The sensor the fast simulator emulates for ``config``: itself, or under ``source =
    "adsb"`` the obstacles' ADS-B broadcasts as each vehicle's receiver hears them (every
    obstacle, at any range and all around, twice a second, at its true position; in a
    full-stack run the mock autopilot forwards them instead, :mod:`sitl.mock_autopilot.traffic`).
    ADS-B carries no size: :class:`SensorEmulator` then reports the edges of a disc of
    ``sensor.adsb_radius_m``, as the agent does on the full stack (:mod:`flightsw.adsb`)."""
    if config.source != "adsb":
        return config
    return msgspec.structs.replace(
        config, range_m=1e6, fov_deg=360.0, rate_hz=1.0 / ADSB_REPORT_PERIOD_S, range_noise_m=0.0,
        bearing_noise_rad=0.0, dropout=0.0, clutter_per_scan=0.0, occlusion=False,
    )  # fmt: skip


class SensorEmulator:
    def __init__(self, config: SensorConfig, n: int, rng: np.random.Generator) -> None:
        self.config = config
        self.n = n
        self._rng = rng
        carriers = config.carried_by
        self._carries = [carriers is None or (i + 1) in carriers for i in range(n)]
        self._seq = [0] * n
        self._next_scan_s = 0.0

    def due(self, t_s: float) -> bool:
        return t_s + 1e-9 >= self._next_scan_s

    def scan(
        self,
        t_s: float,
        observer_ne_m: np.ndarray,
        observer_vel_ne_m_s: np.ndarray,
        heading_rad: np.ndarray,
        obstacles_ne_m: np.ndarray,
        radii_m: np.ndarray,
        true_ne_m: np.ndarray | None = None,
        bands_m: np.ndarray | None = None,
    ) -> Scan:
        """One scan at ``t_s``. ``observer_ne_m`` is where each vehicle believes it is (the
        return is reported from there); ``true_ne_m`` where it really is (geometry).
        ``bands_m`` ``(k, 2)``: the altitudes each obstacle spans (infinite: every one),
        measured from the returns' elevations with the bearing noise at that range (ADS-B
        carries no size: none)."""
        self._next_scan_s = t_s + 1.0 / self.config.rate_hz
        if self.config.source == "adsb":  # no size on ADS-B: the one the agents assume
            radii_m = np.full(len(radii_m), self.config.adsb_radius_m)
        true_ne = observer_ne_m if true_ne_m is None else true_ne_m
        dets: list[list[DetectionMsg]] = [[] for _ in range(self.n)]
        labels: list[list[int]] = [[] for _ in range(self.n)]
        for i in range(self.n):
            if not self._carries[i]:
                continue
            for j, rng_m, bearing, half in self._visible(
                true_ne[i], float(heading_rad[i]), obstacles_ne_m, radii_m
            ):
                if self.config.dropout and self._rng.random() < self.config.dropout:
                    continue
                band = None
                if bands_m is not None and self.config.source != "adsb":
                    band = self._band(bands_m[j], rng_m)
                dets[i].append(self._detection(i, t_s, observer_ne_m[i], observer_vel_ne_m_s[i],
                                               rng_m, bearing, half, band))  # fmt: skip
                labels[i].append(j)
            for rng_m, bearing, half in self._clutter(float(heading_rad[i])):
                dets[i].append(self._detection(i, t_s, observer_ne_m[i], observer_vel_ne_m_s[i],
                                               rng_m, bearing, half))  # fmt: skip
                labels[i].append(CLUTTER)
        return Scan(t_s, dets, labels)

    def _in_fov(self, bearing: float, heading: float) -> bool:
        if self.config.fov_deg >= 360.0:
            return True
        off = abs(math.remainder(bearing - heading, 2.0 * math.pi))
        return off <= math.radians(self.config.fov_deg) / 2.0

    def _visible(self, own_ne, heading, obstacles_ne, radii):
        """(index, centre range, centre bearing, edge half-angle) of obstacles in view."""
        rel = np.asarray(obstacles_ne) - np.asarray(own_ne)
        dist = np.hypot(rel[:, 0], rel[:, 1]) if len(rel) else np.zeros(0)
        found = []
        for j in np.argsort(dist):
            d, r = float(dist[j]), float(radii[j])
            if d - r > self.config.range_m or d <= 1e-6:
                continue
            bearing = math.atan2(rel[j, 1], rel[j, 0])
            half = math.asin(min(1.0, r / d))
            if not self._in_fov(bearing, heading):
                continue
            if self.config.occlusion and any(
                abs(math.remainder(bearing - b, 2.0 * math.pi)) < h for _, _, b, h in found
            ):
                continue
            found.append((int(j), d, bearing, half))
        return [(j, d, b, h) for j, d, b, h in found]

    def _clutter(self, heading: float):
        count = (
            self._rng.poisson(self.config.clutter_per_scan) if self.config.clutter_per_scan else 0
        )
        out = []
        for _ in range(count):
            d = self.config.range_m * math.sqrt(self._rng.uniform(0.04, 1.0))
            half_fov = math.radians(self.config.fov_deg) / 2.0
            bearing = heading + self._rng.uniform(-half_fov, half_fov)
            half = math.asin(min(1.0, self._rng.uniform(0.3, 1.5) / d))
            out.append((d, bearing, half))
        return out

    def _band(self, band_m: np.ndarray, range_m: float) -> tuple[float, float] | None:
        """An obstacle's altitudes as a return measures them: each end off by the bearing
        noise at ``range_m``; None for one spanning every altitude."""
        if not np.isfinite(band_m).all():
            return None
        sigma = self.config.bearing_noise_rad * range_m
        bottom = float(band_m[0]) + self._noise(sigma)
        top = max(bottom + 0.1, float(band_m[1]) + self._noise(sigma))
        return (bottom, top)

    def _noise(self, sigma: float) -> float:
        return float(self._rng.normal(0.0, sigma)) if sigma > 0.0 else 0.0

    def _detection(
        self, i, t_s, observer_ne, observer_vel, d, bearing, half, band=None
    ) -> DetectionMsg:
        sigma_b = self.config.bearing_noise_rad
        wrap = 2.0 * math.pi
        self._seq[i] += 1
        return DetectionMsg(
            sender_id=i + 1,
            seq=self._seq[i],
            t_s=t_s,
            observer_ne_m=(float(observer_ne[0]), float(observer_ne[1])),
            observer_vel_ne_m_s=(float(observer_vel[0]), float(observer_vel[1])),
            range_m=max(0.05, d + self._noise(self.config.range_noise_m)),
            bearing_rad=math.remainder(bearing + self._noise(sigma_b), wrap),
            left_edge_rad=math.remainder(bearing - half + self._noise(sigma_b), wrap),
            right_edge_rad=math.remainder(bearing + half + self._noise(sigma_b), wrap),
            altitude_band_m=band,
        )
