"""Robustness of the equality-only minimum-snap QP (``fast_path=false``) against the exact solve.

    python benchmarks/bench_qp_robustness.py [--cases 200] [--short-m 0.01 0.001] [--json] [--out FILE]

Cases (issue 8): for seed s, a random walk (:func:`quadopt.trajectories.synthetic.random_walk`,
Gaussian steps of 1 m) of n segments, n drawn in [10, 50] from the seed, whose three segments
drawn from the seed are shrunk to ``--short-m`` (1 cm in the issue; 1 mm makes duration
ratios near 60, 0.1 mm near 170). Heuristic times at 1.5 m/s^2, no grid.

Each case is solved four ways and compared with the exact banded Cholesky solve of the same
system (:func:`quadopt.trajectories._spline_kernel.solve_exact`), the independent truth:

- ``legacy``: OSQP with the settings before issue 8 (``eps_prim_inf``/``eps_dual_inf`` at
  OSQP's default 1e-4), unverified;
- ``raw``: OSQP with the current settings, unverified;
- ``verified``: :func:`quadopt.trajectories._corridor_qp.solve_qp` as the generators call it
  (settings, then the KKT verification that keeps, refines or rejects the answer);
- ``generator``: the whole ``minsnap`` generator with ``fast_path=false`` against
  ``fast_path=true`` (time scaling included), the measure of the issue's script.

``failed`` counts answers without a solution ("dual infeasible", maximum iterations);
``refined`` those the verification corrected (the backend's answer was more than 1 um from
the optimum, or not "solved"); ``>1um`` the answers more than 1 um from the exact solve;
``deviation`` is the largest distance between the QP trajectory and the exact one, m, on 64
samples a piece: the waypoints are fixed values in this formulation, so an inaccurate
"solved" answer shows there, not at the waypoints.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

from quadopt import plugin
from quadopt.trajectories._common import with_yaw
from quadopt.trajectories._corridor_qp import solve_qp
from quadopt.trajectories._spline_kernel import build_system, coefficients, knot_values, solve_exact
from quadopt.trajectories.synthetic import shrunk_walk
from quadopt.trajectories.time_allocation import heuristic_durations
from quadopt.trajectory import Trajectory

#: The settings of the equality-only QP before issue 8: infeasibility tolerances at OSQP's defaults.
LEGACY_SETTINGS = {"eps_prim_inf": 1e-4, "eps_dual_inf": 1e-4}
MODES = ("legacy", "raw", "verified", "generator")


def max_deviation(a: Trajectory, b: Trajectory, per_piece: int = 64) -> float:
    """Largest position distance between ``a`` and ``b`` (same breaks), m, ``per_piece`` samples a piece."""
    br = a.breaks
    s = np.linspace(0.0, 1.0, per_piece + 1)
    t = (br[:-1, None] + np.diff(br)[:, None] * s[None, :]).ravel()
    return float(np.max(np.linalg.norm(a.position(t) - b.position(t), axis=1)))


def _traj(system, free: np.ndarray, durations: np.ndarray) -> Trajectory:
    return Trajectory.from_local_coefficients(durations, with_yaw(coefficients(system, knot_values(system, free)), 0.0))


def run_case(seed: int, short_m: float, qp_gen, exact_gen) -> list[dict]:
    """The four solves of one case; one record each."""
    w = shrunk_walk(seed, short_m)
    t = heuristic_durations(w, 1.5, 10.0)
    system = build_system(w, t, 4)
    exact = _traj(system, solve_exact(system), t)
    none = (np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0))
    base = dict(seed=seed, short_m=short_m, segments=int(t.size), duration_ratio=float(t.max() / t.min()))
    out = []
    for mode, kwargs in (("legacy", dict(settings=LEGACY_SETTINGS, verify=False)), ("raw", dict(verify=False)),
                         ("verified", {})):
        t0 = time.perf_counter()
        qp = solve_qp(system, *none, "osqp", **kwargs)
        wall = time.perf_counter() - t0
        dev = max_deviation(_traj(system, qp.free_values, t), exact) if qp.found else float("nan")
        out.append(dict(base, mode=mode, found=qp.found, status=qp.status.split(";")[0], refined=qp.refined,
                        iterations=qp.iterations, deviation_m=dev, wall_s=wall))
    t0 = time.perf_counter()
    r = qp_gen.generate(w)
    wall = time.perf_counter() - t0
    dev = float("nan")
    if r.success:
        dev = max_deviation(r.trajectory, exact_gen.generate(w).trajectory)
    out.append(dict(base, mode="generator", found=r.success, status=r.status.value, refined=None,
                    iterations=r.iterations, deviation_m=dev, wall_s=wall))
    return out


def summarise(records: list[dict]) -> list[dict]:
    """One row per (short segment, mode): failures, refinements, worst and median deviation."""
    rows = []
    for short in sorted({r["short_m"] for r in records}, reverse=True):
        for mode in MODES:
            rs = [r for r in records if r["short_m"] == short and r["mode"] == mode]
            dev = np.array([r["deviation_m"] for r in rs if r["found"]])
            statuses: dict[str, int] = {}
            for r in rs:
                if not r["found"]:
                    statuses[r["status"]] = statuses.get(r["status"], 0) + 1
            worst = max((r for r in rs if r["found"]), key=lambda r: r["deviation_m"], default=None)
            rows.append(dict(short_m=short, mode=mode, cases=len(rs), failed=sum(not r["found"] for r in rs),
                             refined=None if mode == "generator" else sum(bool(r["refined"]) for r in rs),
                             failures=statuses,
                             worst_deviation_m=float(dev.max()) if dev.size else float("nan"),
                             median_deviation_m=float(np.median(dev)) if dev.size else float("nan"),
                             over_1um=int(np.sum(dev > 1e-6)),
                             worst_seed=None if worst is None else worst["seed"],
                             worst_duration_ratio=None if worst is None else worst["duration_ratio"],
                             max_duration_ratio=max(r["duration_ratio"] for r in rs),
                             wall_s=float(sum(r["wall_s"] for r in rs))))
    return rows


def run(n_cases: int, shorts: list[float]) -> dict:
    """All cases; returns the JSON-able result."""
    qp_gen = plugin.create(plugin.TRAJECTORIES, "minsnap", fast_path=False, check_feasibility=False)
    exact_gen = plugin.create(plugin.TRAJECTORIES, "minsnap", fast_path=True, check_feasibility=False)
    records = [rec for short in shorts for seed in range(n_cases) for rec in run_case(seed, short, qp_gen, exact_gen)]
    return {"rows": summarise(records), "records": records, "cases": n_cases, "short_m": shorts,
            "host": platform.node(), "python": platform.python_version(), "numpy": np.__version__,
            "time": time.strftime("%Y-%m-%dT%H:%M:%S")}


def main() -> None:
    """Run the cases, print the table (or JSON) and optionally write the JSON."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=200, help="seeds per short-segment length (default 200)")
    ap.add_argument("--short-m", type=float, nargs="+", default=[0.01, 0.001],
                    help="length of the three shrunk segments, m (default 0.01 0.001)")
    ap.add_argument("--json", action="store_true", help="print one JSON object (with every record)")
    ap.add_argument("--out", help="also write the JSON object to this file")
    args = ap.parse_args()
    res = run(args.cases, args.short_m)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{'short m':>8s} {'mode':10s} {'cases':>5s} {'failed':>6s} {'refined':>7s} {'>1um':>5s} "
              f"{'worst dev m':>12s} {'median dev m':>12s} {'worst seed':>10s} {'ratio':>6s} {'wall s':>7s}  failures")
        for r in res["rows"]:
            ratio = "" if r["worst_duration_ratio"] is None else f"{r['worst_duration_ratio']:.0f}"
            refined = "-" if r["refined"] is None else str(r["refined"])
            print(f"{r['short_m']:8.4f} {r['mode']:10s} {r['cases']:5d} {r['failed']:6d} {refined:>7s} "
                  f"{r['over_1um']:5d} {r['worst_deviation_m']:12.3e} {r['median_deviation_m']:12.3e} "
                  f"{'' if r['worst_seed'] is None else r['worst_seed']:>10} {ratio:>6s} {r['wall_s']:7.2f}  "
                  + ", ".join(f"{k}: {v}" for k, v in r["failures"].items()))
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(res, fh)


if __name__ == "__main__":
    main()
