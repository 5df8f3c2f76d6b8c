"""Replay: a fast-sim agent log replays identical through ``step``; a changed parameter shows
as a divergence at the tick it first matters; a what-if writes a log and a summary."""

from __future__ import annotations

import math

import msgspec
import numpy as np
import pytest

from flightsw.cli import main
from flightsw.core.agent import Setpoint
from flightsw.errors import ConfigError, UsageError
from flightsw.flightlog import read_flight_log
from flightsw.overrides import apply_overrides
from flightsw.replay import REPLAY_REL_TOL, first_difference, replay
from flightsw.scenario_file import load_scenario
from sitl.fastsim import FastSimOptions, run_fast
from tests.conftest import SCENARIOS


@pytest.fixture(scope="module")
def log_dir(tmp_path_factory):
    """demo_v3 in the fast simulator up to just past the plan (17 s), one log per agent."""
    scenario = load_scenario(SCENARIOS / "demo_v3.toml")
    mission = msgspec.structs.replace(scenario.mission, time_limit_s=17.0)
    path = tmp_path_factory.mktemp("logs")
    run_fast(msgspec.structs.replace(scenario, mission=mission), FastSimOptions(log_dir=path))
    return path


def test_fast_sim_logs_replay_identical(log_dir, capsys):
    for vehicle in (1, 2, 3):
        log = read_flight_log(log_dir / f"vehicle{vehicle}.mcap")
        result = replay(log)
        assert result.identical, result.describe()
        assert result.ticks_compared == len(log.ticks) == 341
    assert main(["replay", str(log_dir / "vehicle3.mcap")]) == 0
    out = capsys.readouterr().out
    assert out.startswith("identical: 341 ticks (replay ") and "for 17.00 s of flight)" in out


def test_a_changed_altitude_diverges_at_the_first_tick(log_dir):
    log = read_flight_log(log_dir / "vehicle1.mcap")
    scenario = apply_overrides(log.header.scenario, ["mission.altitude_m=12"])
    d = replay(log, scenario).divergence
    assert d is not None and (d.tick, d.t_s) == (0, 0.0)
    assert (d.difference.path, d.difference.logged, d.difference.replayed) == (
        "setpoint.pos_ned_m[2]", -10.0, -12.0,
    )  # fmt: skip


def test_a_larger_separation_diverges_when_the_first_threat_is_assessed(log_dir, capsys):
    """min_separation_m enters the danger zone's radius: the first tick with a threat."""
    path = log_dir / "vehicle1.mcap"
    log = read_flight_log(path)
    first_threat = next(k for k, d in enumerate(log.diagnostics) if d.threat is not None)
    assert first_threat > 100  # the obstacle is seen well after departure
    scenario = apply_overrides(log.header.scenario, ["swarm.min_separation_m=3"])
    d = replay(log, scenario).divergence
    assert d is not None and d.tick == first_threat
    assert d.difference.path == "diagnostics.threat.danger_radius_m"
    assert d.difference.replayed == pytest.approx(d.difference.logged + 1.0)

    out_log = log_dir / "whatif.mcap"
    rc = main(["replay", str(path), "--set", "swarm.min_separation_m=3", "--out", str(out_log)])
    assert rc == 0  # a what-if is not a failure
    text = capsys.readouterr().out
    assert "what-if: swarm.min_separation_m=3 over 341 ticks" in text
    assert f"at tick {first_threat} (t_s = {log.ticks[first_threat][0].t_s!r})" in text
    for row in ("phases", "leader changes", "plans adopted", "min distance to peers",
                "setpoint difference"):  # fmt: skip
        assert row in text
    new = read_flight_log(out_log)
    assert new.header.scenario.swarm.min_separation_m == 3.0
    assert len(new.ticks) == len(log.ticks) and new.tick_log_time_ns == log.tick_log_time_ns
    assert [e.kind for e in new.events] == ["what-if"]
    assert replay(new).identical  # the what-if log replays under its own scenario
    assert first_difference(new.ticks[5][0], log.ticks[5][0]) is None  # same inputs


