"""PX4 custom mode encoding, parameter encoding and MAVLink framing of the mock autopilot."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mav

from sitl.mock_autopilot import px4_modes as modes
from sitl.mock_autopilot.link import FrameDecoder, LinkCounters, split_frames
from sitl.mock_autopilot.params import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    ParamError,
    ParamStore,
    decode_bytewise,
    encode_bytewise,
)
from sitl.mock_autopilot.telemetry import StreamSchedule


@pytest.mark.parametrize(
    ("mode", "custom_mode"),
    [
        (modes.POSCTL, 3 << 16),
        (modes.OFFBOARD, 6 << 16),
        (modes.TAKEOFF, (4 << 16) | (2 << 24)),
        (modes.HOLD, (4 << 16) | (3 << 24)),
        (modes.RTL, (4 << 16) | (5 << 24)),
        (modes.LAND, (4 << 16) | (6 << 24)),
    ],
)
def test_custom_mode_is_main_in_bits_16_23_and_sub_in_24_31(mode, custom_mode):
    assert mode.custom_mode == custom_mode
    assert modes.Px4Mode.from_custom_mode(custom_mode) == mode


def test_mode_names_match_px4():
    assert [m.name for m in (modes.HOLD, modes.RTL, modes.OFFBOARD)] == [
        "AUTO_LOITER",
        "AUTO_RTL",
        "OFFBOARD",
    ]


@given(st.integers(1, 8), st.integers(0, 9), st.integers(0, 0xFFFF))
def test_custom_mode_round_trip_ignores_reserved_bits(main, sub, reserved):
    mode = modes.Px4Mode(main, sub if main == modes.MainMode.AUTO else 0)
    assert modes.Px4Mode.from_custom_mode(mode.custom_mode | reserved) == mode


def test_set_mode_params_sub_mode_only_for_auto_and_nan_safe():
    assert modes.Px4Mode.from_set_mode(6.0, 3.0) == modes.OFFBOARD
    assert modes.Px4Mode.from_set_mode(4.0, 5.0) == modes.RTL
    assert modes.Px4Mode.from_set_mode(math.nan, math.nan) == modes.Px4Mode(0, 0)


def test_base_mode_flags():
    assert modes.base_mode(False) == mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert modes.base_mode(True) == (
        mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED
    )


def _signalling_nan_bits(value: int) -> bool:
    bits = value & 0xFFFFFFFF
    return (bits & 0x7F800000) == 0x7F800000 and (bits & 0x007FFFFF) and not bits & 0x00400000


@given(st.integers(-(2**31), 2**31 - 1).filter(lambda v: not _signalling_nan_bits(v)))
def test_int32_params_travel_bytewise(value):
    # Bit patterns of signalling NaNs do not survive a Python float (nor pymavlink's packing);
    # the mock's int32 parameters are small and never have such patterns.
    wire = encode_bytewise(MAV_PARAM_TYPE_INT32, value)
    assert decode_bytewise(MAV_PARAM_TYPE_INT32, wire) == value


def test_int32_param_ranges_avoid_signalling_nan_patterns():
    store = ParamStore()
    for name in store.names:
        spec = store.spec(name)
        if spec.type == MAV_PARAM_TYPE_INT32:
            # No value in the range has a signalling NaN's bits: those are the negative
            # integers -2^23 + 1 .. -2^22 - 1 and the positive ones from 0x7F800001.
            assert not _signalling_nan_bits(int(spec.minimum))
            assert spec.minimum > -(2**22) and spec.maximum < 0x7F800000


def test_int32_bytewise_is_not_a_cast():
    # 1 as int32 bytes is a denormal float, not 1.0 (what an ArduPilot-style cast would send).
    assert encode_bytewise(MAV_PARAM_TYPE_INT32, 1) != 1.0
    assert encode_bytewise(MAV_PARAM_TYPE_REAL32, 1.0) == 1.0


def test_param_store_types_ranges_and_dynamics():
    p = ParamStore()
    assert p.spec("SYS_FAILURE_EN").type == MAV_PARAM_TYPE_INT32
    assert p.spec("MPC_XY_VEL_MAX").type == MAV_PARAM_TYPE_REAL32
    assert p.set("MPC_XY_VEL_MAX", 2.2) == pytest.approx(2.2)
    dyn = p.dynamics_params()
    assert abs(dyn.MPC_XY_VEL_MAX - 2.2) < 1e-6
    with pytest.raises(ParamError):
        p.set("MPC_XY_VEL_MAX", -1.0)
    with pytest.raises(ParamError):
        p.set("SYS_FAILURE_EN", 1, MAV_PARAM_TYPE_REAL32)
    with pytest.raises(ParamError):
        p.set("NOPE", 1)
    assert [p.name_at(p.index(n)) for n in p.names] == p.names


def _frame(msg) -> bytes:
    m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    return msg.pack(m)


def test_frames_split_and_decode_counting_every_kind_of_drop():
    m = mav.MAVLink(None, srcSystem=255, srcComponent=190)
    good = _frame(m.heartbeat_encode(6, 8, 0, 0, 0))
    bad_crc = bytearray(good)
    bad_crc[-1] ^= 0xFF
    unknown = bytes([0xFD, 2, 0, 0, 0, 255, 190, 0x50, 0xC3, 0, 1, 2, 0, 0])
    counters = LinkCounters()
    dec = FrameDecoder()
    datagram = b"\x00junk" + good + bytes(bad_crc) + unknown + good[:7]
    decoded = [dec.decode(f, counters) for f in split_frames(datagram, counters)]
    assert [d.get_type() for d in decoded if d is not None] == ["HEARTBEAT"]
    assert counters.bad_crc == 1
    assert counters.unknown_msg == 1
    assert counters.malformed == 2  # the leading junk and the truncated tail
    assert counters.rx_messages == 1


@given(st.binary(max_size=600))
def test_decoder_never_raises_on_garbage(data):
    counters = LinkCounters()
    dec = FrameDecoder()
    for frame in split_frames(data, counters):
        dec.decode(frame, counters)


def test_stream_schedule_honours_message_interval():
    s = StreamSchedule(0.0, {mav.MAVLINK_MSG_ID_HEARTBEAT: 1.0, 32: 50.0})
    due = sum(32 in s.due(t / 100) for t in range(100))
    assert due == 50
    assert s.set_interval(32, 100_000, 1.0)  # 10 Hz
    assert s.interval_us(32) == 100_000
    due = sum(32 in s.due(1.0 + t / 100) for t in range(100))
    assert due == 10
    assert s.set_interval(32, -1, 2.0) and s.interval_us(32) == -1
    assert not any(32 in s.due(2.0 + t / 100) for t in range(100))
    assert s.set_interval(32, 0, 3.0) and s.interval_us(32) == 20_000
    assert not s.set_interval(9999, 1000, 3.0)
