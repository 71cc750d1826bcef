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

from quadopt.errors import expect_type
from quadopt.metrics import first_crossing
from quadopt.outputs import save_figure
from quadopt.pipeline import FlyResult
from quadopt.plots import plot_plan
from quadopt.sim import Flight
from quadopt.step import AXES, StepResponse

__all__ = ["FIGURE_KINDS", "FIGURE_PATTERNS",
           "plot_step_response", "plot_mission", "plot_positions", "plot_velocities", "plot_attitude",
           "plot_body_rates", "write_flight_figures", "figure_prefix"]

_AXIS_NAMES = ("x", "y", "z")


def plot_step_response(resp: StepResponse) -> Figure:
    """The step response with the reference, the ideal second-order and the linearised responses,
    the settling band around the final value, and the rise and settling times marked."""
    expect_type(resp, StepResponse, "plot_step_response: resp")
    f = resp.flight
    a = AXES[resp.axis]
    fig = Figure(figsize=(7, 4), constrained_layout=True)
    ax = fig.subplots()
    ax.plot(f.t, f.ref_position[:, a], "k--", lw=1, label="reference")
    ax.plot(f.t, f.position[:, a], "C0", lw=2, label="simulated")
    if np.all(np.isfinite(resp.ideal_response)):
        ax.plot(f.t, resp.ideal_response, "C2:", lw=1.5, label=r"ideal $s^2 + K_d s + K_p$")
    if resp.axis != "z" and np.all(np.isfinite(resp.linear_response)):
        ax.plot(f.t, resp.linear_response, "C1-.", lw=1, label="linearised with attitude loop")
    i = resp.info
    if resp.success:
        y0, final = float(f.position[0, a]), i.final_value
        band = resp.settling_band * abs(resp.size_m)
        ax.axhspan(final - band, final + band, color="C0", alpha=0.12, label=f"±{100 * resp.settling_band:g} % band")
        frac = (f.position[:, a] - y0) / (final - y0)
        t10, t90 = first_crossing(f.t, frac, 0.1), first_crossing(f.t, frac, 0.9)
        ax.axvspan(t10, t90, color="C1", alpha=0.12, label=f"rise (10-90 %) {i.rise_time_s:.2f} s")
        ax.axvline(i.settling_time_s, color="C3", lw=1, ls="--", label=f"settling {i.settling_time_s:.2f} s")
        ax.set_title(f"Step of {resp.size_m:g} m in {resp.axis}: rise {i.rise_time_s:.2f} s, settling "
                     f"{i.settling_time_s:.2f} s, overshoot {i.overshoot_pct:.1f} %")
    else:
        ax.set_title(f"Step of {resp.size_m:g} m in {resp.axis}: {resp.status.value} ({resp.message})", fontsize=9)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(f"{resp.axis} [m]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    return fig


def _flights(name: str, flight: object, other: object = None) -> None:
    """Refuse a ``flight`` (or an ``other``, when given) that is not a :class:`~quadopt.sim.Flight`.

    Raises:
        ParameterError: naming ``name``.
    """
    expect_type(flight, Flight, f"{name}: flight")
    if other is not None:
        expect_type(other, Flight, f"{name}: other")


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
    """x, y, z of ``flight`` against the reference, titled ``title``, and against the flight ``other``
    (e.g. simulation beside hardware) labelled ``other_label`` when given."""
    _flights("plot_positions", flight, other)
    extra = [(_resampled(other, flight.t, other.position), other_label)] if other is not None else None
    return _three_axes(flight.t, flight.position, flight.ref_position, "[m]", title, extra=extra)


def plot_velocities(flight: Flight, title: str = "Linear velocity", other: Flight | None = None,
                    other_label: str = "simulation") -> Figure:
    """Velocity per axis of ``flight`` against the reference's, titled ``title``, and against the
    flight ``other`` labelled ``other_label`` when given."""
    _flights("plot_velocities", flight, other)
    extra = [(_resampled(other, flight.t, other.velocity), other_label)] if other is not None else None
    return _three_axes(flight.t, flight.velocity, flight.ref_velocity, "[m/s]", title, extra=extra)


def plot_attitude(flight: Flight, title: str = "Orientation") -> Figure:
    """Roll, pitch, yaw (rad) of ``flight``, flown and commanded, titled ``title``."""
    _flights("plot_attitude", flight)
    flown = Rotation.from_quat(flight.attitude).as_euler("xyz")
    cmd = Rotation.from_quat(flight.attitude_cmd).as_euler("xyz")
    fig = _three_axes(flight.t, flown, cmd, "[rad]", title, labels=("flown", "commanded"))
    for ax, name in zip(fig.axes, ("roll", "pitch", "yaw")):
        ax.set_ylabel(f"{name} [rad]")
    return fig


def plot_body_rates(flight: Flight, title: str = "Angular velocity") -> Figure:
    """Body rates (rad/s) of ``flight``, flown, and commanded where the controller commands body
    rates (a controller that sends an attitude sends only a yaw rate, which is not drawn as a
    command); titled ``title``."""
    _flights("plot_body_rates", flight)
    cmd = flight.body_rate_cmd if flight.commands_body_rates else None
    fig = _three_axes(flight.t, flight.body_rates, cmd, "[rad/s]", title, labels=("flown", "commanded"))
    for ax, name in zip(fig.axes, ("p", "q", "r")):
        ax.set_ylabel(f"{name} [rad/s]")
    return fig


def _resampled(flight: Flight, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t, flight.t, values[:, k]) for k in range(values.shape[1])])


