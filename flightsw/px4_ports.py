"""Where PX4's multi-vehicle SITL puts each instance's offboard API link, and how an agent
reaches it.

PX4 instance ``i`` (0-based, ``MAV_SYS_ID`` i + 1) listens on UDP ``14580 + i`` and sends to
``14540 + i`` (``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink``), except that from
instance 10 on every instance sends to 14549, so that the ports do not run into the ground
station's 14550: instances 9 to 15 share one remote port. A MAVSDK client listening there
sees all of them and must pick its vehicle by system id; only one process can listen on it,
so the agents of instances 10 and above connect to their instance's own port instead
(``udpout``), from which PX4 answers whoever writes to it.
"""

from __future__ import annotations

API_BASE_PORT = 14540
"""``udp_offboard_port_remote`` of instance 0: where PX4 sends, MAVSDK listens."""
LOCAL_BASE_PORT = 14580
"""``udp_offboard_port_local`` of instance 0: where PX4 listens."""
SHARED_FROM = 9
"""The first instance whose remote port others share (instances above 9 send to 14549)."""


def api_port(instance: int, base: int = API_BASE_PORT) -> int:
    """The port instance ``instance`` sends its offboard API link to."""
    return base + min(instance, SHARED_FROM)


def local_port(instance: int, base: int = LOCAL_BASE_PORT) -> int:
    """The port instance ``instance`` listens on for its offboard API link."""
    return base + instance


def agent_url(
    instance: int,
    api_base: int = API_BASE_PORT,
    local_base: int = LOCAL_BASE_PORT,
    host: str = "127.0.0.1",
) -> str:
    """The MAVSDK URL of the agent flying instance ``instance``: listening on the API port
    up to instance 9 (instance 9 shares it with those above and picks its system id), and
    writing to the instance's own port above that."""
    if instance <= SHARED_FROM:
        return f"udpin://0.0.0.0:{api_port(instance, api_base)}"
    return f"udpout://{host}:{local_port(instance, local_base)}"
