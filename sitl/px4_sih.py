"""Start N PX4 SIH SITL instances from your own PX4 build, at a scenario's spawn points.

    python -m sitl.px4_sih configs/scenarios/paper_v3.toml --px4 ~/PX4-Autopilot

Instance i (0-based) runs in its own working directory under ``--work-dir`` with
``MAV_SYS_ID`` i+1, MAVLink to the offboard API on UDP 14540+i, and its home at vehicle i+1's
spawn point (``PX4_HOME_LAT/LON/ALT``), which is what ``flightsw sim --backend px4`` and
``flightsw agent --id N`` expect. Ctrl-C stops every instance. SIH (PX4's own physics, no
Gazebo) needs PX4 v1.14 or later built with ``make px4_sitl``.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
from pathlib import Path

from flightsw.scenario_file import load_scenario
from sitl.mock_autopilot.geodesy import FleetGeodesy
from sitl.spawn import scenario_spawn_ne_m

SIH_AIRFRAME = "10040"
"""``10040_sihsim_quadx``: the SIH quadrotor X."""


def instance_commands(
    scenario_path: Path, px4_root: Path, speed_factor: float = 1.0
) -> list[tuple[list[str], dict[str, str]]]:
    """``(argv, extra environment)`` of every instance, in vehicle order."""
    scenario = load_scenario(scenario_path)
    geo = FleetGeodesy(tuple(scenario.mission.origin_lla), scenario_spawn_ne_m(scenario))
    binary = px4_root / "build" / "px4_sitl_default" / "bin" / "px4"
    etc = px4_root / "build" / "px4_sitl_default" / "etc"
    out = []
    for i in range(geo.n):
        env = {
            "PX4_SYS_AUTOSTART": SIH_AIRFRAME,
            "PX4_SIM_MODEL": "sihsim_quadx",
            "PX4_HOME_LAT": f"{geo.home_lat[i]:.8f}",
            "PX4_HOME_LON": f"{geo.home_lon[i]:.8f}",
            "PX4_HOME_ALT": f"{geo.home_alt[i]:.2f}",
            "PX4_SIM_SPEED_FACTOR": f"{speed_factor:g}",
        }
        out.append(([str(binary), "-i", str(i), "-d", str(etc)], env))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--px4", type=Path, required=True, help="PX4-Autopilot checkout (built)")
    parser.add_argument("--work-dir", type=Path, default=Path("runs/px4"))
    parser.add_argument("--speed-factor", type=float, default=1.0)
    args = parser.parse_args(argv)
    commands = instance_commands(args.scenario, args.px4.expanduser(), args.speed_factor)
    if not Path(commands[0][0][0]).exists():
        print(f"px4_sih: {commands[0][0][0]} not found: build PX4 with `make px4_sitl` first",
              file=sys.stderr)  # fmt: skip
        return 2
    procs = []
    for i, (cmd, env) in enumerate(commands):
        work = args.work_dir / f"instance{i}"
        work.mkdir(parents=True, exist_ok=True)
        log = open(work / "px4.log", "wb")  # noqa: SIM115 - open while the instance runs
        proc = subprocess.Popen(
            cmd, cwd=work, env={**os.environ, **env}, stdout=log, stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
        )  # fmt: skip
        procs.append(proc)
        print(f"vehicle {i + 1}: PX4 SIH instance {i}, MAVLink udp 14540+{i}, log {work}/px4.log")
    print("Ctrl-C stops them.")
    try:
        for p in procs:
            p.wait()
    except KeyboardInterrupt:
        for p in procs:
            p.send_signal(signal.SIGINT)
        for p in procs:
            p.wait(10)
    return 0


if __name__ == "__main__":
    sys.exit(main())
