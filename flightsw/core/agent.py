"""One vehicle's decisions: the pure step function of Algorithm 1.

``step(state, inputs) -> (state, outputs)`` is everything a vehicle decides. It reads no clock
and does no I/O: the agent runtime, the fast simulator and log replay all drive this function.

Phases (the paper's Global Routine, Algorithm 1):

- ``form_up``: hold the slot at the route's start until every vehicle reports itself in its
  slot; then agree a departure time (the earliest one proposed, a moment in the future so that
  every peer hears it before it comes);
- ``cruise``: the TShape's reference (the desired swarm centroid) advances along the route;
  each vehicle tracks its slot with the reference velocity as feed-forward;
- ``avoid`` / ``reform``: the obstacle phases (entered from cruise once a threat is raised);
- ``arrived``: the reference has stopped at the goal and the vehicle is in its slot.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from enum import StrEnum
from functools import cached_property

import numpy as np

from flightsw.core.config import Scenario
from flightsw.core.formation import formation_slots_fr_m
from flightsw.core.messages import DetectionMsg, StateMsg
from flightsw.core.metrics import d_rms_from_radii_m
from flightsw.core.paper_estimate import Motion, filter_motion
from flightsw.core.route import RouteProfile
from flightsw.core.threat import Threat, ThreatParams, assess
from flightsw.core.tracking import (
    TrackerParams,
    TrackerState,
    ingest,
    max_std_m,
    predict_track,
)
from flightsw.core.tshape import TShape, fr_to_ne, heading_rad
from flightsw.core.validate import check_message


class Phase(StrEnum):
    FORM_UP = "form_up"
    CRUISE = "cruise"
    AVOID = "avoid"
    REFORM = "reform"
    ARRIVED = "arrived"


@dataclass(frozen=True)
class Mission:
    """What every vehicle knows of the mission, derived once from the scenario."""

    size: int
    slots_fr_m: np.ndarray
    """Model slots ``(m, 2)`` (forward, right) about the formation centroid; slot 0 is the apex."""
    route: RouteProfile
    heading_rad: float
    altitude_m: float
    arrival_tolerance_m: float
    form_tolerance_m: float
    """A vehicle is "in its slot" for departure when closer than this and nearly still."""
    min_separation_m: float = 2.0
    tracker: TrackerParams = field(default_factory=TrackerParams)
    threat: ThreatParams = field(default_factory=ThreatParams)
    go_delay_s: float = 1.0
    """How far ahead the departure time is set, so every peer hears it first."""

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Mission:
        m = scenario.mission
        start, goal = np.asarray(m.start_ne_m, float), np.asarray(m.goal_ne_m, float)
        return cls(
            size=scenario.swarm.size,
            slots_fr_m=formation_slots_fr_m(scenario.swarm),
            route=RouteProfile(
                start, goal, scenario.swarm.cruise_speed_m_s, scenario.swarm.max_accel_m_s2
            ),
            heading_rad=heading_rad(start, goal),
            altitude_m=m.altitude_m,
            arrival_tolerance_m=m.arrival_tolerance_m,
            form_tolerance_m=min(0.5, m.arrival_tolerance_m),
            min_separation_m=scenario.swarm.min_separation_m,
            tracker=TrackerParams(
                range_sigma_m=max(scenario.sensor.range_noise_m, 0.01),
                bearing_sigma_rad=max(scenario.sensor.bearing_noise_rad, 1e-4),
            ),
        )

    def tshape(self, reference_ne_m: np.ndarray) -> TShape:
        return TShape(self.slots_fr_m, reference_ne_m, self.heading_rad)

    @cached_property
    def cruise_vel_ne_m_s(self) -> np.ndarray:
        """The swarm's planned velocity along the route."""
        return self.route.direction_ne * self.route.cruise_speed_m_s

    @cached_property
    def slot_offsets_ne_m(self) -> np.ndarray:
        """Slot offsets from the reference on the route's heading, ``(m, 2)`` north-east."""
        return fr_to_ne(self.slots_fr_m, self.heading_rad)

    @cached_property
    def model_radii_m(self) -> tuple[float, ...]:
        """Each slot's distance to the model centroid (the paper's d_c)."""
        model = self.slots_fr_m[: self.size]
        return tuple(np.linalg.norm(model - model.mean(axis=0), axis=1).tolist())


@dataclass(frozen=True)
class VehicleState:
    """Own state from the autopilot, swarm frame (NED, m and m/s), shapes ``(3,)``."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray


@dataclass(frozen=True)
class Setpoint:
    """What the autopilot is told to fly: position with velocity feed-forward, swarm frame."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    yaw_rad: float


@dataclass(frozen=True)
class StepInputs:
    t_s: float
    own: VehicleState
    messages: tuple[object, ...] = ()
    """Peer messages received since the previous step, in arrival order, not yet checked."""
    detections: tuple[DetectionMsg, ...] = ()
    """This vehicle's own sensor returns since the previous step."""


