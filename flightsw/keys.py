"""Zenoh key expressions of a swarm, in one place.

Peer traffic lives under ``flightsw/<swarm>/``; everything the simulated world adds (ground
truth, emulated sensor returns, the referee's status) under ``sim/<swarm>/``, so a real flight
simply has no ``sim/`` traffic.

========================================  =====================================================
``flightsw/<swarm>/state/<id>``           :class:`~flightsw.core.messages.StateMsg`, >= 10 Hz
``flightsw/<swarm>/detection/<id>``       :class:`~flightsw.core.messages.DetectionMsg`
``flightsw/<swarm>/plan/<id>``            :class:`~flightsw.core.messages.PlanMsg`
``flightsw/<swarm>/alive/<id>``           liveliness token of agent ``id`` (no payload)
``flightsw/<swarm>/status/<id>``          :class:`~flightsw.wire.AgentStatusMsg`, 2 Hz
``flightsw/<swarm>/command``              :class:`~flightsw.wire.CommandMsg` (ground station)
``flightsw/<swarm>/perception/<id>``      vehicle ``id``'s own sensor returns from an onboard
                                          perception node (camera, radar), as
                                          :class:`~flightsw.core.messages.DetectionMsg`
``sim/<swarm>/truth/<id>``                ground truth of vehicle ``id`` (mock autopilot)
``sim/<swarm>/sensor/<id>``               vehicle ``id``'s emulated sensor returns (world)
``sim/<swarm>/world``                     the world's status (time, obstacles, referee)
========================================  =====================================================
"""

from __future__ import annotations


def _swarm(prefix: str, swarm: str, rest: str) -> str:
    if not swarm or any(c in swarm for c in "/*$?#"):
        raise ValueError(f"swarm name {swarm!r} must be non-empty without / * $ ? #")
    return f"{prefix}/{swarm}/{rest}"


def state_key(swarm: str, vehicle_id: int | str) -> str:
    return _swarm("flightsw", swarm, f"state/{vehicle_id}")


def detection_key(swarm: str, vehicle_id: int | str) -> str:
    return _swarm("flightsw", swarm, f"detection/{vehicle_id}")


def plan_key(swarm: str, vehicle_id: int | str) -> str:
    return _swarm("flightsw", swarm, f"plan/{vehicle_id}")


def alive_key(swarm: str, vehicle_id: int | str) -> str:
    return _swarm("flightsw", swarm, f"alive/{vehicle_id}")


def status_key(swarm: str, vehicle_id: int | str) -> str:
    return _swarm("flightsw", swarm, f"status/{vehicle_id}")


def perception_key(swarm: str, vehicle_id: int | str) -> str:
    """Where an onboard perception process publishes its vehicle's returns: the real
    counterpart of :func:`sensor_key`, taken by the agent the same way."""
    return _swarm("flightsw", swarm, f"perception/{vehicle_id}")


def command_key(swarm: str) -> str:
    return _swarm("flightsw", swarm, "command")


def peer_keys(swarm: str) -> str:
    """All peer-to-peer traffic (state, detections, plans) of a swarm."""
    return _swarm("flightsw", swarm, "*/*")


def truth_key(swarm: str, vehicle_id: int | str) -> str:
    return _swarm("sim", swarm, f"truth/{vehicle_id}")


def sensor_key(swarm: str, vehicle_id: int | str) -> str:
    return _swarm("sim", swarm, f"sensor/{vehicle_id}")


def world_key(swarm: str) -> str:
    return _swarm("sim", swarm, "world")


def id_from_key(key: str) -> int | None:
    """The vehicle id a per-vehicle key ends with, None if it ends otherwise."""
    last = key.rsplit("/", 1)[-1]
    return int(last) if last.isdigit() and len(last) <= 4 else None
