"""The report's real question: how fast can each generator fly a maze and still track within 0.10 m?

    python benchmarks/fastest_flight.py [--worlds maze1 maze2 maze3] [--max-error 0.10] [--workers 2]
                                        [--generators ...] [--repeats 5] [--json] [--out FILE]

For each maze and generator (bang-bang, minimum snap, minimum snap with the controller's body-rate
feed-forward, and the time-optimal ``timeopt`` with the feed-forward), sweeps the generator's knobs
(``--accel``: bang-bang's nominal acceleration, minimum snap's acceleration limit, timeopt's optional
extra bound on |acceleration|; for timeopt also its ``smoothing`` weight; minimum snap also exactly
at the flatness limits, ``enforce_feasibility``, with heuristic and optimised times) and prints (1) the table at
the report's 1.5 m/s^2 and (2) the fastest collision-free flight that reaches the goal, whose max
3-D tracking error is at most ``--max-error`` and whose trajectory is within the Crazyflie's flatness
limits (thrust, tilt, body rates; quadopt.flatness). Then, for timeopt: (3) how much sooner than the
fastest such minimum-snap flight it is (target: 20 %), its generation time per maze measured here
single-threaded (target: 2 s; OMP_NUM_THREADS=1, so IPOPT's MUMPS/BLAS use one thread), and its
ratio to the point-mass lower bound through the same corridors under the same acceleration set
(quadopt.trajectories.timeopt.point_mass_lower_bound; goal: within 1.2x), both for timeopt's own
output at the full limits and for its fastest tracked flight (against the bound at that flight's
acceleration bound, like with like).
"""

from __future__ import annotations

import os

# single-threaded linear algebra in this process and the workers (before numpy/casadi load)
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from dataclasses import replace  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from quadopt import plugin  # noqa: E402
from quadopt.pipeline import FlyConfig, fly, plan  # noqa: E402
from quadopt.planning import PlanningProblem  # noqa: E402
from quadopt.world import load_world  # noqa: E402

GENERATORS = {"bangbang": FlyConfig(trajectory="bangbang"), "minsnap": FlyConfig(trajectory="minsnap"),
              "minsnap+ff": FlyConfig(trajectory="minsnap", controller_params={"feedforward": True}),
              "timeopt+ff": FlyConfig(trajectory="timeopt", controller_params={"feedforward": True})}
ACCELS = [0.5, 0.75, 1.0, 1.25, 1.5, 1.6, 1.75, 2.0, 2.25, 2.5, 2.75, 3.0, 3.5, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0, 10.0,
          11.0, 12.0, 14.0, 16.0, 20.0]
#: timeopt's extra |acceleration| bounds (None: only the flatness limits) and smoothing weights.
TIMEOPT_ACCELS: list[float | None] = [None, 10.0, 9.0, 8.0, 7.0, 6.0, 5.0, 4.0]
TIMEOPT_SMOOTHING = [3e-3, 1e-2, 3e-2]
#: minimum snap time-scaled exactly to the flatness limits (the accel sweep's grid straddles them).
AT_THE_LIMITS = {"enforce_feasibility": True, "max_speed": 1e3}
SOONER_TARGET_PCT = 20.0
GENERATION_TARGET_S = 2.0
RATIO_GOAL = 1.2


def _jobs(worlds: list[str], generators: list[str]) -> list[tuple[str, str, float | None, dict[str, Any]]]:
    jobs = []
    for w in worlds:
        for g in generators:
            if g.startswith("timeopt"):
                jobs += [(w, g, a, {"smoothing": s}) for s in TIMEOPT_SMOOTHING for a in TIMEOPT_ACCELS]
            else:
                jobs += [(w, g, a, {}) for a in ACCELS]
                if g.startswith("minsnap"):  # exactly at the flatness limits: stretched until they hold
                    jobs += [(w, g, 1e3, dict(AT_THE_LIMITS)), (w, g, 1e3, {**AT_THE_LIMITS, "times": "optimised"})]
    return jobs


def _run(args: tuple[str, str, float | None, dict[str, Any]]) -> dict:
    world, gen, accel, params = args
    gen_params = dict(params)
    times = gen_params.pop("times", None)  # a FlyConfig field, like accel
    s = fly(replace(GENERATORS[gen], world=world, accel=accel, times=times, trajectory_params=gen_params)).summary()
    keep = ("status", "flight_time_s", "peak_acceleration_m_s2", "max_position_error_m", "position_rmse_m",
            "min_clearance_m", "reached_goal", "collided", "trajectory_time_s", "feasibility_violations")
    return {"world": world, "generator": gen, "accel": accel, "params": params, **{k: s[k] for k in keep}}


def _ok(r: dict, max_error: float) -> bool:
    return (r["status"] == "success" and r["reached_goal"] and not r["collided"]
            and r["max_position_error_m"] <= max_error and not r["feasibility_violations"])


