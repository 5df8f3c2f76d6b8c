"""The whole stack as a user runs it: the mock PX4 autopilot, the world and one
``flightsw agent`` process per drone, talking MAVLink (MAVSDK) and Zenoh on loopback."""

from __future__ import annotations

import json
import os
import random
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from flightsw.errors import EXIT_RUNTIME_FAILURE
from flightsw.flightlog import read_flight_log
from flightsw.keys import detection_key, plan_key, state_key
from flightsw.overrides import apply_overrides
from flightsw.scenario_file import load_scenario
from sitl.fastsim import run_fast
from sitl.launcher import StackOptions, run_stack
from sitl.log_metrics import agent_metrics, leader_switches
from tests.conftest import ROOT, SCENARIOS
from tests.integration.conftest import free_tcp_block, free_udp_block

pytestmark = pytest.mark.slow

GOLDEN_LOG = ROOT / "tests" / "data" / "golden_demo_v3_agent1.mcap"
"""An agent's log of an earlier demo_v3 flight."""

EXPECTED_CHANNELS = {
    "/flightsw/header",
    "/flightsw/step/inputs",
    "/flightsw/step/outputs",
    "/flightsw/diagnostics",
    "/flightsw/events",
}


def stack_options(scenario, out: Path, **extra) -> StackOptions:
    return StackOptions.on_free_ports(scenario, out, **extra)


IMPOSTOR = json.dumps(
    {"type": "state", "v": 1, "sender_id": 99, "t_s": 1.0, "pos_ned_m": [0, 0, 0],
     "vel_ned_m_s": [0, 0, 0], "phase": "cruise", "slot": 0, "ready": True}
).encode()  # fmt: skip


class GarbagePublisher(threading.Thread):
    """Puts hostile payloads on the swarm's keys while the stack flies."""

    def __init__(self, swarm: str, n: int, zenoh_port: int) -> None:
        super().__init__(daemon=True)
        from flightsw.zenoh_config import open_session

        self.session = open_session(
            participant=n + 4, swarm_size=n, base_port=zenoh_port, config_file=None
        )
        self.keys = [f(swarm, i) for i in range(1, n + 1) for f in (state_key, detection_key,
                                                                     plan_key)]  # fmt: skip
        self.stop = threading.Event()
        self.sent = 0

    def run(self) -> None:
        rng = random.Random(7)
        payloads = [
            b"\x00\xff garbage",
            b"{}",
            b'{"type": "state", "v": 1}',
            b'{"type":"state","v":1,"sender_id":1,"t_s":NaN}',
            b"[" * 5000,
            b"x" * 200_000,
            IMPOSTOR,
        ]
        while not self.stop.is_set():
            key = rng.choice(self.keys)
            self.session.put(key, rng.choice(payloads))
            self.sent += 1
            self.stop.wait(0.05)
        self.session.close()


def _channels(path: Path) -> list[str]:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return [c.topic for c in summary.channels.values()]


def _flight_logs(out: Path) -> dict[int, Path]:
    logs = {}
    for path in sorted((out / "agents").glob("agent*.mcap")):
        logs[int(path.name[5:].split("-")[0])] = path
    return logs


def _fly_completed(scenario, tmp_path: Path) -> tuple[StackOptions, dict]:
    """Fly ``scenario`` on the full stack; it must complete without a collision."""
    options = stack_options(scenario, tmp_path / "run")
    result = run_stack(options)
    m = result.metrics
    assert m is not None, result.failure
    assert result.ok, (result.failure, result.exit_codes)
    assert m["completed"] and m["collisions"] == 0
    return options, m


