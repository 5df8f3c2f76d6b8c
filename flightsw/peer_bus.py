"""The peer bus over Zenoh: what one agent sends to and hears from its swarm.

An agent publishes its state, detections and plans under its own id and collects, between two
control ticks, everything its peers published, the returns of its own sensor (from the
simulated world, or from an onboard perception node on ``perception/<id>``), the ground
station's commands and who joined or left (liveliness tokens).
Zenoh calls the subscribers on its own threads; they only decode, check the key and append
under a lock, and :meth:`ZenohPeerBus.drain` hands the lot to the control loop.

The transport checks what the decision code cannot: the size, the encoding, the key the
message came on (type and id must match the message, so a process cannot speak for another
vehicle without it showing). Content (finite numbers, ranges, known senders) is checked later
by :func:`flightsw.core.validate.check_message`. A hostile payload is dropped and counted, and
no callback ever raises.

:class:`GroundStation` is the operator's end: commands out, agent status and presence in.
"""

from __future__ import annotations

import contextlib
import logging
import math
import statistics
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import Protocol

import zenoh

from flightsw.core.messages import DetectionMsg, PlanMsg, StateMsg
from flightsw.keys import (
    alive_key,
    command_key,
    detection_key,
    id_from_key,
    perception_key,
    plan_key,
    sensor_key,
    state_key,
    status_key,
)
from flightsw.wire import (
    MAX_PAYLOAD_BYTES,
    AgentStatusMsg,
    Command,
    CommandMsg,
    PeerMsg,
    Rejected,
    command_problem,
    decode_command,
    decode_peer,
    decode_status,
    encode,
)

log = logging.getLogger(__name__)

MAX_QUEUED = 10_000
"""Messages kept between two drains; beyond, the oldest go (counted as ``overflow``)."""
CLOCK_SAMPLES = 5
"""Status reports per peer whose time stamps give its clock's offset (their median)."""
REFUSALS_LOGGED = 5
"""Refused commands logged one by one per reason; after that every 100th (all are counted)."""


@dataclass(frozen=True)
class Inbox:
    """Everything received since the previous :meth:`PeerBus.drain`, in arrival order: the
    order of one sender's messages on one key is kept, the order across keys is not."""

    messages: tuple[PeerMsg, ...] = ()
    """Peer messages from the other vehicles, decoded but not yet checked for content."""
    own_detections: tuple[DetectionMsg, ...] = ()
    """Returns of this vehicle's own sensor."""
    commands: tuple[CommandMsg, ...] = ()
    """Ground-station commands for this vehicle or for all, each once."""
    joined: tuple[int, ...] = ()
    """Vehicle ids whose liveliness token appeared."""
    left: tuple[int, ...] = ()
    """Vehicle ids whose liveliness token vanished (left, crashed or cut off)."""


class PeerBus(Protocol):
    """One agent's connection to its swarm."""

    def publish(self, msg: PeerMsg) -> None: ...

    def publish_status(self, status: AgentStatusMsg) -> None: ...

    def drain(self) -> Inbox: ...

    def alive_peers(self) -> frozenset[int]: ...

    def peer_clock_offsets(self) -> dict[int, float]: ...

    @property
    def dropped(self) -> dict[str, int]: ...

    def close(self) -> None: ...


class _Declared(Protocol):
    """A Zenoh publisher, subscriber or liveliness token, undeclared on close."""

    def undeclare(self) -> object: ...


_KIND_OF_KEY = {"state": StateMsg, "detection": DetectionMsg, "plan": PlanMsg}


def _payload(sample: zenoh.Sample) -> bytes | None:
    """The payload's bytes, or None (without copying) when it is too large to read."""
    if len(sample.payload) > MAX_PAYLOAD_BYTES:
        return None
    return sample.payload.to_bytes()


