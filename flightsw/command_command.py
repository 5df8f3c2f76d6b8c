"""``flightsw command``: send a ground-station command to a running swarm.

Joins the swarm's Zenoh network as a short-lived participant that only connects, waits until
the agents are present (so they hear the command), sends it and prints what the agents report.
"""

from __future__ import annotations

import argparse
import time
import typing
from pathlib import Path

from flightsw.errors import UsageError
from flightsw.wire import Command
from flightsw.zenoh_config import add_zenoh_arguments, session_from_args


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("command", choices=list(typing.get_args(Command)))
    parser.add_argument("--target", type=int, default=0, help="vehicle id (default 0: all)")
    where = parser.add_mutually_exclusive_group(required=True)
    where.add_argument("--scenario", type=Path, help="scenario TOML: swarm name and size")
    where.add_argument("--swarm-size", type=int, help="number of vehicles (with --swarm)")
    parser.add_argument("--swarm", help="swarm name in the keys (default: scenario name)")
    parser.add_argument(
        "--epoch", type=float, help="start: mission time 0 as Unix time (default: now)"
    )
    parser.add_argument(
        "--wait", type=float, default=10.0, help="seconds to wait for the agents to be present"
    )
    add_zenoh_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from flightsw.peer_bus import GroundStation

    if args.scenario is not None:
        from flightsw.scenario_file import load_scenario

        scenario = load_scenario(args.scenario)
        size, swarm = scenario.swarm.size, args.swarm or scenario.name
    else:
        size, swarm = args.swarm_size, args.swarm
        if not swarm:
            raise UsageError("--swarm-size needs --swarm")
    if not 1 <= size <= 256:
        raise UsageError(f"swarm size {size} outside 1..256")
    if not 0 <= args.target <= size:
        raise UsageError(f"--target {args.target} outside 0..{size}")
    if args.epoch is not None and args.command != "start":
        raise UsageError("--epoch goes with start only")
    wanted = range(1, size + 1) if args.target == 0 else [args.target]
    session = session_from_args(args, None, size)
    ground = GroundStation(session, swarm)
    try:
        if not ground.wait_for_agents(wanted, args.wait):
            missing = sorted(set(wanted) - ground.alive())
            print(f"agents not present after {args.wait:g} s: {missing}; sending anyway")
        msg = ground.send(args.command, args.target, args.epoch)
        target = "all" if msg.target_id == 0 else f"vehicle {msg.target_id}"
        epoch = "" if msg.epoch_unix_s is None else f", epoch {msg.epoch_unix_s:.3f}"
        print(f"sent {msg.command} to {target} (seq {msg.seq}{epoch})")
        # Agents report twice a second: show the first report after the command.
        ground.wait_for_status(wanted, time.time(), timeout_s=1.5)
        for vid, status in sorted(ground.statuses().items()):
            print(f"  {vid}: {status.stage} {status.phase} {status.detail}".rstrip())
    finally:
        ground.close()
        session.close()
    return 0
