"""Live progress of a full-stack run: one table, refreshed, instead of interleaved logs."""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping

from rich.console import Console, Group
from rich.live import Live
from rich.table import Table
from rich.text import Text

from flightsw.wire import AgentStatusMsg
from sitl.world import WorldStatusMsg


def _num(value: object, fmt: str = "{:.2f}") -> str:
    if isinstance(value, int | float) and math.isfinite(value):
        return fmt.format(value)
    return "-"


def render(
    title: str,
    world: WorldStatusMsg | None,
    agents: Mapping[int, AgentStatusMsg],
    size: int,
    note: str = "",
) -> Group:
    head = Text(title, style="bold")
    if world is not None:
        head.append(
            f"   t = {_num(world.t_s, '{:.1f}')} s"
            f"   leader {world.leader_id or '-'}"
            f"   d_rms {_num(world.d_rms_m)} m"
            f"   min separation {_num(world.min_separation_m)} m"
            f"   collisions {world.collisions}"
        )
    table = Table(box=None, pad_edge=False)
    for col in ("vehicle", "stage", "phase", "slot", "leader", "d_rms [m]", "detail"):
        table.add_column(col)
    for vid in range(1, size + 1):
        st = agents.get(vid)
        if st is None:
            table.add_row(str(vid), "(not heard)", "", "", "", "", "")
            continue
        age = time.time() - st.t_unix_s
        stage = st.stage if age < 3.0 else f"{st.stage} (silent {age:.0f} s)"
        table.add_row(
            str(vid),
            stage,
            st.phase,
            str(st.slot) if st.slot >= 0 else "",
            str(st.leader_id or ""),
            _num(st.d_rms_m),
            st.detail[:60],
        )
    parts: list = [head, table]
    if note:
        parts.append(Text(note, style="dim"))
    return Group(*parts)


class Progress:
    """A live table on a terminal; plain lines every few seconds otherwise (CI, pipes)."""

    def __init__(self, title: str, size: int, console: Console | None = None) -> None:
        self.title = title
        self.size = size
        self.console = console or Console(file=sys.stdout)
        if not self.console.is_terminal:
            self.console.width = 200  # one line per update in a log file or pipe
        self._live: Live | None = None
        self._last_line_s = 0.0

    def __enter__(self) -> Progress:
        if self.console.is_terminal:
            self._live = Live(console=self.console, refresh_per_second=4, transient=False)
            self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live is not None:
            self._live.__exit__(None, None, None)

    def update(
        self, world: WorldStatusMsg | None, agents: Mapping[int, AgentStatusMsg], note: str = ""
    ) -> None:
        if self._live is not None:
            self._live.update(render(self.title, world, agents, self.size, note))
            return
        now = time.monotonic()
        if now - self._last_line_s < 5.0:
            return
        self._last_line_s = now
        stages = ",".join(f"{vid}:{a.stage}/{a.phase or '-'}" for vid, a in sorted(agents.items()))
        if world is None:
            head = "t=- s leader=- d_rms=- min_sep=-"
        else:
            head = (
                f"t={_num(world.t_s, '{:.1f}')} s leader={world.leader_id}"
                f" d_rms={_num(world.d_rms_m)} min_sep={_num(world.min_separation_m)}"
            )
        self.console.print(f"[{self.title}] {head} {stages} {note}", highlight=False)

    def say(self, text: str) -> None:
        self.console.print(text, highlight=False)
