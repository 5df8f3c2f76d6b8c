"""The result of a simulated mission: metrics and time series, with save and plot."""

from __future__ import annotations

import json
import math
import typing
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

import msgspec
import numpy as np


@dataclass(frozen=True)
class ObstacleEvents:
    """When the swarm first saw, tracked and feared one obstacle (any vehicle)."""

    first_detection_s: float | None
    confirmed_s: float | None
    threat_s: float | None
    threat_danger_radius_m: float | None
    threat_time_to_impact_s: float | None
    seen_by: list[int]
    """Vehicle ids whose own sensor returned it."""
    held_by: list[int]
    """Vehicle ids whose tracker held it (confirmed)."""


@dataclass(frozen=True)
class SimMetrics:
    """Mission metrics, as written by ``--json``. Times in s, distances in m, energy in J."""

    scenario: str
    method: str
    drones: int
    seed: int
    obstacles: int
    completed: bool
    mission_time_s: float | None
    ideal_time_s: float
    depart_time_s: float | None
    reform_time_s: float | None
    """From the first detection until the formation is restored, judged from ground truth:
    every vehicle within 1 m of its slot and the true d_rms under 1 m, after it was
    disturbed (``sitl.referee.ReformWatch``; None: not disturbed, or never restored)."""
    reform_reported_s: float | None
    """The same as the vehicles report it: from the first detection until every vehicle has
    left its re-formation phase (None: no vehicle entered one)."""
    formation_disturbed: bool
    """Some vehicle left its slot by more than 2 m (or the true d_rms exceeded 2 m) after
    the first detection."""
    min_separation_m: float | None
    min_obstacle_clearance_m: float | None
    min_separation_to_lost_m: float | None
    """Closest approach to a vehicle taken out of the mission (None: none was)."""
    collisions: int
    separation_violations: int
    obstacle_violations: int
    leader_changes: int
    path_length_m: list[float]
    energy_j: list[float]
    energy_model: str
    peak_speed_m_s: float
    """Highest horizontal ground speed of any vehicle (truth)."""
    time_above_cruise_s: list[float]
    """Per drone: time flown more than 5 % faster than cruise."""
    cruise_speed_m_s: float
    max_speed_m_s: float
    speed_margin: float
    """max_speed_m_s / cruise_speed_m_s: at 1.0 ground lost is lost for good."""
    conditions: str
    """The scenario's ``sim.conditions`` preset (ideal, field)."""
    registration_lambda: float
    """The method's TPS regulariser (0: optimal assignment)."""
    sim_time_s: float
    sim_wall_s: float
    realtime_factor: float
    messages_sent: int
    messages_lost: int
    messages_dropped: int
    """Received messages that failed validation (all vehicles)."""
    first_detection_s: float | None
    threat_s: float | None
    track_pos_rmse_m: float | None
    track_vel_rmse_m_s: float | None
    """The filter's full 2-D velocity error, every matched track of every vehicle."""
    paper_vel_rmse_m_s: float | None
    """Equation (3)'s velocity error, the figure to put against the filter's: equal to
    ``paper_radial_vel_rmse_m_s``, as (3) measures only the speed along the line of sight
    (results before ``paper_window_s`` differenced consecutive returns and scored that
    radial-only vector against the full 2-D velocity; a window of one scan interval, 0.1 s
    at 10 Hz, is that form)."""
    track_radial_vel_rmse_m_s: float | None
    """The filter's velocity along the true line of sight from each vehicle to the obstacle,
    against the true obstacle velocity along it, on exactly the samples (tick, vehicle,
    track) of ``paper_radial_vel_rmse_m_s``."""
    paper_radial_vel_rmse_m_s: float | None
    """Equation (3) from the vehicle's own returns over ``paper_window_s``, against the true
    obstacle velocity along the same line of sight, wherever the vehicle has one."""
    paper_window_s: float
    """The window of equation (3) (``sensor.paper_window_s``)."""
    false_threats: int
    first_obstacle_violation_s: float | None
    obstacle_events: list[ObstacleEvents]
    plan_latency_ms: list[float]
    """Planner wall time of every plan made (all vehicles)."""
    plan_epochs: int
    """Plan epochs executed (a new epoch replaces a plan the live track showed unsafe)."""
    plan_disagreements: int
    """Epochs in which vehicles executed different plans (the target is zero)."""
    plan_proposers: list[int]
    """Whose plan was flown, per epoch executed."""
    highest_disturbance_s: float | None
    safety_interventions: int
    """Times a vehicle's safety filter started overriding its setpoint (all vehicles)."""
    min_separation_required_m: float | None = None
    """The scenario's ``swarm.min_separation_m`` (None in results written before it was
    recorded)."""
    first_detection_by_obstacle_s: list[float | None] = field(default_factory=list)
    """Per obstacle (scenario order), its first return on any vehicle's sensor."""
    first_violation_by_obstacle_s: list[float | None] = field(default_factory=list)
    """Per obstacle, when a vehicle first came inside its safety distance (None: never).
    With ``first_detection_by_obstacle_s``, how long each breached obstacle had been seen."""

    @classmethod
    def from_json_dict(cls, raw: dict) -> SimMetrics:
        """The metrics of a ``result.json`` (as :meth:`to_json_dict` writes them, with the
        full stack's additions); keys this version does not know are ignored, and a number
        written as null where the field wants one (a non-finite value) reads as NaN."""
        hints = typing.get_type_hints(cls)
        fixed = dict(raw)
        for f in fields(cls):
            value = fixed.get(f.name)
            if value is None and hints[f.name] is float:
                fixed[f.name] = math.nan
            elif isinstance(value, list) and hints[f.name] == list[float]:
                fixed[f.name] = [math.nan if x is None else x for x in value]
        return msgspec.convert(fixed, cls, strict=False)

    def to_json_dict(self) -> dict:
        def clean(v):
            if isinstance(v, float) and not math.isfinite(v):
                return None
            if isinstance(v, list):
                return [clean(x) for x in v]
            if isinstance(v, dict):
                return {k: clean(x) for k, x in v.items()}
            return v

        return {k: clean(v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class SimSeries:
    """Time series sampled at the control rate. ``T`` ticks, ``n`` drones, ``k`` obstacles."""

    t_s: np.ndarray  # (T,)
    pos_ned_m: np.ndarray  # (T, n, 3) true positions, swarm frame
    vel_ned_m_s: np.ndarray  # (T, n, 3)
    obstacles_ne_m: np.ndarray  # (T, k, 2)
    obstacle_radii_m: np.ndarray  # (k,)
    phase: np.ndarray  # (T, n) phase names as reported by each drone
    leader_id: np.ndarray  # (T,) consensus leader (0 = unknown)
    d_rms_m: np.ndarray  # (T,) from ground truth
    goal_slots_ne_m: np.ndarray  # (n, 2) the formation at the goal
    track_pos_err_m: np.ndarray  # (T, k) mean over vehicles holding the obstacle, NaN if none
    track_vel_err_m_s: np.ndarray  # (T, k)
    tracks_held: np.ndarray  # (T, k) how many vehicles hold a track of the obstacle
    first_seen_s: np.ndarray  # (k, n) first own-sensor return per vehicle, NaN never
    first_held_s: np.ndarray  # (k, n) first confirmed track per vehicle, NaN never


@dataclass(frozen=True)
class SimResult:
    metrics: SimMetrics
    series: SimSeries

    @classmethod
    def load(cls, out_dir: str | Path) -> SimResult:
        """What :meth:`save` wrote into ``out_dir``."""
        out = Path(out_dir)
        metrics = SimMetrics.from_json_dict(json.loads((out / "result.json").read_text()))
        with np.load(out / "series.npz") as data:
            series = SimSeries(**{k: data[k] for k in data.files})
        return cls(metrics, series)

    def save(self, out_dir: str | Path) -> Path:
        """Write ``result.json``, ``series.npz`` and ``trajectories.png`` into ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        self.write_json(out / "result.json")
        np.savez_compressed(out / "series.npz", **asdict(self.series))
        self.plot_trajectories(out / "trajectories.png")
        return out

    def write_json(self, path: str | Path) -> None:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(self.metrics.to_json_dict(), indent=2) + "\n")

    def plot_trajectories(self, path: str | Path) -> None:
        """Top view of every drone's trace and the obstacles' motion, east right, north up;
        below it each drone's altitude over east when a 3-D plan changed it."""
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
        from matplotlib.patches import Circle

        s, m = self.series, self.metrics
        alt = -s.pos_ned_m[:, :, 2]
        climbed = alt.size > 0 and float(np.ptp(alt[len(alt) // 10 :])) > 1.0
        if climbed:
            fig, (ax, side) = plt.subplots(
                2, 1, figsize=(11, 7), layout="constrained", height_ratios=(4.5, 2.5)
            )
            for i in range(alt.shape[1]):
                side.plot(s.pos_ned_m[:, i, 1], alt[:, i], lw=1.2)
            side.set_xlabel("east (m)")
            side.set_ylabel("altitude (m)")
            side.grid(True, alpha=0.3)
        else:
            fig, ax = plt.subplots(figsize=(11, 4.5), layout="constrained")
        for i in range(s.pos_ned_m.shape[1]):
            ax.plot(s.pos_ned_m[:, i, 1], s.pos_ned_m[:, i, 0], lw=1.2, label=f"UAV{i + 1}")
            ax.plot(s.pos_ned_m[0, i, 1], s.pos_ned_m[0, i, 0], "o", ms=4, color="k")
        ax.plot(
            s.goal_slots_ne_m[:, 1], s.goal_slots_ne_m[:, 0], "x", color="k", label="goal slots"
        )
        for j, r in enumerate(s.obstacle_radii_m):
            track = s.obstacles_ne_m[:, j, :]
            ax.plot(track[:, 1], track[:, 0], ":", color="red", lw=1.0)
            for k in (0, len(track) - 1):
                ax.add_patch(Circle((track[k, 1], track[k, 0]), r, color="red", alpha=0.25))
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        done = f"{m.mission_time_s:.1f} s" if m.mission_time_s is not None else "not completed"
        ax.set_title(
            f"{m.scenario} — {m.method}, {m.drones} drones: mission {done}, "
            f"collisions {m.collisions}"
        )
        ax.legend(loc="upper left", fontsize=8, ncols=min(4, m.drones + 1))
        fig.savefig(path, dpi=110)
        plt.close(fig)

    def summary(self) -> str:
        return summary_of(self.metrics)


def summary_of(m: SimMetrics) -> str:
    """The metrics as an aligned two-column text table."""

    def fmt(v, unit=""):
        return "—" if v is None else f"{v:.2f}{unit}" if isinstance(v, float) else f"{v}"

    rows = [
        ("scenario", m.scenario),
        ("method", m.method),
        ("drones", m.drones),
        ("completed", m.completed),
        ("mission time", fmt(m.mission_time_s, " s")),
        ("ideal time", fmt(m.ideal_time_s, " s")),
        ("re-formation time", fmt(m.reform_time_s, " s")),
        ("min separation", fmt(m.min_separation_m, " m")),
        ("min obstacle clearance", fmt(m.min_obstacle_clearance_m, " m")),
        ("collisions", m.collisions),
        ("leader changes", m.leader_changes),
        ("first detection", fmt(m.first_detection_s, " s")),
        ("threat raised", fmt(m.threat_s, " s")),
        ("highest disturbance", fmt(m.highest_disturbance_s, " s")),
        ("safety interventions", m.safety_interventions),
        (
            "plans",
            f"{m.plan_epochs} epoch(s) executed, {len(m.plan_latency_ms)} proposals, "
            f"{m.plan_disagreements} disagreements, planner max "
            f"{fmt(max(m.plan_latency_ms, default=None), ' ms')}",
        ),
        (
            "track error pos / vel",
            f"{fmt(m.track_pos_rmse_m, ' m')} / "
            f"{fmt(m.track_vel_rmse_m_s, ' m/s')} (radial: "
            f"{fmt(m.track_radial_vel_rmse_m_s, ' m/s')}, paper eq. 3 over "
            f"{m.paper_window_s:g} s: {fmt(m.paper_radial_vel_rmse_m_s, ' m/s')})",
        ),
        ("path length (mean)", fmt(float(np.mean(m.path_length_m)), " m")),
        ("energy (mean)", fmt(float(np.mean(m.energy_j)) / 1000.0, " kJ")),
        (
            "simulated / wall",
            f"{m.sim_time_s:.1f} s / {m.sim_wall_s:.2f} s ({m.realtime_factor:.0f}x real time)",
        ),
    ]
    width = max(len(k) for k, _ in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
