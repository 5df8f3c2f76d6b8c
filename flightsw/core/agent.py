"""One vehicle's decisions: the pure step function of Algorithm 1.

``step(state, inputs) -> (state, outputs)`` is everything a vehicle decides. It reads no clock
and does no I/O: the agent runtime, the fast simulator and log replay all drive this function.

Phases (the paper's Global Routine, Algorithm 1):

- ``form_up``: hold the slot at the route's start until every vehicle reports itself in its
  slot; then agree a departure time (the earliest one proposed, a moment in the future so that
  every peer hears it before it comes);
- ``cruise``: the TShape's reference (the desired swarm centroid) advances along the route;
  each vehicle tracks its slot with the reference velocity as feed-forward;
- ``avoid``: a swarm plan (:mod:`flightsw.core.coordination`) is in force: fly its timed
  waypoints until the highest formation disturbance;
- ``reform``: back to the slot on the reference, which never stopped advancing, until the
  vehicle is in its slot and the d_rms it sees is small (:class:`ReformParams`);
- ``arrived``: the reference has stopped at the goal and the vehicle is in its slot.

The reference is the same function of time for every vehicle (the route's profile from the
agreed departure time), so the swarm never waits for any one vehicle — but for ground it could
never make up: with little speed margin (at 1.0 the vehicles cruise at their top speed), while
the swarm re-forms, the reference goes no further than the rearmost vehicle can still follow
to its slot before the goal (:func:`_reference_gives_way`); every vehicle computes it from
the same states. While a plan is flown,
every vehicle registers the plan's waypoints onto the formation on that reference
(:mod:`flightsw.core.reform`): slots, and with the apex the leader, move to whoever the
registration gives them, with hysteresis.

The dedicated-leader baseline (``unique``, :mod:`flightsw.core.unique`) is the exception: the
slots never change, followers hold their slot relative to the leader's actual position, and the
leader's route clock waits for it after an avoidance.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import TypedDict, cast

import msgspec
import numpy as np

from flightsw.core.avoidance import climb_energy_per_cell
from flightsw.core.config import Scenario
from flightsw.core.coordination import (
    PlanningState,
    absorb,
    broadcast,
    choose,
    may_request,
    noted_need,
    proposes,
    requested,
    reserve_due,
    to_broadcast,
)
from flightsw.core.energy import RotorcraftPowerModel
from flightsw.core.formation import formation_slots_fr_m
from flightsw.core.messages import (
    DetectionMsg,
    ObstacleEstimate,
    PlanMsg,
    StateMsg,
    plan_obstacles,
    state_ne_at,
)
from flightsw.core.methods import FormationMethod, method_from_config
from flightsw.core.methods.base import Tick
from flightsw.core.methods.cpsr import Cpsr
from flightsw.core.metrics import d_rms_from_radii_m
from flightsw.core.paper_estimate import Motion, filter_motion
from flightsw.core.phase import Phase as Phase  # re-exported: every shell names phases
from flightsw.core.phase import PhaseInputs, next_phase
from flightsw.core.planner import (
    LayeredGrid,
    PlannerParams,
    PlanRequest,
    goal_steps,
    plan_altitude,
    plan_clearance_m,
    plan_request,
    plan_setpoint,
)
from flightsw.core.reform import ReformParams, Registration
from flightsw.core.route import RouteProfile
from flightsw.core.safety import (
    SafetyParams,
    commanded_velocity,
    limit_speed,
    neighbours_of,
    safe_velocity,
)
from flightsw.core.threat import Threat, ThreatParams, assess, at_altitude, plannable
from flightsw.core.tracking import (
    Track,
    TrackerParams,
    TrackerState,
    ingest,
    max_std_m,
    predict_track,
    recently_seen,
)
from flightsw.core.tshape import TShape, fr_to_ne, heading_rad
from flightsw.core.unique import (
    LEADER_ID,
    follower_target,
)
from flightsw.core.validate import check_message


class _CommonTrackerArgs(TypedDict):
    """The :class:`TrackerParams` fields set alike for every sensor source."""

    range_sigma_m: float
    bearing_sigma_rad: float
    observer_sigma_m: float
    paper_window_s: float
    view_heading_rad: float


def _tracker_params(scenario: Scenario, route_heading_rad: float) -> TrackerParams:
    """The tracker for the scenario's sensor. ADS-B reports (``sensor.source = "adsb"``)
    come about twice a second per vehicle, from a cooperative transmitter, without clutter,
    and from any range all around: two reports confirm a track, and a track coasts only
    when a report is late by more than two periods."""
    sensor = scenario.sensor
    common: _CommonTrackerArgs = dict(
        range_sigma_m=max(sensor.range_noise_m, 0.01),
        bearing_sigma_rad=max(sensor.bearing_noise_rad, 1e-4),
        observer_sigma_m=scenario.swarm.position_sigma_m,
        paper_window_s=sensor.paper_window_s,
        view_heading_rad=route_heading_rad,
    )
    if sensor.source == "adsb":
        return TrackerParams(
            **common, view_range_m=math.inf, view_half_fov_rad=math.pi, confirm_hits=2,
            confirm_window_s=1.5, coasting_s=1.5,
        )  # fmt: skip
    return TrackerParams(
        **common,
        view_range_m=sensor.range_m,
        view_half_fov_rad=0.5 * math.radians(sensor.fov_deg),
    )


def _layered_grid(scenario: Scenario) -> LayeredGrid | None:
    """The scenario's 3-D grid, if it asks for one: its band, the vehicles' climb and
    descent rates, and a climb's work in the grid's energy unit for the power model's
    vehicle at cruise."""
    if scenario.method.grid != "3d":
        return None
    swarm = scenario.swarm
    power = RotorcraftPowerModel()
    cruise_w = float(power.level_power_w(np.asarray(swarm.cruise_speed_m_s)))
    low, high = scenario.method.altitude_band_m
    return LayeredGrid(
        band_m=(low, high),
        max_climb_m_s=swarm.max_climb_m_s,
        max_descent_m_s=swarm.max_descent_m_s,
        climb_energy_per_cell=climb_energy_per_cell(
            power.mass_kg, swarm.cruise_speed_m_s, cruise_w
        ),
    )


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
    max_speed_m_s: float = 4.0
    seed: int = 1
    tracker: TrackerParams = field(default_factory=TrackerParams)
    threat: ThreatParams = field(default_factory=ThreatParams)
    planner: PlannerParams = field(default_factory=PlannerParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    peer_timeout_s: float = 1.0
    """A peer silent for longer is left out of the swarm's decisions."""
    method: FormationMethod = field(default_factory=Cpsr)
    """What the formation method decides (:mod:`flightsw.core.methods`): cpsr re-assigns
    slots along a plan; the baselines keep them, follow a dedicated leader, fly ORCA
    without plans, or stop while threatened."""
    cell_margin_m: float = 1.0
    """The avoidance grid's room for tracking error (cell = √2 (separation + it))."""
    lambda_: float = 0.0
    """TPS regulariser of the registration: 0 is the optimal assignment."""
    reform: ReformParams = field(default_factory=ReformParams)
    """Registration along a plan (sample period, hysteresis) and when re-formation is done
    (slot error and d_rms thresholds, 1 m each by default)."""
    go_delay_s: float = 1.0
    """How far ahead the departure time is set, so every peer hears it first."""
    sensor_carriers: frozenset[int] | None = None
    """Vehicle ids that carry the obstacle sensor (None: every vehicle)."""
    layered: LayeredGrid | None = None
    """Plans on a 3-D grid (``method.grid = "3d"``); None: on the level one."""

    @classmethod
    def from_scenario(cls, scenario: Scenario) -> Mission:
        m = scenario.mission
        start, goal = np.asarray(m.start_ne_m, float), np.asarray(m.goal_ne_m, float)
        # Two vehicles' position errors, differenced along the line between them.
        relative_sigma_m = math.sqrt(2.0) * scenario.swarm.position_sigma_m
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
            max_speed_m_s=scenario.swarm.max_speed_m_s,
            seed=scenario.method.seed,
            method=method_from_config(scenario.method),
            lambda_=scenario.method.lambda_,
            threat=ThreatParams(k_sigma=scenario.method.danger_k_sigma),
            safety=SafetyParams(margin_m=max(SafetyParams.margin_m, 3.0 * relative_sigma_m)),
            cell_margin_m=scenario.method.cell_margin_m,
            planner=PlannerParams(proposers=scenario.method.proposers),
            tracker=_tracker_params(scenario, heading_rad(start, goal)),
            sensor_carriers=None
            if scenario.sensor.carried_by is None
            else frozenset(scenario.sensor.carried_by),
            layered=_layered_grid(scenario),
        )

    def tshape(self, reference_ne_m: np.ndarray) -> TShape:
        return TShape(self.slots_fr_m, reference_ne_m, self.heading_rad)

    @cached_property
    def cruise_vel_ne_m_s(self) -> np.ndarray:
        """The swarm's planned velocity along the route."""
        vel: np.ndarray = self.route.direction_ne * self.route.cruise_speed_m_s
        return vel

    @cached_property
    def slot_offsets_ne_m(self) -> np.ndarray:
        """Slot offsets from the reference on the route's heading, ``(m, 2)`` north-east."""
        return fr_to_ne(self.slots_fr_m, self.heading_rad)

    @cached_property
    def model_radii_m(self) -> tuple[float, ...]:
        """Each slot's distance to the model centroid (the paper's d_c)."""
        model = self.slots_fr_m[: self.size]
        return tuple(np.linalg.norm(model - model.mean(axis=0), axis=1).tolist())