def _timeopt_study(world: str, fastest: dict | None, repeats: int) -> dict:
    """Generation time (this process, single-threaded), and the lower bound and ratios of timeopt."""
    from quadopt.trajectories.timeopt import point_mass_lower_bound

    problem = PlanningProblem.from_world(load_world(world))
    planned = plan(problem, "astar")
    w, grid = planned.waypoints, problem.grid
    gen = plugin.create(plugin.TRAJECTORIES, "timeopt")
    t0 = time.perf_counter()
    first = gen.generate(w, grid=grid)  # builds (and caches) the NLPs of this maze's sizes
    first_wall = time.perf_counter() - t0
    walls, cpus = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        res = gen.generate(w, grid=grid)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    lb = point_mass_lower_bound(res.trajectory.waypoints, grid, initial=res.trajectory)
    out = {"world": world, "status": res.status.value, "message": res.message,
           "duration_s": res.trajectory.duration, "n_pieces": res.trajectory.n_segments,
           "iterations": res.iterations, "first_call_wall_s": first_wall,
           "deterministic": bool(np.array_equal(res.trajectory.local_coefficients(),
                                                first.trajectory.local_coefficients())),
           "generation_wall_s_min": min(walls), "generation_wall_s_median": statistics.median(walls),
           "generation_cpu_s_min": min(cpus), "generation_cpu_s_median": statistics.median(cpus),
           "generation_time_s_reported": res.generation_time_s,
           "lower_bound_s": lb.duration_s, "lower_bound_message": lb.message,
           "ratio_to_lower_bound": res.trajectory.duration / lb.duration_s}
    if fastest and "flight_time_s" in fastest:
        accel, params = fastest["accel"], fastest["params"]
        tracked = plugin.create(plugin.TRAJECTORIES, "timeopt", accel=accel, **params).generate(w, grid=grid)
        lb_t = lb if accel is None else point_mass_lower_bound(tracked.trajectory.waypoints, grid, accel=accel,
                                                                initial=tracked.trajectory)
        out.update({"tracked_accel": accel, "tracked_params": params,
                    "tracked_duration_s": tracked.trajectory.duration, "tracked_lower_bound_s": lb_t.duration_s,
                    "tracked_ratio_to_lower_bound": tracked.trajectory.duration / lb_t.duration_s})
    return out


