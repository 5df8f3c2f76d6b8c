"""Registration benchmark: time of the re-formation registration, and TPS-RPM recovery rate.

    python -m tools.bench_registration [--json FILE] [--quick]

Scenes: the formation's slots (a two-layer V for 8 drones, a square grid for 64 and more,
5 m spacing), deformed by a small random affine map, a smooth warp (0.5 m) and noise (0.3 m),
then shuffled (tests/unit/registration_helpers.py). Timed: λ = 0 (``assign_slots``, the
optimal assignment) and λ = 1 (``tps_rpm``). TPS-RPM costs one (K + 3)² solve and a Sinkhorn
loop per annealing step, so for the largest swarm the schedule is compressed: the same start
and end temperatures reached in at most ``--tps-cap-1024`` steps (a faster cooling rate).
Wall-clock p50 and p99 over the repeats, one process, one thread of Python.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import time
from pathlib import Path

import numpy as np

from flightsw.core.assignment import assign_slots
from flightsw.core.formation import grid_slots_fr_m, v2_slots_fr_m, v_slots_fr_m
from flightsw.core.tps import TpsRpmParams, tps_rpm
from tests.unit.registration_helpers import deformed_formation, recovery_rate
from tools.benchlib import ROOT

SPACING_M = 5.0


def model_for(n: int) -> tuple[str, np.ndarray]:
    name, slots = ("v2", v2_slots_fr_m(n, SPACING_M)) if n <= 8 else ("grid", None)
    if slots is None:
        slots = grid_slots_fr_m(n, SPACING_M)
    return name, slots - slots.mean(axis=0)


def percentiles_ms(samples_s: list[float]) -> dict:
    a = np.asarray(samples_s) * 1e3
    return {
        "p50_ms": float(np.percentile(a, 50)),
        "p99_ms": float(np.percentile(a, 99)),
        "repeats": len(a),
    }


def time_calls(fn, scenes, repeats: int) -> list[float]:
    out = []
    for r in range(repeats):
        x, v = scenes[r % len(scenes)]
        t0 = time.perf_counter()
        fn(x, v)
        out.append(time.perf_counter() - t0)
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("--json", default=str(ROOT / "runs" / "bench_registration.json"))
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument("--tps-cap-1024", type=int, default=30, help="annealing steps for 1024")
    args = ap.parse_args(argv)

    sizes = [8, 64, 256, 1024]
    rep_lsa = {8: 1000, 64: 300, 256: 50, 1024: 10}
    rep_tps = {8: 200, 64: 30, 256: 5, 1024: 3}
    if args.quick:
        rep_lsa = {k: max(3, v // 10) for k, v in rep_lsa.items()}
        rep_tps = {k: max(2, v // 5) for k, v in rep_tps.items()}

    rows = []
    for n in sizes:
        name, slots = model_for(n)
        scenes = [
            (deformed_formation(slots, np.random.default_rng(s))[0], slots) for s in range(10)
        ]
        assign_slots(*scenes[0])  # warm-up
        lsa = time_calls(lambda x, v: assign_slots(x, v), scenes, rep_lsa[n])
        rows.append({"n": n, "formation": name, "lam": 0.0, **percentiles_ms(lsa)})

        params = TpsRpmParams(lam=1.0)
        note = ""
        probe = tps_rpm(*scenes[0], params)
        steps = probe.iterations
        if n >= 1024 and steps > args.tps_cap_1024:
            t0, t1 = probe.temperatures_m2[0], probe.temperatures_m2[-1]
            rate = (t1 / t0) ** (1.0 / (args.tps_cap_1024 - 1))
            params = TpsRpmParams(lam=1.0, rate=rate, t_final_m2=t1 * 1.0000001)
            steps = tps_rpm(*scenes[0], params).iterations
            note = f"schedule compressed: rate {rate:.3f} instead of 0.9"
        tps = time_calls(lambda x, v, p=params: tps_rpm(x, v, p), scenes, rep_tps[n])
        rows.append(
            {
                "n": n,
                "formation": name,
                "lam": 1.0,
                "iterations": steps,
                "note": note,
                **percentiles_ms(tps),
            }
        )

    recovery = {}
    for label, slots in (
        ("v8", v_slots_fr_m(8, SPACING_M)),
        ("v2_8", v2_slots_fr_m(8, SPACING_M)),
    ):
        slots = slots - slots.mean(axis=0)
        cases = 20 if args.quick else 100
        for key, deform in (
            ("small_affine", {}),
            ("strong_warp_1.5m", {"warp_m": 1.5}),
            ("rotation_0.8rad", {"rotation_rad": 0.8}),
        ):
            recovery[f"{label}/{key}"] = {
                "tps_rpm_lam1": recovery_rate(
                    lambda x, v: tps_rpm(x, v).slot_of_drone, slots, cases, **deform
                ),
                "assignment_lam0": recovery_rate(
                    lambda x, v: assign_slots(x, v)[0], slots, cases, **deform
                ),
                "cases": cases,
            }

    print(f"{'n':>5} {'formation':>9} {'lambda':>6} {'iters':>5} {'p50 ms':>9} {'p99 ms':>9}  note")
    for r in rows:
        it = r.get("iterations", "")
        print(
            f"{r['n']:>5} {r['formation']:>9} {r['lam']:>6.1f} {it!s:>5} "
            f"{r['p50_ms']:>9.3f} {r['p99_ms']:>9.3f}  {r.get('note', '')}"
        )
    print("\nrecovery of the true permutation (fraction of seeded cases)")
    for k, v in recovery.items():
        print(
            f"  {k:<26} TPS-RPM λ=1: {v['tps_rpm_lam1']:.2f}   "
            f"assignment λ=0: {v['assignment_lam0']:.2f}   ({v['cases']} cases)"
        )

    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    meta = {"python": platform.python_version(), "machine": platform.machine()}
    out.write_text(json.dumps({"timings": rows, "recovery": recovery, "meta": meta}, indent=2))
    print(f"\nwrote {out}")
    ok = next(r for r in rows if r["n"] == 8 and r["lam"] == 0.0)["p50_ms"] <= 2.0
    return 0 if ok and not math.isnan(rows[0]["p50_ms"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
