"""``quadopt trajectory``: a trajectory through waypoints from a JSON file, with any generator."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from quadopt.cli import EXIT_FAILED
from quadopt.cli._common import (add_export_refit_option, check_export_options, export_line, parse_params,
                                 print_json, resolution_arg, write_export)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``trajectory``."""
    p = sub.add_parser("trajectory", help="generate a trajectory through waypoints from a JSON file",
                       description="Generate a trajectory through the waypoints of FILE.json (a list of "
                       "[x, y, z] in m) with a registered generator (`quadopt trajectories` lists them) and "
                       "print duration_s, generation_time_s (imports and one-time compilation excluded) and "
                       "n_segments. Exit 0 success, 4 generation failed (collision, infeasible), 2 bad input.")
    p.add_argument("--waypoints", required=True, metavar="FILE.json", help="JSON list of [x, y, z], m")
    p.add_argument("--generator", default="minsnap", help="registered generator name (default: minsnap)")
    p.add_argument("--accel", type=float,
                   help="m/s^2: bang-bang's nominal acceleration, minimum snap/jerk's acceleration limit "
                        "(default: the generator's, the report's 1.5)")
    p.add_argument("--times", choices=("heuristic", "optimised"),
                   help="segment time allocation (default: the generator's, heuristic)")
    p.add_argument("--yaw", type=float, default=0.0, help="constant yaw, rad (default: 0)")
    p.add_argument("--param", nargs="+", default=[], metavar="KEY=VALUE",
                   help="other generator parameters (`quadopt trajectories` lists them), e.g. collision=repair")
    p.add_argument("--world", help="shipped world name or JSON file: check and keep the trajectory "
                   "collision-free against its obstacles inflated by --margin")
    p.add_argument("--resolution", type=float, nargs="+", metavar="R",
                   help="grid resolution with --world, m (default: world file, else 0.125)")
    p.add_argument("--margin", type=float, help="safety margin with --world, m (default: world file, else 0.3)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--export-crazyflie", metavar="FILE", help="write the trajectory as a Crazyswarm CSV")
    add_export_refit_option(p)
    p.set_defaults(func=_trajectory)


def load_waypoints(path: str) -> Any:
    """Waypoints (n, 3), m, from a JSON file holding a list of [x, y, z].

    Raises:
        TrajectoryError: missing or unreadable file, malformed JSON, wrong shape, non-finite value.
    """
    import numpy as np

    from quadopt.errors import TrajectoryError
    from quadopt.generation import check_waypoints

    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise TrajectoryError(f"--waypoints {path}: cannot read the file ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise TrajectoryError(f"--waypoints {path}: not valid JSON ({exc})") from None
    rule = f"--waypoints {path}: must be a JSON list of [x, y, z] numbers"
    if not isinstance(data, list):
        raise TrajectoryError(f"{rule}, got {json.dumps(data)[:60]}")
    for i, item in enumerate(data):
        if not isinstance(item, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 for v in item):
            raise TrajectoryError(f"{rule}; item {i} is {json.dumps(item)[:60]}")
    try:
        w = np.asarray(data, dtype=float) if data else np.zeros((0, 3))
    except ValueError:  # rows of different lengths
        raise TrajectoryError(f"{rule}; its items have different lengths") from None
    try:
        return check_waypoints(w)
    except TrajectoryError as exc:
        raise TrajectoryError(f"--waypoints {path}: {exc}") from None


def _trajectory(args: argparse.Namespace) -> int:

    from quadopt import plugin
    from quadopt.flatness import check_feasibility

    check_export_options(args)  # before generation
    waypoints = load_waypoints(args.waypoints)
    params = parse_params(args.param)
    params.update({k: v for k, v in (("accel", args.accel), ("times", args.times)) if v is not None})
    generator = plugin.create(plugin.TRAJECTORIES, args.generator, **params)
    grid = None
    if args.world is not None:
        from quadopt.occupancy import OccupancyGrid
        from quadopt.planning import REPORT_MARGIN_M, REPORT_RESOLUTION_M
        from quadopt.world import load_world

        world = load_world(args.world)
        res = resolution_arg(args.resolution)
        res = res if res is not None else (world.resolution if world.resolution is not None else REPORT_RESOLUTION_M)
        margin = args.margin if args.margin is not None else (world.margin if world.margin is not None
                                                               else REPORT_MARGIN_M)
        grid = OccupancyGrid.build(world, res, margin)
    # one-time work (lazy imports, first calls) before the timed call; generators load the grid's
    # compiled kernels themselves before their clock starts
    generator.generate(waypoints[:2], grid=None, yaw=args.yaw)
    result = generator.generate(waypoints, grid=grid, yaw=args.yaw)

    out: dict[str, Any] = {
        "status": result.status.value, "generator": args.generator, "message": result.message,
        "n_waypoints": int(waypoints.shape[0]), "n_segments": int(waypoints.shape[0] - 1),
        "generation_time_s": result.generation_time_s, "iterations": result.iterations,
        "n_repairs": result.n_repairs, "time_scale": result.time_scale,
        "feasibility_violations": list(result.feasibility_violations),
    }
    traj = result.trajectory
    if traj is not None:
        report = check_feasibility(traj)
        out.update(duration_s=traj.duration, n_pieces=traj.n_segments, degree=traj.degree,
                   peak_speed_m_s=traj.peak_norm(1), peak_acceleration_m_s2=traj.peak_norm(2),
                   max_thrust_n=report.max_thrust_n, max_tilt_rad=report.max_tilt_rad,
                   max_body_rate_rad_s=report.max_body_rate_rad_s)
        if args.export_crazyflie is not None:
            out.update(write_export(traj, args))
    if args.json:
        print_json(out)
    elif traj is not None:
        print(f"{args.generator}: {result.status.value}, duration_s {out['duration_s']:.3f}, "
              f"generation_time_s {out['generation_time_s']:.6f}, n_segments {out['n_segments']} "
              f"({out['n_pieces']} pieces of degree {out['degree']}), peak speed {out['peak_speed_m_s']:.3f} m/s, "
              f"peak acceleration {out['peak_acceleration_m_s2']:.3f} m/s^2")
        print(f"  {result.message}")
        if "export_crazyflie" in out:
            sys.stdout.write("  " + export_line(out))
    if not result.success:
        sys.stderr.write(f"quadopt trajectory: {result.status.value}: {result.message}\n")
        return EXIT_FAILED
    return 0
