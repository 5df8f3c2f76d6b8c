"""What Foxglove draws: the schemas of the pose and scene channels (the subset of
``foxglove.PoseInFrame`` and ``foxglove.SceneUpdate`` written here) and the scene's entities."""

from __future__ import annotations

import math
from typing import Any

from flightsw.flightlog.topics import (
    SCENE_FRAME,
)


def _fox_object(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


def _fox_numbers(title: str, names: str) -> dict[str, Any]:
    return _fox_object(title, {n: {"type": "number"} for n in names})


def _fox_unused(title: str) -> dict[str, Any]:
    """A primitive list the scene never fills (always written, empty: Foxglove requires it)."""
    return {"type": "array", "maxItems": 0, "items": {"title": title, "type": "object"}}


_FOX_TIME = {
    "type": "object",
    "title": "time",
    "properties": {
        "sec": {"type": "integer", "minimum": 0},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_FOX_DURATION = {
    "type": "object",
    "title": "duration",
    "properties": {
        "sec": {"type": "integer"},
        "nsec": {"type": "integer", "minimum": 0, "maximum": 999999999},
    },
}
_FOX_VECTOR3 = _fox_numbers("foxglove.Vector3", "xyz")
_FOX_POSE = _fox_object(
    "foxglove.Pose",
    {"position": _FOX_VECTOR3, "orientation": _fox_numbers("foxglove.Quaternion", "xyzw")},
)
_FOX_COLOR = _fox_numbers("foxglove.Color", "rgba")
_FOX_SPHERE = _fox_object(
    "foxglove.SpherePrimitive", {"pose": _FOX_POSE, "size": _FOX_VECTOR3, "color": _FOX_COLOR}
)
_FOX_CYLINDER = _fox_object(
    "foxglove.CylinderPrimitive",
    {
        "pose": _FOX_POSE,
        "size": _FOX_VECTOR3,
        "bottom_scale": {"type": "number"},
        "top_scale": {"type": "number"},
        "color": _FOX_COLOR,
    },
)
_FOX_TEXT = _fox_object(
    "foxglove.TextPrimitive",
    {
        "pose": _FOX_POSE,
        "billboard": {"type": "boolean"},
        "font_size": {"type": "number"},
        "scale_invariant": {"type": "boolean"},
        "color": _FOX_COLOR,
        "text": {"type": "string"},
    },
)
_FOX_KEY_VALUE = _fox_object(
    "foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}}
)
POSE_IN_FRAME_SCHEMA: dict[str, Any] = _fox_object(
    "foxglove.PoseInFrame",
    {"timestamp": _FOX_TIME, "frame_id": {"type": "string"}, "pose": _FOX_POSE},
)
SCENE_UPDATE_SCHEMA: dict[str, Any] = _fox_object(
    "foxglove.SceneUpdate",
    {
        "deletions": {
            "type": "array",
            "items": _fox_object(
                "foxglove.SceneEntityDeletion",
                {
                    "timestamp": _FOX_TIME,
                    "type": {
                        "title": "foxglove.SceneEntityDeletionType",
                        "oneOf": [
                            {"title": "MATCHING_ID", "const": 0},
                            {"title": "ALL", "const": 1},
                        ],
                    },
                    "id": {"type": "string"},
                },
            ),
        },
        "entities": {
            "type": "array",
            "items": _fox_object(
                "foxglove.SceneEntity",
                {
                    "timestamp": _FOX_TIME,
                    "frame_id": {"type": "string"},
                    "id": {"type": "string"},
                    "lifetime": _FOX_DURATION,
                    "frame_locked": {"type": "boolean"},
                    "metadata": {"type": "array", "items": _FOX_KEY_VALUE},
                    "arrows": _fox_unused("foxglove.ArrowPrimitive"),
                    "cubes": _fox_unused("foxglove.CubePrimitive"),
                    "spheres": {"type": "array", "items": _FOX_SPHERE},
                    "cylinders": {"type": "array", "items": _FOX_CYLINDER},
                    "lines": _fox_unused("foxglove.LinePrimitive"),
                    "triangles": _fox_unused("foxglove.TriangleListPrimitive"),
                    "texts": {"type": "array", "items": _FOX_TEXT},
                    "models": _fox_unused("foxglove.ModelPrimitive"),
                },
            ),
        },
    },
)

_EVENT_SCHEMA: dict[str, Any] = _fox_object(
    "flightsw.Event",
    {
        "t_s": {"type": "number", "description": "mission time of the last tick (null: none)"},
        "kind": {"type": "string", "description": "connection, arming, command, fault, ..."},
        "text": {"type": "string"},
        "fields": {"type": "object", "description": "free-form JSON"},
    },
)
_HEADER_SCHEMA: dict[str, Any] = _fox_object(
    "flightsw.LogHeader",
    {
        "log_format_version": {"type": "integer"},
        "software_version": {"type": "string"},
        "vehicle_id": {"type": "integer"},
        "scenario": {"type": "object", "description": "flightsw.core.config.Scenario"},
        "scenario_toml": {"type": "string", "description": "the scenario file (null: unknown)"},
        "started_unix_ns": {"type": "integer"},
    },
)

_COLOR_OWN = {"r": 0.1, "g": 0.45, "b": 0.95, "a": 1.0}
_COLOR_PEER = {"r": 0.95, "g": 0.6, "b": 0.1, "a": 1.0}
_COLOR_SETPOINT = {"r": 0.2, "g": 0.85, "b": 0.3, "a": 0.8}
_COLOR_OBSTACLE = {"r": 0.55, "g": 0.55, "b": 0.6, "a": 0.9}
_COLOR_DANGER = {"r": 0.95, "g": 0.15, "b": 0.1, "a": 0.25}
_COLOR_TEXT = {"r": 1.0, "g": 1.0, "b": 1.0, "a": 1.0}
_DRONE_DIAMETER_M = 1.0
_IDENTITY_Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _enu(n: float, e: float, d: float) -> dict[str, float]:
    return {"x": float(e), "y": float(n), "z": float(-d)}


def _yaw_q(yaw_ned_rad: float) -> dict[str, float]:
    """A rotation about ENU z by the heading (NED yaw is clockwise from north)."""
    half = 0.5 * (0.5 * math.pi - yaw_ned_rad)
    return {"x": 0.0, "y": 0.0, "z": math.sin(half), "w": math.cos(half)}


def _finite(*xs: float) -> bool:
    return all(math.isfinite(x) for x in xs)


def _entity(ts: dict[str, int], eid: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    """A ``foxglove.SceneEntity``; every primitive list present (empty if unused)."""
    out = {
        "timestamp": ts,
        "frame_id": SCENE_FRAME,
        "id": eid,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for kind in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        out[kind] = primitives.get(kind, [])
    return out


def _at(position: dict[str, float]) -> dict[str, Any]:
    return {"position": position, "orientation": _IDENTITY_Q}


def _sphere(position: dict[str, float], diameter_m: float, color: dict[str, float]):
    size = {"x": diameter_m, "y": diameter_m, "z": diameter_m}
    return {"pose": _at(position), "size": size, "color": color}


def _cylinder(position: dict[str, float], diameter_m: float, height_m: float, color):
    size = {"x": diameter_m, "y": diameter_m, "z": height_m}
    return {
        "pose": _at(position),
        "size": size,
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color,
    }


def _drone(ts: dict[str, int], eid: str, label: str, position: dict[str, float], color):
    """A drone: a sphere with its name above it."""
    above = {**position, "z": position["z"] + _DRONE_DIAMETER_M}
    text = {
        "pose": _at(above),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": _COLOR_TEXT,
        "text": label,
    }
    return _entity(ts, eid, spheres=[_sphere(position, _DRONE_DIAMETER_M, color)], texts=[text])
