"""A large world: ``quadopt fly`` through a seeded random world of 100,000 small boxes.

    python benchmarks/bench_big_world.py [--blocks 100000] [--seed 0] [--trajectories bangbang minsnap]
                                         [--json] [--out FILE]

The world (50 x 50 x 4 m, boxes 0.04-0.16 m on a side, none within 0.5 m of the start (1, 1, 1.5)
or the goal (49, 49, 1.5)) is written to a temporary file; each generator's mission (A*, 0.2 m
grid, 0.1 m margin) runs as ``quadopt fly --json`` in a fresh process, whose wall time, exit code,
status and peak resident memory (``ru_maxrss`` of the child) are reported.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

START, GOAL = (1.0, 1.0, 1.5), (49.0, 49.0, 1.5)
BOUNDS = (0.0, 50.0, 0.0, 50.0, 0.0, 4.0)


def random_world(n_blocks: int, seed: int) -> dict:
    """A world dict of ``n_blocks`` random boxes clear of the start and the goal."""
    rng = np.random.default_rng(seed)
    lo, hi = np.array(BOUNDS[0::2]), np.array(BOUNDS[1::2])
    blocks: list[dict] = []
    keep_out = np.array([START, GOAL])
    while len(blocks) < n_blocks:
        m = 2 * (n_blocks - len(blocks))
        size = rng.uniform(0.04, 0.16, (m, 3))
        low = rng.uniform(lo, hi - size)
        centre = low + size / 2
        clear = np.min(np.linalg.norm(centre[:, None, :] - keep_out[None], axis=2), axis=1) > 0.5 + size.max(axis=1)
        for a, s in zip(low[clear], size[clear]):
            blocks.append({"extents": [a[0], a[0] + s[0], a[1], a[1] + s[1], a[2], a[2] + s[2]]})
            if len(blocks) == n_blocks:
                break
    return {"bounds": {"extents": list(BOUNDS)}, "blocks": blocks, "start": list(START), "goal": list(GOAL)}


#: ``quadopt`` in a child that reports its own peak resident memory on its last stderr line.
_CHILD = ("import resource, sys\nfrom quadopt.cli import main\ncode = main(sys.argv[1:])\n"
          "sys.stderr.write('\\nMAXRSS_KB %d\\n' % resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)\n"
          "sys.exit(code)\n")


def _fly(world: Path, trajectory: str) -> dict:
    cmd = [sys.executable, "-c", _CHILD, "fly", "--world", str(world), "--trajectory", trajectory,
           "--resolution", "0.2", "--margin", "0.1", "--json"]
    t0 = time.perf_counter()
    r = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    tail = [ln for ln in r.stderr.splitlines() if ln.startswith("MAXRSS_KB ")]
    peak_kb = int(tail[-1].split()[1]) if tail else None
    try:
        s = json.loads(r.stdout)
    except json.JSONDecodeError:
        s = {"status": "no JSON", "message": r.stderr.strip()[-300:]}
    return {"trajectory": trajectory, "exit_code": r.returncode, "wall_s": wall,
            "peak_rss_mb": peak_kb / 1024 if peak_kb is not None else None, "status": s.get("status"),
            "message": s.get("message"), "flight_time_s": s.get("flight_time_s"),
            "planning_time_s": s.get("planning_time_s"), "trajectory_time_s": s.get("trajectory_time_s"),
            "max_position_error_m": s.get("max_position_error_m"), "min_clearance_m": s.get("min_clearance_m")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--blocks", type=int, default=100_000, help="boxes in the world (default 100000)")
    ap.add_argument("--seed", type=int, default=0, help="seed of the world")
    ap.add_argument("--trajectories", nargs="+", default=["bangbang", "minsnap"], help="generators flown")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--out", help="also write the JSON object to this file")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        world = Path(tmp) / f"random_{args.blocks}.json"
        world.write_text(json.dumps(random_world(args.blocks, args.seed)))
        rows = [_fly(world, t) for t in args.trajectories]
    result = {"blocks": args.blocks, "seed": args.seed, "runs": rows}
    if args.out:
        Path(args.out).write_text(json.dumps(result, indent=1))
    if args.json:
        print(json.dumps(result))
        return
    print(f"{args.blocks} boxes (seed {args.seed}); peak RSS of each quadopt fly process")
    print("| trajectory | exit | status | wall [s] | peak RSS [MB] | planning [s] | generation [s] | flight [s] |")
    print("|---|---|---|---|---|---|---|---|")
    for r in rows:
        def f(v: object, fmt: str) -> str:
            return format(v, fmt) if isinstance(v, (int, float)) else "n/a"
        print(f"| {r['trajectory']} | {r['exit_code']} | {r['status']} | {r['wall_s']:.1f} | "
              f"{f(r['peak_rss_mb'], '.0f')} | {f(r['planning_time_s'], '.2f')} | {f(r['trajectory_time_s'], '.2f')} "
              f"| {f(r['flight_time_s'], '.1f')} |")


if __name__ == "__main__":
    main()
