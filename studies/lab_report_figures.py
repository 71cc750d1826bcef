"""``quadopt report``'s figures: matplotlib Figure objects from flights and findings (saving is the caller's).

Report colours on the maze figures: hardware-like flight black, simulation green, dense A* path
red, pruned waypoints purple. The margin figure follows what varied: the margin on the x axis,
one colour per controller.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.figure import Figure

from quadopt.pipeline import FlyResult
from quadopt.step import StepResponse
from quadopt.studies.lab_report_extension import ExtensionFindings
from quadopt.studies.lab_report_findings import MarginFindings

__all__ = ["step_figure", "maze_figures", "margin_figure", "extension_figure", "speed_figure", "MAZE_FIGURE_KINDS"]

#: The per-maze figures, in the report's order: (stem, what it shows).
MAZE_FIGURE_KINDS = (("3d", "Crazyflie (hardware-like) vs. simulation"), ("position", "XYZ position"),
                     ("velocity", "Linear velocity"), ("orientation", "Orientation (hardware-like)"),
                     ("angular_velocity", "Angular velocity (hardware-like)"))


def step_figure(nominal: StepResponse, hardware: StepResponse) -> Figure:
    """Figure 1: the ``nominal`` step (with the ideal and linearised responses and its metrics
    marked) and the ``hardware``-like plant's step in black."""
    from quadopt.flight_plots import plot_step_response

    fig = plot_step_response(nominal)
    ax = fig.axes[0]
    a = "xyz".index(hardware.axis)
    ax.plot(hardware.flight.t, hardware.flight.position[:, a], color="black", lw=1.2, label="hardware-like plant")
    ax.legend(loc="lower right", fontsize=8)
    return fig


def _restyle_hw_vs_sim(fig: Any) -> Any:
    """Report colours on a flight_plots figure of (hardware, other=simulation): hardware black, simulation green."""
    for ax in fig.axes:
        lines = ax.get_lines()
        if len(lines) >= 3:
            lines[1].set_label("hardware-like")
            lines[2].set_color("green")
            lines[2].set_label("simulation")
    fig.axes[0].legend(loc="best", fontsize=8)
    return fig


def maze_figures(sim: FlyResult, hardware: FlyResult, captions: tuple[str, ...]) -> list[Figure]:
    """The five figures of one maze (:data:`MAZE_FIGURE_KINDS`: 3D view, position, velocity,
    orientation, angular velocity) of the ``hardware``-like flight against the ``sim``-ulated one,
    titled with ``captions`` (one per kind)."""
    from quadopt.flight_plots import plot_attitude, plot_body_rates, plot_mission, plot_positions, plot_velocities

    h, s = hardware.flight, sim.flight
    fig3d = plot_mission(hardware, other=s, flown_label="hardware-like flight", other_label="simulated flight")
    fig3d.axes[0].set_title(captions[0], fontsize=10)
    return [fig3d,
            _restyle_hw_vs_sim(plot_positions(h, title=captions[1], other=s)),
            _restyle_hw_vs_sim(plot_velocities(h, title=captions[2], other=s)),
            plot_attitude(h, title=captions[3]),
            plot_body_rates(h, title=captions[4])]


def margin_figure(studies: tuple[MarginFindings, ...], threshold_m: float, body_radius_m: float) -> Figure:
    """The margin studies against the margin, one colour per controller: the largest x/y (solid)
    and |z| (dashed) errors over the mazes with the report's ``threshold_m``, and the smallest
    clearance with the body's half-span ``body_radius_m``."""
    fig = Figure(figsize=(9, 3.8), layout="constrained")
    ax_e, ax_c = fig.subplots(1, 2, sharex=True)
    for k, m in enumerate(studies):
        colour = f"C{k}"
        xs = sorted(m.margins)
        ax_e.plot(xs, [m.max_xy_error_m((x,)) for x in xs], "o-", color=colour, label=f"{m.controller}: x/y")
        ax_e.plot(xs, [m.max_z_error_m((x,)) for x in xs], "s--", color=colour, label=f"{m.controller}: |z|")
        tight = [m.tightest((x,)) for x in xs]
        ax_c.plot(xs, [t.min_clearance_m if t is not None else np.nan for t in tight], "o-", color=colour,
                  label=m.controller)
    ax_e.axhline(threshold_m, color="k", lw=0.8, ls=":", label=f"report: x/y under {threshold_m:g} m")
    ax_c.axhline(body_radius_m, color="k", lw=0.8, ls=":", label=f"body half-span {body_radius_m:.3f} m")
    ax_e.set_ylabel("largest tracking error [m]")
    ax_c.set_ylabel("smallest clearance [m]")
    for ax in (ax_e, ax_c):
        ax.set_xlabel("safety margin [m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle("Margin study on the hardware-like plant (max / min over mazes and seeds)", fontsize=10)
    return fig


def extension_figure(found: ExtensionFindings) -> Figure:
    """The extension study ``found`` against the acceleration bound, one colour per generator: the total
    flight time over the mazes and the largest x/y error with the tracking threshold; filled
    markers where the setting is tracked (every maze succeeded within the threshold), open where not."""
    fig = Figure(figsize=(9, 3.8), layout="constrained")
    ax_t, ax_e = fig.subplots(1, 2, sharex=True)
    for k, g in enumerate(found.generators):
        colour = f"C{k}"
        settings = found.settings(g)
        xs = [s.accel_m_s2 for s in settings]
        for ax, ys in ((ax_t, [s.total_flight_time_s for s in settings]),
                       (ax_e, [s.max_xy_error_m for s in settings])):
            ax.plot(xs, ys, "-", color=colour, lw=1.0, label=g)
            for s, y in zip(settings, ys):
                ax.plot([s.accel_m_s2], [y], "o", color=colour, mfc=colour if s.tracked else "none")
    ax_e.axhline(found.threshold_m, color="k", lw=0.8, ls=":", label=f"x/y threshold {found.threshold_m:g} m")
    ax_t.axvline(found.report_accel_m_s2, color="0.5", lw=0.8, ls="--",
                 label=f"report {found.report_accel_m_s2:g} m/s²")
    ax_t.set_ylabel(f"total flight time over {len(found.mazes)} maze(s) [s]")
    ax_e.set_ylabel("largest x/y error [m]")
    for ax in (ax_t, ax_e):
        ax.set_xlabel("acceleration bound [m/s²]")
        ax.set_xscale("log")
        ax.set_xticks(found.accels_m_s2, [f"{a:g}" for a in found.accels_m_s2])
        ax.minorticks_off()
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    fig.suptitle(f"Generators on the hardware-like plant ({found.controller}; filled: tracked within "
                 f"{found.threshold_m:g} m, goal reached, no collision)", fontsize=10)
    return fig


def speed_figure(flown: dict[str, list[tuple[str, FlyResult]]]) -> Figure:
    """Flown speed against time, one panel per maze (``flown``: maze -> (label, flight) per generator)."""
    fig = Figure(figsize=(9, 2.6 * max(1, len(flown))), layout="constrained")
    axes = np.atleast_1d(fig.subplots(max(1, len(flown)), 1, squeeze=False)[:, 0])
    for ax, (world, results) in zip(axes, flown.items()):
        for k, (label, r) in enumerate(results):
            if r.flight is not None:
                ax.plot(r.flight.t, np.linalg.norm(r.flight.velocity, axis=1), color=f"C{k}", lw=1.0, label=label)
        ax.set_title(world, fontsize=9)
        ax.set_ylabel("speed [m/s]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper right")
    axes[-1].set_xlabel("time [s]")
    return fig
