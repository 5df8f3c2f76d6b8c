"""Load on the Zenoh peer bus: N agents' worth of peer traffic, real sessions on loopback.

For each swarm size N (default 5, 10, 20 and 50) it starts N processes, one per vehicle,
each with its own Zenoh session in the loopback peer mesh and a :class:`ZenohPeerBus`, as
``flightsw agent`` has. Each runs a 20 Hz loop that publishes what an agent publishes in the
busiest phase, while the swarm flies an avoidance plan with the obstacle in every sensor's
range: its state at 10 Hz, a detection at 10 Hz, and its copy of the adopted plan (N
vehicles × 12 waypoints) every 0.25 s; and it drains its inbox every tick, as the control
loop does. The decision code does not run here (at N = 50 the traffic alone fills both
cores of this machine); ``tools/bench_stack.py`` measures the control loop with it.

Per size it reports the age of a peer state when the loop took it (p50 / p99 / max: Zenoh
transport, the callback and waiting for the next tick), the states lost (of the (N−1) × 10
per second each vehicle should hear), the messages each vehicle took per second, the bus's
own drops, the loop's lateness against its 20 Hz schedule, and each process's CPU (of one
core) and peak memory.

    .venv/bin/python -m tools.bench_bus_load [--sizes 5,10,20,50] [--seconds 20]
        [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from tools.benchlib import ROOT, write_report

SWARM = "load"
TICK_S = 0.05
STATE_EVERY = 2
"""Ticks between states (10 Hz) and between detections."""
PLAN_PERIOD_S = 0.25
"""Between plan copies: the agent's rebroadcast period."""
WAYPOINTS = 12


def _plan(vehicle_id: int, n: int, t_s: float):
    from flightsw.core.messages import PlanMsg

    rows = tuple(
        tuple((float(i), 4.0 * k) for k in range(WAYPOINTS)) for i in range(1, n + 1)
    )  # fmt: skip
    return PlanMsg(
        sender_id=vehicle_id, proposer_id=1, epoch=1, score=100.0, t0_s=t_s, step_s=2.1,
        vehicle_ids=tuple(range(1, n + 1)), waypoints_ne_m=rows, obstacle_ne_m=(0.0, 60.0),
        obstacle_vel_ne_m_s=(0.0, -1.0), obstacle_radius_m=3.0,
    )  # fmt: skip


def child(
    vehicle_id: int, n: int, base_port: int, start_unix_s: float, seconds: float, plan_every: int
) -> None:
    """One vehicle's traffic (a plan copy every ``plan_every`` ticks, 0: none); prints one
    JSON line of what it measured."""
    import zenoh

    from flightsw.core.messages import DetectionMsg, StateMsg
    from flightsw.peer_bus import ZenohPeerBus
    from flightsw.zenoh_config import session_config

    session = zenoh.open(session_config(vehicle_id, base_port, range(1, n + 1)))
    bus = ZenohPeerBus(session, SWARM, vehicle_id, n)
    deadline = time.time() + 60.0
    while len(bus.alive_peers()) < n - 1 and time.time() < deadline:
        time.sleep(0.05)
    joined = len(bus.alive_peers())
    # Each loop at its own phase, as independent agents' loops are (spread by id).
    phase_s = TICK_S * ((vehicle_id * 0.6180339887) % 1.0)
    time.sleep(max(0.0, start_unix_s + phase_s - time.time()))
    bus.drain()
    ages, late = [], []
    heard: dict[int, list[int]] = {}  # per sender, the ticks of its states heard (in pos[1])
    counts = {"state": 0, "detection": 0, "plan": 0}
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    t0, first_unix_s = time.monotonic(), time.time()
    ticks = int(seconds / TICK_S)
    for k in range(ticks):
        now = time.time()
        if k % STATE_EVERY == 0:
            bus.publish(StateMsg(
                sender_id=vehicle_id, t_s=now, pos_ned_m=(float(vehicle_id), 2.0 * k, -10.0),
                vel_ned_m_s=(0.0, 2.0, 0.0), phase="avoid", slot=vehicle_id - 1, ready=True,
            ))  # fmt: skip
            bus.publish(DetectionMsg(
                sender_id=vehicle_id, seq=k // STATE_EVERY + 1, t_s=now,
                observer_ne_m=(float(vehicle_id), 2.0 * k), observer_vel_ne_m_s=(0.0, 2.0),
                range_m=20.0, bearing_rad=1.5, left_edge_rad=1.4, right_edge_rad=1.6,
            ))  # fmt: skip
        if plan_every and k % plan_every == 0:
            bus.publish(_plan(vehicle_id, n, now))
        taken = time.time()
        for msg in bus.drain().messages:
            kind = type(msg).__name__.removesuffix("Msg").lower()
            counts[kind] += 1
            if kind == "state":
                ages.append(taken - msg.t_s)
                heard.setdefault(msg.sender_id, []).append(round(msg.pos_ned_m[1] / 2.0))
        wake = t0 + (k + 1) * TICK_S
        time.sleep(max(0.0, wake - time.monotonic()))
        late.append(time.monotonic() - wake)
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    wall = time.monotonic() - t0
    cpu_s = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
    print(json.dumps({
        "vehicle_id": vehicle_id, "joined": joined, "wall_s": wall, "counts": counts,
        "first_unix_s": first_unix_s, "last_unix_s": time.time(), "heard": heard,
        "state_age_ms": [1000.0 * a for a in ages], "late_ms": [1000.0 * x for x in late],
        "dropped": bus.dropped, "cpu_share": cpu_s / wall,
        "max_rss_mb": cpu1.ru_maxrss / 1024.0,
    }), flush=True)  # fmt: skip
    # Closing fifty sessions that all tear down their links at once can outlast zenoh's
    # close timeout; the measurement is out, and the kernel closes the sockets.
    os._exit(0)


