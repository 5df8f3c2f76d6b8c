"""The paper's registration in flight: TPS-RPM (λ > 0) against the optimal assignment (λ = 0).

    python -m tools.tps_in_flight [--lambda 0.5] [--seed 1] [--scenarios paper_v3,paper_v8]
                                  [--repeats 1] [--draws 50] [--set KEY=VALUE ...]
                                  [--reuse] [--out DIR] [--json FILE]

1. Flies each scenario in the fast simulator with ``method.lambda`` = ``--lambda`` and = 0
   (same seed, flight logs in ``DIR/<scenario>_lambda<λ>/agents/``), and once without the
   obstacle (the lower bound of the mission-time ratio); the ``--set`` overrides apply to
   every flight (``--set swarm.max_speed_m_s=2.0``: speed margin 1.0; give it its own
   ``--out`` and ``--json``). ``--reuse`` keeps flights already in ``DIR``.
2. Replays every vehicle's λ > 0 flight log through ``step`` and takes out every
   registration it made (``flightsw/core/reform.py``: scene = the adopted plan's timed
   waypoints at the sample time, model = the formation's front slots on the route's
   reference then), checked against what the vehicle logged (bending energy, final
   temperature). On each, TPS-RPM (``tps_rpm``) and the optimal assignment
   (``assign_slots``) are run side by side: how often they differ (at a higher motion cost,
   or as another optimum of equal cost), what the TPS candidate costs in motion beyond the
   optimum, whether the held (flown) assignment ever took it, and the wall time of each (µs
   per registration, median and p99, interleaved, ``--repeats`` calls each). The same over
   a synthetic family: a V of 3, 5, 8, 16 drones (8 m spacing), each drone displaced
   uniformly in a disc whose radius grows to one spacing (``--draws`` seeded scenes per
   size and radius).
3. Puts the λ > 0 flights beside λ = 0: mission-time ratio to the no-obstacle flight,
   re-formation time (ground truth, and as the vehicles report it), leader changes,
   collisions.
4. Draws, per scenario, E_TPS and temperature of every registration of every vehicle over
   mission time (the paper's temperature figure), and the figures of ``sitl/figures.py``
   for every flight.

Writes ``DIR/*.png`` (DIR defaults to ``runs/tps_in_flight``) and ``runs/tps_in_flight.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

# The counting needs only these; flying, replaying and drawing import the rest when they run.
from flightsw.core.assignment import (
    active_slots_fr_m,
    assign_slots,
    assignment_cost_m2,
    leader_after_assignment,
)
from flightsw.core.formation import v_slots_fr_m
from flightsw.core.tps import TpsRpmParams, tps_rpm
from flightsw.core.tshape import fr_to_ne
from flightsw.log_files import LOG_SUFFIX, newest_log_per_vehicle
from tools.benchlib import ROOT, write_report

if TYPE_CHECKING:
    from sitl.figures import Run

SCENARIOS = ("paper_v3", "paper_v8")
TPS_LAMBDA = 0.5
"""The TPS regulariser flown (dimensionless, ``flightsw/core/tps.py``)."""
SYNTHETIC_SIZES = (3, 5, 8, 16)
SYNTHETIC_SPACING_M = 8.0
"""The paper scenarios' spacing."""
SYNTHETIC_RADII_SPACINGS = (0.05, 0.1, 0.25, 0.5, 0.75, 1.0)
"""Displacement radius of the synthetic scenes, in spacings."""
VEHICLE_COLOURS = (
    "tab:orange",
    "tab:green",
    "tab:red",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
    "tab:gray",
    "tab:blue",
    "tab:purple",
)
COST_TIE_M2 = 1e-9
"""Two assignments whose motion costs differ by less than this are a tie."""


# --- one registration, both methods ---------------------------------------------------------


@dataclass(frozen=True)
class Comparison:
    """TPS-RPM and the optimal assignment on one registration's inputs.

    Slots are per drone (scene row order), apex = slot 0; costs are the motion cost
    ``Σ_i ‖x_i − v_π(i)‖²`` to the unwarped slots, m²; ``tps_e_tps_m2`` is the paper's final
    E_TPS (``Σ_i ‖x_i − f(v_π(i))‖² + λ·tr(wᵀΦw)``, m²) and ``optimal_e_tps_m2`` its λ = 0
    form (the optimal cost); temperatures are TPS-RPM's first and last of the annealing."""

    tps_slot_of_drone: np.ndarray
    optimal_slot_of_drone: np.ndarray
    tps_cost_m2: float
    optimal_cost_m2: float
    tps_e_tps_m2: float
    tps_bending: float
    tps_t_start_m2: float
    tps_t_final_m2: float
    tps_fallback: str | None
    tps_wall_us: tuple[float, ...]
    optimal_wall_us: tuple[float, ...]

    @property
    def differs(self) -> bool:
        return not np.array_equal(self.tps_slot_of_drone, self.optimal_slot_of_drone)

    @property
    def costlier(self) -> bool:
        """TPS-RPM's assignment moves the drones more than the optimum (not a tie)."""
        return self.tps_cost_m2 - self.optimal_cost_m2 > COST_TIE_M2

    @property
    def leader_differs(self) -> bool:
        """The two put different drones on the apex."""
        return leader_after_assignment(self.tps_slot_of_drone) != leader_after_assignment(
            self.optimal_slot_of_drone
        )


