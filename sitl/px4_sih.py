"""Start N PX4 SIH SITL instances from your own PX4 build, at a scenario's spawn points.

    python -m sitl.px4_sih configs/scenarios/paper_v3.toml --px4 ~/PX4-Autopilot

Instance i (0-based) runs in its own working directory under ``--work-dir`` with
``MAV_SYS_ID`` i+1 and its offboard API link on UDP 14540+i (instances 10 and above share
14549, ``flightsw/px4_ports.py``), which is what ``flightsw sim --backend px4`` and
``flightsw agent --id N`` expect. Its home is vehicle i+1's spawn point. Once every instance
is up, the script reads each vehicle's home over MAVLink and stops them all if one is more
than ``--home-tolerance-m`` from where the scenario puts it (``--no-home-check`` skips
this). Ctrl-C or SIGTERM stops every instance. SIH (PX4's own physics, no Gazebo) needs
PX4 v1.14 or later, built with ``make px4_sitl_sih`` (newer PX4) or ``make px4_sitl``.

How PX4 puts an SIH vehicle at a position, by version (PX4-Autopilot sources):

- ``ROMFS/px4fmu_common/init.d-posix/rcS`` runs the airframe file (``PX4_SYS_AUTOSTART``,
  here ``10040_sihsim_quadx``, which sets ``PX4_SIMULATOR=sihsim``), then sources
  ``px4-rc.params`` from ``PATH`` (up to v1.15), then ``px4-rc.simulator``. The SIH
  branch of ``px4-rc.simulator`` (``px4-rc.sihsim`` in later PX4) copies the environment
  into the start-position parameters with ``param set SIH_LOC_LAT0 ${PX4_HOME_LAT}`` and
  likewise for the longitude, and from v1.16 also ``SIH_LOC_H0`` from ``PX4_HOME_ALT``;
  v1.14 and v1.15 ignore ``PX4_HOME_ALT`` for SIH.
- ``src/modules/simulation/simulator_sih/sih_params.c`` (later ``sih_params.yaml``):
  ``SIH_LOC_LAT0``/``SIH_LOC_LON0`` are INT32 in degrees * 1e7 up to v1.15 and FLOAT
  degrees from v1.16 (PX4 pull request 23363, "the value needed to be multiplied by 1E7"
  in ``docs/en/releases/1.16.md``). ``SIH_LOC_H0`` is FLOAT metres AMSL (default 489.4 m
  in current PX4, not the scenario's ground).
- ``src/systemcmds/param/param.cpp`` (``do_set``) parses an INT32 value with ``strtol``:
  ``param set SIH_LOC_LAT0 47.397742`` stores 47, i.e. 4.7 micro-degrees. So for v1.14 and
  v1.15 this script exports ``PX4_HOME_LAT``/``PX4_HOME_LON`` as integer degrees * 1e7 and
  puts ``param set SIH_LOC_H0 <alt>`` into a per-instance ``px4-rc.params`` on ``PATH``;
  from v1.16 it exports ``PX4_HOME_LAT``/``PX4_HOME_LON`` in degrees and ``PX4_HOME_ALT``
  in metres (a FLOAT latitude near 47 deg is stored in steps of about 0.4 m).
- The v1.16 rcS also applies ``PX4_PARAM_<NAME>`` environment overrides (before the airframe
  file; PX4 pull request 26193 later moved them after it). The script does not need them:
  ``px4-rc.simulator`` runs after them and reads ``PX4_HOME_*``.

The PX4 version comes from ``--px4-version`` if given, else from ``PX4_GIT_TAG_STR`` in
the build's ``build_git_version.h`` (written by ``src/lib/version/px_update_git_header.py``
from ``git describe --always --tags --dirty``), else from ``git describe --tags`` in
``--px4``. A development build between releases may read its home differently; the home
check catches that.

Parameters: rcS sets some at every boot (``MAV_SYS_ID`` from the instance number; with
``PX4_SIM_SPEED_FACTOR`` set it rescales ``COM_DL_LOSS_T``, ``COM_RC_LOSS_T``,
``COM_OF_LOSS_T`` and ``COM_OBC_LOSS_T`` with ``bc``, even for a factor of 1, which is why
the variable is exported only for other factors), and the airframe file sets its defaults.
This script sets no parameter over MAVLink: the agents (``flightsw agent``) set
``MPC_XY_VEL_MAX``, ``MPC_ACC_HOR`` and ``COM_OBL_RC_ACT`` themselves before take-off.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import re
import signal
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flightsw.px4_ports import agent_url
from flightsw.scenario_file import load_scenario
from sitl.mock_autopilot.geodesy import FleetGeodesy
from sitl.spawn import scenario_spawn_ne_m

SIH_AIRFRAME = "10040"
"""``10040_sihsim_quadx``: the SIH quadrotor X."""
BUILD_DIR_NAMES = ("px4_sitl_sih", "px4_sitl_default")
"""Build directories under ``<px4>/build`` tried in turn: ``make px4_sitl_sih`` (the SIH-only
target of newer PX4), then ``make px4_sitl``."""
FIRST_SIH_SITL_VERSION = (1, 14)
FIRST_DEGREES_HOME_VERSION = (1, 16)
"""From this version ``SIH_LOC_LAT0``/``LON0`` are FLOAT degrees and ``px4-rc.simulator``
reads ``PX4_HOME_ALT``; before it, INT32 degrees * 1e7 and no altitude."""
VERSION_HEADER_PATHS = ("build_git_version.h", "src/lib/version/build_git_version.h")
"""Where PX4 builds have put the generated version header, relative to the build dir."""
UNTAGGED_VERSION = "v0.0.0"
"""The tag PX4 writes into the version header when ``git describe`` finds no tag."""
HOME_TOLERANCE_M = 1.0


class Px4SihError(Exception):
    """A problem the user must fix (build, version, home): reported as one line."""


@dataclass(frozen=True)
class InstanceLaunch:
    """Everything needed to start one PX4 instance."""

    argv: list[str]
    env: dict[str, str]
    """Variables added to the caller's environment."""
    work_dir: Path
    rc_params: str | None
    """Contents of a ``px4-rc.params`` to put first on ``PATH`` (PX4 before v1.16 only)."""


