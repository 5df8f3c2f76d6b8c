"""Control-loop timing of the full stack: setpoint intervals, peer state age and CPU per agent.

Runs the whole stack (mock PX4 autopilot, world, one ``flightsw agent`` process per drone,
MAVSDK offboard, Zenoh on loopback, the GA planner in its own process) on free ports for
``demo_v3`` (3 drones) and ``bench_v8``: ``paper_v8``'s two-layer V of 8 on a 130 m route
with the obstacle starting 80 m out, so the threat comes about 16 s after the start and the
mission takes about 70 s instead of 170 s (same drones, obstacle, speeds and method).

From each agent's flight log (the ``stopped`` event: the loop's own statistics) it reports
per agent and over all agents: the interval between offboard setpoints (p50 / p99 / max),
overall and while an avoidance plan was being made or flown; the age of each peer state
when the loop used it (Zenoh transport plus waiting for the next tick); the agent's CPU.
While the stack flies it samples ``/proc``: the CPU of every process of the stack (each
agent, its planner process, the mock autopilot, the world) and of the whole machine, so the
share taken by anything else on the machine is known. Before the runs it measures the bare
Zenoh transport between two processes with ``tools/bench_peer_bus.py``.

    .venv/bin/python -m tools.bench_stack [--scenarios demo_v3 bench_v8] [--json FILE]
                                          [--no-peer-bus] [--out DIR] [--set KEY=VALUE]
                                          [--variant KEY=VALUE [KEY=VALUE ...]] [--rounds N]

``--variant`` (repeatable) flies each scenario once per variant, its assignments on top of
``--set``, and ``--rounds`` repeats the lot in turn, so that variants are compared side by
side under the same machine load: e.g. ``--scenarios bench_v8 --variant method.proposers=8
--variant method.proposers=3 --rounds 2``.

The aim is setpoint interval p99 <= 60 ms and max <= 150 ms at 20 Hz (PX4 leaves offboard
after COM_OF_LOSS_T, 1 s by default; the mock autopilot does the same).
"""

from __future__ import annotations

import argparse
import contextlib
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import msgspec
import numpy as np

from flightsw.core.config import Scenario
from flightsw.flightlog import read_flight_log
from flightsw.log_files import agent_logs
from flightsw.overrides import add_set_argument, apply_overrides
from flightsw.scenario_file import load_scenario
from sitl.launcher import Stack, StackOptions
from sitl.progress import Progress
from tools.benchlib import ROOT, write_report

CLK_TCK = os.sysconf("SC_CLK_TCK")
AIM_P99_MS = 60.0
AIM_MAX_MS = 150.0


# --------------------------------------------------------------------------- scenarios
def bench_v8() -> Scenario:
    """``paper_v8`` with a 130 m route and the obstacle 80 m out (instead of 332 m / 125 m)."""
    base = load_scenario(ROOT / "configs" / "scenarios" / "paper_v8.toml")
    mission = msgspec.structs.replace(base.mission, goal_ne_m=[0.0, 130.0])
    obstacle = msgspec.structs.replace(base.obstacles[0], start_ne_m=[-1.5, 80.0])
    return msgspec.structs.replace(base, mission=mission, obstacles=[obstacle], name="bench_v8")


def bench_v12() -> Scenario:
    """``bench_v8``'s route and obstacle with twelve drones in the two-layer V."""
    base = bench_v8()
    swarm = msgspec.structs.replace(base.swarm, size=12)
    return msgspec.structs.replace(base, swarm=swarm, name="bench_v12")


SCENARIOS = {
    "demo_v3": lambda: load_scenario(ROOT / "configs" / "scenarios" / "demo_v3.toml"),
    "bench_v8": bench_v8,
    "bench_v12": bench_v12,
    "paper_v8": lambda: load_scenario(ROOT / "configs" / "scenarios" / "paper_v8.toml"),
}


# --------------------------------------------------------------------------- ports
def stack_options(scenario: Scenario, out: Path) -> StackOptions:
    return StackOptions.on_free_ports(scenario, out)