def compare_registration(
    scene_ne_m: np.ndarray, slots_ne_m: np.ndarray, lam: float, repeats: int = 1
) -> Comparison:
    """Run ``tps_rpm`` (λ = ``lam``) and ``assign_slots`` on drones ``(n, 2)`` and slots
    ``(n, 2)``, each ``repeats`` times, interleaved (which runs first alternates), timing
    every call."""
    params = TpsRpmParams(lam=lam)
    tps_us: list[float] = []
    opt_us: list[float] = []
    result = optimal = None
    for k in range(max(1, repeats)):
        order = ("tps", "opt") if k % 2 == 0 else ("opt", "tps")
        for which in order:
            t0 = time.perf_counter_ns()
            if which == "tps":
                result = tps_rpm(scene_ne_m, slots_ne_m, params)
                tps_us.append((time.perf_counter_ns() - t0) / 1e3)
            else:
                optimal = assign_slots(scene_ne_m, slots_ne_m)
                opt_us.append((time.perf_counter_ns() - t0) / 1e3)
    assert result is not None and optimal is not None
    temps = result.temperatures_m2
    return Comparison(
        tps_slot_of_drone=np.asarray(result.slot_of_drone, dtype=int),
        optimal_slot_of_drone=np.asarray(optimal[0], dtype=int),
        tps_cost_m2=assignment_cost_m2(scene_ne_m, slots_ne_m, result.slot_of_drone),
        optimal_cost_m2=float(optimal[1]),
        tps_e_tps_m2=float(result.e_tps_m2),
        tps_bending=max(0.0, float(result.bending_energy)),
        tps_t_start_m2=float(temps[0]) if temps else 0.0,
        tps_t_final_m2=float(temps[-1]) if temps else 0.0,
        tps_fallback=result.fallback,
        tps_wall_us=tuple(tps_us),
        optimal_wall_us=tuple(opt_us),
    )


def percentiles_us(samples_us: Iterable[float]) -> dict:
    a = np.asarray(list(samples_us), dtype=float)
    if not len(a):
        return {"median_us": None, "p99_us": None, "calls": 0}
    return {
        "median_us": float(np.median(a)),
        "p99_us": float(np.percentile(a, 99)),
        "calls": len(a),
    }


def count_differences(comparisons: Sequence[Comparison]) -> dict:
    """How many registrations TPS-RPM assigns differently from the optimal assignment: in
    all, at the same motion cost (a tie: another optimum), at a higher one, with another
    drone on the apex; the extra motion cost when higher; the wall time of both methods."""
    differ = [c for c in comparisons if c.differs]
    costlier = [c for c in differ if c.costlier]
    excess = [c.tps_cost_m2 - c.optimal_cost_m2 for c in costlier]
    excess_pct = [
        100.0 * (c.tps_cost_m2 - c.optimal_cost_m2) / c.optimal_cost_m2
        for c in costlier
        if c.optimal_cost_m2 > COST_TIE_M2
    ]
    return {
        "registrations": len(comparisons),
        "differ": len(differ),
        "differ_tie": len(differ) - len(costlier),
        "differ_costlier": len(costlier),
        "leader_differs": sum(c.leader_differs for c in differ),
        "tps_fallbacks": sum(c.tps_fallback is not None for c in comparisons),
        "excess_cost_m2_median": float(np.median(excess)) if excess else None,
        "excess_cost_m2_max": float(max(excess)) if excess else None,
        "excess_cost_pct_median": float(np.median(excess_pct)) if excess_pct else None,
        "tps_wall": percentiles_us(u for c in comparisons for u in c.tps_wall_us),
        "optimal_wall": percentiles_us(u for c in comparisons for u in c.optimal_wall_us),
    }


# --- the registrations of a flight ----------------------------------------------------------


@dataclass(frozen=True)
class FlownRegistration:
    """One registration a vehicle made in flight, its inputs rebuilt as
    :func:`flightsw.core.reform.advance` builds them."""

    vehicle_id: int
    plan_key: tuple[int, int]
    """(epoch, proposer id) of the plan registered along."""
    t_s: float
    """The sample time (mission time, s)."""
    scene_ne_m: np.ndarray
    """The plan's vehicles on its timed waypoints at ``t_s``, ``(n, 2)``, plan order."""
    slots_ne_m: np.ndarray
    """The formation's front ``n`` slots on the route's reference at ``t_s``, ``(n, 2)``."""
    plan_vehicle_ids: tuple[int, ...]
    held_slot_of_drone: np.ndarray
    """The assignment the vehicle held after the tick that processed this sample."""
    vehicle_bending: float | None = None
    vehicle_temperature_m2: float | None = None
    """What the vehicle kept of its registration (bending energy, final temperature) when
    this was the last sample of its tick; None otherwise."""


