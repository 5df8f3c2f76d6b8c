"""``flightsw mock-autopilot``: N mock PX4 multicopters in one process, addressed like
PX4's multi-vehicle SITL (instance i: system id i+1, UDP 127.0.0.1:base_port+i)."""

from __future__ import annotations

import argparse
import logging
import math
import signal
from pathlib import Path

import numpy as np

from flightsw.errors import UsageError
from flightsw.px4_ports import api_port, local_port

log = logging.getLogger(__name__)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--count", type=int, help="number of vehicles (default: from spawn)")
    parser.add_argument("--base-port", type=int, default=14540, help="MAVSDK port of vehicle 0")
    parser.add_argument(
        "--local-base-port", type=int, default=14580,
        help="port vehicle 0 listens on, as PX4's 14580 + i (0: any free port)",
    )  # fmt: skip
    parser.add_argument(
        "--gcs-port", type=int, default=14550, help="ground station port (0: no GCS heartbeats)"
    )
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--scenario", type=Path, help="scenario TOML: spawn points and origin")
    where.add_argument("--spawn", help="spawn points 'N,E;N,E;...' [m] in the swarm frame")
    parser.add_argument(
        "--origin", help="swarm origin 'lat,lon,alt' (default: scenario, else PX4 SITL home)"
    )
    parser.add_argument("--swarm", help="swarm name in truth keys (default: scenario name)")
    truth = parser.add_mutually_exclusive_group()
    truth.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 config for ground truth")
    truth.add_argument("--no-truth", action="store_true", help="do not publish ground truth")
    parser.add_argument(
        "--zenoh-listen",
        action="append",
        default=[],
        metavar="ENDPOINT",
        help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)",
    )
    parser.add_argument(
        "--zenoh-connect", action="append", default=[], metavar="ENDPOINT", help="(repeatable)"
    )
    parser.add_argument(
        "--zenoh-port",
        type=int,
        metavar="PORT",
        help="loopback peers of a full-stack run: listen on PORT + n + 2, connect to the rest",
    )
    parser.add_argument("--truth-rate", type=float, default=25.0, help="truth samples per s")
    parser.add_argument(
        "--speedup", type=float, default=1.0, help="simulation time per wall-clock time"
    )
    parser.add_argument(
        "--gps-fix-delay", type=float, default=2.0, help="seconds from boot to a GPS fix"
    )
    parser.add_argument(
        "--signing-dir", type=Path, metavar="DIR",
        help="keep each vehicle's MAVLink signing key in DIR/vehicleN.key (PX4 keeps it on its "
        "SD card); without it a key set by SETUP_SIGNING lasts until the mock exits",
    )  # fmt: skip
    parser.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="set a PX4 parameter on every vehicle at boot (repeatable)",
    )


def _parse_spawn(text: str) -> np.ndarray:
    try:
        pts = [[float(x) for x in part.split(",")] for part in text.split(";") if part.strip()]
    except ValueError:
        raise UsageError(f"--spawn: cannot parse {text!r} (expected 'N,E;N,E;...')") from None
    if not pts or any(len(p) != 2 or not all(map(math.isfinite, p)) for p in pts):
        raise UsageError(f"--spawn: {text!r} must be 'N,E' pairs separated by ';'")
    return np.array(pts, dtype=float)


def _parse_origin(text: str) -> tuple[float, float, float]:
    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise UsageError(f"--origin: cannot parse {text!r} (expected 'lat,lon,alt')") from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise UsageError(f"--origin: {text!r} out of range")
    return lat, lon, alt


def _parse_params(items: list[str]) -> dict[str, float]:
    from sitl.mock_autopilot.params import ParamStore

    known = ParamStore()
    out = {}
    for item in items:
        name, sep, value = item.partition("=")
        if not sep:
            raise UsageError(f"--param: {item!r} is not NAME=VALUE")
        if name not in known:
            raise UsageError(f"--param: unknown parameter {name!r} (known: {known.names})")
        if name == "MAV_SYS_ID":
            raise UsageError("--param: MAV_SYS_ID is the instance number + 1, not settable")
        try:
            out[name] = known.set(name, float(value))
        except ValueError as exc:  # also ParamError: out of range
            raise UsageError(f"--param: {item!r}: {exc}") from None
    return out