# The records below are built every tick on every vehicle: msgspec structs, which construct in
# a quarter of a frozen dataclass's time (the flight-log codec and replay take both).


class VehicleState(msgspec.Struct, frozen=True):
    """Own state from the autopilot, swarm frame (NED, m and m/s), shapes ``(3,)``."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray


class Setpoint(msgspec.Struct, frozen=True):
    """What the autopilot is told to fly: position with velocity feed-forward, swarm frame."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    yaw_rad: float


class StepInputs(msgspec.Struct, frozen=True):
    t_s: float
    own: VehicleState
    messages: tuple[object, ...] = ()
    """Peer messages received since the previous step, in arrival order, not yet checked."""
    messages_checked: bool = False
    """The messages are this software's own, made by its vehicles in this process (the fast
    simulator's bus): they are not checked again. Anything from a network is."""
    detections: tuple[DetectionMsg, ...] = ()
    """This vehicle's own sensor returns since the previous step."""
    own_plan: PlanMsg | None = None
    """The plan made for this vehicle's latest :class:`PlanRequest`, once it is ready."""


class TrackView(msgspec.Struct, frozen=True):
    """A confirmed track as this vehicle sees it now (predicted to the step's time)."""

    track_id: int
    pos_ne_m: tuple[float, float]
    vel_ne_m_s: tuple[float, float]
    radius_m: float
    pos_sigma_m: float
    hits: int
    motion: Motion
    paper_v_obs_m_s: float
    """Equation (3) from this vehicle's own returns, its latest against the latest at least
    ``TrackerParams.paper_window_s`` older (NaN if it has none that far apart)."""
    paper_vel_ne_m_s: tuple[float, float]
    paper_motion: Motion


