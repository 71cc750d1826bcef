"""Occupancy-grid build time and memory on the 20 x 20 x 3 m office world.

    python benchmarks/bench_occupancy.py [--resolutions 0.1 0.05] [--margin 0.3] [--json] [--out FILE]

Each resolution is built in a fresh subprocess so its peak resident memory (ru_maxrss) is its
own; the import baseline is reported beside it. Build time is the best of 3.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys

_CHILD = r"""
import json, resource, sys, time, tracemalloc
from quadopt.occupancy import OccupancyGrid
from quadopt.world import load_world
res, margin = float(sys.argv[1]), float(sys.argv[2])
w = load_world("office")
OccupancyGrid.build(w, 1.0, margin)  # warm up imports and compiled helpers
base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
tracemalloc.start()
times = []
for _ in range(3):
    t0 = time.perf_counter()
    g = OccupancyGrid.build(w, res, margin)
    times.append(time.perf_counter() - t0)
    del g
traced = tracemalloc.get_traced_memory()[1] / 1e6
tracemalloc.stop()
g = OccupancyGrid.build(w, res, margin)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
print(json.dumps({"resolution_m": res, "margin_m": margin, "shape": list(g.shape), "voxels": int(g.occupied.size),
                  "build_s": min(times), "traced_peak_mb": traced, "process_peak_rss_mb": peak,
                  "import_baseline_rss_mb": base}))
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--resolutions", type=float, nargs="+", default=[0.1, 0.05])
    ap.add_argument("--margin", type=float, default=0.3)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--out")
    args = ap.parse_args()
    rows = [json.loads(subprocess.run([sys.executable, "-c", _CHILD, str(r), str(args.margin)], check=True,
                                      capture_output=True, text=True).stdout) for r in args.resolutions]
    if args.json:
        print(json.dumps(rows))
    else:
        print(f"{'resolution m':>12s} {'voxels':>10s} {'build s':>8s} {'traced MB':>9s} {'peak RSS MB':>11s} "
              f"{'import RSS MB':>13s}")
        for r in rows:
            print(f"{r['resolution_m']:12.3f} {r['voxels']:10d} {r['build_s']:8.4f} {r['traced_peak_mb']:9.1f} "
                  f"{r['process_peak_rss_mb']:11.1f} {r['import_baseline_rss_mb']:13.1f}")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(rows, fh, indent=2)


if __name__ == "__main__":
    main()
