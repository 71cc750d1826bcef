"""Study throughput and scale: the sweep runner against a plain loop of quadopt.fly, and 100,000 runs.

    python benchmarks/bench_studies.py [--study margin_vs_accel] [--threads 1] [--repeats 3]
                                       [--scale-runs 100000] [--section throughput|scale|all]
                                       [--json] [--out FILE]

throughput: the study's runs flown (1) by a plain loop calling ``quadopt.fly`` for each run's
config in one process, (2) by ``quadopt study run`` in this process (``--workers 0``: batches
sharing plans, trajectories and batched simulator calls), (3) on a pool of one worker process.
Each in a fresh subprocess, after a warm-up flight (compilation is cached on disk), with
``NUMBA_NUM_THREADS=--threads`` so flights/s per core is flights/s / threads; the best of
``--repeats`` timings (the pool is started afresh in each, its start-up included; its
workers' own flights/s, start-up excluded, is reported beside). Both in-process modes also
time their simulation and metrics (once per flight in both): the ratio the loop could reach
if those cost nothing bounds what batching plans and trajectories can give.

scale: a synthetic study of ``--scale-runs`` runs (the records' metrics are those of a real run,
scaled per run): its records written to the store, the study resumed (every run found done),
and ``quadopt study report`` written; wall time and peak memory of each, in a fresh process.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

_THROUGHPUT = r"""
import json, statistics, sys, time, tempfile
mode, study, repeats = sys.argv[1], sys.argv[2], int(sys.argv[3])
import quadopt
import quadopt.pipeline as pipeline
from quadopt.studies.spec import load_spec
from quadopt.studies.runner import run_study, warm_up
shared = [0.0]  # seconds in the stages both modes run once per flight: simulation and metrics

def timed(f):
    def g(*a, **k):
        t = time.perf_counter()
        try:
            return f(*a, **k)
        finally:
            shared[0] += time.perf_counter() - t
    return g

pipeline.simulate_batch = timed(pipeline.simulate_batch)
pipeline.mission_metrics = timed(pipeline.mission_metrics)
spec = load_spec(study)
runs = spec.runs()
warm_up(spec.trajectories)
walls, steady, shares = [], [], []
for _ in range(repeats):
    shared[0] = 0.0
    t0 = time.perf_counter()
    if mode == "fly":
        for r in runs:
            quadopt.fly(r.config())
        n = len(runs)
    else:
        with tempfile.TemporaryDirectory() as d:
            s = run_study(spec, d, workers=0 if mode == "inline" else 1, progress=False)
            n = s.n_recorded
            steady.append(s.compute_flights_per_s)
    walls.append(time.perf_counter() - t0)
    shares.append(shared[0])
best = min(range(repeats), key=walls.__getitem__)
wall = walls[best]
print(json.dumps({"mode": mode, "runs": n, "wall_s": wall, "median_wall_s": statistics.median(walls),
                  "repeats": repeats, "flights_per_s": n / wall,
                  "worker_flights_per_s": max(steady) if steady else n / wall,
                  "sim_and_metrics_s": shares[best] if mode != "pool" else None}))