class Diagnostics(msgspec.Struct, frozen=True):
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
    dropped: Mapping[str, int] = msgspec.field(default_factory=dict)
    """Received messages dropped so far, by reason."""
    plan_epoch: int = 0
    plan_proposer: int = 0
    """Epoch and proposer of the adopted plan (0: none)."""
    safety_active: bool = False
    """The safety filter changed this tick's setpoint."""
    safety_interventions: int = 0
    """Times the safety filter has started intervening, so far."""
    e_tps: float = 0.0
    """E_TPS bending energy ``tr(wᵀΦw)`` of the last registration (dimensionless, TPS-RPM
    for λ > 0; 0 for the optimal assignment of λ = 0)."""
    temperature: float = 0.0
    """Final annealing temperature of the last registration, m² (0 for λ = 0)."""


class StepOutputs(msgspec.Struct, frozen=True):
    setpoint: Setpoint
    state_msg: StateMsg
    diagnostics: Diagnostics
    plan_request: PlanRequest | None = None
    """A plan to be made off the control loop; its result comes back as ``own_plan``."""
    plans: tuple[PlanMsg, ...] = ()
    """Plans to broadcast to the peers."""


class AgentState(msgspec.Struct, frozen=True):
    mission: Mission
    vehicle_id: int
    """1-based, as ``flightsw agent --id N`` and the MAVLink system id."""
    phase: Phase = Phase.FORM_UP
    slot: int = 0
    go_time_s: float | None = None
    peers: Mapping[int, StateMsg] = msgspec.field(default_factory=dict)
    """Latest message of each peer, by vehicle id."""
    tracker: TrackerState = msgspec.field(default_factory=TrackerState)
    dropped: Mapping[str, int] = msgspec.field(default_factory=dict)
    planning: PlanningState = msgspec.field(default_factory=PlanningState)
    safety_active: bool = False
    safety_interventions: int = 0
    registration: Registration | None = None
    """The assignment held along the latest plan flown (cpsr)."""
    lag_s: float = 0.0
    """Route time the reference has given up: the dedicated leader's waits (unique baseline),
    or the ground the swarm could not make up after a plan (cpsr, :func:`_reference_gives_way`)."""
    reference_stopped: bool = False
    """The reference stood still at the last step (the dedicated leader waiting for itself,
    or the brake baseline stopped by a threat)."""
    last_t_s: float | None = None


def initial_state(mission: Mission, vehicle_id: int) -> AgentState:
    """Before the first step. Slots are held in vehicle-id order."""
    if not 1 <= vehicle_id <= mission.size:
        raise ValueError(f"vehicle id {vehicle_id} outside 1..{mission.size}")
    return AgentState(mission=mission, vehicle_id=vehicle_id, slot=vehicle_id - 1)


def _receive(
    state: AgentState, messages: tuple[object, ...], checked: bool = False
) -> tuple[dict[int, StateMsg], list[DetectionMsg], list[PlanMsg], Mapping[str, int]]:
    """Check every received message (unless ``checked``); keep the newest state of each
    peer, the detections and the plans."""
    peers = dict(state.peers)
    detections: list[DetectionMsg] = []
    plans: list[PlanMsg] = []
    dropped = state.dropped
    for msg in messages:
        reason = None if checked else check_message(msg, state.mission.size, state.vehicle_id)
        if reason is not None:
            dropped = {**dropped, reason: dropped.get(reason, 0) + 1}
        elif isinstance(msg, DetectionMsg):
            detections.append(msg)
        elif isinstance(msg, PlanMsg):
            plans.append(msg)
        else:
            peer = cast(StateMsg, msg)  # passed check_message, and neither of the others
            old = peers.get(peer.sender_id)
            if old is None or peer.t_s >= old.t_s:
                peers[peer.sender_id] = peer
    return peers, detections, plans, dropped


def _observers_ne_m(
    state: AgentState, own_ne: tuple[float, ...], live: Mapping[int, StateMsg], t_s: float
) -> np.ndarray:
    """Where the vehicles with an obstacle sensor are now, this one and its live peers
    (their last reports carried forward), ``(k, 2)``."""
    carriers = state.mission.sensor_carriers
    out = [own_ne[:2]] if carriers is None or state.vehicle_id in carriers else []
    for vid, m in live.items():
        if carriers is None or vid in carriers:
            out.append(state_ne_at(m, t_s))
    return np.array(out, dtype=float).reshape(-1, 2)


