"""Log replay: feed a flight log's inputs through the current ``step`` and compare.

:func:`replay` rebuilds the vehicle's initial state from the logged scenario (or a changed
one), calls :func:`flightsw.core.agent.step` on every logged input in order and compares each
output with the logged one, field by field (:func:`first_difference`): setpoint, state
message, plan request, plans and diagnostics, whatever fields they have. Numbers are equal
within :data:`REPLAY_REL_TOL`: a log replayed on another computer than the one that flew it
differs in the last bits (numpy and OpenBLAS pick their SIMD kernels, and so the order of
their sums, by CPU), while a changed decision differs by far more.

A what-if (:func:`what_if`) runs the same loop on a changed scenario, writes the outputs as a
new flight log and sets them beside the logged ones (:func:`summarise`). It is open loop: the
vehicle's own motion, the peers' messages and (unless ``replan``) the plans are the logged
ones, so what changes is what the vehicle *decided*, not where it went.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np

from flightsw.core.agent import (
    Mission,
    StepInputs,
    StepOutputs,
    initial_state,
    step,
)
from flightsw.core.config import Scenario
from flightsw.core.messages import StateMsg
from flightsw.core.planner import make_plan
from flightsw.flightlog import FlightLog, FlightLogWriter, ManualClock

# ---------------------------------------------------------------------------------------------
# Comparison

REPLAY_REL_TOL = 1e-9
"""Relative tolerance of :func:`replay`'s comparison: a few hundred ulps, 1 nm on 1 m."""


@dataclass(frozen=True)
class Difference:
    path: str
    """Where the values differ, e.g. ``setpoint.pos_ned_m[1]``."""
    logged: Any
    replayed: Any


def _is_number(x: Any) -> bool:
    return isinstance(x, int | float | np.integer | np.floating) and not isinstance(
        x, bool | np.bool_
    )


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


def first_difference(
    logged: Any, replayed: Any, path: str = "", rel_tol: float = 0.0
) -> Difference | None:
    """The first place where two values differ, or None if they are equal.

    Numbers are equal if ``|a - b| <= rel_tol * max(|a|, |b|)`` (exact by default; NaN
    equals NaN), arrays if equal in shape and every element so; dataclasses and msgspec
    structs are compared field by field in declaration order, mappings key by key,
    sequences element by element (a tuple equals a list)."""
    a, b = logged, replayed
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return _array_difference(np.asarray(a), np.asarray(b), path, rel_tol)
    if _is_number(a) and _is_number(b):
        fa, fb = float(a), float(b)
        if math.isclose(fa, fb, rel_tol=rel_tol, abs_tol=0.0) or (
            math.isnan(fa) and math.isnan(fb)
        ):
            return None
        return Difference(path, a, b)
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        if type(a) is not type(b):
            return Difference(path, a, b)
        for f in dataclasses.fields(a):
            d = first_difference(
                getattr(a, f.name), getattr(b, f.name), _join(path, f.name), rel_tol
            )
            if d is not None:
                return d
        return None
    if isinstance(a, msgspec.Struct):
        if type(a) is not type(b):
            return Difference(path, a, b)
        for name in a.__struct_fields__:
            d = first_difference(getattr(a, name), getattr(b, name), _join(path, name), rel_tol)
            if d is not None:
                return d
        return None
    if isinstance(a, Mapping) and isinstance(b, Mapping):
        if set(a) != set(b):
            return Difference(f"{path}.keys()", sorted(map(str, a)), sorted(map(str, b)))
        for key in a:
            d = first_difference(a[key], b[key], f"{path}[{key!r}]", rel_tol)
            if d is not None:
                return d
        return None
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        if len(a) != len(b):
            return Difference(f"{path}.len()", len(a), len(b))
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            d = first_difference(x, y, f"{path}[{i}]", rel_tol)
            if d is not None:
                return d
        return None
    if type(a) is not type(b) or a != b:
        return Difference(path, a, b)
    return None


def _array_difference(a: np.ndarray, b: np.ndarray, path: str, rel_tol: float) -> Difference | None:
    if a.shape != b.shape:
        return Difference(f"{path}.shape", a.shape, b.shape)
    numeric = a.dtype.kind in "fc" or b.dtype.kind in "fc"
    if np.array_equal(a, b, equal_nan=numeric):
        return None
    if numeric:
        with np.errstate(invalid="ignore"):  # inf - inf: equal infinities are caught by ==
            close = np.abs(a - b) <= rel_tol * np.maximum(np.abs(a), np.abs(b))
        same = close | (a == b) | (np.isnan(a) & np.isnan(b))
        if same.all():
            return None
    else:
        same = a == b
    index = tuple(int(i) for i in np.argwhere(~same)[0])
    where = "".join(f"[{i}]" for i in index)
    return Difference(f"{path}{where}", a[index].item(), b[index].item())


