"""The simulated world of a full-stack run: obstacles, sensors and the referee, over Zenoh.

In the full stack every vehicle is an agent process flying a (mock or PX4 SITL) autopilot; what
the fast simulator does in-process for the world around them, this process does on the bus:

* it reads each vehicle's ground truth: the mock autopilot's ``sim/<swarm>/truth/<id>``
  (``backend="mock"``) or, for PX4 SITL where nothing publishes truth, the agents' own
  :class:`~flightsw.core.messages.StateMsg` (``backend="px4"``);
* it waits for the ground station's ``start`` command, whose epoch is mission time 0 for
  every agent and for the world (``t_s = time.time() - epoch``): the obstacles start moving
  then, as they do at t = 0 in the fast simulator;
* it emulates each vehicle's obstacle sensor with the fast simulator's model and seed, and
  publishes each vehicle's returns to ``sim/<swarm>/sensor/<id>`` for that vehicle's agent;
* it runs the same referee on truth at :data:`TICK_RATE_HZ`, with the phase and slot each
  agent publishes (leader = the holder of slot 0), and when the referee declares the mission
  complete, or at the scenario's time limit, or when stopped, it returns the same
  :class:`~sitl.result.SimResult` as the fast simulator;
* it publishes its progress (:class:`WorldStatusMsg`) on ``sim/<swarm>/world`` at
  :data:`STATUS_RATE_HZ`.

The world cannot see inside the agents: the metrics that need their diagnostics (track
errors, threats, plan epochs and latencies, safety interventions, dropped messages) stay
empty or zero in its result until the launcher fills them from the agents' flight logs
(:mod:`sitl.log_metrics`); ``messages_sent`` counts the sensor returns it published.
:class:`WorldModel` is the world without I/O; :class:`ZenohWorld` connects it to the bus.
"""

from __future__ import annotations

import contextlib
import logging
import math
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Literal

import msgspec
import numpy as np
import zenoh

from flightsw.core.agent import Mission
from flightsw.core.config import Scenario
from flightsw.core.messages import WIRE_VERSION, DetectionMsg, StateMsg
from flightsw.core.validate import check_message
from flightsw.keys import (
    alive_key,
    command_key,
    id_from_key,
    sensor_key,
    state_key,
    truth_key,
    world_key,
)
from flightsw.wire import (
    MAX_PAYLOAD_BYTES,
    Rejected,
    decode_command,
    decode_peer,
    encode,
    start_epoch_problem,
)
from sitl.mock_autopilot.truth import decode_truth
from sitl.obstacles import ObstacleWorld
from sitl.result import SimResult
from sitl.scoring import MissionScorer, TransportStats
from sitl.sensor import SensorEmulator

log = logging.getLogger(__name__)

Backend = Literal["mock", "px4"]
TICK_RATE_HZ = 20.0
STATUS_RATE_HZ = 2.0


class WorldStatusMsg(msgspec.Struct, frozen=True, kw_only=True, tag="world"):
    """The world's progress, for the launcher's live display. Distances in m."""

    v: int = WIRE_VERSION
    t_unix_s: float
    started: bool
    t_s: float | None
    """Mission time (None before the start)."""
    time_limit_s: float
    completed: bool
    done: bool
    """The world has finished (completed, time limit or stopped) and written its result."""
    vehicles_seen: int
    """Vehicles whose ground truth has arrived."""
    min_separation_m: float | None
    min_obstacle_clearance_m: float | None
    d_rms_m: float | None
    leader_id: int
    collisions: int
    phases: tuple[str, ...]
    """Each vehicle's phase as its agent reports it ("" before its first state)."""
    obstacles_ne_m: tuple[tuple[float, float], ...]


_status_decoder = msgspec.json.Decoder(WorldStatusMsg)


def decode_world_status(payload: bytes) -> WorldStatusMsg | Rejected:
    if len(payload) > MAX_PAYLOAD_BYTES:
        return Rejected("oversized")
    try:
        return _status_decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError, ValueError, RecursionError):
        return Rejected("malformed")


@dataclass(frozen=True)
class Truth:
    """One vehicle's true position and velocity, swarm frame (NED, m and m/s)."""

    pos_ned_m: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


