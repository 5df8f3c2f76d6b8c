"""Scenario files: every shipped file loads; every mistake is one line naming file and key."""

import subprocess
import sys
from pathlib import Path

import pytest

from flightsw.cli import main
from flightsw.core.config import Scenario
from flightsw.errors import ConfigError
from flightsw.scenario_file import load_scenario, parse_scenario
from tests.conftest import SCENARIOS

GOOD = """
[swarm]
size = 3
formation = "v"
spacing_m = 8.0
cruise_speed_m_s = 2.0
[mission]
origin_lla = [47.397742, 8.545594, 488.0]
start_ne_m = [0.0, 0.0]
goal_ne_m = [0.0, 100.0]
[[obstacles]]
start_ne_m = [0.0, 50.0]
velocity_ne_m_s = [0.0, -1.0]
radius_m = 3.0
[method]
name = "cpsr"
lambda = 0.5
seed = 7
"""


@pytest.mark.parametrize("path", sorted(SCENARIOS.glob("*.toml")), ids=lambda p: p.stem)
def test_shipped_scenarios_load(path):
    scenario = load_scenario(path)
    assert isinstance(scenario, Scenario)
    assert scenario.name == path.stem


def test_paper_scenarios_have_the_papers_numbers():
    for name, size in (("paper_v3", 3), ("paper_v8", 8)):
        s = load_scenario(SCENARIOS / f"{name}.toml")
        route_m = abs(s.mission.goal_ne_m[1] - s.mission.start_ne_m[1])
        assert s.swarm.size == size
        assert route_m / s.swarm.cruise_speed_m_s == pytest.approx(166.0)


def test_good_text_loads_with_lambda_key():
    s = parse_scenario(GOOD, source="good.toml")
    assert s.method.lambda_ == 0.5
    assert s.obstacles[0].radius_m == 3.0
    assert s.sim.control_rate_hz == 20.0  # defaults filled in


def _error(text: str) -> str:
    with pytest.raises(ConfigError) as info:
        parse_scenario(text, source="bad.toml")
    message = str(info.value)
    assert "\n" not in message
    assert message.startswith("bad.toml: ")
    return message


MISTAKES = {
    "unknown key, allowed keys listed": (
        "spacing_m = 8.0",
        "spacing_m = 8.0\nspeed = 3",
        "swarm.speed: unknown key (allowed here: size,",
    ),
    "wrong type": ("size = 3", 'size = "three"', "swarm.size: expected `int`, got `str`"),
    "negative speed": (
        "cruise_speed_m_s = 2.0",
        "cruise_speed_m_s = -2.0",
        "swarm.cruise_speed_m_s: expected `float` > 0.0, got -2.0",
    ),
    "zero drones": ("size = 3", "size = 0", "swarm.size: expected `int` >= 1, got 0"),
    "too few slots": (
        'formation = "v"',
        "slots_fr_m = [[0.0, 0.0], [-6.0, 6.0]]",
        "swarm.slots_fr_m: has 2 slots for 3 drones",
    ),
    "slots too close": (
        'formation = "v"',
        "slots_fr_m = [[0.0, 0.0], [-1.0, 0.0], [-6.0, 6.0]]",
        "swarm.slots_fr_m: has slots closer than",
    ),
    "unknown formation, allowed values listed": (
        'formation = "v"',
        'formation = "diamond"',
        "swarm.formation: Invalid enum value 'diamond' "
        "(allowed: 'column', 'echelon', 'grid', 'line', 'v', 'v2')",
    ),
    "key in an array of tables": (
        "radius_m = 3.0",
        "radius_m = -3.0",
        "obstacles[0].radius_m: expected `float` > 0.0",
    ),
    "missing key": ("goal_ne_m = [0.0, 100.0]", "", "mission.goal_ne_m: missing required key"),
    "bad method": ('name = "cpsr"', 'name = "magic"', "method.name: Invalid enum value 'magic'"),
    "not finite": (
        "start_ne_m = [0.0, 50.0]",
        "start_ne_m = [0.0, nan]",
        "obstacles[0].start_ne_m: must be finite",
    ),
    "max speed below cruise": (
        "cruise_speed_m_s = 2.0",
        "cruise_speed_m_s = 2.0\nmax_speed_m_s = 1.0",
        "swarm.max_speed_m_s: must be >= swarm.cruise_speed_m_s",
    ),
    "wrong shape": (
        "goal_ne_m = [0.0, 100.0]",
        "goal_ne_m = [0.0, 100.0, 3.0]",
        "mission.goal_ne_m: expected `array` of length <= 2",
    ),
    "half of a velocity change": (
        "radius_m = 3.0",
        "radius_m = 3.0\nchange_at_s = 10.0",
        "obstacles[0].change_at_s: needs obstacles.velocity_after_ne_m_s (both or neither)",
    ),
    "unknown section": (
        "[method]",
        "[methods]\nx=1\n[method]",
        "methods: unknown key (allowed here: swarm, mission,",
    ),
}


@pytest.mark.parametrize(("old", "new", "expected"), MISTAKES.values(), ids=MISTAKES.keys())
def test_mistakes_name_file_and_key(old, new, expected):
    assert old in GOOD
    message = _error(GOOD.replace(old, new, 1))
    assert expected in message, message


def test_invalid_toml_names_file_and_line():
    message = _error("[swarm\nsize = 3")
    assert "not valid TOML" in message and "line 1" in message


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="cannot read scenario file"):
        load_scenario(tmp_path / "nope.toml")


def test_cli_prints_one_line_and_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("cruise_speed_m_s = 2.0", "cruise_speed_m_s = -1.0"))
    assert main(["sim", str(bad), "--fast"]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert f"{bad}: swarm.cruise_speed_m_s" in err


@pytest.mark.parametrize(
    ("assignment", "expected"),
    [
        ("swarm.max_speed_m_s=1", "--set: swarm.max_speed_m_s: must be >= swarm.cruise_speed_m_s"),
        ("swarm.max_sped_m_s=3", "--set: swarm.max_sped_m_s: unknown key (allowed here: size,"),
        ("method.name=fast", "--set: method.name: Invalid enum value 'fast' (allowed: 'brake',"),
        ("swarm.size", "--set 'swarm.size': expected KEY=VALUE"),
    ],
)
def test_cli_set_mistakes_are_one_line_naming_the_key(tmp_path, capsys, assignment, expected):
    good = tmp_path / "good.toml"
    good.write_text(GOOD)
    assert main(["sim", str(good), "--fast", "--set", assignment]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0
    assert expected in err


def test_cli_process_has_no_traceback(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(GOOD.replace("size = 3", "size = 3\ncolour = 'red'"))
    proc = subprocess.run(
        [sys.executable, "-m", "flightsw", "sim", str(bad), "--fast"],
        capture_output=True, text=True, cwd=Path(__file__).parents[2], timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert "swarm.colour: unknown key" in proc.stderr