@dataclass(frozen=True)
class TrackView:
    """A confirmed track as this vehicle sees it now (predicted to the step's time)."""

    track_id: int
    pos_ne_m: tuple[float, float]
    vel_ne_m_s: tuple[float, float]
    radius_m: float
    pos_sigma_m: float
    hits: int
    motion: Motion
    paper_v_obs_m_s: float
    """Equation (3) from this vehicle's own last two returns (NaN if it has none)."""
    paper_vel_ne_m_s: tuple[float, float]
    paper_motion: Motion


@dataclass(frozen=True)
class Diagnostics:
    phase: Phase
    leader_id: int
    slot: int
    slot_error_m: float
    reference_ne_m: tuple[float, float]
    d_rms_m: float
    peers_known: int
    tracks: tuple[TrackView, ...] = ()
    threat: Threat | None = None
    """The most urgent raised threat, else the closest call, else None."""
    dropped: Mapping[str, int] = field(default_factory=dict)
    """Received messages dropped so far, by reason."""


@dataclass(frozen=True)
class StepOutputs:
    setpoint: Setpoint
    state_msg: StateMsg
    diagnostics: Diagnostics


@dataclass(frozen=True)
class AgentState:
    mission: Mission
    vehicle_id: int
    """1-based, as ``flightsw agent --id N`` and the MAVLink system id."""
    phase: Phase = Phase.FORM_UP
    slot: int = 0
    go_time_s: float | None = None
    peers: Mapping[int, StateMsg] = field(default_factory=dict)
    """Latest message of each peer, by vehicle id."""
    tracker: TrackerState = field(default_factory=TrackerState)
    dropped: Mapping[str, int] = field(default_factory=dict)


def initial_state(mission: Mission, vehicle_id: int) -> AgentState:
    """Before the first step. Slots are held in vehicle-id order."""
    if not 1 <= vehicle_id <= mission.size:
        raise ValueError(f"vehicle id {vehicle_id} outside 1..{mission.size}")
    return AgentState(mission=mission, vehicle_id=vehicle_id, slot=vehicle_id - 1)


def _receive(
    state: AgentState, messages: tuple[object, ...]
) -> tuple[dict[int, StateMsg], list[DetectionMsg], Mapping[str, int]]:
    """Check every received message; keep the newest state of each peer and the detections."""
    peers = dict(state.peers)
    detections: list[DetectionMsg] = []
    dropped = state.dropped
    for msg in messages:
        reason = check_message(msg, state.mission.size, state.vehicle_id)
        if reason is not None:
            dropped = {**dropped, reason: dropped.get(reason, 0) + 1}
        elif isinstance(msg, DetectionMsg):
            detections.append(msg)
        else:
            old = peers.get(msg.sender_id)
            if old is None or msg.t_s >= old.t_s:
                peers[msg.sender_id] = msg
    return peers, detections, dropped


def _perceive(
    state: AgentState,
    detections: list[DetectionMsg],
    t_s: float,
    own_ne: tuple[float, ...],
    reference_ne: np.ndarray,
    phase: Phase,
) -> tuple[TrackerState, tuple[TrackView, ...], Threat | None]:
    """Fuse own and peers' detections; assess every confirmed track against the plan."""
    mission = state.mission
    params = mission.tracker
    tracker = state.tracker
    if detections or tracker.tracks or tracker.pending:
        tracker = ingest(tracker, detections, t_s, params)
    if not tracker.tracks:
        return tracker, (), None
    planned_vel = np.zeros(2) if phase is Phase.ARRIVED else mission.cruise_vel_ne_m_s
    offsets = mission.slot_offsets_ne_m[: mission.size]
    views, threats = [], []
    for track in tracker.tracks:
        if not track.confirmed:
            continue
        now = predict_track(track, t_s, params)
        threats.append(
            assess(track, t_s, reference_ne, planned_vel, offsets,
                   mission.min_separation_m, params, mission.threat)
        )  # fmt: skip
        pos, vel = now.pos_ne_m.tolist(), now.vel_ne_m_s.tolist()
        own = track.paper.get(state.vehicle_id)
        fresh = own is not None and t_s - own.t_s <= 1.0
        views.append(
            TrackView(
                track_id=track.track_id,
                pos_ne_m=(pos[0], pos[1]),
                vel_ne_m_s=(vel[0], vel[1]),
                radius_m=track.radius_m,
                pos_sigma_m=max_std_m(now.P[:2, :2]),
                hits=track.hits,
                motion=filter_motion(pos, vel, own_ne),
                paper_v_obs_m_s=own.v_obs_m_s if fresh else math.nan,
                paper_vel_ne_m_s=own.velocity_ne_m_s if fresh else (math.nan, math.nan),
                paper_motion=own.motion if fresh else Motion.UNKNOWN,
            )
        )
    raised = [th for th in threats if th.raised]
    if raised:
        threat = min(raised, key=lambda th: th.time_to_impact_s)
    else:
        threat = min(threats, key=lambda th: th.miss_distance_m - th.danger_radius_m, default=None)
    return tracker, tuple(views), threat


