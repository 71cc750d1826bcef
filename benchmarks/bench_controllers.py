"""Controllers compared: speed (real-time factor, solve times) and tracking on the mazes.

    python benchmarks/bench_controllers.py [--json] [--out FILE] [--repeats 3] [--accels 1.5 3]
                                           [--worlds maze1 maze2 maze3] [--threshold 0.10] [--cpu N]

For every registered controller (``quadopt controllers``) with its defaults, and se3 with
``feedforward=true``:

- the real-time factor of a 10 s flight (simulated seconds per wall second, best of
  ``--repeats``; a straight line at constant speed, as ``bench_sim.py``), and for controllers on
  the Python path (solver-based, such as ``mpc``) the median and 99th percentile of the time of
  one controller call: wall time (what ``quadopt fly --json`` reports) and CPU time of the thread
  over that flight (their difference is time the core spent on other processes), and wall time
  pooled over the maze flights below;
- the maximum position error on maze1-3 (A*, minimum snap at each ``--accels``), on the nominal
  plant and the hardware-like plant of the report reproduction (13 % heavier than the model,
  1 mm motion-capture noise, 20 ms latency, 50 ms rotor lag);
- the comparison: per maze, the smallest acceleration of a grid at which se3 without
  feed-forward exceeds ``--threshold`` m of maximum error, and every other controller's error
  there.

Timing runs on one thread (``OMP_NUM_THREADS=1``, set before numpy loads; ``--cpu N`` also pins
the process to core N); the load average before and after is recorded, because solve times
measured on a loaded machine are pessimistic. Prints tables; with ``--json`` prints one JSON
object on stdout and nothing else.
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")  # one core: before numpy and casadi load

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import platform  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from quadopt import plugin  # noqa: E402
from quadopt.jsonable import to_jsonable  # noqa: E402
from quadopt.pipeline import FlyConfig, fly, make_controller  # noqa: E402
from quadopt.sim import SimConfig, simulate  # noqa: E402
from quadopt.trajectory import line  # noqa: E402

#: The hardware-like plant of the report reproduction (studies/hardware.py, tests/test_controllers.py).
HARDWARE = {"mass_scale": 1.13, "mocap_noise_m": 0.001, "mocap_latency_s": 0.02, "motor_time_constant": 0.05}
PLANTS = {"nominal": {}, "hardware": HARDWARE}
#: Accelerations searched for the se3 threshold, m/s^2.
THRESHOLD_GRID = (1.5, 2.0, 2.5, 3.0, 3.5, 4.0, 5.0, 6.0)


def controller_variants() -> list[tuple[str, str, dict[str, Any]]]:
    """(label, registered name, parameters) of every registered controller, plus se3 with feed-forward."""
    out = []
    for name in plugin.names(plugin.CONTROLLERS):
        out.append((name, name, {}))
        if name == "se3":
            out.append(("se3+ff", "se3", {"feedforward": True}))
    return out


def _percentiles(x: np.ndarray) -> tuple[float, float]:
    if x is None or x.size == 0:
        return math.nan, math.nan
    return float(np.median(x)), float(np.percentile(x, 99))


class _CpuTimed:
    """A controller whose Python-path calls also record the CPU time of this thread (s): the wall
    time the simulator measures includes the time other processes hold the core."""

    def __init__(self, inner: Any):
        self.inner = inner
        self.cpu_s: list[float] = []

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def step(self, k: int, t: float, state: Any) -> Any:
        c0 = time.thread_time()
        try:
            return self.inner.step(k, t, state)
        finally:
            self.cpu_s.append(time.thread_time() - c0)


def realtime(name: str, params: dict[str, Any], duration: float, repeats: int) -> dict[str, Any]:
    """Real-time factor of a ``duration``-s flight of controller ``name`` with ``params``, and its
    solve times, wall and CPU (Python-path controllers)."""
    cfg = SimConfig(settle_time_s=0.0)
    traj = line([0, 0, 1], [2, 1, 1.5], duration)
    simulate(line([0, 0, 1], [2, 1, 1.5], 1.0), controller=make_controller(name, **params), config=cfg)  # warm-up
    best, flight, cpu = math.inf, None, None
    for _ in range(repeats):
        ctrl = _CpuTimed(make_controller(name, **params))
        t0 = time.perf_counter()
        f = simulate(traj, controller=ctrl, config=cfg)
        wall = time.perf_counter() - t0
        if wall < best:
            best, flight, cpu = wall, f, np.array(ctrl.cpu_s)
    med, p99 = _percentiles(flight.controller_step_time_s)
    cmed, cp99 = _percentiles(cpu if flight.controller_step_time_s is not None else None)
    return {"flight_s": duration, "wall_s": best, "realtime_factor": duration / best, "status": flight.status.value,
            "solve_time_median_s": med, "solve_time_p99_s": p99, "solve_time_max_s":
                float(flight.controller_step_time_s.max()) if flight.controller_step_time_s is not None else math.nan,
            "solve_cpu_time_median_s": cmed, "solve_cpu_time_p99_s": cp99}


def maze_errors(name: str, params: dict[str, Any], worlds: list[str], accels: list[float]) -> dict[str, Any]:
    """Max position error (m) per plant, acceleration and world, and the pooled solve times."""
    out: dict[str, Any] = {}
    steps: list[np.ndarray] = []
    for plant_name, plant in PLANTS.items():
        for a in accels:
            row = {}
            for w in worlds:
                r = fly(FlyConfig(world=w, controller=name, controller_params=params, accel=a, plant=plant))
                s = r.summary()
                row[w] = {"max_position_error_m": s["max_position_error_m"] if r.flight is not None else math.nan,
                          "status": s["status"]}
                if r.flight is not None and r.flight.controller_step_time_s is not None:
                    steps.append(r.flight.controller_step_time_s)
            out[f"{plant_name}@{a:g}"] = row
    med, p99 = _percentiles(np.concatenate(steps) if steps else None)
    return {"errors": out, "maze_solve_time_median_s": med, "maze_solve_time_p99_s": p99}


def se3_threshold(worlds: list[str], threshold: float) -> dict[str, float | None]:
    """Per world, the smallest acceleration of :data:`THRESHOLD_GRID` at which se3 without
    feed-forward exceeds ``threshold`` m of maximum error (nominal plant), or None."""
    out: dict[str, float | None] = {}
    for w in worlds:
        out[w] = None
        for a in THRESHOLD_GRID:
            s = fly(FlyConfig(world=w, controller="se3", accel=a)).summary()
            if s["max_position_error_m"] > threshold:
                out[w] = a
                break
    return out


def comparison(variants, worlds: list[str], threshold: float) -> dict[str, Any]:
    """Every controller's max error (nominal plant) where se3 without feed-forward first exceeds ``threshold``."""
    at = se3_threshold(worlds, threshold)
    rows: dict[str, Any] = {}
    for label, name, params in variants:
        rows[label] = {}
        for w, a in at.items():
            if a is None:
                continue
            r = fly(FlyConfig(world=w, controller=name, controller_params=params, accel=a))
            rows[label][w] = {"accel": a, "max_position_error_m": r.summary()["max_position_error_m"],
                              "status": r.status.value}
    return {"threshold_m": threshold, "se3_exceeds_at_accel": at, "errors": rows}


