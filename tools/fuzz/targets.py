"""The properties every fuzzer checks, one function per target. Each takes the fuzzer's input
and raises ``AssertionError`` (or lets an unexpected exception out) when a property fails.

- :func:`wire_payload`: bytes from the network never make a decoder or the checks raise.
- :func:`scenario_text` / :func:`scenario_mapping`: a scenario file either loads or fails with
  a :class:`~flightsw.errors.ConfigError` naming the file; what loads makes a mission and
  every vehicle's first state without a warning.
- :func:`mock_messages`: MAVLink datagrams to the mock autopilot are handled, counted or
  dropped; nothing else escapes, and the vehicle's state stays finite while it flies on.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mav

from flightsw.core.agent import Mission, initial_state
from flightsw.core.config import Scenario
from flightsw.core.validate import check_message
from flightsw.errors import ConfigError
from flightsw.scenario_file import parse_scenario, scenario_from_mapping
from flightsw.wire import Rejected, decode_command, decode_peer, decode_status
from sitl.mock_autopilot.endpoint import VehicleEndpoint
from sitl.mock_autopilot.fleet import Fleet
from sitl.mock_autopilot.geodesy import FleetGeodesy
from sitl.mock_autopilot.link import FrameDecoder, LinkCounters
from sitl.mock_autopilot.params import ParamStore
from sitl.mock_autopilot.server import handle_datagram
from sitl.mock_autopilot.vehicle import Vehicle

SOURCE = "fuzz.toml"


def wire_payload(data: bytes) -> None:
    for decode in (decode_peer, decode_command, decode_status):
        decode(data)  # a message or a Rejected, never an exception
    msg = decode_peer(data)
    if not isinstance(msg, Rejected):
        reason = check_message(msg, 3, 1)
        assert reason is None or isinstance(reason, str)


def scenario_text(data: bytes) -> None:
    try:
        scenario = parse_scenario(data.decode("utf-8", errors="replace"), SOURCE)
    except ConfigError as exc:
        assert str(exc).startswith(f"{SOURCE}: "), str(exc)
        return
    _can_fly(scenario)


def scenario_mapping(raw: dict[str, Any]) -> None:
    try:
        scenario = scenario_from_mapping(raw, SOURCE)
    except ConfigError as exc:
        assert str(exc).startswith(f"{SOURCE}: "), str(exc)
        return
    _can_fly(scenario)


def _can_fly(scenario: Scenario) -> None:
    """A loaded scenario makes a mission and every vehicle's first state, with no warning."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        mission = Mission.from_scenario(scenario)
        for vid in range(1, scenario.swarm.size + 1):
            initial_state(mission, vid)


MOCK_MESSAGES = (
    "COMMAND_LONG", "COMMAND_INT", "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT", "PARAM_SET", "PARAM_REQUEST_READ", "PARAM_REQUEST_LIST",
    "PING", "HEARTBEAT", "SETUP_SIGNING",
)  # fmt: skip
"""The messages the mock autopilot acts on (``VehicleEndpoint.handle``)."""
COMMANDS = (
    mav.MAV_CMD_COMPONENT_ARM_DISARM, mav.MAV_CMD_DO_SET_MODE, mav.MAV_CMD_NAV_TAKEOFF,
    mav.MAV_CMD_NAV_LAND, mav.MAV_CMD_NAV_RETURN_TO_LAUNCH, mav.MAV_CMD_NAV_LOITER_UNLIM,
    mav.MAV_CMD_REQUEST_MESSAGE, mav.MAV_CMD_SET_MESSAGE_INTERVAL,
    mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAV_CMD_INJECT_FAILURE,
    mav.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
)  # fmt: skip
"""The commands it acts on: a command field is drawn from these most of the time."""


FLOAT32_MAX = 3.4028234663852886e38


def pack_message(kind: int, numbers: Sequence[float], command: int = 0, sysid: int = 1) -> bytes:
    """A well-formed MAVLink 2 frame (to vehicle ``sysid``) of message ``MOCK_MESSAGES[kind %
    len]`` whose fields take ``numbers`` in order (cycled; cast to each field's type, out of
    range integers wrapped); a command field is ``COMMANDS[command % len]``, or any number
    when ``command`` is negative."""
    name = MOCK_MESSAGES[kind % len(MOCK_MESSAGES)]
    cls = mav.mavlink_map[getattr(mav, f"MAVLINK_MSG_ID_{name}")]
    values: list[Any] = []
    for k, (field, kind_of) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
        x = numbers[k % len(numbers)] if numbers else 0.0
        length = cls.array_lengths[cls.ordered_fieldnames.index(field)]
        if field == "target_system":
            values.append(sysid if x >= 0 else 0)
        elif field == "target_component":
            values.append(1 if x >= 0 else 0)
        elif field == "command":
            values.append(COMMANDS[command % len(COMMANDS)] if command >= 0 else _wrap(x, 16))
        elif kind_of == "char":
            values.append(b"MPC_XY_VEL_MAX" if x > 0 else b"SYS_FAILURE_EN")
        elif kind_of.startswith(("float", "double")):
            x = x if kind_of == "double" or not abs(x) > FLOAT32_MAX else math.copysign(math.inf, x)
            values.append(x if length == 0 else [x] * length)
        else:
            bits = int(kind_of.rstrip("_t").lstrip("u").replace("int", "") or 8)
            values.append(_wrap(x, bits, kind_of.startswith("u")) if length == 0
                          else [_wrap(x, 8, True)] * length)  # fmt: skip
    encoder = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    return cls(*values).pack(encoder)


def _wrap(x: float, bits: int, unsigned: bool = True) -> int:
    if not math.isfinite(x):
        return 0
    v = int(x) % (1 << bits)
    return v if unsigned or v < 1 << (bits - 1) else v - (1 << bits)


def mock_messages(datagrams: Sequence[bytes]) -> LinkCounters:
    """Feed ``datagrams`` to one mock vehicle as its link would, flying it 0.1 s after each;
    returns the link's counters."""
    vehicle = Vehicle(1, ParamStore({"SYS_FAILURE_EN": 1}), gps_fix_delay_s=0.0)
    fleet = Fleet([vehicle])
    ep = VehicleEndpoint(vehicle, FleetGeodesy((47.0, 8.0, 500.0), np.zeros((1, 2))), 0, 0.0)
    decoder, counters = FrameDecoder(), LinkCounters()
    t = 0.0
    for data in datagrams:
        for _ in handle_datagram(ep, decoder, counters, data, t, t):
            pass
        for _ in range(5):
            t += 0.02
            fleet.step(t, 0.02)
        for name in ("pos", "vel", "acc"):
            value = getattr(vehicle, name)
            assert np.isfinite(value).all(), (name, value)
    return counters
