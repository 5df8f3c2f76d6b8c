"""Port blocks for processes started on one machine: a block is free now and keeps clear of
the ports already handed to processes that have not bound them yet."""

from __future__ import annotations

import sitl.free_ports as free_ports
from sitl.free_ports import free_udp_block


class Draws:
    """``random.SystemRandom`` drawing the given block starts in turn."""

    def __init__(self, bases: list[int]) -> None:
        self.bases = list(bases)

    def choice(self, spans):
        return spans[0]

    def randint(self, low: int, high: int) -> int:
        return self.bases.pop(0)


def test_a_block_that_would_overlap_ports_handed_out_is_not_taken(monkeypatch):
    low = free_udp_block(40)  # 40 ports free now, outside the ephemeral range
    handed_out = set(range(low, low + 7))
    # The first draw overlaps the ports handed out by its last two, the second does not.
    monkeypatch.setattr(free_ports.random, "SystemRandom", lambda: Draws([low + 5, low + 20]))
    assert free_udp_block(7, avoid=handed_out) == low + 20
    monkeypatch.setattr(free_ports.random, "SystemRandom", lambda: Draws([low + 5, low + 20]))
    assert free_udp_block(7) == low + 5
