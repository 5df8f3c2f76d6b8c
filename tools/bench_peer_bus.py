"""Latency and cost of the Zenoh peer bus between two processes on loopback.

A child process is vehicle 2, publishing its state (stamped with the wall clock) at 10 Hz,
then a burst; this process is vehicle 1 and measures, per message, the time from the put to
the subscriber callback (zenoh alone) and to the control loop's drain (polled every 1 ms),
and the CPU time each message costs the sender (encode + put) and the receiver (callback:
decode, checks, queue).

    .venv/bin/python -m tools.bench_peer_bus [--seconds 20] [--burst 20000]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import textwrap
import threading
import time
from pathlib import Path

import numpy as np
import zenoh

from flightsw.keys import state_key
from flightsw.peer_bus import ZenohPeerBus
from flightsw.wire import decode_peer
from flightsw.zenoh_config import Participants, session_config
from sitl.free_ports import free_tcp_block

ROOT = Path(__file__).resolve().parents[1]
SWARM = "bench"

SENDER = textwrap.dedent(
    """
    import sys, time, zenoh
    from flightsw.core.messages import StateMsg
    from flightsw.peer_bus import ZenohPeerBus
    from flightsw.zenoh_config import Participants, session_config
    base, seconds, burst = int(sys.argv[1]), float(sys.argv[2]), int(sys.argv[3])
    session = zenoh.open(session_config(2, base, Participants(2).all))
    bus = ZenohPeerBus(session, "bench", 2, 2)
    while 1 not in bus.alive_peers():
        time.sleep(0.01)
    time.sleep(0.5)
    def state(seq):
        return StateMsg(sender_id=2, t_s=time.time(), pos_ned_m=(1.0, 2.0, -10.0),
                        vel_ned_m_s=(2.0, 0.1, 0.0), phase="cruise", slot=seq % 3, ready=True)
    next_t = time.monotonic()
    for k in range(int(seconds * 10)):
        bus.publish(state(k))
        next_t += 0.1
        time.sleep(max(0.0, next_t - time.monotonic()))
    time.sleep(0.5)
    c0 = time.process_time()
    for k in range(burst):
        bus.publish(state(k))
    cpu = time.process_time() - c0
    print(f"sender: {cpu / burst * 1e6:.1f} us CPU per state (encode + put)", flush=True)
    time.sleep(2.0)
    bus.close()
    session.close()
    """
)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--burst", type=int, default=20_000)
    args = parser.parse_args()
    base = free_tcp_block(len(Participants(2).all))
    session = zenoh.open(session_config(1, base, Participants(2).all))
    bus = ZenohPeerBus(session, SWARM, 1, 2)
    callback_lat: list[float] = []
    lock = threading.Lock()

    def on_raw(sample) -> None:
        t = time.time()
        msg = decode_peer(sample.payload.to_bytes())
        with lock:
            callback_lat.append(t - msg.t_s)

    raw = session.declare_subscriber(state_key(SWARM, 2), on_raw)
    child = subprocess.Popen(
        [sys.executable, "-c", SENDER, str(base), str(args.seconds), str(args.burst)],
        cwd=ROOT,
        env=dict(os.environ, PYTHONPATH=str(ROOT)),
    )
    drain_lat: list[float] = []
    end = time.monotonic() + args.seconds + 20.0
    while time.monotonic() < end and len(drain_lat) < int(args.seconds * 10):
        for msg in bus.drain().messages:
            drain_lat.append(time.time() - msg.t_s)
        time.sleep(0.001)  # the polling period of this measurement
    with lock:
        periodic = np.array(callback_lat[: len(drain_lat)]) * 1000.0
    drains = np.array(drain_lat) * 1000.0
    print(f"{len(drains)} states at 10 Hz between two processes:")
    for name, x in (("put -> callback", periodic), ("put -> drain (1 ms poll)", drains)):
        p50, p99, top = np.percentile(x, [50, 99, 100])
        print(f"  {name:26s} p50 {p50:.2f} ms  p99 {p99:.2f} ms  max {top:.2f} ms")

    # The burst: receiver CPU per message, with the raw subscriber out of the way.
    raw.undeclare()
    c0 = time.process_time()
    got = 0
    quiet_since = time.monotonic()
    while time.monotonic() - quiet_since < 1.5:
        n = len(bus.drain().messages)
        got += n
        if n:
            quiet_since = time.monotonic()
        time.sleep(0.005)
    cpu = time.process_time() - c0
    child.wait(30)
    print(
        f"receiver: {got} of {args.burst} burst states, "
        f"{cpu / max(got, 1) * 1e6:.1f} us CPU per state (decode, key checks, queue, drain)"
        f"; dropped {bus.dropped}"
    )
    bus.close()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
