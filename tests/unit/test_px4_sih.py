"""The PX4 SIH launch commands put each instance at its vehicle's spawn point."""

from __future__ import annotations

from pathlib import Path

import pymap3d
import pytest

from flightsw.scenario_file import load_scenario
from sitl.px4_sih import instance_commands
from sitl.spawn import scenario_spawn_ne_m
from tests.conftest import SCENARIOS


def test_one_instance_per_vehicle_at_its_spawn_point():
    path = SCENARIOS / "paper_v3.toml"
    scenario = load_scenario(path)
    commands = instance_commands(path, Path("/opt/PX4-Autopilot"))
    assert len(commands) == scenario.swarm.size
    lat0, lon0, h0 = scenario.mission.origin_lla
    for i, ((argv, env), spawn) in enumerate(zip(commands, scenario_spawn_ne_m(scenario),
                                                 strict=True)):  # fmt: skip
        assert argv[:3] == ["/opt/PX4-Autopilot/build/px4_sitl_default/bin/px4", "-i", str(i)]
        assert env["PX4_SYS_AUTOSTART"] == "10040"
        n, e, d = pymap3d.geodetic2ned(float(env["PX4_HOME_LAT"]), float(env["PX4_HOME_LON"]),
                                       float(env["PX4_HOME_ALT"]), lat0, lon0, h0)  # fmt: skip
        assert (n, e) == pytest.approx(tuple(spawn), abs=0.01)
        assert abs(d) < 0.01