def test_window_and_truncated_log(log_dir, tmp_path, capsys):
    path = log_dir / "vehicle2.mcap"
    log = read_flight_log(path)
    result = replay(log, t_from=5.0, t_to=10.0)
    assert result.identical and result.ticks_compared == 101
    assert result.flight_s == pytest.approx(5.0)
    # a divergence outside the window is not reported; inside it is
    scenario = apply_overrides(log.header.scenario, ["mission.altitude_m=12"])
    assert replay(log, scenario, t_from=5.0).divergence.tick == 100

    data = path.read_bytes()
    torn = tmp_path / "torn.mcap"
    torn.write_bytes(data[: len(data) * 2 // 3])
    assert main(["replay", str(torn)]) == 0
    out = capsys.readouterr().out
    assert "not closed (truncated)" in out and "identical:" in out


def test_overrides_are_validated_like_scenario_files(log_dir):
    scenario = read_flight_log(log_dir / "vehicle1.mcap").header.scenario
    changed = apply_overrides(
        scenario, ["method.lambda=0.5", "obstacles[0].radius_m=4", "method.name=unique"]
    )
    assert changed.method.lambda_ == 0.5 and changed.method.name == "unique"
    assert changed.obstacles[0].radius_m == 4.0
    with pytest.raises(ConfigError, match=r"--set: swarm\.min_sep: unknown key"):
        apply_overrides(scenario, ["swarm.min_sep=3"])
    with pytest.raises(ConfigError, match=r"--set: method\.lambda: expected `float` >= 0"):
        apply_overrides(scenario, ["method.lambda=-1"])
    with pytest.raises(ConfigError, match=r"swarm\.spacing_m"):
        apply_overrides(scenario, ["swarm.min_separation_m=9"])  # above the spacing
    with pytest.raises(UsageError, match="KEY=VALUE"):
        apply_overrides(scenario, ["swarm.size"])
    with pytest.raises(UsageError, match="no such list element"):
        apply_overrides(scenario, ["obstacles[3].radius_m=1"])
    assert main(["replay", str(log_dir / "vehicle1.mcap"), "--set", "swarm.min_sep=3"]) == 2


def test_first_difference_names_the_path():
    a = Setpoint(np.array([1.0, math.nan, 3.0]), np.zeros(3), 0.5)
    assert first_difference(a, Setpoint(a.pos_ned_m.copy(), np.zeros(3), 0.5)) is None
    d = first_difference(a, Setpoint(np.array([1.0, math.nan, 3.5]), np.zeros(3), 0.5))
    assert (d.path, d.logged, d.replayed) == ("pos_ned_m[2]", 3.0, 3.5)
    d = first_difference({"x": (1, 2.0)}, {"x": (1, 2.5)})
    assert d.path == "['x'][1]"
    assert first_difference((1, 2), (1, 2, 3)).path == ".len()"
    assert first_difference(None, a).path == ""


def test_changed_code_is_reported_at_the_first_divergent_tick(log_dir, monkeypatch, capsys):
    """``step`` changed so that its plan proposals score differently: the replay stops at
    the first tick that carries a plan and names the field."""
    import flightsw.replay as replay_module

    real_step = replay_module.step

    def changed_step(state, inputs):
        state, out = real_step(state, inputs)
        plans = tuple(msgspec.structs.replace(p, score=p.score + 1.0) for p in out.plans)
        return state, msgspec.structs.replace(out, plans=plans)

    path = log_dir / "vehicle1.mcap"
    log = read_flight_log(path)
    first_plan = next(k for k, (_, out) in enumerate(log.ticks) if out.plans)
    monkeypatch.setattr(replay_module, "step", changed_step)
    assert main(["replay", str(path)]) == 1
    out = capsys.readouterr().out
    t = log.ticks[first_plan][0].t_s
    assert out.startswith(f"divergence at tick {first_plan} (t_s = {t!r}): plans[0].score: ")


def test_a_replay_on_another_computer_may_differ_in_the_last_bits_only():
    """The last-bit differences of another CPU's SIMD kernels pass replay's comparison; a
    change of a micrometre on a metre does not, and the default comparison stays exact."""
    x = 15.059295012005444
    ulps = np.nextafter(np.nextafter(x, 0.0), 0.0)  # two ulps below
    a = Setpoint(np.array([x, -x, math.inf]), np.zeros(3), 0.5)
    b = Setpoint(np.array([ulps, -ulps, math.inf]), np.zeros(3), 0.5)
    assert first_difference(a, b, rel_tol=REPLAY_REL_TOL) is None
    assert first_difference({"d": x}, {"d": float(ulps)}, rel_tol=REPLAY_REL_TOL) is None
    assert first_difference(a, b).path == "pos_ned_m[0]"  # exact by default
    c = Setpoint(np.array([x * (1 + 1e-6), -x, math.inf]), np.zeros(3), 0.5)
    assert first_difference(a, c, rel_tol=REPLAY_REL_TOL).path == "pos_ned_m[0]"
    assert first_difference(1.0, 1.0 + 1e-6, rel_tol=REPLAY_REL_TOL) is not None