"""

_SCALE = r"""
import json, resource, sys, time, tempfile, itertools
from pathlib import Path
n_runs = int(sys.argv[1])
from quadopt.studies.records import RecordStore, RunRecord
from quadopt.studies.runner import run_point, run_study
from quadopt.studies.spec import spec_from_mapping
from quadopt.studies.report import write_study_report
repeats = max(1, n_runs // 200)
data = {"study": {"name": "scale", "worlds": ["maze1"], "trajectories": ["bangbang", "minsnap"], "repeats": repeats},
        "sweep": {"accel": [0.5 + 0.25 * i for i in range(10)], "margin": [0.1 + 0.02 * i for i in range(10)]}}
spec = spec_from_mapping(data, source="<bench>", check_problems=False)
runs = spec.runs()
template = run_point(runs[0])
base = template.to_dict()
out = Path(tempfile.mkdtemp())
t0 = time.perf_counter()
with RecordStore(out) as store:
    batch = []
    for i, r in enumerate(runs):
        d = dict(base, run_id=r.run_id, repeat=r.repeat, seed=r.seed, params=r.params)
        m = dict(base["metrics"])
        f = 1.0 + 0.1 * ((i * 7919) % 101) / 101.0 + 0.05 * (r.params["trajectory"] == "minsnap")
        for k in ("position_rmse_m", "max_position_error_m", "max_horizontal_error_m", "flight_time_s"):
            m[k] = base["metrics"][k] * f
        d["metrics"] = m
        batch.append(RunRecord.from_dict(d))
        if len(batch) == 2000:
            store.put_many(batch)
            batch = []
    store.put_many(batch)
write_s = time.perf_counter() - t0
from quadopt.studies.runner import _write_study_file
_write_study_file(spec, out, runs)
t0 = time.perf_counter()
s = run_study(spec, out, workers=0, progress=False)
resume_s = time.perf_counter() - t0
assert s.n_skipped == len(runs) and s.n_recorded == 0, s
rss_before_report = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
t0 = time.perf_counter()
files = write_study_report(out)
report_s = time.perf_counter() - t0
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
db_mb = (out / "runs.sqlite").stat().st_size / 1e6
print(json.dumps({"runs": len(runs), "write_s": write_s, "resume_s": resume_s, "report_s": report_s,
                  "peak_rss_mb": peak, "rss_before_report_mb": rss_before_report, "db_mb": db_mb,
                  "files": [Path(f).name for f in files]}))
"""


def _child(code: str, args: list[str], threads: int) -> dict:
    env = dict(os.environ, NUMBA_NUM_THREADS=str(threads), OMP_NUM_THREADS="1")
    cp = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, timeout=3600)
    if cp.returncode != 0:
        raise SystemExit(f"benchmark child failed:\n{cp.stderr}")
    return json.loads(cp.stdout.strip().splitlines()[-1])


def main() -> None:
    """Run the sections asked for; print a table or one JSON object."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--study", default="margin_vs_accel", help="shipped study or TOML file (throughput)")
    ap.add_argument("--threads", type=int, default=1, help="numba threads of each child process")
    ap.add_argument("--repeats", type=int, default=3, help="timings per mode (the best is reported)")
    ap.add_argument("--scale-runs", type=int, default=100_000, help="runs of the synthetic scale study")
    ap.add_argument("--section", choices=("throughput", "scale", "all"), default="all")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", help="also write the JSON object to this file")
    args = ap.parse_args()
    res: dict = {"study": args.study, "threads": args.threads}
    if args.section in ("throughput", "all"):
        rows = {m: _child(_THROUGHPUT, [m, args.study, str(args.repeats)], args.threads)
                for m in ("fly", "inline", "pool")}
        res["throughput"] = rows
        res["ratio_inline_to_fly"] = rows["inline"]["flights_per_s"] / rows["fly"]["flights_per_s"]
        res["ratio_pool_to_fly"] = rows["pool"]["flights_per_s"] / rows["fly"]["flights_per_s"]
        res["inline_flights_per_s_per_core"] = rows["inline"]["flights_per_s"] / args.threads
        # what batching can save is planning and generation: with simulation and metrics (run once per
        # flight in both modes) taking no time at all, the in-process ratio would be this
        f, b = rows["fly"], rows["inline"]
        res["ratio_ceiling_free_sim_and_metrics"] = (f["wall_s"] - f["sim_and_metrics_s"]) / \
            (b["wall_s"] - b["sim_and_metrics_s"])
    if args.section in ("scale", "all"):
        res["scale"] = _child(_SCALE, [str(args.scale_runs)], args.threads)
    if args.json:
        sys.stdout.write(json.dumps(res) + "\n")
    else:
        if "throughput" in res:
            print(f"{args.study}, {args.threads} numba thread(s)")
            print(f"{'mode':34s} {'runs':>6s} {'wall s':>8s} {'flights/s':>10s}")
            labels = {"fly": "loop of quadopt.fly (one process)", "inline": "study run --workers 0 (batched)",
                      "pool": "study run --workers 1 (batched)"}
            for m, r in res["throughput"].items():
                print(f"{labels[m]:34s} {r['runs']:6d} {r['wall_s']:8.2f} {r['flights_per_s']:10.1f}")
            print(f"batched / loop: {res['ratio_inline_to_fly']:.2f}x in process, {res['ratio_pool_to_fly']:.2f}x "
                  f"on one pool worker; {res['inline_flights_per_s_per_core']:.1f} flights/s per core; the pool "
                  f"worker's own rate (start-up excluded) {res['throughput']['pool']['worker_flights_per_s']:.1f} "
                  f"flights/s")
            f, b = res["throughput"]["fly"], res["throughput"]["inline"]
            print(f"simulation and metrics: {f['sim_and_metrics_s']:.2f} s of the loop, {b['sim_and_metrics_s']:.2f} s "
                  f"batched; were they free, batched / loop would be at most "
                  f"{res['ratio_ceiling_free_sim_and_metrics']:.2f}x")
        if "scale" in res:
            s = res["scale"]
            print(f"\nscale: {s['runs']} runs: write {s['write_s']:.1f} s, resume {s['resume_s']:.1f} s, "
                  f"report {s['report_s']:.1f} s; peak RSS {s['peak_rss_mb']:.0f} MB; database {s['db_mb']:.0f} MB")
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(res, fh, indent=2)


if __name__ == "__main__":
    main()