@dataclass(frozen=True)
class HomeMismatch:
    vehicle_id: int
    expected_ned_m: np.ndarray
    actual_ned_m: np.ndarray
    distance_m: float

    def describe(self) -> str:
        expected = (np.round(self.expected_ned_m, 2) + 0.0).tolist()  # + 0.0: no "-0.0"
        actual = (np.round(self.actual_ned_m, 2) + 0.0).tolist()
        return (
            f"vehicle {self.vehicle_id}: home at {actual} m (swarm NED), expected {expected} m, "
            f"{self.distance_m:.2f} m off"
        )


# --- PX4 version -------------------------------------------------------------------------

_VERSION_RE = re.compile(r"v?(\d+)\.(\d+)(?:\.\d+)?(?:[-+.].*)?")


def parse_px4_version(text: str) -> tuple[int, int]:
    """``(major, minor)`` of a PX4 version as ``git describe`` gives it (``v1.14.3``,
    ``v1.15.0-beta1-12-gabcdef``, ``v1.16.0-dirty``) or as a user states it (``1.16``)."""
    match = _VERSION_RE.fullmatch(text.strip())
    if match is None or text.strip() == UNTAGGED_VERSION:
        raise Px4SihError(
            f"cannot read a PX4 version from {text.strip()!r} (expected e.g. v1.15.2): "
            "state it with --px4-version X.Y"
        )
    return int(match[1]), int(match[2])


def resolve_px4_version(
    stated: str | None, build_tag: str | None, git_describe: str | None
) -> tuple[int, int]:
    """The PX4 version to launch for: the one stated, else the build's tag, else the
    checkout's ``git describe``; a clear error if none is known or it predates SIH SITL."""
    for text in (stated, build_tag, git_describe):
        if text is not None and text.strip() and text.strip() != UNTAGGED_VERSION:
            version = parse_px4_version(text)
            break
    else:
        raise Px4SihError(
            "cannot tell the PX4 version: the build has no tagged build_git_version.h and "
            "`git describe --tags` found no tag in the PX4 checkout (a shallow clone has "
            "none; `git fetch --tags` adds them); state it with --px4-version X.Y"
        )
    if version < FIRST_SIH_SITL_VERSION:
        raise Px4SihError(
            f"PX4 v{version[0]}.{version[1]} has no SIH SITL: it needs v1.14 or later"
        )
    return version