def _perceive(
    state: AgentState,
    detections: list[DetectionMsg],
    t_s: float,
    own_ne: tuple[float, ...],
    reference_ne: np.ndarray,
    phase: Phase,
    live: Mapping[int, StateMsg],
) -> tuple[TrackerState, list[Track], tuple[TrackView, ...], Threat | None, list[Threat]]:
    """Fuse own and peers' detections; predict every confirmed track to now (returned for
    the rest of the step to share) and assess each one seen lately against the plan. Returns
    the most urgent threat and every assessment."""
    mission = state.mission
    params = mission.tracker
    tracker = state.tracker
    if detections or tracker.tracks or tracker.pending:
        observers = _observers_ne_m(state, own_ne, live, t_s)
        tracker = ingest(tracker, detections, t_s, params, observers)
    if not tracker.tracks:
        return tracker, [], (), None, []
    planned_vel = np.zeros(2) if phase is Phase.ARRIVED else mission.cruise_vel_ne_m_s
    offsets = mission.slot_offsets_ne_m[: mission.size]
    views, threats, confirmed = [], [], []
    for track in tracker.tracks:
        if not track.confirmed:
            continue
        now = predict_track(track, t_s, params)
        confirmed.append(now)
        if recently_seen(track, t_s, params):
            threats.append(
                assess(
                    now,
                    t_s=t_s,
                    reference_ne_m=reference_ne,
                    planned_vel_ne_m_s=planned_vel,
                    slot_offsets_ne_m=offsets,
                    min_separation_m=mission.min_separation_m,
                    tracker=params,
                    params=mission.threat,
                    formation_alt_m=mission.altitude_m,
                )
            )
        pos, vel = now.pos_ne_m.tolist(), now.vel_ne_m_s.tolist()
        paper = track.paper.get(state.vehicle_id)
        own = paper if paper is not None and t_s - paper.t_s <= 1.0 else None  # fresh
        views.append(
            TrackView(
                track_id=track.track_id,
                pos_ne_m=(pos[0], pos[1]),
                vel_ne_m_s=(vel[0], vel[1]),
                radius_m=track.radius_m,
                pos_sigma_m=max_std_m(now.P[:2, :2]),
                hits=track.hits,
                motion=filter_motion(pos, vel, own_ne),
                paper_v_obs_m_s=own.v_obs_m_s if own is not None else math.nan,
                paper_vel_ne_m_s=own.velocity_ne_m_s if own is not None else (math.nan, math.nan),
                paper_motion=own.motion if own is not None else Motion.UNKNOWN,
            )
        )
    raised = [th for th in threats if th.raised]
    threat: Threat | None
    if raised:
        threat = min(raised, key=lambda th: th.time_to_impact_s)
    else:
        threat = min(threats, key=lambda th: th.miss_distance_m - th.danger_radius_m, default=None)
    return tracker, confirmed, tuple(views), threat, threats


def _reference(
    mission: Mission, phase: Phase, go_time_s: float | None, t_s: float, lag_s: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Reference (desired centroid) position and velocity, ``(2,)`` each, north-east.
    ``lag_s``: route time the dedicated leader has waited (0 but in the unique baseline)."""
    if phase is Phase.FORM_UP or go_time_s is None:
        return np.asarray(mission.route.start_ne_m, float), np.zeros(2)
    return mission.route.reference(t_s - go_time_s - lag_s)


def _follows_leader(state: AgentState, phase: Phase, live: Mapping[int, StateMsg]) -> bool:
    """Does this vehicle take its slot relative to a leader's actual position (a follower
    of the unique baseline, its leader heard, after departure)?"""
    return state.mission.method.follows_leader(state, phase, live)


def _slot_target(
    state: AgentState,
    phase: Phase,
    slot: int,
    go_time: float | None,
    t: float,
    lag_s: float,
    live: Mapping[int, StateMsg],
    reference_stopped: bool = False,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The reference (desired centroid), the vehicle's slot on it and the velocity
    feed-forward, ``(2,)`` each, north-east. A unique-baseline follower's reference is the
    centroid the leader's actual position implies."""
    mission = state.mission
    offsets = mission.slot_offsets_ne_m
    if _follows_leader(state, phase, live):
        slot_ne, vel = follower_target(live[LEADER_ID], t, offsets[slot], offsets[0])
        return slot_ne - offsets[slot], slot_ne, vel
    ref_ne, ref_vel_ne = _reference(mission, phase, go_time, t, lag_s)
    if reference_stopped:
        ref_vel_ne = np.zeros(2)  # the route clock is stopped: so is the slot
    return ref_ne, ref_ne + offsets[slot], ref_vel_ne


