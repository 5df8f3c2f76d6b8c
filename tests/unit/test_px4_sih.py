"""The PX4 SIH launch: each instance at its vehicle's spawn point, in the form the PX4
version reads; version detection; build choice; the home comparison."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest

from flightsw.scenario_file import load_scenario
from sitl.px4_sih import (
    InstanceLaunch,
    Px4SihError,
    choose_build_dir,
    home_mismatches,
    instance_commands,
    parse_px4_version,
    read_build_tag,
    read_git_describe,
    resolve_px4_version,
    start_instance,
)
from sitl.spawn import scenario_spawn_ne_m
from tests.conftest import SCENARIOS

SCENARIO = SCENARIOS / "paper_v3.toml"
BUILD = Path("/opt/PX4-Autopilot/build/px4_sitl_default")


def spawn_and_origin():
    scenario = load_scenario(SCENARIO)
    return scenario_spawn_ne_m(scenario), scenario.mission.origin_lla


def assert_at_spawn(lat_deg, lon_deg, alt_m, spawn_ne, origin_lla, tol_m):
    n, e, d = pymap3d.geodetic2ned(lat_deg, lon_deg, alt_m, *origin_lla)
    assert (n, e) == pytest.approx(tuple(spawn_ne), abs=tol_m)
    assert abs(d) < tol_m


# --- argv and environment per version ----------------------------------------------------


@pytest.mark.parametrize("version", [(1, 14), (1, 15), (1, 16), (1, 17)])
def test_one_instance_per_vehicle_with_its_own_index(version):
    launches = instance_commands(SCENARIO, BUILD, version)
    assert len(launches) == load_scenario(SCENARIO).swarm.size
    for i, launch in enumerate(launches):
        assert launch.argv == [str(BUILD / "bin/px4"), "-i", str(i), "-d", str(BUILD / "etc")]
        assert launch.env["PX4_SYS_AUTOSTART"] == "10040"
        assert launch.work_dir == Path("runs/px4") / f"instance{i}"


@pytest.mark.parametrize("version", [(1, 14), (1, 15)])
def test_before_1_16_home_is_degrees_e7_and_altitude_goes_through_rc_params(version):
    spawn, origin = spawn_and_origin()
    for launch, spawn_ne in zip(instance_commands(SCENARIO, BUILD, version), spawn, strict=True):
        lat_e7, lon_e7 = launch.env["PX4_HOME_LAT"], launch.env["PX4_HOME_LON"]
        assert lat_e7.isdigit() and lon_e7.isdigit()  # INT32 parameters, parsed with strtol
        assert "PX4_HOME_ALT" not in launch.env  # px4-rc.simulator does not read it
        assert launch.rc_params is not None
        alt_m = float(launch.rc_params.split("param set SIH_LOC_H0 ")[1].split()[0])
        assert f'. "{BUILD}/etc/init.d-posix/px4-rc.params"' in launch.rc_params
        assert_at_spawn(int(lat_e7) * 1e-7, int(lon_e7) * 1e-7, alt_m, spawn_ne, origin, 0.02)


@pytest.mark.parametrize("version", [(1, 16), (1, 17)])
def test_from_1_16_home_is_degrees_and_altitude_in_the_environment(version):
    spawn, origin = spawn_and_origin()
    for launch, spawn_ne in zip(instance_commands(SCENARIO, BUILD, version), spawn, strict=True):
        env = launch.env
        assert launch.rc_params is None
        assert "." in env["PX4_HOME_LAT"] and "." in env["PX4_HOME_LON"]
        lat, lon, alt = (float(env[k]) for k in ("PX4_HOME_LAT", "PX4_HOME_LON", "PX4_HOME_ALT"))
        assert_at_spawn(lat, lon, alt, spawn_ne, origin, 0.01)


def test_speed_factor_is_exported_only_when_it_is_not_1():
    for launch in instance_commands(SCENARIO, BUILD, (1, 15)):
        assert "PX4_SIM_SPEED_FACTOR" not in launch.env
    for launch in instance_commands(SCENARIO, BUILD, (1, 16), speed_factor=2.5):
        assert launch.env["PX4_SIM_SPEED_FACTOR"] == "2.5"


def test_work_dir_is_per_instance():
    launches = instance_commands(SCENARIO, BUILD, (1, 16), work_dir=Path("/tmp/w"))
    assert [x.work_dir for x in launches[:2]] == [
        Path("/tmp/w/instance0"),
        Path("/tmp/w/instance1"),
    ]


# --- build directory ---------------------------------------------------------------------


def make_build(root: Path, name: str) -> Path:
    build = root / "build" / name
    (build / "bin").mkdir(parents=True)
    (build / "bin" / "px4").write_text("")
    return build


def test_build_dir_prefers_the_sih_build(tmp_path):
    default = make_build(tmp_path, "px4_sitl_default")
    assert choose_build_dir(tmp_path) == default
    sih = make_build(tmp_path, "px4_sitl_sih")
    assert choose_build_dir(tmp_path) == sih


def test_build_dir_given_is_used(tmp_path):
    make_build(tmp_path, "px4_sitl_sih")
    other = make_build(tmp_path / "elsewhere", "mine")
    assert choose_build_dir(tmp_path, other) == other


def test_no_build_is_a_clear_error(tmp_path):
    (tmp_path / "build" / "px4_sitl_default").mkdir(parents=True)  # configured, not built
    with pytest.raises(Px4SihError, match=r"make px4_sitl_sih.*--build-dir"):
        choose_build_dir(tmp_path)
    with pytest.raises(Px4SihError, match="mine/bin/px4"):
        choose_build_dir(tmp_path, tmp_path / "mine")


# --- PX4 version -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "version"),
    [
        ("v1.14.3", (1, 14)),
        ("v1.15.0-beta1-12-gabcdef", (1, 15)),
        ("v1.16.0", (1, 16)),
        ("v1.16.0-rc2-3-g0123abcd-dirty", (1, 16)),
        ("v1.14.0-1.0.0", (1, 14)),
        ("1.15", (1, 15)),
        (" v1.17.0-alpha1\n", (1, 17)),
    ],
)
def test_version_from_git_describe(text, version):
    assert parse_px4_version(text) == version


@pytest.mark.parametrize("text", ["abcdef1", "main", "v0.0.0", "v1", ""])
def test_unreadable_version_says_how_to_state_it(text):
    with pytest.raises(Px4SihError, match="--px4-version"):
        parse_px4_version(text)


def test_version_sources_in_order():
    assert resolve_px4_version("1.15", "v1.16.0", "v1.14.2") == (1, 15)
    assert resolve_px4_version(None, "v1.16.0", "v1.14.2") == (1, 16)
    assert resolve_px4_version(None, "v0.0.0", "v1.14.2") == (1, 14)
    assert resolve_px4_version(None, None, "v1.15.4-3-gabc") == (1, 15)


def test_no_version_known_or_too_old_is_a_clear_error():
    with pytest.raises(Px4SihError, match=r"cannot tell the PX4 version.*--px4-version"):
        resolve_px4_version(None, None, None)
    with pytest.raises(Px4SihError, match=r"v1\.14 or later"):
        resolve_px4_version(None, "v1.13.3", None)


@pytest.mark.parametrize("where", ["build_git_version.h", "src/lib/version/build_git_version.h"])
def test_build_tag_from_the_generated_header(tmp_path, where):
    assert read_build_tag(tmp_path) is None
    header = tmp_path / where
    header.parent.mkdir(parents=True, exist_ok=True)
    header.write_text(
        '#pragma once\n#define PX4_GIT_VERSION_STR "0123"\n#define PX4_GIT_TAG_STR "v1.15.2"\n'
    )
    assert read_build_tag(tmp_path) == "v1.15.2"


# --- home comparison ---------------------------------------------------------------------


def test_homes_within_tolerance_pass():
    expected = np.array([[0.0, 0.0, 0.0], [0.0, 6.0, 0.0]])
    actual = expected + np.array([[0.5, -0.5, 0.3], [0.0, 0.0, -0.9]])
    assert home_mismatches(expected, actual, 1.0) == []


def test_home_mismatch_names_vehicle_expected_actual_and_distance():
    expected = np.array([[0.0, 0.0, 0.0], [0.0, 6.0, 0.0], [0.0, 12.0, 0.0]])
    actual = expected.copy()
    actual[1] = [3.0, 10.0, -1.4]  # e.g. the default SIH home, or the e7 scaling lost
    actual[2] = [np.nan, np.nan, np.nan]
    mismatches = home_mismatches(expected, actual, 1.0)
    assert [m.vehicle_id for m in mismatches] == [2, 3]
    assert mismatches[0].distance_m == pytest.approx(np.hypot(np.hypot(3.0, 4.0), 1.4))
    text = mismatches[0].describe()
    assert "vehicle 2" in text and "[3.0, 10.0, -1.4]" in text and "[0.0, 6.0, 0.0]" in text
    assert f"{mismatches[0].distance_m:.2f} m off" in text


# --- reading the version and starting an instance ----------------------------------------


@pytest.mark.skipif(shutil.which("git") is None, reason="needs git")
def test_git_describe_of_the_checkout(tmp_path):
    assert read_git_describe(tmp_path) is None  # not a repository
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "commit", "-q", "--allow-empty", "-m", "a"], check=True)
    assert read_git_describe(tmp_path) is None  # no tag
    subprocess.run([*git, "tag", "v1.15.0-beta1"], check=True)
    subprocess.run([*git, "commit", "-q", "--allow-empty", "-m", "b"], check=True)
    described = read_git_describe(tmp_path)
    assert described is not None and described.startswith("v1.15.0-beta1-1-g")
    assert parse_px4_version(described) == (1, 15)


def test_rc_params_go_first_on_path_and_are_removed_when_not_needed(tmp_path):
    show_path = [sys.executable, "-c", "import os; print(os.environ['PATH'].split(os.pathsep)[0])"]
    work = tmp_path / "instance0"
    launch = InstanceLaunch(show_path, {"PX4_SYS_AUTOSTART": "10040"}, work, "param set X 1\n")
    assert start_instance(launch).wait(10) == 0
    assert (work / "rc" / "px4-rc.params").read_text() == "param set X 1\n"
    assert (work / "px4.log").read_text().strip() == str((work / "rc").resolve())
    later = InstanceLaunch(show_path, {}, work, None)
    assert start_instance(later).wait(10) == 0
    assert not (work / "rc" / "px4-rc.params").exists()