def main() -> None:
    """Sweep, print (or write as JSON) the 1.5 m/s^2 table, the fastest flights and the timeopt findings."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worlds", nargs="+", default=["maze1", "maze2", "maze3"])
    ap.add_argument("--generators", nargs="+", default=list(GENERATORS), choices=list(GENERATORS))
    ap.add_argument("--max-error", type=float, default=0.10, help="tracking-error bound, m (inclusive)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=5, help="timed timeopt generations per maze")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", help="also write the JSON object to this file")
    args = ap.parse_args()
    jobs = _jobs(args.worlds, args.generators)
    t_sweep = time.perf_counter()
    with ProcessPoolExecutor(args.workers) as ex:
        rows = list(ex.map(_run, jobs, chunksize=4))
    sweep_s = time.perf_counter() - t_sweep
    at_report = [r for r in rows if r["accel"] == 1.5]
    fastest = []
    for w in args.worlds:
        for g in args.generators:
            ok = [r for r in rows if r["world"] == w and r["generator"] == g and _ok(r, args.max_error)]
            best = min(ok, key=lambda r: r["flight_time_s"]) if ok else None
            fastest.append({"world": w, "generator": g, **({k: best[k] for k in (
                "accel", "params", "flight_time_s", "max_position_error_m", "peak_acceleration_m_s2",
                "trajectory_time_s")} if best else {})})

    def best_of(w: str, g: str) -> dict | None:
        f = next((f for f in fastest if f["world"] == w and f["generator"] == g), None)
        return f if f is not None and "flight_time_s" in f else None

    for w in args.worlds:
        bb = best_of(w, "bangbang")
        for f in fastest:
            if f["world"] == w and "flight_time_s" in f and bb is not None:
                f["sooner_than_bangbang_pct"] = 100.0 * (1 - f["flight_time_s"] / bb["flight_time_s"])
    timeopt = []
    if "timeopt+ff" in args.generators:
        for w in args.worlds:
            study = _timeopt_study(w, best_of(w, "timeopt+ff"), args.repeats)
            ms = [f for f in (best_of(w, "minsnap"), best_of(w, "minsnap+ff")) if f is not None]
            to = best_of(w, "timeopt+ff")
            if ms and to is not None:
                ms_best = min(ms, key=lambda f: f["flight_time_s"])
                sooner = 100.0 * (1 - to["flight_time_s"] / ms_best["flight_time_s"])
                study.update({"minsnap_best": ms_best["generator"], "minsnap_best_s": ms_best["flight_time_s"],
                              "timeopt_best_s": to["flight_time_s"], "sooner_than_minsnap_pct": sooner,
                              "sooner_target_met": sooner >= SOONER_TARGET_PCT})
            study["generation_target_met"] = study["generation_cpu_s_median"] <= GENERATION_TARGET_S
            study["ratio_goal_met"] = study["ratio_to_lower_bound"] <= RATIO_GOAL
            if "tracked_ratio_to_lower_bound" in study:
                study["tracked_ratio_goal_met"] = study["tracked_ratio_to_lower_bound"] <= RATIO_GOAL
            timeopt.append(study)
    result = {"max_error_m": args.max_error, "accels": ACCELS, "timeopt_accels": TIMEOPT_ACCELS,
              "timeopt_smoothing": TIMEOPT_SMOOTHING, "sweep_wall_s": sweep_s, "workers": args.workers,
              "threads": os.environ.get("OMP_NUM_THREADS"), "at_1_5": at_report, "fastest": fastest,
              "timeopt": timeopt, "runs": rows}
    if args.json:
        print(json.dumps(result))
    else:
        _print(result, args.max_error)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(result, fh, indent=2)


def _print(result: dict, max_error: float) -> None:
    print("At the report's 1.5 m/s^2")
    print(f"{'world':7s} {'generator':11s} {'params':16s} {'time s':>7s} {'peak acc':>8s} {'max err m':>9s} "
          f"{'rms err m':>9s}")
    for r in result["at_1_5"]:
        print(f"{r['world']:7s} {r['generator']:11s} {_params_text(r['params']):16s} {r['flight_time_s']:7.2f} "
              f"{r['peak_acceleration_m_s2']:8.2f} {r['max_position_error_m']:9.3f} {r['position_rmse_m']:9.3f}")
    print(f"\nFastest flight with max tracking error <= {max_error} m, goal reached, no collision, within the "
          f"flatness limits")
    print(f"{'world':7s} {'generator':11s} {'accel':>6s} {'params':16s} {'time s':>7s} {'max err m':>9s} "
          f"{'gen s':>6s} {'vs bang-bang':>12s}")
    for f in result["fastest"]:
        if "flight_time_s" not in f:
            print(f"{f['world']:7s} {f['generator']:11s}   none under the bound")
            continue
        accel = "none" if f["accel"] is None else f"{f['accel']:.2f}"
        print(f"{f['world']:7s} {f['generator']:11s} {accel:>6s} {_params_text(f['params']):16s} "
              f"{f['flight_time_s']:7.2f} "
              f"{f['max_position_error_m']:9.3f} {f['trajectory_time_s']:6.2f} "
              f"{f.get('sooner_than_bangbang_pct', np.nan):11.1f}%")
    if not result["timeopt"]:
        return
    print(f"\ntimeopt: sooner than the fastest minimum snap (target {SOONER_TARGET_PCT:g} %), generation time "
          f"(this process, {result['threads']} thread; target {GENERATION_TARGET_S:g} s), point-mass lower bound "
          f"(goal {RATIO_GOAL:g}x)")
    print(f"{'world':7s} {'minsnap s':>9s} {'timeopt s':>9s} {'sooner':>7s} {'gen cpu s':>9s} {'gen wall s':>10s} "
          f"{'build s':>7s} {'bound s':>7s} {'own s':>6s} {'own/LB':>6s} {'tracked/LB':>10s}")
    for s in result["timeopt"]:
        build = s["first_call_wall_s"] - s["generation_wall_s_median"]
        print(f"{s['world']:7s} {s.get('minsnap_best_s', np.nan):9.2f} {s.get('timeopt_best_s', np.nan):9.2f} "
              f"{s.get('sooner_than_minsnap_pct', np.nan):6.1f}% {s['generation_cpu_s_median']:9.2f} "
              f"{s['generation_wall_s_median']:10.2f} {build:7.2f} {s['lower_bound_s']:7.3f} {s['duration_s']:6.3f} "
              f"{s['ratio_to_lower_bound']:6.3f} {s.get('tracked_ratio_to_lower_bound', np.nan):10.3f}")
    for key, what in (("sooner_target_met", f"{SOONER_TARGET_PCT:g} % sooner than minimum snap"),
                      ("generation_target_met", f"generation <= {GENERATION_TARGET_S:g} s"),
                      ("ratio_goal_met", f"own trajectory within {RATIO_GOAL:g}x of the bound"),
                      ("tracked_ratio_goal_met", f"tracked flight within {RATIO_GOAL:g}x of the bound")):
        met = [s["world"] for s in result["timeopt"] if s.get(key)]
        missed = [s["world"] for s in result["timeopt"] if key in s and not s[key]]
        print(f"  {what}: met on {', '.join(met) or 'none'}" + (f"; missed on {', '.join(missed)}" if missed else ""))


def _params_text(params: dict[str, Any]) -> str:
    if params == AT_THE_LIMITS:
        return "at the limits"
    if params == {**AT_THE_LIMITS, "times": "optimised"}:
        return "limits, opt. T"
    return ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{k}={v}" for k, v in params.items())


if __name__ == "__main__":
    main()
