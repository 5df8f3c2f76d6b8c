"""Flight logs: one MCAP file per vehicle and flight, holding everything ``step`` saw and did.

Every channel is JSON with a JSON schema (``jsonschema``), so Foxglove and PlotJuggler open
the file as it is. Channels (log time: the wall clock of the writer, ns; every message also
carries the mission time ``t_s`` and the tick number ``tick``):

- ``/flightsw/header``: the scenario (``msgspec.json.encode`` of
  :class:`~flightsw.core.config.Scenario`), its TOML text if known, the vehicle id, the
  software and log format versions. The same header is the file's ``flightsw`` metadata.
- ``/flightsw/step/inputs``: the :class:`~flightsw.core.agent.StepInputs` of each tick, every
  received message in arrival order with its wire type tag (``"type": "state"``, ...).
- ``/flightsw/step/outputs``: the :class:`~flightsw.core.agent.StepOutputs` of each tick but
  its diagnostics (setpoint, state message, plan request, plans).
- ``/flightsw/diagnostics``: the tick's :class:`~flightsw.core.agent.Diagnostics` (tracks,
  threat, phase, leader, d_rms ...), for plots.
- ``/flightsw/events``: free-form events (connection, arming, commands, faults): text + JSON.
- ``/flightsw/pose`` (``foxglove.PoseInFrame``) and ``/flightsw/scene``
  (``foxglove.SceneUpdate``): the vehicle, the peers it knows, its setpoint and the obstacles
  it tracks, in frame ``swarm`` with ENU axes (x east, y north, z up: Foxglove's 3D panel
  wants z up; the swarm frame itself is NED).

The structured channels are serialised generically from the dataclasses' and structs' type
hints, so a field added to ``StepInputs``, ``StepOutputs`` or ``Diagnostics`` is logged,
read back and compared by replay without a change here. numpy arrays become lists. Floats
round-trip exactly (shortest repr); JSON has no NaN or infinity, so those are written as the
strings ``"NaN"``, ``"Infinity"`` and ``"-Infinity"`` and read back as floats.

The writer closes a chunk and flushes the file at least every ``flush_interval_s`` (and at
every event), so a killed process leaves a file that :func:`read_flight_log` reads up to the
last flush; :meth:`FlightLogWriter.close` adds the summary and footer.

The package: :mod:`.topics` (channels, versions, the error), :mod:`.codec` (the typed JSON
codec and schemas), :mod:`.foxglove` (what Foxglove draws), :mod:`.writer`, :mod:`.reader`.
"""

from flightsw.flightlog.codec import UnknownMessage, decoder, encoder, json_schema
from flightsw.flightlog.reader import (
    Channels,
    FlightLog,
    LogEvent,
    LogHeader,
    read_channels,
    read_flight_log,
)
from flightsw.flightlog.topics import (
    DIAGNOSTICS_TOPIC,
    EVENTS_TOPIC,
    HEADER_TOPIC,
    INPUTS_TOPIC,
    LOG_FORMAT_VERSION,
    METADATA_NAME,
    OUTPUTS_TOPIC,
    POSE_TOPIC,
    SCENE_FRAME,
    SCENE_TOPIC,
    FlightLogError,
)
from flightsw.flightlog.writer import FlightLogWriter, ManualClock, software_version

__all__ = [
    "DIAGNOSTICS_TOPIC", "EVENTS_TOPIC", "HEADER_TOPIC", "INPUTS_TOPIC", "LOG_FORMAT_VERSION",
    "METADATA_NAME", "OUTPUTS_TOPIC", "POSE_TOPIC", "SCENE_FRAME", "SCENE_TOPIC", "Channels",
    "FlightLog", "FlightLogError", "FlightLogWriter", "LogEvent", "LogHeader", "ManualClock",
    "UnknownMessage", "decoder", "encoder", "json_schema", "read_channels", "read_flight_log",
    "software_version",
]  # fmt: skip
