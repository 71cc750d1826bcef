"""The report's real question: how fast can each generator fly a maze and still track within 0.10 m?

    python benchmarks/fastest_flight.py [--worlds maze1 maze2 maze3] [--max-error 0.10] [--workers 2]
                                        [--json] [--out FILE]

For each maze and generator (bang-bang, minimum snap, and minimum snap with the controller's
body-rate feed-forward), sweeps ``--accel`` (bang-bang's nominal acceleration, minimum snap's
acceleration limit) and prints (1) the table at the report's 1.5 m/s^2 and (2) the fastest
collision-free flight whose max 3-D tracking error stays under ``--max-error`` and whose trajectory
is within the Crazyflie's flatness limits (thrust, tilt, body rates; quadopt.flatness).
"""

from __future__ import annotations

import argparse
import json
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import numpy as np

from quadopt.pipeline import FlyConfig, fly

GENERATORS = {"bangbang": FlyConfig(trajectory="bangbang"), "minsnap": FlyConfig(trajectory="minsnap"),
              "minsnap+ff": FlyConfig(trajectory="minsnap", controller_params={"feedforward": True})}
ACCELS = [0.5, 0.75, 1.0, 1.25, 1.5, 1.6, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0,
          11.0, 12.0, 14.0, 16.0, 20.0]


def _run(args: tuple[str, str, float]) -> dict:
    world, gen, accel = args
    s = fly(replace(GENERATORS[gen], world=world, accel=accel)).summary()
    keep = ("status", "flight_time_s", "peak_acceleration_m_s2", "max_position_error_m", "position_rmse_m",
            "min_clearance_m", "reached_goal", "trajectory_time_s", "feasibility_violations")
    return {"world": world, "generator": gen, "accel": accel, **{k: s[k] for k in keep}}


def main() -> None:
    """Sweep the accelerations, print (or write as JSON) the 1.5 m/s^2 table and the fastest flights."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", nargs="+", default=["maze1", "maze2", "maze3"])
    ap.add_argument("--max-error", type=float, default=0.10, help="tracking-error bound, m")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", help="also write the JSON object to this file")
    args = ap.parse_args()
    jobs = [(w, g, a) for w in args.worlds for g in GENERATORS for a in ACCELS]
    with ProcessPoolExecutor(args.workers) as ex:
        rows = list(ex.map(_run, jobs, chunksize=4))
    at_report = [r for r in rows if r["accel"] == 1.5]
    fastest = []
    for w in args.worlds:
        for g in GENERATORS:
            ok = [r for r in rows if r["world"] == w and r["generator"] == g and r["status"] == "success"
                  and r["reached_goal"] and r["max_position_error_m"] < args.max_error
                  and not r["feasibility_violations"]]
            best = min(ok, key=lambda r: r["flight_time_s"]) if ok else None
            fastest.append({"world": w, "generator": g, **({k: best[k] for k in (
                "accel", "flight_time_s", "max_position_error_m", "peak_acceleration_m_s2")} if best else {})})
    for w in args.worlds:
        bb = next(f for f in fastest if f["world"] == w and f["generator"] == "bangbang")
        for f in fastest:
            if f["world"] == w and "flight_time_s" in f and "flight_time_s" in bb:
                f["sooner_than_bangbang_pct"] = 100.0 * (1 - f["flight_time_s"] / bb["flight_time_s"])
    result = {"max_error_m": args.max_error, "accels": ACCELS, "at_1_5": at_report, "fastest": fastest, "runs": rows}
    if args.json:
        print(json.dumps(result))
    else:
        print("At the report's 1.5 m/s^2")
        print(f"{'world':7s} {'generator':11s} {'time s':>7s} {'peak acc':>8s} {'max err m':>9s} {'rms err m':>9s}")
        for r in at_report:
            print(f"{r['world']:7s} {r['generator']:11s} {r['flight_time_s']:7.2f} {r['peak_acceleration_m_s2']:8.2f} "
                  f"{r['max_position_error_m']:9.3f} {r['position_rmse_m']:9.3f}")
        print(f"\nFastest flight with max tracking error < {args.max_error} m")
        print(f"{'world':7s} {'generator':11s} {'accel':>6s} {'time s':>7s} {'max err m':>9s} {'vs bang-bang':>12s}")
        for f in fastest:
            if "flight_time_s" not in f:
                print(f"{f['world']:7s} {f['generator']:11s}   none under the bound")
                continue
            print(f"{f['world']:7s} {f['generator']:11s} {f['accel']:6.2f} {f['flight_time_s']:7.2f} "
                  f"{f['max_position_error_m']:9.3f} {f.get('sooner_than_bangbang_pct', np.nan):11.1f}%")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=2)


if __name__ == "__main__":
    main()
