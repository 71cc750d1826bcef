"""``quadopt trajectory``: a trajectory through waypoints from a JSON file, with any generator."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from typing import Any

from quadopt.cli import EXIT_FAILED, EXIT_OK
from quadopt.cli._common import (
    add_export_refit_option,
    add_world_options,
    check_export_options,
    export_line,
    parse_params,
    print_json,
    resolution_arg,
    write_export,
)
from quadopt.outputs import safe_stderr


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``trajectory`` to the subparsers ``sub``."""
    from quadopt.generation import REPORT_ACCEL_M_S2, TimeAllocation

    p = sub.add_parser("trajectory", help="generate a trajectory through waypoints from a JSON file",
                       description="Generate a trajectory through the waypoints of FILE.json (a list of "
                       "[x, y, z] in m, or the object `quadopt plan --json` prints; - reads standard input) with a "
                       "registered generator (`quadopt trajectories` lists them) and print duration_s, "
                       "generation_time_s (imports and one-time compilation excluded) and n_segments. Exit 0 "
                       "success, 4 generation failed (collision, infeasible), 2 bad input.")
    p.add_argument("--waypoints", required=True, metavar="FILE.json",
                   help="JSON list of [x, y, z] (m), or `quadopt plan --json` output; - for standard input")
    p.add_argument("--generator", default="minsnap", help="registered generator name (default: minsnap)")
    p.add_argument("--accel", type=float,
                   help="m/s^2: bang-bang's nominal acceleration, minimum snap/jerk's acceleration limit "
                        f"(default: the generator's, the report's {REPORT_ACCEL_M_S2:g})")
    p.add_argument("--times", choices=[t.value for t in TimeAllocation],
                   help="segment time allocation (default: the generator's)")
    p.add_argument("--yaw", type=float, default=0.0, help="constant yaw, rad (default: 0)")
    p.add_argument("--param", "--trajectory-param", dest="param", nargs="+", action="extend", default=[],
                   metavar="KEY=VALUE",
                   help="other generator parameters (`quadopt trajectories` lists them), e.g. collision=repair (also "
                        "--trajectory-param, as quadopt fly names it)")
    add_world_options(p, default_world=None, query=False)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--export-crazyflie", metavar="FILE", help="write the trajectory as a Crazyswarm CSV")
    add_export_refit_option(p)
    p.set_defaults(func=_trajectory)


def load_waypoints(path: str) -> tuple[Any, dict[str, Any]]:
    """Waypoints (n, 3), m, from the JSON file ``path`` (``-``: standard input) holding a list of [x, y, z] or the
    object ``quadopt plan --json`` prints (its ``waypoints``), and the grid that plan was made on
    (its ``world`` name, ``margin``, m, and ``resolution``, m; empty for a plain list).

    Raises:
        TrajectoryError: missing or unreadable file, malformed or too deeply nested JSON, a plan that
            was not solved, wrong shape, non-finite value.
    """
    import numpy as np

    from quadopt.errors import TrajectoryError
    from quadopt.generation import check_waypoints
    from quadopt.jsonable import read_json

    data = read_json(path, "--waypoints", TrajectoryError)
    label = "standard input" if path == "-" else path
    planned: dict[str, Any] = {}
    if isinstance(data, dict) and "waypoints" in data:  # the output of `quadopt plan --json`
        if data.get("status") not in (None, "solved"):
            raise TrajectoryError(f"--waypoints {label}: the plan holds no waypoints (its status is "
                                  f"{data.get('status')!r}: {data.get('message', '')})")
        planned = {k: data[k] for k in ("world", "margin", "resolution") if data.get(k) is not None}
        data = data["waypoints"]
    rule = f"--waypoints {label}: must be a JSON list of [x, y, z] numbers (or `quadopt plan --json` output)"
    if not isinstance(data, list):
        raise TrajectoryError(f"{rule}, got {json.dumps(data)[:60]}")
    for i, item in enumerate(data):
        if not isinstance(item, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                 for v in item):
            raise TrajectoryError(f"{rule}; item {i} is {json.dumps(item)[:60]}")
    try:
        w = np.asarray(data, dtype=float) if data else np.zeros((0, 3))
    except (ValueError, OverflowError):  # rows of different lengths, or huge integers
        raise TrajectoryError(f"{rule}; its items have different lengths or values out of range") from None
    try:
        return check_waypoints(w), planned
    except TrajectoryError as exc:
        raise TrajectoryError(f"--waypoints {label}: {exc}") from None


