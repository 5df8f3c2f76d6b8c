"""What every benchmark script shares: the repository root, and the JSON report."""

from __future__ import annotations

import json
import platform
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
"""The repository: scenarios are read from, and reports written under, it."""


def write_report(path: Path, report: dict) -> None:
    """Write ``report`` (with the machine it ran on) as JSON and say where."""
    report = {**report, "machine": platform.platform(), "python": platform.python_version()}
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(report, indent=2) + "\n")
    print(f"\nwrote {path}")
