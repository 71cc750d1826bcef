"""``quadopt plan``: plan a path on a world with a registered planner and prune it."""

from __future__ import annotations

import argparse
import logging
import sys

from quadopt.cli import EXIT_NO_PATH, EXIT_OK
from quadopt.cli._common import (
    add_world_options,
    check_figure_file,
    input_files,
    parse_params,
    print_json,
    resolution_arg,
)
from quadopt.cli._progress import busy
from quadopt.outputs import safe_stderr

logger = logging.getLogger(__name__)


def register(sub: argparse._SubParsersAction) -> None:
    """Add ``plan`` to the subparsers ``sub``."""
    from quadopt.pruning import PruningMethod

    p = sub.add_parser("plan", help="plan a collision-free path and prune it to waypoints",
                       description="Plan from start to goal on a world with a registered planner "
                       "(`quadopt planners` lists them), then prune the path to line-of-sight "
                       "waypoints. `quadopt plan --json > plan.json` feeds `quadopt trajectory --waypoints "
                       "plan.json`. Exit 0 solved, 3 no path, 2 bad input.")
    add_world_options(p)
    p.add_argument("--planner", default="astar", help="registered planner name (default: astar)")
    p.add_argument("--time-limit", type=float, metavar="S",
                   help="planning time limit, s (default: the planner's; A* none, OMPL planners 1)")
    p.add_argument("--seed", type=int, help="random seed of a sampling planner (default: its own, 0); a planner "
                   "without one (astar) ignores it with a warning")
    p.add_argument("--pruning", choices=[m.value for m in PruningMethod], default=PruningMethod.FEWEST.value,
                   help="how the dense path becomes waypoints (default: fewest; greedy is the report's pass)")
    p.add_argument("--param", "--planner-param", dest="param", nargs="+", action="extend", default=[],
                   metavar="KEY=VALUE",
                   help="planner parameters (`quadopt planners` lists them), e.g. range=0.5 (also --planner-param, "
                        "as quadopt fly names it)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE", help="write a 3D view of the world, path and waypoints")
    p.set_defaults(func=_plan)


def _plan(args: argparse.Namespace) -> int:
    import numpy as np

    from quadopt import plugin
    from quadopt.errors import ParameterError
    from quadopt.pipeline import plan
    from quadopt.planning import PlanningProblem
    from quadopt.world import load_world

    check_figure_file(args.plot, inputs=input_files(args))
    if args.time_limit is not None and not args.time_limit > 0:
        raise ParameterError(f"--time-limit must be > 0 s, got {args.time_limit}")
    world = load_world(args.world)
    ignored = []
    if args.seed is not None and not plugin.load(plugin.PLANNERS, args.planner).spec.has_param("seed"):
        ignored.append(f"--seed {args.seed} has no effect: planner {args.planner!r} takes no seed")
    problem = PlanningProblem.from_world(world, start=args.start, goal=args.goal,
                                         resolution=resolution_arg(args.resolution), margin=args.margin)
    problem.require_motion()  # as fly refuses it: a plan of no length gives no trajectory
    params = parse_params(args.param)
    routed = {"seed": "--seed", "time_limit_s": "--time-limit", "pruning": "--pruning"}
    twice = sorted(set(routed) & set(params))
    if twice:
        raise ParameterError(f"--param {', '.join(twice)}: give {', '.join(routed[k] for k in twice)} instead "
                             "(one parameter, one route)")
    with busy(f"quadopt plan ({args.planner})"):
        result = plan(problem, args.planner, time_limit_s=args.time_limit, seed=args.seed, pruning=args.pruning,
                      **params)
    if args.plot:
        from quadopt.outputs import save_figure
        from quadopt.plots import plot_plan

        save_figure(plot_plan(world, result, problem.grid), args.plot, dpi=120)
    grid = problem.grid
    res = grid.resolution
    waypoints = result.waypoints
    assert waypoints is not None  # plan() prunes: every result it returns has its waypoints
    out = {
        "status": result.status.value, "planner": args.planner, "world": world.name,
        "message": result.message,
        "resolution": float(res[0]) if np.all(res == res[0]) else res.tolist(), "margin": grid.margin,
        "bounds_margin": {"lower": grid.bounds_margin_lower, "upper": grid.bounds_margin_upper},
        "start": problem.start, "goal": problem.goal, "pruning": result.pruning,
        "path_length_m": result.path_length_m, "pruned_length_m": result.pruned_length_m,
        "n_waypoints": int(waypoints.shape[0]), "planning_time_s": result.planning_time_s,
        "pruning_time_s": result.pruning_time_s, "expansions": result.expansions,
        "graph_vertices": result.graph_vertices, "path": result.path, "waypoints": waypoints,
    }
    if ignored:
        out["warnings"] = ignored
    if args.json:
        print_json(out)
    for w in [] if args.json else ignored:
        sys.stdout.write(f"warning: {w}\n")
    if not args.json and result.success:
        sys.stdout.write(f"{args.planner} on {world.name}: solved, path {result.path_length_m:.3f} m "
                         f"({result.path.shape[0]} points), pruned {result.pruned_length_m:.3f} m "
                         f"({waypoints.shape[0]} waypoints), {result.planning_time_s * 1e3:.1f} ms"
                         + (f", {result.expansions} expansions" if result.expansions is not None else "") + "\n")
        for w in waypoints:
            sys.stdout.write("  " + " ".join(f"{v:8.3f}" for v in w) + "\n")
    if args.plot and not args.json:
        sys.stdout.write(f"wrote {args.plot}\n")
    if not result.success:
        safe_stderr.write(f"quadopt plan: no path: {result.message}\n")
        return EXIT_NO_PATH
    return EXIT_OK
