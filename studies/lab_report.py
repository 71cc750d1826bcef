"""``quadopt report``: the lab report reproduced from simulation, from scratch, into one report.md.

Computing and rendering are apart. This module flies and measures, and returns numbers
(:class:`~quadopt.studies.lab_report_findings.LabReportFindings`);
:func:`~quadopt.studies.lab_report_findings.conclude` turns them into conclusions with verdicts;
:func:`~quadopt.studies.lab_report_render.render_markdown` formats both. What is flown:

(a) Figure 1: the 1 m step in y (simulated, hardware-like plant, ideal critically damped
second-order response, linearised loop), and a step in z per controller (the altitude offset).
(b) Figures 2-10: for maze paths 1-3 (A*, the report's grid, margin, pruning and bang-bang
acceleration) the 3D view with the dense (red) and pruned (purple) paths and the flown paths
(hardware-like black, simulation green), XYZ position, velocity, orientation and angular velocity.
(c) Table 1: per-axis mean absolute position and velocity errors of the hardware-like flight
against the nominal simulation, in % of the mean absolute simulated value on that axis, averaged
over the mazes, with the velocity error also from what a motion-capture log holds; and, to say
why x/y differ from the lab's, the same errors for each hardware-like factor alone and the log
misalignment that would reproduce the lab's.
(d) The discussion's claim: x/y tracking under 0.10 m lets the margin drop from 0.3 m to
0.15-0.2 m: each maze flown (by the study runner) at each margin with each controller (the
report's ``se3``, and ``se3-adaptive``, which removes the mass-error altitude offset), and the
largest x/y error against motion-capture latency.

The "hardware" is :data:`quadopt.studies.hardware.HARDWARE_PLANT` (the single home of its mass error).
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from quadopt import plugin
from quadopt.control import attitude_loop
from quadopt.controllers.se3 import se3_gains
from quadopt.errors import OutputError, PluginError, StudyError
from quadopt.generation import REPORT_ACCEL_M_S2
from quadopt.metrics import tracking_errors
from quadopt.outputs import atomic_write, check_files_replaceable, save_figure
from quadopt.pipeline import FlyConfig, FlyResult, fly, make_controller
from quadopt.planning import REPORT_MARGIN_M, REPORT_RESOLUTION_M
from quadopt.studies.hardware import HARDWARE_PLANT, HardwarePlant
from quadopt.studies.lab_report_extension import ExtensionFindings, GeneratorRun
from quadopt.studies.lab_report_findings import (
    REPORT,
    AxisErrors,
    Conclusions,
    ControllerGains,
    ControllerStep,
    FigureRef,
    LabReportFindings,
    LatencyFindings,
    MarginFindings,
    MarginRow,
    MazeFindings,
    PlantVariantErrors,
    StepFindings,
    StudySummaryRef,
    Table1,
    Table1Row,
    XYExplanation,
    conclude,
    crossing,
)
from quadopt.studies.lab_report_render import render_markdown, render_table1
from quadopt.studies.records import RunRecord, read_records
from quadopt.studies.runner import run_study
from quadopt.studies.spec import DEFAULT_MAX_RUNS, StudySpec, spec_from_mapping
from quadopt.vehicle import crazyflie2, make_plant

__all__ = ["LabReportOptions", "LabReport", "MazeFlights", "write_lab_report", "compute_lab_report",
           "fly_maze", "maze_findings", "table1", "PROPELLER_RADIUS_M", "REPORT_FIGURES"]

logger = logging.getLogger(__name__)

#: The report's figure numbers per maze, in :data:`~quadopt.studies.lab_report_figures.MAZE_FIGURE_KINDS`
#: order (3D view, XYZ position, velocity, orientation, angular velocity); None: not in the report.
REPORT_FIGURES = {"maze1": (2, 3, None, None, None), "maze2": (4, 5, None, None, None), "maze3": (6, 7, 8, 9, 10)}
#: Crazyflie 2.0 propeller radius (45 mm propellers), m; the body's half-span is the arm plus this.
PROPELLER_RADIUS_M = 0.023


@dataclass(frozen=True)
class LabReportOptions:
    """What ``quadopt report`` flies.

    Attributes:
        mazes: worlds of the maze paths (report: maze1, maze2, maze3).
        margins: margins of the margin study, m; the first is the baseline savings refer to.
        repeats: noise seeds per margin-study point.
        workers: process-pool size of the studies (None: every core; 0: in this process).
        controllers: controllers of the margin and latency studies and of the z step; the first
            is the report's (it flies the mazes, Figure 1 and Table 1) and must have se3's gains
            (``kp_xy``, ``kp_z``, ``damping``); the others revisit the report's conclusion.
        latencies: motion-capture latencies of the latency study, s (0 and the plant's are added).
        accel: bang-bang nominal acceleration, m/s^2 (report: 1.5).
        margin: the maze flights' margin, m (report: 0.3).
        resolution: grid resolution, m (report: 0.125).
        hardware: the hardware-like plant.
        hardware_seed: seed of the hardware flights' motion-capture noise.
        preroll_s: hover time before each flight, s (mazes and studies): the vehicle takes off
            and settles first, as in the lab, so the hardware-like vehicle starts at its steady
            altitude offset and an adaptive controller has converged.
        max_shift_s: the largest log misalignment scanned for Table 1's x/y errors, s.
        generators: generators of the extension (the report's section 6.1); the first is the
            baseline the others are compared with (empty: no extension section).
        extension_accels: acceleration bounds the extension sweeps, m/s^2 (``accel`` is added).
        extension_controller_params: parameters of the report's controller in the extension,
            (key, value) pairs (None: its body-rate feed-forward on when it declares
            ``feedforward``, as the minimum-snap reference [1] flies; else its defaults).
        progress: show the studies' progress bars.
    """

    mazes: tuple[str, ...] = ("maze1", "maze2", "maze3")
    margins: tuple[float, ...] = (0.3, 0.2, 0.15)
    repeats: int = 3
    workers: int | None = None
    controllers: tuple[str, ...] = ("se3", "se3-adaptive")
    latencies: tuple[float, ...] = (0.0, 0.01, 0.02, 0.03)
    accel: float = REPORT_ACCEL_M_S2
    margin: float = REPORT_MARGIN_M
    resolution: float = REPORT_RESOLUTION_M
    hardware: HardwarePlant = HARDWARE_PLANT
    hardware_seed: int = 1
    preroll_s: float = 3.0
    max_shift_s: float = 1.0
    generators: tuple[str, ...] = (REPORT.generator, "minjerk", "minsnap", "timeopt")
    extension_accels: tuple[float, ...] = (0.75, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0, 8.0)
    extension_controller_params: tuple[tuple[str, Any], ...] | None = None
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
        n_margin = len(self.mazes) * len(self.margins) * self.repeats * max(1, len(self.controllers))
        if n_margin > DEFAULT_MAX_RUNS:
            raise StudyError(f"report: {len(self.mazes)} mazes x {len(self.margins)} margins x {self.repeats} repeats "
                             f"x {len(self.controllers)} controllers = {n_margin:.3g} runs of the margin study, more "
                             f"than {DEFAULT_MAX_RUNS:,}; ask for fewer repeats")
        if self.workers is not None and self.workers < 0:
            raise StudyError(f"report: workers must be >= 0 (0: in this process), got {self.workers}")
        if not self.controllers or len(set(self.controllers)) != len(self.controllers):
            raise StudyError(f"report: controllers must be distinct names, at least one, got {list(self.controllers)}")
        for name in self.controllers:
            try:
                plugin.load(plugin.CONTROLLERS, name)
            except PluginError as exc:
                raise StudyError(f"report: controllers: {exc}") from None
        spec = plugin.load(plugin.CONTROLLERS, self.controllers[0]).spec
        if not all(spec.has_param(k) for k in ("kp_xy", "kp_z", "damping")):
            raise StudyError(f"report: controllers: the first, {self.controllers[0]!r}, is the report's and must "
                             "declare se3's gains kp_xy, kp_z and damping")
        if not self.latencies or not all(math.isfinite(x) and x >= 0 for x in self.latencies):
            raise StudyError(f"report: latencies must be numbers >= 0 (s), got {list(self.latencies)}")
        if not (math.isfinite(self.max_shift_s) and self.max_shift_s > 0):
            raise StudyError(f"report: max_shift_s must be a number of seconds > 0, got {self.max_shift_s!r}")
        if len(set(self.generators)) != len(self.generators) or len(self.generators) == 1:
            raise StudyError(f"report: generators must be distinct names, a baseline and at least one to compare "
                             f"with it (or none: no extension), got {list(self.generators)}")
        for name in self.generators:
            try:
                gen = plugin.load(plugin.TRAJECTORIES, name)
            except PluginError as exc:
                raise StudyError(f"report: generators: {exc}") from None
            if not gen.spec.has_param("accel"):
                raise StudyError(f"report: generators: {name!r} has no 'accel' parameter for the extension to sweep")
        if self.generators and (not self.extension_accels or not all(
                math.isfinite(a) and a > 0 for a in self.extension_accels)):
            raise StudyError(f"report: extension_accels must be numbers > 0 (m/s^2), got {list(self.extension_accels)}")
        try:
            spec.bind(self.extension_params)
        except (ValueError, TypeError) as exc:
            raise StudyError(f"report: extension_controller_params: {exc}") from None

    @classmethod
    def from_args(cls, mazes: list[str] | None = None, margins: list[float] | None = None, repeats: int = 3,
                  workers: int | None = None, progress: bool = True,
                  controllers: list[str] | None = None, generators: list[str] | None = None) -> LabReportOptions:
        """Options from CLI values (None: the default): ``mazes``, ``margins`` (m), ``repeats``,
        ``workers``, ``progress``, ``controllers`` and ``generators`` (empty: no extension)."""
        kw: dict[str, Any] = {"repeats": repeats, "workers": workers, "progress": progress}
        if mazes:
            kw["mazes"] = tuple(mazes)
        if margins:
            kw["margins"] = tuple(float(m) for m in margins)
        if controllers:
            kw["controllers"] = tuple(controllers)
        if generators is not None:
            kw["generators"] = tuple(generators)
        return cls(**kw)

    @property
    def extension_params(self) -> dict[str, Any]:
        """The report's controller's parameters in the extension (:attr:`extension_controller_params` resolved)."""
        if self.extension_controller_params is not None:
            return dict(self.extension_controller_params)
        spec = plugin.load(plugin.CONTROLLERS, self.controllers[0]).spec
        return {"feedforward": True} if spec.has_param("feedforward") else {}

    @property
    def all_extension_accels(self) -> tuple[float, ...]:
        """The extension's acceleration bounds: :attr:`extension_accels` with :attr:`accel`, ascending, m/s^2."""
        return tuple(sorted({float(self.accel), *map(float, self.extension_accels)}))

    @property
    def all_latencies(self) -> tuple[float, ...]:
        """The latency study's latencies: :attr:`latencies` with 0 and the plant's, ascending."""
        return tuple(sorted({0.0, float(self.hardware.mocap_latency_s), *map(float, self.latencies)}))


@dataclass(frozen=True)
class LabReport:
    """What ``quadopt report`` wrote.

    Attributes:
        out_dir: output folder.
        markdown_path: report.md.
        figures: every figure written.
        findings: the numbers computed.
        conclusions: what they say against the lab report.
        wall_time_s: time taken, s.
    """

    out_dir: Path
    markdown_path: Path
    figures: tuple[Path, ...]
    findings: LabReportFindings
    conclusions: Conclusions
    wall_time_s: float

    @property
    def table1_text(self) -> str:
        """Table 1 beside the report's, as report.md prints it."""
        return render_table1(self.findings.table1)


@dataclass(frozen=True, eq=False)
class MazeFlights:
    """One maze flown by the nominal simulation and by the hardware-like plant (same plan and trajectory).

    Attributes:
        world: maze name.
        sim: the nominal flight.
        hardware: the hardware-like flight.
    """

    world: str
    sim: FlyResult
    hardware: FlyResult


# ---------------------------------------------------------------- mazes and Table 1


def _maze_config(world: str, opts: LabReportOptions, plant: dict[str, float], seed: int) -> FlyConfig:
    return FlyConfig(world=world, planner=REPORT.planner, trajectory=REPORT.generator, controller=opts.controllers[0],
                     accel=opts.accel, margin=opts.margin, resolution=opts.resolution, plant=plant, seed=seed,
                     preroll_s=opts.preroll_s)


def _flown(r: FlyResult, world: str, what: str) -> FlyResult:
    if r.flight is None:
        raise StudyError(f"report: the {what} flight of {world} did not fly: {r.status.value}: {r.message}")
    return r


def fly_maze(world: str, opts: LabReportOptions = LabReportOptions(),
             plant: HardwarePlant | None = None) -> MazeFlights:
    """Fly ``world`` nominally and with the hardware-like ``plant`` (default ``opts.hardware``), as ``opts`` says.

    Raises:
        StudyError: a flight failed to start (no plan or no trajectory).
    """
    plant = opts.hardware if plant is None else plant
    sim = _flown(fly(_maze_config(world, opts, {}, 0)), world, "simulation")
    hw = _flown(fly(_maze_config(world, opts, plant.as_plant(), opts.hardware_seed)), world, "hardware-like")
    return MazeFlights(world=world, sim=sim, hardware=hw)


def _paired(sim: FlyResult, hw: FlyResult, world: str) -> int:
    s, h = sim.flight, hw.flight
    n = min(s.t.size, h.t.size)
    if s.t.size != h.t.size:
        logger.warning("report: %s: the flights have %d and %d samples (%s / %s); comparing the first %d",
                       world, s.t.size, h.t.size, sim.status.value, hw.status.value, n)
    return n


def _axis_errors(sim: FlyResult, hw: FlyResult, world: str) -> AxisErrors:
    """Table 1's statistic of ``hw`` against ``sim``, from the true state and from the mocap log."""
    s, h = sim.flight, hw.flight
    n = _paired(sim, hw, world)
    e = tracking_errors(h.position[:n], s.position[:n], h.velocity[:n], s.velocity[:n])
    logged_v = np.gradient(h.measured_position, h.t, axis=0)
    lg = tracking_errors(h.measured_position[:n], s.position[:n], logged_v[:n], s.velocity[:n])

    def t3(a: np.ndarray) -> tuple[float, float, float]:
        return (float(a[0]), float(a[1]), float(a[2]))

    return AxisErrors(position_pct=t3(e.mae_pct), velocity_pct=t3(e.velocity_mae_pct),
                      logged_velocity_pct=t3(lg.velocity_mae_pct), position_mae_m=t3(e.mae_m))


def maze_findings(flights: MazeFlights, figures: tuple[FigureRef, ...] = ()) -> MazeFindings:
    """The numbers of one maze's ``flights`` (with its ``figures``)."""
    sim, hw = flights.sim, flights.hardware
    s, h = sim.flight, hw.flight
    n = _paired(sim, hw, flights.world)
    return MazeFindings(
        world=flights.world, n_waypoints=int(sim.plan.waypoints.shape[0]), path_length_m=sim.plan.path_length_m,
        pruned_length_m=sim.plan.pruned_length_m, flight_time_s=float(sim.trajectory.duration),
        sim_status=sim.status.value, hardware_status=hw.status.value,
        sim_rmse_m=sim.metrics.position_rmse_m, hardware_rmse_m=hw.metrics.position_rmse_m,
        sim_max_xy_error_m=sim.metrics.max_horizontal_error_m,
        hardware_max_xy_error_m=hw.metrics.max_horizontal_error_m,
        z_offset_m=float(np.median(s.position[:n, 2] - h.position[:n, 2])),
        mean_abs_position_m=tuple(float(v) for v in np.abs(s.position[:n]).mean(axis=0)),
        mean_abs_velocity_m_s=tuple(float(v) for v in np.abs(s.velocity[:n]).mean(axis=0)),
        errors=_axis_errors(sim, hw, flights.world), n_samples=n, figures=figures)


def _mean3(rows: list[tuple[float, float, float]]) -> tuple[float, float, float]:
    m = np.mean(np.asarray(rows, dtype=float), axis=0)
    return (float(m[0]), float(m[1]), float(m[2]))


def table1(mazes: tuple[MazeFindings, ...] | list[MazeFindings]) -> Table1:
    """Table 1 from the ``mazes``' findings: each statistic averaged over them."""
    pos = _mean3([m.errors.position_pct for m in mazes])
    vel = _mean3([m.errors.velocity_pct for m in mazes])
    logv = _mean3([m.errors.logged_velocity_pct for m in mazes])
    mae = _mean3([m.errors.position_mae_m for m in mazes])
    den = _mean3([m.mean_abs_position_m for m in mazes])
    vden = _mean3([m.mean_abs_velocity_m_s for m in mazes])
    rows = tuple(Table1Row(axis=a, report=REPORT.table1_row(a), position_pct=pos[k], velocity_pct=vel[k],
                           logged_velocity_pct=logv[k], position_mae_m=mae[k], mean_abs_position_m=den[k],
                           mean_abs_velocity_m_s=vden[k]) for k, a in enumerate("xyz"))
    return Table1(mazes=tuple(m.world for m in mazes), rows=rows)


def _misalignment(flights: list[MazeFlights], max_shift_s: float) -> tuple[float, float]:
    """Per x, y: the shift of the hardware-like log behind the simulation at which Table 1's
    position error (averaged over the mazes) reaches the report's, s (NaN: not up to ``max_shift_s``)."""
    curves, dt = [], None
    for fl in flights:
        s, h = fl.sim.flight, fl.hardware.flight
        n = min(s.t.size, h.t.size)
        dt = float(np.median(np.diff(s.t)))
        den = np.abs(s.position[:n, :2]).mean(axis=0)
        k_max = min(int(round(max_shift_s / dt)), n - 2)
        curves.append([100.0 * np.abs(h.position[k:n, :2] - s.position[:n - k, :2]).mean(axis=0) / den
                       for k in range(k_max + 1)])
    if not curves or dt is None:
        return (math.nan, math.nan)
    k_common = min(len(c) for c in curves)
    mean = np.mean([np.asarray(c[:k_common]) for c in curves], axis=0)  # (k, 2)
    shifts = [k * dt for k in range(k_common)]
    return tuple(crossing(shifts, list(mean[:, j]), REPORT.table1_row(a).position_pct)  # type: ignore[return-value]
                 for j, a in enumerate("xy"))


def _xy_explanation(opts: LabReportOptions, flights: list[MazeFlights], mazes: tuple[MazeFindings, ...]
                    ) -> XYExplanation:
    """Table 1's errors for each hardware-like factor alone (flown), the full plant, and the log misalignment."""
    full = tuple(opts.hardware.as_plant())
    variants = []
    for key in full:
        plant = opts.hardware.only(key)
        errs = []
        for fl in flights:
            hw = _flown(fly(_maze_config(fl.world, opts, plant.as_plant(), opts.hardware_seed)), fl.world, key)
            errs.append(_axis_errors(fl.sim, hw, fl.world))
        variants.append(PlantVariantErrors(factors=(key,), errors=_mean_errors(errs)))
    variants.append(PlantVariantErrors(factors=full, errors=_mean_errors([m.errors for m in mazes])))
    return XYExplanation(variants=tuple(variants), full_factors=full,
                         misalignment_s=_misalignment(flights, opts.max_shift_s), max_shift_s=opts.max_shift_s)


def _mean_errors(errs: list[AxisErrors]) -> AxisErrors:
    return AxisErrors(position_pct=_mean3([e.position_pct for e in errs]),
                      velocity_pct=_mean3([e.velocity_pct for e in errs]),
                      logged_velocity_pct=_mean3([e.logged_velocity_pct for e in errs]),
                      position_mae_m=_mean3([e.position_mae_m for e in errs]))


# ---------------------------------------------------------------- step response and gains


def _gains(controller: str) -> ControllerGains:
    c = make_controller(controller)
    kp, kd = se3_gains(c.params)
    loop = attitude_loop()
    return ControllerGains(controller=controller, kp=tuple(float(v) for v in kp), kd=tuple(float(v) for v in kd),
                           damping=float(c.params.damping), k_r=tuple(loop.k_r), k_w=tuple(loop.k_w))


def _steps(opts: LabReportOptions) -> tuple[StepFindings, Any, Any]:
    """Figure 1's findings and the nominal and hardware-like y steps (for the figure)."""
    from quadopt.step import step_response

    plant = make_plant(**opts.hardware.as_plant())
    base = make_controller(opts.controllers[0])
    nominal = step_response("y", 1.0, duration=8.0, controller=base)
    hardware = step_response("y", 1.0, duration=8.0, plant=plant, seed=opts.hardware_seed,
                             controller=make_controller(opts.controllers[0]))
    z_size = 0.5
    z_steps = []
    for name in opts.controllers:
        r = step_response("z", z_size, duration=10.0, plant=plant, seed=opts.hardware_seed,
                          controller=make_controller(name))
        z_steps.append(ControllerStep(controller=name, info=r.info, status=r.status.value))
    found = StepFindings(axis="y", size_m=1.0, simulated=nominal.info, hardware=hardware.info, ideal=nominal.ideal,
                         linearised=nominal.linear, z_size_m=z_size, z_steps=tuple(z_steps))
    return found, nominal, hardware


# ---------------------------------------------------------------- studies


def _spec_records(spec: StudySpec, study_dir: Path) -> dict[str, RunRecord]:
    """The records of ``spec``'s runs in ``study_dir``, by run id: a folder reused by an earlier
    ``quadopt report`` with other options (repeats, margins, plant) also holds runs of that spec."""
    ids = {r.run_id for r in spec.runs()}
    return {rid: rec for rid, rec in read_records(study_dir).items() if rid in ids}


def _study_base(opts: LabReportOptions, name: str, description: str) -> dict[str, Any]:
    return {"name": name, "description": description, "worlds": list(opts.mazes), "planners": [REPORT.planner],
            "trajectories": [REPORT.generator], "controllers": list(opts.controllers), "seed": 0, "accel": opts.accel,
            "resolution": opts.resolution, "preroll_s": opts.preroll_s}


def _metric(rec: RunRecord, key: str) -> float:
    v = rec.metrics.get(key)
    try:
        x = float(v)
    except (TypeError, ValueError):
        return math.nan
    return x if math.isfinite(x) else math.nan


def _agg(recs: list[RunRecord], key: str, fn: Any) -> float:
    v = [x for x in (_metric(r, key) for r in recs) if math.isfinite(x)]
    return float(fn(v)) if v else math.nan


def _margin_study(opts: LabReportOptions, out_dir: Path) -> tuple[tuple[MarginFindings, ...], Path]:
    """Every maze at every margin with every controller on the hardware-like plant, through the study runner."""
    data = {"study": {**_study_base(opts, "lab_margins", "The discussion's claim: the mazes at smaller margins (A*, "
                                    "bang-bang at the report's acceleration, hardware-like plant), per controller."),
                      "repeats": opts.repeats},
            "sweep": {"margin": list(opts.margins)},
            "plant": opts.hardware.as_plant()}
    spec = spec_from_mapping(data, source="quadopt report (margin study)")
    study_dir = out_dir / "margin_study"
    run_study(spec, study_dir, workers=opts.workers, progress=opts.progress)
    records = _spec_records(spec, study_dir)
    out = []
    for ctrl in opts.controllers:
        rows = []
        for world in opts.mazes:
            for m in opts.margins:
                recs = [r for r in records.values() if r.params["world"] == world and r.params["margin"] == m
                        and r.params["controller"] == ctrl]
                ok = [r for r in recs if r.status == "success"]
                planned = ok or recs
                rows.append(MarginRow(
                    controller=ctrl, world=world, margin_m=m, n=len(recs), n_success=len(ok),
                    n_collisions=sum(r.status == "collision" for r in recs),
                    flight_time_s=_agg(planned, "flight_time_s", np.mean),
                    path_length_m=_agg(planned, "path_length_m", np.mean),
                    pruned_length_m=_agg(planned, "pruned_length_m", np.mean),
                    max_xy_error_m=_agg(recs, "max_horizontal_error_m", np.max),
                    max_z_error_m=_agg(recs, "max_vertical_error_m", np.max),
                    mean_z_error_m=_agg(recs, "mean_z_error_m", np.mean),
                    min_clearance_m=_agg(recs, "min_clearance_m", np.min),
                    statuses=tuple(sorted({r.status for r in recs}))))
        out.append(MarginFindings(controller=ctrl, baseline_margin_m=opts.margins[0], rows=tuple(rows)))
    return tuple(out), study_dir


def _latency_study(opts: LabReportOptions, out_dir: Path) -> tuple[tuple[LatencyFindings, ...], Path]:
    """The largest x/y error against motion-capture latency, per controller (the rest of the plant fixed)."""
    plant = {k: v for k, v in opts.hardware.as_plant().items() if k != "mocap_latency_s"}
    lats = opts.all_latencies
    data = {"study": {**_study_base(opts, "lab_latency", "Largest x/y tracking error against motion-capture "
                                    "latency (A*, bang-bang at the report's acceleration and margin, hardware-like "
                                    "plant), per controller."), "repeats": 1, "margin": opts.margin},
            "sweep": {"plant.mocap_latency_s": list(lats)},
            "plant": plant}
    spec = spec_from_mapping(data, source="quadopt report (latency study)")
    study_dir = out_dir / "latency_study"
    run_study(spec, study_dir, workers=opts.workers, progress=opts.progress)
    records = list(_spec_records(spec, study_dir).values())
    out = []
    for ctrl in opts.controllers:
        errs = tuple(_agg([r for r in records if r.params["controller"] == ctrl
                           and r.params["plant.mocap_latency_s"] == lat], "max_horizontal_error_m", np.max)
                     for lat in lats)
        out.append(LatencyFindings(controller=ctrl, margin_m=opts.margin, latencies_s=lats, max_xy_error_m=errs))
    return tuple(out), study_dir


def _extension_spec(opts: LabReportOptions) -> StudySpec:
    base = {k: v for k, v in _study_base(opts, "lab_extension", "The report's extension (section 6.1): every "
                                         "generator through the mazes at each acceleration bound (A*, the report's "
                                         "margin, hardware-like plant, the report's controller).").items()
            if k != "accel"}
    data: dict[str, Any] = {
        "study": {**base, "trajectories": list(opts.generators), "controllers": [opts.controllers[0]], "repeats": 1,
                  "margin": opts.margin},
        "sweep": {"accel": list(opts.all_extension_accels)},
        "plant": opts.hardware.as_plant()}
    if opts.extension_params:
        data["controller_params"] = opts.extension_params
    return spec_from_mapping(data, source="quadopt report (extension study)")


def _extension_study(opts: LabReportOptions, out_dir: Path) -> tuple[ExtensionFindings, Path, StudySpec]:
    """Every generator through every maze at every acceleration bound on the hardware-like plant."""
    spec = _extension_spec(opts)
    study_dir = out_dir / "extension_study"
    run_study(spec, study_dir, workers=opts.workers, progress=opts.progress)
    runs = tuple(GeneratorRun(
        generator=r.params["trajectory"], world=r.params["world"], accel_m_s2=float(r.params["accel"]),
        status=r.status, flight_time_s=_metric(r, "flight_time_s"), max_xy_error_m=_metric(r, "max_horizontal_error_m"),
        max_z_error_m=_metric(r, "max_vertical_error_m"), min_clearance_m=_metric(r, "min_clearance_m"),
        generation_time_s=_metric(r, "trajectory_time_s"), feasible=not r.metrics.get("feasibility_violations"))
        for r in _spec_records(spec, study_dir).values())
    found = ExtensionFindings(controller=opts.controllers[0], controller_params=tuple(opts.extension_params.items()),
                              mazes=tuple(opts.mazes), generators=tuple(opts.generators),
                              accels_m_s2=opts.all_extension_accels, report_accel_m_s2=float(opts.accel),
                              threshold_m=REPORT.xy_tracking_m.value, runs=runs)
    return found, study_dir, spec


def _extension_figures(found: ExtensionFindings, spec: StudySpec, fig_dir: Path, out_dir: Path
                       ) -> tuple[FigureRef, ...]:
    """The sweep figure, and each generator's speed through each maze at its fastest tracked setting
    (the report's acceleration when none is tracked), re-flown from the study's own run."""
    from quadopt.studies.lab_report_figures import extension_figure, speed_figure

    sweep = save_figure(extension_figure(found), fig_dir / "extension_generators.png")
    chosen = {g: (s.accel_m_s2 if (s := found.fastest(g)) is not None else found.report_accel_m_s2)
              for g in found.generators}
    flown: dict[str, list[tuple[str, FlyResult]]] = {w: [] for w in found.mazes}
    for run in spec.runs():
        g, w = run.params["trajectory"], run.params["world"]
        if float(run.params["accel"]) == chosen[g]:
            label = f"{g} ({chosen[g]:g} m/s²{'' if found.setting(g, chosen[g]).tracked else ', not tracked'})"
            flown[w].append((label, fly(run.config())))
    speed = save_figure(speed_figure(flown), fig_dir / "extension_speed.png")
    return (FigureRef("Extension: total flight time and largest x/y error against the acceleration bound, per "
                      "generator (hardware-like plant)", sweep.relative_to(out_dir)),
            FigureRef("Extension: flown speed per maze, each generator at its fastest tracked setting",
                      speed.relative_to(out_dir)))


def _summarise(study_dir: Path, out_dir: Path) -> StudySummaryRef:
    """Write the study report of ``study_dir``; a failure is recorded in the result, not fatal."""
    from quadopt.studies.report import write_study_report

    rel = study_dir.relative_to(out_dir)
    try:
        files = write_study_report(study_dir)
    except Exception as exc:  # the summary is an extra: the report records why it is missing
        logger.warning("report: the summary of %s could not be written: %s: %s", study_dir, type(exc).__name__, exc)
        return StudySummaryRef(name=study_dir.name, folder=rel, error=f"{type(exc).__name__}: {exc}")
    return StudySummaryRef(name=study_dir.name, folder=rel,
                           files=tuple(Path(p).relative_to(out_dir) for p in files))


# ---------------------------------------------------------------- the report


def _figure_stem(world: str, worlds: Sequence[str]) -> str:
    """The part of a figure's file name that names ``world`` (a shipped name or a world file's path)
    among ``worlds``: the file's stem (``w1/neg.json`` -> ``neg``) with every character but letters,
    digits, ``-`` and ``_`` as ``_``; where an earlier one of ``worlds`` has that name, a number after
    it (``neg_2``); never a folder, so the figure stays in the report's figures/ folder."""
    def stem(w: str) -> str:
        return "".join(ch if ch.isalnum() or ch in "-_" else "_" for ch in Path(w).stem) or "world"

    names: dict[str, str] = {}
    for w in dict.fromkeys([*worlds, world]):  # the first of a stem keeps it; the next take _2, _3, ...
        name, k = stem(w), 1
        while name in names.values():
            k += 1
            name = f"{stem(w)}_{k}"
        names[w] = name
    return names[world]


def _maze_figure_refs(flights: MazeFlights, fig_dir: Path, out_dir: Path,
                      worlds: Sequence[str]) -> tuple[FigureRef, ...]:
    from quadopt.studies.lab_report_figures import MAZE_FIGURE_KINDS, maze_figures

    nums = REPORT_FIGURES.get(flights.world, (None,) * len(MAZE_FIGURE_KINDS))
    captions = tuple((f"Figure {n}: " if n else "") + f"{what}, {flights.world}"
                     for n, (_, what) in zip(nums, MAZE_FIGURE_KINDS))
    refs = []
    for fig, n, (stem, _), caption in zip(maze_figures(flights.sim, flights.hardware, captions), nums,
                                          MAZE_FIGURE_KINDS, captions):
        name = (f"fig{n:02d}_" if n else "") + f"{_figure_stem(flights.world, worlds)}_{stem}.png"
        path = save_figure(fig, fig_dir / name)
        refs.append(FigureRef(caption=caption, path=path.relative_to(out_dir), report_number=n))
    return tuple(refs)


def compute_lab_report(out_dir: Path, opts: LabReportOptions = LabReportOptions()) -> LabReportFindings:
    """Fly and measure everything ``quadopt report`` states, writing the figures and the studies'
    records into ``out_dir`` (figures/, margin_study/, latency_study/) with the options ``opts``."""
    from quadopt.studies.lab_report_figures import margin_figure, step_figure

    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    fig_dir = out_dir / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)

    step, nominal, hardware = _steps(opts)
    step_path = save_figure(step_figure(nominal, hardware), fig_dir / "fig01_step_response_y.png")
    figures = [FigureRef("Figure 1: step response in y (simulated, hardware-like plant, ideal, linearised)",
                         step_path.relative_to(out_dir), 1)]

    flights = [fly_maze(w, opts) for w in opts.mazes]
    mazes = tuple(maze_findings(fl, _maze_figure_refs(fl, fig_dir, out_dir, opts.mazes)) for fl in flights)
    t1 = table1(mazes)
    xy = _xy_explanation(opts, flights, mazes)

    margin_studies, margin_dir = _margin_study(opts, out_dir)
    latency_studies, latency_dir = _latency_study(opts, out_dir)
    studies = [_summarise(margin_dir, out_dir), _summarise(latency_dir, out_dir)]
    extension = None
    if opts.generators:
        extension, ext_dir, ext_spec = _extension_study(opts, out_dir)
        studies.append(_summarise(ext_dir, out_dir))
        extension = replace(extension, figures=_extension_figures(extension, ext_spec, fig_dir, out_dir))
    v = crazyflie2()
    body_radius = v.arm_length + PROPELLER_RADIUS_M
    mpath = save_figure(margin_figure(margin_studies, REPORT.xy_tracking_m.value, body_radius),
                        fig_dir / "margin_study_errors.png")
    figures.append(FigureRef("Largest tracking errors and smallest clearance against the margin, per controller",
                             mpath.relative_to(out_dir)))
    return LabReportFindings(
        mazes=tuple(opts.mazes), accel_m_s2=opts.accel, margin_m=opts.margin, resolution_m=opts.resolution,
        preroll_s=opts.preroll_s, repeats=opts.repeats, controllers=tuple(opts.controllers),
        vehicle_mass_kg=v.mass, body_radius_m=body_radius, hardware=opts.hardware,
        gains=_gains(opts.controllers[0]), step=step, maze_results=mazes, table1=t1, xy_explanation=xy,
        margin_studies=margin_studies, latency_studies=latency_studies, studies=tuple(studies), figures=tuple(figures),
        extension=extension, wall_time_s=time.perf_counter() - t0)


def check_lab_report_outputs(out_dir: Path) -> None:
    """Refuse, before any flight, a folder in which the report's files could not be written
    (``report.md`` or a figure a folder, say, or its studies' reports).

    Args:
        out_dir: the report's folder (a missing one passes).
    Raises:
        StudyError: such a file.
    """
    from quadopt.studies.report import check_report_outputs

    try:
        check_files_replaceable(out_dir, "report --out", ("report.md",))
        check_files_replaceable(out_dir / "figures", "report --out", patterns=("*.png",))
    except OutputError as exc:
        raise StudyError(str(exc)) from None
    for name in ("margin_study", "latency_study", "extension_study"):
        check_report_outputs(out_dir / name)


def write_lab_report(out_dir: Path, opts: LabReportOptions = LabReportOptions()) -> LabReport:
    """Reproduce the lab report into ``out_dir`` (report.md, figures/, margin_study/, latency_study/)
    with the options ``opts``: compute the findings, conclude, render; returns what was written."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    check_lab_report_outputs(out_dir)
    findings = compute_lab_report(out_dir, opts)
    conclusions = conclude(findings)
    path = out_dir / "report.md"
    with atomic_write(path, "w") as f:
        f.write(render_markdown(findings, conclusions))
    return LabReport(out_dir=out_dir, markdown_path=path,
                     figures=tuple(out_dir / r.path for r in findings.all_figures()), findings=findings,
                     conclusions=conclusions, wall_time_s=time.perf_counter() - t0)