# --------------------------------------------------------------------------- /proc sampling
def _proc_cpu_s(pid: int) -> float | None:
    """utime + stime of ``pid`` (s), None once it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return None
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def _proc_nice(pid: int) -> int | None:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return int(f.read().rsplit(")", 1)[1].split()[16])
    except OSError:
        return None


def _children(pid: int) -> list[int]:
    kids: list[int] = []
    with contextlib.suppress(OSError):
        for task in os.listdir(f"/proc/{pid}/task"):
            with open(f"/proc/{pid}/task/{task}/children") as f:
                kids += [int(x) for x in f.read().split()]
    return kids


def _machine_busy_s() -> tuple[float, float]:
    """(busy, total) CPU seconds of the whole machine since boot, from /proc/stat."""
    with open("/proc/stat") as f:
        ticks = [int(x) for x in f.readline().split()[1:]]
    idle = ticks[3] + ticks[4]  # idle + iowait
    total = sum(ticks[:8])  # guest time is already in user
    return (total - idle) / CLK_TCK, total / CLK_TCK


@dataclass(eq=False)  # a Thread must stay hashable
class CpuMonitor(threading.Thread):
    """Samples the CPU of the stack's processes (and their children) and of the machine.

    Each process is followed by pid from the first to the last sample that saw it; an
    agent's children (its planner process and multiprocessing's helper) count as
    ``agentN/planner``.
    """

    stack: Stack
    period_s: float = 0.5
    procs: dict[int, tuple[str, float, float, float, float]] = field(default_factory=dict)
    """pid -> (label, first seen s, first cpu s, last seen s, last cpu s)"""
    nice: dict[str, int] = field(default_factory=dict)
    """label -> the highest niceness seen (the planner process lowers its own priority)"""
    machine: list[tuple[float, float]] = field(default_factory=list)
    loadavg: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        super().__init__(daemon=True)
        self.stop = threading.Event()

    def _sample(self) -> None:
        now = time.monotonic()
        for name, proc in list(self.stack.procs.items()):
            pids = [(name, proc.popen.pid)]
            if name.startswith("agent"):
                pids += [(f"{name}/planner", c) for c in _children(proc.popen.pid)]
            for label, pid in pids:
                cpu = _proc_cpu_s(pid)
                if cpu is None:
                    continue
                nice = _proc_nice(pid)
                if nice is not None:
                    self.nice[label] = max(nice, self.nice.get(label, nice))
                first = self.procs.get(pid, (label, now, cpu, now, cpu))
                self.procs[pid] = (label, first[1], first[2], now, cpu)
        busy, _ = _machine_busy_s()
        self.machine.append((now, busy))
        with open("/proc/loadavg") as f:
            self.loadavg.append(float(f.read().split()[0]))

    def run(self) -> None:
        while not self.stop.is_set():
            self._sample()
            self.stop.wait(self.period_s)

    def percent(self) -> dict[str, float]:
        """Mean CPU (% of one core) of each process over the time it was seen (children
        of one agent summed)."""
        out: dict[str, float] = {}
        for label, t0, c0, t1, c1 in self.procs.values():
            if t1 - t0 > 1.0:
                out[label] = out.get(label, 0.0) + 100.0 * (c1 - c0) / (t1 - t0)
        return out

    def machine_percent(self) -> float:
        """Mean busy CPU of the whole machine (% of one core, so 200 % = two cores)."""
        if len(self.machine) < 2:
            return float("nan")
        (t0, b0), (t1, b1) = self.machine[0], self.machine[-1]
        return 100.0 * (b1 - b0) / (t1 - t0)


# --------------------------------------------------------------------------- one run
LOOP_KEYS = (
    "setpoint_interval_p50_ms",
    "setpoint_interval_p99_ms",
    "setpoint_interval_max_ms",
    "setpoint_interval_planning_p50_ms",
    "setpoint_interval_planning_p99_ms",
    "setpoint_interval_planning_max_ms",
    "peer_state_age_p50_ms",
    "peer_state_age_p99_ms",
    "step_p50_ms",
    "step_p99_ms",
    "step_max_ms",
    "cpu_percent",
    "cpu_percent_proc",
    "planner_cpu_percent",
    "plans",
    "late_ticks",
    "setpoints",
)


def agent_rows(out: Path) -> list[dict]:
    """Per agent: the loop statistics of its ``stopped`` event, plus what else the log says."""
    rows = []
    for path in sorted(agent_logs(out / "agents")):
        flight = read_flight_log(path)
        stopped = [e for e in flight.events if e.kind == "stopped"]
        planner = [e for e in flight.events if e.kind == "planner"]
        row: dict = {"vehicle": flight.header.vehicle_id, "log": str(path.relative_to(out))}
        if stopped:
            row |= {k: v for k, v in stopped[-1].fields.items() if isinstance(v, int | float)}
        if planner:
            row["plan_latency_ms"] = list(planner[-1].fields.get("plan_latency_ms", []))
            row["plans"] = len(row["plan_latency_ms"])
        # The log time of a tick is taken just after its setpoint went out: the worst gaps
        # between ticks, with the mission time and phase, say when the loop stalled.
        times = np.asarray(flight.tick_log_time_ns, dtype=float) / 1e9
        if len(times) > 1:
            gaps_ms = np.diff(times) * 1000.0
            worst = np.argsort(gaps_ms)[::-1][:5]
            row["worst_tick_gaps"] = [
                {"t_s": flight.ticks[k + 1][0].t_s, "gap_ms": float(gaps_ms[k]),
                 "phase": flight.ticks[k + 1][1].diagnostics.phase.value}
                for k in worst
            ]  # fmt: skip
        rows.append(row)
    return sorted(rows, key=lambda r: r["vehicle"])


def aggregate(rows: list[dict]) -> dict:
    """Over all agents: the worst p99 and max, the median of the p50s, the mean CPU, the
    total of the counts."""
    agg: dict = {}
    for key in LOOP_KEYS:
        values = [r[key] for r in rows if key in r]
        if not values:
            continue
        if key.endswith("_p50_ms"):
            agg[key] = float(np.median(values))
        elif "cpu_percent" in key:
            agg[key] = float(np.mean(values))
        elif key in ("late_ticks", "setpoints", "plans"):
            agg[key] = int(sum(values))
        else:
            agg[key] = float(max(values))  # p99 / max: the worst agent
    agg["agents_with_planning_setpoints"] = sum(
        "setpoint_interval_planning_p50_ms" in r for r in rows
    )
    return agg


MISSION_KEYS = (
    "completed",
    "mission_time_s",
    "collisions",
    "min_separation_m",
    "min_obstacle_clearance_m",
    "separation_violations",
    "plan_epochs",
    "plan_latency_ms",
    "threat_s",
    "highest_disturbance_s",
)


def run_one(name: str, scenario: Scenario, out: Path, variant: str = "") -> dict:
    if out.exists():
        shutil.rmtree(out)
    options = stack_options(scenario, out)
    stack = Stack(options)
    monitor = CpuMonitor(stack)
    t0 = time.monotonic()
    with Progress(f"{name} ({scenario.swarm.size} drones)", stack.n) as progress:
        monitor.start()
        try:
            result = stack.run(progress)
        finally:
            monitor.stop.set()
            monitor.join(5.0)
    wall_s = time.monotonic() - t0
    rows = agent_rows(out)
    cpu = monitor.percent()
    for row in rows:
        row["cpu_percent_proc"] = cpu.get(f"agent{row['vehicle']}", float("nan"))
        row["planner_cpu_percent"] = cpu.get(f"agent{row['vehicle']}/planner", float("nan"))
    ours = sum(cpu.values())
    machine = monitor.machine_percent()
    metrics = result.metrics or {}
    return {
        "scenario": name,
        "variant": variant,
        "drones": scenario.swarm.size,
        "ok": result.ok,
        "failure": result.failure,
        "wall_s": wall_s,
        "run_dir": str(out),
        "mission": {k: metrics.get(k) for k in MISSION_KEYS},
        "agents": rows,
        "aggregate": aggregate(rows),
        "cpu_percent": {
            "processes": cpu,
            "stack_total": ours,
            "machine": machine,
            "others_on_machine": machine - ours,
            "loadavg_1min_max": max(monitor.loadavg, default=float("nan")),
            "cores": os.cpu_count(),
            "niceness": monitor.nice,
        },
    }


# --------------------------------------------------------------------------- peer bus
PEER_BUS_LINE = re.compile(
    r"(put -> \w+).*?p50 ([\d.]+) ms\s+p99 ([\d.]+) ms\s+max ([\d.]+) ms"
)  # fmt: skip


def peer_bus_latency(seconds: float) -> dict:
    """Bare Zenoh transport between two processes (``tools/bench_peer_bus.py``)."""
    cmd = [sys.executable, "-m", "tools.bench_peer_bus", "--seconds", str(seconds),
           "--burst", "2000"]  # fmt: skip
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=seconds + 90, cwd=ROOT)
    out: dict = {"seconds": seconds, "returncode": proc.returncode}
    for m in PEER_BUS_LINE.finditer(proc.stdout):
        key = "callback" if m.group(1).endswith("callback") else "drain_1ms_poll"
        out[key] = {"p50_ms": float(m.group(2)), "p99_ms": float(m.group(3)),
                    "max_ms": float(m.group(4))}  # fmt: skip
    if proc.returncode != 0 or "callback" not in out:
        out["error"] = (proc.stderr or proc.stdout)[-2000:]
    return out


# --------------------------------------------------------------------------- report
def _f(x: object, fmt: str = "{:.1f}") -> str:
    return fmt.format(x) if isinstance(x, int | float) and np.isfinite(x) else "-"


def print_run(run: dict) -> None:
    m = run["mission"]
    variant = f" [{run['variant']}]" if run.get("variant") else ""
    print(f"\n{run['scenario']}{variant} ({run['drones']} drones): ok={run['ok']} "
          f"completed={m['completed']} mission {_f(m['mission_time_s'])} s, "
          f"collisions {m['collisions']}, min separation {_f(m['min_separation_m'], '{:.2f}')} m, "
          f"wall {run['wall_s']:.0f} s"
          + (f"  FAILURE: {run['failure']}" if run["failure"] else ""))  # fmt: skip
    head = (f"{'agent':>6} | {'setpoint interval ms':^20} | {'while planning ms':^20} | "
            f"{'peer age ms':^11} | {'step ms':^11} | {'CPU %':^13} | plans | late")  # fmt: skip
    sub = (f"{'':>6} | {'p50':>6}{'p99':>7}{'max':>7} | {'p50':>6}{'p99':>7}{'max':>7} | "
           f"{'p50':>5}{'p99':>6} | {'p50':>5}{'p99':>6} | {'agent':>6}{'plan':>7} |"
           "       |")  # fmt: skip
    print(head)
    print(sub)
    for r in [*run["agents"], {"vehicle": "all", **run["aggregate"]}]:
        print(
            f"{r['vehicle']:>6} | {_f(r.get('setpoint_interval_p50_ms')):>6}"
            f"{_f(r.get('setpoint_interval_p99_ms')):>7}"
            f"{_f(r.get('setpoint_interval_max_ms')):>7} | "
            f"{_f(r.get('setpoint_interval_planning_p50_ms')):>6}"
            f"{_f(r.get('setpoint_interval_planning_p99_ms')):>7}"
            f"{_f(r.get('setpoint_interval_planning_max_ms')):>7} | "
            f"{_f(r.get('peer_state_age_p50_ms')):>5}{_f(r.get('peer_state_age_p99_ms')):>6} | "
            f"{_f(r.get('step_p50_ms'), '{:.2f}'):>5}{_f(r.get('step_p99_ms'), '{:.2f}'):>6} | "
            f"{_f(r.get('cpu_percent_proc')):>6}{_f(r.get('planner_cpu_percent')):>7} | "
            f"{r.get('plans', '-'):>5} | {r.get('late_ticks', '-')}"
        )
    c = run["cpu_percent"]
    procs = c["processes"]
    print(f"CPU (% of one core, {c['cores']} cores): stack {c['stack_total']:.0f} "
          f"(mock {_f(procs.get('mock'), '{:.0f}')}, world {_f(procs.get('world'), '{:.0f}')}), "
          f"machine {c['machine']:.0f}, anything else {c['others_on_machine']:.0f}; "
          f"load average (1 min) up to {c['loadavg_1min_max']:.1f}")  # fmt: skip
    a = run["aggregate"]
    verdict = []
    for label, key_p99, key_max in (
        ("overall", "setpoint_interval_p99_ms", "setpoint_interval_max_ms"),
        ("planning", "setpoint_interval_planning_p99_ms", "setpoint_interval_planning_max_ms"),
    ):
        if key_p99 in a:
            good = a[key_p99] <= AIM_P99_MS and a[key_max] <= AIM_MAX_MS
            verdict.append(f"{label} {'meets' if good else 'MISSES'} the aim")
    if a["agents_with_planning_setpoints"] == 0:
        verdict.append("NO agent planned (no setpoint_interval_planning_*)")
    worst = sorted((g["gap_ms"], g["t_s"], g["phase"], r["vehicle"]) for r in run["agents"]
                   for g in r.get("worst_tick_gaps", []))[::-1][:5]  # fmt: skip
    gaps = [f"{gap:.0f} ms (agent {v}, t={t:.1f} s, {phase})" for gap, t, phase, v in worst]
    print("worst gaps between ticks: " + ", ".join(gaps))
    print(f"aim p99 <= {AIM_P99_MS:.0f} ms, max <= {AIM_MAX_MS:.0f} ms: {'; '.join(verdict)}")


def print_worst_gaps(runs: list[dict]) -> None:
    """One line per flight: its worst setpoint interval, overall and while planning."""
    print("\nworst setpoint interval per flight (ms):")
    for r in runs:
        a = r["aggregate"]
        print(f"  {r['scenario']:>9} {r.get('variant') or 'as shipped':>22}: "
              f"max {_f(a.get('setpoint_interval_max_ms'))}, p99 "
              f"{_f(a.get('setpoint_interval_p99_ms'))}; while planning max "
              f"{_f(a.get('setpoint_interval_planning_max_ms'))}")  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scenarios", nargs="+", default=["demo_v3", "bench_v8"],
                        choices=sorted(SCENARIOS))  # fmt: skip
    parser.add_argument("--out", type=Path, default=ROOT / "runs" / "bench_stack")
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "bench_stack.json")
    parser.add_argument("--no-peer-bus", action="store_true", help="skip bench_peer_bus.py")
    parser.add_argument("--peer-bus-seconds", type=float, default=10.0)
    add_set_argument(parser)
    parser.add_argument("--variant", action="append", nargs="+", default=[], metavar="KEY=VALUE",
                        help="fly each scenario once per variant, these assignments on top of "
                        "--set (repeatable)")  # fmt: skip
    parser.add_argument("--rounds", type=int, default=1, help="repeat the variants in turn")
    args = parser.parse_args(argv)

    report: dict = {"aim": {"setpoint_interval_p99_ms": AIM_P99_MS,
                            "setpoint_interval_max_ms": AIM_MAX_MS}}  # fmt: skip
    if not args.no_peer_bus:
        bus = peer_bus_latency(args.peer_bus_seconds)
        report["peer_bus_transport"] = bus
        if "callback" in bus:
            cb, dr = bus["callback"], bus.get("drain_1ms_poll", {})
            print(f"Zenoh transport, two idle processes, 10 Hz: put -> callback "
                  f"p50 {cb['p50_ms']:.2f} / p99 {cb['p99_ms']:.2f} / max {cb['max_ms']:.2f} ms; "
                  f"put -> drain (1 ms poll) p50 {_f(dr.get('p50_ms'), '{:.2f}')} / "
                  f"p99 {_f(dr.get('p99_ms'), '{:.2f}')} ms")  # fmt: skip
        else:
            print(f"bench_peer_bus.py failed: {bus.get('error', '')[-300:]}")
    runs = []
    variants: list[list[str]] = args.variant or [[]]
    for round_ in range(args.rounds):
        for name in args.scenarios:
            for i, variant in enumerate(variants):
                scenario = apply_overrides(SCENARIOS[name](), [*args.overrides, *variant])
                out = args.out / name
                if len(variants) > 1 or args.rounds > 1:
                    out = out / f"round{round_ + 1}-variant{i + 1}"
                runs.append(run_one(name, scenario, out, " ".join(variant)))
                print_run(runs[-1])
    if len(runs) > 1:
        print_worst_gaps(runs)
    report["runs"] = runs
    write_report(args.json, report)
    return 0 if all(r["ok"] for r in runs) else 1


if __name__ == "__main__":
    sys.exit(main())