def read_build_tag(build_dir: Path) -> str | None:
    """``PX4_GIT_TAG_STR`` of the build's generated version header, if there is one."""
    for relative in VERSION_HEADER_PATHS:
        header = build_dir / relative
        if header.is_file():
            match = re.search(r'#define\s+PX4_GIT_TAG_STR\s+"([^"]*)"', header.read_text())
            if match:
                return match[1]
    return None


def read_git_describe(px4_root: Path) -> str | None:
    """``git describe --tags`` of the PX4 checkout, or None without git, repository or tag."""
    try:
        done = subprocess.run(
            ["git", "-C", str(px4_root), "describe", "--tags"],
            capture_output=True, text=True, timeout=10, check=False,
        )  # fmt: skip
    except (OSError, subprocess.TimeoutExpired):
        return None
    return done.stdout.strip() if done.returncode == 0 and done.stdout.strip() else None


# --- build and launch --------------------------------------------------------------------


def choose_build_dir(px4_root: Path, build_dir: Path | None = None) -> Path:
    """The build to run: ``build_dir`` if given, else the first of ``BUILD_DIR_NAMES`` under
    ``<px4_root>/build`` that holds ``bin/px4``."""
    if build_dir is not None:
        candidates = [build_dir]
    else:
        candidates = [px4_root / "build" / name for name in BUILD_DIR_NAMES]
    for candidate in candidates:
        if (candidate / "bin" / "px4").is_file():
            return candidate
    looked = ", ".join(str(c / "bin" / "px4") for c in candidates)
    raise Px4SihError(
        f"no PX4 SITL build found ({looked} missing): run `make px4_sitl_sih` (or "
        f"`make px4_sitl`) in {px4_root}, or name the build with --build-dir"
    )


def sih_home_env(
    px4_version: tuple[int, int], lat_deg: float, lon_deg: float, alt_amsl_m: float
) -> dict[str, str]:
    """The ``PX4_HOME_*`` variables in the form ``px4-rc.simulator`` of that version turns
    into the SIH start position (see the module docstring)."""
    if px4_version >= FIRST_DEGREES_HOME_VERSION:
        return {
            "PX4_HOME_LAT": f"{lat_deg:.8f}",
            "PX4_HOME_LON": f"{lon_deg:.8f}",
            "PX4_HOME_ALT": f"{alt_amsl_m:.2f}",
        }
    return {"PX4_HOME_LAT": str(round(lat_deg * 1e7)), "PX4_HOME_LON": str(round(lon_deg * 1e7))}


def sih_altitude_rc_params(
    px4_version: tuple[int, int], alt_amsl_m: float, build_dir: Path
) -> str | None:
    """A ``px4-rc.params`` setting ``SIH_LOC_H0`` for the versions whose ``px4-rc.simulator``
    ignores ``PX4_HOME_ALT`` (rcS sources it from ``PATH`` just before ``px4-rc.simulator``),
    or None. It first runs the build's own ``px4-rc.params``, which it shadows."""
    if px4_version >= FIRST_DEGREES_HOME_VERSION:
        return None
    own = build_dir / "etc" / "init.d-posix" / "px4-rc.params"
    return (
        "#!/bin/sh\n"
        "# SIH ground altitude: this PX4's px4-rc.simulator does not read PX4_HOME_ALT.\n"
        f'[ -f "{own}" ] && . "{own}"\n'
        f"param set SIH_LOC_H0 {alt_amsl_m:.2f}\n"
    )


