"""Perception benchmark: the Kalman tracker against the paper's equation (3), over many cases.

    python -m tools.bench_perception [--variants 50] [--family FILE] [--window-s 1.0] [--json FILE]
                                     [--workers N] [--scheduler tcp://HOST:8786] [--store FILE]

Cases: the paper scenarios and the first ``--variants`` encounters of ``--family``
(``configs/families/perception.toml``: obstacle speed 0-3 m/s from any direction, crossing
the route where the swarm will be, up to 20 m to either side),
each at the scenario's sensor noise and at 3x that. An obstacle "would collide" when, had the
swarm flown its formation straight along the route (no avoidance), a drone would have come
closer than the safety distance to its surface; the threat is missed if it was not raised
before that moment. False threats are counted on missions with clutter on (0.5 false
returns per scan and vehicle) and no obstacle.

Velocity: equation (3) measures the obstacle's speed along the line of sight, so it is scored
against the true speed along the true line of sight from the vehicle, differenced over
``--window-s``, and the filter's velocity projected on the same line is scored on the same
samples (the fair pair); the filter's full 2-D error is shown beside. At the scenario's noise
each case is flown again with a window of one scan interval, the consecutive-return form as
written (the flight is the same: (3) does not steer anything).

The missions are Dask tasks, kept in a store as they finish (:mod:`tools.sweep`).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time

import msgspec
import numpy as np

from flightsw.core.agent import Mission
from flightsw.core.config import Scenario
from flightsw.scenario_file import load_scenario
from sitl.encounters import draw_encounters
from sitl.fastsim import run_fast
from sitl.obstacles import ObstacleWorld
from tools.benchlib import ROOT, write_report
from tools.sweep import add_sweep_arguments, family_file, fly_keyed

replace = msgspec.structs.replace


def with_noise(s: Scenario, factor: float, clutter: float = 0.0) -> Scenario:
    sensor = replace(
        s.sensor,
        range_noise_m=s.sensor.range_noise_m * factor,
        bearing_noise_rad=s.sensor.bearing_noise_rad * factor,
        clutter_per_scan=clutter,
    )
    return replace(s, sensor=sensor)


def nominal_collision_s(s: Scenario, depart_s: float) -> float | None:
    """When the first drone would have violated the obstacle's safety distance, flying the
    formation straight along the route from ``depart_s`` (None: never)."""
    if not s.obstacles:
        return None
    mission = Mission.from_scenario(s)
    world = ObstacleWorld.from_config(s.obstacles)
    offsets = mission.slot_offsets_ne_m[: s.swarm.size]
    for t in np.arange(0.0, s.mission.time_limit_s, 0.1):
        ref, _ = mission.route.reference(t - depart_s)
        gap = np.linalg.norm(ref + offsets - world.positions_ne_m(t)[0], axis=1)
        if gap.min() < world.radii_m[0] + s.swarm.min_separation_m:
            return float(t)
    return None


def with_window(s: Scenario, window_s: float) -> Scenario:
    return replace(s, sensor=replace(s.sensor, paper_window_s=window_s))


def measure_consecutive(s: Scenario) -> dict:
    """:func:`measure`, with equation (3) on consecutive returns as well."""
    return measure(s, consecutive=True)


def measure(s: Scenario, consecutive: bool = False) -> dict:
    m = run_fast(s).metrics
    ev = m.obstacle_events[0] if m.obstacle_events else None
    collide_s = nominal_collision_s(s, m.depart_time_s or 0.0)
    would_collide = collide_s is not None
    missed = would_collide and (m.threat_s is None or m.threat_s > collide_s)
    det_to_threat = None
    if ev is not None and ev.threat_s is not None and ev.first_detection_s is not None:
        det_to_threat = ev.threat_s - ev.first_detection_s
    row = {
        "scenario": s.name,
        "seed": s.method.seed,
        "filter_vel_rmse_m_s": m.track_vel_rmse_m_s,
        "filter_radial_vel_rmse_m_s": m.track_radial_vel_rmse_m_s,
        "paper_radial_vel_rmse_m_s": m.paper_radial_vel_rmse_m_s,
        "paper_window_s": m.paper_window_s,
        "pos_rmse_m": m.track_pos_rmse_m,
        "detection_to_threat_s": det_to_threat,
        "would_collide": would_collide,
        "missed_threat": missed,
        "false_threats": m.false_threats,
        "collisions_flown": m.collisions,
        "sim_time_s": m.sim_time_s,
        "obstacle": [o.start_ne_m + o.velocity_ne_m_s + [o.radius_m] for o in s.obstacles],
    }
    if consecutive:
        c = run_fast(with_window(s, 1.0 / s.sensor.rate_hz)).metrics
        row["paper_consecutive_radial_vel_rmse_m_s"] = c.paper_radial_vel_rmse_m_s
        row["filter_radial_vel_rmse_consecutive_samples_m_s"] = c.track_radial_vel_rmse_m_s
    return row


def _ratio(row: dict, paper_key: str, filter_key: str) -> float | None:
    paper, filt = row.get(paper_key), row.get(filter_key)
    return paper / filt if paper and filt else None


def velocity_summary(rows: list[dict]) -> dict:
    """Medians over ``rows`` of the velocity errors, and of the ratio eq. (3) / filter on
    the same samples (with its minimum: the case the filter wins by least)."""

    def median(key):
        v = [r[key] for r in rows if r.get(key) is not None]
        return statistics.median(v) if v else None

    ratios = [
        x
        for r in rows
        if (x := _ratio(r, "paper_radial_vel_rmse_m_s", "filter_radial_vel_rmse_m_s")) is not None
    ]
    return {
        "cases": len(rows),
        "cases_scored": len(ratios),
        "filter_vel_rmse_median_m_s": median("filter_vel_rmse_m_s"),
        "filter_radial_vel_rmse_median_m_s": median("filter_radial_vel_rmse_m_s"),
        "paper_radial_vel_rmse_median_m_s": median("paper_radial_vel_rmse_m_s"),
        "ratio_median": statistics.median(ratios) if ratios else None,
        "ratio_min": min(ratios) if ratios else None,
        "paper_consecutive_radial_vel_rmse_median_m_s": median(
            "paper_consecutive_radial_vel_rmse_m_s"
        ),
        "filter_radial_vel_rmse_consecutive_samples_median_m_s": median(
            "filter_radial_vel_rmse_consecutive_samples_m_s"
        ),
    }


def summarise(rows: list[dict]) -> dict:
    def vals(key):
        return [r[key] for r in rows if r[key] is not None]

    d2t = vals("detection_to_threat_s")
    return {
        **velocity_summary(rows),
        "pos_rmse_median_m": statistics.median(vals("pos_rmse_m")) if vals("pos_rmse_m") else None,
        "detection_to_threat_median_s": statistics.median(d2t) if d2t else None,
        "detection_to_threat_max_s": max(d2t) if d2t else None,
        "would_collide": sum(r["would_collide"] for r in rows),
        "missed_threats": sum(r["missed_threat"] for r in rows),
        "collisions_flown": sum(r["collisions_flown"] for r in rows),
    }


def fmt(v, spec=".2f"):
    return "—" if v is None else format(v, spec)


def print_velocity_table(results: dict, window_s: float) -> None:
    print(
        f"velocity RMSE, m/s: filter 2-D; filter and eq.(3) over {window_s:g} s along the "
        "line of sight, same samples; eq.(3) consecutive (and the filter on its samples)"
    )
    print(f"{'noise':>5} {'case':<22} {'filter 2-D':>10} {'filter rad':>10} {'eq.3 rad':>9} "
          f"{'ratio':>11} {'eq.3 consec':>11} {'(filter)':>8}")  # fmt: skip
    for key in ("noise_x1", "noise_x3"):
        v = results[key]["velocity"]
        for name, s in v.items():
            ratio = fmt(s["ratio_median"], ".1f")
            if s["cases"] > 1:
                ratio += f" ({fmt(s['ratio_min'], '.1f')})"
            consec = fmt(s["paper_consecutive_radial_vel_rmse_median_m_s"])
            consec_filter = fmt(s["filter_radial_vel_rmse_consecutive_samples_median_m_s"])
            print(f"{key[6:]:>5} {name:<22} {fmt(s['filter_vel_rmse_median_m_s']):>10} "
                  f"{fmt(s['filter_radial_vel_rmse_median_m_s']):>10} "
                  f"{fmt(s['paper_radial_vel_rmse_median_m_s']):>9} {ratio:>11} "
                  f"{consec:>11} {consec_filter:>8}")  # fmt: skip
    print("(encounters: medians over the cases; ratio eq.3 / filter, median (min))\n")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", type=int, default=50)
    parser.add_argument(
        "--family", type=family_file, metavar="FILE",
        default=str(ROOT / "configs" / "families" / "perception.toml"),
        help="how the encounters are drawn (default: configs/families/perception.toml)",
    )  # fmt: skip
    parser.add_argument("--clutter-missions", type=int, default=12)
    parser.add_argument("--window-s", type=float, default=1.0, help="window of equation (3)")
    add_sweep_arguments(parser, "bench_perception", png=False)
    args = parser.parse_args(argv)

    def flown(function, scenarios: list[Scenario], group: str) -> list[dict]:
        keyed = {f"{group} {s.name} seed={s.method.seed}": s for s in scenarios}
        return list(fly_keyed(keyed, args.workers, args.store, args.scheduler, function).values())

    wall0 = time.perf_counter()

    scen = ROOT / "configs" / "scenarios"
    papers = [
        with_window(load_scenario(scen / f"{n}.toml"), args.window_s)
        for n in ("paper_v3", "paper_v8")
    ]
    base = papers[0]
    variants = [s for s, _ in draw_encounters(args.family, args.variants, base=base)]
    results: dict[str, dict] = {}
    for factor in (1.0, 3.0):
        rows = flown(
            measure_consecutive if factor == 1.0 else measure,
            [with_noise(s, factor) for s in papers + variants],
            f"noise x{factor:g}",
        )
        velocity = {r["scenario"]: velocity_summary([r]) for r in rows[: len(papers)]}
        velocity[f"{len(variants)} encounters"] = velocity_summary(rows[len(papers) :])
        results[f"noise_x{factor:g}"] = {
            "summary": summarise(rows),
            "velocity": velocity,
            "cases": rows,
        }

    quiet = replace(base, obstacles=[])
    clutter_rows = flown(
        measure,
        [
            with_noise(quiet, 1.0, clutter=0.5).with_method(seed=100 + i)
            for i in range(args.clutter_missions)
        ],
        "clutter",
    )
    hours = sum(r["sim_time_s"] for r in clutter_rows) / 3600.0
    false_threats = sum(r["false_threats"] for r in clutter_rows)
    results["clutter"] = {
        "missions": len(clutter_rows),
        "hours": hours,
        "false_threats": false_threats,
        "false_threats_per_hour": false_threats / hours,
        "clutter_per_scan": 0.5,
    }

    results["paper_window_s"] = args.window_s
    print_velocity_table(results, args.window_s)
    print(f"{'noise':>6} {'cases':>5} {'pos RMSE':>8} {'det->threat med/max':>20} "
          f"{'collide':>7} {'missed':>6}")  # fmt: skip
    for key in ("noise_x1", "noise_x3"):
        s = results[key]["summary"]
        d2t = f"{fmt(s['detection_to_threat_median_s'])} / {fmt(s['detection_to_threat_max_s'])}"
        print(f"{key[6:]:>6} {s['cases']:>5} {fmt(s['pos_rmse_median_m']):>8} {d2t:>20} "
              f"{s['would_collide']:>7} {s['missed_threats']:>6}")  # fmt: skip
    c = results["clutter"]
    print(
        f"\nclutter 0.5/scan: {c['false_threats']} false threats in {c['hours']:.2f} h "
        f"of flight ({c['missions']} missions) = {c['false_threats_per_hour']:.2f} per hour"
    )
    results["wall_s"] = time.perf_counter() - wall0
    write_report(args.json, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