@dataclass(frozen=True)
class FlightRegistrations:
    vehicle_id: int
    registrations: list[FlownRegistration]
    ticks_replayed: int
    replay_mismatches: int
    """Ticks with a registration whose replayed bending energy or temperature differs from
    the logged one (0: the replay is the flight)."""
    plan_t0_s: list[float]


def registrations_from_log(path: Path) -> FlightRegistrations:
    """Replay one vehicle's flight log through ``step`` (from its first tick to just after
    its last tick in avoidance) and rebuild every registration it made."""
    from flightsw.core.agent import Mission, Phase, initial_state, step
    from flightsw.core.planner import plan_setpoint
    from flightsw.core.reform import sample_times_s
    from flightsw.flightlog import read_flight_log

    log = read_flight_log(path)
    mission = Mission.from_scenario(log.header.scenario)
    state = initial_state(mission, log.header.vehicle_id)
    avoid = [k for k, (_, out) in enumerate(log.ticks) if out.diagnostics.phase is Phase.AVOID]
    stop = min(len(log.ticks), avoid[-1] + 2) if avoid else 0
    out_regs: list[FlownRegistration] = []
    mismatches = 0
    t0s: list[float] = []
    prev = None
    for inputs, logged in log.ticks[:stop]:
        state, out = step(state, inputs)
        reg = state.registration
        if reg is None or reg is prev:
            prev = reg
            continue
        key = (reg.epoch, reg.proposer_id)
        done = prev.samples if prev is not None and (prev.epoch, prev.proposer_id) == key else 0
        plan = state.planning.adopted
        if reg.samples > done and plan is not None and (plan.epoch, plan.proposer_id) == key:
            if plan.t0_s not in t0s:
                t0s.append(plan.t0_s)
            n = len(plan.vehicle_ids)
            model_ne = fr_to_ne(active_slots_fr_m(mission.slots_fr_m, n), mission.heading_rad)
            times = sample_times_s(plan, mission.reform.period_s, inputs.t_s)[done : reg.samples]
            for j, ts in enumerate(times):
                scene = np.array([plan_setpoint(plan, vid, ts)[0] for vid in plan.vehicle_ids])
                ref, _ = mission.route.reference(ts - state.go_time_s)
                last = j == len(times) - 1
                out_regs.append(
                    FlownRegistration(
                        vehicle_id=log.header.vehicle_id,
                        plan_key=key,
                        t_s=float(ts),
                        scene_ne_m=scene,
                        slots_ne_m=np.asarray(ref) + model_ne,
                        plan_vehicle_ids=tuple(plan.vehicle_ids),
                        held_slot_of_drone=np.asarray(reg.held.slot_of_drone, dtype=int),
                        vehicle_bending=reg.e_tps if last else None,
                        vehicle_temperature_m2=reg.temperature_m2 if last else None,
                    )
                )
            mismatches += not (
                out.diagnostics.e_tps == logged.diagnostics.e_tps
                and out.diagnostics.temperature == logged.diagnostics.temperature
            )
        prev = reg
    return FlightRegistrations(log.header.vehicle_id, out_regs, stop, mismatches, sorted(t0s))


def reconstruction_mismatches(
    regs: Sequence[FlownRegistration], comps: Sequence[Comparison]
) -> tuple[int, int]:
    """``(checked, mismatched)``: registrations whose rebuilt inputs give, under TPS-RPM, other
    than the bending energy and final temperature the vehicle kept (0 mismatched: the
    inputs rebuilt are the ones it registered)."""
    checked = mismatched = 0
    for r, c in zip(regs, comps, strict=True):
        if r.vehicle_bending is None:
            continue
        checked += 1
        mismatched += not (
            c.tps_bending == r.vehicle_bending and c.tps_t_final_m2 == r.vehicle_temperature_m2
        )
    return checked, mismatched


# --- synthetic scenes -----------------------------------------------------------------------


def synthetic_scene(
    n: int, radius_m: float, rng: np.random.Generator, spacing_m: float = SYNTHETIC_SPACING_M
) -> tuple[np.ndarray, np.ndarray]:
    """A V of ``n`` on a route heading east (as flown: re-centred front slots), and the drones:
    drone i displaced from slot i uniformly in a disc of ``radius_m``. Returns ``(scene (n, 2),
    slots (n, 2))``, north-east metres."""
    slots = fr_to_ne(active_slots_fr_m(v_slots_fr_m(n, spacing_m), n), math.pi / 2.0)
    r = radius_m * np.sqrt(rng.uniform(0.0, 1.0, n))
    a = rng.uniform(0.0, 2.0 * math.pi, n)
    return slots + np.column_stack([r * np.cos(a), r * np.sin(a)]), slots


