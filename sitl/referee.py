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

from flightsw.core.agent import Mission
from flightsw.core.energy import RotorcraftPowerModel
from flightsw.core.metrics import d_rms_from_radii_m, slot_errors_m

ABOVE_CRUISE_FACTOR = 1.05
"""A vehicle flies "above cruise" faster than this times the cruise speed (the margin keeps
the controller's ripple about cruise out of the count)."""


@dataclass
class Referee:
    mission: Mission
    min_separation_m: float
    power_model: RotorcraftPowerModel = field(default_factory=RotorcraftPowerModel)
    obstacle_bands_m: np.ndarray | None = None
    """``(k, 2)``: the altitudes each obstacle spans (±inf: every one); None: all do. A
    vehicle above or below one is as far from it as from the nearest point of its cylinder."""

    t_s: float | None = None
    completed_s: float | None = None
    depart_s: float | None = None
    min_separation_seen_m: float = math.inf
    min_separation_to_lost_m: float = math.inf
    """Closest a flying vehicle came to one no longer in the mission (3-D, m)."""
    min_obstacle_clearance_m: float = math.inf
    separation_violations: int = 0
    obstacle_violations: int = 0
    first_obstacle_violation_s: float | None = None
    first_violation_by_obstacle_s: list[float | None] = field(default_factory=list)
    """Per obstacle, when a vehicle first came inside its safety distance."""
    leader_changes: int = 0
    leader_id: int = 0
    _pairs_violating: np.ndarray | None = None
    _obstacle_violating: np.ndarray | None = None
    _last_pos: np.ndarray | None = None
    path_length_m: np.ndarray | None = None
    energy_j: np.ndarray | None = None
    peak_speed_m_s: float = 0.0
    """Highest horizontal ground speed of any vehicle."""
    time_above_cruise_s: np.ndarray | None = None
    """Per vehicle: time flown faster than cruise (by more than 5 %)."""

    def __post_init__(self) -> None:
        n = self.mission.size
        goal = np.asarray(self.mission.route.goal_ne_m, float)
        self._goal_ne = goal
        self._goal_slots_ne = self.mission.tshape(goal).slots_ne_m()
        self.path_length_m = np.zeros(n)
        self.energy_j = np.zeros(n)
        self.time_above_cruise_s = np.zeros(n)
        self._rows, self._cols = np.triu_indices(n, k=1)  # every pair once, in pdist's order
        self._goal_spread_m = float(np.abs(self._goal_slots_ne - goal).max())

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
        active: np.ndarray | None = None,
    ) -> float:
        """Take in one instant of truth; ``slots`` are the slots the drones say they hold.
        Returns the true d_rms at that instant (drone i against slot ``slots[i]``).
        Vehicles not ``active`` (lost, landed out of the way) no longer count."""
        n = self.mission.size
        pos = np.asarray(pos_ned_m, float)
        ne = pos[:, :2]
        act = np.ones(n, dtype=bool) if active is None else np.asarray(active, dtype=bool)
        dt = 0.0 if self.t_s is None else t_s - self.t_s
        self.t_s = t_s
        if departed and self.depart_s is None:
            self.depart_s = t_s

        if self._last_pos is not None:
            step = pos - self._last_pos
            self.path_length_m += np.sqrt((step * step).sum(axis=1)) * act
        self._last_pos = pos.copy()
        self.energy_j += self.power_model.power_w(vel_ned_m_s, acc_ned_m_s2) * dt * act

        self.check_separations(t_s, pos, obstacles_ne_m, obstacle_radii_m, act)
        speed_h = np.hypot(vel_ned_m_s[:, 0], vel_ned_m_s[:, 1])
        self.peak_speed_m_s = max(
            self.peak_speed_m_s,
            float(speed_h.max() if act.all() else speed_h[act].max(initial=0.0)),
        )
        above = speed_h > self.mission.route.cruise_speed_m_s * ABOVE_CRUISE_FACTOR
        self.time_above_cruise_s += dt * (above & act)

        if leader_id and leader_id != self.leader_id:
            # Changes of the consensus leader after departure (before it, the slots are
            # the initial ones and a first report is not a change).
            if self.leader_id and departed:
                self.leader_changes += 1
            self.leader_id = leader_id

        tol = self.mission.arrival_tolerance_m
        flying = ne[act]
        if self.completed_s is None and self._near_goal(flying, tol):
            errors, slot_of = slot_errors_m(flying, self._goal_slots_ne)
            # With a vehicle lost, the goal is the centroid of the slots still held.
            centre = self._goal_slots_ne[slot_of].mean(axis=0)
            if errors.max() <= tol and np.linalg.norm(flying.mean(axis=0) - centre) <= tol:
                self.completed_s = t_s
        radii = self.mission.model_radii_m
        return d_rms_from_radii_m(
            flying.tolist(), [radii[s] for s, a in zip(slots, act, strict=True) if a]
        )

    def check_separations(
        self,
        t_s: float,
        pos_ned_m: np.ndarray,
        obstacles_ne_m: np.ndarray,
        obstacle_radii_m: np.ndarray,
        act: np.ndarray,
    ) -> None:
        """Separations between the ``act``ive vehicles and to the obstacles at one instant:
        the closest seen and each onset of a violation. Called at every physics substep, so
        a pass between two control ticks is seen."""
        pos = np.asarray(pos_ned_m, float)
        ne = pos[:, :2]
        n = self.mission.size
        if n >= 2:
            rows, cols = self._rows, self._cols
            diff = pos[rows] - pos[cols]
            dists = np.sqrt((diff * diff).sum(axis=1))
            if not act.all():
                to_lost = np.where(act[rows] != act[cols], dists, np.inf)
                self.min_separation_to_lost_m = min(
                    self.min_separation_to_lost_m, float(to_lost.min())
                )
                dists = np.where(act[rows] & act[cols], dists, np.inf)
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
            rel = ne[:, None, :] - obstacles_ne_m[None, :, :]
            centre = np.sqrt((rel * rel).sum(axis=2))
            clearance = centre - np.asarray(obstacle_radii_m)[None, :]
            if self.obstacle_bands_m is not None:
                alt = -pos[:, 2:3]
                bands = self.obstacle_bands_m
                gap = np.maximum(0.0, np.maximum(bands[None, :, 0] - alt, alt - bands[None, :, 1]))
                clearance = np.where(
                    gap > 0.0, np.hypot(np.maximum(clearance, 0.0), gap), clearance
                )
            clearance = np.where(act[:, None], clearance, np.inf)
            self.min_obstacle_clearance_m = min(
                self.min_obstacle_clearance_m, float(clearance.min())
            )
            violating = clearance < self.min_separation_m
            previous = (
                self._obstacle_violating
                if self._obstacle_violating is not None
                else np.zeros_like(violating)
            )
            onset = violating & ~previous
            onsets = int(np.count_nonzero(onset))
            self.obstacle_violations += onsets
            firsts = self.first_violation_by_obstacle_s
            firsts += [None] * (violating.shape[1] - len(firsts))
            if onsets:
                if self.first_obstacle_violation_s is None:
                    self.first_obstacle_violation_s = t_s
                for j in np.flatnonzero(onset.any(axis=0)):
                    if firsts[j] is None:
                        firsts[j] = t_s
            self._obstacle_violating = violating

    def _near_goal(self, flying: np.ndarray, tol: float) -> bool:
        """Cheap test first: the swarm is within its own size of the goal."""
        centre = flying.sum(axis=0) / len(flying)  # the mean, without its wrapper's cost
        return math.hypot(*(centre - self._goal_ne).tolist()) <= self._goal_spread_m + tol

    @property
    def collisions(self) -> int:
        return self.separation_violations + self.obstacle_violations


