"""``flightsw agent --id N``: the onboard agent of vehicle N (see :mod:`flightsw.agent_runtime`).

Defaults follow PX4 multi-vehicle SITL (:mod:`flightsw.px4_ports`): vehicle N is PX4
instance N - 1 with system id N, reached on UDP 14540 + N - 1 (from vehicle 11 on, through its
instance's own port 14580 + N - 1).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import logging
import sys
import time
from pathlib import Path

from flightsw.errors import UsageError
from flightsw.log_files import agent_log_stem
from flightsw.px4_ports import agent_url
from flightsw.scenario_file import load_scenario
from flightsw.zenoh_config import add_zenoh_arguments

log = logging.getLogger(__name__)

DEFAULT_SCENARIO = Path("configs/scenarios/paper_v3.toml")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--id", type=int, required=True, help="vehicle id, 1-based")
    parser.add_argument(
        "--config", type=Path, default=DEFAULT_SCENARIO, help="scenario TOML (default: %(default)s)"
    )
    parser.add_argument(
        "--connect",
        help="MAVSDK connection URL (default: PX4 SITL's for instance id - 1: "
        "udpin://0.0.0.0:<14540 + id - 1>, from id 11 on udpout://127.0.0.1:<14580 + id - 1>)",
    )
    parser.add_argument(
        "--system-id", type=int,
        help="the autopilot's MAVLink system id among those on the connection (default: --id)",
    )  # fmt: skip
    add_zenoh_arguments(parser)
    parser.add_argument(
        "--log-dir", type=Path, default=Path("logs"), help="flight log and text log directory"
    )
    parser.add_argument("--log-format", choices=["text", "json"], default="text")
    parser.add_argument(
        "--on-stop",
        choices=["hold", "land"],
        default="hold",
        help="what the vehicle does when the agent is stopped by SIGINT/SIGTERM",
    )
    parser.add_argument(
        "--connect-timeout", type=float, default=20.0, help="seconds to wait for the autopilot"
    )
    parser.add_argument(
        "--clock-skew-s", type=float, default=0.0, metavar="S",
        help="fault injection: this agent's wall clock runs S seconds ahead (negative: behind)",
    )  # fmt: skip


class JsonFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        entry = {
            "t": record.created,
            "level": record.levelname,
            "logger": record.name,
            "msg": record.getMessage(),
        }
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return json.dumps(entry)


def setup_logging(log_file: Path, fmt: str) -> None:
    """Log to ``log_file`` (one line per record, flushed at once, so a killed agent's log
    is complete) and to stderr."""
    formatter: logging.Formatter = (
        JsonFormatter()
        if fmt == "json"
        else logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s")
    )
    root = logging.getLogger()
    for handler in (logging.FileHandler(log_file), logging.StreamHandler(sys.stderr)):
        handler.setFormatter(formatter)
        root.addHandler(handler)


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.config)
    n = scenario.swarm.size
    if not 1 <= args.id <= n:
        raise UsageError(f"--id {args.id}: the scenario {args.config} has vehicles 1..{n}")
    if args.connect_timeout <= 0:
        raise UsageError("--connect-timeout must be > 0")
    url = args.connect or agent_url(args.id - 1)
    if args.system_id is not None and not 1 <= args.system_id <= 255:
        raise UsageError(f"--system-id {args.system_id}: must be in 1..255")
    args.log_dir.mkdir(parents=True, exist_ok=True)
    stem = agent_log_stem(args.log_dir, args.id)
    logging.getLogger().handlers.clear()
    setup_logging(stem.with_suffix(".log"), args.log_format)
    return asyncio.run(_run(args, scenario, url, stem.with_suffix(".mcap")))


async def _run(args: argparse.Namespace, scenario, url: str, mcap_path: Path) -> int:
    from flightsw.agent_runtime import AgentOptions, AgentRuntime
    from flightsw.autopilot import MavsdkAutopilot
    from flightsw.flightlog import FlightLogWriter
    from flightsw.peer_bus import ZenohPeerBus
    from flightsw.zenoh_config import open_session

    skew_s = args.clock_skew_s
    if skew_s:
        log.warning("vehicle %d: clock skewed by %+.3f s (fault injection)", args.id, skew_s)

    def clock() -> float:
        return time.time() + skew_s

    options = AgentOptions(
        vehicle_id=args.id,
        scenario=scenario,
        connect_timeout_s=args.connect_timeout,
        on_stop=args.on_stop,
        clock=clock,
    )
    session = open_session(
        participant=args.id,
        swarm_size=scenario.swarm.size,
        base_port=args.zenoh_port,
        config_file=args.zenoh_config,
    )
    bus = ZenohPeerBus(session, scenario.name, args.id, scenario.swarm.size, clock=clock)
    autopilot = MavsdkAutopilot(url, args.system_id or args.id)
    toml_text = args.config.read_text()
    log.info("vehicle %d: autopilot %s, flight log %s", args.id, url, mcap_path)
    try:
        with FlightLogWriter(
            mcap_path, scenario=scenario, vehicle_id=args.id, scenario_toml=toml_text
        ) as flight_log:
            runtime = AgentRuntime(options, autopilot, bus, flight_log)
            try:
                return await runtime.run()
            finally:
                flight_log.event("bus", "dropped", **bus.dropped)
    finally:
        await autopilot.close()
        bus.close()
        session.close()