def step(state: AgentState, inputs: StepInputs) -> tuple[AgentState, StepOutputs]:
    """Advance one vehicle's decisions by one tick. Pure: same inputs, same outputs."""
    mission = state.mission
    t = inputs.t_s
    peers, peer_detections, peer_plans, dropped = _receive(
        state, inputs.messages, inputs.messages_checked
    )
    live = {i: m for i, m in peers.items() if t - m.t_s <= mission.peer_timeout_s}
    pos = tuple(inputs.own.pos_ned_m.tolist())
    vel = tuple(inputs.own.vel_ned_m_s.tolist())
    own_ne = pos[:2]

    phase, go_time, lag = state.phase, state.go_time_s, state.lag_s
    for msg in peers.values():
        if msg.go_time_s is not None and (go_time is None or msg.go_time_s < go_time):
            go_time = msg.go_time_s

    ref_ne, slot_ne, ref_vel_ne = _slot_target(
        state, phase, state.slot, go_time, t, lag, live, state.reference_stopped
    )
    slot_error = math.hypot(own_ne[0] - slot_ne[0], own_ne[1] - slot_ne[1])
    speed = math.hypot(vel[0], vel[1])
    d_rms = _d_rms_known(mission, state, own_ne, live)

    tracker, confirmed, tracks, threat, threats = _perceive(
        state,
        [*inputs.detections, *peer_detections],
        t,
        own_ne,
        ref_ne,
        phase,
        live,
    )
    own_plans = [inputs.own_plan] if inputs.own_plan is not None else []
    planning = choose(absorb(state.planning, [*own_plans, *peer_plans]), t)
    flown = planning.flown(t)  # the plan being flown this tick, if any
    # A plan the live track shows unsafe is flown on until the next epoch's plan (asked for
    # below) starts: flying on beats dropping to the slot, and the safety filter guards the
    # gap.
    sighted = [tr for tr in confirmed if recently_seen(tr, t, mission.tracker)]
    by_id = {tr.track_id: tr for tr in confirmed}
    unsettled = {
        th.track_id for th in threats
        if not plannable(by_id[th.track_id], th.time_to_impact_s, mission.threat)
    }  # fmt: skip
    unsafe = planning.in_force(t) and not _plan_still_safe(state, planning, sighted, t, unsettled)
    # A threat raised for an obstacle the plan in force knows nothing of (seen since it was
    # made) needs a plan now, not when that plan ends: its path may be safe for as far as it
    # goes and end just short of the new obstacle.
    unsafe = unsafe or (
        planning.in_force(t)
        and any(
            th.raised and th.track_id not in unsettled
            and not _planned_for(planning.adopted, by_id[th.track_id], t)
            for th in threats
        )
    )  # fmt: skip

    ready = slot_error <= mission.form_tolerance_m and speed <= 0.5
    reformed = slot_error <= mission.reform.done_slot_error_m and not (
        d_rms > mission.reform.done_d_rms_m  # NaN (peers unknown): the slot error decides
    )
    phase, go_time = next_phase(
        PhaseInputs(
            phase=phase,
            go_time_s=go_time,
            t_s=t,
            everyone_ready=(
                ready and len(live) == mission.size - 1 and all(p.ready for p in live.values())
            ),
            go_delay_s=mission.go_delay_s,
            flying_plan=flown is not None,
            reformed=reformed,
            in_goal_slot=slot_error <= mission.arrival_tolerance_m,
            route_done=lambda go: _route_done(state, live, go, lag, t),
        )
    )
    method = mission.method
    tick = Tick(
        state=state,
        phase=phase,
        t_s=t,
        go_time_s=go_time,
        live=live,
        own_ne=own_ne,
        own_vel=vel,
        reference_ne=ref_ne,
        flown=flown,
        adopted=planning.adopted,
        sighted=sighted,
        confirmed=confirmed,
        threat=threat,
    )
    slot, registration = method.assign(tick)
    choice = method.reference(tick, slot, lag)
    lag, giving_way, reference_stopped = choice.lag_s, choice.giving_way, choice.stopped
    ref_ne, slot_ne, ref_vel_ne = _slot_target(
        state, phase, slot, go_time, t, lag, live, reference_stopped
    )

    request = None
    needs_plan = (
        (unsafe or (threat is not None and threat.raised and not planning.in_force(t)))
        and threat is not None
        and phase not in (Phase.FORM_UP, Phase.ARRIVED)
        and method.makes_plans
    )
    planning = noted_need(planning, needs_plan, t)
    if (
        needs_plan
        and threat is not None
        and (
            proposes(state.vehicle_id, live, mission.planner.proposers)
            or reserve_due(planning, t, mission.planner.reserve_wait_s)
        )
        and may_request(planning, t)
    ):
        candidate = _plan_request(
            state, planning, threat, [th for th in threats if th.track_id not in unsettled],
            tracker, live, pos, vel, go_time, t,
            method.plan_reference(ref_ne, ref_vel_ne), lag,
        )  # fmt: skip
        # Within a grid cell of the goal there is no plan to make: the vehicles go to their
        # goal slots, the safety filter keeping them clear of the obstacle.
        if goal_steps(candidate) >= 1:
            request = candidate
            planning = requested(planning, request.epoch, t)

    target_ne, target_vel_ne = slot_ne, ref_vel_ne
    if phase is Phase.REFORM and giving_way:
        target_ne = _lane_return_target(mission, own_ne, slot_ne, ref_vel_ne)
    if phase is Phase.AVOID and flown is not None:
        plan_target = plan_setpoint(flown, state.vehicle_id, t)
        if plan_target is not None:
            target_ne, target_vel_ne = plan_target
    planning, outgoing = _outgoing_plans(planning, inputs.own_plan, t, state)
    target_ne, target_vel_ne = method.steer(tick, target_ne, target_vel_ne)
    target_ne, target_vel_ne, safety_active = _safety_filter(
        state, own_ne, vel, target_ne, target_vel_ne, live,
        _at_own_altitude(confirmed, -pos[2], mission.min_separation_m), t,
    )  # fmt: skip
    interventions = state.safety_interventions + (safety_active and not state.safety_active)
    down_m, down_vel = -mission.altitude_m, 0.0
    if phase is Phase.AVOID and flown is not None:
        on_plan = plan_altitude(flown, state.vehicle_id, t)
        if on_plan is not None:
            down_m, down_vel = -on_plan[0], -on_plan[1]
    setpoint = Setpoint(
        pos_ned_m=np.array([target_ne[0], target_ne[1], down_m]),
        vel_ned_m_s=np.array([target_vel_ne[0], target_vel_ne[1], down_vel]),
        yaw_rad=mission.heading_rad,
    )
    msg = StateMsg(
        sender_id=state.vehicle_id,
        t_s=t,
        pos_ned_m=pos,
        vel_ned_m_s=vel,
        phase=phase.value,
        slot=slot,
        ready=ready,
        go_time_s=go_time,
    )
    adopted = planning.adopted
    diagnostics = Diagnostics(
        phase=phase,
        leader_id=_leader_id(state.vehicle_id, slot, live, registration),
        slot=slot,
        slot_error_m=slot_error,
        reference_ne_m=(float(ref_ne[0]), float(ref_ne[1])),
        d_rms_m=d_rms,
        peers_known=len(live),
        tracks=tracks,
        threat=threat,
        dropped=dropped,
        plan_epoch=adopted.epoch if adopted is not None else 0,
        plan_proposer=adopted.proposer_id if adopted is not None else 0,
        safety_active=safety_active,
        safety_interventions=interventions,
        e_tps=registration.e_tps if registration is not None else 0.0,
        temperature=registration.temperature_m2 if registration is not None else 0.0,
    )
    new_state = AgentState(
        mission=state.mission,
        vehicle_id=state.vehicle_id,
        phase=phase,
        slot=slot,
        go_time_s=go_time,
        peers=peers,
        tracker=tracker,
        dropped=dropped,
        planning=planning,
        safety_active=safety_active,
        safety_interventions=interventions,
        registration=registration,
        lag_s=lag,
        reference_stopped=reference_stopped,
        last_t_s=t,
    )
    return new_state, StepOutputs(setpoint, msg, diagnostics, request, outgoing)