class ZenohPeerBus:
    """:class:`PeerBus` of vehicle ``vehicle_id`` (1..``swarm_size``) on an open session.

    The session stays the caller's: :meth:`close` undeclares what the bus declared and leaves
    the session open.
    """

    def __init__(
        self,
        session: zenoh.Session,
        swarm: str,
        vehicle_id: int,
        swarm_size: int,
        clock: Callable[[], float] = time.time,
    ):
        """``clock``: the wall clock commands are judged by (Unix seconds)."""
        if not 1 <= vehicle_id <= swarm_size:
            raise ValueError(f"vehicle id {vehicle_id} outside 1..{swarm_size}")
        self.swarm = swarm
        self.vehicle_id = vehicle_id
        self.swarm_size = swarm_size
        self._session = session
        self._lock = threading.Lock()
        self._messages: deque[PeerMsg] = deque()
        self._own_detections: deque[DetectionMsg] = deque()
        self._commands: list[CommandMsg] = []
        self._clock = clock
        self._last_seq = 0
        """The sequence number of the last command taken (0: none yet)."""
        self._joined: list[int] = []
        self._left: list[int] = []
        self._alive: set[int] = set()
        self._clock_offsets: dict[int, deque[float]] = {}
        self._dropped: Counter[str] = Counter()
        self.received = 0
        """Peer messages accepted by the transport (all time)."""
        self._closed = False

        remote = zenoh.Locality.REMOTE
        self._pubs = {
            StateMsg: session.declare_publisher(state_key(swarm, vehicle_id)),
            DetectionMsg: session.declare_publisher(detection_key(swarm, vehicle_id)),
            PlanMsg: session.declare_publisher(plan_key(swarm, vehicle_id)),
        }
        self._status_pub = session.declare_publisher(status_key(swarm, vehicle_id))
        self._subs = [
            session.declare_subscriber(
                f"flightsw/{swarm}/{kind}/*", self._guard(self._on_peer), allowed_origin=remote
            )
            for kind in _KIND_OF_KEY
        ]
        self._subs.extend(
            session.declare_subscriber(key(swarm, vehicle_id), self._guard(self._on_sensor))
            for key in (sensor_key, perception_key)  # the world's emulation, a real node's
        )
        self._subs.append(
            session.declare_subscriber(command_key(swarm), self._guard(self._on_command))
        )
        self._subs.append(
            session.declare_subscriber(
                status_key(swarm, "*"), self._guard(self._on_status), allowed_origin=remote
            )
        )
        self._subs.append(
            session.liveliness().declare_subscriber(
                alive_key(swarm, "*"), self._guard(self._on_alive), history=True
            )
        )
        # The token last: whoever sees it has also seen the subscribers above declared (one
        # session's declarations reach a peer in order), so a command sent on seeing it is heard.
        self._token = session.liveliness().declare_token(alive_key(swarm, vehicle_id))

    # -- sending ---------------------------------------------------------------------------

    def publish(self, msg: PeerMsg) -> None:
        """Send own state, detection or plan (``msg.sender_id`` must be this vehicle)."""
        if msg.sender_id != self.vehicle_id:
            raise ValueError(f"vehicle {self.vehicle_id} cannot send as {msg.sender_id}")
        payload = encode(msg)
        if len(payload) > MAX_PAYLOAD_BYTES:
            raise ValueError(f"{type(msg).__name__} of {len(payload)} bytes exceeds the limit")
        if not self._closed:
            self._pubs[type(msg)].put(payload)

    def publish_status(self, status: AgentStatusMsg) -> None:
        if status.sender_id != self.vehicle_id:
            raise ValueError(f"vehicle {self.vehicle_id} cannot report as {status.sender_id}")
        if not self._closed:
            self._status_pub.put(encode(status))

    # -- receiving -------------------------------------------------------------------------

    def drain(self) -> Inbox:
        with self._lock:
            inbox = Inbox(
                tuple(self._messages),
                tuple(self._own_detections),
                tuple(self._commands),
                tuple(self._joined),
                tuple(self._left),
            )
            self._messages.clear()
            self._own_detections.clear()
            self._commands.clear()
            self._joined.clear()
            self._left.clear()
        return inbox

    def alive_peers(self) -> frozenset[int]:
        """Other vehicles whose liveliness token is present now."""
        with self._lock:
            return frozenset(self._alive)

    def peer_clock_offsets(self) -> dict[int, float]:
        """Per peer heard: how far this computer's clock is ahead of the peer's (s), the
        median over its last :data:`CLOCK_SAMPLES` status reports (the bus's latency
        included)."""
        with self._lock:
            return {vid: statistics.median(d) for vid, d in self._clock_offsets.items()}

    @property
    def dropped(self) -> dict[str, int]:
        """Payloads the transport dropped, by reason: ``oversized``, ``malformed`` (not JSON
        of a peer message), ``wrong_key`` (a key without a vehicle id, or a message of another
        type than its key says), ``key_sender_mismatch`` (the key's id is not the sender's),
        ``own_echo`` (another process publishing as this vehicle), ``overflow``, ``duplicate``
        (a command already taken) and ``callback_error`` (a bug, logged)."""
        with self._lock:
            return dict(self._dropped)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        entities: tuple[_Declared, ...] = (
            self._token,
            *self._subs,
            *self._pubs.values(),
            self._status_pub,
        )
        for entity in entities:
            with contextlib.suppress(zenoh.ZError):  # the session was closed first
                entity.undeclare()

    # -- zenoh callbacks (zenoh threads) ---------------------------------------------------

    def _guard(self, callback: Callable[[zenoh.Sample], None]) -> Callable[[zenoh.Sample], None]:
        def guarded(sample: zenoh.Sample) -> None:
            try:
                callback(sample)
            except Exception:  # a callback must never raise into zenoh
                self._drop("callback_error")
                log.exception("vehicle %d: error handling %s", self.vehicle_id, sample.key_expr)

        return guarded

    def _drop(self, reason: str) -> None:
        with self._lock:
            self._dropped[reason] += 1

    def _push(self, queue: deque, item: object) -> None:
        """Append under the lock held by the caller, bounded."""
        if len(queue) >= MAX_QUEUED:
            queue.popleft()
            self._dropped["overflow"] += 1
        queue.append(item)

    def _on_peer(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        kind, key_id = key.rsplit("/", 2)[-2], id_from_key(key)
        if key_id is None or kind not in _KIND_OF_KEY:
            return self._drop("wrong_key")
        payload = _payload(sample)
        msg = decode_peer(payload) if payload is not None else Rejected("oversized")
        if isinstance(msg, Rejected):
            return self._drop(msg.reason)
        if not isinstance(msg, _KIND_OF_KEY[kind]):
            return self._drop("wrong_key")
        if msg.sender_id != key_id:
            return self._drop("key_sender_mismatch")
        if key_id == self.vehicle_id:
            return self._drop("own_echo")
        with self._lock:
            self.received += 1
            self._push(self._messages, msg)

    def _on_sensor(self, sample: zenoh.Sample) -> None:
        payload = _payload(sample)
        msg = decode_peer(payload) if payload is not None else Rejected("oversized")
        if isinstance(msg, Rejected):
            return self._drop(msg.reason)
        if not isinstance(msg, DetectionMsg):
            return self._drop("wrong_key")
        if msg.sender_id != self.vehicle_id:
            return self._drop("key_sender_mismatch")
        with self._lock:
            self._push(self._own_detections, msg)

    def _on_command(self, sample: zenoh.Sample) -> None:
        payload = _payload(sample)
        cmd = decode_command(payload) if payload is not None else Rejected("oversized")
        if isinstance(cmd, Rejected):
            return self._drop(cmd.reason)
        if cmd.target_id not in (0, self.vehicle_id):
            return None
        with self._lock:
            problem = command_problem(cmd, self._clock(), self._last_seq)
            if problem is None:
                self._last_seq = cmd.seq
                self._commands.append(cmd)
                return None
            key, reason = problem
            self._dropped[f"command_{key}"] += 1
            count = self._dropped[f"command_{key}"]
        if count <= REFUSALS_LOGGED or count % 100 == 0:  # logged outside the bus's lock
            log.warning("command %s (seq %d) refused: %s [%d so far]",
                        cmd.command, cmd.seq, reason, count)  # fmt: skip
        return None

    def _on_status(self, sample: zenoh.Sample) -> None:
        """A peer's status report: only its time stamp is used, against this clock."""
        now_s = self._clock()
        key_id = id_from_key(str(sample.key_expr))
        if key_id is None or not 1 <= key_id <= self.swarm_size:
            return self._drop("wrong_key")
        payload = _payload(sample)
        msg = decode_status(payload) if payload is not None else Rejected("oversized")
        if isinstance(msg, Rejected):
            return self._drop(msg.reason)
        if msg.sender_id != key_id:
            return self._drop("key_sender_mismatch")
        if key_id == self.vehicle_id:
            return self._drop("own_echo")
        if not math.isfinite(msg.t_unix_s):
            return self._drop("malformed")
        with self._lock:
            samples = self._clock_offsets.setdefault(key_id, deque(maxlen=CLOCK_SAMPLES))
            samples.append(now_s - msg.t_unix_s)
        return None

    def _on_alive(self, sample: zenoh.Sample) -> None:
        vid = id_from_key(str(sample.key_expr))
        if vid is None or not 1 <= vid <= self.swarm_size:
            return self._drop("wrong_key")
        if vid == self.vehicle_id:
            return None
        with self._lock:
            if sample.kind == zenoh.SampleKind.PUT:
                if vid not in self._alive:
                    self._alive.add(vid)
                    self._joined.append(vid)
            elif vid in self._alive:
                self._alive.discard(vid)
                self._left.append(vid)
        return None


class GroundStation:
    """The operator's end of a swarm: sends commands, follows agent status and presence.

    Command sequence numbers come from the wall clock (milliseconds), so they keep growing
    across restarts of the ground station and an agent can drop repeats by number.
    """

    def __init__(
        self, session: zenoh.Session, swarm: str, clock: Callable[[], float] = time.time
    ) -> None:
        self.swarm = swarm
        self._clock = clock
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._status: dict[int, AgentStatusMsg] = {}
        self._alive: set[int] = set()
        self._last_seq = 0
        self.dropped: Counter[str] = Counter()
        # Blocking, not Zenoh's default of dropping when the transmit queue is full: an
        # operator's command is rare and must not be lost to a burst of peer traffic.
        self._pub = session.declare_publisher(
            command_key(swarm), congestion_control=zenoh.CongestionControl.BLOCK
        )
        self._subs = [
            session.declare_subscriber(status_key(swarm, "*"), self._on_status),
            session.liveliness().declare_subscriber(
                alive_key(swarm, "*"), self._on_alive, history=True
            ),
        ]

    def send(
        self, command: Command, target_id: int = 0, epoch_unix_s: float | None = None
    ) -> CommandMsg:
        """Send ``command`` to vehicle ``target_id`` (0: all). ``start`` carries the mission
        epoch, by default now: mission time is ``time.time() - epoch_unix_s`` everywhere."""
        if command == "start" and epoch_unix_s is None:
            epoch_unix_s = self._clock()
        with self._lock:
            self._last_seq = max(self._last_seq + 1, int(self._clock() * 1000.0))
            seq = self._last_seq
        msg = CommandMsg(
            seq=seq,
            command=command,
            target_id=target_id,
            epoch_unix_s=epoch_unix_s,
            sent_unix_s=self._clock(),
        )
        self._pub.put(encode(msg))
        return msg

    def statuses(self) -> dict[int, AgentStatusMsg]:
        """The latest status of each agent that reported."""
        with self._lock:
            return dict(self._status)

    def alive(self) -> frozenset[int]:
        """Agents whose liveliness token is present."""
        with self._lock:
            return frozenset(self._alive)

    def wait_for_agents(self, vehicle_ids: Iterable[int], timeout_s: float) -> bool:
        """Block until every agent in ``vehicle_ids`` is present (True) or ``timeout_s``."""
        wanted = set(vehicle_ids)
        with self._changed:
            return self._changed.wait_for(lambda: wanted <= self._alive, timeout_s)

    def wait_for_status(self, vehicle_ids: Iterable[int], since_unix_s: float, timeout_s: float):
        """Block until every agent in ``vehicle_ids`` has reported at or after
        ``since_unix_s`` (True) or ``timeout_s`` has passed (False)."""
        wanted = set(vehicle_ids)

        def fresh() -> bool:
            return all(
                i in self._status and self._status[i].t_unix_s >= since_unix_s for i in wanted
            )

        with self._changed:
            return self._changed.wait_for(fresh, timeout_s)

    def close(self) -> None:
        entities: tuple[_Declared, ...] = (*self._subs, self._pub)
        for entity in entities:
            with contextlib.suppress(zenoh.ZError):
                entity.undeclare()

    def _on_status(self, sample: zenoh.Sample) -> None:
        try:
            key_id = id_from_key(str(sample.key_expr))
            payload = _payload(sample)
            msg = decode_status(payload) if payload is not None else Rejected("oversized")
            with self._lock:
                if isinstance(msg, Rejected):
                    self.dropped[msg.reason] += 1
                elif key_id != msg.sender_id:
                    self.dropped["key_sender_mismatch"] += 1
                else:
                    old = self._status.get(key_id)
                    if old is None or msg.t_unix_s >= old.t_unix_s:
                        self._status[key_id] = msg
                    self._changed.notify_all()
        except Exception:
            log.exception("ground station: error handling %s", sample.key_expr)

    def _on_alive(self, sample: zenoh.Sample) -> None:
        try:
            vid = id_from_key(str(sample.key_expr))
            if vid is None:
                return
            with self._lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    self._alive.add(vid)
                else:
                    self._alive.discard(vid)
                self._changed.notify_all()
        except Exception:
            log.exception("ground station: error handling %s", sample.key_expr)
