"""Where the vehicles are on Earth: swarm frame, each vehicle's local frame and WGS-84.

The swarm frame is local NED at the scenario's ``origin_lla``. Each vehicle has its own
local NED frame with the origin at its spawn point on the ground, which is also its home,
as a PX4 vehicle booted there would have. All conversions go through :mod:`pymap3d`,
vectorised over vehicles.
"""

from __future__ import annotations

import numpy as np
import pymap3d

DEFAULT_ORIGIN_LLA = (47.397742, 8.545594, 488.0)
"""PX4 SITL's default home (Zurich), used when no scenario gives an origin."""


class FleetGeodesy:
    def __init__(self, origin_lla: tuple[float, float, float], spawn_ne_m: np.ndarray) -> None:
        spawn = np.asarray(spawn_ne_m, dtype=float).reshape(-1, 2)
        self.n = len(spawn)
        self.origin_lla = tuple(float(x) for x in origin_lla)
        self.spawn_ne_m = spawn
        lat0, lon0, h0 = self.origin_lla
        lat, lon, alt = pymap3d.ned2geodetic(
            spawn[:, 0], spawn[:, 1], np.zeros(self.n), lat0, lon0, h0
        )
        self.home_lat = np.asarray(lat, dtype=float)
        self.home_lon = np.asarray(lon, dtype=float)
        self.home_alt = np.asarray(alt, dtype=float)

    def local_to_lla(self, pos_ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Geodetic (lat deg, lon deg, alt m AMSL) of each vehicle's local position ``(n, 3)``."""
        p = np.asarray(pos_ned_m, dtype=float).reshape(self.n, 3)
        lat, lon, alt = pymap3d.ned2geodetic(
            p[:, 0], p[:, 1], p[:, 2], self.home_lat, self.home_lon, self.home_alt
        )
        return np.asarray(lat), np.asarray(lon), np.asarray(alt)

    def lla_to_swarm(self, lat: np.ndarray, lon: np.ndarray, alt: np.ndarray) -> np.ndarray:
        lat0, lon0, h0 = self.origin_lla
        n, e, d = pymap3d.geodetic2ned(lat, lon, alt, lat0, lon0, h0)
        return np.stack([np.asarray(n), np.asarray(e), np.asarray(d)], axis=-1)

    def lla_to_local(self, index: int, lat: float, lon: float, alt: float) -> np.ndarray:
        """Vehicle ``index``'s local NED of a geodetic point (e.g. a global setpoint)."""
        n, e, d = pymap3d.geodetic2ned(
            lat, lon, alt, self.home_lat[index], self.home_lon[index], self.home_alt[index]
        )
        return np.array([float(n), float(e), float(d)])

    def local_to_lla_one(self, index: int, pos_ned_m: np.ndarray) -> tuple[float, float, float]:
        lat, lon, alt = pymap3d.ned2geodetic(
            float(pos_ned_m[0]),
            float(pos_ned_m[1]),
            float(pos_ned_m[2]),
            self.home_lat[index],
            self.home_lon[index],
            self.home_alt[index],
        )
        return float(lat), float(lon), float(alt)
