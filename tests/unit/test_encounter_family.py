"""One encounter family for every sweep: the shipped files load, the draws are a pure
function of the family, each encounter keeps to the family's ranges, and a mistake in a
family file names the file and the key."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from flightsw.errors import ConfigError
from sitl.encounters import EncounterFamily, draw_encounters, load_family
from tests.conftest import SCENARIOS

FAMILIES = SCENARIOS.parent / "families"


@pytest.mark.parametrize("name", ["variants", "multi_obstacle", "perception"])
def test_the_shipped_families_load_and_draw(name):
    family = load_family(FAMILIES / f"{name}.toml")
    assert family.base == str((SCENARIOS / "paper_v3.toml").resolve())
    assert len(draw_encounters(family, 3)) == 3


def test_the_same_family_draws_the_same_encounters_and_another_seed_others():
    family = load_family(FAMILIES / "multi_obstacle.toml")

    def encoded(f):
        return [msgspec.json.encode(s) for s, _ in draw_encounters(f, 12)]

    assert encoded(family) == encoded(family)
    other = encoded(msgspec.structs.replace(family, seed=family.seed + 1))
    assert all(a != b for a, b in zip(encoded(family), other, strict=True))


def test_each_encounter_keeps_to_the_family():
    family = msgspec.structs.replace(
        load_family(FAMILIES / "multi_obstacle.toml"),
        radius_m=[2.0, 4.0], speed_m_s=[1.0, 2.5], offset_m=[-3.0, 5.0], obstacles=[2, 3],
    )  # fmt: skip
    for i, (s, draw) in enumerate(draw_encounters(family, 30)):
        assert s.swarm.size == family.sizes[i % len(family.sizes)] == draw["drones"]
        assert s.method.seed == i + 1 and s.name == f"variant_{i:03d}"
        assert s.mission.goal_ne_m[1] - s.mission.start_ne_m[1] == family.route_m
        assert 2 <= len(s.obstacles) <= 3 and draw["obstacles"] == len(s.obstacles)
        for o, d in zip(s.obstacles, [draw, *draw["more_obstacles"]], strict=True):
            assert 2.0 <= o.radius_m <= 4.0 and 1.0 <= math.hypot(*o.velocity_ne_m_s) <= 2.5
            assert -3.0 <= d["offset_m"] <= 5.0
        # The first obstacle is offset_m to the right of the route when the reference gets
        # 55 % along it; it starts at least min_start_gap_m from every drone.
        cruise, accel = s.swarm.cruise_speed_m_s, s.swarm.max_accel_m_s2
        t_meet = 2.5 + cruise / (2.0 * accel) + 0.55 * family.route_m / cruise
        first = s.obstacles[0]
        north = first.start_ne_m[0] + first.velocity_ne_m_s[0] * t_meet
        east = first.start_ne_m[1] + first.velocity_ne_m_s[1] * t_meet
        assert north == pytest.approx(-draw["offset_m"]) and east == pytest.approx(77.0)
        assert s.mission.time_limit_s == pytest.approx(family.route_m / cruise + 150.0)


def test_the_perception_family_starts_every_obstacle_beyond_the_sensor_range():
    family = load_family(FAMILIES / "perception.toml")
    for s, _ in draw_encounters(family, 20):
        start = np.asarray(s.obstacles[0].start_ne_m)
        assert np.linalg.norm(start) - s.obstacles[0].radius_m > s.sensor.range_m


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('colour = "red"', "colour: unknown key (allowed here: name, base, route_m"),
        ("radius_m = [6.0, 1.0]", "radius_m: must be [low, high] with low <= high"),
        ("meet_fraction = [0.5, 1.5]", "meet_fraction: must lie strictly between 0 and 1"),
        ("sizes = [0]", "sizes[0]: expected `int` >= 1"),
        ('base = "nowhere.toml"', "base: no scenario file at"),
        ("route_m = [", "not valid TOML"),
    ],
)
def test_a_mistake_in_a_family_file_names_the_file_and_the_key(tmp_path, text, message):
    path = tmp_path / "family.toml"
    base = SCENARIOS / "paper_v3.toml"
    path.write_text(f'base = "{base}"\n{text}\n' if "base" not in text else text + "\n")
    with pytest.raises(ConfigError) as err:
        load_family(path)
    assert str(err.value).startswith(f"{path}: ") and message in str(err.value)


def test_the_code_defaults_are_the_variants_file():
    shipped = load_family(FAMILIES / "variants.toml")
    assert msgspec.structs.replace(shipped, base=EncounterFamily().base) == EncounterFamily()


def test_the_table_tools_fly_seed_n_as_the_family_encounter_n_minus_1():
    import argparse

    from tools.sweep import flown_cases

    parser = argparse.ArgumentParser()
    path = FAMILIES / "multi_obstacle.toml"
    case = flown_cases(load_family(path), [5], [1, 2, 3], parser)
    family = msgspec.structs.replace(load_family(path), sizes=[5])
    third = draw_encounters(family, 3)[2][0]
    assert msgspec.json.encode(case(5, 3)) == msgspec.json.encode(third)
    assert case(5, 3).swarm.size == 5 and case(5, 3).method.seed == 3
    assert flown_cases(None, [8], [1], parser)(8, 1).name == "paper_v8"
    with pytest.raises(SystemExit):
        flown_cases(None, [5], [1], parser)  # no paper scenario of 5 drones


def _closest_surfaces_m(s, route_s: float) -> float:
    t = np.arange(0.0, route_s, 0.1)[:, None]
    obs = s.obstacles
    worst = math.inf
    for i, a in enumerate(obs):
        for b in obs[i + 1 :]:
            pa = np.asarray(a.start_ne_m) + t * np.asarray(a.velocity_ne_m_s)
            pb = np.asarray(b.start_ne_m) + t * np.asarray(b.velocity_ne_m_s)
            gap = np.linalg.norm(pa - pb, axis=1) - a.radius_m - b.radius_m
            worst = min(worst, float(gap.min()))
    return worst


def test_solid_obstacles_of_a_family_never_pass_through_one_another():
    family = msgspec.structs.replace(load_family(FAMILIES / "multi_obstacle.toml"), sizes=[3])
    route_s = family.route_m / 2.0 + 10.0  # at cruise, and 10 s
    loose = msgspec.structs.replace(family, min_obstacle_gap_m=None)
    assert any(_closest_surfaces_m(s, route_s) < 0.0 for s, _ in draw_encounters(loose, 20))
    for s, _ in draw_encounters(msgspec.structs.replace(family, min_obstacle_gap_m=2.0), 20):
        assert _closest_surfaces_m(s, route_s) >= 2.0 - 1e-9
