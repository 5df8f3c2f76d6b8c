"""A pymavlink ground station on the GCS port: parameters, modes in HEARTBEAT, addressing;
and a fuzzer that throws garbage at a flying vehicle."""

from __future__ import annotations

import asyncio
import random
import re
import struct

import pytest
from mavsdk.asyncio.plugins.telemetry import FlightMode
from pymavlink.dialects.v20 import common as mav

from sitl.gcs_link import GcsLink
from sitl.mock_autopilot.params import (
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    decode_bytewise,
    encode_bytewise,
)
from sitl.mock_autopilot.px4_modes import (
    HOLD,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    POSCTL,
    RTL,
    MainMode,
    Px4Mode,
)
from tests.integration.conftest import mock_args
from tests.integration.mock_support import Drone

pytestmark = pytest.mark.slow

REQUIRED_PARAMS = {
    "MIS_TAKEOFF_ALT": MAV_PARAM_TYPE_REAL32,
    "COM_OF_LOSS_T": MAV_PARAM_TYPE_REAL32,
    "COM_OBL_RC_ACT": MAV_PARAM_TYPE_INT32,
    "COM_DISARM_PRFLT": MAV_PARAM_TYPE_REAL32,
    "MPC_XY_VEL_MAX": MAV_PARAM_TYPE_REAL32,
    "MPC_XY_CRUISE": MAV_PARAM_TYPE_REAL32,
    "MPC_ACC_HOR": MAV_PARAM_TYPE_REAL32,
    "MPC_Z_VEL_MAX_UP": MAV_PARAM_TYPE_REAL32,
    "MPC_Z_VEL_MAX_DN": MAV_PARAM_TYPE_REAL32,
    "RTL_RETURN_ALT": MAV_PARAM_TYPE_REAL32,
    "SYS_FAILURE_EN": MAV_PARAM_TYPE_INT32,
}


def _counters(log: str, sysid: int) -> dict[str, int]:
    m = re.search(rf"vehicle {sysid} link: (.*)", log)
    assert m, f"no counters of vehicle {sysid} in the log:\n{log[-2000:]}"
    return {k: int(v) for k, v in re.findall(r"(\w+)=(\d+)", m.group(1))}


def _heartbeat(gcs: GcsLink, sysid: int, pred=lambda hb: True, timeout_s: float = 3.0):
    return gcs.wait(
        lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == sysid and pred(m),
        timeout_s,
        f"matching heartbeat of {sysid}",
    )