# ---------------------------------------------------------------------------------------------
# Replay


@dataclass(frozen=True)
class TickDivergence:
    tick: int
    t_s: float
    difference: Difference

    def describe(self) -> str:
        d = self.difference
        return (
            f"divergence at tick {self.tick} (t_s = {self.t_s!r}): {d.path}: "
            f"logged {d.logged!r}, replayed {d.replayed!r}"
        )


@dataclass(frozen=True)
class ReplayResult:
    ticks_compared: int
    ticks_replayed: int
    flight_s: float
    """Mission time spanned by the compared ticks."""
    wall_s: float
    """Wall time spent in ``step`` and the comparison."""
    divergence: TickDivergence | None
    """The first divergence in the compared window (None: identical)."""
    outputs: list[StepOutputs]
    """Replayed outputs of every tick replayed (when kept)."""
    first_tick: int = 0
    """Index in the log of ``outputs[0]``."""

    @property
    def identical(self) -> bool:
        return self.divergence is None

    def describe(self) -> str:
        if self.divergence is not None:
            return self.divergence.describe()
        return (
            f"identical: {self.ticks_compared} ticks (replay {self.wall_s:.2f} s for "
            f"{self.flight_s:.2f} s of flight)"
        )


def _in_window(t: float, t_from: float | None, t_to: float | None) -> bool:
    return (t_from is None or t >= t_from) and (t_to is None or t <= t_to)


def replay(
    log: FlightLog,
    scenario: Scenario | None = None,
    *,
    t_from: float | None = None,
    t_to: float | None = None,
    stop_at_divergence: bool = True,
    keep_outputs: bool = False,
    replan: bool = False,
    on_tick: Callable[[int, StepInputs, StepOutputs], None] | None = None,
) -> ReplayResult:
    """Replay ``log`` through ``step`` (with ``scenario``, default the logged one).

    The state is always built from the first tick; only ticks with ``t_from <= t_s <= t_to``
    are compared (and kept, and passed to ``on_tick``); replay stops after ``t_to``.
    ``replan``: make the vehicle's own plans from the replayed plan requests (as the fast
    simulator does, without a wall-clock budget) instead of feeding the logged plans."""
    scenario = scenario if scenario is not None else log.header.scenario
    mission = Mission.from_scenario(scenario)
    state = initial_state(mission, log.header.vehicle_id)
    divergence = None
    compared = replayed = 0
    first_t = last_t = None
    first_tick = None
    outputs: list[StepOutputs] = []
    pending_plan = None
    wall = 0.0
    for k, (inputs, logged) in enumerate(log.ticks):
        t = inputs.t_s
        if t_to is not None and t > t_to:
            break
        if replan:
            inputs = msgspec.structs.replace(inputs, own_plan=pending_plan)
            pending_plan = None
        w0 = time.perf_counter()
        state, out = step(state, inputs)
        replayed += 1
        if replan and out.plan_request is not None:
            pending_plan = make_plan(out.plan_request, mission.planner)
        if _in_window(t, t_from, t_to):
            if first_tick is None:
                first_tick, first_t = k, t
            last_t = t
            compared += 1
            if divergence is None:
                diff = first_difference(logged, out, rel_tol=REPLAY_REL_TOL)
                if diff is not None:
                    divergence = TickDivergence(k, t, diff)
            wall += time.perf_counter() - w0
            if keep_outputs:
                outputs.append(out)
            if on_tick is not None:
                on_tick(k, inputs, out)
            if divergence is not None and stop_at_divergence:
                break
        else:
            wall += time.perf_counter() - w0
    flight = 0.0 if first_t is None or last_t is None else last_t - first_t
    return ReplayResult(
        ticks_compared=compared,
        ticks_replayed=replayed,
        flight_s=flight,
        wall_s=wall,
        divergence=divergence,
        outputs=outputs,
        first_tick=first_tick or 0,
    )


# ---------------------------------------------------------------------------------------------
# What-if


