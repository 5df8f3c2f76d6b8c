"""The paper's figures from a run: traces, snapshots, pairwise distances, d_rms and leader
over time, mission-time bars. Input: one or more run directories, each holding the
``result.json`` and ``series.npz`` that the fast simulator and the full stack's world write.

When the run has flight logs (``agents/*.mcap``, as the full stack writes them), the formation
figure adds what each vehicle itself saw: its d_rms beside the ground truth, the E_TPS and
temperature of its registrations and the leader it believed in.
"""

from __future__ import annotations

import itertools
import logging
import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from flightsw.flightlog import DIAGNOSTICS_TOPIC, HEADER_TOPIC, read_channels
from flightsw.log_files import newest_log_per_vehicle
from sitl.result import SimMetrics, SimResult, SimSeries

log = logging.getLogger(__name__)

PAPER_MISSION_TIME_S = {"no obstacle": 166.0, "3-CPSR": 181.0, "8-CPSR": 198.0, "Unique": 213.0}
SNAPSHOT_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)


@dataclass(frozen=True)
class AgentTrace:
    """One vehicle's own view over time, from its flight log's diagnostics (``(T,)`` each)."""

    vehicle_id: int
    t_s: np.ndarray
    """Mission time of each tick, s."""
    d_rms_m: np.ndarray
    """d_rms as this vehicle computed it from what it knew, m."""
    e_tps: np.ndarray
    """E_TPS of its last registration (dimensionless; 0 for λ = 0)."""
    temperature_m2: np.ndarray
    """Final annealing temperature of its last registration, m² (0 for λ = 0)."""
    leader_id: np.ndarray
    """The leader it believed in (0: none yet)."""
    plan_epoch: np.ndarray
    """Epoch of the plan it had adopted (0: none)."""
    registration_lambda: float
    """The scenario's λ (method.lambda) as logged."""
    truncated: bool
    """The log was not closed (the process was killed): the trace ends at its last flush."""


def _num(v: object) -> float:
    return float(v) if not isinstance(v, str) else float(v.replace("Infinity", "inf"))


def read_agent_trace(path: Path) -> AgentTrace:
    """The diagnostics channel of one flight log (closed or torn), without decoding the
    rest of the file: a few hundred ms for a 3-minute flight."""
    channels = read_channels(path, (HEADER_TOPIC, DIAGNOSTICS_TOPIC))
    rows = [raw for _ns, raw in channels.messages[DIAGNOSTICS_TOPIC]]
    headers = channels.messages[HEADER_TOPIC]
    if not headers:
        raise ValueError(f"{path}: not a flight log (no header)")
    header = headers[0][1]

    def column(key: str, dtype=float) -> np.ndarray:
        if dtype is float:
            return np.array([_num(r.get(key, math.nan)) for r in rows], dtype=float)
        return np.array([r.get(key, 0) for r in rows], dtype=dtype)

    method = header["scenario"].get("method", {})
    return AgentTrace(
        vehicle_id=int(header["vehicle_id"]),
        t_s=column("t_s"),
        d_rms_m=column("d_rms_m"),
        e_tps=column("e_tps"),
        temperature_m2=column("temperature"),
        leader_id=column("leader_id", int),
        plan_epoch=column("plan_epoch", int),
        registration_lambda=float(method.get("lambda", 0.0)),
        truncated=channels.truncated,
    )


@dataclass(frozen=True)
class Run:
    name: str
    metrics: SimMetrics
    series: SimSeries
    agents: tuple[AgentTrace, ...] = ()
    """What each vehicle logged (empty: the run has no flight logs)."""

    @classmethod
    def load(cls, run_dir: Path, log_dir: Path | None = None) -> Run:
        """A run directory; flight logs from ``log_dir`` (default ``run_dir/agents``)."""
        result = SimResult.load(run_dir)
        metrics, series = result.metrics, result.series
        agents = []
        for p in newest_log_per_vehicle(log_dir if log_dir is not None else run_dir / "agents"):
            try:
                agents.append(read_agent_trace(p))
            except (OSError, ValueError, KeyError) as exc:  # one bad file costs its panel only
                log.warning("%s: left out of the figures: %s", p, exc)
        name = f"{metrics.method} ({metrics.drones} drones)"
        return cls(name, metrics, series, tuple(agents))

    @property
    def end(self) -> int:
        """Index of the last tick of the mission."""
        return len(self.series.t_s) - 1