def plot_mission(result: FlyResult, other: Flight | None = None, flown_label: str = "flown",
                 other_label: str = "simulation") -> Figure:
    """3D maze view of the mission ``result``: boxes, dense path (red), pruned waypoints (purple),
    flown path (black, labelled ``flown_label``) and a second flight ``other`` (e.g. the simulation
    beside hardware, green, labelled ``other_label``) when given."""
    expect_type(result, FlyResult, "plot_mission: result")
    if other is not None:
        expect_type(other, Flight, "plot_mission: other")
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


def figure_prefix(result: FlyResult) -> str:
    """The stem of the figure files of the mission ``result``: world, planner, generator, controller
    and acceleration, so the figures of different missions in one folder never overwrite each other."""
    c = result.config
    accel = result.generator_params.get("accel")
    parts = [result.world.name, c.planner, c.trajectory, c.controller]
    if accel is not None:
        parts.append(f"a{accel:g}")
    return "_".join(str(p).replace("/", "-").replace(" ", "-") for p in parts)


#: The figures of a flight, by the end of their file names (``{prefix}_{kind}.png``).
FIGURE_KINDS = ("3d", "position", "velocity", "orientation", "angular_velocity")


#: Glob patterns of a flight's figure files in a folder (what ``--plot DIR`` may write).
FIGURE_PATTERNS = tuple(f"*_{kind}.png" for kind in FIGURE_KINDS)


def write_flight_figures(result: FlyResult, out_dir: Path | str, prefix: str = "") -> list[Path]:
    """Write the report's figures for the mission ``result`` into the existing folder ``out_dir``;
    returns the files written (atomically).

    The 3D view always; position, velocity, orientation and angular velocity when it was flown.
    File names start with ``prefix`` (default :func:`figure_prefix`).
    """
    out = Path(out_dir)
    name = prefix or figure_prefix(result)
    figs = {FIGURE_KINDS[0]: plot_mission(result)}
    f = result.flight
    if f is not None:
        figs.update(zip(FIGURE_KINDS[1:], (plot_positions(f, f"XYZ position, {name}"),
                                           plot_velocities(f, f"Linear velocity, {name}"),
                                           plot_attitude(f, f"Orientation, {name}"),
                                           plot_body_rates(f, f"Angular velocity, {name}"))))
    return [save_figure(fig, out / f"{name}_{kind}.png") for kind, fig in figs.items()]