def test_gcs_parameter_list_modes_in_heartbeat_and_addressing(start_mock, ports):
    mock = start_mock(*mock_args(ports, 2, "--no-truth", "--gps-fix-delay", "0.3"))
    gcs = GcsLink(ports["gcs"])
    try:
        for sysid in (1, 2):
            gcs.wait_vehicle(sysid)
            hb = _heartbeat(gcs, sysid)
            assert hb.type == mav.MAV_TYPE_QUADROTOR and hb.autopilot == mav.MAV_AUTOPILOT_PX4
            assert hb.get_srcComponent() == 1
            assert hb.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            assert not hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED
            assert hb.system_status == mav.MAV_STATE_STANDBY
        assert gcs.addr[1] != gcs.addr[2]

        # The whole parameter list, indexed, in PX4's bytewise encoding.
        gcs.send(1, gcs.mav.param_request_list_encode(1, 1))
        values: dict[str, mav.MAVLink_param_value_message] = {}
        first = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE", 3, "first PARAM_VALUE")
        values[first.param_id] = first
        while len(values) < first.param_count:
            m = gcs.wait(lambda m: m.get_type() == "PARAM_VALUE", 3, "rest of the list")
            assert m.get_srcSystem() == 1
            values[m.param_id] = m
        assert sorted(m.param_index for m in values.values()) == list(range(first.param_count))
        for name, ptype in REQUIRED_PARAMS.items():
            assert name in values, name
            assert values[name].param_type == ptype, name
        assert decode_bytewise(MAV_PARAM_TYPE_INT32, values["MAV_SYS_ID"].param_value) == 1
        assert decode_bytewise(MAV_PARAM_TYPE_REAL32, values["MIS_TAKEOFF_ALT"].param_value) > 0

        gcs.send(2, gcs.mav.param_request_read_encode(2, 1, b"MAV_SYS_ID", -1))
        v2 = gcs.wait(
            lambda m: m.get_type() == "PARAM_VALUE" and m.get_srcSystem() == 2, 3, "MAV_SYS_ID"
        )
        assert decode_bytewise(v2.param_type, v2.param_value) == 2

        # PARAM_SET of an int32 (bytewise) and a float parameter, echoed with the new value.
        gcs.send(
            1,
            gcs.mav.param_set_encode(
                1, 1, b"COM_OBL_RC_ACT", encode_bytewise(MAV_PARAM_TYPE_INT32, 4), 6
            ),
        )
        echo = gcs.wait(
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "COM_OBL_RC_ACT",
            3,
            "COM_OBL_RC_ACT echo",
        )
        assert decode_bytewise(MAV_PARAM_TYPE_INT32, echo.param_value) == 4

        # AUTOPILOT_VERSION on request, and a message interval that is honoured.
        ack = gcs.command(1, mav.MAV_CMD_REQUEST_MESSAGE, mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        ver = gcs.wait(lambda m: m.get_type() == "AUTOPILOT_VERSION", 3, "AUTOPILOT_VERSION")
        # PX4's set (mavlink_main.cpp); RESERVED3 was SET_ACTUATOR_TARGET.
        px4 = ("MISSION_FLOAT", "MISSION_INT", "PARAM_FLOAT", "COMMAND_INT", "FTP",
               "SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "RESERVED3",
               "MAVLINK2", "MISSION_FENCE", "MISSION_RALLY")  # fmt: skip
        assert ver.capabilities == sum(getattr(mav, f"MAV_PROTOCOL_CAPABILITY_{c}") for c in px4)
        assert not ver.capabilities & mav.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
        ack = gcs.command(1, mav.MAV_CMD_SET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE, 200_000)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        gcs.command(1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, mav.MAVLINK_MSG_ID_ATTITUDE)
        interval = gcs.wait(lambda m: m.get_type() == "MESSAGE_INTERVAL", 3, "MESSAGE_INTERVAL")
        assert interval.interval_us == 200_000
        gcs.forget()
        first = gcs.wait(lambda m: m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1, 2, "att")
        for _ in range(10):
            last = gcs.wait(lambda m: m.get_type() == "ATTITUDE" and m.get_srcSystem() == 1, 2, "a")
        rate = 10 / ((last.time_boot_ms - first.time_boot_ms) / 1000)
        assert rate == pytest.approx(5.0, rel=0.1)

        # Mode changes show in the next heartbeats; the other vehicle is untouched.
        for mode in (POSCTL, RTL, HOLD):
            ack = gcs.command(1, mav.MAV_CMD_DO_SET_MODE, 1, mode.main, mode.sub)
            assert ack.result == mav.MAV_RESULT_ACCEPTED, mode
            hb = _heartbeat(gcs, 1, lambda hb, mode=mode: hb.custom_mode == mode.custom_mode)
            assert Px4Mode.from_custom_mode(hb.custom_mode) == mode
        # COMMAND_INT carries commands too.
        gcs.send(1, gcs.mav.command_int_encode(1, 1, 0, 176, 0, 0, 1, POSCTL.main, 0, 0, 0, 0, 0))
        ack = gcs.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == 176, 3, "ack")
        assert ack.result == mav.MAV_RESULT_ACCEPTED
        _heartbeat(gcs, 1, lambda hb: hb.custom_mode == POSCTL.custom_mode)
        assert gcs.command(1, mav.MAV_CMD_DO_SET_MODE, 1, HOLD.main, HOLD.sub).result == 0
        ack = gcs.command(1, mav.MAV_CMD_DO_SET_MODE, 1, MainMode.ALTCTL, 0)
        assert ack.result == mav.MAV_RESULT_UNSUPPORTED
        assert Px4Mode.from_custom_mode(_heartbeat(gcs, 1).custom_mode) == HOLD
        assert Px4Mode.from_custom_mode(_heartbeat(gcs, 2).custom_mode) == HOLD

        # Without RC, arming needs a ground station's heartbeat, forced (21196) or not: PX4
        # runs the preflight checks for every MAVLink arm and answers TEMPORARILY_REJECTED.
        for force in (0.0, 21196.0):
            ack = gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1, force)
            assert ack.result == mav.MAV_RESULT_TEMPORARILY_REJECTED
            gcs.wait(
                lambda m: m.get_type() == "STATUSTEXT" and "No connection to the ground" in m.text,
                3, "the preflight failure",
            )  # fmt: skip
        # Arming shows in base_mode and system_status; disarm again.
        gcs.heartbeat(1)
        assert gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == 0
        hb = _heartbeat(gcs, 1, lambda hb: hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        assert hb.system_status == mav.MAV_STATE_ACTIVE
        assert gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0).result == 0

        # A command for system 2 arriving on vehicle 1's link is not vehicle 1's business.
        gcs.send(1, gcs.mav.command_long_encode(2, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0))
        gcs.send(1, gcs.mav.param_request_read_encode(9, 1, b"MAV_SYS_ID", -1))
        # An acked command after them: by its ack, vehicle 1 has handled both.
        assert gcs.command(1, mav.MAV_CMD_GET_MESSAGE_INTERVAL, 0).result == 0
        gcs.forget()
        _heartbeat(gcs, 1, lambda hb: not hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        _heartbeat(gcs, 2, lambda hb: not hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
    finally:
        gcs.close()
    assert mock.stop() == 0
    c1 = _counters(mock.log_text(), 1)
    assert c1["other_system"] == 2
    assert c1["bad_crc"] == c1["malformed"] == c1["unknown_msg"] == 0


def _garbled_frames(gcs: GcsLink, rng: random.Random) -> dict[str, list[bytes]]:
    """Datagrams of each kind of bad input, built from valid MAVLink frames."""
    m = gcs.mav

    def valid() -> bytes:
        msgs = [
            m.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0),  # force disarm
            m.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0, 50, 50, -50, 0, 0, 0, 0, 0, 0, 0, 0
            ),
            m.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", 0.5, 9),
            m.heartbeat_encode(6, 8, 0, 0, 0),
        ]
        return msgs[rng.randrange(len(msgs))].pack(m)

    kinds: dict[str, list[bytes]] = {
        "random": [],
        "bad_crc": [],
        "truncated": [],
        "unknown": [],
        "other": [],
        "nonsense": [],
    }
    for _ in range(300):
        kinds["random"].append(bytes(rng.randrange(256) for _ in range(rng.randrange(1, 280))))
    for _ in range(300):
        frame = bytearray(valid())
        i = rng.randrange(10, len(frame))  # payload or checksum, never the header
        frame[i] ^= 1 << rng.randrange(8)
        kinds["bad_crc"].append(bytes(frame))
    for _ in range(300):
        frame = valid()
        kinds["truncated"].append(frame[: rng.randrange(1, len(frame) - 1)])
    for _ in range(100):
        payload = bytes(rng.randrange(256) for _ in range(12))
        msgid = 50000 + rng.randrange(1000)  # not a message of the common dialect
        header = struct.pack(
            "<BBBBBBBHB", 0xFD, len(payload), 0, 0, 0, 255, 190, msgid & 0xFFFF, msgid >> 16
        )
        kinds["unknown"].append(header + payload + b"\x00\x00")
    nan, inf = float("nan"), float("inf")
    for _ in range(20):  # valid frames whose contents make no sense: refused, never applied
        kinds["nonsense"].extend(
            msg.pack(m)
            for msg in (
                m.command_long_encode(1, 1, 176, 0, nan, inf, nan, 0, 0, 0, 0),
                m.command_long_encode(1, 1, 512, 0, inf, 0, 0, 0, 0, 0, 0),
                m.command_long_encode(1, 1, 511, 0, 32, -inf, 0, 0, 0, 0, 0),
                m.command_long_encode(1, 1, 420, 0, inf, nan, 0, 0, 0, 0, 0),
                m.command_int_encode(1, 1, 0, 22, 0, 0, nan, 0, 0, 0, 2**31 - 1, -(2**31), inf),
                m.set_position_target_local_ned_encode(
                    0, 1, 1, 1, 0, inf, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0
                ),
                m.set_position_target_global_int_encode(
                    0, 1, 1, 6, 0, 2_000_000_000, 0, 10, 0, 0, 0, 0, 0, 0, 0, 0
                ),
                m.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", nan, 9),
                m.param_set_encode(1, 1, b"MPC_XY_VEL_MAX", inf, 9),
            )
        )
    for _ in range(100):
        target = rng.choice([2, 3, 7, 42, 200])
        kinds["other"].append(
            m.command_long_encode(target, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(m)
        )
    return kinds


def test_fuzzed_link_vehicle_keeps_flying_and_counts_drops(start_mock, ports):
    mock = start_mock(*mock_args(ports, 1, "--no-truth", "--gps-fix-delay", "0.3"))
    gcs = GcsLink(ports["gcs"])
    rng = random.Random(20261213)

    async def scenario() -> dict[str, list[bytes]]:
        drone = await Drone.connect(ports["base"])
        try:
            await drone.wait_healthy()
            await drone.arm_and_takeoff()
            await drone.start_offboard_here()

            gcs.wait_vehicle(1)
            kinds = _garbled_frames(gcs, rng)
            datagrams = [dg for group in kinds.values() for dg in group]
            rng.shuffle(datagrams)
            for k, dg in enumerate(datagrams):
                gcs.send_raw(1, dg)
                if k % 100 == 99:
                    await asyncio.sleep(0)  # let MAVSDK's callbacks run between bursts

            # Still flying, still obeying: the same mode, a fresh square, still armed.
            assert mock.alive()
            assert await drone.telemetry.flight_mode() == FlightMode.OFFBOARD
            _, reached = await drone.fly_square(3.0, tol_m=0.5)
            assert len(reached) == 4
            assert await drone.telemetry.armed()
            assert await drone.param.get_param_float("MPC_XY_VEL_MAX") == pytest.approx(12.0)
            return kinds
        finally:
            await drone.close()

    try:
        kinds = asyncio.run(scenario())
    finally:
        gcs.close()
    assert mock.stop() == 0
    c = _counters(mock.log_text(), 1)
    assert c["bad_crc"] >= len(kinds["bad_crc"])
    assert c["malformed"] >= len(kinds["truncated"])
    assert c["unknown_msg"] >= len(kinds["unknown"])
    assert c["other_system"] >= len(kinds["other"])
    assert c["rx_datagrams"] >= sum(len(v) for v in kinds.values())
    assert c["rejected_setpoints"] >= 40
