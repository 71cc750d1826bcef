"""Simulator speed: real-time factor of one flight and throughput of a batch.

    python benchmarks/bench_sim.py [--duration 10] [--batch 100] [--repeats 5] [--json] [--out FILE]

A 10 s hover-to-line flight at the report's rates (position 100 Hz, attitude 500 Hz,
physics 1 kHz by default). Compilation is done (and cached) before timing. Prints a table;
with --json prints one object with realtime_factor and batch_flights_per_s.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numba
import numpy as np

from quadopt.sim import SimConfig, simulate, simulate_batch
from quadopt.trajectory import line


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=10.0, help="simulated seconds per flight")
    ap.add_argument("--batch", type=int, default=100, help="flights in the batch")
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats (best is reported)")
    ap.add_argument("--physics-rate", type=float, default=1000.0, help="physics rate, Hz")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", help="also write the JSON object to this file")
    args = ap.parse_args()
    cfg = SimConfig(physics_rate_hz=args.physics_rate, settle_time_s=0.0)
    traj = line([0, 0, 1], [2, 1, 1.5], args.duration)
    simulate(traj, config=cfg)  # compile (cached on disk after the first run)
    simulate_batch([traj, traj], config=cfg)
    single = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        f = simulate(traj, config=cfg)
        single.append(time.perf_counter() - t0)
    assert f.success, f.message
    rng = np.random.default_rng(0)
    trajs = [line([0, 0, 1], [2, 1, 1.5] + rng.normal(0, 0.2, 3), args.duration) for _ in range(args.batch)]
    batch = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        flights = simulate_batch(trajs, config=cfg)
        batch.append(time.perf_counter() - t0)
    assert all(fl.success for fl in flights)
    best, best_b = min(single), min(batch)
    res = {
        "flight_duration_s": args.duration, "physics_rate_hz": cfg.physics_rate_hz,
        "attitude_rate_hz": cfg.attitude_rate_hz, "position_rate_hz": cfg.position_rate_hz,
        "single_flight_wall_s": best, "kernel_wall_s": f.sim_wall_time_s,
        "realtime_factor": args.duration / best, "batch_size": args.batch, "batch_wall_s": best_b,
        "batch_flights_per_s": args.batch / best_b, "batch_realtime_factor": args.batch * args.duration / best_b,
        "threads": numba.get_num_threads(),
        "host": platform.node(), "python": platform.python_version(),
    }
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{'quantity':32s} {'value':>12s}")
        for k in ("single_flight_wall_s", "realtime_factor", "batch_wall_s", "batch_flights_per_s",
                  "batch_realtime_factor", "threads"):
            v = res[k]
            print(f"{k:32s} {v:12.4g}" if isinstance(v, float) else f"{k:32s} {v:12d}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
