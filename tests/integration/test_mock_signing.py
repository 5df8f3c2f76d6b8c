"""MAVLink 2 signing on the mock, as PX4 does it: a key set by SETUP_SIGNING, kept per
vehicle across a restart; once set, an unsigned ARM is refused and counted, a signed one
obeyed, and the vehicle signs what it sends. (MAVSDK cannot sign: see sitl/README.md.)"""

from __future__ import annotations

import time

import pytest
from pymavlink.dialects.v20 import common as mav

from sitl.gcs_link import GcsLink
from sitl.mock_autopilot.px4_modes import MAV_MODE_FLAG_SAFETY_ARMED
from tests.integration.conftest import mock_args
from tests.integration.test_mock_gcs import _counters

pytestmark = pytest.mark.slow

KEY = bytes(range(1, 33))
START_TIMESTAMP = 1_000_000  # 10 µs units, as MAVLink signing counts


def _armed(gcs: GcsLink, timeout_s: float = 2.0) -> bool:
    """Whether the latest heartbeat of vehicle 1 within ``timeout_s`` says armed."""
    gcs.forget()
    hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcSystem() == 1, timeout_s,
                  "heartbeat")  # fmt: skip
    return bool(hb.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)


def _sign(gcs: GcsLink) -> None:
    gcs.mav.signing.secret_key = KEY
    gcs.mav.signing.sign_outgoing = True
    gcs.mav.signing.link_id = 1
    gcs.mav.signing.timestamp = max(gcs.mav.signing.timestamp, START_TIMESTAMP)


def _arm_unsigned_is_refused(gcs: GcsLink) -> None:
    gcs.mav.signing.sign_outgoing = False
    gcs.heartbeat(1)  # HEARTBEAT is taken unsigned
    gcs.send(1, gcs.mav.command_long_encode(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                            1, 0, 0, 0, 0, 0, 0))  # fmt: skip
    time.sleep(0.5)
    acks = [m for m in gcs.pump(0.3) if m.get_type() == "COMMAND_ACK"]
    assert acks == [] and not _armed(gcs), "an unsigned ARM was obeyed"


def test_an_unsigned_arm_is_refused_once_a_key_is_set_and_a_signed_one_obeyed(
    start_mock, ports, tmp_path
):
    keys = tmp_path / "keys"
    args = mock_args(ports, 1, "--no-truth", "--gps-fix-delay", "0.3", "--signing-dir", str(keys))
    mock = start_mock(*args)
    gcs = GcsLink(ports["gcs"])
    try:
        gcs.wait_vehicle(1)
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 2.0, "heartbeat")
        assert not hb._signed, "no key yet: nothing is signed"
        # Trust on first use: with no key active, SETUP_SIGNING may come unsigned.
        gcs.send(1, gcs.mav.setup_signing_encode(1, 1, KEY, START_TIMESTAMP))
        time.sleep(0.5)
        assert (keys / "vehicle1.key").read_bytes()[:32] == KEY
        _sign(gcs)  # the station can now check what the vehicle signs
        gcs.forget()
        hb = gcs.wait(lambda m: m.get_type() == "HEARTBEAT", 2.0, "signed heartbeat")
        assert hb._signed, "with a key the vehicle signs what it sends"

        _arm_unsigned_is_refused(gcs)
        # A blank key from an unsigned SETUP_SIGNING does not turn signing off.
        gcs.send(1, gcs.mav.setup_signing_encode(1, 1, bytes(32), 0))
        _arm_unsigned_is_refused(gcs)

        _sign(gcs)
        gcs.heartbeat(1)
        ack = gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack.result == mav.MAV_RESULT_ACCEPTED and _armed(gcs)
        ack = gcs.command(1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack.result == mav.MAV_RESULT_ACCEPTED
    finally:
        gcs.close()
    assert mock.stop() == 0
    log = mock.log_text()
    assert _counters(log, 1)["rejected_unsigned"] == 3  # two ARMs, one blank SETUP_SIGNING

    # The key is kept across a restart: still no unsigned ARM.
    mock = start_mock(*args)
    gcs = GcsLink(ports["gcs"])
    try:
        gcs.wait_vehicle(1)
        _arm_unsigned_is_refused(gcs)
    finally:
        gcs.close()
        mock.stop()
