"""``flightsw world``: the simulated world of a full-stack run (obstacles, sensors, referee).

It joins the swarm's Zenoh network as participant ``n + 1``, waits for the ground station's
``start``, and writes the same result as ``flightsw sim`` when the mission completes, hits
its time limit or the process is stopped (SIGINT / SIGTERM).
"""

from __future__ import annotations

import argparse
import logging
import signal
import threading
from pathlib import Path

from flightsw.errors import UsageError
from flightsw.scenario_file import load_scenario
from flightsw.zenoh_config import Participants, add_zenoh_arguments, session_from_args

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file")
    parser.add_argument(
        "--backend",
        choices=["mock", "px4"],
        default="mock",
        help="ground truth from the mock autopilot (sim/<swarm>/truth) or, for PX4 SITL, "
        "from the agents' published states",
    )
    parser.add_argument("--swarm", help="swarm name in the keys (default: scenario name)")
    parser.add_argument(
        "--no-obstacle", action="store_true", help="remove the obstacles (the lower bound)"
    )
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the metrics as JSON")
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="write result, time series and plots here"
    )
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from sitl.world import ZenohWorld

    scenario = load_scenario(args.scenario)
    if args.no_obstacle:
        scenario = scenario.without_obstacles()
    swarm = args.swarm or scenario.name
    if not swarm or any(c in swarm for c in "/*$?#"):
        raise UsageError(f"--swarm {swarm!r}: a non-empty name without / * $ ? #")
    n = scenario.swarm.size
    session = session_from_args(args, Participants(n).world, n)
    stop = threading.Event()

    def _stop(signum: int, _frame: object) -> None:
        log.info("signal %d: writing the result so far", signum)
        stop.set()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    world = ZenohWorld(session, scenario, swarm, args.backend)
    log.info("world of %s (%s backend): waiting for the start command", swarm, args.backend)
    try:
        result = world.run(stop)
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        world.close()
        session.close()
    if args.out is not None and len(result.series.t_s) == 0:
        log.warning("the mission never started: only the metrics are written")
        result.write_json(args.out / "result.json")
    elif args.out is not None:
        result.save(args.out)
    if args.json is not None:
        result.write_json(args.json)
    print(result.summary())
    if args.out is not None:
        print(f"results in {args.out}/")
    return 0
