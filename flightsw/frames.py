"""The swarm frame and a vehicle's own local frame.

The swarm frame is local NED at the mission's ``origin_lla``; every position the vehicles
exchange is in it. A PX4 vehicle reports and takes positions in its own local NED frame,
whose origin is its home. The two differ by a translation: where the vehicle's home is in the
swarm frame (pymap3d, WGS-84). Over a swarm's few hundred metres the rotation between the two
tangent planes is below a milliradian, so a translation is all it takes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pymap3d


@dataclass(frozen=True)
class VehicleFrame:
    home_in_swarm_ned_m: np.ndarray
    """Where the vehicle's local origin (its home) is in the swarm frame, ``(3,)``."""

    @classmethod
    def from_home(
        cls,
        origin_lla: tuple[float, float, float],
        home_lat_deg: float,
        home_lon_deg: float,
        home_alt_amsl_m: float,
    ) -> VehicleFrame:
        lat0, lon0, h0 = origin_lla
        n, e, d = pymap3d.geodetic2ned(home_lat_deg, home_lon_deg, home_alt_amsl_m, lat0, lon0, h0)
        return cls(np.array([float(n), float(e), float(d)]))

    def to_swarm(self, pos_local_ned_m: np.ndarray) -> np.ndarray:
        return np.asarray(pos_local_ned_m, float) + self.home_in_swarm_ned_m

    def to_local(self, pos_swarm_ned_m: np.ndarray) -> np.ndarray:
        return np.asarray(pos_swarm_ned_m, float) - self.home_in_swarm_ned_m