def _trajectory(args: argparse.Namespace) -> int:
    from quadopt.errors import ParameterError
    from quadopt.flatness import check_feasibility
    from quadopt.generation import FALLBACK_WARNING
    from quadopt.pipeline import make_generator

    if args.world is None:
        unused = [o for o, v in (("--resolution", args.resolution), ("--margin", args.margin)) if v is not None]
        if unused:
            raise ParameterError(f"{' and '.join(unused)} {'has' if len(unused) == 1 else 'have'} no effect without "
                                 "--world; give --world to check the trajectory against its obstacles")
    check_export_options(args)  # before generation
    waypoints, planned = load_waypoints(args.waypoints)
    params = parse_params(args.param)
    twice = sorted({"accel", "times"} & set(params))
    if twice:
        raise ParameterError(f"--param {', '.join(twice)}: use --{' and --'.join(twice)} instead (one route)")
    params.update({k: v for k, v in (("accel", args.accel), ("times", args.times)) if v is not None})
    generator = make_generator(args.generator, **params)
    grid = None
    if args.world is not None:
        from quadopt.planning import PlanningProblem
        from quadopt.world import load_world

        # the grid `quadopt plan` and `quadopt fly` build for this start and goal (same defaults,
        # same bounds-margin relaxation), so a plan from `quadopt plan` is judged by the same rule
        # a plan file's path is judged on the grid it was planned on, unless --margin / --resolution say otherwise
        world = load_world(args.world)
        if planned and planned.get("world") != world.name:
            logging.getLogger(__name__).warning(
                "trajectory: the plan was made on world %r, not %r: its margin and resolution are not used",
                planned.get("world"), world.name)
            planned = {}
        margin = args.margin if args.margin is not None else planned.get("margin")
        resolution = resolution_arg(args.resolution) if args.resolution is not None else planned.get("resolution")
        if isinstance(resolution, list):
            resolution = tuple(resolution)
        problem = PlanningProblem.from_world(world, start=waypoints[0], goal=waypoints[-1],
                                             resolution=resolution, margin=margin)
        grid = problem.grid
    # one-time work (lazy imports, first calls) before the timed call; generators load the grid's
    # compiled kernels themselves before their clock starts
    generator.generate(waypoints[:2], grid=None, yaw=args.yaw)
    result = generator.generate(waypoints, grid=grid, yaw=args.yaw)

    out: dict[str, Any] = {
        "status": result.status.value, "generator": args.generator, "message": result.message,
        "params": dict(generator.params),
        "n_waypoints": int(waypoints.shape[0]), "n_segments": int(waypoints.shape[0] - 1),
        "generation_time_s": result.generation_time_s, "iterations": result.iterations,
        "n_repairs": result.n_repairs, "time_scale": result.time_scale, "fallback": result.fallback,
        "feasibility_violations": list(result.feasibility_violations),
    }
    traj = result.trajectory
    refused = None
    if traj is not None:
        report = check_feasibility(traj)
        out.update(duration_s=traj.duration, n_pieces=traj.n_segments, degree=traj.degree,
                   peak_speed_m_s=traj.peak_norm(1), peak_acceleration_m_s2=traj.peak_norm(2),
                   max_thrust_n=report.max_thrust_n, max_tilt_rad=report.max_tilt_rad,
                   max_body_rate_rad_s=report.max_body_rate_rad_s)
        if args.export_crazyflie is not None:
            fields, refused = write_export(traj, args, None if grid is None else grid.world)
            out.update(fields)
            if refused is not None:
                out["warnings"] = [refused]
            elif fields.get("export_crazyflie_refit") and grid is None:
                out["warnings"] = [f"the refit written to {args.export_crazyflie} (up to "
                                   f"{fields['export_crazyflie_max_deviation_m']:.3g} m from the trajectory) was not "
                                   "checked against obstacles: give --world to check it"]
    if args.json:
        print_json(out)
    elif traj is not None:
        sys.stdout.write(
            f"{args.generator}: {result.status.value}, duration_s {out['duration_s']:.3f}, "
            f"generation_time_s {out['generation_time_s']:.6f}, n_segments {out['n_segments']} "
            f"({out['n_pieces']} pieces of degree {out['degree']}), peak speed {out['peak_speed_m_s']:.3f} m/s, "
            f"peak acceleration {out['peak_acceleration_m_s2']:.3f} m/s^2\n  {result.message}\n")
        if result.fallback:
            sys.stdout.write(f"warning: {args.generator} {FALLBACK_WARNING}: {result.fallback}\n")
        for v in result.feasibility_violations:
            sys.stdout.write(f"warning: feasibility: {v}\n")
        if "export_crazyflie" in out:
            sys.stdout.write("  " + export_line(out))
        for w in out.get("warnings", []):
            if w != refused:  # said once, on stderr, below
                sys.stdout.write(f"warning: {w}\n")
    if not result.success:
        safe_stderr.write(f"quadopt trajectory: {result.status.value}: {result.message}\n")
        return EXIT_FAILED
    if refused is not None:  # the file asked for was not written
        safe_stderr.write(f"quadopt trajectory: {refused}\n")
        return EXIT_FAILED
    return EXIT_OK
