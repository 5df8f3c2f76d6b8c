"""CPU cost of one mock autopilot process holding 1, 8 and 16 vehicles.

For each fleet size the benchmark starts ``python -m flightsw mock-autopilot`` on free ports
(ground truth published on Zenoh unless ``--no-truth``), binds a sink socket on every
vehicle's offboard port so the telemetry is received and counted, arms every vehicle and
takes it off (so the vehicles hover at full telemetry rates), then measures the process's
CPU time from ``/proc/<pid>/stat`` over the measuring window.

    .venv/bin/python -m tools.bench_mock_autopilot [--seconds 10] [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mav

from sitl.free_ports import free_tcp_port, free_udp_block

ROOT = Path(__file__).resolve().parent.parent
CLK_TCK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """utime + stime of ``pid`` from /proc (fields 14 and 15, after the command name)."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK


def count_frames(data: bytes) -> int:
    """MAVLink frames in a datagram, by walking the headers."""
    i, n, count = 0, len(data), 0
    while i + 2 < n:
        if data[i] == 0xFD:
            i += 12 + data[i + 1] + (13 if data[i + 2] & 1 else 0)
        elif data[i] == 0xFE:
            i += 8 + data[i + 1]
        else:
            i += 1
            continue
        count += 1
    return count


class Sinks:
    """One UDP socket per vehicle port (plus the GCS port), drained by a thread."""

    def __init__(self, ports: list[int]) -> None:
        self.socks = []
        for p in ports:
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            s.bind(("127.0.0.1", p))
            s.settimeout(0.05)
            self.socks.append(s)
        self.frames = [0] * len(ports)
        self.last: list[list[bytes]] = [[] for _ in ports]
        self.vehicle_addr: list[tuple[str, int] | None] = [None] * len(ports)
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._drain, args=(i,), daemon=True) for i in range(len(ports))
        ]
        for t in self._threads:
            t.start()

    def _drain(self, i: int) -> None:
        s = self.socks[i]
        while not self._stop.is_set():
            try:
                data, addr = s.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                return
            self.vehicle_addr[i] = addr
            self.frames[i] += count_frames(data)
            self.last[i] = [*self.last[i][-9:], data]

    def altitude_m(self, i: int) -> float | None:
        """Relative altitude in the latest GLOBAL_POSITION_INT received from vehicle ``i``."""
        parser = mav.MAVLink(None)
        alt = None
        for data in self.last[i]:
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() == "GLOBAL_POSITION_INT":
                    alt = msg.relative_alt / 1000.0
        return alt

    def send(self, i: int, data: bytes) -> None:
        addr = self.vehicle_addr[i]
        if addr is not None:
            self.socks[i].sendto(data, addr)

    def close(self) -> None:
        self._stop.set()
        for t in self._threads:
            t.join(1.0)
        for s in self.socks:
            s.close()


def run_one(n: int, seconds: float, truth: bool) -> dict:
    base = free_udp_block(n + 1)
    gcs = base + n
    sinks = Sinks([base + i for i in range(n)] + [gcs])
    args = ["--count", str(n), "--base-port", str(base), "--gcs-port", str(gcs),
            "--local-base-port", "0"]  # fmt: skip
    args += ["--gps-fix-delay", "0.5"]
    args += ["--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}"] if truth else ["--no-truth"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "flightsw", "--log-level", "WARNING", "mock-autopilot", *args],
        cwd=ROOT,
    )
    try:
        gcs_mav = mav.MAVLink(None, srcSystem=255, srcComponent=190)
        deadline = time.monotonic() + 15
        while any(a is None for a in sinks.vehicle_addr[:n]) and time.monotonic() < deadline:
            time.sleep(0.05)
        time.sleep(1.0)  # past the GPS fix delay
        for i in range(n):
            for cmd, p1 in ((mav.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), (mav.MAV_CMD_NAV_TAKEOFF, 0)):
                p7 = float("nan") if cmd == mav.MAV_CMD_NAV_TAKEOFF else 0.0
                msg = gcs_mav.command_long_encode(i + 1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, p7)
                sinks.send(i, msg.pack(gcs_mav))
        time.sleep(3.0)  # climbing to the takeoff altitude and settling into hover
        frames0 = sum(sinks.frames[:n])
        cpu0, wall0 = cpu_seconds(proc.pid), time.monotonic()
        time.sleep(seconds)
        cpu1, wall1 = cpu_seconds(proc.pid), time.monotonic()
        frames1 = sum(sinks.frames[:n])
        airborne = sum((sinks.altitude_m(i) or 0.0) > 1.0 for i in range(n))
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            rc = proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
        sinks.close()
    wall = wall1 - wall0
    msgs = (frames1 - frames0) / wall
    return {
        "vehicles": n,
        "seconds": round(wall, 2),
        "cpu_percent_one_core": round(100.0 * (cpu1 - cpu0) / wall, 1),
        "telemetry_msgs_per_s": round(msgs, 1),
        "telemetry_msgs_per_s_per_vehicle": round(msgs / n, 1),
        "airborne": airborne,
        "truth": truth,
        "exit_code": rc,
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="measuring window per size")
    ap.add_argument("--sizes", default="1,8,16", help="fleet sizes, comma separated")
    ap.add_argument("--no-truth", action="store_true", help="do not publish truth on Zenoh")
    ap.add_argument("--json", type=Path, help="write the results here")
    args = ap.parse_args()
    results = [run_one(int(n), args.seconds, not args.no_truth) for n in args.sizes.split(",") if n]
    print(
        f"{'vehicles':>8} {'airborne':>8} {'CPU % of 1 core':>16} {'msgs/s':>9} "
        f"{'msgs/s/veh':>11} {'exit':>5}"
    )
    for r in results:
        print(
            f"{r['vehicles']:>8} {r['airborne']:>8} {r['cpu_percent_one_core']:>16.1f} "
            f"{r['telemetry_msgs_per_s']:>9.0f} {r['telemetry_msgs_per_s_per_vehicle']:>11.0f} "
            f"{r['exit_code']:>5}"
        )
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        report = {
            "benchmark": "mock_autopilot_cpu",
            "python": platform.python_version(),
            "machine": platform.machine(),
            "cpus": os.cpu_count(),
            "results": results,
        }
        args.json.write_text(json.dumps(report, indent=2) + "\n")
    return 0 if all(r["exit_code"] == 0 for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