def run_size(n: int, seconds: float, plan_every: int) -> dict:
    from sitl.free_ports import free_tcp_block

    base = free_tcp_block(n + 1)
    start = time.time() + 5.0 + 0.3 * n  # time for every session to open and meet the rest
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    procs = []
    for i in range(1, n + 1):
        spec = f"{i},{n},{base},{start},{seconds},{plan_every}"
        command = [sys.executable, "-m", "tools.bench_bus_load", "--child", spec]
        procs.append(
            subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.PIPE, text=True)
        )
    reports = []
    deadline = start + seconds + 60.0
    try:
        for p in procs:
            try:
                out, _ = p.communicate(timeout=max(1.0, deadline - time.time()))
            except subprocess.TimeoutExpired:
                continue  # overloaded: counted as not reporting
            lines = out.strip().splitlines()
            if p.returncode == 0 and lines:
                reports.append(json.loads(lines[-1]))
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
                p.wait()
    if not reports:
        return {"agents": n, "plans": bool(plan_every), "reported": 0}
    ages = np.concatenate([r["state_age_ms"] for r in reports])
    late = np.concatenate([r["late_ms"] for r in reports])
    lost, expected = _lost_states(reports)
    delivered = [sum(r["counts"].values()) / r["wall_s"] for r in reports]
    dropped: dict[str, int] = {}
    for r in reports:
        for reason, c in r["dropped"].items():
            dropped[reason] = dropped.get(reason, 0) + c
    cpu = [r["cpu_share"] for r in reports]
    rss = [r["max_rss_mb"] for r in reports]
    p50, p99, top = (float(x) for x in np.percentile(ages, [50, 99, 100]))
    return {
        "agents": n,
        "plans": bool(plan_every),
        "reported": len(reports),
        "joined_min": min(r["joined"] for r in reports),
        "state_age_p50_ms": p50,
        "state_age_p99_ms": p99,
        "state_age_max_ms": top,
        "states_expected": expected,
        "states_lost": lost,
        "states_lost_share": lost / expected,
        "messages_per_s_per_agent": float(np.mean(delivered)),
        "messages_per_s_total": float(np.sum(delivered)),
        "bus_dropped": dropped,
        "tick_late_p99_ms": float(np.percentile(late, 99)),
        "tick_late_max_ms": float(late.max()),
        "cpu_share_mean": float(np.mean(cpu)),
        "cpu_share_max": float(np.max(cpu)),
        "cpu_share_total": float(np.sum(cpu)),
        "rss_mb_mean": float(np.mean(rss)),
    }