def synthetic_family(lam: float, draws: int, repeats: int, seed: int) -> list[dict]:
    rows = []
    for n in SYNTHETIC_SIZES:
        for frac in SYNTHETIC_RADII_SPACINGS:
            rng = np.random.default_rng([seed, n, round(frac * 1000)])
            comps = []
            for _ in range(draws):
                scene, slots = synthetic_scene(n, frac * SYNTHETIC_SPACING_M, rng)
                comps.append(compare_registration(scene, slots, lam, repeats))
            rows.append(
                {
                    "drones": n,
                    "radius_spacings": frac,
                    "radius_m": frac * SYNTHETIC_SPACING_M,
                    **count_differences(comps),
                }
            )
    return rows


# --- flights --------------------------------------------------------------------------------


def fly(scenario, run_dir: Path, logs: bool, reuse: bool) -> dict:
    """One fast-simulator flight saved in ``run_dir`` (logs in ``run_dir/agents``)."""
    from sitl.fastsim import FastSimOptions, run_fast

    log_dir = run_dir / "agents"
    if (
        reuse
        and (run_dir / "result.json").exists()
        and (not logs or newest_log_per_vehicle(log_dir))
    ):
        return json.loads((run_dir / "result.json").read_text())
    if log_dir.exists():
        for p in log_dir.glob(f"*{LOG_SUFFIX}"):
            p.unlink()
    t0 = time.perf_counter()
    result = run_fast(scenario, FastSimOptions(log_dir=log_dir if logs else None))
    result.save(run_dir)
    m = result.metrics.to_json_dict()
    print(
        f"  flew {run_dir.name}: mission {_fmt(m['mission_time_s'], '.2f')} s, "
        f"{time.perf_counter() - t0:.0f} s wall",
        flush=True,
    )
    return m


FLIGHT_KEYS = (
    "completed",
    "mission_time_s",
    "reform_time_s",
    "reform_reported_s",
    "leader_changes",
    "collisions",
    "min_separation_m",
    "min_obstacle_clearance_m",
    "first_detection_s",
    "highest_disturbance_s",
    "safety_interventions",
    "registration_lambda",
    "speed_margin",
)


def position_difference_m(a: Run, b: Run) -> float:
    """Largest difference of any vehicle's true position between two flights at one tick (m;
    NaN if they do not have the same ticks)."""
    pa, pb = a.series.pos_ned_m, b.series.pos_ned_m
    return float(np.max(np.abs(pa - pb))) if pa.shape == pb.shape else math.nan


def flight_row(m: dict, free: dict) -> dict:
    row = {k: m.get(k) for k in FLIGHT_KEYS}
    mt, ft = m.get("mission_time_s"), free.get("mission_time_s")
    row["mission_time_ratio"] = mt / ft if mt is not None and ft else None
    return row


# --- figures --------------------------------------------------------------------------------


def _mark_events(ax, metrics: dict, plan_t0_s: list[float], labels: bool) -> None:
    """Detection, plan start, highest disturbance and re-formation (ground truth)."""
    det = metrics.get("first_detection_s")
    events = [(det, "obstacle detected", ":", "k")]
    events += [(t, "plan starts", "--", "tab:cyan") for t in plan_t0_s[:1]]
    events.append((metrics.get("highest_disturbance_s"), "highest disturbance", "-.", "0.35"))
    if det is not None and metrics.get("reform_time_s") is not None:
        events.append((det + metrics["reform_time_s"], "re-formed", "-", "tab:olive"))
    for t, label, style, colour in events:
        if t is not None:
            ax.axvline(
                t, color=colour, ls=style, lw=1.1, label=f"{label} ({t:.1f} s)" if labels else None
            )


def _encounter_window_s(metrics: dict, reg_t: list[float], end_s: float) -> tuple[float, float]:
    """From a little before the detection (or the first registration) to a little after
    re-formation (or the last registration)."""
    if not reg_t:
        return 0.0, end_s
    start, stop = min(reg_t) - 4.0, max(reg_t) + 8.0
    det = metrics.get("first_detection_s")
    if det is not None:
        start = min(start, det - 2.0)
        if metrics.get("reform_time_s") is not None:
            stop = max(stop, det + metrics["reform_time_s"] + 4.0)
    return max(0.0, start), min(end_s, stop)