def _outgoing_plans(
    planning: PlanningState, own_plan: PlanMsg | None, t: float, state: AgentState
) -> tuple[PlanningState, tuple[PlanMsg, ...]]:
    """The plan to broadcast this tick: this vehicle's own, just made, or one it repeats
    (:func:`flightsw.core.coordination.to_broadcast`); none most ticks."""
    if own_plan is not None:
        return broadcast(planning, t, own_plan, state.vehicle_id), (own_plan,)
    repeat = to_broadcast(planning, t, state.mission.planner.rebroadcast_s, state.vehicle_id)
    if repeat is not None:
        return broadcast(planning, t, repeat, state.vehicle_id), (repeat,)
    return planning, ()


def _lane_return_target(
    mission: Mission, own_ne: tuple[float, ...], slot_ne: np.ndarray, ref_vel_ne: np.ndarray
) -> np.ndarray:
    """The re-formation setpoint of a vehicle short of spare speed: its slot, with the error
    across the route cut to what the speed left over from keeping up along it allows (the
    position loop's gain turns the error into velocity), and at least the angle
    ``ReformParams.lane_return_deg``. Left to the position loop, a vehicle 12 m off its lane
    at top speed would fly back nearly square to the route and lose most of its progress,
    which the whole formation then gives up."""
    u = mission.route.direction_ne
    across = np.array([-u[1], u[0]])
    gain = mission.safety.position_gain
    error = np.asarray(slot_ne, dtype=float) - np.asarray(own_ne[:2], dtype=float)
    e_along, e_across = float(error @ u), float(error @ across)
    v_along = float(np.asarray(ref_vel_ne) @ u) + gain * e_along
    v_max = mission.max_speed_m_s
    v_across = max(
        math.sqrt(max(0.0, v_max**2 - v_along**2)),
        v_max * math.sin(math.radians(mission.reform.lane_return_deg)),
    )
    limit = v_across / gain
    cut = e_across - max(-limit, min(limit, e_across))
    target: np.ndarray = np.asarray(slot_ne, dtype=float) - cut * across
    return target


def _route_done(
    state: AgentState, live: Mapping[int, StateMsg], go_time: float, lag_s: float, t: float
) -> bool:
    """Has the reference stopped at the goal? A unique-baseline follower goes by its
    leader (it has arrived), everyone else by the route's clock."""
    if _follows_leader(state, Phase.CRUISE, live):
        return live[LEADER_ID].phase == Phase.ARRIVED.value
    return t - go_time - lag_s >= state.mission.route.duration_s


def _at_own_altitude(
    tracks: list[Track], altitude_m: float, min_separation_m: float
) -> list[Track]:
    """The tracks whose obstacles reach within ``min_separation_m`` of ``altitude_m``: a
    vehicle that a 3-D plan took over or under an obstacle is clear of it, whatever their
    distance over the ground."""
    return [track for track in tracks if at_altitude(track, altitude_m, min_separation_m)]


