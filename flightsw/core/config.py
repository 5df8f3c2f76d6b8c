"""Typed, frozen scenario configuration.

One struct per TOML section. Field constraints (``Meta``) and the cross-field checks in
``__post_init__`` are the single place where a scenario is validated; the loader in
:mod:`flightsw.scenario_file` turns their errors into messages naming file and key.
Nothing downstream re-checks or calls ``.get``.
"""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import msgspec
from msgspec import Meta

PositiveFloat = Annotated[float, Meta(gt=0.0)]
NonNegativeFloat = Annotated[float, Meta(ge=0.0)]
Probability = Annotated[float, Meta(ge=0.0, le=1.0)]
Pair = Annotated[list[float], Meta(min_length=2, max_length=2)]

FormationName = Literal["v", "v2", "line", "echelon", "column", "grid"]
MethodName = Literal["cpsr", "unique", "orca", "brake"]
GridName = Literal["2d", "3d"]
ArrivalAction = Literal["land", "hold", "return"]
OffboardLossAction = Literal["hold", "land", "return", "unchanged"]
SensorSource = Literal["emulated", "adsb"]


# Each section repeats ``frozen=True``: msgspec inherits it, but a type checker reads class
# keywords per class.
class _Section(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    pass


def _check_finite(section: str, **values: float | list[float]) -> None:
    for key, value in values.items():
        items = value if isinstance(value, list) else [value]
        if not all(math.isfinite(v) for v in items):
            raise ValueError(f"`{section}.{key}` must be finite")


class SwarmConfig(_Section, frozen=True):
    """The vehicles and their formation. Slots are (forward, right) offsets in metres."""

    size: Annotated[int, Meta(ge=1, le=256)]
    formation: FormationName = "v"
    slots_fr_m: list[Pair] | None = None
    spacing_m: PositiveFloat = 8.0
    min_separation_m: PositiveFloat = 2.0
    cruise_speed_m_s: PositiveFloat = 2.0
    max_speed_m_s: PositiveFloat = 4.0
    max_accel_m_s2: PositiveFloat = 2.0
    max_climb_m_s: PositiveFloat = 3.0
    """Fastest climb: how fast a 3-D plan may change layers up. PX4's ``MPC_Z_VEL_MAX_UP``
    (default 3 m/s, ``src/modules/mc_pos_control/multicopter_position_control_limits_params.c``)."""
    max_descent_m_s: PositiveFloat = 1.5
    """Fastest descent: PX4's ``MPC_Z_VEL_MAX_DN`` (default 1.5 m/s, same file)."""
    position_sigma_m: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.0
    """How far off each vehicle's own position estimate may be (1 sigma per horizontal
    axis, as its autopilot states it): the safety filter keeps 3 sigma of the difference of
    two such errors beyond ``min_separation_m`` (at least its 0.5 m margin)."""

    def __post_init__(self) -> None:
        _check_finite(
            "swarm",
            spacing_m=self.spacing_m,
            min_separation_m=self.min_separation_m,
            cruise_speed_m_s=self.cruise_speed_m_s,
            max_speed_m_s=self.max_speed_m_s,
            max_accel_m_s2=self.max_accel_m_s2,
        )
        if self.max_speed_m_s < self.cruise_speed_m_s:
            raise ValueError("`swarm.max_speed_m_s` must be >= swarm.cruise_speed_m_s")
        if self.slots_fr_m is not None:
            for slot in self.slots_fr_m:
                _check_finite("swarm", slots_fr_m=slot)
            if len(self.slots_fr_m) < self.size:
                raise ValueError(
                    f"`swarm.slots_fr_m` has {len(self.slots_fr_m)} slots for "
                    f"{self.size} drones: needs at least swarm.size"
                )
        elif self.spacing_m < self.min_separation_m:
            raise ValueError("`swarm.spacing_m` must be >= swarm.min_separation_m")


class MissionConfig(_Section, frozen=True):
    """The route, in the swarm frame (local NED at ``origin_lla``), at a fixed altitude."""

    origin_lla: Annotated[list[float], Meta(min_length=3, max_length=3)]
    start_ne_m: Pair
    goal_ne_m: Pair
    altitude_m: Annotated[float, Meta(gt=0.0, le=500.0)] = 10.0
    arrival_tolerance_m: PositiveFloat = 2.0
    time_limit_s: PositiveFloat = 600.0
    on_arrival: ArrivalAction = "land"
    offboard_loss: OffboardLossAction = "hold"
    """What each autopilot does when its agent's setpoints stop (a killed or hung agent):
    the agent sets PX4's ``COM_OBL_RC_ACT`` to it before take-off (hold 5, land 4, return 3)
    and refuses to fly if the value does not read back. ``unchanged`` leaves the autopilot's
    own value; PX4's default (0, Position mode) without RC ends in Return, which climbs to
    ``RTL_RETURN_ALT`` and flies home through the rest of the swarm."""

    def __post_init__(self) -> None:
        _check_finite(
            "mission",
            origin_lla=self.origin_lla,
            start_ne_m=self.start_ne_m,
            goal_ne_m=self.goal_ne_m,
            altitude_m=self.altitude_m,
        )
        lat, lon, _ = self.origin_lla
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            raise ValueError("`mission.origin_lla` must be [lat -90..90, lon -180..180, alt_m]")
        if math.dist(self.start_ne_m, self.goal_ne_m) < 1.0:
            raise ValueError("`mission.goal_ne_m` must be at least 1 m from mission.start_ne_m")


class SensorConfig(_Section, frozen=True):
    """The onboard obstacle sensor: range, noise (1 sigma) and rate; the optional
    imperfections are off by default."""

    range_m: PositiveFloat = 25.0
    range_noise_m: NonNegativeFloat = 0.2
    bearing_noise_rad: NonNegativeFloat = 0.01
    rate_hz: Annotated[float, Meta(gt=0.0, le=100.0)] = 10.0
    fov_deg: Annotated[float, Meta(gt=0.0, le=360.0)] = 360.0
    """Field of view, centred on the vehicle's heading."""
    dropout: Probability = 0.0
    """Probability that a return which should be there is missed."""
    clutter_per_scan: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.0
    """Mean number of false returns per scan (Poisson), anywhere in range."""
    occlusion: bool = False
    """A nearer obstacle hides one behind it."""
    carried_by: list[Annotated[int, Meta(ge=1)]] | None = None
    """Vehicle ids that carry the sensor (default: all)."""
    source: SensorSource = "emulated"
    """Where the returns come from in a full-stack run: ``emulated`` by the world from the
    obstacles' truth (the fields above), or ``adsb``: the obstacles broadcast ADS-B, each
    vehicle's autopilot forwards what its receiver hears (ADSB_VEHICLE; the mock emits it
    for the scenario's obstacles) and the agent turns it into returns (:mod:`flightsw.adsb`).
    The fast simulator always emulates."""
    adsb_radius_m: PositiveFloat = 3.0
    """The obstacle radius an ADS-B report is taken for (ADS-B carries no size)."""
    paper_window_s: PositiveFloat = 1.0
    """Span over which the paper's equation (3) differences one vehicle's returns: the
    latest against the latest at least this much older. At or under the scan interval
    (0.1 s at 10 Hz) it is the consecutive-return form as written."""


class ObstacleConfig(_Section, frozen=True):
    """A disc obstacle moving at constant velocity in the swarm frame; optionally it changes
    to ``velocity_after_ne_m_s`` at ``change_at_s`` (it turns, speeds up or stops)."""

    start_ne_m: Pair
    velocity_ne_m_s: Pair = msgspec.field(default_factory=lambda: [0.0, 0.0])
    radius_m: PositiveFloat = 3.0
    change_at_s: NonNegativeFloat | None = None
    velocity_after_ne_m_s: Pair | None = None
    altitude_band_m: Pair | None = None
    """The altitudes it spans, [bottom, top] in metres up from the mission's origin; unset:
    every altitude (a disc in the plane). The emulated sensor measures them; only a 3-D
    grid (``method.grid = "3d"``) plans over or under."""

    def __post_init__(self) -> None:
        _check_finite("obstacles", start_ne_m=self.start_ne_m, velocity_ne_m_s=self.velocity_ne_m_s)
        if self.altitude_band_m is not None:
            _check_finite("obstacles", altitude_band_m=self.altitude_band_m)
            if self.altitude_band_m[0] >= self.altitude_band_m[1]:
                raise ValueError("`obstacles.altitude_band_m` must be [bottom, top], bottom < top")
        if (self.change_at_s is None) != (self.velocity_after_ne_m_s is None):
            raise ValueError(
                "`obstacles.change_at_s` needs obstacles.velocity_after_ne_m_s (both or neither)"
            )
        if self.velocity_after_ne_m_s is not None:
            _check_finite("obstacles", velocity_after_ne_m_s=self.velocity_after_ne_m_s)


class MethodConfig(_Section, frozen=True):
    """Which formation method flies, and its parameters."""

    name: MethodName = "cpsr"
    # `lambda` is a Python keyword: the field is lambda_ in code, `lambda` in the file.
    lambda_: Annotated[float, Meta(ge=0.0)] = msgspec.field(default=0.0, name="lambda")
    seed: Annotated[int, Meta(ge=0)] = 1
    cell_margin_m: Annotated[float, Meta(ge=0.0, le=10.0)] = 1.0
    """cpsr, unique: the avoidance grid's cell is √2 (``swarm.min_separation_m`` + this), the
    room left for a vehicle tracking its waypoints off. 0.5 m (with ``danger_k_sigma`` 1) is
    faster where the top speed is the cruise speed and kept every separation there, but at
    top speed twice cruise in field conditions it passed obstacles inside the separation
    (README, "Benchmarks")."""
    danger_k_sigma: Annotated[float, Meta(ge=0.0, le=10.0)] = 2.0
    """cpsr, unique: the danger zone reaches this many standard deviations of the track's
    position error beyond the obstacle's radius and the separation."""
    proposers: Annotated[int, Meta(ge=1)] | None = None
    """cpsr, unique: how many vehicles make avoidance plans, the lowest-id live ones (unset:
    every vehicle). The others are in reserve: one plans only when no new proposal has
    answered a threat within ``PlannerParams.reserve_wait_s`` (a proposer lost). On real
    vehicles, each with its own computer, every extra proposer is one more GA run to pick
    the best plan from at no cost; a swarm simulated on one machine plans on every core at
    once, and 3 keeps eight agents' setpoint streams steady on two cores (``tools/
    bench_stack.py``)."""
    orca_margin_m: Annotated[float, Meta(ge=0.0, le=10.0)] = 0.25
    """orca: added to half the separation for each vehicle's radius and to an obstacle's."""
    orca_time_horizon_s: Annotated[float, Meta(gt=0.0, le=60.0)] = 5.0
    """orca: how far ahead a conflict with a peer or an obstacle is avoided."""
    grid: GridName = "2d"
    """cpsr, unique: ``2d``, the paper's level grid; ``3d`` adds altitude layers one cell
    apart within ``altitude_band_m``, with climbs and descents (at the vehicles' climb and
    descent rates, a climb costing its work against gravity), to pass over or under
    obstacles whose ``altitude_band_m`` leaves room."""
    altitude_band_m: Pair = msgspec.field(default_factory=lambda: [5.0, 30.0])
    """3-D grid: the lowest and highest altitude (m up from the origin) a plan may use; it
    must hold ``mission.altitude_m``."""

    def __post_init__(self) -> None:
        _check_finite("method", altitude_band_m=self.altitude_band_m)
        if self.altitude_band_m[0] >= self.altitude_band_m[1]:
            raise ValueError("`method.altitude_band_m` must be [lowest, highest], lowest < highest")


class BusConfig(_Section, frozen=True):
    """The in-memory peer bus of the fast simulator."""

    latency_s: NonNegativeFloat = 0.0
    jitter_s: NonNegativeFloat = 0.0
    """Extra delay per message, uniform in [0, jitter_s]."""
    loss: Probability = 0.0
    state_rate_hz: Annotated[float, Meta(gt=0.0, le=100.0)] = 10.0


ConditionsName = Literal["ideal", "field"]

FIELD_CONDITIONS: dict[str, float] = {
    "swarm.position_sigma_m": 0.3,
    "sim.position_noise_m": 0.3,
    "sim.position_noise_tau_s": 10.0,
    "sim.velocity_noise_m_s": 0.1,
    "sim.gust_accel_m_s2": 0.5,
    "sim.gust_tau_s": 2.0,
    "sim.bus.latency_s": 0.04,
    "sim.bus.jitter_s": 0.02,
    "sim.bus.loss": 0.05,
    "sensor.fov_deg": 120.0,
    "sensor.dropout": 0.1,
    "sensor.clutter_per_scan": 0.2,
}
"""The ``sim.conditions = "field"`` preset, by dotted scenario key. Why these values:
``docs/conditions.md``."""


class SimConfig(_Section, frozen=True):
    """The simulated world: its tick, the vehicles' spawn scatter and the imperfections of
    the vehicles' own state, the weather and the bus (all off in ideal conditions)."""

    control_rate_hz: Annotated[float, Meta(ge=5.0, le=200.0)] = 20.0
    physics_substeps: Annotated[int, Meta(ge=1, le=50)] = 2
    spawn_jitter_m: NonNegativeFloat = 1.0
    conditions: ConditionsName = "ideal"
    """A preset of the imperfections below and in ``[sensor]`` (:data:`FIELD_CONDITIONS`);
    keys the file sets itself win over the preset."""
    position_noise_m: NonNegativeFloat = 0.0
    """Error of each vehicle's own position estimate (1 sigma per axis, horizontal). The
    autopilot flies its estimate, so the vehicle is off by this much, not only its report."""
    position_noise_tau_s: NonNegativeFloat = 0.0
    """Correlation time of that error (first-order Gauss-Markov); 0: white, each tick."""
    velocity_noise_m_s: NonNegativeFloat = 0.0
    """White error of each vehicle's own velocity estimate (1 sigma per axis, horizontal)."""
    gust_accel_m_s2: NonNegativeFloat = 0.0
    """Wind gusts: a random acceleration on every vehicle (1 sigma per axis)."""
    gust_tau_s: NonNegativeFloat = 0.0
    """Correlation time of the gusts (first-order Gauss-Markov); 0: white, each substep."""
    bus: BusConfig = msgspec.field(default_factory=BusConfig)


def conditions_preset(name: ConditionsName) -> dict[str, float]:
    """The scenario keys a ``sim.conditions`` preset sets, with their values: the field
    preset, or for ``ideal`` the same keys at their defaults (every imperfection off)."""
    if name == "field":
        return dict(FIELD_CONDITIONS)
    defaults = {
        "swarm": msgspec.to_builtins(SwarmConfig(size=1)),
        "sim": msgspec.to_builtins(SimConfig()),
        "sensor": msgspec.to_builtins(SensorConfig()),
    }
    ideal: dict[str, float] = {}
    for key in FIELD_CONDITIONS:
        node: Any = defaults
        for part in key.split("."):
            node = node[part]
        ideal[key] = node
    return ideal


class Scenario(_Section, frozen=True):
    """A whole scenario file."""

    swarm: SwarmConfig
    mission: MissionConfig
    sensor: SensorConfig = msgspec.field(default_factory=SensorConfig)
    obstacles: list[ObstacleConfig] = msgspec.field(default_factory=list)
    method: MethodConfig = msgspec.field(default_factory=MethodConfig)
    sim: SimConfig = msgspec.field(default_factory=SimConfig)
    name: str = ""

    def __post_init__(self) -> None:
        # Imported here: formation depends on this module's types only through duck typing.
        from flightsw.core.formation import formation_slots_fr_m, min_pairwise_distance_m

        slots = formation_slots_fr_m(self.swarm)
        if min_pairwise_distance_m(slots[: self.swarm.size]) < self.swarm.min_separation_m:
            raise ValueError("`swarm.slots_fr_m` has slots closer than swarm.min_separation_m")
        low, high = self.method.altitude_band_m
        if self.method.grid == "3d" and not low <= self.mission.altitude_m <= high:
            raise ValueError(
                f"`method.altitude_band_m` [{low}, {high}] must hold mission.altitude_m "
                f"({self.mission.altitude_m}) for the 3-D grid"
            )

    def without_obstacles(self) -> Scenario:
        return msgspec.structs.replace(self, obstacles=[])

    def with_method(self, name: MethodName | None = None, seed: int | None = None) -> Scenario:
        method = self.method
        if name is not None:
            method = msgspec.structs.replace(method, name=name)
        if seed is not None:
            method = msgspec.structs.replace(method, seed=seed)
        return msgspec.structs.replace(self, method=method)
