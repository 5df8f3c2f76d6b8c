"""``flightsw sim``: fly a scenario in the simulator and report the mission metrics."""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import msgspec

from flightsw.core.config import Scenario
from flightsw.core.methods import METHODS
from flightsw.errors import UsageError
from flightsw.overrides import add_set_argument, apply_overrides
from flightsw.scenario_file import load_scenario


def _pair(text: str, first: type, valid, usage: str) -> tuple:
    """``A:B`` as ``(first(A), float(B))`` if ``valid`` holds, else an argparse error."""
    a, sep, b = text.partition(":")
    try:
        pair = (first(a), float(b))
        if sep and valid(*pair):
            return pair
    except ValueError:
        pass
    raise argparse.ArgumentTypeError(f"{text!r}: expected {usage}")


def _seconds_pair(text: str) -> tuple[float, float]:
    return _pair(text, float, lambda _at, s: s > 0, "T:SECONDS, e.g. 20:10")


def _id_and_seconds(text: str) -> tuple[int, float]:
    return _pair(text, int, lambda vid, _s: vid >= 1, "ID:SECONDS, e.g. 2:5 or 3:-0.5")


FAULT_OPTIONS = (
    ("--mavlink-faults", "SPEC", str, "every vehicle's MAVLink link through a lossy relay, "
     "e.g. drop=0.2,duplicate=0.05,reorder=0.05,delay_s=0.01,jitter_s=0.02,seed=1"),
    ("--zenoh-faults", "SPEC", str, "every Zenoh link between two agents through a relay, "
     "e.g. latency_s=0.05,jitter_s=0.1,seed=1 (100 +- 50 ms)"),
    ("--partition", "T:S", _seconds_pair,
     "cut the last agent off from the others at mission time T for S seconds"),
    ("--zenoh-stall", "T:S", _seconds_pair,
     "stall every Zenoh link between agents at T for S seconds"),
    ("--zenoh-reset", "T", float, "reset every Zenoh link between agents at T"),
    ("--clock-skew", "ID:S", _id_and_seconds,
     "run agent ID's wall clock S seconds ahead (negative: behind), e.g. 2:5"),
    ("--gnss-loss", "ID:T", _id_and_seconds, "fail vehicle ID's GNSS at T, e.g. 3:30"),
    ("--restart-autopilot", "T", float, "kill the mock autopilot at T and start it again"),
)  # fmt: skip
"""Flag, metavar, type and help of each fault ``flightsw sim`` can inject."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file")
    parser.add_argument(
        "--fast", action="store_true", help="the in-process fast simulator (simulated time)"
    )
    parser.add_argument(
        "--no-obstacle", action="store_true", help="remove the obstacles (the lower bound)"
    )
    parser.add_argument("--method", choices=sorted(METHODS), help="override method.name")
    parser.add_argument("--seed", type=int, help="override method.seed")
    add_set_argument(parser)
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the metrics as JSON")
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="write result, time series and plots here"
    )
    parser.add_argument(
        "--log-dir", type=Path, metavar="DIR", help="with --fast: a flight log (MCAP) per vehicle"
    )
    stack = parser.add_argument_group("full stack (without --fast)")
    stack.add_argument(
        "--backend",
        choices=["mock", "px4"],
        default="mock",
        help="mock: start the mock PX4 autopilot; px4: fly PX4 SITL instances already running",
    )
    stack.add_argument(
        "--mavlink-port", type=int, default=14540, help="MAVLink UDP port of vehicle 1"
    )
    stack.add_argument(
        "--mavlink-local-port", type=int, default=14580,
        help="UDP port vehicle 1's autopilot listens on (PX4: 14580 + instance)",
    )  # fmt: skip
    stack.add_argument("--gcs-port", type=int, default=14550, help="the mock's GCS UDP port")
    faults = parser.add_argument_group("fault injection (full stack, mock backend)")
    for flag, metavar, kind, text in FAULT_OPTIONS:
        faults.add_argument(flag, metavar=metavar, type=kind, help=text)
    from flightsw.zenoh_config import add_zenoh_arguments

    add_zenoh_arguments(stack)


def _adsb_size_warnings(scenario: Scenario) -> list[str]:
    """Obstacles larger than the agents will take them for: ADS-B carries no size, so under
    ``sensor.source = "adsb"`` every track has the radius ``sensor.adsb_radius_m``, and the
    plans, the re-plan check and the safety filter keep their distance from that disc."""
    sensor = scenario.sensor
    if sensor.source != "adsb":
        return []
    return [
        f"obstacle {k + 1} has radius_m {obstacle.radius_m:g} but ADS-B reports it as "
        f"sensor.adsb_radius_m = {sensor.adsb_radius_m:g}: the swarm keeps its distance from "
        "the smaller disc"
        for k, obstacle in enumerate(scenario.obstacles)
        if obstacle.radius_m > sensor.adsb_radius_m
    ]


def run(args: argparse.Namespace) -> int:
    scenario = apply_overrides(load_scenario(args.scenario), args.overrides)
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be >= 0 (got {args.seed})")
    scenario = scenario.with_method(args.method, args.seed)
    if args.no_obstacle:
        scenario = scenario.without_obstacles()
    for warning in _adsb_size_warnings(scenario):
        print(f"flightsw sim: warning: {warning}", file=sys.stderr)
    if not args.fast:
        if args.log_dir is not None:
            raise UsageError("--log-dir is for the fast simulator: add --fast")
        return _run_stack(args, scenario)
    from sitl.fastsim import FastSimOptions, run_fast

    options = FastSimOptions()
    if args.log_dir is not None:
        toml = args.scenario.read_text(encoding="utf-8")
        options = FastSimOptions(log_dir=args.log_dir, scenario_toml=toml)
    result = run_fast(scenario, options)
    if args.out is not None:
        result.save(args.out)
        from sitl.figures import Run, render_all

        render_all([Run.load(args.out)], args.out / "figures")
    if args.json is not None:
        result.write_json(args.json)
    print(result.summary())
    if args.out is not None:
        print(f"results in {args.out}/")
    if args.log_dir is not None:
        print(f"flight logs in {args.log_dir}/ (flightsw replay {args.log_dir}/vehicle1.mcap)")
    return 0 if result.metrics.completed else 1


def _run_stack(args: argparse.Namespace, scenario) -> int:
    from sitl.faults import LinkFaults, StreamFaults
    from sitl.launcher import StackOptions, run_stack

    faults = LinkFaults.parse(args.mavlink_faults) if args.mavlink_faults else None
    zenoh_faults = StreamFaults.parse(args.zenoh_faults) if args.zenoh_faults else None
    scheduled = (args.partition, args.zenoh_stall, args.zenoh_reset)
    if zenoh_faults is None and any(x is not None for x in scheduled):
        zenoh_faults = StreamFaults()
    out = args.out or Path("runs") / f"{scenario.name}-{time.strftime('%Y%m%dT%H%M%S')}"
    result = run_stack(
        StackOptions(
            scenario=scenario,
            out_dir=out,
            backend=args.backend,
            mavlink_base_port=args.mavlink_port,
            mavlink_local_base_port=args.mavlink_local_port,
            gcs_port=args.gcs_port,
            zenoh_port=args.zenoh_port,
            zenoh_config=args.zenoh_config,
            mavlink_faults=faults,
            clock_skew_s=args.clock_skew,
            gnss_loss_at_s=args.gnss_loss,
            restart_autopilot_at_s=args.restart_autopilot,
            zenoh_faults=zenoh_faults,
            zenoh_partition_at_s=args.partition,
            zenoh_stall_at_s=args.zenoh_stall,
            zenoh_reset_at_s=args.zenoh_reset,
        )
    )
    if result.metrics is not None:
        from sitl.result import SimMetrics, summary_of

        print(summary_of(msgspec.convert(result.metrics, SimMetrics)))
        if args.json is not None:
            args.json.parent.mkdir(parents=True, exist_ok=True)
            args.json.write_text(json.dumps(result.metrics, indent=2))
    if result.failure:
        print(f"flightsw sim: {result.failure}", file=sys.stderr)
    crashed = {n: c for n, c in result.exit_codes.items() if c not in (0, None)}
    if crashed:
        print(f"flightsw sim: processes failed: {crashed} (logs in {out}/logs/)", file=sys.stderr)
    for vid, counters in result.link_counters.items():
        print(f"MAVLink relay of vehicle {vid}: {counters}")
    print(f"run directory: {out}/")
    return 0 if result.ok else 1