def test_demo_v3_full_stack_flies_like_the_fast_simulator_and_logs(tmp_path):
    scenario = load_scenario(SCENARIOS / "demo_v3.toml")
    options = stack_options(scenario, tmp_path / "run")
    # The run directory is reused: an earlier flight's log is there, and stays out of this
    # flight's result (its plan proposals used to be merged in).
    (options.out_dir / "agents").mkdir(parents=True)
    earlier = options.out_dir / "agents" / "agent1-20200101T000000.mcap"
    shutil.copy(GOLDEN_LOG, earlier)
    garbage = GarbagePublisher(scenario.name, 3, options.zenoh_port)
    garbage.start()
    try:
        result = run_stack(options)
    finally:
        garbage.stop.set()
        garbage.join(5)
    m = result.metrics
    assert m is not None, result.failure
    assert result.ok, (result.failure, result.exit_codes)
    assert m["completed"] and m["collisions"] == 0
    assert m["min_separation_m"] >= scenario.swarm.min_separation_m
    # The same mission as the fast simulator flies it (same scenario and seed).
    fast = run_fast(scenario).metrics
    assert m["leader_changes"] == fast.leader_changes
    assert abs(m["mission_time_s"] - fast.mission_time_s) <= 0.1 * fast.mission_time_s
    assert garbage.sent > 100
    # The autopilots fly at the swarm's limits (MPC_XY_VEL_MAX set by the agents).
    vel = np.load(options.out_dir / "series.npz")["vel_ned_m_s"]
    assert np.hypot(vel[..., 0], vel[..., 1]).max() <= 1.1 * scenario.swarm.max_speed_m_s
    logs = _flight_logs(options.out_dir)
    assert sorted(logs) == [1, 2, 3] and earlier not in logs.values() and earlier.exists()
    this_flight = agent_metrics(read_flight_log(p) for p in logs.values())
    assert sorted(m["plan_latency_ms"]) == sorted(this_flight["plan_latency_ms"])
    dropped_total = 0
    for vid, path in logs.items():
        flight = read_flight_log(path)
        assert not flight.truncated
        assert set(_channels(path)) >= EXPECTED_CHANNELS
        assert flight.header.vehicle_id == vid
        assert len(flight.ticks) > 20 * 40  # at 20 Hz for at least 40 s
        dropped_total += sum(
            v for e in flight.events if e.kind == "bus" for k, v in e.fields.items()
        )
    assert dropped_total > 0  # the garbage was seen, counted and dropped


def test_killed_agent_holds_and_the_others_reform_clear_of_it(tmp_path):
    scenario = load_scenario(SCENARIOS / "demo_v3.toml").without_obstacles()
    options = stack_options(scenario, tmp_path / "run", kill_agent_at_s=(1, 15.0))
    result = run_stack(options)
    m = result.metrics
    assert m is not None, result.failure
    assert m["collisions"] == 0
    assert m["min_separation_m"] >= scenario.swarm.min_separation_m
    assert m["min_separation_to_lost_m"] >= scenario.swarm.min_separation_m  # kept clear of it
    assert result.exit_codes["agent1"] == -signal.SIGKILL
    assert result.exit_codes["agent2"] == 0 and result.exit_codes["agent3"] == 0
    # It holds because its agent set PX4's offboard-loss action to Hold before take-off (at
    # PX4's default it would have flown Return through the swarm).
    assert "COM_OBL_RC_ACT = 5: hold" in (options.out_dir / "logs" / "agent1.log").read_text()
    mock_log = (options.out_dir / "logs" / "mock.log").read_text()
    assert "no offboard signal, switching to Hold" in mock_log
    # The others noticed within about a second and flew on without it.
    flight = read_flight_log(_flight_logs(options.out_dir)[2])
    lost = [e for e in flight.events if e.kind == "peer_lost"]
    assert lost, "agent 2 never saw agent 1 leave"
    # The killed agent's flight log is readable up to its last flush.
    killed = read_flight_log(_flight_logs(options.out_dir)[1])
    assert killed.truncated or killed.ticks
    t_last = killed.ticks[-1][0].t_s
    assert 13.0 <= t_last <= 15.5
    leaders = {
        d.leader_id
        for (inputs, _), d in zip(flight.ticks, flight.diagnostics, strict=True)
        if inputs.t_s > t_last + 5.0
    }
    assert leaders and 1 not in leaders  # the apex is held by a live vehicle