def instance_commands(
    scenario_path: Path,
    build_dir: Path,
    px4_version: tuple[int, int],
    speed_factor: float = 1.0,
    work_dir: Path = Path("runs/px4"),
) -> list[InstanceLaunch]:
    """How to start every instance, in vehicle order."""
    scenario = load_scenario(scenario_path)
    geo = FleetGeodesy(tuple(scenario.mission.origin_lla), scenario_spawn_ne_m(scenario))
    binary = build_dir / "bin" / "px4"
    etc = build_dir / "etc"
    launches = []
    for i in range(geo.n):
        lat, lon, alt = float(geo.home_lat[i]), float(geo.home_lon[i]), float(geo.home_alt[i])
        env = {
            "PX4_SYS_AUTOSTART": SIH_AIRFRAME,
            "PX4_SIM_MODEL": "sihsim_quadx",
            **sih_home_env(px4_version, lat, lon, alt),
        }
        if speed_factor != 1.0:
            env["PX4_SIM_SPEED_FACTOR"] = f"{speed_factor:g}"
        launches.append(
            InstanceLaunch(
                argv=[str(binary), "-i", str(i), "-d", str(etc)],
                env=env,
                work_dir=work_dir / f"instance{i}",
                rc_params=sih_altitude_rc_params(px4_version, alt, build_dir),
            )
        )
    return launches


def start_instance(launch: InstanceLaunch) -> subprocess.Popen:
    """Start one PX4 in its working directory, its output in ``px4.log`` there."""
    launch.work_dir.mkdir(parents=True, exist_ok=True)
    env = {**os.environ, **launch.env}
    rc_file = launch.work_dir / "rc" / "px4-rc.params"
    if launch.rc_params is None:
        rc_file.unlink(missing_ok=True)  # left by a run for an older PX4
    else:
        rc_file.parent.mkdir(exist_ok=True)
        rc_file.write_text(launch.rc_params)
        env["PATH"] = f"{rc_file.parent.resolve()}{os.pathsep}{env.get('PATH', '')}"
    log = open(launch.work_dir / "px4.log", "wb")  # noqa: SIM115 - open while the instance runs
    return subprocess.Popen(
        launch.argv, cwd=launch.work_dir, env=env, stdout=log, stderr=subprocess.STDOUT,
        stdin=subprocess.DEVNULL,
    )  # fmt: skip


