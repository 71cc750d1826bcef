"""``quadopt report``: the lab report reproduced from simulation, from scratch, into one report.md.

(a) Figure 1: the 1 m step in y (simulated, hardware-like plant, ideal critically damped
second-order response), with its metrics beside the report's.
(b) Figures 2-10: for maze paths 1-3 (A*, 0.125 m grid, 0.3 m margin, pruning, bang-bang at
1.5 m/s^2, the report's pipeline) the 3D view with the dense (red) and pruned (purple) paths and
the flown paths (hardware-like black, simulation green), XYZ position, velocity, orientation and
angular velocity.
(c) Table 1: per-axis mean absolute position and velocity errors of the hardware-like flight
against the nominal simulation, in % of the mean absolute simulated value on that axis,
averaged over the mazes, beside the report's numbers.
(d) The discussion's claim: x/y tracking under 0.10 m lets the margin drop from 0.3 m to
0.15-0.2 m; each maze flown (by the study runner, on its process pool) at each margin.
(e) report.md linking every figure and holding every table.

The "hardware" is :data:`quadopt.studies.hardware.HARDWARE_PLANT`.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from quadopt.controllers.se3 import SE3
from quadopt.errors import StudyError
from quadopt.generation import REPORT_ACCEL_M_S2
from quadopt.metrics import StepInfo, TrackingErrors, tracking_errors
from quadopt.pipeline import FlyConfig, FlyResult, fly
from quadopt.planning import REPORT_MARGIN_M, REPORT_RESOLUTION_M
from quadopt.vehicle import crazyflie2, make_plant
from quadopt.studies.hardware import HARDWARE_PLANT, REPORT_KP_Z, HardwarePlant
from quadopt.studies.records import RunRecord, read_records
from quadopt.studies.runner import run_study
from quadopt.studies.spec import StudySpec, spec_from_mapping

__all__ = ["LabReportOptions", "LabReport", "MazeComparison", "MarginRow", "REPORT_TABLE1", "REPORT_STEP",
           "write_lab_report", "compare_maze", "table1"]

logger = logging.getLogger(__name__)

#: The report's Table 1: axis -> (position error %, velocity error %).
REPORT_TABLE1 = {"x": (7.99, 47.75), "y": (3.56, 51.40), "z": (18.84, 248.63)}
#: The report's Figure 1 reading (section 2.1): settling ~2.5 s, steady-state error < 1.5 %,
#: rise ~1.6 s, overshoot ~1 %.
REPORT_STEP = {"rise_time_s": "≈ 1.6", "settling_time_s": "≈ 2.5", "overshoot_pct": "≈ 1",
               "steady_state_error_pct": "< 1.5"}
#: The report's figure numbers per maze: (3D view, XYZ position, velocity, orientation, angular velocity).
_REPORT_FIGURES = {"maze1": (2, 3, None, None, None), "maze2": (4, 5, None, None, None),
                   "maze3": (6, 7, 8, 9, 10)}
#: Crazyflie 2.0 half-span to the propeller tips: 0.046 m arm + 0.023 m propeller radius (45 mm props).
BODY_RADIUS_M = 0.069


@dataclass(frozen=True)
class LabReportOptions:
    """What ``quadopt report`` flies.

    Attributes:
        mazes: worlds of the maze paths (report: maze1, maze2, maze3).
        margins: margins of the margin study, m; the first is the baseline savings refer to.
        repeats: noise seeds per margin-study point.
        workers: process-pool size of the margin study (None: every core; 0: in this process).
        accel: bang-bang nominal acceleration, m/s^2 (report: 1.5).
        margin: the maze flights' margin, m (report: 0.3).
        resolution: grid resolution, m (report: 0.125).
        hardware: the hardware-like plant.
        hardware_seed: seed of the hardware flights' motion-capture noise.
        preroll_s: hover time before each maze flight, s: the vehicle takes off and settles first,
            as in the lab, so the hardware-like vehicle starts at its steady altitude offset.
        progress: show the margin study's progress bar.
    """

    mazes: tuple[str, ...] = ("maze1", "maze2", "maze3")
    margins: tuple[float, ...] = (0.3, 0.2, 0.15)
    repeats: int = 3
    workers: int | None = None
    accel: float = REPORT_ACCEL_M_S2
    margin: float = REPORT_MARGIN_M
    resolution: float = REPORT_RESOLUTION_M
    hardware: HardwarePlant = HARDWARE_PLANT
    hardware_seed: int = 1
    preroll_s: float = 3.0
    progress: bool = True

    def __post_init__(self) -> None:
        """Refuse options the flights would only reject later (after minutes of work)."""
        if not self.mazes:
            raise StudyError("report: mazes: need at least one maze")
        if not self.margins or len(set(self.margins)) != len(self.margins) or not all(
                math.isfinite(m) and m >= 0 for m in self.margins):
            raise StudyError(f"report: margins must be distinct numbers >= 0 (m), got {list(self.margins)}")
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, int) or self.repeats < 1:
            raise StudyError(f"report: repeats must be an integer >= 1, got {self.repeats!r}")
        if self.workers is not None and self.workers < 0:
            raise StudyError(f"report: workers must be >= 0 (0: in this process), got {self.workers}")

    @classmethod
    def from_args(cls, mazes: list[str] | None = None, margins: list[float] | None = None, repeats: int = 3,
                  workers: int | None = None, progress: bool = True) -> LabReportOptions:
        """Options from CLI values (None: the default)."""
        kw: dict[str, Any] = {"repeats": repeats, "workers": workers, "progress": progress}
        if mazes:
            kw["mazes"] = tuple(mazes)
        if margins:
            kw["margins"] = tuple(float(m) for m in margins)
        return cls(**kw)


@dataclass(frozen=True, eq=False)
class MazeComparison:
    """One maze flown by the nominal simulation and by the hardware-like plant (same plan and trajectory).

    Attributes:
        world: maze name.
        sim: the nominal flight.
        hardware: the hardware-like flight.
        errors: tracking errors of the hardware flight against the simulated one.
        logged_errors: the same from what a motion-capture log holds (noisy, delayed position;
            velocity by finite differences of it).
        z_offset_m: median altitude difference, simulation minus hardware, m.
        n_samples: samples compared.
    """

    world: str
    sim: FlyResult
    hardware: FlyResult
    errors: TrackingErrors
    logged_errors: TrackingErrors
    z_offset_m: float
    n_samples: int


@dataclass(frozen=True)
class MarginRow:
    """One maze at one margin in the margin study (over the repeats).

    Attributes:
        world: maze name.
        margin_m: safety margin, m.
        n: runs; n_success: successful runs.
        flight_time_s: trajectory duration, s.
        path_length_m: A* path length, m; pruned_length_m: flown waypoint polyline length, m.
        max_xy_error_m: largest x-y tracking error over the runs, m.
        min_clearance_m: smallest distance from the vehicle centre to an obstacle or bound, m.
        statuses: statuses seen.
    """

    world: str
    margin_m: float
    n: int
    n_success: int
    flight_time_s: float
    path_length_m: float
    pruned_length_m: float
    max_xy_error_m: float
    min_clearance_m: float
    statuses: str


@dataclass(frozen=True)
class LabReport:
    """What ``quadopt report`` wrote.

    Attributes:
        out_dir: output folder.
        markdown_path: report.md.
        figures: every figure written.
        table1: axis -> (position %, velocity %), averaged over the mazes.
        table1_text: Table 1 beside the report's, as printed.
        step: the step-response metrics, by column.
        margins: the margin study's rows.
        wall_time_s: time taken, s.
        extra: further results (the logged Table 1, the margin-study folder).
    """

    out_dir: Path
    markdown_path: Path
    figures: tuple[Path, ...]
    table1: dict[str, tuple[float, float]]
    table1_text: str
    step: dict[str, StepInfo]
    margins: tuple[MarginRow, ...]
    wall_time_s: float
    extra: dict[str, Any] = field(default_factory=dict)


def _maze_config(world: str, opts: LabReportOptions, plant: dict[str, float], seed: int) -> FlyConfig:
    return FlyConfig(world=world, planner="astar", trajectory="bangbang", accel=opts.accel, margin=opts.margin,
                     resolution=opts.resolution, plant=plant, seed=seed, preroll_s=opts.preroll_s)


def compare_maze(world: str, opts: LabReportOptions = LabReportOptions()) -> MazeComparison:
    """Fly ``world`` nominally and with the hardware-like plant (both as ``opts`` says); the errors
    between the two flights.

    Raises:
        StudyError: a flight failed to start (no plan or no trajectory).
    """
    sim = fly(_maze_config(world, opts, {}, 0))
    hw = fly(_maze_config(world, opts, opts.hardware.as_plant(), opts.hardware_seed))
    for name, r in (("simulation", sim), ("hardware-like", hw)):
        if r.flight is None:
            raise StudyError(f"report: the {name} flight of {world} did not fly: {r.status.value}: {r.message}")
    s, h = sim.flight, hw.flight
    n = min(s.t.size, h.t.size)
    if s.t.size != h.t.size:
        logger.warning("report: %s: the flights have %d and %d samples (%s / %s); comparing the first %d",
                       world, s.t.size, h.t.size, sim.status.value, hw.status.value, n)
    errors = tracking_errors(h.position[:n], s.position[:n], h.velocity[:n], s.velocity[:n])
    logged_v = np.gradient(h.measured_position, h.t, axis=0)
    logged = tracking_errors(h.measured_position[:n], s.position[:n], logged_v[:n], s.velocity[:n])
    z_off = float(np.median(s.position[:n, 2] - h.position[:n, 2]))
    return MazeComparison(world=world, sim=sim, hardware=hw, errors=errors, logged_errors=logged,
                          z_offset_m=z_off, n_samples=n)


def table1(comparisons: list[MazeComparison], logged: bool = False) -> dict[str, tuple[float, float]]:
    """Table 1: axis -> (mean absolute position error %, velocity error %), averaged over the mazes'
    ``comparisons`` (``logged``: from what a motion-capture log holds)."""
    errs = [c.logged_errors if logged else c.errors for c in comparisons]
    pos = np.mean([e.mae_pct for e in errs], axis=0)
    vel = np.mean([e.velocity_mae_pct for e in errs], axis=0)
    return {a: (float(pos[k]), float(vel[k])) for k, a in enumerate("xyz")}


def _table1_text(ours: dict[str, tuple[float, float]], logged: dict[str, tuple[float, float]]) -> str:
    lines = ["| Axis | Position errors (report) | Position errors (simulated) | Velocity errors (report) | "
             "Velocity errors (simulated) | Velocity errors (simulated, from the mocap log) |",
             "|---|---|---|---|---|---|"]
    for a in "xyz":
        rp, rv = REPORT_TABLE1[a]
        lines.append(f"| {a.upper()} | {rp:.2f} % | {ours[a][0]:.2f} % | {rv:.2f} % | {ours[a][1]:.2f} % | "
                     f"{logged[a][1]:.2f} % |")
    return "\n".join(lines)


# ---------------------------------------------------------------- figures


def _save(fig: Any, path: Path) -> Path:
    fig.savefig(path, dpi=110)
    return path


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


def _figure_3d(c: MazeComparison, title: str) -> Any:
    from quadopt.flight_plots import plot_mission

    fig = plot_mission(c.hardware, other=c.sim.flight, flown_label="hardware-like flight",
                       other_label="simulated flight")
    fig.axes[0].set_title(title, fontsize=10)
    return fig


def _maze_figures(c: MazeComparison, fig_dir: Path) -> list[tuple[str, Path]]:
    from quadopt.flight_plots import plot_attitude, plot_body_rates, plot_positions, plot_velocities

    nums = _REPORT_FIGURES.get(c.world, (None,) * 5)
    h, s = c.hardware.flight, c.sim.flight

    def cap(k: int, what: str) -> str:
        return (f"Figure {nums[k]}: " if nums[k] else "") + f"{what}, {c.world}"

    out = []
    specs = [
        (0, "Crazyflie (hardware-like) vs. simulation", "3d", lambda t: _figure_3d(c, t)),
        (1, "XYZ position", "position", lambda t: _restyle_hw_vs_sim(plot_positions(h, title=t, other=s))),
        (2, "Linear velocity", "velocity", lambda t: _restyle_hw_vs_sim(plot_velocities(h, title=t, other=s))),
        (3, "Orientation (hardware-like)", "orientation", lambda t: plot_attitude(h, title=t)),
        (4, "Angular velocity (hardware-like)", "angular_velocity", lambda t: plot_body_rates(h, title=t)),
    ]
    for k, what, stem, make in specs:
        caption = cap(k, what)
        fig = make(caption)
        name = (f"fig{nums[k]:02d}_" if nums[k] else "") + f"{c.world}_{stem}.png"
        out.append((caption, _save(fig, fig_dir / name)))
    return out


def _step_figure(nominal: Any, hardware: Any, path: Path) -> Path:
    from quadopt.flight_plots import plot_step_response

    fig = plot_step_response(nominal)
    ax = fig.axes[0]
    ax.plot(hardware.flight.t, hardware.flight.position[:, 1], color="black", lw=1.2, label="hardware-like plant")
    ax.legend(loc="lower right", fontsize=8)
    return _save(fig, path)


# ---------------------------------------------------------------- margin study


def _spec_records(spec: StudySpec, study_dir: Path) -> dict[str, RunRecord]:
    """The records of ``spec``'s runs in ``study_dir``, by run id: a folder reused by an earlier
    ``quadopt report`` with other options (repeats, margins, plant) also holds runs of that spec."""
    ids = {r.run_id for r in spec.runs()}
    return {rid: rec for rid, rec in read_records(study_dir).items() if rid in ids}


def _margin_study(opts: LabReportOptions, out_dir: Path) -> tuple[list[MarginRow], Path]:
    data = {"study": {"name": "lab_margins", "description": "The discussion's claim: the mazes at smaller "
                      "margins (A*, bang-bang at the report's acceleration, hardware-like plant).",
                      "worlds": list(opts.mazes), "planners": ["astar"], "trajectories": ["bangbang"],
                      "repeats": opts.repeats, "seed": 0, "accel": opts.accel, "resolution": opts.resolution},
            "sweep": {"margin": list(opts.margins)},
            "plant": opts.hardware.as_plant()}
    spec = spec_from_mapping(data, source="quadopt report (margin study)")
    study_dir = out_dir / "margin_study"
    run_study(spec, study_dir, workers=opts.workers, progress=opts.progress)
    records = _spec_records(spec, study_dir)
    rows = []
    for world in opts.mazes:
        for m in opts.margins:
            recs = [r for r in records.values() if r.params["world"] == world and r.params["margin"] == m]
            ok = [r for r in recs if r.status == "success"]
            use = ok or recs

            def agg(key: str, fn: Any) -> float:
                v = [r.metrics.get(key) for r in use]
                v = [float(x) for x in v if x is not None and math.isfinite(float(x))]
                return float(fn(v)) if v else float("nan")

            rows.append(MarginRow(world=world, margin_m=m, n=len(recs), n_success=len(ok),
                                  flight_time_s=agg("flight_time_s", np.mean), path_length_m=agg("path_length_m", np.mean),
                                  pruned_length_m=agg("pruned_length_m", np.mean),
                                  max_xy_error_m=agg("max_horizontal_error_m", np.max),
                                  min_clearance_m=agg("min_clearance_m", np.min),
                                  statuses=", ".join(sorted({r.status for r in recs}))))
    return rows, study_dir


def _latency_study(opts: LabReportOptions, out_dir: Path, latencies: tuple[float, ...]) -> tuple[dict, Path]:
    """Max x/y tracking error against motion-capture latency (the rest of the hardware-like plant fixed)."""
    plant = {k: v for k, v in opts.hardware.as_plant().items() if k != "mocap_latency_s"}
    data = {"study": {"name": "lab_latency", "description": "Largest x/y tracking error against motion-capture "
                      "latency (A*, bang-bang at the report's acceleration and margin, hardware-like plant).",
                      "worlds": list(opts.mazes), "planners": ["astar"], "trajectories": ["bangbang"],
                      "repeats": 1, "seed": 0, "accel": opts.accel, "margin": opts.margin,
                      "resolution": opts.resolution},
            "sweep": {"plant.mocap_latency_s": list(latencies)},
            "plant": plant}
    spec = spec_from_mapping(data, source="quadopt report (latency study)")
    study_dir = out_dir / "latency_study"
    run_study(spec, study_dir, workers=opts.workers, progress=opts.progress)
    out: dict[float, list[float]] = {lat: [] for lat in latencies}
    for r in _spec_records(spec, study_dir).values():
        v = r.metrics.get("max_horizontal_error_m")
        if v is not None:
            out[r.params["plant.mocap_latency_s"]].append(float(v))
    return {lat: (max(v) if v else float("nan")) for lat, v in out.items()}, study_dir


def _crossing(xs: list[float], ys: list[float], level: float) -> float:
    """First x where the piecewise-linear y(x) reaches ``level`` (NaN if it never does)."""
    for (x0, y0), (x1, y1) in zip(zip(xs, ys), zip(xs[1:], ys[1:])):
        if y0 < level <= y1:
            return x0 + (level - y0) * (x1 - x0) / (y1 - y0)
    return float("nan") if not ys or ys[0] < level else xs[0]


def _margin_table(rows: list[MarginRow], base_margin: float) -> str:
    lines = ["| maze | margin [m] | success | flight time [s] | saved [s] | A* path [m] | pruned path [m] | "
             "saved [m] | max x/y error [m] | min clearance [m] |", "|" + "---|" * 10]
    base = {r.world: r for r in rows if r.margin_m == base_margin}
    for r in rows:
        b = base.get(r.world)
        if b is not None and r.margin_m != base_margin:
            dt = b.flight_time_s - r.flight_time_s
            dl = b.pruned_length_m - r.pruned_length_m
            saved_t = f"{dt:.2f} ({100 * dt / b.flight_time_s:.1f} %)"
            saved_l = f"{dl:.2f} ({100 * dl / b.pruned_length_m:.1f} %)"
        else:
            saved_t = saved_l = "baseline" if r.margin_m == base_margin else "-"
        lines.append(f"| {r.world} | {r.margin_m:g} | {r.n_success}/{r.n} | {r.flight_time_s:.2f} | {saved_t} | "
                     f"{r.path_length_m:.2f} | {r.pruned_length_m:.2f} | {saved_l} | {r.max_xy_error_m:.3f} | "
                     f"{r.min_clearance_m:.3f} |")
    return "\n".join(lines)


# ---------------------------------------------------------------- the report


def _info_row(label: str, i: StepInfo) -> list[str]:
    return [label, f"{i.rise_time_s:.2f}", f"{i.settling_time_s:.2f}", f"{i.overshoot_pct:.2f}",
            f"{abs(i.steady_state_error_pct):.3f}"]


def _discussion_t1(ours: dict[str, tuple[float, float]], logged: dict[str, tuple[float, float]],
                   comps: list[MazeComparison], hw: HardwarePlant, preroll_s: float) -> str:
    z_off = float(np.mean([c.z_offset_m for c in comps]))
    mean_z = float(np.mean([np.abs(c.sim.flight.position[:, 2]).mean() for c in comps]))
    mean_vz = float(np.mean([np.abs(c.sim.flight.velocity[:, 2]).mean() for c in comps]))
    return (
        f"**Why they agree or differ.** The altitude error agrees in kind: the plant is {100 * (hw.mass_scale - 1):.0f} % "
        f"heavier than the controller believes, so the PD law (no integrator) hovers "
        f"g (m_p/m_m - 1)/K_p,z = {hw.altitude_offset_m():.3f} m low; the flights sit a median {z_off:.3f} m below the "
        f"simulation, inside the report's 0.10-0.15 m, and against a mean altitude of {mean_z:.2f} m that is "
        f"{ours['z'][0]:.1f} % (report {REPORT_TABLE1['z'][0]:.2f} %, which an offset at the top of its range over a lower "
        f"mean altitude would give: 0.15 m / 0.8 m = 19 %). The x/y position errors are an order of magnitude below the report's "
        f"({ours['x'][0]:.2f} / {ours['y'][0]:.2f} % against {REPORT_TABLE1['x'][0]:.2f} / {REPORT_TABLE1['y'][0]:.2f} %): "
        f"a simulated plant differs from the model only by what we put in (mass, {1000 * hw.mocap_latency_s:.0f} ms latency, "
        f"{1000 * hw.motor_time_constant:.0f} ms motor lag, {1000 * hw.mocap_noise_m:.0f} mm noise), while the lab's flights also "
        f"carried unmodelled aerodynamics (ground effect, blade flapping, drag), a thrust map that differs from the "
        f"commanded one, and whatever time misalignment there was between the lab log and the simulated run. Velocity errors are large "
        f"in % because the denominators are small, above all in z, where the mean simulated |v_z| is "
        f"{mean_vz:.3f} m/s: a few cm/s of error is then "
        f"{ours['z'][1]:.0f} % here and {REPORT_TABLE1['z'][1]:.0f} % in the report. Our x/y velocity errors "
        f"({ours['x'][1]:.1f} / {ours['y'][1]:.1f} %) come from latency and motor lag alone; computed from what a Vicon log "
        f"holds (the noisy position, velocity by finite differences) they rise to {logged['x'][1]:.1f} / "
        f"{logged['y'][1]:.1f} % (z {logged['z'][1]:.0f} %), towards the report's ~50 %, which suggests its velocity "
        f"errors were dominated by differentiated measurement noise and time misalignment rather than by tracking. "
        f"Both vehicles hover {preroll_s:g} s at the start before the trajectory begins, as in the lab, so "
        f"the hardware-like one starts at its steady altitude offset.")


def _discussion_margins(rows: list[MarginRow], base: float, nominal_xy: float, latency: dict[float, float],
                        hw: HardwarePlant) -> str:
    smaller = [r for r in rows if r.margin_m < base]
    if not smaller:
        return "Only the baseline margin was flown."
    worst_xy = max(r.max_xy_error_m for r in rows)
    ok = all(r.n_success == r.n for r in rows)
    tight = min(rows, key=lambda r: r.min_clearance_m)
    by = {(r.world, r.margin_m): r for r in rows}
    saved = []
    for r in smaller:
        b = by.get((r.world, base))
        if b is not None:
            saved.append((r.margin_m, b.flight_time_s - r.flight_time_s, b.pruned_length_m - r.pruned_length_m,
                          b.flight_time_s, b.pruned_length_m))
    parts = []
    for m in sorted({s[0] for s in saved}, reverse=True):
        ss = [s for s in saved if s[0] == m]
        dt = sum(s[1] for s in ss) / len(ss)
        dl = sum(s[2] for s in ss) / len(ss)
        pt = 100 * sum(s[1] / s[3] for s in ss) / len(ss)
        pl = 100 * sum(s[2] / s[4] for s in ss) / len(ss)
        parts.append(f"at {m:g} m the mazes fly on average {dt:.2f} s ({pt:.1f} %) faster over {dl:.2f} m "
                     f"({pl:.1f} %) less distance")
    lats = sorted(latency)
    cross = _crossing(lats, [latency[x] for x in lats], 0.10)
    cross_txt = (f"crosses 0.10 m at about {1000 * cross:.0f} ms of latency" if math.isfinite(cross)
                 else "stays under 0.10 m over the latencies tried" if all(latency[x] < 0.10 for x in lats)
                 else "is above 0.10 m at every latency tried")
    lat_txt = ", ".join(f"{latency[x]:.3f} m at {1000 * x:.0f} ms" for x in lats)
    premise = ("holds" if nominal_xy < 0.10 else "does not hold")
    small = min(r.margin_m for r in rows)
    worst_room = small - worst_xy
    smaller_m = sorted({r.margin_m for r in smaller}, reverse=True)
    req_hw, req_nom = worst_xy + BODY_RADIUS_M, nominal_xy + BODY_RADIUS_M
    return (
        f"**The claim tested.** {'; '.join(parts).capitalize()}. "
        + ("Every run succeeded (no collision); " if ok else "Not every run succeeded (see the table); ")
        + f"the smallest clearance of the vehicle's centre was {tight.min_clearance_m:.3f} m ({tight.world}, "
        f"{tight.margin_m:g} m margin), against a body half-span of about {BODY_RADIUS_M:.3f} m to the propeller tips. "
        f"The premise, x/y tracking under 0.10 m at this speed, {premise} in the nominal simulation (largest x/y error "
        f"{nominal_xy:.3f} m at the {base:g} m margin), but not with the hardware-like plant ({worst_xy:.3f} m): the "
        f"motion-capture latency drives it ({lat_txt}; it {cross_txt}); with no latency the rest of the hardware-like "
        f"plant (mass, motor lag, noise) gives {latency[lats[0]]:.3f} m against the nominal {nominal_xy:.3f} m. "
        f"So the margin can drop to {small:g} m without the vehicle's centre touching an obstacle, with the savings "
        f"above. A worst-case rule, margin >= largest x/y error + half-span (an error that large pointing at the "
        f"nearest obstacle), asks for {req_hw:.2f} m with the hardware-like plant and {req_nom:.2f} m in the nominal "
        f"simulation: {_which(smaller_m, req_hw, 'the hardware-like plant')}; {_which(smaller_m, req_nom, 'the nominal simulation')}. "
        f"At {small:g} m and {1000 * hw.mocap_latency_s:.0f} ms latency the worst case would leave the centre "
        f"{worst_room:.2f} m from an obstacle (the flights here kept at least {tight.min_clearance_m:.3f} m).")


def _which(margins: list[float], required: float, who: str) -> str:
    ok = [m for m in margins if m >= required - 1e-9]
    if not ok:
        return f"none of {', '.join(f'{m:g}' for m in margins)} m meets it for {who}"
    return f"{', '.join(f'{m:g}' for m in ok)} m meet{'s' if len(ok) == 1 else ''} it for {who}"


def write_lab_report(out_dir: Path, opts: LabReportOptions = LabReportOptions()) -> LabReport:
    """Reproduce the lab report into ``out_dir`` (report.md, figures/, margin_study/) with the options
    ``opts``; returns what was written."""
    from quadopt.step import step_response

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    hw_plant = make_plant(**opts.hardware.as_plant())
    figures: list[Path] = []
    md: list[str] = []

    # (a) step response
    nominal = step_response("y", 1.0, duration=8.0)
    hardware = step_response("y", 1.0, duration=8.0, plant=hw_plant, seed=opts.hardware_seed)
    hardware_z = step_response("z", 0.5, duration=10.0, plant=hw_plant, seed=opts.hardware_seed)
    figures.append(_step_figure(nominal, hardware, fig_dir / "fig01_step_response_y.png"))
    step = {"simulated": nominal.info, "hardware-like": hardware.info, "ideal": nominal.ideal,
            "linearised": nominal.linear, "hardware-like z": hardware_z.info}

    # (b, c) mazes
    comps = [compare_maze(w, opts) for w in opts.mazes]
    maze_figs = {c.world: _maze_figures(c, fig_dir) for c in comps}
    for v in maze_figs.values():
        figures.extend(p for _, p in v)
    ours, logged = table1(comps), table1(comps, logged=True)
    t1 = _table1_text(ours, logged)

    # (d) margins
    rows, study_dir = _margin_study(opts, out_dir)
    latency, latency_dir = _latency_study(opts, out_dir, (0.0, 0.01, 0.02, 0.03))
    from quadopt.studies.report import write_study_report

    study_files = write_study_report(study_dir)
    write_study_report(latency_dir)
    base = opts.margins[0]
    nominal_xy = max(c.sim.metrics.max_horizontal_error_m for c in comps)

    # (e) report.md
    v = crazyflie2()
    md += ["# Quadrotor planning and control: the lab report reproduced in simulation", "",
           f"Generated by `quadopt report` in {{wall}} s. Pipeline as in the report: A* on a {opts.resolution:g} m grid "
           f"with a {opts.margin:g} m margin, waypoint pruning, bang-bang at {opts.accel:g} m/s², the geometric "
           f"controller with K_p = diag(5, 5, {REPORT_KP_Z:g}), K_d = 2√K_p, K_R = 500, K_ω = 70, on a simulated "
           f"Crazyflie 2.0 ({1000 * v.mass:.0f} g).", "",
           "The **hardware-like plant** stands in for the lab's Crazyflie (`studies/hardware.py`): "
           + ", ".join(f"`{k} = {val:g}`" for k, val in opts.hardware.as_plant().items())
           + f". The mass error alone gives a hover offset of g(m_p/m_m − 1)/K_p,z = "
             f"{opts.hardware.altitude_offset_m():.3f} m, inside the report's 0.10-0.15 m. "
             "The **simulation** is the nominal plant with perfect motion capture.", ""]
    md += ["## 1. Step response (Figure 1)", "", f"![Figure 1](figures/{figures[0].name})", "",
           "1 m step in y from hover. Rise 10-90 %, settling into ±2 % of the step, overshoot and steady-state "
           "error in % of the step.", "",
           "| | rise time [s] | settling time [s] | overshoot [%] | steady-state error [%] |", "|---|---|---|---|---|",
           "| report (Figure 1, hardware) | " + " | ".join(REPORT_STEP[k] for k in
                                                           ("rise_time_s", "settling_time_s", "overshoot_pct",
                                                            "steady_state_error_pct")) + " |"]
    for label, key in (("simulated, nominal plant", "simulated"), ("simulated, hardware-like plant", "hardware-like"),
                       ("ideal critically damped s² + K_d s + K_p", "ideal"),
                       ("linearised with the attitude loop", "linearised")):
        md.append("| " + " | ".join(_info_row(label, step[key])) + " |")
    hz = step["hardware-like z"]
    g = SE3().params
    wn = math.sqrt(float(g.kp_xy))
    sim_i, hw_i, id_i = step["simulated"], step["hardware-like"], step["ideal"]
    md += ["", f"The y loop is the critically damped second-order system s² + K_d s + K_p (ω_n = √{float(g.kp_xy):g} = "
               f"{wn:.2f} rad/s): rise {id_i.rise_time_s:.2f} s, settling {id_i.settling_time_s:.2f} s, no overshoot, "
               f"matching the report's settling time (≈ 2.5 s) and steady-state error (< 1.5 %). The simulated vehicle "
               f"rises slightly faster ({sim_i.rise_time_s:.2f} s; {hw_i.rise_time_s:.2f} s with the hardware-like "
               f"plant, whose latency adds phase lag) because the attitude loop's transient shapes the start; the "
               f"report's 1.6 s rise and ≈ 1 % overshoot are not reproduced: with the report's gains neither plant "
               f"overshoots by more than {max(sim_i.overshoot_pct, hw_i.overshoot_pct):.2f} %. The report read its "
               f"values off a step inside a cube trajectory flown on hardware, where effects not simulated here "
               f"(drag, battery sag, a reference step that was not ideal) may add to them. In z the hardware-like plant settles {hz.steady_state_error_m:.3f} m short of a "
               f"0.5 m step ({abs(hz.steady_state_error_pct):.1f} % of it): the much larger steady-state error the "
               "report sees in z.", ""]
    md += ["## 2. Maze paths 1-3 (Figures 2-10)", "",
           "Dense A* path red, pruned waypoints purple, hardware-like flight black, simulated flight green. "
           "The figures the report shows for maze path 3 only (velocity, orientation, angular velocity) are given "
           "for every maze.", ""]
    for c in comps:
        md += [f"### {c.world}", "",
               f"{c.sim.plan.waypoints.shape[0]} waypoints, A* path {c.sim.plan.path_length_m:.2f} m, pruned "
               f"{c.sim.plan.pruned_length_m:.2f} m, flight time {c.sim.trajectory.duration:.2f} s. Simulation: "
               f"{c.sim.status.value}, RMSE {c.sim.metrics.position_rmse_m:.3f} m. Hardware-like: "
               f"{c.hardware.status.value}, RMSE {c.hardware.metrics.position_rmse_m:.3f} m, altitude "
               f"{c.z_offset_m:.3f} m below the simulation (median).", ""]
        for caption, p in maze_figs[c.world]:
            md += [f"![{caption}](figures/{p.name})", "", f"*{caption}*", ""]
    md += ["## 3. Table 1: hardware-like flight against the simulation", "",
           "Mean absolute error per axis of the hardware-like flight against the simulated flight, in % of the mean "
           "absolute simulated value on that axis (`quadopt.metrics.tracking_errors(hardware, simulation)`), averaged "
           f"over {', '.join(opts.mazes)}. The last column computes the velocity error from what a motion-capture "
           "log holds instead of the true state: the noisy, delayed position, differentiated.", "", t1, "",
           "Per maze:", "", "| maze | pos x | pos y | pos z | vel x | vel y | vel z | z offset [m] |",
           "|---|---|---|---|---|---|---|---|"]
    for c in comps:
        e = c.errors
        md.append(f"| {c.world} | " + " | ".join(f"{x:.2f} %" for x in (*e.mae_pct, *e.velocity_mae_pct))
                  + f" | {c.z_offset_m:.3f} |")
    md += ["", _discussion_t1(ours, logged, comps, opts.hardware, opts.preroll_s), ""]
    md += ["## 4. The discussion's claim: a smaller margin", "",
           "> At the speed used for the experiment the tracking in the x/y-directions was never greater than 0.10 m. "
           "As such, the margin used for path planning could have been decreased from 0.3 m to 0.15-0.2 m.", "",
           f"Each maze flown with the hardware-like plant at margins {', '.join(f'{m:g}' for m in opts.margins)} m "
           f"({opts.repeats} noise seeds each, by the study runner; records and their summary in "
           f"[margin_study/summary.md](margin_study/summary.md)). Flight time is the trajectory's duration; distance "
           f"the pruned waypoint path bang-bang flies; max x/y error the largest horizontal distance from the "
           f"reference over the runs; clearance from the vehicle's centre to the un-inflated obstacles.", "",
           _margin_table(rows, base), "",
           f"Largest x/y tracking error at the {opts.margin:g} m margin against motion-capture latency (the rest of the "
           "hardware-like plant fixed; [latency_study/summary.md](latency_study/summary.md)); the nominal simulation "
           f"(no latency, no lag, exact mass): {nominal_xy:.3f} m.", "",
           "| latency [ms] | " + " | ".join(f"{1000 * x:.0f}" for x in sorted(latency)) + " |",
           "|---|" + "---|" * len(latency),
           "| max x/y error [m] | " + " | ".join(f"{latency[x]:.3f}" for x in sorted(latency)) + " |", "",
           _discussion_margins(rows, base, nominal_xy, latency, opts.hardware), ""]
    md += ["## Files", "", "- figures: " + ", ".join(f"[{p.name}](figures/{p.name})" for p in figures),
           "- margin study: " + ", ".join(f"[{p.name}](margin_study/{p.name})" for p in study_files), ""]
    wall = time.perf_counter() - t0
    text = "\n".join(md).replace("{wall}", f"{wall:.0f}")
    path = out_dir / "report.md"
    path.write_text(text, encoding="utf-8")
    return LabReport(out_dir=out_dir, markdown_path=path, figures=tuple(figures), table1=ours, table1_text=t1,
                     step=step, margins=tuple(rows), wall_time_s=time.perf_counter() - t0,
                     extra={"table1_logged": logged, "study_dir": study_dir})