class WorldModel:
    """Obstacles, sensors and referee of one mission, fed truth at each tick (no I/O)."""

    def __init__(self, scenario: Scenario) -> None:
        self.scenario = scenario
        self.n = scenario.swarm.size
        self.mission = Mission.from_scenario(scenario)
        self.obstacles = ObstacleWorld.from_config(scenario.obstacles)
        self.emulate_sensor = scenario.sensor.source == "emulated"
        """Under ``adsb`` the vehicles' autopilots report the obstacles, not the world."""
        self.scorer = MissionScorer(scenario, self.mission, self.obstacles)
        self.sensor = SensorEmulator(
            scenario.sensor, self.n, np.random.default_rng([scenario.method.seed, 4])
        )
        self._headings = np.full(self.n, self.mission.heading_rad)
        self._last_t: float | None = None
        self._last_vel: np.ndarray | None = None
        self.t_s: float | None = None
        self.d_rms_m: float = math.nan
        self.leader_id = 0
        self.phases: tuple[str, ...] = ("",) * self.n
        self.detections_sent = 0
        self.skipped_ticks = 0
        """Ticks without the truth of every vehicle."""

    @property
    def time_limit_s(self) -> float:
        return self.scenario.mission.time_limit_s

    @property
    def done(self) -> bool:
        return self.scorer.completed or (self.t_s is not None and self.t_s >= self.time_limit_s)

    def tick(
        self,
        t_s: float,
        truth: Mapping[int, Truth],
        states: Mapping[int, StateMsg],
        active_ids: frozenset[int] | None = None,
    ) -> list[DetectionMsg]:
        """Mission time ``t_s``: vehicle ``id``'s truth and latest state by id (1..n);
        ``active_ids`` the vehicles still flying (None: all). Returns the sensor returns
        of this instant, each for its ``sender_id``'s agent."""
        ids = range(1, self.n + 1)
        if any(i not in truth for i in ids) or (active_ids is not None and not active_ids):
            self.skipped_ticks += 1
            return []
        pos = np.array([truth[i].pos_ned_m for i in ids], dtype=float)
        vel = np.array([truth[i].vel_ned_m_s for i in ids], dtype=float)
        if self._last_vel is None or self._last_t is None or t_s <= self._last_t:
            acc = np.zeros_like(vel)
        else:
            acc = (vel - self._last_vel) / (t_s - self._last_t)
        self._last_t, self._last_vel, self.t_s = t_s, vel, t_s

        detections: list[DetectionMsg] = []
        if self.emulate_sensor and self.sensor.due(t_s):
            obstacles_now = self.obstacles.positions_ne_m(t_s)
            scan = self.sensor.scan(
                t_s, pos[:, :2], vel[:, :2], self._headings, obstacles_now,
                self.obstacles.radii_m, pos[:, :2], self.obstacles.bands_m,
            )  # fmt: skip
            for i in range(self.n):
                self.scorer.saw(t_s, i, scan.labels[i])
                detections.extend(scan.detections[i])
        self.detections_sent += len(detections)

        self.phases = tuple(states[i].phase if i in states else "" for i in ids)
        slots = [states[i].slot if i in states else i - 1 for i in ids]
        holders = [
            i
            for i in ids
            if i in states and states[i].slot == 0 and (active_ids is None or i in active_ids)
        ]
        self.leader_id = min(holders) if holders else 0
        active = np.array([active_ids is None or i in active_ids for i in ids], dtype=bool)
        self.d_rms_m = self.scorer.observe(
            t_s, pos, vel, acc, list(self.phases), [self.leader_id] * self.n, slots, active
        )
        return detections

    def status(self, t_unix_s: float, started: bool, vehicles_seen: int) -> WorldStatusMsg:
        referee = self.scorer.referee
        t = self.t_s if self.t_s is not None else 0.0
        return WorldStatusMsg(
            t_unix_s=t_unix_s,
            started=started,
            t_s=self.t_s,
            time_limit_s=self.time_limit_s,
            completed=self.scorer.completed,
            done=False,
            vehicles_seen=vehicles_seen,
            min_separation_m=_finite_or_none(referee.min_separation_seen_m),
            min_obstacle_clearance_m=_finite_or_none(referee.min_obstacle_clearance_m),
            d_rms_m=_finite_or_none(self.d_rms_m),
            leader_id=self.leader_id,
            collisions=referee.collisions,
            phases=self.phases,
            obstacles_ne_m=tuple((float(n), float(e)) for n, e in self.obstacles.positions_ne_m(t)),
        )

    def result(self, wall_s: float) -> SimResult:
        return self.scorer.result(
            TransportStats(sim_wall_s=wall_s, messages_sent=self.detections_sent)
        )


