"""Virtual time and fakes for the agent runtime: a whole flight in milliseconds.

:class:`VirtualTimeLoop` is an asyncio event loop whose clock jumps to the next timer when
nothing is ready, instead of waiting: ``asyncio.sleep``, ``wait_for`` and the runtime's tick
schedule all run on it. :class:`FakeAutopilot`, :class:`FakeBus`, :class:`FakeFlightLog` and
:class:`FakePlanner` stand in for MAVSDK, Zenoh, the MCAP writer and the planner process
through the runtime's own protocols.
"""

from __future__ import annotations

import asyncio
import selectors
from collections.abc import Callable, Coroutine
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from flightsw.adsb import AdsbReport
from flightsw.agent_runtime import AgentOptions, AgentRuntime
from flightsw.autopilot import AutopilotError, Telemetry
from flightsw.core.messages import PlanMsg
from flightsw.core.planner import PlanRequest
from flightsw.peer_bus import Inbox
from flightsw.scenario_file import load_scenario
from flightsw.wire import AgentStatusMsg, Command, CommandMsg, PeerMsg
from tests.conftest import SCENARIOS

EPOCH0_UNIX_S = 1_800_000_000.0
"""The wall clock at virtual time 0."""


class _JumpingSelector(selectors.DefaultSelector):
    def __init__(self, loop: VirtualTimeLoop) -> None:
        super().__init__()
        self._loop = loop

    def select(self, timeout: float | None = None):
        events = super().select(0)
        if events:
            return events
        if timeout is None:
            raise RuntimeError("virtual time: nothing is scheduled and nothing to read")
        self._loop.virtual_s += max(0.0, timeout)
        return []


class VirtualTimeLoop(asyncio.SelectorEventLoop):
    def __init__(self) -> None:
        self.virtual_s = 0.0
        super().__init__(selector=_JumpingSelector(self))

    def time(self) -> float:
        return self.virtual_s


def run_virtual(main: Callable[[], Coroutine[Any, Any, Any]]) -> Any:
    """Run ``main()`` on a fresh :class:`VirtualTimeLoop`."""
    with asyncio.Runner(loop_factory=VirtualTimeLoop) as runner:
        return runner.run(main())


def now_s() -> float:
    return asyncio.get_running_loop().time()


def wall_s() -> float:
    return EPOCH0_UNIX_S + now_s()


@dataclass
class FakeAutopilot:
    """A vehicle that goes where its setpoints say at once, on virtual time. ``refuse``
    names the calls that raise :class:`AutopilotError`; ``telemetry_lost`` stops telemetry."""

    refuse: set[str] = field(default_factory=set)
    telemetry_lost: bool = False
    mode: str = "disarmed"
    calls: list[tuple[float, str]] = field(default_factory=list)
    setpoints: list[tuple[float, np.ndarray, np.ndarray]] = field(default_factory=list)
    pos_ned_m: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vel_ned_m_s: np.ndarray = field(default_factory=lambda: np.zeros(3))
    _mode: tuple[str, float] | None = None

    def _call(self, name: str) -> None:
        self.calls.append((now_s(), name))
        if name in self.refuse:
            raise AutopilotError(f"autopilot refused {name}")

    def modes(self) -> list[str]:
        return [name for _, name in self.calls]

    async def connect(self, timeout_s: float) -> None:
        self._call("connect")

    async def prepare(self, origin_lla: tuple[float, float, float], timeout_s: float) -> None:
        self._call("prepare")

    async def apply_limits(self, max_speed_m_s: float, max_accel_m_s2: float) -> None:
        self._call("apply_limits")

    async def set_offboard_loss(self, action: str) -> None:
        self._call("set_offboard_loss")

    async def follow_traffic(self) -> None:
        self._call("follow_traffic")

    async def take_off(self, altitude_m: float, timeout_s: float) -> None:
        self._call("take_off")
        await asyncio.sleep(3.0)  # the climb
        self.pos_ned_m = np.array([*self.pos_ned_m[:2], -altitude_m])
        self.mode = "hold"

    async def start_offboard(self, timeout_s: float) -> None:
        self._call("start_offboard")
        self.mode = "offboard"

    async def send_setpoint(
        self,
        pos_ned_m: np.ndarray,
        vel_ned_m_s: np.ndarray,
        yaw_rad: float,
        acc_ned_m_s2: np.ndarray | None = None,
    ) -> None:
        self.setpoints.append((now_s(), np.array(pos_ned_m), np.array(vel_ned_m_s)))
        if self.mode == "offboard":
            self.pos_ned_m, self.vel_ned_m_s = np.array(pos_ned_m), np.array(vel_ned_m_s)

    def armed(self) -> bool | None:
        return self.mode not in ("disarmed", "landed")

    def flight_mode(self) -> tuple[str, float] | None:
        name = {"offboard": "OFFBOARD", "hold": "HOLD", "land": "LAND",
                "return": "RETURN_TO_LAUNCH"}.get(self.mode)  # fmt: skip
        if name is None:
            return None
        if self._mode is None or self._mode[0] != name:
            self._mode = (name, now_s())
        return self._mode

    def telemetry(self) -> Telemetry | None:
        if self.telemetry_lost:
            return None
        return Telemetry(self.pos_ned_m.copy(), self.vel_ned_m_s.copy(), received_s=now_s())

    def traffic(self) -> list[AdsbReport]:
        return []

    async def hold(self) -> None:
        self._call("hold")
        self.mode, self.vel_ned_m_s = "hold", np.zeros(3)

    async def land(self) -> None:
        self._call("land")
        self.mode = "land"

    async def return_to_launch(self) -> None:
        self._call("return_to_launch")
        self.mode = "return"

    async def wait_landed(self, timeout_s: float) -> bool:
        await asyncio.sleep(2.0)
        self.mode = "landed"
        return True

    async def close(self) -> None:
        self._call("close")


