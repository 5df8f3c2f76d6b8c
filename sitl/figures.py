"""The paper's figures from a run: traces, snapshots, pairwise distances, d_rms and leader
over time, mission-time bars. Input: one or more run directories, each holding the
``result.json`` and ``series.npz`` that the fast simulator and the full stack's world write.
"""

from __future__ import annotations

import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.patches import Circle

from sitl.result import SimSeries

PAPER_MISSION_TIME_S = {"no obstacle": 166.0, "3-CPSR": 181.0, "8-CPSR": 198.0, "Unique": 213.0}
SNAPSHOT_FRACTIONS = (0.0, 0.25, 0.5, 0.75, 1.0)


@dataclass(frozen=True)
class Run:
    name: str
    metrics: dict
    series: SimSeries

    @classmethod
    def load(cls, run_dir: Path) -> Run:
        metrics = json.loads((run_dir / "result.json").read_text())
        with np.load(run_dir / "series.npz") as data:
            series = SimSeries(**{k: data[k] for k in data.files})
        return cls(f"{metrics['method']} ({metrics['drones']} drones)", metrics, series)

    @property
    def end(self) -> int:
        """Index of the last tick of the mission."""
        return len(self.series.t_s) - 1


def find_runs(paths: list[Path]) -> list[Run]:
    """Every run directory in ``paths`` or one level below them."""
    dirs: list[Path] = []
    for path in paths:
        if (path / "result.json").exists() and (path / "series.npz").exists():
            dirs.append(path)
        else:
            dirs += sorted(
                p.parent for p in path.glob("*/result.json") if (p.parent / "series.npz").exists()
            )
    return [Run.load(d) for d in dirs]


def _events(ax, run: Run) -> None:
    """Mark detection, threat and every leader change on a time axis."""
    m, s = run.metrics, run.series
    for key, label, style in (
        ("first_detection_s", "detection", ":"),
        ("highest_disturbance_s", "highest disturbance", "-."),
    ):
        t = m.get(key)
        if t is not None:
            ax.axvline(t, color="0.3", ls=style, lw=1.0)
            ax.annotate(label, (t, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                        rotation=90, va="top", ha="right")  # fmt: skip
    leader = s.leader_id
    changes = np.flatnonzero((leader[1:] != leader[:-1]) & (leader[:-1] > 0) & (leader[1:] > 0))
    for k in changes:
        t = s.t_s[k + 1]
        ax.axvline(t, color="tab:purple", ls="--", lw=1.0)
        ax.annotate(f"leader {leader[k]}→{leader[k + 1]}", (t, 0.02),
                    xycoords=("data", "axes fraction"), fontsize=7, rotation=90,
                    color="tab:purple", va="bottom", ha="right")  # fmt: skip


def _obstacle_zone(ax, run: Run) -> None:
    s, m = run.series, run.metrics
    for j, r in enumerate(s.obstacle_radii_m):
        path = s.obstacles_ne_m[:, j, :]
        ax.plot(path[:, 1], path[:, 0], ":", color="red", lw=1.0)
        ax.add_patch(Circle((path[0, 1], path[0, 0]), r, color="red", alpha=0.15))
        ax.add_patch(Circle((path[-1, 1], path[-1, 0]), r, color="red", alpha=0.35))
        events = m.get("obstacle_events") or []
        ev = events[j] if j < len(events) else {}
        if ev.get("threat_s") is not None and ev.get("threat_danger_radius_m"):
            k = int(np.searchsorted(s.t_s, ev["threat_s"]))
            k = min(k, len(path) - 1)
            ax.add_patch(Circle((path[k, 1], path[k, 0]), ev["threat_danger_radius_m"],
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
    min_sep = m.get("min_separation_required_m") or 2.0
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


def plot_formation(run: Run, path: Path, extra: dict[str, tuple[np.ndarray, np.ndarray]] | None
                   = None) -> None:  # fmt: skip
    """d_rms (and, from flight logs, E_TPS and temperature) with the leader below it."""
    s = run.series
    extra = extra or {}
    rows = 2 + len(extra)
    fig, axes = plt.subplots(rows, 1, figsize=(10, 2.4 * rows + 0.6), sharex=True,
                             layout="constrained")  # fmt: skip
    ax = axes[0]
    ax.plot(s.t_s, s.d_rms_m, lw=1.2, color="tab:blue")
    finite = s.d_rms_m[np.isfinite(s.d_rms_m)]
    if len(finite):
        k = int(np.nanargmax(s.d_rms_m))
        ax.annotate(f"peak {s.d_rms_m[k]:.1f} m at {s.t_s[k]:.0f} s", (s.t_s[k], s.d_rms_m[k]),
                    fontsize=8, xytext=(5, -12), textcoords="offset points")  # fmt: skip
    ax.set_ylabel("d_rms (m)")
    ax.grid(True, alpha=0.3)
    _events(ax, run)
    for ax, (name, (t, values)) in zip(axes[1:-1], extra.items(), strict=True):
        ax.plot(t, values, lw=1.0)
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
    ax = axes[-1]
    ax.step(s.t_s, s.leader_id, where="post", color="tab:purple")
    ax.set_ylabel("leader (vehicle id)")
    n = s.pos_ned_m.shape[1]
    ax.set_yticks(range(1, n + 1))
    ax.set_ylim(0.5, n + 0.5)
    ax.grid(True, alpha=0.3)
    ax.set_xlabel("time (s)")
    axes[0].set_title(f"{run.name}: formation error and leader")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_mission_times(runs: list[Run], path: Path) -> None:
    """Mission time per run beside the paper's (Figure "Time for mission completion")."""
    fig, ax = plt.subplots(figsize=(9, 4), layout="constrained")
    labels = [r.name for r in runs] + [f"paper: {k}" for k in PAPER_MISSION_TIME_S]
    values = [r.metrics.get("mission_time_s") or math.nan for r in runs]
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


def render_all(runs: list[Run], out_dir: Path, extra=None) -> list[Path]:
    """Every figure for ``runs`` into ``out_dir``; returns the files written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    written = [out_dir / "traces.png"]
    plot_traces(runs, written[0])
    for run in runs:
        tag = "" if len(runs) == 1 else f"_{run.metrics['method']}_{run.metrics['drones']}"
        for name, plot in (("snapshots", plot_snapshots), ("distances", plot_distances)):
            written.append(out_dir / f"{name}{tag}.png")
            plot(run, written[-1])
        written.append(out_dir / f"formation{tag}.png")
        plot_formation(run, written[-1], extra)
    if len(runs) > 1:
        written.append(out_dir / "mission_time.png")
        plot_mission_times(runs, written[-1])
    return written
