#!/usr/bin/env python3
"""Replay a flight log through ``step``: ``tools/replay.py LOG.mcap [--set KEY=VALUE ...]``.

The same as ``flightsw replay``; see ``flightsw replay --help``.
"""

from __future__ import annotations

import sys

from flightsw.cli import main

if __name__ == "__main__":
    sys.exit(main(["replay", *sys.argv[1:]]))
