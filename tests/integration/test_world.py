"""``flightsw world`` as a real process on loopback Zenoh.

The test plays the mock autopilot (ground truth), the agents (their states) and the ground
station (the start command): the world must send sensor returns to the vehicle near the
obstacle only, report its progress, and write the fast simulator's result when the swarm
reaches its goal or when it is terminated.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
from pathlib import Path

import numpy as np
import pytest
import zenoh

from flightsw.core.agent import Mission
from flightsw.core.messages import StateMsg
from flightsw.keys import sensor_key, state_key, truth_key, world_key
from flightsw.peer_bus import GroundStation
from flightsw.scenario_file import parse_scenario
from flightsw.wire import decode_peer, encode
from flightsw.zenoh_config import Participants
from sitl.mock_autopilot.truth import TRUTH_SCHEMA_VERSION, TruthMsg, encode_truth
from sitl.world import WorldModel, WorldStatusMsg, WorldWatcher, decode_world_status
from tests.conftest import ROOT
from tests.integration.conftest import free_tcp_block
from tests.integration.zenoh_support import open_session, poll  # noqa: F401

SCENARIO = """
name = "worldtest"
[swarm]
size = 2
formation = "line"
spacing_m = 8.0
[mission]
origin_lla = [47.397742, 8.545594, 488.0]
start_ne_m = [0.0, 0.0]
goal_ne_m = [0.0, 20.0]
time_limit_s = 60.0
[sensor]
range_m = 25.0
rate_hz = 10.0
[[obstacles]]
start_ne_m = [30.0, 10.0]
radius_m = 2.0
"""
NEAR_OBSTACLE = [(30.0, 0.0), (-100.0, 0.0)]  # vehicle 1 is 10 m from the obstacle


class FakeSwarm:
    """Ground truth and agent states of two vehicles at 25 Hz, from one test session."""

    def __init__(self, session: zenoh.Session, swarm: str) -> None:
        self.session = session
        self.swarm = swarm
        self.positions_ne_m = list(NEAR_OBSTACLE)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self.t_s = 0.0
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(0.04):  # the publishing rate
            self.t_s += 0.04
            for i, (n, e) in enumerate(list(self.positions_ne_m), start=1):
                truth = TruthMsg(TRUTH_SCHEMA_VERSION, i, self.t_s, (n, e, -10.0), (0, 0, 0))
                self.session.put(truth_key(self.swarm, i), encode_truth(truth))
                state = StateMsg(
                    sender_id=i, t_s=self.t_s, pos_ned_m=(n, e, -10.0), vel_ned_m_s=(0, 0, 0),
                    phase="cruise", slot=i - 1, ready=True,
                )  # fmt: skip
                self.session.put(state_key(self.swarm, i), encode(state))

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2)


class Collector:
    """Everything the world publishes: sensor returns per key, and its status."""

    def __init__(self, session: zenoh.Session, swarm: str) -> None:
        self._lock = threading.Lock()
        self.detections: dict[str, list] = {}
        self.status: list[WorldStatusMsg] = []
        self._subs = [
            session.declare_subscriber(sensor_key(swarm, "*"), self._on_sensor),
            session.declare_subscriber(world_key(swarm), self._on_status),
        ]

    def _on_sensor(self, sample) -> None:
        with self._lock:
            key = str(sample.key_expr)
            self.detections.setdefault(key, []).append(decode_peer(sample.payload.to_bytes()))

    def _on_status(self, sample) -> None:
        msg = decode_world_status(sample.payload.to_bytes())
        with self._lock:
            self.status.append(msg)

    def last_status(self) -> WorldStatusMsg | None:
        with self._lock:
            return self.status[-1] if self.status else None

    def detections_of(self, vehicle_id: int) -> list:
        with self._lock:
            return list(self.detections.get(sensor_key("worldtest", vehicle_id), []))


@pytest.fixture
def world_run(tmp_path: Path, open_session):  # noqa: F811
    """Start ``flightsw world`` and the fake swarm; everything is stopped at teardown."""
    scenario_path = tmp_path / "worldtest.toml"
    scenario_path.write_text(SCENARIO)
    base = free_tcp_block(len(Participants(2).all) + 1)
    session = open_session(Participants(2).autopilot, base, Participants(2).all)
    collector = Collector(session, "worldtest")
    ground = GroundStation(session, "worldtest")
    swarm = FakeSwarm(session, "worldtest")
    watcher = WorldWatcher(session, "worldtest")
    started: list[subprocess.Popen] = []

    def start(*extra: str) -> subprocess.Popen:
        proc = subprocess.Popen(
            [sys.executable, "-m", "flightsw", "world", str(scenario_path),
             "--zenoh-port", str(base), *extra],
            cwd=ROOT, env=dict(os.environ, PYTHONUNBUFFERED="1"),
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )  # fmt: skip
        started.append(proc)
        return proc

    yield start, swarm, collector, ground, watcher
    watcher.close()
    swarm.close()
    ground.close()
    for proc in started:
        if proc.poll() is None:
            proc.kill()
        proc.communicate(timeout=5)


def _running_past(collector: FakeSwarm, t_s: float) -> bool:
    """The collector has heard a started world status later than ``t_s`` (it may not have
    heard any yet: it subscribes independently of the watcher that saw the world ready)."""
    status = collector.last_status()
    return status is not None and status.started and status.t_s > t_s


def _wait_ready_and_start(watcher: WorldWatcher, ground: GroundStation) -> float:
    status = watcher.wait(lambda s: s.vehicles_seen == 2, timeout_s=15.0)
    assert status is not None and not status.started, watcher.latest()
    return ground.send("start").epoch_unix_s


def test_world_senses_for_the_right_vehicle_and_writes_the_result_on_completion(
    world_run, tmp_path
):
    start, swarm, collector, ground, watcher = world_run
    out_json = tmp_path / "result.json"
    proc = start("--json", str(out_json))
    _wait_ready_and_start(watcher, ground)
    poll(lambda: len(collector.detections_of(1)) >= 5, 5.0, "returns for vehicle 1")
    assert collector.detections_of(2) == []
    for det in collector.detections_of(1):
        assert det.sender_id == 1
        assert det.range_m == pytest.approx(10.0, abs=1.0)
        assert det.bearing_rad == pytest.approx(math.pi / 2, abs=0.05)  # due east
    poll(
        lambda: _running_past(collector, 0.3),
        5.0,
        "a running status",
    )
    status = collector.last_status()
    assert status.leader_id == 1 and status.phases == ("cruise", "cruise")
    assert status.min_separation_m == pytest.approx(math.dist(*NEAR_OBSTACLE), abs=0.01)

    scenario = parse_scenario(SCENARIO)
    mission = Mission.from_scenario(scenario)
    goal_slots = mission.tshape(np.array([0.0, 20.0])).slots_ne_m()[:2]
    swarm.positions_ne_m = [(float(n), float(e)) for n, e in goal_slots]
    output, _ = proc.communicate(timeout=15)
    assert proc.returncode == 0, output.decode(errors="replace")
    result = json.loads(out_json.read_text())
    assert result["completed"] is True
    assert result["drones"] == 2 and result["obstacles"] == 1
    assert 0.3 < result["mission_time_s"] < 10.0
    assert result["obstacle_events"][0]["seen_by"] == [1]
    assert result["first_detection_s"] < 0.2
    assert result["messages_sent"] >= 5


def test_world_writes_what_it_has_when_terminated(world_run, tmp_path):
    start, _, collector, ground, watcher = world_run
    out_dir = tmp_path / "out"
    proc = start("--out", str(out_dir))
    _wait_ready_and_start(watcher, ground)
    poll(
        lambda: _running_past(collector, 0.5),
        5.0,
        "half a second of mission",
    )
    proc.send_signal(signal.SIGTERM)
    output, _ = proc.communicate(timeout=15)
    assert proc.returncode == 0, output.decode(errors="replace")
    result = json.loads((out_dir / "result.json").read_text())
    assert result["completed"] is False and result["mission_time_s"] is None
    assert result["sim_time_s"] > 0.5
    series = np.load(out_dir / "series.npz")
    assert series["pos_ned_m"].shape[1:] == (2, 3) and len(series["t_s"]) > 5
    assert (out_dir / "trajectories.png").stat().st_size > 0
    poll(lambda: (s := collector.last_status()) is not None and s.done, 3.0, "the final status")


def test_a_world_that_never_started_still_has_a_result():
    result = WorldModel(parse_scenario(SCENARIO)).result(wall_s=1.0)
    assert result.metrics.completed is False and result.metrics.sim_time_s == 0.0
    assert result.series.pos_ned_m.shape == (0, 2, 3)
