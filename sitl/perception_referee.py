"""Judges the swarm's obstacle picture against the true obstacles.

Each tick, every vehicle's confirmed tracks are matched to the true obstacles (nearest within
a gate) and their errors accumulated; tracks that match nothing are false tracks, and a threat
raised on one is a false threat.

The paper's equation-(3) estimate is a range rate: it sees only the obstacle's speed along
the line of sight, from one vehicle's own returns. It is scored as that, against the true
obstacle velocity projected on the true line of sight from the vehicle to the obstacle, and
the filter's velocity is projected on the same line and scored on exactly the same samples
(tick, vehicle, track; wherever that vehicle has an estimate of (3)): the fair pair. The
filter's full 2-D velocity error is kept beside it, over every matched track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from flightsw.core.agent import Diagnostics

MATCH_GATE_M = 5.0


@dataclass
class PerceptionReferee:
    n: int
    k: int
    first_detection_s: list[float | None] = field(default_factory=list)
    first_confirmed_s: list[float | None] = field(default_factory=list)
    first_threat_s: list[float | None] = field(default_factory=list)
    threat_danger_radius_m: list[float | None] = field(default_factory=list)
    """Per obstacle: the danger-zone radius when its threat was first raised."""
    threat_time_to_impact_s: list[float | None] = field(default_factory=list)
    """Per obstacle: the predicted time to impact when its threat was first raised."""
    first_held_by: list[dict[int, float]] = field(default_factory=list)
    """Per obstacle: vehicle index -> first time its tracker held the obstacle."""
    first_seen_by: list[dict[int, float]] = field(default_factory=list)
    """Per obstacle: vehicle index -> first time its own sensor returned it."""
    false_threats: int = 0
    false_tracks_ticks: int = 0
    _pos_sq: float = 0.0
    _vel_sq: float = 0.0
    _radial_sq: float = 0.0
    _paper_sq: float = 0.0
    _count: int = 0
    _paper_count: int = 0
    _false_raised: set[tuple[int, int]] = field(default_factory=set)
    pos_err_series: list[list[float]] = field(default_factory=list)
    vel_err_series: list[list[float]] = field(default_factory=list)
    held_series: list[list[int]] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.first_detection_s = [None] * self.k
        self.first_confirmed_s = [None] * self.k
        self.first_threat_s = [None] * self.k
        self.threat_danger_radius_m = [None] * self.k
        self.threat_time_to_impact_s = [None] * self.k
        self.first_held_by = [{} for _ in range(self.k)]
        self.first_seen_by = [{} for _ in range(self.k)]

    def saw(self, t_s: float, vehicle: int, labels: list[int]) -> None:
        for j in labels:
            if j >= 0:
                if self.first_detection_s[j] is None:
                    self.first_detection_s[j] = t_s
                self.first_seen_by[j].setdefault(vehicle, t_s)

    def observe(
        self,
        t_s: float,
        diagnostics: list[Diagnostics | None],
        obstacles_ne_m: np.ndarray,
        obstacle_vel_ne_m_s: np.ndarray,
        observers_ne_m: np.ndarray,
    ) -> None:
        """One tick: each vehicle's diagnostics (None: no longer flying) and true position
        ``observers_ne_m`` ``(n, 2)``, the obstacles' true positions and velocities."""
        pos_err: list[list[float]] = [[] for _ in range(self.k)]
        vel_err: list[list[float]] = [[] for _ in range(self.k)]
        for i, diag in enumerate(diagnostics):
            if diag is not None:
                self.observe_vehicle(
                    t_s, i, diag, obstacles_ne_m, obstacle_vel_ne_m_s, observers_ne_m[i],
                    pos_err, vel_err,
                )  # fmt: skip
        self.pos_err_series.append([float(np.mean(e)) if e else math.nan for e in pos_err])
        self.vel_err_series.append([float(np.mean(e)) if e else math.nan for e in vel_err])
        self.held_series.append([len(e) for e in pos_err])

    def observe_vehicle(
        self,
        t_s: float,
        i: int,
        diag: Diagnostics,
        obstacles_ne_m: np.ndarray,
        obstacle_vel_ne_m_s: np.ndarray,
        observer_ne_m,
        pos_err: list[list[float]] | None = None,
        vel_err: list[list[float]] | None = None,
    ) -> None:
        """Vehicle index ``i``'s picture at ``t_s``, seen from ``observer_ne_m``; its errors
        per obstacle are appended to ``pos_err`` and ``vel_err`` when given."""
        matched: dict[int, int] = {}
        for view in diag.tracks:
            j = self._match(view.pos_ne_m, obstacles_ne_m)
            if j is None:
                self.false_tracks_ticks += 1
                continue
            matched[view.track_id] = j
            truth_vel = obstacle_vel_ne_m_s[j]
            ep = math.dist(view.pos_ne_m, obstacles_ne_m[j])
            ev = math.dist(view.vel_ne_m_s, truth_vel)
            if pos_err is not None and vel_err is not None:
                pos_err[j].append(ep)
                vel_err[j].append(ev)
            self._pos_sq += ep * ep
            self._vel_sq += ev * ev
            self._count += 1
            if self.first_confirmed_s[j] is None:
                self.first_confirmed_s[j] = t_s
            self.first_held_by[j].setdefault(i, t_s)
            los = line_of_sight(observer_ne_m, obstacles_ne_m[j])
            if math.isfinite(view.paper_v_obs_m_s) and los is not None:
                true_radial = truth_vel[0] * los[0] + truth_vel[1] * los[1]
                filter_radial = view.vel_ne_m_s[0] * los[0] + view.vel_ne_m_s[1] * los[1]
                e_filter = filter_radial - true_radial
                e_paper = -view.paper_v_obs_m_s - true_radial
                self._radial_sq += e_filter * e_filter
                self._paper_sq += e_paper * e_paper
                self._paper_count += 1
        threat = diag.threat
        if threat is not None and threat.raised:
            j = matched.get(threat.track_id)
            if j is None:
                key = (i, threat.track_id)
                if key not in self._false_raised:
                    self._false_raised.add(key)
                    self.false_threats += 1
            elif self.first_threat_s[j] is None:
                self.first_threat_s[j] = t_s
                self.threat_danger_radius_m[j] = threat.danger_radius_m
                self.threat_time_to_impact_s[j] = threat.time_to_impact_s

    def _match(self, pos_ne_m, obstacles_ne_m) -> int | None:
        if not len(obstacles_ne_m):
            return None
        d = np.hypot(*(np.asarray(obstacles_ne_m) - np.asarray(pos_ne_m)).T)
        j = int(np.argmin(d))
        return j if d[j] <= MATCH_GATE_M else None

    @property
    def track_pos_rmse_m(self) -> float | None:
        return math.sqrt(self._pos_sq / self._count) if self._count else None

    @property
    def track_vel_rmse_m_s(self) -> float | None:
        return math.sqrt(self._vel_sq / self._count) if self._count else None

    @property
    def track_radial_vel_rmse_m_s(self) -> float | None:
        """The filter's velocity along the line of sight, on the samples of
        :attr:`paper_radial_vel_rmse_m_s`."""
        return math.sqrt(self._radial_sq / self._paper_count) if self._paper_count else None

    @property
    def paper_radial_vel_rmse_m_s(self) -> float | None:
        """Equation (3)'s radial speed against the true one, same samples as the filter's."""
        return math.sqrt(self._paper_sq / self._paper_count) if self._paper_count else None

    @property
    def radial_samples(self) -> int:
        return self._paper_count


def line_of_sight(observer_ne_m, target_ne_m) -> tuple[float, float] | None:
    """Unit vector from the observer to the target (None if they coincide)."""
    dn = float(target_ne_m[0]) - float(observer_ne_m[0])
    de = float(target_ne_m[1]) - float(observer_ne_m[1])
    d = math.hypot(dn, de)
    return (dn / d, de / d) if d > 0.0 else None
