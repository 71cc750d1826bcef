"""Benchmark every registered planner on every shipped world, as OMPL's Planner Arena does.

Two sections:

``suite``
    Each registered planner (``quadopt.plugin.names(PLANNERS)``) plus the plain-Python heapq
    A* baseline (:mod:`quadopt.planners.python_astar`, same graph as ``astar``) on each world, over
    ``--seeds`` seeds (deterministic planners run ``min(seeds, 3)`` times, the Python baseline
    once). Per planner and world: success rate, planning time, dense and pruned path length,
    waypoints, the pruned length relative to A*'s, the share of runs whose dense path and
    waypoints pass the exact segment test, and expansions per second for the grid searches.
``scale``
    The office world (20 x 20 x 3 m) at 0.1 m and 0.05 m resolution with a 0.3 m margin:
    compiled A* against the Python baseline (expansions/s, speedup, equal cost) at 0.1 m, and
    the peak resident memory of a fresh process planning at each resolution.

Results go to ``--out`` (default ``benchmarks/results``): ``runs.csv/json`` (one row per run,
with host, seed, time and status; a run that raises is recorded, not fatal),
``summary.csv/json`` and ``scale.json``; the tables are printed.

Examples::

    python benchmarks/bench_planners.py                       # both sections, 5 seeds, 1 s
    python benchmarks/bench_planners.py --section scale
    python benchmarks/bench_planners.py --seeds 10 --time-limit 2 --worlds maze1,office
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import json
import logging
import math
import os
import platform
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadopt import plugin
from quadopt.planning import PlanningProblem, seeded
from quadopt.world import load_world, shipped_worlds

BASELINE = "astar-python"


@dataclass(frozen=True)
class RunConfig:
    """One planning run (picklable)."""

    world: str
    planner: str
    seed: int
    time_limit_s: float
    resolution: float | None = None
    margin: float | None = None


@dataclass(frozen=True)
class RunRecord:
    """What one run measured."""

    world: str
    planner: str
    seed: int
    status: str
    planning_time_s: float
    path_length_m: float
    pruned_length_m: float
    n_waypoints: int
    expansions: int | None
    graph_vertices: int | None
    collision_free: bool
    host: str
    message: str


@functools.cache
def _problem(world: str, resolution: float | None, margin: float | None) -> PlanningProblem:
    return PlanningProblem.from_world(load_world(world), resolution=resolution, margin=margin)


def _make_planner(name: str, seed: int) -> Any:
    if name == BASELINE:
        from quadopt.planners.python_astar import PythonAStar

        return PythonAStar()
    return plugin.create(plugin.PLANNERS, name, **seeded(plugin.load(plugin.PLANNERS, name).spec, {}, seed))


def run_one(cfg: RunConfig) -> RunRecord:
    """Run one configuration; an exception becomes a record with status ``error``."""
    host = platform.node()
    try:
        problem = _problem(cfg.world, cfg.resolution, cfg.margin)
        r = _make_planner(cfg.planner, cfg.seed).solve(problem, cfg.time_limit_s).pruned(problem.grid)
        ok = r.success and not problem.grid.polyline_in_collision(r.path) \
            and not problem.grid.polyline_in_collision(r.waypoints) \
            and np.array_equal(r.path[0], problem.start) and np.array_equal(r.path[-1], problem.goal)
        return RunRecord(cfg.world, cfg.planner, cfg.seed, r.status.value, r.planning_time_s,
                         r.path_length_m, r.pruned_length_m, int(r.waypoints.shape[0]), r.expansions,
                         r.graph_vertices, bool(ok), host, r.message)
    except Exception as exc:  # a failed run is recorded, not fatal
        return RunRecord(cfg.world, cfg.planner, cfg.seed, "error", math.nan, math.nan, math.nan, 0,
                         None, None, False, host, f"{type(exc).__name__}: {exc}")


def _mean(xs: list[float]) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return statistics.fmean(xs) if xs else math.nan


def summarise(records: list[RunRecord]) -> list[dict[str, Any]]:
    """Planner Arena metrics per (world, planner)."""
    rows = []
    keys = sorted({(r.world, r.planner) for r in records})
    astar_pruned = {w: _mean([r.pruned_length_m for r in records if r.world == w and r.planner == "astar"
                              and r.status == "solved"]) for w, _ in keys}
    for w, p in keys:
        rs = [r for r in records if r.world == w and r.planner == p]
        solved = [r for r in rs if r.status == "solved"]
        times = [r.planning_time_s for r in rs if math.isfinite(r.planning_time_s)]
        exp = [r.expansions / r.planning_time_s for r in solved if r.expansions and r.planning_time_s > 0]
        pruned = _mean([r.pruned_length_m for r in solved])
        rows.append({
            "world": w, "planner": p, "runs": len(rs), "success_rate": len(solved) / len(rs),
            "collision_free_rate": sum(r.collision_free for r in rs) / len(rs),
            "time_mean_s": _mean(times), "time_median_s": statistics.median(times) if times else math.nan,
            "time_std_s": statistics.pstdev(times) if len(times) > 1 else 0.0,
            "path_length_mean_m": _mean([r.path_length_m for r in solved]),
            "path_length_min_m": min((r.path_length_m for r in solved), default=math.nan),
            "pruned_length_mean_m": pruned,
            "pruned_vs_astar": pruned / astar_pruned[w] if astar_pruned[w] == astar_pruned[w] else math.nan,
            "waypoints_mean": _mean([r.n_waypoints for r in solved]),
            "expansions": _mean([r.expansions for r in solved if r.expansions is not None]),
            "expansions_per_s": _mean(exp),
        })
    return rows


def _fmt(v: Any, spec: str) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return format(v, spec)


def print_table(rows: list[dict[str, Any]]) -> None:
    """The summary as a fixed-width table on stdout."""
    head = (f"{'world':8s} {'planner':22s} {'runs':>4s} {'succ':>5s} {'free':>5s} {'time s':>8s} "
            f"{'path m':>8s} {'pruned m':>8s} {'vs A*':>6s} {'wps':>5s} {'exp/s':>9s}")
    print(head)
    print("-" * len(head))
    for r in rows:
        print(f"{r['world']:8s} {r['planner']:22s} {r['runs']:4d} {_fmt(r['success_rate'], '5.0%')} "
              f"{_fmt(r['collision_free_rate'], '5.0%')} {_fmt(r['time_mean_s'], '8.4f')} "
              f"{_fmt(r['path_length_mean_m'], '8.3f')} {_fmt(r['pruned_length_mean_m'], '8.3f')} "
              f"{_fmt(r['pruned_vs_astar'], '6.3f')} {_fmt(r['waypoints_mean'], '5.1f')} "
              f"{_fmt(r['expansions_per_s'], '9.3g')}")
    for w in sorted({r["world"] for r in rows}):
        a = next((r for r in rows if r["world"] == w and r["planner"] == "astar"), None)
        b = next((r for r in rows if r["world"] == w and r["planner"] == BASELINE), None)
        if a and b and a["time_mean_s"] > 0:
            print(f"{w}: compiled A* is {b['time_mean_s'] / a['time_mean_s']:.0f}x the Python baseline "
                  f"({a['time_mean_s'] * 1e3:.2f} ms vs {b['time_mean_s'] * 1e3:.1f} ms); same cost: "
                  f"{abs(a['path_length_mean_m'] - b['path_length_mean_m']) < 1e-9}")


def _write(out: Path, name: str, rows: list[dict[str, Any]]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    clean = [{k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.items()}
             for r in rows]
    (out / f"{name}.json").write_text(json.dumps(clean, indent=1) + "\n")
    if rows:
        with open(out / f"{name}.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)


def suite(worlds: list[str], planners: list[str], seeds: int, time_limit: float, out: Path) -> None:
    """Run the planners on the worlds and write runs.* and summary.*."""
    from quadopt.planners.grid_astar import warm_up

    warm_up()
    configs = []
    for w in worlds:
        for p in planners:
            if p == BASELINE:
                n = 1
            else:
                caps = plugin.load(plugin.PLANNERS, p).spec.capabilities
                n = min(seeds, 3) if "deterministic" in caps else seeds
            configs += [RunConfig(w, p, s, time_limit) for s in range(n)]
    records = []
    for i, cfg in enumerate(configs):
        rec = run_one(cfg)
        records.append(rec)
        print(f"[{i + 1}/{len(configs)}] {cfg.world} {cfg.planner} seed {cfg.seed}: {rec.status} "
              f"{rec.planning_time_s:.3f} s", file=sys.stderr)
    _write(out, "runs", [dataclasses.asdict(r) for r in records])
    rows = summarise(records)
    _write(out, "summary", rows)
    print(f"\nsuite: {len(worlds)} worlds, {seeds} seeds, time limit {time_limit:g} s (OMPL planners)")
    print_table(rows)


_CHILD = r"""
import json, resource, sys, time
from quadopt.planning import PlanningProblem
from quadopt.world import load_world
from quadopt.planners.grid_astar import GridAStar, warm_up