def _reference(mission: Mission, phase: Phase, go_time_s: float | None, t_s: float):
    """Reference (desired centroid) position and velocity, ``(2,)`` each, north-east."""
    if phase is Phase.FORM_UP or go_time_s is None:
        return np.asarray(mission.route.start_ne_m, float), np.zeros(2)
    return mission.route.reference(t_s - go_time_s)


def step(state: AgentState, inputs: StepInputs) -> tuple[AgentState, StepOutputs]:
    """Advance one vehicle's decisions by one tick. Pure: same inputs, same outputs."""
    mission = state.mission
    t = inputs.t_s
    peers, peer_detections, dropped = _receive(state, inputs.messages)
    pos = tuple(inputs.own.pos_ned_m.tolist())
    vel = tuple(inputs.own.vel_ned_m_s.tolist())
    own_ne = pos[:2]

    phase, go_time = state.phase, state.go_time_s
    for msg in peers.values():
        if msg.go_time_s is not None and (go_time is None or msg.go_time_s < go_time):
            go_time = msg.go_time_s

    ref_ne, ref_vel_ne = _reference(mission, phase, go_time, t)
    slot_ne = ref_ne + mission.slot_offsets_ne_m[state.slot]
    slot_error = math.hypot(own_ne[0] - slot_ne[0], own_ne[1] - slot_ne[1])
    speed = math.hypot(vel[0], vel[1])

    ready = slot_error <= mission.form_tolerance_m and speed <= 0.5
    if phase is Phase.FORM_UP:
        everyone_ready = (
            ready and len(peers) == mission.size - 1 and all(p.ready for p in peers.values())
        )
        if go_time is None and everyone_ready:
            go_time = t + mission.go_delay_s
        if go_time is not None and t >= go_time:
            phase = Phase.CRUISE
    elif phase is Phase.CRUISE:
        tau = t - (go_time if go_time is not None else t)
        if tau >= mission.route.duration_s and slot_error <= mission.arrival_tolerance_m:
            phase = Phase.ARRIVED

    if phase is not state.phase:  # the reference of the new phase applies at once
        ref_ne, ref_vel_ne = _reference(mission, phase, go_time, t)
        slot_ne = ref_ne + mission.slot_offsets_ne_m[state.slot]

    tracker, tracks, threat = _perceive(
        state, [*inputs.detections, *peer_detections], t, own_ne, ref_ne, phase
    )

    down_m = -mission.altitude_m
    setpoint = Setpoint(
        pos_ned_m=np.array([slot_ne[0], slot_ne[1], down_m]),
        vel_ned_m_s=np.array([ref_vel_ne[0], ref_vel_ne[1], 0.0]),
        yaw_rad=mission.heading_rad,
    )
    msg = StateMsg(
        sender_id=state.vehicle_id,
        t_s=t,
        pos_ned_m=pos,
        vel_ned_m_s=vel,
        phase=phase.value,
        slot=state.slot,
        ready=ready,
        go_time_s=go_time,
    )
    diagnostics = Diagnostics(
        phase=phase,
        leader_id=_leader_id(state.vehicle_id, state.slot, peers),
        slot=state.slot,
        slot_error_m=slot_error,
        reference_ne_m=(float(ref_ne[0]), float(ref_ne[1])),
        d_rms_m=_d_rms_known(mission, state, own_ne, peers),
        peers_known=len(peers),
        tracks=tracks,
        threat=threat,
        dropped=dropped,
    )
    new_state = AgentState(
        state.mission, state.vehicle_id, phase, state.slot, go_time, peers, tracker, dropped
    )
    return new_state, StepOutputs(setpoint, msg, diagnostics)


def _leader_id(own_id: int, own_slot: int, peers: Mapping[int, StateMsg]) -> int:
    """The vehicle holding the apex slot (slot 0), as far as this vehicle knows."""
    if own_slot == 0:
        return own_id
    for pid, msg in peers.items():
        if msg.slot == 0:
            return pid
    return 0


def _d_rms_known(
    mission: Mission,
    state: AgentState,
    own_ne: tuple[float, ...],
    peers: Mapping[int, StateMsg],
) -> float:
    """d_rms over this vehicle and the peers it knows (NaN until it knows them all)."""
    if len(peers) < mission.size - 1:
        return math.nan
    radii = mission.model_radii_m
    return d_rms_from_radii_m(
        [own_ne, *(p.pos_ned_m for p in peers.values())],
        [radii[state.slot], *(radii[p.slot] for p in peers.values())],
    )