@dataclass
class ReformWatch:
    """When the formation is restored after an obstacle, judged from ground truth alone.

    At each instant the formation's slots are placed about the swarm's true centroid
    projected on the route line (so a swarm off its route is out of formation, and one
    that merely lags along it is not: mission time counts the lag), drones are matched to
    slots by optimal assignment, and the formation is *disturbed* once some drone is more
    than ``disturbed_m`` from its slot or the true d_rms exceeds it, and *restored* at the
    first instant after that when every drone is within ``restored_m`` of its slot and the
    d_rms is under ``restored_m``.
    """

    mission: Mission
    restored_m: float = 1.0
    disturbed_m: float = 2.0
    disturbed_s: float | None = None
    restored_s: float | None = None

    def observe(self, t_s: float, flying_ne_m: np.ndarray, since_s: float | None) -> None:
        """One instant of the ``flying`` vehicles' true positions; nothing is judged before
        ``since_s`` (the first detection)."""
        if since_s is None or t_s < since_s or self.restored_s is not None:
            return
        ne = np.asarray(flying_ne_m, dtype=float)
        if len(ne) == 0:
            return
        route = self.mission.route
        start, u = np.asarray(route.start_ne_m, float), route.direction_ne
        reference = start + u * float((ne.mean(axis=0) - start) @ u)
        errors, slot_of = slot_errors_m(ne, self.mission.tshape(reference).slots_ne_m())
        radii = self.mission.model_radii_m
        d_rms = d_rms_from_radii_m(ne.tolist(), [radii[s] for s in slot_of])
        worst = max(float(errors.max()), d_rms)
        if self.disturbed_s is None:
            if worst > self.disturbed_m:
                self.disturbed_s = t_s
        elif worst < self.restored_m:
            self.restored_s = t_s
