"""Render the paper's figures from run directories (fast simulator or full stack).

    python tools/plot.py RUN_DIR [RUN_DIR ...] [--out DIR]

A directory holding ``result.json`` and ``series.npz`` is one run; a directory of such
directories is several (for example one per method), drawn side by side with a mission-time
bar chart. Figures go to ``DIR`` (default: ``figures/`` in the first run directory).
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
    args = parser.parse_args(argv)
    runs = find_runs(args.runs)
    if not runs:
        print("plot: no run directory (result.json + series.npz) found", file=sys.stderr)
        return 2
    out = args.out or args.runs[0] / "figures"
    for path in render_all(runs, out):
        print(path)
    return 0


if __name__ == "__main__":
    sys.exit(main())
