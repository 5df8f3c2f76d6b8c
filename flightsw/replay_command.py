"""``flightsw replay``: replay a flight log through ``step`` and report the first divergence,
or, with ``--set``, run a what-if and set it beside the logged flight."""

from __future__ import annotations

import argparse
from pathlib import Path

from flightsw.errors import UsageError
from flightsw.flightlog import read_flight_log
from flightsw.log_files import whatif_log_path
from flightsw.overrides import add_set_argument, apply_overrides
from flightsw.replay import replay, what_if


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", type=Path, metavar="LOG.mcap", help="a vehicle's flight log")
    add_set_argument(
        parser,
        "what-if: change a scenario key (dotted, as in the TOML file: "
        "method.lambda=0.5, swarm.min_separation_m=3); repeatable",
    )
    parser.add_argument(
        "--out", type=Path, metavar="NEW.mcap", help="the what-if's flight log "
        "(default: LOG.whatif.mcap)",
    )  # fmt: skip
    parser.add_argument(
        "--from", dest="t_from", type=float, metavar="T", help="compare from mission time T s"
    )
    parser.add_argument(
        "--to", dest="t_to", type=float, metavar="T", help="compare up to mission time T s"
    )
    parser.add_argument(
        "--replan",
        action="store_true",
        help="what-if: make own plans from the replayed plan requests instead of the logged ones",
    )


def run(args: argparse.Namespace) -> int:
    if args.t_from is not None and args.t_to is not None and args.t_to < args.t_from:
        raise UsageError(f"--to {args.t_to} is before --from {args.t_from}")
    if (args.out is not None or args.replan) and not args.overrides:
        raise UsageError("--out and --replan are for a what-if: give --set KEY=VALUE")
    log = read_flight_log(args.log)
    if log.truncated:
        print(f"{args.log}: not closed (truncated): {len(log.ticks)} complete ticks")
    if not log.ticks:
        raise UsageError(f"{args.log}: no complete tick in this log")
    if args.overrides:
        scenario = apply_overrides(log.header.scenario, args.overrides)
        out = args.out if args.out is not None else whatif_log_path(args.log)
        if out.resolve() == args.log.resolve():
            raise UsageError("--out must not be the replayed log")
        changed = what_if(
            log, scenario, args.overrides, out_path=out,
            t_from=args.t_from, t_to=args.t_to, replan=args.replan,
        )  # fmt: skip
        print(changed.describe())
        return 0
    result = replay(log, t_from=args.t_from, t_to=args.t_to)
    if result.ticks_compared == 0:
        raise UsageError("no logged tick in the --from/--to window")
    print(result.describe())
    return 0 if result.identical else 1
