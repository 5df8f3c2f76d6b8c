"""The agent's planner process does not outlive the agent, however the agent ends."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ROOT

pytestmark = pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs /proc")

AGENT_LIKE = """
import asyncio
from flightsw.planner_process import PlannerProcess
from flightsw.core.planner import PlannerParams

async def main():
    planner = PlannerProcess(PlannerParams())
    await planner.warm_up()
    print("ready", flush=True)
    await asyncio.sleep(120)

asyncio.run(main())
"""


def _alive_children(pid: int) -> list[int]:
    """Processes whose parent is ``pid`` (zombies count as gone)."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        state, ppid = stat.rsplit(")", 1)[1].split()[:2]
        if int(ppid) == pid and state != "Z":
            found.append(int(entry.name))
    return found


def _alive(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return False
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def test_the_planner_process_exits_when_its_agent_is_killed():
    proc = subprocess.Popen(
        [sys.executable, "-c", AGENT_LIKE], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    children: list[int] = []
    try:
        assert proc.stdout.readline().strip() == "ready"
        children = _alive_children(proc.pid)
        assert children, "the planner process did not start"
        proc.send_signal(signal.SIGKILL)  # no chance to shut the pool down
        proc.wait(timeout=10)
        deadline = time.monotonic() + 5.0
        while any(_alive(c) for c in children) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any(_alive(c) for c in children), "the planner outlived its agent"
    finally:
        proc.kill()
        proc.wait(timeout=10)
        for c in children:
            if _alive(c):
                os.kill(c, signal.SIGKILL)