def find_runs(paths: list[Path], log_dir: Path | None = None) -> list[Run]:
    """Every run directory in ``paths`` or one level below them (``log_dir``: where the
    flight logs are, for a single run whose logs are not in its ``agents/``)."""
    dirs: list[Path] = []
    for path in paths:
        if (path / "result.json").exists() and (path / "series.npz").exists():
            dirs.append(path)
        else:
            dirs += sorted(
                p.parent for p in path.glob("*/result.json") if (p.parent / "series.npz").exists()
            )
    return [Run.load(d, log_dir) for d in dirs]


def _leader_changes(t_s: np.ndarray, leader: np.ndarray) -> list[tuple[float, int, int]]:
    """(t_s, from, to) at each change between two known leaders (0: none)."""
    k = np.flatnonzero((leader[1:] != leader[:-1]) & (leader[:-1] > 0) & (leader[1:] > 0))
    return [(float(t_s[i + 1]), int(leader[i]), int(leader[i + 1])) for i in k]


def _plan_adopted_s(run: Run) -> float | None:
    """First moment any vehicle flew a plan (from the flight logs)."""
    times = [a.t_s[np.argmax(a.plan_epoch > 0)] for a in run.agents if (a.plan_epoch > 0).any()]
    return float(min(times)) if times else None


def _event_times(run: Run) -> list[tuple[float, str, object, str]]:
    """(t_s, label, line style, colour) of the mission's events: detection, plan, highest
    disturbance, re-formed."""
    m = run.metrics
    out = []
    detection = m.first_detection_s
    plan = _plan_adopted_s(run)
    reformed = None
    if detection is not None and m.reform_time_s is not None:
        reformed = detection + m.reform_time_s
    for t, label, style, colour in (
        (detection, "detection", ":", "k"),
        (plan, "plan adopted", "--", "tab:cyan"),
        (m.highest_disturbance_s, "highest disturbance", "-.", "0.3"),
        (reformed, "re-formed", "-", "tab:olive"),
    ):
        if t is not None:
            out.append((float(t), label, style, colour))
    return out


def _events(ax, run: Run, labels: bool = True) -> None:
    """Mark detection, plan, highest disturbance, re-formation and every (ground-truth)
    leader change on a time axis; ``labels``: name them (with their time) in the legend."""
    for t, label, style, colour in _event_times(run):
        ax.axvline(t, color=colour, ls=style, lw=1.0,
                   label=f"{label} ({t:.1f} s)" if labels else None)  # fmt: skip
    for t, a, b in _leader_changes(run.series.t_s, run.series.leader_id):
        ax.axvline(t, color="tab:purple", ls="--", lw=1.0,
                   label=f"leader UAV{a}→UAV{b} ({t:.1f} s)" if labels else None)  # fmt: skip


def _obstacle_zone(ax, run: Run) -> None:
    s, m = run.series, run.metrics
    for j, r in enumerate(s.obstacle_radii_m):
        path = s.obstacles_ne_m[:, j, :]
        ax.plot(path[:, 1], path[:, 0], ":", color="red", lw=1.0)
        ax.add_patch(Circle((path[0, 1], path[0, 0]), r, color="red", alpha=0.15))
        ax.add_patch(Circle((path[-1, 1], path[-1, 0]), r, color="red", alpha=0.35))
        ev = m.obstacle_events[j] if j < len(m.obstacle_events) else None
        if ev is not None and ev.threat_s is not None and ev.threat_danger_radius_m:
            k = int(np.searchsorted(s.t_s, ev.threat_s))
            k = min(k, len(path) - 1)
            ax.add_patch(Circle((path[k, 1], path[k, 0]), ev.threat_danger_radius_m,
                                fill=False, ls="--", color="red", lw=1.0,
                                label="danger zone at threat"))  # fmt: skip


