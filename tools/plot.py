"""Render the paper's figures from run directories (fast simulator or full stack).

    python -m tools.plot RUN_DIR [RUN_DIR ...] [--out DIR] [--logs LOG_DIR]

A directory holding ``result.json`` and ``series.npz`` is one run; a directory of such
directories is several (for example one per method), drawn side by side with a mission-time
bar chart. When a run has flight logs (``RUN_DIR/agents/*.mcap``, as ``flightsw sim``
without ``--fast`` writes them; or ``--logs LOG_DIR`` for one run, as
``flightsw sim --fast --log-dir LOG_DIR`` writes them), the formation figures also show each
vehicle's own d_rms, the E_TPS and temperature of its registrations and the leader it saw.
Figures go to ``DIR`` (default: ``figures/`` in the first run directory).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sitl.figures import find_runs, render_all


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+", help="run directories")
    parser.add_argument("--out", type=Path, help="where the PNG files go")
    parser.add_argument(
        "--logs", type=Path, metavar="LOG_DIR", help="the flight logs of the run (one run only)"
    )
    args = parser.parse_args(argv)
    runs = find_runs(args.runs, args.logs)
    if not runs:
        print("plot: no run directory (result.json + series.npz) found", file=sys.stderr)
        return 2
    if args.logs is not None and len(runs) != 1:
        print("plot: --logs is for a single run", file=sys.stderr)
        return 2
    out = args.out or args.runs[0] / "figures"
    for path in render_all(runs, out):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
