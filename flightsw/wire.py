"""The bytes on the wire: encoding and decoding of every swarm message.

Peer messages (:mod:`flightsw.core.messages`) travel as msgspec JSON, tagged by type. The
ground station's commands and the agents' status reports are defined here: they are for
operators, not for the decision code. Decoding never raises: a payload that is not a valid
message comes back as a :class:`Rejected` with the reason, for the receiver to count.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Literal

import msgspec

from flightsw.core.messages import WIRE_VERSION, DetectionMsg, PlanMsg, StateMsg

MAX_PAYLOAD_BYTES = 64 * 1024
"""Larger payloads are dropped unread (a plan for 256 drones is about 40 kB)."""

Command = Literal["start", "hold", "resume", "land", "return"]


class CommandMsg(msgspec.Struct, frozen=True, kw_only=True, tag="command"):
    """A ground-station command for one vehicle (``target_id``) or all (0).

    ``start`` carries the mission epoch: the wall-clock time (Unix seconds) that is mission
    time 0 for every agent and for the simulated world, so that their clocks agree.

    A command is good once and for a short time: ``seq`` grows with every command the ground
    station sends, and it was sent at ``sent_unix_s``, valid for ``valid_for_s``. An agent
    refuses one that is not newer than the last it took (a replay, or out of order), one
    outside its window (stale, or from a clock ahead of its own) and one without a send time
    (:func:`command_problem`).
    """

    v: int = WIRE_VERSION
    seq: int
    command: Command
    target_id: int = 0
    epoch_unix_s: float | None = None
    sent_unix_s: float | None = None
    valid_for_s: float = 10.0


COMMAND_MAX_VALID_S = 60.0
"""The longest validity window an agent accepts."""
COMMAND_CLOCK_TOLERANCE_S = 2.0
"""How far the ground station's clock may be from a vehicle's before its commands are
refused as stale or as sent in the future: synchronise the clocks (NTP, GNSS time)."""


def command_problem(cmd: CommandMsg, now_unix_s: float, last_seq: int) -> tuple[str, str] | None:
    """Why an agent must not take ``cmd`` now, as (counter key, reason), or None if it may.
    ``last_seq``: the sequence number of the last command it took (0: none yet)."""
    sent = cmd.sent_unix_s
    if sent is None:
        return "unstamped", "no send time"
    if not 0.0 < cmd.valid_for_s <= COMMAND_MAX_VALID_S:
        return "bad_window", (
            f"validity window {cmd.valid_for_s:g} s outside (0, {COMMAND_MAX_VALID_S:g}] s"
        )
    age = now_unix_s - sent
    if age < -COMMAND_CLOCK_TOLERANCE_S:
        return "from_the_future", (
            f"sent {-age:.3g} s ahead of this computer's clock (tolerance "
            f"{COMMAND_CLOCK_TOLERANCE_S:g} s; are the clocks synchronised?)"
        )
    if age > cmd.valid_for_s + COMMAND_CLOCK_TOLERANCE_S:
        return "stale", f"sent {age:.3g} s ago, valid for {cmd.valid_for_s:g} s"
    if cmd.seq <= last_seq:
        return "replayed", f"sequence {cmd.seq} is not after {last_seq}, the last one taken"
    return None


START_EPOCH_MAX_PAST_S = 10.0
START_EPOCH_MAX_AHEAD_S = 60.0
"""A ``start`` epoch further than this from the receiver's clock is refused: the sender's
clock or the message is wrong, and obeying it would fly a mission already minutes old, or
hold on the ground forever."""


def start_epoch_problem(epoch_unix_s: float | None, now_unix_s: float) -> str | None:
    """Why a ``start`` carrying ``epoch_unix_s`` cannot be obeyed now, or None if it can."""
    if epoch_unix_s is None:
        return "no epoch"
    lead_s = epoch_unix_s - now_unix_s
    if not -START_EPOCH_MAX_PAST_S <= lead_s <= START_EPOCH_MAX_AHEAD_S:
        return (
            f"epoch {epoch_unix_s:.3f} is {lead_s:+.1f} s from this computer's clock (allowed "
            f"-{START_EPOCH_MAX_PAST_S:g} to +{START_EPOCH_MAX_AHEAD_S:g} s; are the clocks "
            "synchronised?)"
        )
    return None


CLOCK_SKEW_MAX_S = 0.75
"""How far this computer's clock may be from its peers' before it refuses to start. A peer's
state counts as live for ``peer_timeout_s`` (1 s) after its time stamp; with states every
0.1 s and tens of milliseconds on the bus, a skew over about 0.8 s would make a live peer look
gone to one side, and a gone one live to the other. Within it, a skew shifts only where this
vehicle thinks the mission is by the skew times its speed."""


def clock_skew_problem(offsets_s: Mapping[int, float]) -> str | None:
    """Why this computer's clock is too far from the swarm's to fly with it, or None.

    ``offsets_s``: per peer heard, how far this clock is ahead of the peer's (s, measured on
    the peer's status reports, latency included). The clock is wrong when it is more than
    :data:`CLOCK_SKEW_MAX_S` from more than half of the peers heard: with one skewed
    vehicle among three, that one refuses and the other two, each off from one peer only,
    fly. Two vehicles apart both refuse, for neither can tell whose clock is wrong."""
    heard = {vid: off for vid, off in offsets_s.items() if math.isfinite(off)}
    off = {vid: o for vid, o in heard.items() if abs(o) > CLOCK_SKEW_MAX_S}
    if not heard or 2 * len(off) <= len(heard):
        return None
    typical = statistics.median(off.values())
    side = "ahead of" if typical > 0 else "behind"
    peers = ", ".join(str(v) for v in sorted(off))
    return (
        f"this computer's clock is {abs(typical):.1f} s {side} vehicle(s) {peers} (allowed "
        f"{CLOCK_SKEW_MAX_S:g} s; synchronise the clocks: NTP, GNSS time)"
    )


Stage = Literal[
    "connecting", "arming", "takeoff", "airborne", "mission", "hold", "landing", "landed",
    "returning", "failed",
]  # fmt: skip


class AgentStatusMsg(msgspec.Struct, frozen=True, kw_only=True, tag="status"):
    """What an agent reports to the ground station about itself, about twice a second."""

    v: int = WIRE_VERSION
    sender_id: int
    t_unix_s: float
    stage: Stage
    phase: str = ""
    leader_id: int = 0
    slot: int = -1
    d_rms_m: float | None = None
    detail: str = ""


PeerMsg = StateMsg | DetectionMsg | PlanMsg


@dataclass(frozen=True)
class Rejected:
    reason: str
    """``oversized``, ``malformed`` (not JSON of a known type) or ``wrong_type``."""


_encoder = msgspec.json.Encoder()
_peer_decoder = msgspec.json.Decoder(PeerMsg)
_command_decoder = msgspec.json.Decoder(CommandMsg)
_status_decoder = msgspec.json.Decoder(AgentStatusMsg)


def encode(msg: msgspec.Struct) -> bytes:
    return _encoder.encode(msg)


def _decode(payload: bytes, decoder: msgspec.json.Decoder):
    if len(payload) > MAX_PAYLOAD_BYTES:
        return Rejected("oversized")
    try:
        return decoder.decode(payload)
    except (msgspec.DecodeError, msgspec.ValidationError):
        return Rejected("malformed")
    except (ValueError, RecursionError, OverflowError):
        return Rejected("malformed")


def decode_peer(payload: bytes) -> PeerMsg | Rejected:
    """A peer message (its content is checked later, by the decision code)."""
    return _decode(payload, _peer_decoder)


def decode_command(payload: bytes) -> CommandMsg | Rejected:
    return _decode(payload, _command_decoder)


def decode_status(payload: bytes) -> AgentStatusMsg | Rejected:
    return _decode(payload, _status_decoder)