def plot_traces(runs: list[Run], path: Path) -> None:
    """Navigational traces of every drone and the obstacle, one panel per run."""
    fig, axes = plt.subplots(len(runs), 1, figsize=(11, 3.8 * len(runs)), squeeze=False,
                             layout="constrained")  # fmt: skip
    for ax, run in zip(axes[:, 0], runs, strict=True):
        s = run.series
        for i in range(s.pos_ned_m.shape[1]):
            ax.plot(s.pos_ned_m[:, i, 1], s.pos_ned_m[:, i, 0], lw=1.2, label=f"UAV{i + 1}")
        _obstacle_zone(ax, run)
        ax.set_xlabel("east (m)")
        ax.set_ylabel("north (m)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{run.name}: traces (obstacle: red, start faint, end solid)")
        ax.legend(loc="upper left", fontsize=7, ncols=min(5, s.pos_ned_m.shape[1] + 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_snapshots(run: Run, path: Path) -> None:
    """The swarm and the obstacle at 0, 25, 50, 75 and 100 % of the mission."""
    s = run.series
    n = s.pos_ned_m.shape[1]
    fig, axes = plt.subplots(1, len(SNAPSHOT_FRACTIONS), figsize=(3.2 * len(SNAPSHOT_FRACTIONS),
                             3.6), layout="constrained")  # fmt: skip
    lo = s.pos_ned_m[:, :, :2].min(axis=(0, 1)) - 6.0
    hi = s.pos_ned_m[:, :, :2].max(axis=(0, 1)) + 6.0
    for ax, frac in zip(axes, SNAPSHOT_FRACTIONS, strict=True):
        k = round(frac * run.end)
        p = s.pos_ned_m[k, :, :2]
        centre = p.mean(axis=0)
        half = max(20.0, float(np.ptp(p, axis=0).max()) / 2 + 8.0)
        for i in range(n):
            ax.plot(p[i, 1], p[i, 0], "o", ms=5)
            ax.annotate(str(i + 1), (p[i, 1], p[i, 0]), fontsize=7, xytext=(3, 3),
                        textcoords="offset points")  # fmt: skip
        for j, r in enumerate(s.obstacle_radii_m):
            o = s.obstacles_ne_m[k, j]
            ax.add_patch(Circle((o[1], o[0]), r, color="red", alpha=0.35))
        leader = int(s.leader_id[k])
        if leader:
            lp = p[leader - 1]
            ax.plot(lp[1], lp[0], "*", ms=12, color="gold", mec="k")
        ax.set_xlim(max(lo[1], centre[1] - half), min(hi[1], centre[1] + half))
        ax.set_ylim(centre[0] - half, centre[0] + half)
        ax.set_aspect("equal", adjustable="box")
        ax.grid(True, alpha=0.3)
        ax.set_title(f"{int(frac * 100)} %: t = {s.t_s[k]:.0f} s", fontsize=9)
        ax.set_xlabel("east (m)")
    axes[0].set_ylabel("north (m)")
    fig.suptitle(f"{run.name}: snapshots (★ leader, red: obstacle)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def pairwise_distances_m(pos_ne_m: np.ndarray) -> dict[str, np.ndarray]:
    """``Dij`` over time for every pair, ``(T,)`` each, from positions ``(T, n, 2)``."""
    n = pos_ne_m.shape[1]
    return {
        f"D{j + 1}{i + 1}": np.linalg.norm(pos_ne_m[:, j] - pos_ne_m[:, i], axis=1)
        for i, j in itertools.combinations(range(n), 2)
    }


def plot_distances(run: Run, path: Path) -> None:
    """Pairwise distances (every pair up to 4 drones; min and mean beyond)."""
    s, m = run.series, run.metrics
    pairs = pairwise_distances_m(s.pos_ned_m[:, :, :2])
    fig, ax = plt.subplots(figsize=(10, 4), layout="constrained")
    if s.pos_ned_m.shape[1] <= 4:
        for name, d in pairs.items():
            ax.plot(s.t_s, d, lw=1.2, label=name)
    else:
        stack = np.stack(list(pairs.values()))
        ax.plot(s.t_s, stack.min(axis=0), lw=1.2, label="min over pairs")
        ax.plot(s.t_s, stack.mean(axis=0), lw=1.2, label="mean over pairs")
    min_sep = m.min_separation_required_m
    if min_sep is not None:
        ax.axhline(min_sep, color="red", lw=1.0, ls="--", label=f"minimum separation {min_sep:g} m")
    _events(ax, run)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance between drones (m)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title(f"{run.name}: pairwise distances")
    fig.savefig(path, dpi=110)
    plt.close(fig)


_AGENT_COLOURS = ("tab:orange", "tab:green", "tab:red", "tab:brown", "tab:pink", "tab:olive",
                  "tab:cyan", "tab:gray")  # fmt: skip


def _agent_colour(i: int) -> str:
    return _AGENT_COLOURS[i % len(_AGENT_COLOURS)]


def _registration_panel(ax, run: Run, field: str, label: str) -> None:
    """E_TPS or temperature of each vehicle's registrations over time."""
    zero = True
    for i, a in enumerate(run.agents):
        values = getattr(a, field)
        zero &= not np.any(np.nan_to_num(values))
        ax.plot(a.t_s, values, lw=1.0, color=_agent_colour(i), label=f"UAV{a.vehicle_id}")
    if zero:
        lam = {a.registration_lambda for a in run.agents}
        why = ""
        if lam == {0.0}:
            why = " (λ = 0: optimal assignment, no TPS)"
        elif field == "e_tps" and run.series.pos_ned_m.shape[1] <= 3:
            why = " (3 points: the TPS is affine, no bending)"
        ax.text(0.5, 0.5, f"zero throughout{why}", transform=ax.transAxes, ha="center",
                va="center", fontsize=9, color="0.35")  # fmt: skip
        ax.set_ylim(-0.1, 1.0)
        ax.set_yticks([0.0])
    else:
        ax.set_ylim(bottom=0.0)
    ax.set_ylabel(label)
    ax.grid(True, alpha=0.3)


def _leader_panel(ax, run: Run) -> None:
    """The ground-truth leader and, just beside it, the leader each vehicle believed in."""
    s = run.series
    truth = np.where(s.leader_id > 0, s.leader_id, np.nan)
    ax.step(s.t_s, truth, where="post", color="tab:purple", lw=7.0, alpha=0.25,
            label="ground truth")  # fmt: skip
    n_agents = len(run.agents)
    for i, a in enumerate(run.agents):
        offset = 0.09 * (i - (n_agents - 1) / 2)
        seen = np.where(a.leader_id > 0, a.leader_id + offset, np.nan)
        ax.step(a.t_s, seen, where="post", lw=1.0, color=_agent_colour(i),
                label=f"as UAV{a.vehicle_id} saw it")  # fmt: skip
        for t, _, b in _leader_changes(a.t_s, a.leader_id):
            ax.plot(t, b + offset, "v", ms=5, color=_agent_colour(i))
    n = s.pos_ned_m.shape[1]
    ax.set_yticks(range(1, n + 1), [f"UAV{i}" for i in range(1, n + 1)])
    ax.set_ylim(0.5, n + 0.5)
    ax.set_ylabel("leader")
    ax.grid(True, alpha=0.3)
    if n_agents:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0))


def encounter_window_s(run: Run) -> tuple[float, float] | None:
    """From a little before the first detection to a little after re-formation (None: no
    encounter, or it spans most of the mission anyway)."""
    events = {label: t for t, label, _, _ in _event_times(run)}
    start = events.get("detection")
    if start is None:
        return None
    end = events.get("re-formed", events.get("highest disturbance", start + 20.0))
    t0 = max(float(run.series.t_s[0]), start - 5.0)
    t1 = min(float(run.series.t_s[-1]), end + 10.0)
    span = float(run.series.t_s[-1] - run.series.t_s[0])
    return (t0, t1) if t1 - t0 < 0.6 * span else None


def plot_formation(run: Run, path: Path, window_s: tuple[float, float] | None = None) -> None:
    """d_rms over time with the leader below it; with flight logs also each vehicle's own
    d_rms, the E_TPS and temperature of its registrations and the leader it saw.
    ``window_s``: show only that time range (s)."""
    s = run.series
    rows = 4 if run.agents else 2
    flat = [not any(np.nan_to_num(getattr(a, f)).any() for a in run.agents)
            for f in ("e_tps", "temperature_m2")]  # fmt: skip
    heights = [3.2, *(0.9 if z else 1.6 for z in flat), 1.8] if run.agents else [3.2, 1.8]
    fig, axes = plt.subplots(rows, 1, figsize=(11, 1.1 * sum(heights) + 0.8), sharex=True,
                             height_ratios=heights, layout="constrained")  # fmt: skip
    ax = axes[0]
    ax.plot(s.t_s, s.d_rms_m, lw=2.0, color="tab:blue", label="ground truth")
    for i, a in enumerate(run.agents):
        ax.plot(a.t_s, a.d_rms_m, lw=1.0, ls="--", color=_agent_colour(i),
                label=f"as UAV{a.vehicle_id} saw it")  # fmt: skip
    if window_s is not None:
        ax.set_xlim(*window_s)
    if np.isfinite(s.d_rms_m).any():
        k = int(np.nanargmax(s.d_rms_m))
        ax.annotate(f"peak {s.d_rms_m[k]:.1f} m at {s.t_s[k]:.0f} s", (s.t_s[k], s.d_rms_m[k]),
                    fontsize=8, xytext=(-6, 0), textcoords="offset points", ha="right",
                    va="top")  # fmt: skip
    ax.set_ylabel("d_rms (m)")
    ax.set_ylim(bottom=0.0)
    ax.grid(True, alpha=0.3)
    if run.agents:
        _registration_panel(axes[1], run, "e_tps", "E_TPS bending tr(wᵀΦw) (–)")
        _registration_panel(axes[2], run, "temperature_m2", "temperature (m²)")
    for i, ax in enumerate(axes):
        _events(ax, run, labels=i == 0)
    axes[0].legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.005, 1.0))
    _leader_panel(axes[-1], run)
    axes[-1].set_xlabel("mission time (s)")
    if run.agents:
        title = "formation error, registration and leader (dashed, ▼: the vehicles' own view)"
    else:
        title = "formation error and leader"
    if window_s is not None:
        title += f", {window_s[0]:.0f}–{window_s[1]:.0f} s"
    axes[0].set_title(f"{run.name}: {title}")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_mission_times(runs: list[Run], path: Path) -> None:
    """Mission time per run beside the paper's (Figure "Time for mission completion")."""
    fig, ax = plt.subplots(figsize=(9, 4), layout="constrained")
    labels = [r.name for r in runs] + [f"paper: {k}" for k in PAPER_MISSION_TIME_S]
    values = [r.metrics.mission_time_s or math.nan for r in runs]
    values += list(PAPER_MISSION_TIME_S.values())
    colours = ["tab:blue"] * len(runs) + ["0.6"] * len(PAPER_MISSION_TIME_S)
    bars = ax.bar(range(len(values)), values, color=colours)
    for bar, v in zip(bars, values, strict=True):
        if math.isfinite(v):
            ax.annotate(f"{v:.0f}", (bar.get_x() + bar.get_width() / 2, v), ha="center",
                        va="bottom", fontsize=8)  # fmt: skip
    ax.set_xticks(range(len(values)), labels, rotation=25, ha="right", fontsize=8)
    ax.set_ylabel("mission time (s)")
    ax.set_title("time for mission completion (ours: blue, the paper's: grey)")
    ax.grid(True, axis="y", alpha=0.3)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_all(runs: list[Run], out_dir: Path) -> list[Path]:
    """Every figure for ``runs`` into ``out_dir``; returns the files written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "traces.png"]
    plot_traces(runs, written[0])
    for run in runs:
        tag = "" if len(runs) == 1 else f"_{run.metrics.method}_{run.metrics.drones}"
        for name, plot in (("snapshots", plot_snapshots), ("distances", plot_distances)):
            written.append(out_dir / f"{name}{tag}.png")
            plot(run, written[-1])
        written.append(out_dir / f"formation{tag}.png")
        plot_formation(run, written[-1])
        window = encounter_window_s(run)
        if window is not None:
            written.append(out_dir / f"formation_encounter{tag}.png")
            plot_formation(run, written[-1], window)
    if len(runs) > 1:
        written.append(out_dir / "mission_time.png")
        plot_mission_times(runs, written[-1])
    return written