def _safety_filter(
    state: AgentState,
    own_ne: tuple[float, ...],
    own_vel: tuple[float, ...],
    target_ne: np.ndarray,
    target_vel_ne: np.ndarray,
    live: Mapping[int, StateMsg],
    confirmed: list[Track],
    t: float,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """Pass the setpoint through the safety filter against live peers, peers gone silent
    (where they stop) and the confirmed tracks (predicted to ``t``), a remembered track's
    obstacle with some of its growing uncertainty (``SafetyParams.track_k_sigma``)."""
    mission = state.mission
    params = mission.safety
    silent = [m for vid, m in state.peers.items() if vid not in live]
    neighbours = neighbours_of(
        own_ne=(own_ne[0], own_ne[1]),
        t_s=t,
        live=live.values(),
        silent=silent,
        tracks=confirmed,
        min_separation_m=mission.min_separation_m,
        max_speed_m_s=mission.max_speed_m_s,
        accel_m_s2=mission.route.accel_m_s2,
        params=params,
    )
    if not neighbours:
        return target_ne, target_vel_ne, False
    own = (own_ne[0], own_ne[1])
    target = (float(target_ne[0]), float(target_ne[1]))
    target_vel = (float(target_vel_ne[0]), float(target_vel_ne[1]))
    desired = commanded_velocity(own, target, target_vel, params.position_gain)
    safe, active = safe_velocity(
        own,
        desired,
        neighbours=neighbours,
        max_speed_m_s=mission.max_speed_m_s,
        params=params,
        max_accel_m_s2=mission.route.accel_m_s2,
        own_vel_ne_m_s=(own_vel[0], own_vel[1]),
    )
    if not active:
        return target_ne, target_vel_ne, False
    limited = limit_speed(*desired, mission.max_speed_m_s)
    if math.hypot(safe[0] - limited[0], safe[1] - limited[1]) <= params.tolerance_m_s:
        return target_ne, target_vel_ne, False
    return np.array(own), np.array(safe), True


def _plan_request(
    state: AgentState,
    planning: PlanningState,
    threat: Threat,
    threats: list[Threat],
    tracker: TrackerState,
    live: Mapping[int, StateMsg],
    pos: tuple[float, ...],
    vel: tuple[float, ...],
    go_time: float | None,
    t: float,
    reference: tuple[np.ndarray, np.ndarray] | None = None,
    lag_s: float = 0.0,
) -> PlanRequest:
    """Everything the planner needs, predicted for the plan's start. ``reference``: the
    reference's position and velocity now when it is not the route's clock (the unique
    baseline's, which follows its leader or waits for it); ``lag_s``: route time the
    reference has given up. ``threat``: the most urgent one, which the plan is for; it keeps
    clear of the other tracks of ``threats`` too that are raised or pass near the formation
    (:func:`_other_obstacles`)."""
    mission = state.mission
    t0 = t + mission.planner.commit_delay_s
    if reference is not None:
        ref0 = reference[0] + reference[1] * (t0 - t)
    elif go_time is not None:
        ref0, _ = mission.route.reference(t0 - go_time - lag_s)
    else:
        ref0 = np.asarray(mission.route.start_ne_m, float)
    predicted = {state.vehicle_id: (pos[0] + vel[0] * (t0 - t), pos[1] + vel[1] * (t0 - t))}
    altitudes = {state.vehicle_id: -(pos[2] + vel[2] * (t0 - t))}
    for pid, m in live.items():
        predicted[pid] = state_ne_at(m, t0)
        altitudes[pid] = -(m.pos_ned_m[2] + m.vel_ned_m_s[2] * (t0 - m.t_s))
    by_id = {tr.track_id: tr for tr in tracker.tracks}
    others = [
        (predict_track(by_id[th.track_id], t0, mission.tracker), th)
        for th in _other_obstacles(threat, threats, mission.planner)
    ]
    return plan_request(
        proposer_id=state.vehicle_id,
        epoch=planning.latest_epoch + 1,
        t0_s=t0,
        reference_ne_m=ref0,
        vehicles_ne_m=predicted,
        obstacle=predict_track(by_id[threat.track_id], t0, mission.tracker),
        threat=threat,
        others=others,
        route=mission.route,
        heading_rad=mission.heading_rad,
        min_separation_m=mission.min_separation_m,
        max_speed_m_s=mission.max_speed_m_s,
        cell_margin_m=mission.cell_margin_m,
        mission_seed=mission.seed,
        layered=mission.layered,
        formation_alt_m=mission.altitude_m,
        vehicles_alt_m=altitudes,
    )


def _other_obstacles(threat: Threat, threats: list[Threat], params: PlannerParams) -> list[Threat]:
    """The tracks of ``threats`` (those settled enough to plan against) besides the most
    urgent ``threat`` that a plan keeps clear of: those raised as threats, soonest impact
    first, then those whose predicted path passes the formation within their danger radius
    plus ``params.keep_clear_m`` (where a swerve could take a drone), closest first;
    ``params.max_obstacles`` in all at most."""
    others = [th for th in threats if th.track_id != threat.track_id]
    raised = sorted((th for th in others if th.raised), key=lambda th: th.time_to_impact_s)
    near = sorted(
        (
            th for th in others
            if not th.raised and th.miss_distance_m < th.danger_radius_m + params.keep_clear_m
        ),
        key=lambda th: th.miss_distance_m - th.danger_radius_m,
    )  # fmt: skip
    return [*raised, *near][: max(0, params.max_obstacles - 1)]


def _carried_to(plan: PlanMsg, obstacle: ObstacleEstimate, t: float) -> np.ndarray:
    """Where ``plan``'s estimate of ``obstacle`` (at the plan's start) puts it at ``t``."""
    at: np.ndarray = np.asarray(obstacle.ne_m) + (t - plan.t0_s) * np.asarray(obstacle.vel_ne_m_s)
    return at


def _planned_for(plan: PlanMsg | None, track: Track, t: float) -> bool:
    """Was ``plan`` made for the obstacle of ``track`` (predicted to ``t``)? One of its
    obstacles, carried forward at its estimated velocity, is within their radii and its
    margin of the track now."""
    if plan is None:
        return False
    for obstacle in plan_obstacles(plan):
        at_now = _carried_to(plan, obstacle, t)
        reach = obstacle.radius_m + track.radius_m + obstacle.uncertainty_margin_m
        if float(np.linalg.norm(track.x[:2] - at_now)) <= reach:
            return True
    return False


PLAN_WORSE_TOLERANCE_M = 0.5
"""How much closer than a plan was made to pass its obstacle the live track may show it,
before the plan counts as unsafe when it was made short of the safety distance."""


def _plan_still_safe(
    state: AgentState,
    planning: PlanningState,
    confirmed: list[Track],
    t: float,
    unsettled: set[int] | frozenset[int] = frozenset(),
) -> bool:
    """Does the rest of this vehicle's plan keep clear of every obstacle as tracked now?
    ``confirmed``: the confirmed tracks predicted to ``t``; ``unsettled``: the ids of those
    whose velocity is not yet known well enough to plan against
    (:func:`~flightsw.core.threat.plannable`).

    An unsettled track that is not one the plan was made for does not count yet: no plan
    could be made for it either, and judged by its wide first uncertainty it would throw away
    one plan after another for the second or so it takes to settle (the safety filter keeps
    the vehicle clear of it meanwhile). Once settled it is judged like the others and, if the
    plan does not keep clear of it, the next plan is made for it too.

    Clear means the safety distance plus half the margin a danger zone would give the track's
    uncertainty now (``k_sigma / 2`` standard deviations carried forward): a plan made on a
    poor estimate is replaced while there is time to, and one made with the full margin is
    not replaced at once because the estimate moved a little.

    A plan made short of the safety distance (the best there was: the obstacle was seen late
    or comes fast) is held to what it was made for, less :data:`PLAN_WORSE_TOLERANCE_M`, on
    the track of its own obstacle: judged by the safety distance it would be replaced at
    once, and its replacement, made for a start a commit delay later, again, so no plan
    ever started while the obstacle closed in."""
    plan = planning.adopted
    assert plan is not None
    threat = state.mission.threat
    # Each obstacle the plan was made for, where its estimate then puts it now, and how
    # close the plan was made to pass it.
    own = []
    for obstacle in plan_obstacles(plan):
        at_now = _carried_to(plan, obstacle, t)
        planned = plan_clearance_m(
            plan,
            state.vehicle_id,
            t_s=t,
            obstacle_ne_m=at_now,
            obstacle_vel_ne_m_s=np.asarray(obstacle.vel_ne_m_s),
            obstacle_radius_m=obstacle.radius_m,
            obstacle_altitude_band_m=obstacle.altitude_band_m,
        )
        own.append((at_now, obstacle.radius_m, planned))
    for track in confirmed:
        if track.track_id in unsettled and not any(
            np.linalg.norm(track.x[:2] - at_now) <= radius for at_now, radius, _ in own
        ):
            continue
        made_for = next(
            (
                (at_now, planned) for at_now, radius, planned in own
                if planned < state.mission.min_separation_m
                and np.linalg.norm(track.x[:2] - at_now) <= radius
            ),
            None,
        )  # fmt: skip
        if made_for is not None:
            # Like with like: the plan's clearance is of the mean estimate it was made for.
            clearance = plan_clearance_m(
                plan,
                state.vehicle_id,
                t_s=t,
                obstacle_ne_m=track.x[:2],
                obstacle_vel_ne_m_s=track.x[2:],
                obstacle_radius_m=track.radius_m,
                obstacle_altitude_band_m=track.altitude_band_m,
            )
            if clearance < made_for[1] - PLAN_WORSE_TOLERANCE_M:
                return False
            continue
        clearance = plan_clearance_m(
            plan,
            state.vehicle_id,
            t_s=t,
            obstacle_ne_m=track.x[:2],
            obstacle_vel_ne_m_s=track.x[2:],
            obstacle_radius_m=track.radius_m,
            obstacle_cov=track.P,
            k_sigma=0.5 * threat.k_sigma,
            uncertainty_horizon_s=threat.uncertainty_horizon_s,
            obstacle_altitude_band_m=track.altitude_band_m,
        )
        if clearance < state.mission.min_separation_m:
            return False
    return True


def _leader_id(
    own_id: int,
    own_slot: int,
    peers: Mapping[int, StateMsg],
    registration: Registration | None = None,
) -> int:
    """The vehicle holding the apex slot (slot 0), as far as this vehicle knows: by the
    latest registration while all its vehicles are heard (the same on every vehicle, without
    waiting for the peers' states to report their new slots), else by the slots the peers
    report."""
    if (
        registration is not None
        and registration.held.leader is not None
        and all(v == own_id or v in peers for v in registration.vehicle_ids)
    ):
        return registration.vehicle_ids[registration.held.leader]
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
