"""Encounters: a scenario's swarm on a straight route east, meeting obstacles.

An encounter is given by where and when each obstacle meets the swarm, and how it moves; its
start is worked back from that. An :class:`EncounterFamily` is the one definition of a
sweep's random encounters: a file in ``configs/families/`` (or the tools' flags) says how
they are drawn, its seed makes them, and encounter ``i`` is flown with method seed ``i + 1``.
The variants, the paper table (``--family``), the leader-change sweep (``--family``) and the
perception benchmark all draw their random encounters from a family; the leader-change grid
and the scenario tests place single meetings with :class:`Encounter` directly.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import msgspec
import numpy as np
from msgspec import Meta

from flightsw.core.config import ObstacleConfig, Scenario
from flightsw.core.formation import formation_slots_fr_m
from flightsw.errors import ConfigError
from flightsw.scenario_file import convert_table, load_scenario


@dataclass(frozen=True)
class Encounter:
    """One obstacle, as it meets the swarm. Swarm frame (north, east) metres."""

    meet_ne_m: tuple[float, float]
    """Where the obstacle is at ``meet_s``."""
    meet_s: float
    """Mission time of the meeting."""
    velocity_ne_m_s: tuple[float, float]
    radius_m: float
    altitude_band_m: tuple[float, float] | None = None
    """The altitudes it spans (m up); None: every altitude."""

    def start_ne_m(self) -> np.ndarray:
        """Where the obstacle starts (mission time 0), moving at constant velocity."""
        return np.asarray(self.meet_ne_m, float) - np.asarray(self.velocity_ne_m_s) * self.meet_s

    def obstacle(self) -> ObstacleConfig:
        start = self.start_ne_m()
        return obstacle_config(start, self.velocity_ne_m_s, self.radius_m, self.altitude_band_m)


def obstacle_config(
    start_ne_m: Sequence[float] | np.ndarray,
    velocity_ne_m_s: Sequence[float],
    radius_m: float,
    altitude_band_m: Sequence[float] | None = None,
) -> ObstacleConfig:
    return ObstacleConfig(
        start_ne_m=[float(start_ne_m[0]), float(start_ne_m[1])],
        velocity_ne_m_s=[float(velocity_ne_m_s[0]), float(velocity_ne_m_s[1])],
        radius_m=float(radius_m),
        altitude_band_m=None if altitude_band_m is None else [float(a) for a in altitude_band_m],
    )


def on_route(
    base: Scenario,
    route_m: float,
    obstacles: Sequence[ObstacleConfig],
    *,
    time_limit_s: float | None = None,
    name: str | None = None,
    size: int | None = None,
) -> Scenario:
    """``base`` flown ``route_m`` east of its start against ``obstacles`` (replacing its
    own); optionally with another time limit, name or swarm size."""
    start = np.asarray(base.mission.start_ne_m, float)
    goal = start + np.array([0.0, route_m])
    mission = msgspec.structs.replace(base.mission, goal_ne_m=[float(goal[0]), float(goal[1])])
    if time_limit_s is not None:
        mission = msgspec.structs.replace(mission, time_limit_s=time_limit_s)
    swarm = base.swarm if size is None else msgspec.structs.replace(base.swarm, size=size)
    return msgspec.structs.replace(
        base,
        name=base.name if name is None else name,
        swarm=swarm,
        mission=mission,
        obstacles=list(obstacles),
    )


SwarmSize = Annotated[int, Meta(ge=1, le=64)]
ObstacleCount = Annotated[int, Meta(ge=1, le=16)]
Range = Annotated[list[float], Meta(min_length=2, max_length=2)]
"""``[low, high]``: drawn uniformly between them (not drawn at all when they are equal)."""


def _list(*values):
    return msgspec.field(default_factory=lambda: list(values))


class EncounterFamily(msgspec.Struct, frozen=True, forbid_unknown_fields=True, kw_only=True):
    """Seeded random encounters on a straight route (the fields are a family file's keys).

    Encounter ``i`` is a V of ``sizes[i % len(sizes)]`` drones of the ``base`` scenario flying
    ``route_m`` east, meeting ``obstacles[0]``..``obstacles[1]`` obstacles. The first crosses
    the reference's path ``meet_fraction`` along the route, any further one
    ``more_meet_fraction``; each is placed so that, at constant velocity, it is ``offset_m``
    to the right of the route just when the reference centroid passes there. Draws whose
    obstacle would start within ``min_start_gap_m`` of a drone or move slower than
    ``min_relative_speed_m_s`` relative to the swarm are drawn again."""

    name: str = "variant"
    """Encounter ``i`` is named ``NAME_iii``."""
    base: str = "../scenarios/paper_v3.toml"
    """The scenario the swarm, sensor, method and conditions come from (relative to the
    family file)."""
    route_m: Annotated[float, Meta(gt=0.0)] = 140.0
    sizes: Annotated[list[SwarmSize], Meta(min_length=1)] = _list(3, 5, 8, 12, 16)
    """Swarm sizes the encounters take in turn."""
    obstacles: Annotated[list[ObstacleCount], Meta(min_length=2, max_length=2)] = _list(1, 1)
    """``[low, high]`` obstacles per encounter, drawn uniformly."""
    radius_m: Range = _list(1.0, 6.0)
    speed_m_s: Range = _list(0.0, 3.0)
    heading_deg: Range = _list(0.0, 360.0)
    """Course, clockwise from north."""
    offset_m: Range | None = None
    """To the right of the route (m); unset: within the formation's half-width plus the
    obstacle's radius, to either side."""
    meet_fraction: Range = _list(0.55, 0.55)
    more_meet_fraction: Range = _list(0.4, 0.75)
    min_start_gap_m: Annotated[float, Meta(ge=0.0)] = 30.0
    min_relative_speed_m_s: Annotated[float, Meta(ge=0.0)] = 0.5
    min_obstacle_gap_m: Annotated[float, Meta(ge=0.0)] | None = None
    """Solid obstacles: a further obstacle that would come closer than this to another's
    surface while the swarm is on its route (the route at cruise and 10 s) is drawn again
    (unset: obstacles may pass through one another, which no tracker of solid obstacles
    expects)."""
    bottom_m: Range | None = None
    """The altitude (m up) each obstacle's underside is at, drawn from this range; with
    ``top_m``. Unset: the obstacles span every altitude."""
    top_m: Range | None = None
    """The altitude (m up) each obstacle's top is at, drawn from this range."""
    time_margin_s: Annotated[float, Meta(gt=0.0)] = 150.0
    """Time limit: the route at cruise plus this."""
    seed: int = 2024
    """Seed of the draws: the same seed, the same encounters."""

    def __post_init__(self) -> None:
        for key in ("obstacles", "radius_m", "speed_m_s", "heading_deg", "offset_m",
                    "meet_fraction", "more_meet_fraction", "bottom_m", "top_m"):  # fmt: skip
            pair = getattr(self, key)
            if pair is not None and not pair[0] <= pair[1]:
                raise ValueError(f"`{key}` must be [low, high] with low <= high, got {pair}")
        for key in ("radius_m", "speed_m_s"):
            if getattr(self, key)[0] < 0.0:
                raise ValueError(f"`{key}` must not be negative")
        for key in ("meet_fraction", "more_meet_fraction"):
            lo, hi = getattr(self, key)
            if not 0.0 < lo <= hi < 1.0:
                raise ValueError(f"`{key}` must lie strictly between 0 and 1 (along the route)")
        if (self.bottom_m is None) != (self.top_m is None):
            raise ValueError("`bottom_m` needs `top_m` (both or neither)")
        if (
            self.bottom_m is not None
            and self.top_m is not None
            and self.bottom_m[1] >= self.top_m[0]
        ):
            raise ValueError("`bottom_m` must lie below `top_m`: its high end under top's low end")


def load_family(path: str | Path) -> EncounterFamily:
    """Read and validate a family file; ``base`` comes back as an absolute path."""
    path = Path(path)
    try:
        raw = tomllib.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read family file: {exc.strerror}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{path}: not valid TOML: {exc}") from None
    family = convert_table(raw, EncounterFamily, str(path))
    base = (path.parent / family.base).resolve()
    if not base.is_file():
        raise ConfigError(f"{path}: base: no scenario file at {base}")
    return msgspec.structs.replace(family, base=str(base))


def draw_encounters(
    family: EncounterFamily, count: int, base: Scenario | None = None
) -> list[tuple[Scenario, dict]]:
    """The family's first ``count`` encounters: (scenario, what was drawn). ``base``: the
    scenario to start from (default: the family's ``base`` file)."""
    if base is None:
        base = load_scenario(family.base)
    rng = np.random.default_rng(family.seed)
    return [_draw(family, base, i, rng) for i in range(count)]


def _uniform(rng: np.random.Generator, pair: Sequence[float]) -> float:
    lo, hi = pair
    return float(lo) if lo == hi else float(rng.uniform(lo, hi))


def _draw(
    family: EncounterFamily, base: Scenario, index: int, rng: np.random.Generator
) -> tuple[Scenario, dict]:
    size = family.sizes[index % len(family.sizes)]
    swarm = msgspec.structs.replace(base.swarm, size=size, formation="v")
    slots = formation_slots_fr_m(swarm)[:size]
    half_width = float(np.abs(slots[:, 1]).max())
    start = np.asarray(base.mission.start_ne_m, float)
    spawn_ne = start + np.column_stack([-slots[:, 1], slots[:, 0]])  # forward = east
    cruise = swarm.cruise_speed_m_s
    heading_rad = [math.radians(h) for h in family.heading_deg]

    time_limit_s = family.route_m / cruise + family.time_margin_s
    placed: list[Encounter] = []
    flown_s = np.arange(0.0, family.route_m / cruise + 10.0, 0.1)[:, None]
    """While the swarm is on its route: where it could see two obstacles meet."""

    def apart(encounter: Encounter) -> bool:
        if family.min_obstacle_gap_m is None:
            return True
        t = flown_s
        at = encounter.start_ne_m() + t * np.asarray(encounter.velocity_ne_m_s)
        for other in placed:
            there = other.start_ne_m() + t * np.asarray(other.velocity_ne_m_s)
            gap = np.linalg.norm(at - there, axis=1) - encounter.radius_m - other.radius_m
            if gap.min() < family.min_obstacle_gap_m:
                return False
        return True

    def draw_obstacle(fractions: Sequence[float]) -> tuple[Encounter, dict]:
        fraction = _uniform(rng, fractions)
        while True:
            # The reference reaches the meeting point this long after departure (plus
            # form-up).
            s_meet = fraction * family.route_m
            t_meet = 2.5 + cruise / (2.0 * swarm.max_accel_m_s2) + s_meet / cruise
            radius = _uniform(rng, family.radius_m)
            if family.offset_m is None:
                offset = float(rng.uniform(-1.0, 1.0)) * (half_width + radius)
            else:
                offset = _uniform(rng, family.offset_m)
            speed = _uniform(rng, family.speed_m_s)
            heading = _uniform(rng, heading_rad)
            vel = speed * np.array([math.cos(heading), math.sin(heading)])
            meet = start + np.array([-offset, s_meet])  # offset to the right = south
            encounter = Encounter(
                (float(meet[0]), float(meet[1])), t_meet, (float(vel[0]), float(vel[1])), radius
            )
            obs0 = encounter.start_ne_m()
            rel_speed = float(np.linalg.norm(vel - np.array([0.0, cruise])))
            gap = float(np.linalg.norm(spawn_ne - obs0, axis=1).min()) - radius
            if rel_speed < family.min_relative_speed_m_s or gap < family.min_start_gap_m:
                continue
            if not apart(encounter):
                fraction = _uniform(rng, fractions)  # the meeting place may be taken
                continue
            drawn = {
                "radius_m": radius, "offset_m": offset, "speed_m_s": speed,
                "heading_deg": math.degrees(heading),
            }  # fmt: skip
            if family.bottom_m is not None and family.top_m is not None:
                band = (_uniform(rng, family.bottom_m), _uniform(rng, family.top_m))
                encounter = dataclasses.replace(encounter, altitude_band_m=band)
                drawn["altitude_band_m"] = list(band)
            placed.append(encounter)
            return encounter, drawn

    first, first_draw = draw_obstacle(family.meet_fraction)
    encounters = [first]
    draw = {"variant": index, "drones": size, **first_draw}
    lo, hi = family.obstacles
    if hi > 1:
        count = int(rng.integers(lo, hi + 1))
        more = [draw_obstacle(family.more_meet_fraction) for _ in range(count - 1)]
        encounters += [e for e, _ in more]
        draw |= {"obstacles": count, "more_obstacles": [d for _, d in more]}
    scenario = on_route(
        msgspec.structs.replace(base, swarm=swarm), family.route_m,
        [e.obstacle() for e in encounters],
        time_limit_s=time_limit_s,
        name=f"{family.name}_{index:03d}",
    ).with_method(seed=index + 1)  # fmt: skip
    return scenario, draw
