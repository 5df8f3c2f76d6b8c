"""The planner process: the genetic algorithm off the agent's control loop.

One plan at a time in a separate, lower-priority process, so that the setpoint stream never
waits for the GA; the newest request wins, and a finished plan is taken by the control loop
at a later tick (:meth:`PlannerProcess.ready`), which is why a logged flight replays exactly.
:class:`Planner` is what the runtime needs of it, so a test can plan in-process or fail.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import multiprocessing
import os
import threading
import time
from collections.abc import Callable
from concurrent.futures import BrokenExecutor, Executor, Future, ProcessPoolExecutor
from typing import Protocol

from flightsw.core.messages import PlanMsg
from flightsw.core.planner import PlannerParams, PlanRequest, make_plan

log = logging.getLogger(__name__)


class Planner(Protocol):
    """What the agent runtime needs of its planner."""

    latency_ms: list[float]
    """Wall time of each plan made, request to result."""

    async def warm_up(self) -> None: ...

    @property
    def busy(self) -> bool: ...

    def request(self, req: PlanRequest) -> None: ...

    def ready(self) -> PlanMsg | None: ...

    def close(self) -> None: ...

    @property
    def failure(self) -> str | None: ...


def _plan_in_worker(request: PlanRequest, params: PlannerParams) -> PlanMsg:
    return make_plan(request, params, clock=time.perf_counter)


def _warm_up() -> None:
    """Run in the planner process at start: imports done before the first plan is needed."""


PLANNER_NICENESS = 10
"""The planner process yields the CPU to the control loops: when the whole swarm plans at
once on a small computer (or 8 vehicles share 2 cores in SITL), a planner at the loops'
priority stalls the setpoint stream for hundreds of milliseconds; a plan late by as much
still arrives seconds before the danger zone. (Not ``SCHED_IDLE``: side by side it bought
no setpoint timing on 8 vehicles sharing 2 cores, and a saturated computer would starve the
planner of the share that niceness still leaves it.)"""


def _planner_process_init(parent_pid: int) -> None:
    """Initializer of the planner process: a lower priority than the control loop, and an
    exit as soon as the agent is gone. An agent killed outright (SIGKILL, the OOM killer)
    cannot shut its pool down, and the planner would otherwise wait for work for ever."""
    if hasattr(os, "nice"):
        with contextlib.suppress(OSError):
            os.nice(PLANNER_NICENESS)
    threading.Thread(
        target=_exit_when_orphaned, args=(parent_pid,), name="orphan-watch", daemon=True
    ).start()


def _exit_when_orphaned(parent_pid: int, period_s: float = 0.5) -> None:
    while os.getppid() == parent_pid:
        time.sleep(period_s)
    os._exit(0)


MAX_RESTARTS = 3
"""A planner process that dies (killed, out of memory) is started again this many times; then
the vehicle flies on without its own plans, on those of its peers."""


def _new_pool() -> Executor:
    # spawn, not fork: the parent holds MAVSDK's and Zenoh's native threads.
    return ProcessPoolExecutor(
        1,
        mp_context=multiprocessing.get_context("spawn"),
        initializer=_planner_process_init,
        initargs=(os.getpid(),),
    )


class PlannerProcess:
    """The GA in its own process: one plan at a time, the newest request wins.

    If the process dies, the plan it was making is lost and the next request starts a new
    process (:data:`MAX_RESTARTS` times at most; :attr:`restarts`, :attr:`failure`). A plan
    that fails inside the GA is logged and skipped. Neither stops the control loop: the
    swarm's other vehicles propose plans too."""

    def __init__(self, params: PlannerParams, pool_factory: Callable[[], Executor] = _new_pool):
        self.params = params
        self._pool_factory = pool_factory
        self._pool = pool_factory()
        self._pending: Future[PlanMsg] | None = None
        self._queued: PlanRequest | None = None
        self.latency_ms: list[float] = []
        self._submitted_s = 0.0
        self.restarts = 0
        self.failure: str | None = None
        """Why this vehicle makes no plans of its own any more (None while it does)."""

    async def warm_up(self) -> None:
        """Start the process and import the planner there before the first plan is needed."""
        await asyncio.wrap_future(self._pool.submit(_warm_up))

    @property
    def busy(self) -> bool:
        return self._pending is not None

    def request(self, req: PlanRequest) -> None:
        if self._pending is None:
            self._submit(req)
        else:
            self._queued = req

    def _submit(self, req: PlanRequest) -> None:
        if self.failure is not None:
            return
        self._submitted_s = time.perf_counter()
        try:
            self._pending = self._pool.submit(_plan_in_worker, req, self.params)
        except (BrokenExecutor, RuntimeError) as exc:  # the process died since the last plan
            self._pending = None
            if self._restart(exc):
                self._submit(req)

    def _restart(self, exc: BaseException) -> bool:
        """A new process after the old one died; False (and :attr:`failure` set) after
        :data:`MAX_RESTARTS`."""
        with contextlib.suppress(Exception):
            self._pool.shutdown(wait=False, cancel_futures=True)
        if self.restarts >= MAX_RESTARTS:
            self.failure = f"planner process lost {self.restarts + 1} times ({exc!r})"
            log.error("%s; flying on the peers' plans", self.failure)
            return False
        self.restarts += 1
        log.error("planner process lost (%r); starting a new one", exc)
        self._pool = self._pool_factory()
        return True

    def ready(self) -> PlanMsg | None:
        """The finished plan, once (then the queued request, if any, starts)."""
        if self._pending is None or not self._pending.done():
            return None
        future, self._pending = self._pending, None
        self.latency_ms.append(1000.0 * (time.perf_counter() - self._submitted_s))
        plan = None
        try:
            plan = future.result()
        except BrokenExecutor as exc:  # died while planning: this plan is lost
            self._restart(exc)
        except Exception:
            log.exception("planner failed; the swarm's other plans still apply")
        if self._queued is not None:
            queued, self._queued = self._queued, None
            self._submit(queued)
        return plan

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
