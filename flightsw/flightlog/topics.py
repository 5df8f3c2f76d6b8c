"""The flight log's channels, format version and error."""

from __future__ import annotations

from flightsw.errors import UsageError

LOG_FORMAT_VERSION = 1
"""Bumped when a reader of the previous version could not read the new files."""

HEADER_TOPIC = "/flightsw/header"
INPUTS_TOPIC = "/flightsw/step/inputs"
OUTPUTS_TOPIC = "/flightsw/step/outputs"
DIAGNOSTICS_TOPIC = "/flightsw/diagnostics"
EVENTS_TOPIC = "/flightsw/events"
POSE_TOPIC = "/flightsw/pose"
SCENE_TOPIC = "/flightsw/scene"
SCENE_FRAME = "swarm"
METADATA_NAME = "flightsw"


class FlightLogError(UsageError):
    """A file that is not a flight log this version can read."""
