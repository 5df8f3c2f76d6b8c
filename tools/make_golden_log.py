#!/usr/bin/env python3
"""Record the golden flight log that ``tests/unit/test_golden_log.py`` replays.

    python -m tools.make_golden_log [--until 17] [--vehicle 1] [--out tests/data/...]

Flies ``configs/scenarios/demo_v3.toml`` on the full stack (mock PX4 autopilot, the world,
one ``flightsw agent`` per vehicle: real MAVSDK telemetry, real Zenoh messages) with the
mission's time limit set to ``--until`` seconds, so the world ends the mission there and the
agents land: the file kept is exactly what vehicle ``--vehicle``'s agent wrote, cut short by
the mission, not by rewriting it. The default 17 s keeps the first detection (about 13 s),
the plan request, the adopted plan and the peers' plans and detections, and the start of the
avoidance (about 15.5 s); about 0.25 MB.

Run it when the log format or ``step`` changes on purpose (the test then fails with the
first divergence). It takes about a minute, on free loopback ports. It checks what it
recorded (peer states, a plan, replay identical) and leaves the old file in place if a
check fails.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from flightsw.core.agent import Phase
from flightsw.core.messages import DetectionMsg, PlanMsg, StateMsg
from flightsw.flightlog import FlightLog, read_flight_log
from flightsw.log_files import agent_logs
from flightsw.overrides import apply_overrides
from flightsw.replay import replay
from flightsw.scenario_file import load_scenario
from sitl.launcher import StackOptions, run_stack

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = ROOT / "configs" / "scenarios" / "demo_v3.toml"
GOLDEN = ROOT / "tests" / "data" / "golden_demo_v3_agent1.mcap"


def describe(log: FlightLog) -> dict[str, object]:
    """What a flight log holds: ticks, duration, received messages by type, plans."""
    vid = log.header.vehicle_id
    peer_states = peer_plans = peer_detections = own_detections = own_plans = 0
    requests = 0
    first_plan_s = None
    phases: list[str] = []
    for inputs, out in log.ticks:
        for msg in inputs.messages:
            peer = getattr(msg, "sender_id", vid) != vid
            peer_states += isinstance(msg, StateMsg) and peer
            peer_plans += isinstance(msg, PlanMsg) and peer
            peer_detections += isinstance(msg, DetectionMsg) and peer
        own_detections += len(inputs.detections)
        own_plans += inputs.own_plan is not None
        requests += out.plan_request is not None
        d = out.diagnostics
        if d.plan_epoch and first_plan_s is None:
            first_plan_s = inputs.t_s
        if not phases or phases[-1] != d.phase.value:
            phases.append(d.phase.value)
    return {
        "vehicle": vid,
        "ticks": len(log.ticks),
        "duration_s": round(log.duration_s, 2),
        "peer_states": peer_states,
        "peer_detections": peer_detections,
        "peer_plans": peer_plans,
        "own_detections": own_detections,
        "plan_requests": requests,
        "own_plans": own_plans,
        "plan_adopted_s": None if first_plan_s is None else round(first_plan_s, 2),
        "phases": phases,
        "events": [e.kind for e in log.events],
        "truncated": log.truncated,
    }


def check(log: FlightLog) -> list[str]:
    """Why this log would not make a good golden file (empty: it does)."""
    info = describe(log)
    problems = []
    if log.truncated:
        problems.append("the log was not closed")
    if not info["peer_states"]:
        problems.append("no peer state received")
    if info["plan_adopted_s"] is None or not info["peer_plans"]:
        problems.append("no plan adopted and no peer plan received: try a larger --until")
    if Phase.AVOID.value not in info["phases"]:
        problems.append("the avoidance did not start: try a larger --until")
    result = replay(log)
    if not result.identical:
        problems.append(f"replay: {result.describe()}")
    return problems


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--until", type=float, default=17.0, help="mission time limit, s")
    parser.add_argument("--vehicle", type=int, default=1, help="whose flight log to keep")
    parser.add_argument("--out", type=Path, default=GOLDEN, help="where the golden log goes")
    parser.add_argument("--keep", type=Path, help="keep the whole run directory here")
    args = parser.parse_args(argv)
    scenario = load_scenario(SCENARIO)
    scenario = apply_overrides(scenario, [f"mission.time_limit_s={args.until}"])
    n = scenario.swarm.size
    if not 1 <= args.vehicle <= n:
        parser.error(f"--vehicle: 1..{n}")
    with tempfile.TemporaryDirectory(prefix="golden-") as tmp:
        run_dir = args.keep or Path(tmp) / "run"
        options = StackOptions.on_free_ports(scenario, run_dir)
        result = run_stack(options)
        crashed = {k: c for k, c in result.exit_codes.items() if c not in (0, None)}
        if crashed or result.failure not in ("", None):
            print(f"make_golden_log: the run failed: {result.failure} {crashed}", file=sys.stderr)
            return 1
        logs = sorted(agent_logs(run_dir / "agents", args.vehicle))
        if not logs:
            print(f"make_golden_log: no flight log of vehicle {args.vehicle}", file=sys.stderr)
            return 1
        log = read_flight_log(logs[-1])
        problems = check(log)
        for key, value in describe(log).items():
            print(f"{key:16} {value}")
        if problems:
            print("make_golden_log: not kept: " + "; ".join(problems), file=sys.stderr)
            return 1
        args.out.parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(logs[-1], args.out)
    print(f"{args.out}: {args.out.stat().st_size / 1e3:.0f} kB")
    return 0


if __name__ == "__main__":
    sys.exit(main())