def _fmt(x: float | None, unit: float = 1.0, width: int = 9, digits: int = 4) -> str:
    return f"{'-':>{width}s}" if x is None or not math.isfinite(x) else f"{x * unit:{width}.{digits}g}"


def print_tables(res: dict[str, Any]) -> None:
    """The human-readable tables of the result ``res``."""
    w = sys.stdout.write
    w(f"host {res['host']}, load average {res['load_before']} before, {res['load_after']} after, "
      f"OMP_NUM_THREADS={res['omp_num_threads']}, cpu {res['cpu']}\n\n")
    w(f"{'':14s} {'':>9s} {'10 s flight, wall':>19s} {'CPU':>19s} {'maze flights, wall':>19s}\n")
    w(f"{'controller':14s} {'RTF':>9s} {'med ms':>9s} {'p99 ms':>9s} {'med ms':>9s} {'p99 ms':>9s} {'med ms':>9s} "
      f"{'p99 ms':>9s}\n")
    for label, c in res["controllers"].items():
        rt = c["realtime"]
        w(f"{label:14s} {_fmt(rt['realtime_factor'])} {_fmt(rt['solve_time_median_s'], 1e3)} "
          f"{_fmt(rt['solve_time_p99_s'], 1e3)} {_fmt(rt['solve_cpu_time_median_s'], 1e3)} "
          f"{_fmt(rt['solve_cpu_time_p99_s'], 1e3)} {_fmt(c['maze']['maze_solve_time_median_s'], 1e3)} "
          f"{_fmt(c['maze']['maze_solve_time_p99_s'], 1e3)}\n")
    worlds = res["worlds"]
    w(f"\nmax position error, m (A*, minimum snap)\n{'controller':14s} {'plant@accel':14s}"
      + "".join(f" {x:>9s}" for x in worlds) + f" {'max':>9s}\n")
    for label, c in res["controllers"].items():
        for key, row in c["maze"]["errors"].items():
            vals = [row[x]["max_position_error_m"] if row[x]["status"] == "success" else math.nan for x in worlds]
            vals = [math.nan if v is None else v for v in vals]
            bad = [f"{x}: {row[x]['status']}" for x in worlds if row[x]["status"] != "success"]
            worst = max(vals) if not any(map(math.isnan, vals)) else math.nan
            w(f"{label:14s} {key:14s}" + "".join(f" {_fmt(v)}" for v in vals) + f" {_fmt(worst)}"
              + (f"  ({'; '.join(bad)})" if bad else "") + "\n")
    cmp_ = res.get("comparison")
    if cmp_:
        w(f"\nwhere se3 (no feed-forward) first exceeds {cmp_['threshold_m']} m (nominal plant): "
          + ", ".join(f"{x} at {a} m/s^2" if a is not None else f"{x}: never on the grid"
                      for x, a in cmp_["se3_exceeds_at_accel"].items()) + "\n")
        for label, row in cmp_["errors"].items():
            w(f"{label:14s}" + "".join(f" {x}: {_fmt(v['max_position_error_m'])}" for x, v in row.items()) + "\n")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of the real-time-factor flight")
    ap.add_argument("--repeats", type=int, default=3, help="timing repeats of that flight (best is reported)")
    ap.add_argument("--accels", type=float, nargs="+", default=[1.5, 3.0], help="minimum snap's accel, m/s^2")
    ap.add_argument("--worlds", nargs="+", default=["maze1", "maze2", "maze3"], help="worlds flown")
    ap.add_argument("--threshold", type=float, default=0.10, help="se3 error threshold of the comparison, m")
    ap.add_argument("--no-comparison", action="store_true", help="skip the threshold comparison")
    ap.add_argument("--controllers", nargs="+", help="labels to run (default: all; e.g. se3 se3+ff mpc)")
    ap.add_argument("--cpu", type=int, help="pin the process to this core")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", help="also write the JSON object to this file")
    ap.add_argument("--tables-from", metavar="FILE", help="print the tables of a JSON result written before, and exit")
    args = ap.parse_args()
    if args.tables_from:
        with open(args.tables_from) as fh:
            print_tables(json.load(fh))
        return
    if args.cpu is not None:
        os.sched_setaffinity(0, {args.cpu})
    import casadi

    variants = [v for v in controller_variants() if args.controllers is None or v[0] in args.controllers]
    res: dict[str, Any] = {
        "host": platform.node(), "python": platform.python_version(), "casadi": casadi.__version__,
        "omp_num_threads": os.environ.get("OMP_NUM_THREADS"), "cpu": args.cpu,
        "cpus_allowed": sorted(os.sched_getaffinity(0)), "load_before": [round(x, 2) for x in os.getloadavg()],
        "worlds": args.worlds, "accels": args.accels, "plants": PLANTS, "controllers": {},
    }
    t0 = time.perf_counter()
    for label, name, params in variants:
        res["controllers"][label] = {"name": name, "params": params,
                                     "realtime": realtime(name, params, args.duration, args.repeats),
                                     "maze": maze_errors(name, params, args.worlds, args.accels)}
    if not args.no_comparison:
        res["comparison"] = comparison(variants, args.worlds, args.threshold)
    res["load_after"] = [round(x, 2) for x in os.getloadavg()]
    res["bench_wall_s"] = time.perf_counter() - t0
    if args.json:
        sys.stdout.write(json.dumps(to_jsonable(res)) + "\n")  # NaN (no solver, failed flight) as null
    else:
        print_tables(res)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(to_jsonable(res), fh, indent=2)


if __name__ == "__main__":
    main()
