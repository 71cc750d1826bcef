"""Figures of flights: the step response (report Figure 1), the maze views (Figures 2, 4, 6) and
time histories (Figures 3, 5, 7-10).

Functions take result objects and return :class:`matplotlib.figure.Figure` objects built
without pyplot, so importing this module changes no global matplotlib state (a notebook's
backend stays as it is) and no screen is needed; callers save or show them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.figure import Figure
from scipy.spatial.transform import Rotation

from quadopt.pipeline import FlyResult
from quadopt.plots import plot_plan
from quadopt.sim import Flight
from quadopt.step import AXES, StepResponse

__all__ = ["plot_step_response", "plot_mission", "plot_positions", "plot_velocities", "plot_attitude",
           "plot_body_rates", "write_flight_figures"]

_AXIS_NAMES = ("x", "y", "z")


def plot_step_response(resp: StepResponse) -> Figure:
    """The step response with the reference, the ideal second-order and the linearised responses."""
    f = resp.flight
    a = AXES[resp.axis]
    fig = Figure(figsize=(7, 4), constrained_layout=True)
    ax = fig.subplots()
    ax.plot(f.t, f.ref_position[:, a], "k--", lw=1, label="reference")
    ax.plot(f.t, f.position[:, a], "C0", lw=2, label="simulated")
    ax.plot(f.t, resp.ideal_response, "C2:", lw=1.5, label=r"ideal $s^2 + K_d s + K_p$")
    if resp.axis != "z":
        ax.plot(f.t, resp.linear_response, "C1-.", lw=1, label="linearised with attitude loop")
    i = resp.info
    ax.set_title(f"Step of {resp.size_m:g} m in {resp.axis}: rise {i.rise_time_s:.2f} s, settling "
                 f"{i.settling_time_s:.2f} s, overshoot {i.overshoot_pct:.1f} %")
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{resp.axis} [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return fig


def _three_axes(t: np.ndarray, actual: np.ndarray, ref: np.ndarray | None, ylabel: str, title: str,
                labels: tuple[str, str] = ("flown", "reference"), extra: list[tuple[np.ndarray, str]] | None = None
                ) -> Figure:
    fig = Figure(figsize=(8, 7), constrained_layout=True)
    axes = fig.subplots(3, 1, sharex=True)
    for k, ax in enumerate(axes):
        if ref is not None:
            ax.plot(t, ref[:, k], "r--", lw=1, label=labels[1])
        ax.plot(t, actual[:, k], "k", lw=1.5, label=labels[0])
        for series, name in extra or []:
            ax.plot(t, series[:, k], lw=1, label=name)
        ax.set_ylabel(f"{_AXIS_NAMES[k]} {ylabel}")
        ax.grid(alpha=0.3)
    axes[0].legend(loc="best")
    axes[0].set_title(title)
    axes[-1].set_xlabel("time [s]")
    return fig


def plot_positions(flight: Flight, title: str = "Position", other: Flight | None = None,
                   other_label: str = "simulation") -> Figure:
    """x, y, z against the reference (and against a second flight, e.g. simulation vs hardware)."""
    extra = [(_resampled(other, flight.t, other.position), other_label)] if other is not None else None
    return _three_axes(flight.t, flight.position, flight.ref_position, "[m]", title, extra=extra)


def plot_velocities(flight: Flight, title: str = "Linear velocity", other: Flight | None = None,
                    other_label: str = "simulation") -> Figure:
    """Velocity per axis against the reference's."""
    extra = [(_resampled(other, flight.t, other.velocity), other_label)] if other is not None else None
    return _three_axes(flight.t, flight.velocity, flight.ref_velocity, "[m/s]", title, extra=extra)


def plot_attitude(flight: Flight, title: str = "Orientation") -> Figure:
    """Roll, pitch, yaw (rad) flown and commanded."""
    flown = Rotation.from_quat(flight.attitude).as_euler("xyz")
    cmd = Rotation.from_quat(flight.attitude_cmd).as_euler("xyz")
    fig = _three_axes(flight.t, flown, cmd, "[rad]", title, labels=("flown", "commanded"))
    for ax, name in zip(fig.axes, ("roll", "pitch", "yaw")):
        ax.set_ylabel(f"{name} [rad]")
    return fig


def plot_body_rates(flight: Flight, title: str = "Angular velocity") -> Figure:
    """Body rates (rad/s) flown and commanded."""
    fig = _three_axes(flight.t, flight.body_rates, flight.body_rate_cmd, "[rad/s]", title,
                      labels=("flown", "commanded"))
    for ax, name in zip(fig.axes, ("p", "q", "r")):
        ax.set_ylabel(f"{name} [rad/s]")
    return fig


def _resampled(flight: Flight, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, flight.t, values[:, k]) for k in range(values.shape[1])])


def plot_mission(result: FlyResult, other: Flight | None = None, flown_label: str = "flown",
                 other_label: str = "simulation") -> Figure:
    """3D maze view: boxes, dense path (red), pruned waypoints (purple), flown path (black; a second
    flight, e.g. the simulation beside hardware, in green)."""
    fig = plot_plan(result.world, result.plan, grid=result.problem.grid)
    ax = fig.axes[0]
    if other is not None:
        ax.plot(*other.position.T, color="green", lw=1.2, label=other_label)
    if result.flight is not None:
        ax.plot(*result.flight.position.T, color="black", lw=1.2, label=flown_label)
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title(f"{result.config.trajectory} on {result.world.name} ({result.config.planner}): "
                 f"{result.status.value}", fontsize=10)
    return fig


def write_flight_figures(result: FlyResult, out_dir: Path | str, prefix: str = "") -> list[Path]:
    """Write the report's figures for one mission into ``out_dir``; returns the files written.

    The 3D view always; position, velocity, orientation and angular velocity when it was flown.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    name = prefix or f"{result.world.name}_{result.config.trajectory}"
    figs = {"3d": plot_mission(result)}
    f = result.flight
    if f is not None:
        figs.update(position=plot_positions(f, f"XYZ position, {name}"),
                    velocity=plot_velocities(f, f"Linear velocity, {name}"),
                    orientation=plot_attitude(f, f"Orientation, {name}"),
                    angular_velocity=plot_body_rates(f, f"Angular velocity, {name}"))
    paths = []
    for kind, fig in figs.items():
        p = out / f"{name}_{kind}.png"
        fig.savefig(p, dpi=110)
        paths.append(p)
    return paths