def test_agent_without_autopilot_exits_with_a_clear_message(tmp_path):
    port = free_udp_block(1)
    t0 = time.monotonic()
    proc = subprocess.run(
        [sys.executable, "-m", "flightsw", "agent", "--id", "1",
         "--config", str(SCENARIOS / "demo_v3.toml"), "--connect", f"udpin://0.0.0.0:{port}",
         "--connect-timeout", "3", "--log-dir", str(tmp_path),
         "--zenoh-port", str(free_tcp_block(8))],
        cwd=ROOT, capture_output=True, text=True, timeout=60,
        env=dict(os.environ, PYTHONUNBUFFERED="1"),
    )  # fmt: skip
    elapsed = time.monotonic() - t0
    assert proc.returncode == EXIT_RUNTIME_FAILURE  # not a usage error (2)
    assert (
        "flightsw agent: failed: no autopilot with system id 1 answered on "
        f"udpin://0.0.0.0:{port} within 3 s"
    ) in proc.stderr
    assert "Traceback" not in proc.stderr
    assert elapsed < 20.0
    assert np.isfinite(elapsed)


def test_demo_v3_with_the_obstacle_on_adsb_only_flies_clear_of_it(tmp_path):
    """No emulated sensor: the obstacle broadcasts ADS-B, each mock vehicle forwards it as
    ADSB_VEHICLE, and the agents track it through MAVSDK's transponder plugin."""
    scenario = apply_overrides(load_scenario(SCENARIOS / "demo_v3.toml"), ["sensor.source=adsb"])
    options, m = _fly_completed(scenario, tmp_path)
    assert m["messages_sent"] == 0  # the world sent no sensor return
    assert m["threat_s"] is not None  # the ADS-B track raised the threat
    assert m["plan_epochs"] >= 1 and m["highest_disturbance_s"] is not None  # and was avoided
    assert m["min_obstacle_clearance_m"] >= scenario.swarm.min_separation_m
    assert "ADS-B traffic: 1 obstacle" in (options.out_dir / "logs" / "mock.log").read_text()


@pytest.mark.skipif(
    os.environ.get("FLIGHTSW_STACK_HANDOVER") != "1",
    reason="set FLIGHTSW_STACK_HANDOVER=1 to run: the full stack hands the apex over in about "
    "16 of 17 flights (a near-tie of the planner's scores, docs/reformation.md), too few for "
    "a test that must not fail by chance",
)
def test_handover_echelon_v3_the_apex_that_has_to_wait_hands_over_on_the_full_stack(tmp_path):
    """The hand-over scenario on the full stack: the apex waits for the crossing obstacle
    while its wings go on, and one of them takes the apex. Every agent sees the change within
    0.5 s of the others and UAV1 flies a wing slot to the goal, with no collision."""
    scenario = load_scenario(SCENARIOS / "handover_echelon_v3.toml")
    options, m = _fly_completed(scenario, tmp_path)
    assert m["min_separation_m"] >= scenario.swarm.min_separation_m
    flights = {vid: read_flight_log(p) for vid, p in _flight_logs(options.out_dir).items()}
    assert sorted(flights) == [1, 2, 3]
    switches = {vid: leader_switches(f) for vid, f in flights.items()}
    new_leaders = {vid: [leader for _, leader in sw] for vid, sw in switches.items()}
    assert m["leader_changes"] == 1, new_leaders
    new_leader = new_leaders[1][0]
    assert new_leader in (2, 3) and all(ls == [new_leader] for ls in new_leaders.values())
    seen_s = [sw[0][0] for sw in switches.values()]
    assert max(seen_s) - min(seen_s) <= 0.5
    assert flights[1].diagnostics[-1].slot != 0  # UAV1 ends in a wing slot
    assert flights[new_leader].diagnostics[-1].slot == 0