def build_config(args: argparse.Namespace):
    from sitl.mock_autopilot.geodesy import DEFAULT_ORIGIN_LLA
    from sitl.mock_autopilot.server import ServerConfig

    origin = DEFAULT_ORIGIN_LLA
    swarm = "mock"
    if args.scenario is not None:
        from flightsw.scenario_file import load_scenario
        from sitl.spawn import scenario_spawn_ne_m

        scenario = load_scenario(args.scenario)
        spawn = scenario_spawn_ne_m(scenario)
        origin = tuple(scenario.mission.origin_lla)
        swarm = scenario.name or swarm
    elif args.spawn is not None:
        spawn = _parse_spawn(args.spawn)
    else:
        if args.count is None:
            raise UsageError("give --count, --spawn or --scenario")
        spawn = np.array([[0.0, 4.0 * i] for i in range(max(args.count, 0))])
    if args.count is not None:
        if args.count < 1 or args.count > 250:
            raise UsageError(f"--count must be 1..250, got {args.count}")
        if args.count > len(spawn):
            raise UsageError(f"--count {args.count}: only {len(spawn)} spawn points given")
        spawn = spawn[: args.count]
    if args.origin:
        origin = _parse_origin(args.origin)
    if args.swarm:
        swarm = args.swarm
    if not (0.1 <= args.speedup <= 100):
        raise UsageError(f"--speedup must be in [0.1, 100], got {args.speedup}")
    if not (args.base_port >= 1 and api_port(len(spawn) - 1, args.base_port) <= 65535):
        raise UsageError(f"--base-port {args.base_port}: ports out of range")
    if args.local_base_port and not (
        args.local_base_port >= 1 and local_port(len(spawn) - 1, args.local_base_port) <= 65535
    ):
        raise UsageError(f"--local-base-port {args.local_base_port}: ports out of range")
    if not (0 <= args.gcs_port <= 65535):
        raise UsageError(f"--gcs-port {args.gcs_port}: out of range")
    if not (0 < args.truth_rate <= 100):
        raise UsageError("--truth-rate must be in (0, 100]")
    return ServerConfig(
        spawn_ne_m=spawn,
        origin_lla=origin,
        base_port=args.base_port,
        local_base_port=args.local_base_port or None,
        gcs_port=args.gcs_port or None,
        swarm=swarm,
        speedup=args.speedup,
        truth_rate_hz=args.truth_rate,
        gps_fix_delay_s=max(args.gps_fix_delay, 0.0),
        param_overrides=_parse_params(args.param),
        signing_dir=args.signing_dir,
    )


def _truth_publisher(args: argparse.Namespace, swarm: str, ids: list[int]):
    import zenoh

    from flightsw.zenoh_config import Participants, endpoints_config, session_config
    from sitl.mock_autopilot.truth import ZenohTruthPublisher

    if args.no_truth:
        return None
    listen = args.zenoh_listen
    if args.zenoh_config is None and not listen and not args.zenoh_connect:
        listen = ["tcp/127.0.0.1:7447"]
    try:
        if args.zenoh_port is not None and not args.zenoh_listen and not args.zenoh_connect:
            who = Participants(len(ids))
            conf = session_config(who.autopilot, args.zenoh_port, who.all, args.zenoh_config)
        else:
            conf = endpoints_config(args.zenoh_config, listen, args.zenoh_connect)
        return ZenohTruthPublisher(swarm, ids, conf)
    except (zenoh.ZError, OSError, ValueError) as exc:
        raise UsageError(f"cannot start Zenoh for ground truth: {exc}") from None


def _adsb_traffic(args: argparse.Namespace, swarm: str, truth):
    """The scenario's obstacles on every vehicle's ADS-B receiver when its sensor source is
    ``adsb``, their clock started by the ground station's ``start`` (heard on Zenoh)."""
    if args.scenario is None:
        return None
    from flightsw.scenario_file import load_scenario
    from sitl.mock_autopilot.traffic import AdsbTraffic
    from sitl.obstacles import ObstacleWorld

    scenario = load_scenario(args.scenario)
    if scenario.sensor.source != "adsb":
        return None
    if truth is None:
        raise UsageError("ADS-B traffic needs Zenoh to hear the start command (drop --no-truth)")
    traffic = AdsbTraffic(
        ObstacleWorld.from_config(scenario.obstacles),
        tuple(scenario.mission.origin_lla),
        scenario.mission.altitude_m,
    )
    truth.on_start(swarm, traffic.start)
    log.info("ADS-B traffic: %d obstacle(s) on every vehicle's receiver", len(scenario.obstacles))
    return traffic


def run(args: argparse.Namespace) -> int:
    from sitl.mock_autopilot.server import MockAutopilotServer

    config = build_config(args)
    truth = _truth_publisher(args, config.swarm, list(range(1, config.count + 1)))
    traffic = _adsb_traffic(args, config.swarm, truth)
    try:
        server = MockAutopilotServer(config, truth=truth, traffic=traffic)
    except OSError as exc:
        if truth is not None:
            truth.close()
        raise UsageError(f"cannot open vehicle sockets: {exc}") from None

    def _stop(signum: int, _frame: object) -> None:
        log.info("signal %d: stopping", signum)
        server.request_stop()

    previous = {s: signal.signal(s, _stop) for s in (signal.SIGINT, signal.SIGTERM)}
    log.info(
        "mock autopilot: %d vehicle(s), API ports %d..%d, speedup %g",
        config.count,
        config.base_port,
        api_port(config.count - 1, config.base_port),
        config.speedup,
    )
    try:
        server.run()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        for line in server.counters_summary():
            log.info("%s", line)
        server.close()
    log.info("mock autopilot stopped after %.1f s of simulated time", server.sim_time_s)
    return 0
