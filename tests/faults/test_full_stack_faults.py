"""Faults on the full stack, in one flight to keep the suite short: every vehicle's MAVLink
link through a relay that drops 20 % of the datagrams each way and duplicates, reorders and
delays others; every Zenoh link between two agents through a relay adding 100 ± 50 ms; agent
3 cut off from the others for 8 s (a 2 | 1 partition), then healed; one agent that hangs
(SIGSTOP for 5 s, then SIGCONT); and later another vehicle's GNSS receiver failing. Both
sides of the partition see the other go within the lease and come back, and fly on in their
slots. The hung agent's vehicle takes PX4's offboard-loss action,
its peers mark it gone and fly on, and when it runs again it re-synchronises instead of
sending stale setpoints, and rejoins. The vehicle without GNSS dead-reckons for
``EKF2_NOAID_TOUT``, then descends (PX4's failsafe without a position); its agent sees the
autopilot take over, stops flying it and sending its state, and waits for the landing. The
swarm keeps its separation and every flight log is whole."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from flightsw.agent_runtime import AUTOPILOT_FAILSAFE_S, STALE_TELEMETRY_S
from flightsw.core.messages import StateMsg
from flightsw.flightlog import read_flight_log
from flightsw.log_files import newest_log_per_vehicle
from flightsw.scenario_file import load_scenario
from sitl.faults import LinkFaults, StreamFaults
from sitl.launcher import StackOptions, run_stack
from tests.conftest import SCENARIOS

pytestmark = pytest.mark.slow

COM_OF_LOSS_T_S = 1.0
"""PX4's default offboard-loss timeout, the mock's too (``sitl/mock_autopilot/params.py``)."""
FROZEN, AT_S, FOR_S = 2, 15.0, 5.0
NO_GNSS, GNSS_LOST_AT_S = 3, 28.0
CUT_OFF, CUT_AT_S, CUT_FOR_S = 3, 4.0, 8.0
ZENOH = StreamFaults(latency_s=0.05, jitter_s=0.1, seed=1)
LEASE_S = 1.0
EKF2_NOAID_TOUT_S = 5.0
"""PX4's default dead-reckoning time without GNSS, the mock's too."""
LOSSY = LinkFaults(drop=0.2, duplicate=0.05, reorder=0.05, jitter_s=0.02, seed=1)


def _log_times(mock_log: Path, vehicle: int, text: str) -> list[float]:
    """Wall-clock times (Unix s) of the mock log's lines from ``vehicle`` containing ``text``."""
    times = []
    for line in mock_log.read_text().splitlines():
        m = re.match(r"(\d{4}-\d\d-\d\d \d\d:\d\d:\d\d),(\d{3}) \w+ (\S+): (.*)", line)
        if m and m.group(3).endswith(f"vehicle.{vehicle}") and text in m.group(4):
            t = time.mktime(time.strptime(m.group(1), "%Y-%m-%d %H:%M:%S"))
            times.append(t + int(m.group(2)) / 1000.0)
    return times


def _peer_event_times(events, kind: str, peer: int = FROZEN, after: float = 0.0) -> list[float]:
    times = [e.log_time_ns / 1e9 for e in events if e.kind == kind and e.fields["peer"] == peer]
    return [t for t in times if t >= after]