class ZenohWorld:
    """:class:`WorldModel` on a Zenoh session: truth, states, commands and presence in;
    sensor returns and status out. The session stays the caller's."""

    def __init__(
        self,
        session: zenoh.Session,
        scenario: Scenario,
        swarm: str,
        backend: Backend = "mock",
        clock: Callable[[], float] = time.time,
    ) -> None:
        if backend not in ("mock", "px4"):
            raise ValueError(f"backend {backend!r}: mock or px4")
        self.model = WorldModel(scenario)
        self.swarm = swarm
        self.backend = backend
        self._clock = clock
        self._lock = threading.Lock()
        self._truth: dict[int, Truth] = {}
        self._states: dict[int, StateMsg] = {}
        self._seen_alive: set[int] = set()
        self._left: set[int] = set()
        self.epoch_unix_s: float | None = None
        self.dropped: Counter[str] = Counter()
        self._sensor_pubs = {
            i: session.declare_publisher(sensor_key(swarm, i)) for i in range(1, self.model.n + 1)
        }
        self._status_pub = session.declare_publisher(world_key(swarm))
        self._subs = [
            session.declare_subscriber(state_key(swarm, "*"), self._guard(self._on_state)),
            session.declare_subscriber(command_key(swarm), self._guard(self._on_command)),
            session.liveliness().declare_subscriber(
                alive_key(swarm, "*"), self._guard(self._on_alive), history=True
            ),
        ]
        if backend == "mock":
            self._subs.append(
                session.declare_subscriber(truth_key(swarm, "*"), self._guard(self._on_truth))
            )

    # -- the loop ----------------------------------------------------------------------------

    def run(self, stop: threading.Event) -> SimResult:
        """Wait for ``start``, then tick until done or ``stop`` is set; the result so far."""
        wall0 = time.perf_counter()
        next_status = time.monotonic()
        next_tick = time.monotonic()
        announced = False
        while not stop.is_set() and not self.model.done:
            now = time.monotonic()
            with self._lock:
                epoch = self.epoch_unix_s
                truth = dict(self._truth)
                states = dict(self._states)
                gone = frozenset(self._left)
            if epoch is not None:
                if not announced:
                    log.info("mission started, epoch %.3f", epoch)
                    announced = True
                active = frozenset(range(1, self.model.n + 1)) - gone
                for det in self.model.tick(self._clock() - epoch, truth, states, active):
                    self._sensor_pubs[det.sender_id].put(encode(det))
            if now >= next_status:
                next_status += 1.0 / STATUS_RATE_HZ
                self._publish_status(done=False, vehicles_seen=len(truth))
            next_tick += 1.0 / TICK_RATE_HZ
            stop.wait(max(0.0, next_tick - time.monotonic()))  # the tick clock, not a sync
        with self._lock:
            seen = len(self._truth)
        result = self.model.result(time.perf_counter() - wall0)
        self._publish_status(done=True, vehicles_seen=seen)
        if self.model.skipped_ticks:
            log.warning("%d tick(s) without the truth of every vehicle", self.model.skipped_ticks)
        return result

    def close(self) -> None:
        for entity in (*self._subs, *self._sensor_pubs.values(), self._status_pub):
            with contextlib.suppress(zenoh.ZError):  # the session was closed first
                entity.undeclare()

    def _publish_status(self, done: bool, vehicles_seen: int) -> None:
        status = self.model.status(self._clock(), self.epoch_unix_s is not None, vehicles_seen)
        if done:
            status = msgspec.structs.replace(status, done=True)
        self._status_pub.put(encode(status))

    # -- zenoh callbacks (zenoh threads) -----------------------------------------------------

    def _guard(self, callback: Callable[[zenoh.Sample], None]) -> Callable[[zenoh.Sample], None]:
        def guarded(sample: zenoh.Sample) -> None:
            try:
                callback(sample)
            except Exception:  # a callback must never raise into zenoh
                with self._lock:
                    self.dropped["callback_error"] += 1
                log.exception("world: error handling %s", sample.key_expr)

        return guarded

    def _drop(self, reason: str) -> None:
        with self._lock:
            self.dropped[reason] += 1

    def _on_truth(self, sample: zenoh.Sample) -> None:
        key_id = id_from_key(str(sample.key_expr))
        if key_id is None or not 1 <= key_id <= self.model.n:
            return self._drop("wrong_key")
        if len(sample.payload) > MAX_PAYLOAD_BYTES:
            return self._drop("oversized")
        try:
            msg = decode_truth(sample.payload.to_bytes())
        except (msgspec.DecodeError, msgspec.ValidationError):
            return self._drop("malformed")
        if msg.id != key_id:
            return self._drop("key_sender_mismatch")
        if not all(map(math.isfinite, (*msg.pos_ned_m, *msg.vel_ned_m_s))):
            return self._drop("non_finite")
        with self._lock:
            self._truth[key_id] = Truth(msg.pos_ned_m, msg.vel_ned_m_s)
        return None

    def _on_state(self, sample: zenoh.Sample) -> None:
        key_id = id_from_key(str(sample.key_expr))
        if len(sample.payload) > MAX_PAYLOAD_BYTES:
            return self._drop("oversized")
        msg = decode_peer(sample.payload.to_bytes())
        if isinstance(msg, Rejected):
            return self._drop(msg.reason)
        if not isinstance(msg, StateMsg) or key_id is None:
            return self._drop("wrong_key")
        if msg.sender_id != key_id:
            return self._drop("key_sender_mismatch")
        reason = check_message(msg, self.model.n, 0)
        if reason is not None:
            return self._drop(reason)
        with self._lock:
            old = self._states.get(key_id)
            if old is None or msg.t_s >= old.t_s:
                self._states[key_id] = msg
                if self.backend == "px4":
                    self._truth[key_id] = Truth(msg.pos_ned_m, msg.vel_ned_m_s)
        return None

    def _on_command(self, sample: zenoh.Sample) -> None:
        if len(sample.payload) > MAX_PAYLOAD_BYTES:
            return self._drop("oversized")
        cmd = decode_command(sample.payload.to_bytes())
        if isinstance(cmd, Rejected):
            return self._drop(cmd.reason)
        if cmd.command != "start" or cmd.target_id != 0:
            return None
        epoch = cmd.epoch_unix_s
        if epoch is None:
            epoch = self._clock()
        problem = start_epoch_problem(epoch, self._clock())
        if problem is not None:
            log.warning("start refused: %s", problem)
            return self._drop("start_refused")
        with self._lock:
            if self.epoch_unix_s is None:
                self.epoch_unix_s = epoch
            elif epoch != self.epoch_unix_s:
                log.warning("a second start (epoch %.3f) ignored: the mission runs", epoch)
        return None

    def _on_alive(self, sample: zenoh.Sample) -> None:
        vid = id_from_key(str(sample.key_expr))
        if vid is None or not 1 <= vid <= self.model.n:
            return None
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                self._seen_alive.add(vid)
                self._left.discard(vid)
            elif vid in self._seen_alive:
                # The agent is gone: its vehicle no longer counts for the referee, as a
                # vehicle taken out of the fast simulator.
                self._left.add(vid)
                log.warning("agent %d left", vid)
        return None


