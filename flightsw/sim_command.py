"""``flightsw sim``: fly a scenario in the simulator and report the mission metrics."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightsw.errors import UsageError
from flightsw.scenario_file import load_scenario


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("scenario", type=Path, help="scenario TOML file")
    parser.add_argument(
        "--fast", action="store_true", help="the in-process fast simulator (simulated time)"
    )
    parser.add_argument(
        "--no-obstacle", action="store_true", help="remove the obstacles (the lower bound)"
    )
    parser.add_argument("--method", choices=["cpsr", "unique"], help="override method.name")
    parser.add_argument("--seed", type=int, help="override method.seed")
    parser.add_argument("--json", type=Path, metavar="FILE", help="write the metrics as JSON")
    parser.add_argument(
        "--out", type=Path, metavar="DIR", help="write result, time series and plots here"
    )


def run(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario)
    if args.seed is not None and args.seed < 0:
        raise UsageError(f"--seed must be >= 0 (got {args.seed})")
    scenario = scenario.with_method(args.method, args.seed)
    if args.no_obstacle:
        scenario = scenario.without_obstacles()
    if not args.fast:
        raise UsageError("only the fast simulator is available in this build: add --fast")
    from sitl.fastsim import run_fast

    result = run_fast(scenario)
    if args.out is not None:
        result.save(args.out)
    if args.json is not None:
        result.write_json(args.json)
    print(result.summary())
    if args.out is not None:
        print(f"results in {args.out}/")
    return 0 if result.metrics.completed else 1