def plot_tps_in_flight(
    path: Path,
    scenario: str,
    lam: float,
    run_tps: Run,
    run_zero: Run,
    flights: list[FlightRegistrations],
    comparisons: dict[int, list[Comparison]],
) -> None:
    """E_TPS and temperature of every registration of every vehicle over mission time, the
    whole mission (left) and the encounter (right), with the bending energy and temperature
    each vehicle logged, the λ = 0 flight's, and the apex each assignment gives."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from flightsw.core.reform import ReformParams

    m = run_tps.metrics
    n = int(m["drones"])
    agents = {a.vehicle_id: a for a in run_tps.agents}
    t0s = sorted({t for f in flights for t in f.plan_t0_s})
    end_s = float(run_tps.series.t_s[-1])
    window = _encounter_window_s(m, [r.t_s for f in flights for r in f.registrations], end_s)
    every = [c for f in flights for c in comparisons[f.vehicle_id]]
    differ = sum(c.differs for c in every)
    costlier = sum(c.costlier for c in every)
    took = sum(held_took_tps(f.registrations, comparisons[f.vehicle_id]) for f in flights)
    fig, axes = plt.subplots(
        4,
        2,
        figsize=(16, 12.5),
        sharex="col",
        width_ratios=[1.5, 1],
        height_ratios=[1.3, 1, 1.3, 1],
        layout="constrained",
    )
    last = max(1, len(flights) - 1)
    colours = {
        f.vehicle_id: VEHICLE_COLOURS[i % len(VEHICLE_COLOURS)] for i, f in enumerate(flights)
    }
    for col in (0, 1):
        ax_e, ax_b, ax_t, ax_l = axes[:, col]
        for i, f in enumerate(flights):
            colour = colours[f.vehicle_id]
            size = 9.0 - 6.0 * i / last  # concentric markers: every vehicle shows
            width = 3.0 - 2.2 * i / last
            t = [r.t_s for r in f.registrations]
            comps = comparisons[f.vehicle_id]
            style = {"mfc": "none", "ms": size, "mew": 1.0, "color": colour, "ls": "none"}
            ax_e.plot(t, [c.tps_e_tps_m2 for c in comps], "o", **style)
            ax_t.plot(t, [c.tps_t_start_m2 for c in comps], "^", **style)
            a = agents.get(f.vehicle_id)
            if a is not None:
                ax_b.step(a.t_s, a.e_tps, where="post", lw=width, color=colour)
                ax_t.step(a.t_s, a.temperature_m2, where="post", lw=width, color=colour)
            ids = f.registrations[0].plan_vehicle_ids if f.registrations else ()
            offset = 0.08 * (i - (len(flights) - 1) / 2)
            held = [ids[leader_after_assignment(r.held_slot_of_drone)] for r in f.registrations]
            ax_l.step(t, np.add(held, offset), where="post", lw=1.0, color=colour)
        if flights:
            f0, comps0 = flights[0], comparisons[flights[0].vehicle_id]
            t = [r.t_s for r in f0.registrations]
            ids = f0.registrations[0].plan_vehicle_ids if f0.registrations else ()
            ax_e.plot(t, [c.optimal_cost_m2 for c in comps0], "x-", ms=5, lw=0.8, color="0.35")
            tps_apex = [ids[leader_after_assignment(c.tps_slot_of_drone)] for c in comps0]
            opt_apex = [ids[leader_after_assignment(c.optimal_slot_of_drone)] for c in comps0]
            ax_l.plot(t, tps_apex, "o", ms=9, mfc="none", color="tab:red")
            ax_l.plot(t, opt_apex, "x", ms=7, color="k")
        for a in run_zero.agents:
            for ax, values in ((ax_b, a.e_tps), (ax_t, a.temperature_m2)):
                ax.step(a.t_s, values, where="post", lw=0.9, ls="--", color="k")
        truth = np.where(run_tps.series.leader_id > 0, run_tps.series.leader_id, np.nan)
        ax_l.step(run_tps.series.t_s, truth, where="post", lw=7.0, alpha=0.2, color="tab:purple")
        for ax in (ax_e, ax_t):
            ax.set_yscale("symlog", linthresh=1.0)
            ax.set_ylim(bottom=0.0)
        ax_b.set_ylim(bottom=0.0)
        if not any(np.any(a.e_tps) for a in agents.values()):
            ax_b.set_ylim(-0.05, 1.0)
            why = "\n(3 drones: a TPS through 3 points is affine)" if n <= 3 else ""
            ax_b.text(
                0.62 if col == 0 else 0.5,
                0.5,
                f"zero at every registration{why}",
                transform=ax_b.transAxes,
                ha="center",
                va="center",
                fontsize=9,
                color="0.25",
                bbox={"fc": "white", "ec": "0.7", "alpha": 0.9},
            )
        ax_l.set_yticks(range(1, n + 1), [f"UAV{k}" for k in range(1, n + 1)])
        ax_l.set_ylim(0.4, n + 0.6)
        for ax in axes[:, col]:
            _mark_events(ax, m, t0s, labels=col == 1 and ax is ax_e)
            ax.grid(True, alpha=0.3)
        ax_l.set_xlabel("mission time (s)")
    axes[3, 0].text(
        0.98,
        0.72,
        f"TPS-RPM's candidate differs from the optimal\nassignment in {differ} of {len(every)} "
        f"registrations ({costlier} at a higher\nmotion cost, {differ - costlier} another "
        f"optimum of equal cost);\nthe held (flown) assignment "
        f"took it {took} times: the hysteresis\nwants less motion than the one held",
        transform=axes[3, 0].transAxes,
        ha="right",
        va="center",
        fontsize=8,
        bbox={"fc": "white", "ec": "0.7", "alpha": 0.9},
    )
    axes[0, 0].set_xlim(0.0, end_s)
    axes[0, 1].set_xlim(*window)
    axes[0, 0].set_ylabel("E_TPS of the registration (m²)")
    axes[1, 0].set_ylabel("bending energy\n$\\mathrm{tr}(w^T \\Phi w)$ (–)")
    axes[2, 0].set_ylabel("temperature (m²)")
    axes[3, 0].set_ylabel("apex (leader)")
    axes[0, 0].set_title("whole mission")
    axes[0, 1].set_title(f"encounter, {window[0]:.0f}–{window[1]:.0f} s")

    def hollow(marker: str, colour: str, label: str, size: float = 8.0) -> Line2D:
        return Line2D(
            [], [], marker=marker, ls="none", mfc="none", ms=size, color=colour, label=label
        )

    def line(colour: str, label: str, **kw) -> Line2D:
        return Line2D([], [], color=colour, label=label, **kw)

    vehicles = [hollow("o", colours[f.vehicle_id], f"UAV{f.vehicle_id}") for f in flights]
    events = axes[0, 1].get_legend_handles_labels()[0]
    legends = [
        (
            [
                *vehicles,
                line(
                    "0.35",
                    "optimal assignment, same inputs:\nλ = 0, E_TPS = Σ‖x − v_π‖²",
                    marker="x",
                    lw=0.8,
                ),
                *events,
            ],
            f"TPS-RPM, λ = {lam:g}, each registration\n(one colour per vehicle, concentric)",
        ),
        (
            [
                line("0.4", "each vehicle, as logged\n(colours as above)", lw=2.0),
                line("k", "λ = 0 flight, every vehicle", ls="--", lw=0.9),
            ],
            None,
        ),
        (
            [
                hollow("^", "0.4", "annealing start, each registration\n(≈ the swarm's spread)"),
                line("0.4", "annealing end, as logged\n(held until the next)", lw=2.0),
                line("k", "λ = 0 flight, every vehicle", ls="--", lw=0.9),
            ],
            None,
        ),
        (
            [
                hollow("o", "tab:red", f"TPS-RPM candidate (λ = {lam:g})", 9.0),
                line("k", "optimal assignment", marker="x", ls="none"),
                line("0.4", "held (flown), each vehicle", lw=1.0),
                line("tab:purple", "leader, ground truth", lw=7.0, alpha=0.2),
            ],
            None,
        ),
    ]
    for ax, (handles, title) in zip(axes[:, 1], legends, strict=True):
        ax.legend(
            handles=handles,
            title=title,
            fontsize=7,
            title_fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.01, 1.0),
            ncols=2 if len(handles) > 12 else 1,
        )
    regs = len(every)
    same = "identical on every vehicle" if _identical_on_all_vehicles(flights) else "NOT identical"
    fig.suptitle(
        f"{scenario}: TPS-RPM (λ = {lam:g}) in flight, seed {m['seed']}: E_TPS and temperature "
        f"of each vehicle's registrations ({regs} in all, every {ReformParams().period_s:g} s "
        f"along the plan; {same})",
        fontsize=11,
    )
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _identical_on_all_vehicles(flights: list[FlightRegistrations]) -> bool:
    """Every vehicle made the same registrations (same sample times, same inputs)."""
    if not flights:
        return True
    ref = flights[0].registrations
    for f in flights[1:]:
        if len(f.registrations) != len(ref):
            return False
        for a, b in zip(ref, f.registrations, strict=True):
            if a.t_s != b.t_s or a.plan_key != b.plan_key:
                return False
            if not (
                np.array_equal(a.scene_ne_m, b.scene_ne_m)
                and np.array_equal(a.slots_ne_m, b.slots_ne_m)
            ):
                return False
    return True


# --- report ---------------------------------------------------------------------------------


def _fmt(v, spec: str = ".3f") -> str:
    return "—" if v is None else format(v, spec)


def print_registration_table(title: str, rows: list[tuple[str, dict]]) -> None:
    head = (
        f"{'case':<22} {'regs':>5} {'differ':>6} {'tie':>4} {'costlier':>8} {'apex≠':>5} "
        f"{'+cost m² med':>12} {'+cost %':>7} {'TPS µs med':>10} {'p99':>8} "
        f"{'opt µs med':>10} {'p99':>7}"
    )
    print(f"\n{title}\n{head}\n{'-' * len(head)}")
    for label, r in rows:
        tw, ow = r["tps_wall"], r["optimal_wall"]
        print(
            f"{label:<22} {r['registrations']:>5} {r['differ']:>6} {r['differ_tie']:>4} "
            f"{r['differ_costlier']:>8} "
            f"{r['leader_differs']:>5} {_fmt(r['excess_cost_m2_median'], '.1f'):>12} "
            f"{_fmt(r['excess_cost_pct_median'], '.0f'):>7} "
            f"{_fmt(tw['median_us'], '.0f'):>10} {_fmt(tw['p99_us'], '.0f'):>8} "
            f"{_fmt(ow['median_us'], '.0f'):>10} {_fmt(ow['p99_us'], '.0f'):>7}"
        )


def print_flight_table(rows: list[dict]) -> None:
    head = (
        f"{'flight':<22} {'done':>4} {'mission s':>9} {'ratio':>6} {'reform s':>8} "
        f"{'reported s':>10} {'leader chg':>10} {'coll':>4} {'sep min m':>9}"
    )
    print(f"\nflights (ratio: to the no-obstacle flight of the same seed)\n{head}")
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['flight']:<22} {'yes' if r['completed'] else 'no':>4} "
            f"{_fmt(r['mission_time_s'], '.2f'):>9} {_fmt(r['mission_time_ratio']):>6} "
            f"{_fmt(r['reform_time_s'], '.2f'):>8} {_fmt(r['reform_reported_s'], '.2f'):>10} "
            f"{r['leader_changes']:>10} {r['collisions']:>4} "
            f"{_fmt(r['min_separation_m'], '.2f'):>9}"
        )


def held_took_tps(regs: list[FlownRegistration], comps: list[Comparison]) -> int:
    """Registrations after which the held assignment was TPS-RPM's candidate where that was
    not the optimal one."""
    return sum(
        c.differs and np.array_equal(r.held_slot_of_drone, c.tps_slot_of_drone)
        for r, c in zip(regs, comps, strict=True)
    )


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


def scenario_report(name: str, args: argparse.Namespace) -> dict:
    """Fly one scenario with λ > 0, λ = 0 and without the obstacle, rebuild and compare the
    λ > 0 flight's registrations, draw its figures."""
    from flightsw.overrides import apply_overrides
    from flightsw.scenario_file import load_scenario
    from sitl.figures import Run, render_all

    lam_label = f"lambda{args.lam:g}"
    base = load_scenario(ROOT / "configs" / "scenarios" / f"{name}.toml")
    common = [f"method.seed={args.seed}", *args.overrides]
    tps_scenario = apply_overrides(base, [f"method.lambda={args.lam!r}", *common])
    zero_scenario = apply_overrides(base, ["method.lambda=0.0", *common])
    dirs = {k: args.out / f"{name}_{k}" for k in (lam_label, "lambda0", "no_obstacle")}
    print(f"{name}:", flush=True)
    metrics = {
        lam_label: fly(tps_scenario, dirs[lam_label], True, args.reuse),
        "lambda0": fly(zero_scenario, dirs["lambda0"], True, args.reuse),
        "no_obstacle": fly(
            zero_scenario.without_obstacles(), dirs["no_obstacle"], False, args.reuse
        ),
    }
    runs = {
        k: dataclasses.replace(
            Run.load(dirs[k]), name=f"cpsr, λ = {lam:g} ({base.swarm.size} drones)"
        )
        for k, lam in ((lam_label, args.lam), ("lambda0", 0.0))
    }
    figures = []
    for k, run in runs.items():
        figures += [str(p) for p in render_all([run], dirs[k] / "figures")]
    rows = [
        {"flight": f"{name} λ={lam:g}", **flight_row(metrics[k], metrics["no_obstacle"])}
        for k, lam in ((lam_label, args.lam), ("lambda0", 0.0))
    ]

    t0 = time.perf_counter()
    flights = [
        registrations_from_log(p) for p in newest_log_per_vehicle(dirs[lam_label] / "agents")
    ]
    replay_s = time.perf_counter() - t0
    comparisons = {
        f.vehicle_id: [
            compare_registration(r.scene_ne_m, r.slots_ne_m, args.lam, args.repeats)
            for r in f.registrations
        ]
        for f in flights
    }
    counted = count_differences([c for f in flights for c in comparisons[f.vehicle_id]])
    checks = [
        reconstruction_mismatches(f.registrations, comparisons[f.vehicle_id]) for f in flights
    ]
    held = sum(held_took_tps(f.registrations, comparisons[f.vehicle_id]) for f in flights)
    identical = _identical_on_all_vehicles(flights)
    first = flights[0] if flights else None
    registrations = {
        "all_vehicles": counted,
        "per_vehicle": len(first.registrations) if first else 0,
        "vehicles": len(flights),
        "identical_on_all_vehicles": identical,
        "held_took_tps_candidate": held,
        "reconstruction_checked": sum(c for c, _ in checks),
        "reconstruction_mismatches": sum(m for _, m in checks),
        "replay_mismatches": sum(f.replay_mismatches for f in flights),
        "replay_wall_s": replay_s,
        "vehicle1": [
            {
                "t_s": r.t_s,
                "plan": list(r.plan_key),
                "tps_slot_of_drone": c.tps_slot_of_drone.tolist(),
                "optimal_slot_of_drone": c.optimal_slot_of_drone.tolist(),
                "held_slot_of_drone": r.held_slot_of_drone.tolist(),
                "tps_cost_m2": c.tps_cost_m2,
                "optimal_cost_m2": c.optimal_cost_m2,
                "tps_e_tps_m2": c.tps_e_tps_m2,
                "tps_bending": c.tps_bending,
                "tps_t_start_m2": c.tps_t_start_m2,
                "tps_t_final_m2": c.tps_t_final_m2,
            }
            for r, c in zip(first.registrations, comparisons[first.vehicle_id], strict=True)
        ]
        if first
        else [],
    }
    fig_path = args.out / f"{name}_e_tps_temperature.png"
    plot_tps_in_flight(
        fig_path, name, args.lam, runs[lam_label], runs["lambda0"], flights, comparisons
    )
    print(
        f"  {counted['registrations']} registrations ({registrations['per_vehicle']} on each of "
        f"{len(flights)} vehicles, identical: {identical}), rebuilt from the logs in "
        f"{replay_s:.0f} s: {registrations['reconstruction_mismatches']} of "
        f"{registrations['reconstruction_checked']} checked differ from what the vehicles "
        f"kept; TPS-RPM differs from the optimal assignment in {counted['differ']}, the held "
        f"assignment took its candidate {held} times",
        flush=True,
    )
    return {
        "flights": {
            "rows": rows,
            "no_obstacle_mission_time_s": metrics["no_obstacle"].get("mission_time_s"),
            "max_position_difference_m": _finite_or_none(
                position_difference_m(runs[lam_label], runs["lambda0"])
            ),
            "run_dirs": {k: str(v) for k, v in dirs.items()},
        },
        "registrations": registrations,
        "figures": [str(fig_path), *figures],
    }