def peak_rss_kb():
    # VmHWM: peak resident set of this process image (ru_maxrss would carry the parent's over exec)
    try:
        with open("/proc/self/status") as f:
            return next(int(l.split()[1]) for l in f if l.startswith("VmHWM:"))
    except (OSError, StopIteration):
        return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss

warm_up()
base = peak_rss_kb()
p = PlanningProblem.from_world(load_world("office"), resolution=float(sys.argv[1]), margin=0.3)
r = GridAStar().solve(p)
print(json.dumps({"resolution_m": float(sys.argv[1]), "shape": list(p.grid.shape), "status": r.status.value,
                  "path_length_m": r.path_length_m, "expansions": r.expansions,
                  "planning_time_s": r.planning_time_s,
                  "expansions_per_s": r.expansions / r.planning_time_s,
                  "peak_rss_mb": peak_rss_kb() / 1024,
                  "rss_before_planning_mb": base / 1024}))
"""


def scale(out: Path, repeats: int = 5) -> dict[str, Any]:
    """Office at 0.1 m: compiled vs Python A*; peak memory of a fresh process at 0.1 and 0.05 m."""
    from quadopt.planners.grid_astar import GridAStar, warm_up
    from quadopt.planners.python_astar import PythonAStar

    warm_up()
    prob = _problem("office", 0.1, 0.3)
    fast = [GridAStar().solve(prob) for _ in range(repeats)]
    t0 = time.perf_counter()
    slow = PythonAStar().solve(prob)
    t_slow_wall = time.perf_counter() - t0
    t_fast = statistics.median(r.planning_time_s for r in fast)
    res: dict[str, Any] = {
        "world": "office", "resolution_m": 0.1, "margin_m": 0.3, "grid_shape": list(prob.grid.shape),
        "astar_expansions": fast[0].expansions, "astar_time_median_s": t_fast,
        "astar_time_min_s": min(r.planning_time_s for r in fast),
        "astar_expansions_per_s": fast[0].expansions / t_fast,
        "python_expansions": slow.expansions, "python_time_s": slow.planning_time_s,
        "python_expansions_per_s": slow.expansions / slow.planning_time_s, "python_wall_s": t_slow_wall,
        "speedup": slow.planning_time_s / t_fast,
        "astar_cost_m": fast[0].path_length_m, "python_cost_m": slow.path_length_m,
        "cost_difference_m": abs(fast[0].path_length_m - slow.path_length_m),
        "memory": [],
    }
    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = root + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    for r in (0.1, 0.05):
        cp = subprocess.run([sys.executable, "-c", _CHILD, str(r)], capture_output=True, text=True, env=env)
        res["memory"].append(json.loads(cp.stdout) if cp.returncode == 0 else
                             {"resolution_m": r, "error": cp.stderr.strip().splitlines()[-1:]})
    out.mkdir(parents=True, exist_ok=True)
    (out / "scale.json").write_text(json.dumps(res, indent=1) + "\n")
    print(f"\nscale: office {prob.grid.shape} voxels at 0.1 m, 0.3 m margin")
    print(f"  compiled A*: {res['astar_expansions']} expansions in {t_fast * 1e3:.1f} ms (median of {repeats})"
          f" = {res['astar_expansions_per_s'] / 1e6:.2f} M expansions/s")
    print(f"  Python A*:   {res['python_expansions']} expansions in {res['python_time_s']:.2f} s"
          f" = {res['python_expansions_per_s'] / 1e3:.0f} k expansions/s")
    print(f"  speedup {res['speedup']:.0f}x; cost {res['astar_cost_m']:.6f} m vs {res['python_cost_m']:.6f} m "
          f"(difference {res['cost_difference_m']:.2e} m)")
    for m in res["memory"]:
        if "error" in m:
            print(f"  {m['resolution_m']} m: child failed: {m['error']}")
        else:
            print(f"  {m['resolution_m']:.2f} m {tuple(m['shape'])}: {m['expansions']} expansions in "
                  f"{m['planning_time_s']:.2f} s ({m['expansions_per_s'] / 1e6:.2f} M/s), peak RSS "
                  f"{m['peak_rss_mb']:.0f} MB ({m['rss_before_planning_mb']:.0f} MB before planning)")
    return res


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--section", choices=("all", "suite", "scale"), default="all")
    ap.add_argument("--seeds", type=int, default=5, help="runs per sampling planner and world (default 5)")
    ap.add_argument("--time-limit", type=float, default=1.0, help="time limit per run, s (default 1)")
    ap.add_argument("--worlds", default=",".join(shipped_worlds()), help="comma-separated worlds")
    ap.add_argument("--planners", default=None, help="comma-separated planners (default: all registered)")
    ap.add_argument("--no-baseline", action="store_true", help="leave out the Python A* baseline")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent / "results")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    if args.section in ("all", "suite"):
        planners = args.planners.split(",") if args.planners else plugin.names(plugin.PLANNERS)
        if not args.no_baseline and BASELINE not in planners:
            planners.append(BASELINE)
        suite(args.worlds.split(","), planners, args.seeds, args.time_limit, args.out)
    if args.section in ("all", "scale"):
        scale(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