def stop_instances(procs: list[subprocess.Popen], timeout_s: float = 10.0) -> None:
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            p.wait(timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


# --- home check --------------------------------------------------------------------------


def home_mismatches(
    expected_ned_m: np.ndarray, actual_ned_m: np.ndarray, tolerance_m: float = HOME_TOLERANCE_M
) -> list[HomeMismatch]:
    """The vehicles (id = row + 1) whose home ``actual_ned_m`` ``(n, 3)`` is more than
    ``tolerance_m`` from ``expected_ned_m`` ``(n, 3)``, both in the swarm frame."""
    expected = np.asarray(expected_ned_m, float).reshape(-1, 3)
    actual = np.asarray(actual_ned_m, float).reshape(-1, 3)
    distance_m = np.linalg.norm(actual - expected, axis=1)
    return [
        HomeMismatch(i + 1, expected[i], actual[i], float(distance_m[i]))
        for i in range(len(expected))
        if not distance_m[i] <= tolerance_m  # NaN counts as off
    ]


async def read_homes_swarm_ned_m(
    n_vehicles: int, origin_lla: tuple[float, float, float], timeout_s: float
) -> np.ndarray:
    """Every vehicle's home ``(n, 3)`` in the swarm frame, read over MAVLink the way the
    agents connect (``agent_url``, system id = vehicle id), once PX4 reports it healthy."""
    from flightsw.autopilot import MavsdkAutopilot

    autopilots = [MavsdkAutopilot(agent_url(i), system_id=i + 1) for i in range(n_vehicles)]

    async def read_one(autopilot: MavsdkAutopilot) -> np.ndarray:
        await autopilot.connect(timeout_s)
        await autopilot.prepare(origin_lla, timeout_s)
        assert autopilot.frame is not None
        return autopilot.frame.home_in_swarm_ned_m

    try:
        results = await asyncio.gather(*map(read_one, autopilots), return_exceptions=True)
    finally:
        for autopilot in autopilots:
            await autopilot.close()
    failures = [
        f"vehicle {i + 1}: {r}" for i, r in enumerate(results) if isinstance(r, BaseException)
    ]
    if failures:
        raise Px4SihError("could not read every home: " + "; ".join(failures))
    return np.array(results, dtype=float)


async def check_homes(
    spawn_ne_m: np.ndarray,
    origin_lla: tuple[float, float, float],
    timeout_s: float,
    tolerance_m: float = HOME_TOLERANCE_M,
) -> None:
    """Raise :class:`Px4SihError` naming every vehicle whose home is not at its spawn point
    (on the ground, swarm frame)."""
    spawn = np.asarray(spawn_ne_m, float).reshape(-1, 2)
    expected = np.column_stack([spawn, np.zeros(len(spawn))])
    actual = await read_homes_swarm_ned_m(len(spawn), origin_lla, timeout_s)
    mismatches = home_mismatches(expected, actual, tolerance_m)
    if mismatches:
        raise Px4SihError(
            f"home more than {tolerance_m:g} m from the spawn point: "
            + "; ".join(m.describe() for m in mismatches)
        )


# --- command line ------------------------------------------------------------------------


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", type=Path)
    parser.add_argument("--px4", type=Path, required=True, help="PX4-Autopilot checkout (built)")
    parser.add_argument(
        "--build-dir", type=Path,
        help=f"PX4 build to run (default: the first of {', '.join(BUILD_DIR_NAMES)} under "
        "PX4/build that holds bin/px4)",
    )  # fmt: skip
    parser.add_argument(
        "--px4-version", metavar="X.Y",
        help="PX4 version of the build (default: read from the build or `git describe`)",
    )  # fmt: skip
    parser.add_argument("--work-dir", type=Path, default=Path("runs/px4"))
    parser.add_argument("--speed-factor", type=float, default=1.0)
    parser.add_argument(
        "--no-home-check", dest="home_check", action="store_false",
        help="do not read back each vehicle's home after boot",
    )  # fmt: skip
    parser.add_argument("--home-tolerance-m", type=float, default=HOME_TOLERANCE_M)
    parser.add_argument(
        "--home-timeout-s", type=float, default=120.0,
        help="how long each vehicle may take to boot, become healthy and report its home",
    )  # fmt: skip
    args = parser.parse_args(argv)
    if not args.speed_factor > 0:
        parser.error("--speed-factor must be positive")
    return args


def _interrupt(_signum, _frame) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    signal.signal(signal.SIGTERM, _interrupt)  # stop the instances as Ctrl-C does
    px4_root = args.px4.expanduser()
    try:
        build_dir = choose_build_dir(
            px4_root, args.build_dir.expanduser() if args.build_dir else None
        ).resolve()
        version = resolve_px4_version(
            args.px4_version, read_build_tag(build_dir), read_git_describe(px4_root)
        )
    except Px4SihError as exc:
        print(f"px4_sih: {exc}", file=sys.stderr)
        return 2
    launches = instance_commands(
        args.scenario, build_dir, version, args.speed_factor, args.work_dir
    )
    print(f"px4_sih: PX4 v{version[0]}.{version[1]} from {build_dir}")
    procs = []
    try:
        for i, launch in enumerate(launches):
            procs.append(start_instance(launch))
            print(f"vehicle {i + 1}: PX4 SIH instance {i}, MAVLink {agent_url(i)}, "
                  f"log {launch.work_dir}/px4.log")  # fmt: skip
        if args.home_check:
            scenario = load_scenario(args.scenario)
            asyncio.run(
                check_homes(
                    scenario_spawn_ne_m(scenario),
                    tuple(scenario.mission.origin_lla),
                    args.home_timeout_s,
                    args.home_tolerance_m,
                )
            )
            print(f"every home within {args.home_tolerance_m:g} m of its spawn point")
        print("Ctrl-C stops them.")
        for p in procs:
            p.wait()
    except Px4SihError as exc:
        print(f"px4_sih: {exc}; stopping every instance", file=sys.stderr)
        for i, p in enumerate(procs):
            if p.poll() is not None:
                print(f"px4_sih: instance {i} had exited with status {p.returncode}, see "
                      f"{launches[i].work_dir}/px4.log", file=sys.stderr)  # fmt: skip
        stop_instances(procs)
        return 1
    except KeyboardInterrupt:
        stop_instances(procs)
    return 0


if __name__ == "__main__":
    sys.exit(main())