@dataclass
class FakeBus:
    """The swarm as one ground station: commands go in with :meth:`command`."""

    pending: list[CommandMsg] = field(default_factory=list)
    clock_offsets: dict[int, float] = field(default_factory=dict)
    """What :meth:`peer_clock_offsets` reports: this clock ahead of each peer's (s)."""
    published: list[PeerMsg] = field(default_factory=list)
    statuses: list[AgentStatusMsg] = field(default_factory=list)
    _seq: int = 0

    def command(self, command: Command, epoch_unix_s: float | None = None) -> CommandMsg:
        self._seq += 1
        msg = CommandMsg(seq=self._seq, command=command, epoch_unix_s=epoch_unix_s)
        self.pending.append(msg)
        return msg

    def publish(self, msg: PeerMsg) -> None:
        self.published.append(msg)

    def publish_status(self, status: AgentStatusMsg) -> None:
        self.statuses.append(status)

    def drain(self) -> Inbox:
        commands, self.pending = tuple(self.pending), []
        return Inbox(commands=commands)

    def alive_peers(self) -> frozenset[int]:
        return frozenset()

    def peer_clock_offsets(self) -> dict[int, float]:
        return dict(self.clock_offsets)

    @property
    def dropped(self) -> dict[str, int]:
        return {}

    def close(self) -> None:
        pass


@dataclass
class FakeFlightLog:
    ticks: list[tuple[Any, Any]] = field(default_factory=list)
    events: list[tuple[str, str, dict[str, object]]] = field(default_factory=list)

    def tick(self, inputs: Any, outputs: Any) -> None:
        self.ticks.append((inputs, outputs))

    def event(self, kind: str, text: str, **fields: object) -> None:
        self.events.append((kind, text, fields))

    def close(self) -> None:
        pass

    def kinds(self) -> list[str]:
        return [kind for kind, _, _ in self.events]


@dataclass
class FakePlanner:
    """A planner that makes no plans; ``failure`` says it has died."""

    failure: str | None = None
    requests: list[PlanRequest] = field(default_factory=list)
    latency_ms: list[float] = field(default_factory=list)

    async def warm_up(self) -> None:
        pass

    @property
    def busy(self) -> bool:
        return False

    def request(self, req: PlanRequest) -> None:
        self.requests.append(req)

    def ready(self) -> PlanMsg | None:
        return None

    def close(self) -> None:
        pass


@dataclass
class Flight:
    """One agent on virtual time with fakes around it."""

    runtime: AgentRuntime
    autopilot: FakeAutopilot
    bus: FakeBus
    log: FakeFlightLog

    @classmethod
    def make(cls, scenario: str = "demo_v3", autopilot: FakeAutopilot | None = None,
             planner: Any = None, vehicle_id: int = 1) -> Flight:  # fmt: skip
        options = AgentOptions(
            vehicle_id=vehicle_id,
            scenario=load_scenario(SCENARIOS / f"{scenario}.toml"),
            clock=wall_s,
            monotonic=now_s,
        )
        autopilot = autopilot or FakeAutopilot()
        bus, log = FakeBus(), FakeFlightLog()
        runtime = AgentRuntime(options, autopilot, bus, log, planner or FakePlanner())
        return cls(runtime, autopilot, bus, log)

    async def until(self, predicate: Callable[[], bool], timeout_s: float = 120.0) -> None:
        """Wait (virtual time) until ``predicate()`` holds; fail after ``timeout_s``."""
        end = now_s() + timeout_s
        while not predicate():
            if now_s() > end:
                raise AssertionError(f"not within {timeout_s} s (stage {self.runtime.stage})")
            await asyncio.sleep(0.05)

    async def airborne(self) -> None:
        await self.until(lambda: self.runtime.stage == "airborne")

    async def fly_mission(self, lead_s: float = 0.5) -> asyncio.Task:
        """Start the agent, and once it is airborne the mission ``lead_s`` from now; returns
        the agent's task when the mission has begun."""
        task = asyncio.create_task(self.runtime.run())
        await self.airborne()
        self.bus.command("start", epoch_unix_s=wall_s() + lead_s)
        await self.until(lambda: self.runtime.stage == "mission")
        return task
