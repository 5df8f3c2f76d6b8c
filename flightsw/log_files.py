"""How flight logs are named, and how a directory's logs are found again.

- An agent writes ``agentN-YYYYMMDDTHHMMSS.mcap`` (and its text log beside it, ``.log``):
  a restarted agent never overwrites the log of the flight before.
- The fast simulator writes ``vehicleN.mcap``, one per vehicle of one flight.
- A what-if replay of ``X.mcap`` writes ``X.whatif.mcap``.

Every writer and reader of these names goes through this module.
"""

from __future__ import annotations

import re
import time
from pathlib import Path

LOG_SUFFIX = ".mcap"
WHATIF_SUFFIX = ".whatif.mcap"
_STAMP_FORMAT = "%Y%m%dT%H%M%S"
_AGENT = re.compile(r"agent(\d+)-(\d{8}T\d{6})$")
_VEHICLE = re.compile(r"vehicle(\d+)$")


def agent_log_stem(log_dir: Path, vehicle_id: int) -> Path:
    """``log_dir/agentN-STAMP`` (add :data:`LOG_SUFFIX` or ``.log``), stamped with the local
    time now, to the second."""
    stamp = time.strftime(_STAMP_FORMAT)
    return log_dir / f"agent{vehicle_id}-{stamp}"


def sim_log_path(log_dir: Path, vehicle_id: int) -> Path:
    """The fast simulator's flight log of vehicle ``vehicle_id``."""
    return log_dir / f"vehicle{vehicle_id}{LOG_SUFFIX}"


def whatif_log_path(log: Path) -> Path:
    """Where a what-if replay of ``log`` writes its own flight log by default."""
    return log.with_suffix(WHATIF_SUFFIX)


def is_whatif_log(path: Path) -> bool:
    return path.name.endswith(WHATIF_SUFFIX)


def agent_logs(log_dir: Path, vehicle_id: int | None = None) -> set[Path]:
    """Every agent flight log in ``log_dir`` (of one vehicle if ``vehicle_id`` is given),
    what-if logs left out. A directory reused by a later run keeps the earlier runs' logs: a
    caller that wants only what it wrote takes the set difference of before and after."""
    found = set()
    for path in log_dir.glob(f"agent*{LOG_SUFFIX}"):
        m = _AGENT.match(path.stem)
        if m is None or is_whatif_log(path):
            continue
        if vehicle_id is None or int(m.group(1)) == vehicle_id:
            found.add(path)
    return found


def newest_log_per_vehicle(log_dir: Path) -> list[Path]:
    """The flight log of each vehicle in ``log_dir``, in vehicle order: the newest agent log
    of each, or the fast simulator's; what-if logs and other files are left out."""
    newest: dict[int, tuple[str, Path]] = {}
    for path in sorted(log_dir.glob(f"*{LOG_SUFFIX}")):
        if is_whatif_log(path):
            continue
        m = _AGENT.match(path.stem) or _VEHICLE.match(path.stem)
        if m is None:
            continue
        vid, stamp = int(m.group(1)), (m.group(2) if m.lastindex == 2 else "")
        if vid not in newest or stamp >= newest[vid][0]:
            newest[vid] = (stamp, path)
    return [newest[v][1] for v in sorted(newest)]