class WorldWatcher:
    """The launcher's view of a running world: its latest :class:`WorldStatusMsg`.

    A status seen means the world's subscribers are declared (it declares them before it
    first reports), so a ``start`` sent after :meth:`wait` returned a status is heard.
    """

    def __init__(self, session: zenoh.Session, swarm: str) -> None:
        self._changed = threading.Condition()
        self._latest: WorldStatusMsg | None = None
        self.dropped: Counter[str] = Counter()
        self._sub = session.declare_subscriber(world_key(swarm), self._on_status)

    def latest(self) -> WorldStatusMsg | None:
        with self._changed:
            return self._latest

    def wait(
        self, predicate: Callable[[WorldStatusMsg], bool], timeout_s: float
    ) -> WorldStatusMsg | None:
        """The first status (latest first) for which ``predicate`` holds, None on timeout."""
        with self._changed:
            ok = self._changed.wait_for(
                lambda: self._latest is not None and predicate(self._latest), timeout_s
            )
            return self._latest if ok else None

    def close(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._sub.undeclare()

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode_world_status(sample.payload.to_bytes())
            with self._changed:
                if isinstance(msg, Rejected):
                    self.dropped[msg.reason] += 1
                else:
                    self._latest = msg
                    self._changed.notify_all()
        except Exception:  # a callback must never raise into zenoh
            log.exception("world watcher: error handling %s", sample.key_expr)
