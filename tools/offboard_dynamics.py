"""How hard the vehicles accelerate on the full stack: peak and p99 horizontal acceleration,
peak speed and mission time, beside the fast simulator's flight of the same scenario.

    python -m tools.offboard_dynamics [--scenario configs/scenarios/paper_v3.toml]
        [--json runs/offboard_dynamics.json]

In offboard PX4 limits acceleration only by tilt (about g); the agent shapes its setpoints
to ``swarm.max_accel_m_s2`` (``flightsw/setpoint_shaping.py``). Acceleration is the
difference of the ground-truth velocity over 0.2 s (the world samples it at 20 Hz), so
single-sample noise does not count. The mock reports the peak acceleration each vehicle flew in
offboard from its own model at 100 Hz, which is the figure to hold against the limit.
"""

from __future__ import annotations

import argparse
import re
import tempfile
from pathlib import Path

import numpy as np

from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
from sitl.launcher import StackOptions, run_stack
from tools.benchlib import ROOT, write_report

WINDOW_S = 0.2


def accelerations_m_s2(t_s: np.ndarray, vel_ned_m_s: np.ndarray) -> np.ndarray:
    """Horizontal acceleration ``(T', n)`` over ``WINDOW_S`` windows of the samples."""
    t = np.asarray(t_s, float)
    lag = max(1, round(float(WINDOW_S / max(np.median(np.diff(t)), 1e-3))))
    dv = vel_ned_m_s[lag:, :, :2] - vel_ned_m_s[:-lag, :, :2]
    dt = (t[lag:] - t[:-lag])[:, None]
    return np.hypot(dv[..., 0], dv[..., 1]) / dt


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", type=Path, default=ROOT / "configs/scenarios/paper_v3.toml")
    parser.add_argument("--json", type=Path, default=ROOT / "runs/offboard_dynamics.json")
    parser.add_argument("--keep", type=Path, help="keep the run's directory here")
    args = parser.parse_args(argv)
    scenario = load_scenario(args.scenario)
    with tempfile.TemporaryDirectory(prefix="offboard-") as tmp:
        run_dir = args.keep or Path(tmp) / "run"
        result = run_stack(StackOptions.on_free_ports(scenario, run_dir))
        if result.metrics is None:
            print(f"offboard_dynamics: the run failed: {result.failure}")
            return 1
        series = np.load(run_dir / "series.npz")
        flying = series["t_s"] >= 0.0
        acc = accelerations_m_s2(series["t_s"][flying], series["vel_ned_m_s"][flying])
        k, vehicle = np.unravel_index(int(np.argmax(acc)), acc.shape)
        peak_at_s = float(series["t_s"][flying][k])
        mock_log = (run_dir / "logs" / "mock.log").read_text()
        model_peaks = [
            float(x) for x in re.findall(r"peak offboard acceleration ([0-9.]+) m/s\^2", mock_log)
        ]
        speed = np.hypot(series["vel_ned_m_s"][flying, :, 0], series["vel_ned_m_s"][flying, :, 1])
    fast = run_fast(scenario).metrics
    m = result.metrics
    report = {
        "scenario": scenario.name,
        "max_accel_m_s2": scenario.swarm.max_accel_m_s2,
        "peak_accel_m_s2": max(model_peaks) if model_peaks else None,
        "peak_accel_per_vehicle_m_s2": model_peaks,
        "peak_accel_from_truth_m_s2": float(acc.max()),
        "peak_at_s": peak_at_s,
        "peak_vehicle": int(vehicle) + 1,
        "p99_accel_m_s2": float(np.percentile(acc, 99)),
        "max_speed_m_s": scenario.swarm.max_speed_m_s,
        "peak_speed_m_s": float(speed.max()),
        "mission_time_s": m["mission_time_s"],
        "fast_mission_time_s": fast.mission_time_s,
        "collisions": m["collisions"],
        "min_separation_m": m["min_separation_m"],
    }
    ratio = report["peak_accel_m_s2"] / scenario.swarm.max_accel_m_s2
    print(
        f"{scenario.name}: peak acceleration {report['peak_accel_m_s2']:.2f} m/s^2 "
        f"({ratio:.2f} x max_accel; {report['peak_accel_from_truth_m_s2']:.2f} from the world's "
        f"truth samples), p99 {report['p99_accel_m_s2']:.2f}, peak speed "
        f"{report['peak_speed_m_s']:.2f} m/s, mission {m['mission_time_s']:.1f} s "
        f"(fast simulator {fast.mission_time_s:.1f} s), collisions {m['collisions']}"
    )
    write_report(args.json, report)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
