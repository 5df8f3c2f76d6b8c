"""In-memory peer bus of the fast simulator: broadcast with latency, jitter and loss.

Stands in for Zenoh: a message a vehicle publishes reaches each other vehicle after the
configured latency (plus uniform jitter), unless it is lost (independently per recipient).
Seeded, so a run is deterministic. :meth:`InMemoryBus.endpoint` is one vehicle's end of it
with the agent runtime's :class:`~flightsw.peer_bus.PeerBus` interface.
"""

from __future__ import annotations

import heapq
import itertools
from collections.abc import Callable
from typing import Any

import numpy as np

from flightsw.peer_bus import Inbox
from flightsw.wire import AgentStatusMsg, PeerMsg


class InMemoryBus:
    def __init__(
        self,
        n: int,
        latency_s: float = 0.0,
        loss: float = 0.0,
        jitter_s: float = 0.0,
        rng: np.random.Generator | None = None,
    ) -> None:
        self.n = n
        self.latency_s = latency_s
        self.loss = loss
        self.jitter_s = jitter_s
        self._rng = rng if rng is not None else np.random.default_rng(0)
        self._queue: list[tuple[float, int, int, Any, np.ndarray]] = []
        self._seq = itertools.count()
        self._inbox: list[list[Any]] = [[] for _ in range(n)]
        self._down: set[int] = set()
        self.sent = 0
        self.delivered = 0
        self.lost = 0

    def publish(self, t_s: float, sender: int, msg: Any) -> None:
        """Broadcast ``msg`` from vehicle index ``sender`` (0-based) at time ``t_s``."""
        if sender in self._down:
            return
        self.sent += 1
        keep = np.ones(self.n, dtype=bool)
        keep[sender] = False
        if self.loss > 0.0:
            dropped = self._rng.random(self.n) < self.loss
            dropped[sender] = False
            self.lost += int(dropped.sum())
            keep &= ~dropped
        delay = self.latency_s
        if self.jitter_s > 0.0:
            delay += float(self._rng.uniform(0.0, self.jitter_s))
        heapq.heappush(self._queue, (t_s + delay, next(self._seq), sender, msg, keep))

    def deliver(self, t_s: float) -> None:
        """Move every message due by ``t_s`` into the recipients' inboxes."""
        q = self._queue
        while q and q[0][0] <= t_s:
            _, _, _, msg, keep = heapq.heappop(q)
            for r in np.flatnonzero(keep):
                if r not in self._down:
                    self._inbox[r].append(msg)
                    self.delivered += 1

    def receive(self, index: int) -> tuple[Any, ...]:
        """Messages delivered to vehicle ``index`` since its last call."""
        box = self._inbox[index]
        self._inbox[index] = []
        return tuple(box)

    def is_down(self, index: int) -> bool:
        return index in self._down

    def take_down(self, index: int) -> None:
        """Vehicle ``index`` leaves: it neither sends nor receives from now on."""
        self._down.add(index)

    def endpoint(self, index: int, clock: Callable[[], float]) -> BusEndpoint:
        """Vehicle ``index``'s end of the bus, publishing at ``clock()`` (mission time)."""
        return BusEndpoint(self, index, clock)


class BusEndpoint:
    """One vehicle's end of an :class:`InMemoryBus`, as a :class:`flightsw.peer_bus.PeerBus`:
    what it publishes is broadcast at the clock's time, :meth:`drain` hands over what has
    been delivered to it. No ground station and no liveliness here: the fast simulator
    starts every vehicle at once and takes them down itself."""

    def __init__(self, medium: InMemoryBus, index: int, clock: Callable[[], float]) -> None:
        self.medium = medium
        self.index = index
        self._clock = clock
        self.statuses: list[AgentStatusMsg] = []

    def publish(self, msg: PeerMsg) -> None:
        self.medium.publish(self._clock(), self.index, msg)

    def publish_status(self, status: AgentStatusMsg) -> None:
        self.statuses.append(status)

    def drain(self) -> Inbox:
        return Inbox(messages=self.medium.receive(self.index))

    def alive_peers(self) -> frozenset[int]:
        """The other vehicles not taken down."""
        n = self.medium.n
        return frozenset(i + 1 for i in range(n) if i != self.index and not self.medium.is_down(i))

    def peer_clock_offsets(self) -> dict[int, float]:
        """Every vehicle here shares one clock."""
        return {}

    @property
    def dropped(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass
