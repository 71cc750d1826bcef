"""Trajectory generation speed: minimum snap with fixed times, and with collision handling.

    python benchmarks/bench_trajectories.py [--repeats 20] [--json] [--out FILE]

Cases (timings are best-of and median over ``--repeats`` runs, after one warm-up run that
loads the compiled kernels):

- ``fixed_times`` for 10 / 100 / 1000 segments of a seeded random walk (Gaussian steps of
  1 m) in empty space: build the sparse system, solve it exactly (banded Cholesky), form the
  coefficients and the Trajectory. Targets: 2 / 10 / 100 ms, growing linearly.
- ``fixed_times_qp``: the same problem as an equality-only sparse QP through qpsolvers/OSQP.
- ``generate``: the full ``minsnap`` generator with heuristic times (allocation, solve,
  peak-acceleration time scaling and the flatness feasibility check).
- ``collision``: the full ``minsnap`` generator on a 100-segment corner world
  (:func:`quadopt.trajectories.synthetic.corner_world`: a box 5 cm inside every corner, 94 boxes),
  with ``collision="repair"`` and ``collision="corridor"``; the result is verified with the
  exact occupancy test. Target: 50 ms.
- ``maze1..3_repair`` / ``_corridor``: the same on the shipped mazes with A* waypoints (when
  the ``astar`` planner is installed); the flight duration at 1.5 m/s^2 peak is reported too.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

import numpy as np

from quadopt import plugin
from quadopt.trajectories._common import with_yaw
from quadopt.trajectories.collision import colliding_pieces
from quadopt.trajectories.min_snap_qp import fixed_time_coefficients
from quadopt.trajectories.synthetic import corner_world, random_walk
from quadopt.trajectories.time_allocation import heuristic_durations
from quadopt.trajectory import Trajectory

TARGETS_MS = {10: 2.0, 100: 10.0, 1000: 100.0}
COLLISION_TARGET_MS = 50.0


def _timed(fn, repeats: int) -> tuple[float, float]:
    fn()  # warm-up
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t0)
    return min(ts) * 1e3, statistics.median(ts) * 1e3


def _fixed(w: np.ndarray, t: np.ndarray, method: str) -> Trajectory:
    return Trajectory.from_local_coefficients(t, with_yaw(fixed_time_coefficients(w, t, 4, method), 0.0))


def run(repeats: int) -> dict:
    """All cases; returns the JSON-able result."""
    rows = []
    for n in (10, 100, 1000):
        w = random_walk(n, seed=n)
        t = heuristic_durations(w, 1.5, 10.0)
        best, med = _timed(lambda: _fixed(w, t, "exact"), repeats)
        rows.append(dict(case="fixed_times", segments=n, best_ms=best, median_ms=med, target_ms=TARGETS_MS[n]))
        best, med = _timed(lambda: _fixed(w, t, "qp"), max(3, repeats // 4))
        rows.append(dict(case="fixed_times_qp", segments=n, best_ms=best, median_ms=med, target_ms=None))
        gen = plugin.create(plugin.TRAJECTORIES, "minsnap")
        best, med = _timed(lambda: gen.generate(w), repeats)
        rows.append(dict(case="generate", segments=n, best_ms=best, median_ms=med, target_ms=None))
    w, grid = corner_world(100, seed=0)
    for mode in ("repair", "corridor"):
        gen = plugin.create(plugin.TRAJECTORIES, "minsnap", collision=mode)
        best, med = _timed(lambda: gen.generate(w, grid=grid), repeats)
        r = gen.generate(w, grid=grid)
        ok = r.success and colliding_pieces(r.trajectory, grid, 0.005).size == 0
        rows.append(dict(case=f"collision_{mode}", segments=100, best_ms=best, median_ms=med,
                         target_ms=COLLISION_TARGET_MS, status=r.status.value, verified=bool(ok),
                         n_repairs=r.n_repairs, n_pieces=r.trajectory.n_segments if r.trajectory else None,
                         duration_s=r.trajectory.duration if r.trajectory else None, boxes=grid.world.n_blocks))
    if "astar" in plugin.names(plugin.PLANNERS):  # the shipped mazes, A* waypoints (the real use)
        from quadopt.planning import PlanningProblem
        from quadopt.world import load_world

        for maze in ("maze1", "maze2", "maze3"):
            prob = PlanningProblem.from_world(load_world(maze))
            wm = plugin.create(plugin.PLANNERS, "astar").solve(prob).pruned(prob.grid).waypoints
            for mode in ("repair", "corridor"):
                gen = plugin.create(plugin.TRAJECTORIES, "minsnap", collision=mode)
                best, med = _timed(lambda: gen.generate(wm, grid=prob.grid), repeats)
                r = gen.generate(wm, grid=prob.grid)
                ok = r.success and colliding_pieces(r.trajectory, prob.grid, 0.005).size == 0
                rows.append(dict(case=f"{maze}_{mode}", segments=int(wm.shape[0] - 1), best_ms=best, median_ms=med,
                                 target_ms=None, status=r.status.value, verified=bool(ok), n_repairs=r.n_repairs,
                                 n_pieces=r.trajectory.n_segments, duration_s=r.trajectory.duration,
                                 boxes=prob.world.n_blocks))
    return {"rows": rows, "repeats": repeats, "host": platform.node(), "python": platform.python_version(),
            "numpy": np.__version__, "time": time.strftime("%Y-%m-%dT%H:%M:%S")}


def main() -> None:
    """Run the cases, print the table (or JSON) and optionally write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=20, help="timed runs per case (best and median reported)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", help="also write the JSON object to this file")
    args = ap.parse_args()
    res = run(args.repeats)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{'case':20s} {'segments':>8s} {'best ms':>9s} {'median ms':>10s} {'target ms':>10s}  notes")
        for r in res["rows"]:
            tgt = "" if r["target_ms"] is None else f"{r['target_ms']:.0f}"
            notes = ""
            if "status" in r:
                notes = (f"{r['status']}, verified={r['verified']}, {r['n_repairs']} repairs, "
                         f"{r['n_pieces']} pieces, {r['duration_s']:.1f} s flight, {r['boxes']} boxes")
            print(f"{r['case']:20s} {r['segments']:8d} {r['best_ms']:9.2f} {r['median_ms']:10.2f} {tgt:>10s}  {notes}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
