"""The referee: watches ground truth and keeps the mission metrics.

It sees what no vehicle sees (true positions, true obstacles) and judges the flight by the
measures of the design: mission time (until the centroid is at the goal and the formation is
restored), separations, collisions, path length, energy and leader changes. The fast simulator
and the full-stack world feed it the same way.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial.distance import pdist

from flightsw.core.agent import Mission
from flightsw.core.metrics import d_rms_from_radii_m, slot_errors_m
from sitl.energy import RotorcraftPowerModel


@dataclass
class Referee:
    mission: Mission
    min_separation_m: float
    power_model: RotorcraftPowerModel = field(default_factory=RotorcraftPowerModel)

    t_s: float | None = None
    completed_s: float | None = None
    depart_s: float | None = None
    min_separation_seen_m: float = math.inf
    min_obstacle_clearance_m: float = math.inf
    separation_violations: int = 0
    obstacle_violations: int = 0
    first_obstacle_violation_s: float | None = None
    leader_changes: int = 0
    leader_id: int = 0
    _pairs_violating: np.ndarray | None = None
    _obstacle_violating: np.ndarray | None = None
    _last_pos: np.ndarray | None = None
    path_length_m: np.ndarray | None = None
    energy_j: np.ndarray | None = None

    def __post_init__(self) -> None:
        n = self.mission.size
        goal = np.asarray(self.mission.route.goal_ne_m, float)
        self._goal_ne = goal
        self._goal_slots_ne = self.mission.tshape(goal).slots_ne_m()
        self.path_length_m = np.zeros(n)
        self.energy_j = np.zeros(n)

    def observe(
        self,
        t_s: float,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        acc_ned_m_s2: np.ndarray,
        obstacles_ne_m: np.ndarray,
        obstacle_radii_m: np.ndarray,
        leader_id: int,
        slots: list[int],
        departed: bool,
    ) -> float:
        """Take in one instant of truth; ``slots`` are the slots the drones say they hold.
        Returns the true d_rms at that instant (drone i against slot ``slots[i]``)."""
        n = self.mission.size
        pos = np.asarray(pos_ned_m, float)
        ne = pos[:, :2]
        dt = 0.0 if self.t_s is None else t_s - self.t_s
        self.t_s = t_s
        if departed and self.depart_s is None:
            self.depart_s = t_s

        if self._last_pos is not None:
            self.path_length_m += np.linalg.norm(pos - self._last_pos, axis=1)
        self._last_pos = pos.copy()
        self.energy_j += self.power_model.power_w(vel_ned_m_s, acc_ned_m_s2) * dt

        if n >= 2:
            dists = pdist(pos)
            self.min_separation_seen_m = min(self.min_separation_seen_m, float(dists.min()))
            violating = dists < self.min_separation_m
            previous = (
                self._pairs_violating
                if self._pairs_violating is not None
                else np.zeros_like(violating)
            )
            self.separation_violations += int(np.count_nonzero(violating & ~previous))
            self._pairs_violating = violating

        if len(obstacles_ne_m):
            centre = np.linalg.norm(ne[:, None, :] - obstacles_ne_m[None, :, :], axis=2)
            clearance = centre - np.asarray(obstacle_radii_m)[None, :]
            self.min_obstacle_clearance_m = min(
                self.min_obstacle_clearance_m, float(clearance.min())
            )
            violating = clearance < self.min_separation_m
            previous = (
                self._obstacle_violating
                if self._obstacle_violating is not None
                else np.zeros_like(violating)
            )
            onsets = int(np.count_nonzero(violating & ~previous))
            self.obstacle_violations += onsets
            if onsets and self.first_obstacle_violation_s is None:
                self.first_obstacle_violation_s = t_s
            self._obstacle_violating = violating

        if leader_id and leader_id != self.leader_id:
            if self.leader_id:
                self.leader_changes += 1
            self.leader_id = leader_id

        tol = self.mission.arrival_tolerance_m
        if (
            self.completed_s is None
            and float(np.linalg.norm(ne.mean(axis=0) - self._goal_ne)) <= tol
            and float(slot_errors_m(ne, self._goal_slots_ne)[0].max()) <= tol
        ):
            self.completed_s = t_s
        radii = self.mission.model_radii_m
        return d_rms_from_radii_m(ne.tolist(), [radii[s] for s in slots])

    @property
    def collisions(self) -> int:
        return self.separation_violations + self.obstacle_violations
