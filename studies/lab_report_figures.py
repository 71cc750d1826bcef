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
from quadopt.studies.lab_report_findings import MarginFindings

__all__ = ["step_figure", "maze_figures", "margin_figure", "MAZE_FIGURE_KINDS"]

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