def test_over_lossy_links_a_frozen_agent_resynchronises_and_a_vehicle_without_gnss_descends(
    tmp_path,
):
    scenario = load_scenario(SCENARIOS / "demo_v3.toml").without_obstacles()
    options = StackOptions.on_free_ports(
        scenario, tmp_path / "run", freeze_agent_at_s=(FROZEN, AT_S, FOR_S), mavlink_faults=LOSSY,
        gnss_loss_at_s=(NO_GNSS, GNSS_LOST_AT_S), zenoh_faults=ZENOH,
        zenoh_partition_at_s=(CUT_AT_S, CUT_FOR_S),
    )  # fmt: skip
    result = run_stack(options)
    m = result.metrics
    assert m is not None, result.failure
    assert result.ok, result.failure
    assert m["collisions"] == 0
    assert m["min_separation_m"] >= scenario.swarm.min_separation_m
    for vid, counters in result.link_counters.items():  # the faults were there, both ways
        for direction in ("to_agent", "to_autopilot"):
            c = counters[direction]
            assert c["dropped"] > 0.1 * c["passed"] and c["duplicated"] > 0, (vid, counters)
        assert counters["to_agent"]["reordered"] > 0, (vid, counters)
    faults = dict(result.faults)
    stopped, resumed = faults[f"agent{FROZEN} stopped"], faults[f"agent{FROZEN} resumed"]

    # PX4's failsafe: the vehicle holds within COM_OF_LOSS_T (+ 0.5 s) of its last setpoint.
    holds = _log_times(options.out_dir / "logs" / "mock.log", FROZEN, "no offboard signal")
    assert holds, "the frozen agent's vehicle never left offboard"
    assert 0.0 <= holds[0] - stopped <= COM_OF_LOSS_T_S + 0.5

    logs = newest_log_per_vehicle(options.out_dir / "agents")
    assert len(logs) == 3  # every flight log is there and readable
    flights = {vid: read_flight_log(path) for vid, path in enumerate(logs, start=1)}
    # When it runs again it re-synchronises, once, from about the time it stood still.
    resync = [e for e in flights[FROZEN].events if e.kind == "resynchronised"]
    assert len(resync) == 1
    assert FOR_S - 0.5 <= resync[0].fields["stalled_s"] <= FOR_S + 1.5
    assert resync[0].log_time_ns / 1e9 >= resumed - 0.5
    # Its peers mark it gone within the lease (1 s) and a second of slack, and it rejoins.
    for vid in (1, 3):
        events = flights[vid].events
        lost = _peer_event_times(events, "peer_lost", after=stopped)
        back = _peer_event_times(events, "peer_joined", after=stopped)
        assert lost and 0.0 <= lost[0] - stopped <= 2.5, (vid, lost, stopped)
        assert back and back[-1] >= resumed and back[-1] - resumed <= 5.0, (vid, back, resumed)

    # The vehicle without GNSS: dead reckoning, then PX4's failsafe (Descend, seen as Land).
    gnss_lost = faults[f"vehicle{NO_GNSS} GNSS lost"]
    mock_log = options.out_dir / "logs" / "mock.log"
    (reckoning,) = _log_times(mock_log, NO_GNSS, "GNSS lost: dead reckoning")
    (descent,) = _log_times(mock_log, NO_GNSS, "no position estimate, descending")
    assert 0.0 <= reckoning - gnss_lost <= 0.5
    assert descent - reckoning == pytest.approx(EKF2_NOAID_TOUT_S, abs=0.2)
    # Its agent sees the autopilot take over, flies it no more, and waits for the landing.
    events = flights[NO_GNSS].events
    (took_over,) = [e for e in events if e.kind == "autopilot_failsafe"]
    assert took_over.fields["mode"] == "LAND"
    # PX4 reports its mode in a 1 Hz HEARTBEAT, a fifth of which this link drops: allow for
    # the first report of Land to come four heartbeats late.
    assert 0.0 <= took_over.log_time_ns / 1e9 - descent <= AUTOPILOT_FAILSAFE_S + 1.0 + 4.0
    kinds = [e.kind for e in events]
    assert "landed" in kinds and kinds.index("landed") < kinds.index("stopped")
    assert result.exit_codes[f"agent{NO_GNSS}"] == 0
    # Its peers heard no state of it from soon after its position went.
    start = next(e for e in flights[1].events if e.kind == "start").fields["epoch_unix_s"]
    heard = [
        m.t_s
        for inputs, _ in flights[1].ticks
        for m in inputs.messages
        if isinstance(m, StateMsg) and m.sender_id == NO_GNSS
    ]
    assert heard and max(heard) <= descent - start + STALE_TELEMETRY_S + 0.3

    # The partition: each side sees the other go within the lease (and the link's delay), and
    # come back once the links move again.
    cut = faults["partitioned"]
    for vid in (1, 2, 3):
        for peer in ({1, 2, 3} - {vid}) & ({CUT_OFF} if vid != CUT_OFF else {1, 2}):
            events = flights[vid].events
            lost = _peer_event_times(events, "peer_lost", peer, after=cut)
            back = _peer_event_times(events, "peer_joined", peer, after=cut + CUT_FOR_S - 0.5)
            assert lost and lost[0] - cut <= LEASE_S + 0.5, (vid, peer, lost, cut)
            assert back and back[0] - (cut + CUT_FOR_S) <= 3.0, (vid, peer, back, cut)