def _lost_states(reports: list[dict], edge_s: float = 0.3) -> tuple[int, int]:
    """States not heard: for each receiver and sender, of the states sent while both were
    running (less ``edge_s`` at either end, for the transport), those not taken."""
    lost = expected = 0
    for rx in reports:
        for tx in reports:
            if tx is rx:
                continue
            heard = set(rx["heard"].get(str(tx["vehicle_id"]), []))
            for k in range(0, round(tx["wall_s"] / TICK_S), STATE_EVERY):
                sent = tx["first_unix_s"] + k * TICK_S
                if rx["first_unix_s"] + edge_s <= sent <= rx["last_unix_s"] - edge_s:
                    expected += 1
                    lost += k not in heard
    return lost, expected


def print_table(rows: list[dict], seconds: float) -> None:
    head = (f"{'agents':>6} {'plans':>5} {'ran':>4} {'age p50':>8} {'p99':>8} {'max ms':>8} "
            f"{'lost %':>7} {'msg/s each':>10} {'total':>7} {'dropped':>8} {'late p99':>9} "
            f"{'max ms':>7} {'CPU % each':>10} {'total':>6} {'RSS MB':>7}")  # fmt: skip
    print(head)
    print("-" * len(head))
    for r in rows:
        plans, ran = "yes" if r["plans"] else "no", f"{r['reported']}"
        if not r["reported"]:
            print(f"{r['agents']:>6} {plans:>5} {ran:>4}   none reported within a minute")
            continue
        print(
            f"{r['agents']:>6} {plans:>5} {ran:>4} {r['state_age_p50_ms']:>8.1f} "
            f"{r['state_age_p99_ms']:>8.1f} "
            f"{r['state_age_max_ms']:>8.1f} {100 * r['states_lost_share']:>7.2f} "
            f"{r['messages_per_s_per_agent']:>10.0f} {r['messages_per_s_total']:>7.0f} "
            f"{sum(r['bus_dropped'].values()):>8} {r['tick_late_p99_ms']:>9.1f} "
            f"{r['tick_late_max_ms']:>7.1f} {100 * r['cpu_share_mean']:>10.1f} "
            f"{100 * r['cpu_share_total']:>6.0f} {r['rss_mb_mean']:>7.0f}"
        )
    print(
        f"\n{seconds:g} s per size. Plans: every vehicle repeats the adopted plan every "
        f"{PLAN_PERIOD_S:g} s (no: states and detections only). Ran: processes that reported. "
        "Age: from the put to the loop's drain (20 Hz). Lost: states not heard of those each "
        "vehicle should hear. CPU % each: one process (of one core); total: all of them "
        f"({os.cpu_count()} cores here)."
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="5,10,20,50", help="swarm sizes, comma-separated")
    parser.add_argument(
        "--plan-sizes",
        default="5,10,20",
        help="sizes also run with plan copies (comma-separated; '' for none)",
    )
    parser.add_argument("--seconds", type=float, default=20.0, help="measured time per size")
    parser.add_argument("--json", type=Path, default=ROOT / "runs" / "bench_bus_load.json")
    parser.add_argument("--child", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child:
        vid, n, base, start, seconds, plan_every = args.child.split(",")
        child(int(vid), int(n), int(base), float(start), float(seconds), int(plan_every))
        return 0
    if not 1.0 <= args.seconds <= 600.0:
        parser.error(f"--seconds {args.seconds}: allowed 1..600")
    runs = [(int(x), 0) for x in args.sizes.split(",") if x]
    runs += [(int(x), round(PLAN_PERIOD_S / TICK_S)) for x in args.plan_sizes.split(",") if x]
    rows = []
    for n, plan_every in runs:
        if not 2 <= n <= 256:
            parser.error(f"swarm size {n}: allowed 2..256")
        t = time.monotonic()
        rows.append(run_size(n, args.seconds, plan_every))
        print(f"{n} agents, plans {bool(plan_every)}: {time.monotonic() - t:.0f} s wall",
              file=sys.stderr)  # fmt: skip
    print_table(rows, args.seconds)
    write_report(args.json, {"seconds": args.seconds, "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