@dataclass(frozen=True)
class RunSummary:
    """What one run (logged or what-if) decided, over the compared window."""

    phases: list[tuple[float, str]]
    """(t_s, phase) at each phase change (and at the window's start)."""
    leaders: list[tuple[float, int]]
    """(t_s, leader id) at each change of the leader this vehicle believes in."""
    plans: list[tuple[float, int, int]]
    """(t_s, epoch, proposer) when a plan was adopted."""
    plan_requests: int
    min_peer_distance_m: float | None
    """Own position to the nearest peer's last known position (from the inputs)."""
    min_obstacle_clearance_m: float | None
    """Own position to the nearest tracked obstacle's edge (from this run's tracks)."""
    min_setpoint_peer_distance_m: float | None
    min_setpoint_obstacle_clearance_m: float | None
    safety_interventions: int


@dataclass(frozen=True)
class WhatIfResult:
    overrides: list[str]
    logged: RunSummary
    what_if: RunSummary
    ticks: int
    first_difference: TickDivergence | None
    setpoint_pos_diff_max_m: float
    setpoint_pos_diff_mean_m: float
    setpoint_vel_diff_max_m_s: float
    setpoint_vel_diff_mean_m_s: float
    out_path: Path | None
    replay: ReplayResult
    replanned: bool = False

    def describe(self) -> str:
        def num(x: float | None, unit: str) -> str:
            return "—" if x is None else f"{x:.2f} {unit}"

        def timeline(items: Iterable[tuple[Any, ...]]) -> str:
            parts = [f"{'/'.join(map(str, rest))}@{t:.2f}" for t, *rest in items]
            return " ".join(parts) if parts else "—"

        a, b = self.logged, self.what_if
        rows = [
            ("phases", timeline(a.phases), timeline(b.phases)),
            (
                "leader changes",
                f"{max(len(a.leaders) - 1, 0)}: {timeline(a.leaders)}",
                f"{max(len(b.leaders) - 1, 0)}: {timeline(b.leaders)}",
            ),
            ("plans adopted (epoch/proposer)", timeline(a.plans), timeline(b.plans)),
            ("plan requests", str(a.plan_requests), str(b.plan_requests)),
            ("safety interventions", str(a.safety_interventions), str(b.safety_interventions)),
            (
                "min distance to peers",
                num(a.min_peer_distance_m, "m"),
                num(b.min_peer_distance_m, "m"),
            ),
            (
                "min clearance to obstacle",
                num(a.min_obstacle_clearance_m, "m"),
                num(b.min_obstacle_clearance_m, "m"),
            ),
            (
                "setpoint: min distance to peers",
                num(a.min_setpoint_peer_distance_m, "m"),
                num(b.min_setpoint_peer_distance_m, "m"),
            ),
            (
                "setpoint: min clearance to obstacle",
                num(a.min_setpoint_obstacle_clearance_m, "m"),
                num(b.min_setpoint_obstacle_clearance_m, "m"),
            ),
        ]
        width = max(len(r[0]) for r in rows)
        lines = [f"what-if: {' '.join(self.overrides) or '(no change)'} over {self.ticks} ticks"]
        lines.append(f"{'':{width}}  logged | what-if")
        for name, x, y in rows:
            lines.append(f"{name:{width}}  {x} | {y}")
        lines.append(
            f"{'setpoint difference':{width}}  position max {self.setpoint_pos_diff_max_m:.3f} m,"
            f" mean {self.setpoint_pos_diff_mean_m:.3f} m; velocity max "
            f"{self.setpoint_vel_diff_max_m_s:.3f} m/s, "
            f"mean {self.setpoint_vel_diff_mean_m_s:.3f} m/s"
        )
        first = self.first_difference
        lines.append(
            f"{'first difference':{width}}  "
            + ("none" if first is None else first.describe().removeprefix("divergence "))
        )
        logged_inputs = "own motion and peers' messages"
        if not self.replanned:
            logged_inputs = "own motion, peers' messages and plans"
        lines.append(
            f"open loop: {logged_inputs} are the logged ones; distances are as far as this "
            "vehicle knows them"
        )
        if self.out_path is not None:
            lines.append(f"what-if log: {self.out_path}")
        return "\n".join(lines)


