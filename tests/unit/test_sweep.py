"""The comparison tools' shared sweep: a stored flight is never flown again, a torn store
line is ignored, and the costs are taken against the no-obstacle twin."""

from __future__ import annotations

import json

import msgspec
import pytest

from flightsw.scenario_file import load_scenario
from tests.conftest import SCENARIOS
from tools import sweep


def unflyable(name: str):
    """A scenario that cannot be flown (no vehicles' worth of time): flying it fails, so a
    flight the store holds must not be flown."""
    base = load_scenario(SCENARIOS / "demo_v3.toml")
    return msgspec.structs.replace(base, name=name, obstacles="not a list")


def test_stored_flights_are_not_flown_again_and_a_torn_line_is_ignored(tmp_path):
    store = tmp_path / "flights.jsonl"
    done = {"mission_time_s": 100.0}
    a = unflyable("a")
    line = json.dumps({"key": sweep.store_key("a", a), "metrics": done})
    store.write_text(line + "\n" + '{"key": "b", "met')
    assert sweep.load_store(store) == {sweep.store_key("a", a): done}
    assert sweep.fly_keyed({"a": a}, workers=0, store=store) == {"a": done}
    with pytest.raises(Exception):  # noqa: B017 - any failure: the missing one is flown
        sweep.fly_keyed({"a": a, "c": unflyable("c")}, workers=0, store=store)


def test_a_changed_scenario_under_the_same_key_is_flown_again(tmp_path):
    """The key names the case; a --set (here: another name) makes it another flight."""
    store = tmp_path / "flights.jsonl"
    a = unflyable("a")
    store.write_text(json.dumps({"key": sweep.store_key("a", a), "metrics": {}}) + "\n")
    changed = unflyable("a, bolder")
    assert sweep.store_key("a", changed) != sweep.store_key("a", a)
    with pytest.raises(Exception):  # noqa: B017 - flown, not taken from the store
        sweep.fly_keyed({"a": changed}, workers=0, store=store)


def test_costs_against_the_no_obstacle_twin():
    free = {"mission_time_s": 100.0, "path_length_m": [100.0, 100.0], "energy_j": [10.0, 10.0]}
    flown = {
        "mission_time_s": 104.0, "path_length_m": [103.0, 101.0], "energy_j": [11.0, 10.0],
        "peak_speed_m_s": 2.5, "time_above_cruise_s": [4.0, 2.0],
    }  # fmt: skip
    c = sweep.costs(flown, free)
    assert c["ratio"] == pytest.approx(1.04) and c["time_lost_s"] == pytest.approx(4.0)
    assert c["extra_path_m"] == pytest.approx(2.0) and c["extra_path_max_m"] == pytest.approx(3.0)
    assert c["extra_path_pct"] == pytest.approx(2.0)
    assert c["energy_ratio"] == pytest.approx(1.05)
    assert c["time_above_cruise_s"] == pytest.approx(3.0)


def test_spread_reports_mean_percentiles_and_the_worst_of_the_known_values():
    s = sweep.spread([1.0, None, 3.0, 2.0])
    assert s["n"] == 3 and s["mean"] == pytest.approx(2.0) and s["worst"] == 3.0
    assert sweep.spread([1.0, 3.0], worst="min")["worst"] == 1.0
    assert sweep.spread([None])["mean"] is None


def test_variants_tell_an_obstacle_seen_too_late_from_one_the_method_let_through():
    from sitl.encounters import draw_encounters, load_family
    from tools import variants

    scenario = draw_encounters(load_family(variants.FAMILY), 1)[0][0]
    reaction = variants.reaction_s(scenario)
    assert reaction == pytest.approx((2 * 2.0 / 2.0) ** 0.5)  # 2 m at 2 m/s²

    def run(seen, breach):
        return {"first_detection_s": seen, "first_obstacle_violation_s": breach}

    assert not variants.seen_late(run(30.0, None), reaction)  # never breached
    assert not variants.seen_late(run(30.0, 30.0 + reaction + 0.1), reaction)
    assert variants.seen_late(run(30.0, 30.0 + reaction - 0.1), reaction)
    assert variants.seen_late(run(30.0, 29.9), reaction)  # breached before it was seen
    assert variants.seen_late(run(None, 29.9), reaction)

    # Several obstacles: each breach against the first detection of the obstacle breached.
    def several(seen, breached):
        return {
            "first_detection_s": min(s for s in seen if s is not None),
            "first_obstacle_violation_s": min((b for b in breached if b is not None), default=None),
            "first_detection_by_obstacle_s": seen, "first_violation_by_obstacle_s": breached,
        }  # fmt: skip

    # A hidden obstacle first seen just before it is breached, long after the first one.
    assert variants.seen_late(several([10.0, 37.0], [None, 37.5]), reaction)
    assert not variants.seen_late(several([10.0, 30.0], [None, 37.5]), reaction)
    assert variants.seen_late(several([10.0, None], [None, 37.5]), reaction)
