"""Scoring a mission from ground truth, the same way in every simulated world.

The fast simulator and the full-stack world both feed one :class:`MissionScorer` an instant
of truth at a time (true positions, the obstacles, what each vehicle says its phase, slot
and leader are); it runs the referees, notes the highest formation disturbance and the end of
the re-formation, records the time series, and at the end makes the :class:`SimResult`.
Only what a world cannot know of its transport (messages sent, lost, dropped) and of the
agents' planning comes in from the shell.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from flightsw.core.agent import Diagnostics, Mission, Phase
from flightsw.core.config import Scenario
from sitl.obstacles import ObstacleWorld
from sitl.perception_referee import PerceptionReferee
from sitl.referee import Referee, ReformWatch
from sitl.result import ObstacleEvents, SimMetrics, SimResult, SimSeries

DEPARTED_PHASES = frozenset({Phase.CRUISE, Phase.AVOID, Phase.REFORM, Phase.ARRIVED})
"""Phases that mean a vehicle has left the start formation."""


def consensus_leader(leaders: Sequence[int]) -> int:
    """The leader most vehicles name (0: nobody names one)."""
    known = [x for x in leaders if x]
    if not known:
        return 0
    if known.count(known[0]) == len(known):  # every tick but a hand-over's
        return known[0]
    return Counter(known).most_common(1)[0][0]


def disturbance_reached(
    t_s: float,
    drones_ne_m: np.ndarray,
    obstacles_ne_m: np.ndarray,
    radii_m: np.ndarray,
    mission: Mission,
    min_separation_m: float,
) -> float | None:
    """``t_s`` if every drone is past the line through each obstacle's centre perpendicular
    to the route (with radius and safety distance as margin), the paper's highest formation
    disturbance, judged from ground truth. Obstacles whose line lies behind the route's
    start (never en route) do not count; with none en route, there is no disturbance."""
    u = mission.route.direction_ne
    lines = np.asarray(obstacles_ne_m, dtype=float).reshape(-1, 2) @ u + radii_m + min_separation_m
    ahead = float(np.asarray(mission.route.start_ne_m) @ u) < lines  # the obstacles en route
    along = drones_ne_m @ u
    past = bool(all((along > line).all() for line in lines[ahead]))
    return t_s if ahead.any() and past else None


def _since(t_s: float | None, t0_s: float | None) -> float | None:
    return None if t_s is None or t0_s is None else t_s - t0_s


def _earliest(times: list[float | None]) -> float | None:
    known = [t for t in times if t is not None]
    return min(known) if known else None


def _first_times(by_obstacle: list[dict[int, float]], n: int) -> np.ndarray:
    """``(k, n)`` first time per obstacle and vehicle index, NaN for never."""
    out = np.full((len(by_obstacle), n), np.nan)
    for j, firsts in enumerate(by_obstacle):
        for i, t in firsts.items():
            out[j, i] = t
    return out


@dataclass(frozen=True)
class TransportStats:
    """What the shell knows of its bus and of the agents' planning, for the metrics."""

    sim_wall_s: float
    messages_sent: int = 0
    messages_lost: int = 0
    messages_dropped: int = 0
    plan_latency_ms: list[float] = field(default_factory=list)
    executed: dict[int, set[int]] = field(default_factory=dict)
    """Per plan epoch: the proposers whose plans vehicles flew."""
    safety_interventions: int = 0


def plan_summary(executed: dict[int, set[int]]) -> dict:
    """``plan_epochs``, ``plan_disagreements`` (epochs in which vehicles flew different plans)
    and ``plan_proposers`` (whose plan was flown, per epoch) from the proposers flown in each
    epoch."""
    return {
        "plan_epochs": max(executed, default=0),
        "plan_disagreements": sum(len(v) > 1 for v in executed.values()),
        "plan_proposers": [min(v) for _, v in sorted(executed.items())],
    }


