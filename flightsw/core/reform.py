"""Re-formation registration along an adopted avoidance plan (paper §2.3).

While the swarm flies a plan, every vehicle registers the swarm (the *scene*) onto the
formation on the moving reference (the *model*: the desired centroid keeps advancing along the
route) at fixed sample times of the plan, ``t0 + k·period_s``, and last at the plan's end, the
highest formation disturbance. The held assignment changes only under the hysteresis of
:func:`flightsw.core.registration.reassign`, so slots (and with them the leader, who holds the
apex) do not flap.

Agreement without another message: the scene is the plan's own timed waypoints (where every
vehicle is meant to be at each sample time), the model is the route's reference at that time,
and the sample times come from the plan; the starting assignment is the slots the vehicles held
when the plan was adopted. Vehicles holding the same plan therefore compute the same
assignments at the same sample times, whatever their tick times or message delays.

λ = 0: the optimal assignment (E_TPS = Σ‖x_i − v_π(i)‖², no bending, zero temperature).
λ > 0: TPS-RPM with deterministic annealing proposes the candidate; its bending energy and
final temperature are reported.

Ground that cannot be made up. A vehicle behind its slot catches up at its spare speed (top
speed − cruise); what it cannot make up before the goal the reference gives up
(``flightsw.core.agent``), and the mission is late by it. Where some vehicle would be short
of its slot so (with little speed margin), the optimal assignment (λ = 0) puts first the
ground the rearmost one is short, and among the assignments that leave it least the one of
least Σ‖x_i − v_π(i)‖², and the hysteresis compares assignments by that sum plus ``n`` times
the square of that ground: a wing that kept going takes the slot ahead of the drone the
swerve left behind, the apex too. Reassignment absorbs at most what the slots differ in
depth; the reference gives up the rest.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import cast

import numpy as np
from scipy.optimize import linear_sum_assignment

from flightsw.core.assignment import (
    active_slots_fr_m,
    assign_cost_matrix,
    assign_slots,
    squared_distances_m2,
)
from flightsw.core.messages import PlanMsg
from flightsw.core.planner import plan_end_s, plan_setpoint, recoverable_m
from flightsw.core.registration import Assignment, ReassignParams, reassign
from flightsw.core.route import RouteProfile
from flightsw.core.tps import TpsRpmParams, tps_rpm
from flightsw.core.tshape import fr_to_ne


@dataclass(frozen=True)
class ReformParams:
    """How the registration runs along a plan, and when re-formation is done."""

    period_s: float = 0.25
    """Sample period of the registration along a plan (s)."""
    hysteresis: ReassignParams = field(default_factory=ReassignParams)
    """Margins, confirmation and dwell times that keep slots from flapping."""
    done_slot_error_m: float = 1.0
    """Re-formation is done when the vehicle is this close to its slot (m) ..."""
    done_d_rms_m: float = 1.0
    """... and the d_rms of the swarm it knows is below this (m)."""
    lane_return_deg: float = 15.0
    """While the reference gives up ground (the vehicles cannot catch up with it, see
    ``flightsw.core.agent``), a vehicle short of spare speed returns to its slot's lane at
    this angle to the route at least, keeping the rest of its speed along it: at top speed a
    vehicle flying at θ to the route loses ``1 − cos θ`` of its progress, which the whole
    formation gives up (back across 12 m at 15°: 1.6 m in 24 s; as the position loop would
    fly it, nearly square to the route: about 10 m)."""


@dataclass(frozen=True)
class Registration:
    """The assignment held along one plan.

    ``vehicle_ids`` are the plan's vehicles, in the plan's order; ``held.slot_of_drone`` has
    one slot per vehicle in that order. ``samples`` is how many sample times have been
    processed (the last being the plan's end once ``final``)."""

    epoch: int
    proposer_id: int
    vehicle_ids: tuple[int, ...]
    held: Assignment
    samples: int = 0
    final: bool = False
    e_tps: float = 0.0
    """Bending energy ``tr(wᵀΦw)`` of the last registration (dimensionless; 0 for λ = 0)."""
    temperature_m2: float = 0.0
    """Final annealing temperature of the last registration (m²; 0 for λ = 0)."""
    changed_at_s: float = math.nan
    """Sample time of the last change of the held assignment (NaN: none along this plan)."""

    def slot_of(self, vehicle_id: int) -> int | None:
        if vehicle_id not in self.vehicle_ids:
            return None
        return int(self.held.slot_of_drone[self.vehicle_ids.index(vehicle_id)])


def start_registration(plan: PlanMsg, held_slots: Sequence[int]) -> Registration:
    """The registration of ``plan`` before its first sample: the vehicles hold
    ``held_slots`` (one per ``plan.vehicle_ids``), adopted long enough ago for any dwell."""
    return Registration(
        epoch=plan.epoch,
        proposer_id=plan.proposer_id,
        vehicle_ids=tuple(plan.vehicle_ids),
        held=Assignment(slot_of_drone=np.asarray(held_slots, dtype=int), adopted_s=-math.inf),
    )


def sample_times_s(plan: PlanMsg, period_s: float, upto_s: float) -> list[float]:
    """Sample times of ``plan`` not later than ``upto_s``: ``t0 + k·period_s`` before the
    plan's end, then the end itself."""
    end = plan_end_s(plan)
    count = math.floor((min(upto_s, end) - plan.t0_s) / period_s + 1e-9) + 1
    times = [plan.t0_s + k * period_s for k in range(max(0, count))]
    times = [t for t in times if t < end - 1e-9]
    if upto_s >= end:
        times.append(end)
    return times


def advance(
    reg: Registration,
    plan: PlanMsg,
    *,
    t_s: float,
    go_time_s: float,
    route: RouteProfile,
    slots_fr_m: np.ndarray,
    heading_rad: float,
    lam: float,
    params: ReformParams,
    max_speed_m_s: float = math.inf,
) -> Registration:
    """Process every sample time of ``plan`` up to ``t_s`` not processed yet.

    ``slots_fr_m`` ``(m, 2)``: the formation's slots (forward, right) about its centroid;
    the model is the first ``n`` of them re-centred (``n`` vehicles in the plan), placed on
    the route's reference (``go_time_s`` is the departure, and the route time the reference
    has given up) at each sample time. ``max_speed_m_s``: the vehicles' top speed, for the
    ground a vehicle behind its slot cannot make up (none without limit)."""
    times = sample_times_s(plan, params.period_s, t_s)
    if len(times) <= reg.samples:
        return reg
    n = len(plan.vehicle_ids)
    model_ne = fr_to_ne(active_slots_fr_m(slots_fr_m, n), heading_rad)
    held, samples = reg.held, reg.samples
    e_tps, temperature, changed_at = reg.e_tps, reg.temperature_m2, reg.changed_at_s
    end = plan_end_s(plan)
    for t in times[reg.samples :]:
        # Not None: every vehicle asked for is one of the plan's.
        setpoints = [plan_setpoint(plan, vid, t) for vid in plan.vehicle_ids]
        scene = np.array([cast("tuple[np.ndarray, np.ndarray]", sp)[0] for sp in setpoints])
        ref, _ = route.reference(t - go_time_s)
        slots_ne = ref + model_ne
        left_m = route.length_m - route.distance_m(t - go_time_s)[0]
        short = short_of_slots_m(
            scene, slots_ne, route.direction_ne,
            recoverable_m(max_speed_m_s, route.cruise_speed_m_s, left_m),
        )  # fmt: skip
        cost = None
        if lam == 0.0 and (short > 0.0).any():
            candidate, cost = (
                _ground_first(scene, slots_ne, short),
                _ground_first_cost(scene, slots_ne, short),
            )
        else:
            candidate, e_tps, temperature = _candidate(scene, slots_ne, lam)
        held, changed = reassign(held, scene, slots_ne, t, params.hysteresis, candidate, cost)
        if changed and samples > 0:
            changed_at = t
        samples += 1
    return Registration(
        epoch=reg.epoch,
        proposer_id=reg.proposer_id,
        vehicle_ids=reg.vehicle_ids,
        held=held,
        samples=samples,
        final=times[-1] >= end,
        e_tps=e_tps,
        temperature_m2=temperature,
        changed_at_s=changed_at,
    )


def short_of_slots_m(
    scene_ne_m: np.ndarray, slots_ne_m: np.ndarray, direction_ne: np.ndarray, recoverable: float
) -> np.ndarray:
    """``(n, m)``: how far each vehicle would be behind each slot along the route beyond the
    ``recoverable`` ground it can still make up (0 if not)."""
    behind = (np.asarray(slots_ne_m)[None, :, :] - np.asarray(scene_ne_m)[:, None, :]) @ np.asarray(
        direction_ne
    )
    short: np.ndarray = np.maximum(0.0, behind - recoverable)
    return short


def _ground_first(scene_ne_m: np.ndarray, slots_ne_m: np.ndarray, short: np.ndarray) -> np.ndarray:
    """The assignment of least ``Σ‖x_i − v_π(i)‖²`` among those that leave the rearmost
    vehicle least ground short (``short`` ``(n, n)``): the least such ground is found by
    bisection over its values, each a test of whether a perfect matching within it exists."""
    n = len(scene_ne_m)
    sq = squared_distances_m2(scene_ne_m, slots_ne_m)[:, :n]
    values = np.unique(short)
    lo, hi = 0, len(values) - 1
    while lo < hi:
        mid = (lo + hi) // 2
        over = (short > values[mid]).astype(float)
        rows, cols = linear_sum_assignment(over)
        if over[rows, cols].sum() == 0.0:
            hi = mid
        else:
            lo = mid + 1
    barred = short > values[lo] + 1e-9
    return assign_cost_matrix(np.where(barred, sq + (sq.max() + 1.0) * n, sq))


def _ground_first_cost(
    scene_ne_m: np.ndarray, slots_ne_m: np.ndarray, short: np.ndarray
) -> Callable[[np.ndarray], float]:
    """The hysteresis' cost of an assignment when some vehicle may be short of its slot:
    ``Σ‖x_i − v_π(i)‖² + n · (max_i short[i, π(i)])²``."""
    sq = squared_distances_m2(scene_ne_m, slots_ne_m)
    n = len(scene_ne_m)

    def cost_m2(slot_of_drone: np.ndarray) -> float:
        idx = np.arange(n), np.asarray(slot_of_drone, dtype=int)
        return float(sq[idx].sum() + n * short[idx].max() ** 2)

    return cost_m2


def _candidate(
    scene_ne_m: np.ndarray, slots_ne_m: np.ndarray, lam: float
) -> tuple[np.ndarray, float, float]:
    """The proposed assignment ``(n,)``, its bending energy and its final temperature."""
    if lam > 0.0:
        result = tps_rpm(scene_ne_m, slots_ne_m, TpsRpmParams(lam=lam))
        temperature = result.temperatures_m2[-1] if result.temperatures_m2 else 0.0
        # tr(wᵀΦw) >= 0 in exact arithmetic; clip the rounding of an (almost) affine fit.
        return result.slot_of_drone, max(0.0, result.bending_energy), temperature
    slot_of, _ = assign_slots(scene_ne_m, slots_ne_m)
    return slot_of, 0.0, 0.0