def what_if(
    log: FlightLog,
    scenario: Scenario,
    overrides: Sequence[str],
    *,
    out_path: Path | None = None,
    t_from: float | None = None,
    t_to: float | None = None,
    replan: bool = False,
) -> WhatIfResult:
    """Replay ``log`` with ``scenario``, write the result as a flight log at ``out_path``
    and summarise it beside the logged flight."""
    writer = None
    clock = ManualClock(log.tick_log_time_ns[0] if log.ticks else 0)
    if out_path is not None:
        writer = FlightLogWriter(
            out_path, scenario=scenario, vehicle_id=log.header.vehicle_id, clock_ns=clock
        )
        writer.event("what-if", "replay of a flight log with a changed scenario",
                     overrides=list(overrides), replan=replan)  # fmt: skip

    def write(k: int, inputs: StepInputs, out: StepOutputs) -> None:
        if writer is not None:
            clock.ns = log.tick_log_time_ns[k]
            writer.tick(inputs, out)

    try:
        result = replay(
            log, scenario, t_from=t_from, t_to=t_to, stop_at_divergence=False,
            keep_outputs=True, replan=replan, on_tick=write,
        )  # fmt: skip
    finally:
        if writer is not None:
            writer.close()
    window = log.ticks[result.first_tick : result.first_tick + len(result.outputs)]
    inputs = [i for i, _ in window]
    logged = [o for _, o in window]
    pos_diff = [
        float(np.linalg.norm(a.setpoint.pos_ned_m - b.setpoint.pos_ned_m))
        for a, b in zip(logged, result.outputs, strict=True)
    ]
    vel_diff = [
        float(np.linalg.norm(a.setpoint.vel_ned_m_s - b.setpoint.vel_ned_m_s))
        for a, b in zip(logged, result.outputs, strict=True)
    ]
    return WhatIfResult(
        overrides=list(overrides),
        logged=summarise(inputs, logged, log.header.vehicle_id),
        what_if=summarise(inputs, result.outputs, log.header.vehicle_id),
        ticks=len(result.outputs),
        first_difference=result.divergence,
        setpoint_pos_diff_max_m=max(pos_diff, default=0.0),
        setpoint_pos_diff_mean_m=float(np.mean(pos_diff)) if pos_diff else 0.0,
        setpoint_vel_diff_max_m_s=max(vel_diff, default=0.0),
        setpoint_vel_diff_mean_m_s=float(np.mean(vel_diff)) if vel_diff else 0.0,
        out_path=out_path,
        replay=result,
        replanned=replan,
    )


def _min(values: Iterable[float]) -> float | None:
    finite = [v for v in values if math.isfinite(v)]
    return min(finite) if finite else None


def summarise(
    inputs: Sequence[StepInputs], outputs: Sequence[StepOutputs], vehicle_id: int
) -> RunSummary:
    """What a run decided, from its inputs and outputs."""
    phases: list[tuple[float, str]] = []
    leaders: list[tuple[float, int]] = []
    plans: list[tuple[float, int, int]] = []
    requests = 0
    peers: dict[int, tuple[float, float]] = {}
    peer_d, obstacle_d, sp_peer_d, sp_obstacle_d = [], [], [], []
    interventions0 = outputs[0].diagnostics.safety_interventions if outputs else 0
    for inp, out in zip(inputs, outputs, strict=True):
        t, d = inp.t_s, out.diagnostics
        if not phases or phases[-1][1] != d.phase.value:
            phases.append((t, d.phase.value))
        if not leaders or leaders[-1][1] != d.leader_id:
            leaders.append((t, d.leader_id))
        key = (d.plan_epoch, d.plan_proposer)
        if d.plan_epoch and (not plans or plans[-1][1:] != key):
            plans.append((t, *key))
        requests += out.plan_request is not None
        for msg in inp.messages:
            if isinstance(msg, StateMsg) and msg.sender_id != vehicle_id:
                peers[msg.sender_id] = (msg.pos_ned_m[0], msg.pos_ned_m[1])
        own = (float(inp.own.pos_ned_m[0]), float(inp.own.pos_ned_m[1]))
        sp = (float(out.setpoint.pos_ned_m[0]), float(out.setpoint.pos_ned_m[1]))
        for p in peers.values():
            peer_d.append(math.dist(own, p))
            sp_peer_d.append(math.dist(sp, p))
        for tr in d.tracks:
            obstacle_d.append(math.dist(own, tr.pos_ne_m) - tr.radius_m)
            sp_obstacle_d.append(math.dist(sp, tr.pos_ne_m) - tr.radius_m)
    interventions = outputs[-1].diagnostics.safety_interventions - interventions0 if outputs else 0
    return RunSummary(
        phases=phases,
        leaders=leaders,
        plans=plans,
        plan_requests=requests,
        min_peer_distance_m=_min(peer_d),
        min_obstacle_clearance_m=_min(obstacle_d),
        min_setpoint_peer_distance_m=_min(sp_peer_d),
        min_setpoint_obstacle_clearance_m=_min(sp_obstacle_d),
        safety_interventions=interventions,
    )