class MissionScorer:
    """Referees and recorder of one mission with ``scenario``'s vehicles and obstacles."""

    def __init__(self, scenario: Scenario, mission: Mission, world: ObstacleWorld) -> None:
        self.scenario = scenario
        self.mission = mission
        self.world = world
        self.n = scenario.swarm.size
        self.referee = Referee(
            mission, scenario.swarm.min_separation_m, obstacle_bands_m=world.bands_m
        )
        self.perception = PerceptionReferee(self.n, len(world))
        self.reform_watch = ReformWatch(mission)
        self.highest_disturbance_s: float | None = None
        self.restored_s: float | None = None
        self._reforming_seen = False
        self._t: list[float] = []
        self._pos: list[np.ndarray] = []
        self._vel: list[np.ndarray] = []
        self._obs: list[np.ndarray] = []
        self._phase: list[list[str]] = []
        self._leader: list[int] = []
        self._d_rms: list[float] = []

    @property
    def completed(self) -> bool:
        return self.referee.completed_s is not None

    @property
    def ticks(self) -> int:
        return len(self._t)

    def saw(self, t_s: float, vehicle: int, labels: list[int]) -> None:
        """Vehicle index ``vehicle``'s sensor returned obstacles ``labels`` at ``t_s``."""
        self.perception.saw(t_s, vehicle, labels)

    def substep(self, t_s: float, pos_ned_m: np.ndarray, active: np.ndarray) -> None:
        """True positions between two control ticks: separations only."""
        self.referee.check_separations(
            t_s, pos_ned_m, self.world.positions_ne_m(t_s), self.world.radii_m, active
        )

    def observe(
        self,
        t_s: float,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        acc_ned_m_s2: np.ndarray,
        phases: list[str],
        leaders: list[int],
        slots: list[int],
        active: np.ndarray,
        diagnostics: list[Diagnostics | None] | None = None,
    ) -> float:
        """One instant of truth; ``phases``, ``leaders`` and ``slots`` are what each vehicle
        reports. ``diagnostics`` (the agents' obstacle picture) when the shell has them.
        Returns the true d_rms."""
        obstacles_now = self.world.positions_ne_m(t_s)
        if self.highest_disturbance_s is None and len(self.world):
            self.highest_disturbance_s = disturbance_reached(
                t_s, pos_ned_m[active, :2], obstacles_now, self.world.radii_m,
                self.mission, self.scenario.swarm.min_separation_m,
            )  # fmt: skip
        flying = [p for p, a in zip(phases, active, strict=True) if a]
        if Phase.REFORM.value in flying:
            self._reforming_seen = True
        elif self._reforming_seen and self.restored_s is None and Phase.AVOID.value not in flying:
            # Every vehicle has left re-formation: each is back within the arrival
            # tolerance of its slot on the moving reference.
            self.restored_s = t_s

        if diagnostics is not None:
            self.perception.observe(
                t_s, diagnostics, obstacles_now, self.world.velocities_ne_m_s(t_s),
                pos_ned_m[:, :2],
            )  # fmt: skip
        else:
            k = len(self.world)
            self.perception.pos_err_series.append([math.nan] * k)
            self.perception.vel_err_series.append([math.nan] * k)
            self.perception.held_series.append([0] * k)
        self.reform_watch.observe(
            t_s, pos_ned_m[active, :2], _earliest(self.perception.first_detection_s)
        )
        leader = consensus_leader(leaders)
        departed = any(p in DEPARTED_PHASES for p in phases)
        d_rms = self.referee.observe(
            t_s, pos_ned_m, vel_ned_m_s, acc_ned_m_s2, obstacles_now, self.world.radii_m,
            leader, slots, departed, active,
        )  # fmt: skip
        self._t.append(t_s)
        self._pos.append(np.array(pos_ned_m, dtype=float))
        self._vel.append(np.array(vel_ned_m_s, dtype=float))
        self._obs.append(obstacles_now)
        self._phase.append(list(phases))
        self._leader.append(leader)
        self._d_rms.append(d_rms)
        return d_rms

    def result(self, stats: TransportStats) -> SimResult:
        scenario, mission, referee, perception = (
            self.scenario, self.mission, self.referee, self.perception
        )  # fmt: skip
        n, k = self.n, len(self.world)
        sim_time = self._t[-1] if self._t else 0.0
        wall = stats.sim_wall_s
        depart = referee.depart_s
        ideal = (depart if depart is not None else 0.0) + mission.route.duration_s
        metrics = SimMetrics(
            scenario=scenario.name,
            method=scenario.method.name,
            drones=n,
            seed=scenario.method.seed,
            obstacles=k,
            completed=referee.completed_s is not None,
            mission_time_s=referee.completed_s,
            ideal_time_s=ideal,
            depart_time_s=depart,
            reform_time_s=_since(
                self.reform_watch.restored_s, _earliest(perception.first_detection_s)
            ),
            reform_reported_s=_since(self.restored_s, _earliest(perception.first_detection_s)),
            formation_disturbed=self.reform_watch.disturbed_s is not None,
            min_separation_m=referee.min_separation_seen_m if n > 1 and self._t else None,
            min_obstacle_clearance_m=referee.min_obstacle_clearance_m if k and self._t else None,
            min_separation_to_lost_m=_finite(referee.min_separation_to_lost_m),
            collisions=referee.collisions,
            separation_violations=referee.separation_violations,
            obstacle_violations=referee.obstacle_violations,
            leader_changes=referee.leader_changes,
            path_length_m=[float(x) for x in referee.path_length_m],
            energy_j=[float(x) for x in referee.energy_j],
            energy_model=referee.power_model.describe(),
            peak_speed_m_s=referee.peak_speed_m_s,
            time_above_cruise_s=[float(x) for x in referee.time_above_cruise_s],
            cruise_speed_m_s=scenario.swarm.cruise_speed_m_s,
            max_speed_m_s=scenario.swarm.max_speed_m_s,
            min_separation_required_m=scenario.swarm.min_separation_m,
            speed_margin=scenario.swarm.max_speed_m_s / scenario.swarm.cruise_speed_m_s,
            conditions=scenario.sim.conditions,
            registration_lambda=scenario.method.lambda_,
            sim_time_s=sim_time,
            sim_wall_s=wall,
            realtime_factor=sim_time / wall if wall > 0 else math.inf,
            messages_sent=stats.messages_sent,
            messages_lost=stats.messages_lost,
            messages_dropped=stats.messages_dropped,
            first_detection_s=_earliest(perception.first_detection_s),
            threat_s=_earliest(perception.first_threat_s),
            track_pos_rmse_m=perception.track_pos_rmse_m,
            track_vel_rmse_m_s=perception.track_vel_rmse_m_s,
            paper_vel_rmse_m_s=perception.paper_radial_vel_rmse_m_s,
            track_radial_vel_rmse_m_s=perception.track_radial_vel_rmse_m_s,
            paper_radial_vel_rmse_m_s=perception.paper_radial_vel_rmse_m_s,
            paper_window_s=scenario.sensor.paper_window_s,
            false_threats=perception.false_threats,
            first_obstacle_violation_s=referee.first_obstacle_violation_s,
            first_detection_by_obstacle_s=list(perception.first_detection_s),
            first_violation_by_obstacle_s=(
                referee.first_violation_by_obstacle_s
                + [None] * (k - len(referee.first_violation_by_obstacle_s))
            ),
            plan_latency_ms=list(stats.plan_latency_ms),
            **plan_summary(stats.executed),
            highest_disturbance_s=self.highest_disturbance_s,
            safety_interventions=stats.safety_interventions,
            obstacle_events=[
                ObstacleEvents(
                    first_detection_s=perception.first_detection_s[j],
                    confirmed_s=perception.first_confirmed_s[j],
                    threat_s=perception.first_threat_s[j],
                    threat_danger_radius_m=perception.threat_danger_radius_m[j],
                    threat_time_to_impact_s=perception.threat_time_to_impact_s[j],
                    seen_by=sorted(i + 1 for i in perception.first_seen_by[j]),
                    held_by=sorted(i + 1 for i in perception.first_held_by[j]),
                )
                for j in range(k)
            ],
        )
        ticks = len(self._t)
        series = SimSeries(
            t_s=np.asarray(self._t, dtype=float),
            pos_ned_m=np.asarray(self._pos, dtype=float).reshape(ticks, n, 3),
            vel_ned_m_s=np.asarray(self._vel, dtype=float).reshape(ticks, n, 3),
            obstacles_ne_m=np.asarray(self._obs, dtype=float).reshape(ticks, k, 2),
            obstacle_radii_m=self.world.radii_m,
            phase=np.asarray(self._phase, dtype=str).reshape(ticks, n),
            leader_id=np.asarray(self._leader, dtype=int),
            d_rms_m=np.asarray(self._d_rms, dtype=float),
            goal_slots_ne_m=mission.tshape(np.asarray(mission.route.goal_ne_m, float)).slots_ne_m()[
                :n
            ],
            track_pos_err_m=np.asarray(perception.pos_err_series).reshape(ticks, k),
            track_vel_err_m_s=np.asarray(perception.vel_err_series).reshape(ticks, k),
            tracks_held=np.asarray(perception.held_series).reshape(ticks, k),
            first_seen_s=_first_times(perception.first_seen_by, n),
            first_held_s=_first_times(perception.first_held_by, n),
        )
        return SimResult(metrics, series)


def _finite(value: float) -> float | None:
    return value if math.isfinite(value) else None
