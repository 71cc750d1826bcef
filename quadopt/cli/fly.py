"""``quadopt fly``: the whole mission on a shipped or given world."""

from __future__ import annotations

import argparse
import sys

from quadopt.cli import EXIT_FAILED, EXIT_NO_PATH, EXIT_OK
from quadopt.cli._common import (
    add_controller_options,
    add_export_refit_option,
    add_plant_option,
    add_world_options,
    check_export_options,
    export_line,
    parse_params,
    print_json,
    resolution_arg,
    write_export,
)
from quadopt.cli._progress import busy
from quadopt.outputs import safe_stderr


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``fly`` subcommand to the subparsers ``sub``."""
    from quadopt.generation import REPORT_ACCEL_M_S2, TimeAllocation
    from quadopt.pruning import PruningMethod

    p = sub.add_parser("fly", help="plan, generate and fly a mission (default: maze1, A*, minimum snap)",
                       description="World -> planner -> pruning -> trajectory -> closed-loop flight of a "
                                   "simulated Crazyflie 2.0 (the report's geometric controller by default). "
                                   "Exit 0 success, 2 bad input, 3 no path, 4 a flight or generation that failed "
                                   "(collision, divergence, missed goal, infeasible, controller failure).")
    add_world_options(p)
    p.add_argument("--planner", default="astar", help="planner name (default: astar; `quadopt planners`)")
    p.add_argument("--trajectory", default="minsnap",
                   help="generator name: bangbang, minsnap, minjerk, ... (default: minsnap; `quadopt trajectories`)")
    p.add_argument("--accel", type=float, help="the generator's accel: bang-bang's nominal acceleration / minimum "
                   f"snap's acceleration limit, m/s^2 (default: the generator's, the report's {REPORT_ACCEL_M_S2:g})")
    p.add_argument("--times", choices=[t.value for t in TimeAllocation],
                   help="the generator's time allocation (default: the generator's)")
    p.add_argument("--pruning", choices=[m.value for m in PruningMethod], default=PruningMethod.FEWEST.value,
                   help="how the dense path becomes waypoints (default: fewest; greedy is the report's pass)")
    p.add_argument("--planner-param", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="planner parameters (`quadopt planners` lists them), e.g. range=0.5")
    p.add_argument("--trajectory-param", nargs="+", action="extend", default=[], metavar="KEY=VALUE",
                   help="generator parameters (`quadopt trajectories` lists them), e.g. collision=repair "
                        "enforce_feasibility=true")
    add_controller_options(p)
    p.add_argument("--preroll", type=float, default=0.0, metavar="S",
                   help="hover this long at the start before the mission, s (a plant heavier than the model "
                        "then starts at its steady offset; default 0)")
    p.add_argument("--time-limit", type=float, metavar="S",
                   help="planner time budget, s (default: the planner's; A* none, OMPL planners 1)")
    add_plant_option(p)
    p.add_argument("--seed", type=int, default=0, help="seed of sampling planners and motion-capture noise")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="DIR", help="write the report's figures for this flight into the folder DIR "
                   "(created if its parent exists)")
    p.add_argument("--export-crazyflie", metavar="FILE", help="write the trajectory as a Crazyswarm CSV")
    add_export_refit_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Fly the mission and print its summary."""
    from quadopt.outputs import check_files_replaceable, check_output_dir
    from quadopt.pipeline import FlyConfig, FlyStatus, fly

    # every output is checked before the work starts
    if args.plot:
        from quadopt.flight_plots import FIGURE_PATTERNS

        check_output_dir(args.plot, "--plot", create=False, parents=True)
        check_files_replaceable(args.plot, "--plot", patterns=FIGURE_PATTERNS)
    check_export_options(args)
    config = FlyConfig(world=args.world, planner=args.planner, trajectory=args.trajectory, controller=args.controller,
                       accel=args.accel, margin=args.margin, resolution=resolution_arg(args.resolution),
                       times=args.times, pruning=args.pruning, plant=parse_params(args.plant, "--plant"),
                       seed=args.seed, start=None if args.start is None else tuple(args.start),
                       goal=None if args.goal is None else tuple(args.goal), time_limit_s=args.time_limit,
                       preroll_s=args.preroll,
                       planner_params=parse_params(args.planner_param, "--planner-param"),
                       trajectory_params=parse_params(args.trajectory_param, "--trajectory-param"),
                       controller_params=parse_params(args.controller_param, "--controller-param"))
    with busy("quadopt fly"):
        result = fly(config)
    summary = result.summary()
    written = []
    refused = None
    if args.export_crazyflie is not None and result.trajectory is not None:
        if result.status is FlyStatus.SUCCESS:
            fields, refused = write_export(result.trajectory, args, result.world)
            summary.update(fields)
            if refused is not None:
                summary["warnings"].append(refused)
        else:  # a file for the hardware is written only for a mission that flew in simulation
            summary["warnings"].append(
                f"not exported to {args.export_crazyflie}: the mission did not succeed in simulation "
                f"({result.status.value}); `quadopt trajectory --export-crazyflie` exports a trajectory unflown")
    if args.plot:
        from quadopt.flight_plots import write_flight_figures

        check_output_dir(args.plot, "--plot", parents=True)
        figures = write_flight_figures(result, args.plot)
        written.extend(figures)
        summary["figures"] = [str(p) for p in figures]
    warnings = summary["warnings"]
    if args.json:
        print_json(summary)
    else:
        s = summary
        sys.stdout.write(
            f"{s['status']}: {result.message}\n"
            f"world {s['world']}, planner {s['planner']}, trajectory {s['trajectory']}, controller "
            f"{s['controller']}: {s['n_waypoints']} waypoints, flight time {s['flight_time_s']:.2f} s, "
            f"peak acceleration {s['peak_acceleration_m_s2']:.2f} m/s^2\n"
            f"tracking: RMSE {s['position_rmse_m']:.3f} m, max {s['max_position_error_m']:.3f} m, "
            f"min clearance {s['min_clearance_m']:.3f} m, reached goal: {s['reached_goal']}\n")
        for w in warnings:
            if w != refused:  # said once, on stderr, below
                sys.stdout.write(f"warning: {w}\n")
        if "export_crazyflie" in s:
            sys.stdout.write(export_line(s))
        for path in written:
            sys.stdout.write(f"wrote {path}\n")
    if result.status is FlyStatus.NO_PATH:
        safe_stderr.write(f"quadopt fly: no path: {result.message}\n")
        return EXIT_NO_PATH
    if result.status is not FlyStatus.SUCCESS:
        safe_stderr.write(f"quadopt fly: {result.status.value}: {result.message}\n")
        return EXIT_FAILED
    if refused is not None:  # the file asked for was not written
        safe_stderr.write(f"quadopt fly: {refused}\n")
        return EXIT_FAILED
    return EXIT_OK

