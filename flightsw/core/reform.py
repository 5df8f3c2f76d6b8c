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
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from flightsw.core.assignment import active_slots_fr_m, assign_slots
from flightsw.core.messages import PlanMsg
from flightsw.core.planner import plan_end_s, plan_setpoint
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
    t_s: float,
    go_time_s: float,
    route: RouteProfile,
    slots_fr_m: np.ndarray,
    heading_rad: float,
    lam: float,
    params: ReformParams,
) -> Registration:
    """Process every sample time of ``plan`` up to ``t_s`` not processed yet.

    ``slots_fr_m`` ``(m, 2)``: the formation's slots (forward, right) about its centroid;
    the model is the first ``n`` of them re-centred (``n`` vehicles in the plan), placed on
    the route's reference (``go_time_s`` is the departure) at each sample time."""
    times = sample_times_s(plan, params.period_s, t_s)
    if len(times) <= reg.samples:
        return reg
    n = len(plan.vehicle_ids)
    model_ne = fr_to_ne(active_slots_fr_m(slots_fr_m, n), heading_rad)
    held, samples = reg.held, reg.samples
    e_tps, temperature, changed_at = reg.e_tps, reg.temperature_m2, reg.changed_at_s
    end = plan_end_s(plan)
    for t in times[reg.samples :]:
        scene = np.array([plan_setpoint(plan, vid, t)[0] for vid in plan.vehicle_ids])
        ref, _ = route.reference(t - go_time_s)
        slots_ne = ref + model_ne
        candidate, e_tps, temperature = _candidate(scene, slots_ne, lam)
        held, changed = reassign(held, scene, slots_ne, t, params.hysteresis, candidate)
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
