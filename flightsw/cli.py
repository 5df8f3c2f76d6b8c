"""The ``flightsw`` command: parses arguments and hands over to each command's ``run``.

Each command lives in its own module exposing ``add_arguments(parser)`` and
``run(args) -> int``; this file only wires them up.
"""

from __future__ import annotations

import argparse
import importlib
import logging
import sys

from flightsw.errors import (
    EXIT_INTERRUPTED,
    EXIT_RUNTIME_FAILURE,
    EXIT_USAGE,
    RuntimeFailure,
    UsageError,
)

# (command, module, one-line help). Modules are imported only when their command runs.
COMMANDS: list[tuple[str, str, str]] = [
    ("sim", "sitl.commands.sim", "fly a scenario in the simulator"),
    ("mock-autopilot", "sitl.commands.mock_autopilot", "run N mock PX4 multicopters"),
    ("replay", "flightsw.replay_command", "replay a flight log through the decision code"),
    ("agent", "flightsw.agent_command", "fly one vehicle of a swarm (MAVSDK + Zenoh)"),
    ("world", "sitl.commands.world", "the simulated world of a full-stack run"),
    ("command", "flightsw.command_command", "send a ground-station command to a swarm"),
    ("certs", "flightsw.certs_command", "a CA and certificates for an authenticated bus"),
]


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="flightsw", description=__doc__.splitlines()[0])
    parser.add_argument(
        "--log-level", default="INFO", choices=["DEBUG", "INFO", "WARNING", "ERROR"]
    )
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module, help_text in COMMANDS:
        cmd = sub.add_parser(name, help=help_text, description=help_text)
        cmd.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(cmd)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    logging.basicConfig(
        level=args.log_level, format="%(asctime)s %(levelname)s %(name)s: %(message)s"
    )
    logging.getLogger("matplotlib").setLevel(logging.WARNING)
    try:
        return int(importlib.import_module(args._module).run(args))
    except UsageError as exc:
        print(f"flightsw {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except RuntimeFailure as exc:
        print(f"flightsw {args.command}: failed: {exc}", file=sys.stderr)
        return EXIT_RUNTIME_FAILURE
    except KeyboardInterrupt:
        return EXIT_INTERRUPTED


if __name__ == "__main__":
    sys.exit(main())
