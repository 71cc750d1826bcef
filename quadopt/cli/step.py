"""``quadopt step``: a step response, like the report's Figure 1."""

from __future__ import annotations

import argparse
import math
import sys

from quadopt.cli import EXIT_FAILED, EXIT_OK
from quadopt.cli._common import add_controller_options, add_plant_option, check_figure_file, parse_params, print_json
from quadopt.outputs import safe_stderr


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``step`` subcommand to the subparsers ``sub``."""
    p = sub.add_parser("step", help="simulate a step response (default: the report's controller)",
                       description="Hover at --start, then step --size metres along --axis; report rise "
                                   "time (10-90 %), settling time (2 % band), overshoot (all three against the "
                                   "response's final value, as python-control's step_info) and the steady-state "
                                   "error (the final value against the command). "
                                   "Exit 0 settled, 2 bad input, 4 a response that did not settle or a flight "
                                   "that diverged.")
    p.add_argument("--axis", choices=("x", "y", "z"), default="y", help="step axis (default: y)")
    p.add_argument("--size", type=float, default=1.0, metavar="METRES", help="step size, m (default: 1)")
    p.add_argument("--duration", type=float, default=8.0, metavar="S", help="simulated time, s (default: 8)")
    p.add_argument("--start", type=float, nargs=3, default=(0.0, 0.0, 1.0), metavar=("X", "Y", "Z"),
                   help="hover position before the step, m (default: 0 0 1)")
    add_plant_option(p)
    add_controller_options(p)
    p.add_argument("--seed", type=int, default=0, help="motion-capture noise seed")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--plot", metavar="FILE", help="write the step-response figure (PNG, PDF, SVG)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the step experiment and print its characteristics."""
    from quadopt.pipeline import make_controller
    from quadopt.step import step_response
    from quadopt.vehicle import make_plant

    check_figure_file(args.plot)
    overrides = parse_params(args.plant, "--plant")
    plant = make_plant(**overrides)
    controller = make_controller(args.controller, **parse_params(args.controller_param, "--controller-param"))
    r = step_response(axis=args.axis, size=args.size, duration=args.duration, plant=plant, controller=controller,
                      start=tuple(args.start), seed=args.seed)
    i = r.info
    out = {
        "axis": r.axis, "size_m": r.size_m, "duration_s": args.duration, "status": r.status.value,
        "message": r.message, "flight_status": r.flight.status.value, "controller": args.controller,
        "controller_params": dict(controller.params),
        "rise_time_s": i.rise_time_s, "settling_time_s": i.settling_time_s, "overshoot_pct": i.overshoot_pct,
        "peak_time_s": i.peak_time_s, "final_value_m": i.final_value,
        "steady_state_error_m": i.steady_state_error_m, "steady_state_error_pct": i.steady_state_error_pct,
        "ideal": {"rise_time_s": r.ideal.rise_time_s, "settling_time_s": r.ideal.settling_time_s,
                  "overshoot_pct": r.ideal.overshoot_pct},
        "linearised": {"rise_time_s": r.linear.rise_time_s, "settling_time_s": r.linear.settling_time_s,
                       "overshoot_pct": r.linear.overshoot_pct},
        "plant": overrides,
    }
    if args.plot:
        from quadopt.flight_plots import plot_step_response
        from quadopt.outputs import save_figure

        save_figure(plot_step_response(r), args.plot, dpi=120)
        out["plot"] = args.plot
    if args.json:
        print_json(out)
    elif r.success:
        sys.stdout.write(
            f"step {r.size_m:g} m in {r.axis}: rise {i.rise_time_s:.3f} s, settling {i.settling_time_s:.3f} s, "
            f"overshoot {i.overshoot_pct:.2f} % (against its final value); steady-state error "
            f"{i.steady_state_error_m:+.4f} m ({i.steady_state_error_pct:+.2f} % of the command)\n")
        if math.isfinite(r.ideal.rise_time_s):  # the PD models exist for controllers with se3's gains
            sys.stdout.write(
                f"ideal s^2+Kd s+Kp: rise {r.ideal.rise_time_s:.3f} s, settling {r.ideal.settling_time_s:.3f} s; "
                f"linearised with attitude loop: rise {r.linear.rise_time_s:.3f} s, settling "
                f"{r.linear.settling_time_s:.3f} s\n")
    else:
        sys.stdout.write(f"step {r.size_m:g} m in {r.axis}: {r.status.value}\n")
    if args.plot and not args.json:
        sys.stdout.write(f"wrote {args.plot}\n")
    if not r.success:
        safe_stderr.write(f"quadopt step: {r.status.value}: {r.message}\n")
        return EXIT_FAILED
    return EXIT_OK