def main(argv: list[str] | None = None) -> int:
    from flightsw.overrides import add_set_argument

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--lambda", dest="lam", type=float, default=TPS_LAMBDA)
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--scenarios", default=",".join(SCENARIOS))
    ap.add_argument("--repeats", type=int, default=1, help="timed calls per method and input")
    ap.add_argument("--draws", type=int, default=50, help="synthetic scenes per size, radius")
    ap.add_argument("--reuse", action="store_true", help="keep flights already in --out")
    ap.add_argument("--out", type=Path, default=ROOT / "runs" / "tps_in_flight")
    ap.add_argument("--json", type=Path, default=ROOT / "runs" / "tps_in_flight.json")
    add_set_argument(ap)
    args = ap.parse_args(argv)
    if args.lam <= 0.0:
        ap.error("--lambda must be > 0 (λ = 0 is the optimal assignment itself)")
    wall0 = time.perf_counter()
    load_before = os.getloadavg()
    per_scenario = {name: scenario_report(name, args) for name in args.scenarios.split(",")}

    print("\nsynthetic V family ...", flush=True)
    synthetic = synthetic_family(args.lam, args.draws, args.repeats, args.seed)
    print_flight_table([row for r in per_scenario.values() for row in r["flights"]["rows"]])
    print_registration_table(
        f"registrations flown with λ = {args.lam:g}: TPS-RPM against the optimal assignment on "
        f"the same inputs (µs per registration, {args.repeats} call(s) each, interleaved)",
        [
            (f"{name}, all vehicles", r["registrations"]["all_vehicles"])
            for name, r in per_scenario.items()
        ],
    )
    print_registration_table(
        f"synthetic V, {SYNTHETIC_SPACING_M:g} m spacing, {args.draws} draws each "
        "(case: drones / displacement radius in spacings)",
        [(f"V{r['drones']} / {r['radius_spacings']:g}", r) for r in synthetic],
    )
    print(
        "\ndiffer: TPS-RPM's assignment is not the optimal one; tie: it costs the same (another"
        "\noptimum); costlier: it moves the drones more (+cost: by how much, median, of"
        "\nΣ‖x − v‖²); apex≠: it puts another drone on the apex; µs: wall time per registration"
    )
    runtime_s = time.perf_counter() - wall0
    print(f"\nruntime {runtime_s:.0f} s; figures in {args.out}")
    write_report(
        args.json,
        {
            "lambda": args.lam,
            "seed": args.seed,
            "overrides": args.overrides,
            "flights": {k: r["flights"] for k, r in per_scenario.items()},
            "registrations": {k: r["registrations"] for k, r in per_scenario.items()},
            "synthetic": {
                "spacing_m": SYNTHETIC_SPACING_M,
                "draws": args.draws,
                "displacement": "each drone uniformly in a disc of radius_m about its slot",
                "rows": synthetic,
            },
            "figures": [p for r in per_scenario.values() for p in r["figures"]],
            "runtime_s": runtime_s,
            "load_average_before_after": [load_before[0], os.getloadavg()[0]],
        },
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
