"""``quadopt report``'s findings: the lab report as data, what we computed, and the conclusions.

Three layers, all plain frozen dataclasses (no flights, no files), so a test can build any of
them by hand:

1. **The report as data** (:data:`REPORT`): every number the lab report states that we compare
   with, as a :class:`Reading` (a value with how the report states it: "≈ 2.5 s", "< 1.5 %",
   "0.10-0.15 m") and its source. The tolerances of every comparison are module constants,
   declared once (:data:`FIGURE_READING_REL_TOL`, :data:`OFFSET_PREDICTION_REL_TOL`, ...).
2. **Findings** (:class:`LabReportFindings`): the numbers ``quadopt report`` computed (step
   metrics, per-maze errors, Table 1, the one-factor plant variants, the margin and latency
   studies per controller).
3. **Conclusions** (:class:`Conclusions`, from :func:`conclude`): each comparison as an object
   holding its inputs, the numbers it used and a verdict (an enum). The renderer
   (:mod:`quadopt.studies.lab_report_render`) maps verdicts to sentences; it decides nothing.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from quadopt.metrics import StepInfo
from quadopt.planning import REPORT_MARGIN_M
from quadopt.studies.hardware import HardwarePlant

if TYPE_CHECKING:  # the extension's module builds on this one's Verdict and FigureRef
    from quadopt.studies.lab_report_extension import ExtensionConclusion, ExtensionFindings

__all__ = [
    "Relation", "Verdict", "Limit", "XYLimit", "ReadingKind", "Reading", "StepReadings", "Table1Reading",
    "ReportGains", "LabReportReadings", "REPORT", "FIGURE_READING_REL_TOL", "OFFSET_PREDICTION_REL_TOL",
    "TABLE1_FACTOR_TOL", "OFFSET_REMOVED_M", "ERROR_TIE_M", "LOG_EXPLAINS_FRACTION", "MISALIGNMENT_AGREE_S",
    "AXES", "FigureRef", "StudySummaryRef", "ControllerGains", "ControllerStep", "StepFindings", "AxisErrors",
    "MazeFindings", "Table1Row", "Table1", "PlantVariantErrors", "XYExplanation", "MarginRow", "Savings",
    "MarginFindings", "LatencyFindings", "LabReportFindings", "ReadingCheck", "StepCheck", "GainsCheck",
    "StepConclusions", "OffsetConclusion", "AxisRatio", "Table1Conclusion", "XYExplanationConclusion",
    "PremiseCheck", "MarginClaim", "LimitConclusion", "AdaptiveAnswer", "Conclusions", "conclude", "crossing",
]

AXES = ("x", "y", "z")


# ------------------------------------------------------------------ verdicts


class Relation(enum.Enum):
    """Where a number lies against a reading's agreeing range (or a threshold)."""

    BELOW = "below"
    """Under the range: smaller, shorter, less."""
    WITHIN = "within"
    """Inside the range: agrees (matches, holds)."""
    ABOVE = "above"
    """Over the range: larger, longer, more."""
    UNDEFINED = "undefined"
    """The number is NaN (not measured, or the flight did not settle)."""


class Verdict(enum.Enum):
    """Whether a claim holds."""

    HOLDS = "holds"
    """Every part of it holds."""
    PARTLY = "partly"
    """Some parts hold, others do not (the conclusion's fields say which)."""
    DOES_NOT_HOLD = "does_not_hold"
    """It fails."""
    NOT_TESTED = "not_tested"
    """Nothing flown tests it (e.g. no claimed margin among the margins flown)."""


class Limit(enum.Enum):
    """Which tracking error is the larger, i.e. what limits how small the margin can be."""

    ALTITUDE = "altitude"
    """The largest vertical error exceeds the largest horizontal one by more than :data:`ERROR_TIE_M`."""
    HORIZONTAL = "horizontal"
    """The largest horizontal (x/y) error exceeds the largest vertical one by more than :data:`ERROR_TIE_M`."""
    BOTH = "both"
    """They are within :data:`ERROR_TIE_M` of each other."""
    UNDEFINED = "undefined"
    """No error was measured."""


class XYLimit(enum.Enum):
    """What keeps the x/y error above (or under) the report's 0.10 m, from flights with and without latency."""

    NONE = "none"
    """The x/y error stays under the threshold even with the plant's latency."""
    LATENCY = "latency"
    """Under the threshold without latency, over it with the plant's latency: latency takes it over."""
    TRACKING = "tracking"
    """Over the threshold even without latency: the controller's tracking of the trajectory alone exceeds it."""
    UNDEFINED = "undefined"
    """A number is missing (no latency-free flight, or no flight at the plant's latency)."""


# ------------------------------------------------------------------ the report, as data

#: A value the report reads off a figure as "approximately v" agrees within ±10 % of v.
FIGURE_READING_REL_TOL = 0.10
#: The flown altitude offset agrees with the PD prediction g (m_p/m_m - 1) / K_p,z within ±10 %.
OFFSET_PREDICTION_REL_TOL = 0.10
#: Our Table 1 error and the lab's are "comparable" within this factor of each other (either way).
TABLE1_FACTOR_TOL = 2.0
#: An altitude offset at most this large (m) counts as removed: a fifth of the report's 0.10 m lower bound.
OFFSET_REMOVED_M = 0.02
#: Two error magnitudes within this distance (m) of each other are comparable (:class:`Limit`).
ERROR_TIE_M = 0.01
#: The mocap-log velocity error "explains" the report's velocity error when it reaches this fraction of it.
LOG_EXPLAINS_FRACTION = 0.9
#: Two time misalignments (s) within this distance agree (one log shift reproduces both axes).
MISALIGNMENT_AGREE_S = 0.05


class ReadingKind(enum.Enum):
    """How the report states a number."""

    APPROX = "approx"
    """"≈ v" (read off a figure): agrees within ±:data:`FIGURE_READING_REL_TOL` of v."""
    BELOW = "below"
    """"< v" / "never greater than v": an upper bound; agrees at or under v."""
    RANGE = "range"
    """"lo-hi": agrees inside [lo, hi]."""


@dataclass(frozen=True, slots=True)
class Reading:
    """A number the lab report states.

    Attributes:
        quantity: what it measures.
        unit: its unit ("s", "%", "m").
        kind: how the report states it.
        value: the number (APPROX, BELOW) or the range's lower end (RANGE).
        high: the range's upper end (RANGE only; NaN otherwise).
        source: where in the report.
    """

    quantity: str
    unit: str
    kind: ReadingKind
    value: float
    high: float = math.nan
    source: str = ""

    @property
    def bounds(self) -> tuple[float, float]:
        """The agreeing range [low, high] (low = -inf for an upper bound)."""
        if self.kind is ReadingKind.APPROX:
            tol = FIGURE_READING_REL_TOL * abs(self.value)
            return self.value - tol, self.value + tol
        if self.kind is ReadingKind.BELOW:
            return -math.inf, self.value
        return self.value, self.high

    def compare(self, x: float) -> Relation:
        """Where ``x`` lies against :attr:`bounds`."""
        return _relation(x, *self.bounds)


def _relation(x: float, low: float, high: float) -> Relation:
    if x is None or not math.isfinite(x):
        return Relation.UNDEFINED
    if x < low:
        return Relation.BELOW
    if x > high:
        return Relation.ABOVE
    return Relation.WITHIN


@dataclass(frozen=True, slots=True)
class StepReadings:
    """The report's reading of its Figure 1 (section 2.1: a step in y inside a cube trajectory).

    Attributes:
        rise_time_s: "the rise time close to 1.6 s".
        settling_time_s: "the settling time to be approximately 2.5 s".
        overshoot_pct: "the overshoot ≈ 1 %".
        steady_state_error_pct: "the steady state error less than 1.5 %".
    """

    rise_time_s: Reading
    settling_time_s: Reading
    overshoot_pct: Reading
    steady_state_error_pct: Reading

    def items(self) -> tuple[tuple[str, Reading], ...]:
        """(StepInfo field, reading) pairs, in the report's order of a step table."""
        return (("rise_time_s", self.rise_time_s), ("settling_time_s", self.settling_time_s),
                ("overshoot_pct", self.overshoot_pct), ("steady_state_error_pct", self.steady_state_error_pct))


@dataclass(frozen=True, slots=True)
class Table1Reading:
    """One row of the report's Table 1 (mean absolute errors in % of the mean value).

    Attributes:
        axis: "x", "y" or "z".
        position_pct: position error, %.
        velocity_pct: velocity error, %.
    """

    axis: str
    position_pct: float
    velocity_pct: float


@dataclass(frozen=True, slots=True)
class ReportGains:
    """The report's final gains (eqs. 6-9).

    Attributes:
        kp: K_p diagonal, 1/s^2 (eq. 6).
        damping: K_d = 2 damping sqrt(K_p) (eq. 7: 2 sqrt(K_p), critical damping).
        k_r: K_R per body axis, 1/s^2 (eq. 8).
        k_w: K_w per body axis, 1/s (eq. 9).
    """

    kp: tuple[float, float, float]
    damping: float
    k_r: tuple[float, float, float]
    k_w: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class LabReportReadings:
    """Every number of the lab report that ``quadopt report`` compares with.

    Attributes:
        step: Figure 1's reading.
        altitude_offset_m: "a consistent steady state error of 0.10-0.15 m" in z (section 5).
        xy_tracking_m: "the tracking in the x/y-directions was never greater than 0.10 m" (section 5).
        baseline_margin_m: the margin the mazes were planned with (section 3), m.
        claimed_margins_m: "could have been decreased from 0.3 m to 0.15-0.2 m" (section 5).
        xy_vs_simulator_pct: "the x,y position ... maintained an error below 10 % that of the simulator" (section 6).
        table1: Table 1, per axis.
        gains: eqs. 6-9 (to check the controller against: it prints its own).
        generator: the trajectory generator it flew (eq. 10), the extension's baseline by default.
        planner: the planner it flew (grid A*).
    """

    step: StepReadings
    altitude_offset_m: Reading
    xy_tracking_m: Reading
    baseline_margin_m: float
    claimed_margins_m: Reading
    xy_vs_simulator_pct: Reading
    table1: tuple[Table1Reading, ...]
    gains: ReportGains
    generator: str = "bangbang"
    planner: str = "astar"

    def table1_row(self, axis: str) -> Table1Reading:
        """Table 1's row of ``axis``."""
        return next(r for r in self.table1 if r.axis == axis)


#: The lab report, as data: the one place its numbers are written.
REPORT = LabReportReadings(
    step=StepReadings(
        rise_time_s=Reading("rise time", "s", ReadingKind.APPROX, 1.6, source="section 2.1, Figure 1"),
        settling_time_s=Reading("settling time", "s", ReadingKind.APPROX, 2.5, source="section 2.1, Figure 1"),
        overshoot_pct=Reading("overshoot", "%", ReadingKind.APPROX, 1.0, source="section 2.1, Figure 1"),
        steady_state_error_pct=Reading("steady-state error", "%", ReadingKind.BELOW, 1.5,
                                       source="section 2.1, Figure 1")),
    altitude_offset_m=Reading("altitude steady-state error", "m", ReadingKind.RANGE, 0.10, 0.15, source="section 5"),
    xy_tracking_m=Reading("x/y tracking error", "m", ReadingKind.BELOW, 0.10, source="section 5"),
    baseline_margin_m=REPORT_MARGIN_M,
    claimed_margins_m=Reading("safety margin", "m", ReadingKind.RANGE, 0.15, 0.2, source="section 5"),
    xy_vs_simulator_pct=Reading("x/y position error against the simulator", "%", ReadingKind.BELOW, 10.0,
                                source="section 6"),
    table1=(Table1Reading("x", 7.99, 47.75), Table1Reading("y", 3.56, 51.40), Table1Reading("z", 18.84, 248.63)),
    gains=ReportGains(kp=(5.0, 5.0, 11.0), damping=1.0, k_r=(500.0, 500.0, 500.0), k_w=(70.0, 70.0, 70.0)),
)


# ------------------------------------------------------------------ findings


@dataclass(frozen=True, slots=True)
class FigureRef:
    """A figure written by the report.

    Attributes:
        caption: its caption.
        path: the file, relative to the report's folder.
        report_number: the lab report's figure number it reproduces (None: an extra figure).
    """

    caption: str
    path: Path
    report_number: int | None = None


@dataclass(frozen=True, slots=True)
class StudySummaryRef:
    """A study flown for the report and its summary.

    Attributes:
        name: study name (its folder under the report's).
        folder: the study folder, relative to the report's.
        files: summary files written, relative to the report's folder (empty if it failed).
        error: why the summary could not be written (None: it was).
    """

    name: str
    folder: Path
    files: tuple[Path, ...] = ()
    error: str | None = None


@dataclass(frozen=True, slots=True)
class ControllerGains:
    """The gains the report's controller flies, read from the controller and the onboard loop.

    Attributes:
        controller: registered name.
        kp: K_p per world axis, 1/s^2, (3,).
        kd: K_d per world axis, 1/s, (3,).
        damping: damping ratio (K_d = 2 damping sqrt(K_p)).
        k_r: onboard K_R per body axis, 1/s^2, (3,).
        k_w: onboard K_w per body axis, 1/s, (3,).
    """

    controller: str
    kp: tuple[float, float, float]
    kd: tuple[float, float, float]
    damping: float
    k_r: tuple[float, float, float]
    k_w: tuple[float, float, float]

    @property
    def natural_frequency_xy(self) -> float:
        """sqrt(K_p,x), rad/s: the x/y loop's natural frequency."""
        return math.sqrt(self.kp[0])


@dataclass(frozen=True, slots=True)
class ControllerStep:
    """A step response flown by one controller.

    Attributes:
        controller: registered name.
        info: its characteristics (NaN if it did not settle).
        status: the step's status value.
    """

    controller: str
    info: StepInfo
    status: str = "settled"


@dataclass(frozen=True, slots=True)
class StepFindings:
    """Figure 1: the step in y (and the step in z that shows the altitude offset).

    Attributes:
        axis: the step's axis ("y", as the report).
        size_m: its size, m.
        simulated: nominal plant.
        hardware: hardware-like plant.
        ideal: the ideal second-order loop s^2 + K_d s + K_p.
        linearised: the linearised loop with the attitude loop.
        z_size_m: size of the z step, m.
        z_steps: the z step on the hardware-like plant, per controller.
    """

    axis: str
    size_m: float
    simulated: StepInfo
    hardware: StepInfo
    ideal: StepInfo
    linearised: StepInfo
    z_size_m: float
    z_steps: tuple[ControllerStep, ...]

    def columns(self) -> tuple[tuple[str, StepInfo], ...]:
        """(column name, info) of the y step: simulated, hardware-like, ideal, linearised."""
        return (("simulated", self.simulated), ("hardware-like", self.hardware), ("ideal", self.ideal),
                ("linearised", self.linearised))


@dataclass(frozen=True, slots=True)
class AxisErrors:
    """Per-axis mean absolute errors of one flight against another (Table 1's statistic).

    Attributes:
        position_pct: position error, % of the mean absolute reference position, (x, y, z).
        velocity_pct: velocity error (true state), % of the mean absolute reference speed.
        logged_velocity_pct: velocity error from what a motion-capture log holds (noisy, delayed
            position, differentiated), %.
        position_mae_m: position error, m.
    """

    position_pct: tuple[float, float, float]
    velocity_pct: tuple[float, float, float]
    logged_velocity_pct: tuple[float, float, float]
    position_mae_m: tuple[float, float, float] = (math.nan, math.nan, math.nan)


@dataclass(frozen=True, slots=True)
class MazeFindings:
    """One maze flown by the nominal simulation and by the hardware-like plant (same plan, trajectory).

    Attributes:
        world: maze name.
        n_waypoints: pruned waypoints.
        path_length_m: A* path length, m.
        pruned_length_m: waypoint polyline length, m.
        flight_time_s: trajectory duration, s.
        sim_status: the nominal flight's status.
        hardware_status: the hardware-like flight's status.
        sim_rmse_m: nominal RMS tracking error, m.
        hardware_rmse_m: hardware-like RMS tracking error, m.
        sim_max_xy_error_m: nominal largest x/y tracking error, m.
        hardware_max_xy_error_m: hardware-like largest x/y tracking error, m.
        z_offset_m: median altitude difference, simulation minus hardware-like, m (positive: sags).
        mean_abs_position_m: mean |position| of the simulation per axis, m: Table 1's denominators.
        mean_abs_velocity_m_s: mean |velocity| of the simulation per axis, m/s.
        errors: hardware-like against simulation.
        n_samples: samples compared.
        figures: its figures.
    """

    world: str
    n_waypoints: int
    path_length_m: float
    pruned_length_m: float
    flight_time_s: float
    sim_status: str
    hardware_status: str
    sim_rmse_m: float
    hardware_rmse_m: float
    sim_max_xy_error_m: float
    hardware_max_xy_error_m: float
    z_offset_m: float
    mean_abs_position_m: tuple[float, float, float]
    mean_abs_velocity_m_s: tuple[float, float, float]
    errors: AxisErrors
    n_samples: int
    figures: tuple[FigureRef, ...] = ()


@dataclass(frozen=True, slots=True)
class Table1Row:
    """One axis of Table 1, ours beside the report's.

    Attributes:
        axis: "x", "y" or "z".
        report: the report's row.
        position_pct: our position error, %.
        velocity_pct: our velocity error (true state), %.
        logged_velocity_pct: our velocity error from the motion-capture log, %.
        position_mae_m: our position error, m.
        mean_abs_position_m: the denominator of position_pct (mean |simulated position|), m.
        mean_abs_velocity_m_s: the denominator of velocity_pct (mean |simulated velocity|), m/s.
    """

    axis: str
    report: Table1Reading
    position_pct: float
    velocity_pct: float
    logged_velocity_pct: float
    position_mae_m: float
    mean_abs_position_m: float
    mean_abs_velocity_m_s: float


@dataclass(frozen=True, slots=True)
class Table1:
    """Table 1: the hardware-like flights against the simulation, averaged over the mazes.

    Attributes:
        mazes: the mazes averaged.
        rows: x, y, z.
    """

    mazes: tuple[str, ...]
    rows: tuple[Table1Row, ...]

    def row(self, axis: str) -> Table1Row:
        """The row of ``axis``."""
        return next(r for r in self.rows if r.axis == axis)


@dataclass(frozen=True, slots=True)
class PlantVariantErrors:
    """Table 1's errors for a plant with some of the hardware-like factors, averaged over the mazes.

    Attributes:
        factors: the plant keys at their hardware-like values (the others nominal); every key: the full plant.
        errors: against the nominal simulation.
    """

    factors: tuple[str, ...]
    errors: AxisErrors


@dataclass(frozen=True, slots=True)
class XYExplanation:
    """What the modelled effects and a log misalignment give of Table 1's x/y errors.

    Attributes:
        variants: one per hardware-like factor alone, then the full plant.
        full_factors: every factor of the plant (the full plant's ``factors``).
        misalignment_s: per x, y: the time shift of the hardware log against the simulation at
            which the position error reaches the report's, s (NaN: not within the scanned shifts).
        max_shift_s: the largest shift scanned, s.
    """

    variants: tuple[PlantVariantErrors, ...]
    full_factors: tuple[str, ...]
    misalignment_s: tuple[float, float]
    max_shift_s: float

    @property
    def full(self) -> PlantVariantErrors | None:
        """The full plant's variant."""
        return next((v for v in self.variants if set(v.factors) == set(self.full_factors)), None)

    @property
    def single(self) -> tuple[PlantVariantErrors, ...]:
        """The one-factor variants."""
        return tuple(v for v in self.variants if len(v.factors) == 1)


@dataclass(frozen=True, slots=True)
class MarginRow:
    """One maze at one margin with one controller (over the repeats).

    Attributes:
        controller: registered name.
        world: maze name.
        margin_m: safety margin, m.
        n: runs.
        n_success: successful runs.
        n_collisions: runs that hit an obstacle or left the bounds.
        flight_time_s: trajectory duration, s (mean).
        path_length_m: A* path length, m (mean).
        pruned_length_m: flown waypoint polyline length, m (mean).
        max_xy_error_m: largest x-y tracking error over the runs, m.
        max_z_error_m: largest |z| tracking error over the runs, m.
        mean_z_error_m: mean signed z error (flown minus reference) over the runs, m: the altitude offset.
        min_clearance_m: smallest distance from the vehicle centre to an obstacle or bound, m.
        statuses: statuses seen.
    """

    controller: str
    world: str
    margin_m: float
    n: int
    n_success: int
    n_collisions: int
    flight_time_s: float
    path_length_m: float
    pruned_length_m: float
    max_xy_error_m: float
    max_z_error_m: float
    mean_z_error_m: float
    min_clearance_m: float
    statuses: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class Savings:
    """What a smaller margin saves against the baseline, averaged over the mazes flown at both.

    Attributes:
        margin_m: the smaller margin, m.
        time_s: flight time saved, s.
        time_pct: in % of the baseline's.
        distance_m: distance saved, m.
        distance_pct: in % of the baseline's.
        n_mazes: mazes averaged.
    """

    margin_m: float
    time_s: float
    time_pct: float
    distance_m: float
    distance_pct: float
    n_mazes: int


def _nanmax(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return max(v) if v else math.nan


def _nanmin(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return min(v) if v else math.nan


def _nanmean(values: list[float]) -> float:
    v = [x for x in values if math.isfinite(x)]
    return float(np.mean(v)) if v else math.nan


@dataclass(frozen=True, slots=True)
class MarginFindings:
    """The margin study of one controller on the hardware-like plant.

    Attributes:
        controller: registered name.
        baseline_margin_m: the margin savings refer to, m.
        rows: per maze and margin.
    """

    controller: str
    baseline_margin_m: float
    rows: tuple[MarginRow, ...]

    @property
    def margins(self) -> tuple[float, ...]:
        """The margins flown, in the order of the rows."""
        return tuple(dict.fromkeys(r.margin_m for r in self.rows))

    def at(self, margin_m: float) -> tuple[MarginRow, ...]:
        """The rows at ``margin_m``."""
        return tuple(r for r in self.rows if math.isclose(r.margin_m, margin_m))

    def savings(self, margin_m: float) -> Savings:
        """What ``margin_m`` saves against the baseline (NaN if no maze was flown at both)."""
        base = {r.world: r for r in self.at(self.baseline_margin_m)}
        pairs = [(base[r.world], r) for r in self.at(margin_m) if r.world in base]
        if not pairs:
            return Savings(margin_m, math.nan, math.nan, math.nan, math.nan, 0)
        dt = [b.flight_time_s - r.flight_time_s for b, r in pairs]
        dl = [b.pruned_length_m - r.pruned_length_m for b, r in pairs]
        return Savings(margin_m=margin_m, time_s=float(np.mean(dt)),
                       time_pct=float(np.mean([100 * d / b.flight_time_s for d, (b, _) in zip(dt, pairs)])),
                       distance_m=float(np.mean(dl)),
                       distance_pct=float(np.mean([100 * d / b.pruned_length_m for d, (b, _) in zip(dl, pairs)])),
                       n_mazes=len(pairs))

    def max_xy_error_m(self, margins: tuple[float, ...] | None = None) -> float:
        """Largest x/y error over the rows (at ``margins`` when given), m."""
        return _nanmax([r.max_xy_error_m for r in self._rows(margins)])

    def max_z_error_m(self, margins: tuple[float, ...] | None = None) -> float:
        """Largest |z| error over the rows (at ``margins`` when given), m."""
        return _nanmax([r.max_z_error_m for r in self._rows(margins)])

    def mean_z_error_m(self) -> float:
        """Mean signed z error over every row (weighted by runs), m: the altitude offset (negative: sags)."""
        rows = [r for r in self.rows if math.isfinite(r.mean_z_error_m) and r.n]
        if not rows:
            return math.nan
        return float(sum(r.mean_z_error_m * r.n for r in rows) / sum(r.n for r in rows))

    def tightest(self, margins: tuple[float, ...] | None = None) -> MarginRow | None:
        """The row with the smallest clearance (at ``margins`` when given)."""
        rows = [r for r in self._rows(margins) if math.isfinite(r.min_clearance_m)]
        return min(rows, key=lambda r: r.min_clearance_m) if rows else None

    def _rows(self, margins: tuple[float, ...] | None) -> tuple[MarginRow, ...]:
        if margins is None:
            return self.rows
        return tuple(r for r in self.rows if any(math.isclose(r.margin_m, m) for m in margins))


@dataclass(frozen=True, slots=True)
class LatencyFindings:
    """The largest x/y error against motion-capture latency for one controller (rest of the plant fixed).

    Attributes:
        controller: registered name.
        margin_m: the margin flown, m.
        latencies_s: latencies flown, s, ascending.
        max_xy_error_m: largest x/y error over the mazes at each latency, m.
    """

    controller: str
    margin_m: float
    latencies_s: tuple[float, ...]
    max_xy_error_m: tuple[float, ...]

    def at(self, latency_s: float) -> float:
        """The largest x/y error at ``latency_s`` (NaN if not flown)."""
        for lat, e in zip(self.latencies_s, self.max_xy_error_m):
            if math.isclose(lat, latency_s, abs_tol=1e-12):
                return e
        return math.nan


@dataclass(frozen=True, slots=True)
class LabReportFindings:
    """Everything ``quadopt report`` computed (numbers, no prose).

    Attributes:
        mazes: mazes flown.
        accel_m_s2: bang-bang nominal acceleration, m/s^2.
        margin_m: the maze flights' margin, m.
        resolution_m: grid resolution, m.
        preroll_s: hover before each mission, s.
        repeats: noise seeds per margin-study point.
        controllers: controllers flown; the first is the report's.
        vehicle_mass_kg: the controller's model mass, kg.
        body_radius_m: the vehicle's half-span to the propeller tips, m.
        hardware: the hardware-like plant.
        gains: the report's controller's gains.
        step: Figure 1.
        maze_results: per maze.
        table1: Table 1.
        xy_explanation: the plant variants and the log misalignment.
        margin_studies: the margin study per controller.
        latency_studies: the latency study per controller.
        studies: the studies flown and their summaries.
        figures: figures not tied to a maze (the step response, the margin figure).
        extension: the extension study (None: not flown).
        wall_time_s: time taken to compute, s.
    """

    mazes: tuple[str, ...]
    accel_m_s2: float
    margin_m: float
    resolution_m: float
    preroll_s: float
    repeats: int
    controllers: tuple[str, ...]
    vehicle_mass_kg: float
    body_radius_m: float
    hardware: HardwarePlant
    gains: ControllerGains
    step: StepFindings
    maze_results: tuple[MazeFindings, ...]
    table1: Table1
    xy_explanation: XYExplanation
    margin_studies: tuple[MarginFindings, ...]
    latency_studies: tuple[LatencyFindings, ...]
    studies: tuple[StudySummaryRef, ...] = ()
    figures: tuple[FigureRef, ...] = ()
    extension: ExtensionFindings | None = None
    wall_time_s: float = math.nan

    @property
    def nominal_max_xy_error_m(self) -> float:
        """Largest x/y error of the nominal simulation over the mazes, m."""
        return _nanmax([m.sim_max_xy_error_m for m in self.maze_results])

    @property
    def median_z_offset_m(self) -> float:
        """Median over the mazes of the hardware-like flights' altitude offset below the simulation, m."""
        v = [m.z_offset_m for m in self.maze_results if math.isfinite(m.z_offset_m)]
        return float(np.median(v)) if v else math.nan

    def margin_study(self, controller: str) -> MarginFindings | None:
        """The margin study of ``controller``."""
        return next((m for m in self.margin_studies if m.controller == controller), None)

    def latency_study(self, controller: str) -> LatencyFindings | None:
        """The latency study of ``controller``."""
        return next((m for m in self.latency_studies if m.controller == controller), None)

    def all_figures(self) -> tuple[FigureRef, ...]:
        """Every figure: the report-wide ones, each maze's, then the extension's."""
        ext = self.extension.figures if self.extension is not None else ()
        return self.figures + tuple(f for m in self.maze_results for f in m.figures) + ext


# ------------------------------------------------------------------ conclusions


@dataclass(frozen=True, slots=True)
class ReadingCheck:
    """A number of ours against one of the report's.

    Attributes:
        reading: the report's.
        value: ours.
        relation: where ours lies against the reading's agreeing range.
    """

    reading: Reading
    value: float
    relation: Relation

    @classmethod
    def of(cls, reading: Reading, value: float) -> ReadingCheck:
        """Compare ``value`` with ``reading``."""
        return cls(reading=reading, value=float(value), relation=reading.compare(value))

    @property
    def agrees(self) -> bool:
        """True when the value lies inside the reading's range."""
        return self.relation is Relation.WITHIN


@dataclass(frozen=True, slots=True)
class StepCheck:
    """One step metric of one column against the report's Figure 1 reading.

    Attributes:
        column: "simulated", "hardware-like", "ideal" or "linearised".
        metric: the :class:`~quadopt.metrics.StepInfo` field.
        check: the comparison.
    """

    column: str
    metric: str
    check: ReadingCheck


@dataclass(frozen=True, slots=True)
class GainsCheck:
    """Whether the controller flies the report's gains (eqs. 6-9).

    Attributes:
        gains: what the controller and the onboard loop hold.
        report: the report's.
        differing: the names of the gains that differ (empty: none).
        verdict: HOLDS when none differ.
    """

    gains: ControllerGains
    report: ReportGains
    differing: tuple[str, ...]
    verdict: Verdict


@dataclass(frozen=True, slots=True)
class StepConclusions:
    """Figure 1 against the report.

    Attributes:
        checks: per column and metric.
        z_offsets: per controller: the z step's steady-state error against the report's 0.10-0.15 m.
    """

    checks: tuple[StepCheck, ...]
    z_offsets: tuple[tuple[str, ReadingCheck], ...]

    def check(self, column: str, metric: str) -> ReadingCheck:
        """The check of ``column``'s ``metric``."""
        return next(c.check for c in self.checks if c.column == column and c.metric == metric)

    def agreeing(self, metric: str) -> tuple[str, ...]:
        """The columns whose ``metric`` agrees with the report."""
        return tuple(c.column for c in self.checks if c.metric == metric and c.check.agrees)


@dataclass(frozen=True, slots=True)
class OffsetConclusion:
    """The altitude offset: the plant's prediction, the flights, the report's band.

    Attributes:
        predicted: g (m_p/m_m - 1)/K_p,z of the hardware-like plant, against the band.
        flown: the median offset of the hardware-like maze flights below the simulation, against the band.
        flown_vs_predicted: the flown offset against the prediction ±:data:`OFFSET_PREDICTION_REL_TOL`.
        mass_scale: the plant's mass ratio.
        mass_scale_band: the mass ratios whose predicted offsets span the band.
    """

    predicted: ReadingCheck
    flown: ReadingCheck
    flown_vs_predicted: Relation
    mass_scale: float
    mass_scale_band: tuple[float, float]


@dataclass(frozen=True, slots=True)
class AxisRatio:
    """Our Table 1 position error on one axis against the report's.

    Attributes:
        axis: "x" or "y".
        ours_pct: ours, %.
        report_pct: the report's, %.
        ratio: report / ours (how many times the lab's is ours).
        relation: ours against the lab's within a factor :data:`TABLE1_FACTOR_TOL` (BELOW: ours smaller).
        implied_report_mae_m: the report's % on our mazes' denominator, m.
        implied_vs_tracking: that against the report's own 0.10 m bound on x/y tracking.
    """

    axis: str
    ours_pct: float
    report_pct: float
    ratio: float
    relation: Relation
    implied_report_mae_m: float
    implied_vs_tracking: Relation


@dataclass(frozen=True, slots=True)
class Table1Conclusion:
    """Table 1 against the report's.

    Attributes:
        z_dominates_ours: our z position error exceeds x and y.
        z_dominates_report: the report's does.
        z_velocity_dominates_ours: our z velocity error exceeds x and y.
        z_velocity_dominates_report: the report's does.
        xy: per x, y: our position error against the lab's.
        xy_under_10pct: the larger of our x/y position errors against the report's "below 10 %" (section 6).
        report_z_implied_altitude_m: the mean altitude at which the report's z % equals its 0.10-0.15 m
            band, m (low, high).
        our_mean_altitude_m: our mazes' mean altitude, m.
        altitude_relation: ours against that range.
    """

    z_dominates_ours: Verdict
    z_dominates_report: Verdict
    z_velocity_dominates_ours: Verdict
    z_velocity_dominates_report: Verdict
    xy: tuple[AxisRatio, ...]
    xy_under_10pct: ReadingCheck
    report_z_implied_altitude_m: tuple[float, float]
    our_mean_altitude_m: float
    altitude_relation: Relation

    def axis(self, axis: str) -> AxisRatio:
        """The comparison of ``axis`` ("x" or "y")."""
        return next(a for a in self.xy if a.axis == axis)


@dataclass(frozen=True, slots=True)
class XYExplanationConclusion:
    """Why our x/y Table 1 errors differ from the lab's, from the variants and the log.

    Attributes:
        dominant_factor: per x, y: the single factor whose variant gives the largest position error.
        single_share: per x, y: (factor, its variant's position error / the full plant's), in
            :attr:`XYExplanation.single` order.
        explained_fraction: per x, y: the full plant's position error / the report's.
        log_factor: per x, y: velocity error from the log / from the true state.
        log_explains: per x, y: the log's velocity error / the report's.
        noise_log_velocity_pct: per x, y: the noise-only variant's velocity error from the log, %
            (NaN: no noise variant).
        log_verdict: HOLDS if the log's velocity error reaches :data:`LOG_EXPLAINS_FRACTION` of the
            report's on both axes; PARTLY if it exceeds the true-state error there; else DOES_NOT_HOLD.
        misalignment_s: per x, y: the log shift reproducing the report's position error, s.
        misalignment_agrees: Relation.WITHIN when the two agree within :data:`MISALIGNMENT_AGREE_S`;
            UNDEFINED when one was not found; ABOVE otherwise.
    """

    dominant_factor: tuple[str, str]
    single_share: tuple[tuple[tuple[str, float], ...], tuple[tuple[str, float], ...]]
    explained_fraction: tuple[float, float]
    log_factor: tuple[float, float]
    log_explains: tuple[float, float]
    noise_log_velocity_pct: tuple[float, float]
    log_verdict: Verdict
    misalignment_s: tuple[float, float]
    misalignment_agrees: Relation


@dataclass(frozen=True, slots=True)
class PremiseCheck:
    """The report's premise, x/y tracking never above 0.10 m, for one set of flights.

    Attributes:
        who: "nominal simulation" or a controller name (on the hardware-like plant).
        check: the largest x/y error against the report's bound.
        verdict: HOLDS when it is under the bound.
    """

    who: str
    check: ReadingCheck
    verdict: Verdict


@dataclass(frozen=True, slots=True)
class MarginClaim:
    """The margin claim (0.3 m -> 0.15-0.2 m) for one controller on the hardware-like plant.

    Attributes:
        controller: registered name.
        claimed_flown: the claimed margins among those flown, m.
        n_runs: runs at those margins.
        n_failed: of them, not successful.
        n_collisions: of them, collisions.
        min_clearance_m: smallest clearance at those margins, m.
        tightest_world: the maze of that clearance.
        worst_xy_error_m: largest x/y error over every margin flown, m.
        required_margin_m: the worst-case rule's margin: worst x/y error + the body's half-span, m.
        rule_met: the claimed margins flown that meet the rule.
        premise: the x/y premise with this controller.
        verdict: NOT_TESTED (no claimed margin flown), DOES_NOT_HOLD (a run failed there),
            HOLDS (none failed and the rule holds at every claimed margin flown), PARTLY (none
            failed, the rule fails at some).
    """

    controller: str
    claimed_flown: tuple[float, ...]
    n_runs: int
    n_failed: int
    n_collisions: int
    min_clearance_m: float
    tightest_world: str
    worst_xy_error_m: float
    required_margin_m: float
    rule_met: tuple[float, ...]
    premise: PremiseCheck
    verdict: Verdict


@dataclass(frozen=True, slots=True)
class LimitConclusion:
    """What limits the margin for one controller: the altitude or the x/y error, and for x/y, latency or tracking.

    Attributes:
        controller: registered name.
        offset_m: mean signed z error over the margin study, m (negative: sags).
        max_xy_error_m: largest x/y error over the margin study, m.
        max_z_error_m: largest |z| error over the margin study, m.
        limit: which is the larger.
        latency_s: the plant's latency, s.
        xy_without_latency_m: largest x/y error at zero latency (latency study), m.
        xy_with_latency_m: at the plant's latency (latency study), m.
        latency_share: (with - without) / with: the part of the x/y error the latency adds.
        xy_limit: against the report's 0.10 m.
    """

    controller: str
    offset_m: float
    max_xy_error_m: float
    max_z_error_m: float
    limit: Limit
    latency_s: float
    xy_without_latency_m: float
    xy_with_latency_m: float
    latency_share: float
    xy_limit: XYLimit


@dataclass(frozen=True, slots=True)
class AdaptiveAnswer:
    """The report's conclusion revisited with a controller that removes the altitude offset (issue 10.6).

    Attributes:
        baseline: the report's controller.
        adapted: the compared controller.
        offset_baseline_m: the altitude offset with the report's controller, m (negative: sags).
        offset_adapted_m: with the compared one, m.
        offset_removed: HOLDS when |offset_adapted| <= :data:`OFFSET_REMOVED_M`, PARTLY when only
            smaller than the baseline's, DOES_NOT_HOLD otherwise.
        report_limit_claim: "the limiting factor was the altitude offset", with the report's
            controller: HOLDS (altitude the larger), PARTLY (comparable), DOES_NOT_HOLD (x/y larger).
        limit_baseline: the report's controller.
        limit_adapted: the compared one.
        claim_baseline: the margin claim with the report's controller.
        claim_adapted: with the compared one: the answer to "does it hold once the offset is removed".
        clearance: per maze and margin flown by both: (margin, maze, smallest clearance with the
            report's controller, with the compared one), m: compared maze by maze, since the
            smallest clearance over the mazes may come from different mazes for the two.
        clearance_gained: HOLDS when the compared controller's clearance exceeds the report's
            controller's by more than :data:`ERROR_TIE_M` in every maze at every margin, PARTLY in
            some, DOES_NOT_HOLD in none.
    """

    baseline: str
    adapted: str
    offset_baseline_m: float
    offset_adapted_m: float
    offset_removed: Verdict
    report_limit_claim: Verdict
    limit_baseline: LimitConclusion
    limit_adapted: LimitConclusion
    claim_baseline: MarginClaim
    claim_adapted: MarginClaim
    clearance: tuple[tuple[float, str, float, float], ...] = ()
    clearance_gained: Verdict = Verdict.NOT_TESTED

    @property
    def clearance_gains(self) -> tuple[tuple[float, str, float], ...]:
        """(margin, maze, compared minus report's smallest clearance), m."""
        return tuple((m, w, a - b) for m, w, b, a in self.clearance)


@dataclass(frozen=True, slots=True)
class Conclusions:
    """Every conclusion of ``quadopt report``, from :func:`conclude`.

    Attributes:
        gains: the controller's gains against the report's.
        step: Figure 1.
        offset: the altitude offset.
        table1: Table 1.
        xy_explanation: why x/y differ.
        premise_nominal: the x/y premise in the nominal simulation.
        margin_claims: per controller.
        limits: per controller.
        latency_crossings_s: per controller, the latency at which the x/y error reaches 0.10 m, s (NaN: never).
        adaptive: one per controller after the report's.
        extension: the extension's (None: not flown).
    """

    gains: GainsCheck
    step: StepConclusions
    offset: OffsetConclusion
    table1: Table1Conclusion
    xy_explanation: XYExplanationConclusion
    premise_nominal: PremiseCheck
    margin_claims: tuple[MarginClaim, ...]
    limits: tuple[LimitConclusion, ...]
    latency_crossings_s: tuple[tuple[str, float], ...]
    adaptive: tuple[AdaptiveAnswer, ...] = field(default_factory=tuple)
    extension: ExtensionConclusion | None = None

    def margin_claim(self, controller: str) -> MarginClaim:
        """The margin claim of ``controller``."""
        return next(c for c in self.margin_claims if c.controller == controller)

    def limit(self, controller: str) -> LimitConclusion:
        """The limit conclusion of ``controller``."""
        return next(c for c in self.limits if c.controller == controller)


def crossing(xs: tuple[float, ...] | list[float], ys: tuple[float, ...] | list[float], level: float) -> float:
    """First x where the piecewise-linear y(x) through ``xs``, ``ys`` reaches ``level`` (NaN if it
    never does; ``xs[0]`` if it starts there)."""
    pts = [(x, y) for x, y in zip(xs, ys) if math.isfinite(y)]
    if not pts:
        return math.nan
    if pts[0][1] >= level:
        return pts[0][0]
    for (x0, y0), (x1, y1) in zip(pts, pts[1:]):
        if y0 < level <= y1:
            return x0 + (level - y0) * (x1 - x0) / (y1 - y0)
    return math.nan


def _dominates(values: tuple[float, ...] | list[float]) -> Verdict:
    """HOLDS when the last (z) exceeds every other."""
    if not all(math.isfinite(v) for v in values):
        return Verdict.NOT_TESTED
    return Verdict.HOLDS if values[-1] > max(values[:-1]) else Verdict.DOES_NOT_HOLD


def _ratio(a: float, b: float) -> float:
    return a / b if b and math.isfinite(a) and math.isfinite(b) else math.nan


def _conclude_gains(g: ControllerGains, report: ReportGains) -> GainsCheck:
    kd_report = tuple(2.0 * report.damping * math.sqrt(k) for k in report.kp)
    pairs = {"K_p": (g.kp, report.kp), "K_d": (g.kd, kd_report), "K_R": (g.k_r, report.k_r),
             "K_w": (g.k_w, report.k_w)}
    differing = tuple(k for k, (a, b) in pairs.items() if not np.allclose(a, b, rtol=1e-9, atol=0))
    return GainsCheck(gains=g, report=report, differing=differing,
                      verdict=Verdict.HOLDS if not differing else Verdict.DOES_NOT_HOLD)


def _conclude_step(s: StepFindings, report: LabReportReadings) -> StepConclusions:
    checks = tuple(StepCheck(col, metric, ReadingCheck.of(reading, abs(getattr(info, metric))
                                                        if metric == "steady_state_error_pct"
                                                        else getattr(info, metric)))
                   for col, info in s.columns() for metric, reading in report.step.items())
    z = tuple((zs.controller, ReadingCheck.of(report.altitude_offset_m, zs.info.steady_state_error_m))
              for zs in s.z_steps)
    return StepConclusions(checks=checks, z_offsets=z)


def _conclude_offset(f: LabReportFindings, report: LabReportReadings) -> OffsetConclusion:
    hw = f.hardware
    kp_z = f.gains.kp[2]
    predicted = hw.altitude_offset_m(kp_z=kp_z)
    flown = f.median_z_offset_m
    tol = OFFSET_PREDICTION_REL_TOL * abs(predicted)
    lo, hi = report.altitude_offset_m.bounds
    return OffsetConclusion(predicted=ReadingCheck.of(report.altitude_offset_m, predicted),
                            flown=ReadingCheck.of(report.altitude_offset_m, flown),
                            flown_vs_predicted=_relation(flown, predicted - tol, predicted + tol),
                            mass_scale=hw.mass_scale,
                            mass_scale_band=(hw.mass_scale_for_offset(lo, kp_z=kp_z),
                                             hw.mass_scale_for_offset(hi, kp_z=kp_z)))


def _conclude_table1(t: Table1, report: LabReportReadings) -> Table1Conclusion:
    rows = [t.row(a) for a in AXES]
    xy = []
    for r in rows[:2]:
        ratio = _ratio(r.report.position_pct, r.position_pct)
        rel = _relation(r.position_pct, r.report.position_pct / TABLE1_FACTOR_TOL,
                        r.report.position_pct * TABLE1_FACTOR_TOL)
        implied = r.report.position_pct / 100.0 * r.mean_abs_position_m
        xy.append(AxisRatio(axis=r.axis, ours_pct=r.position_pct, report_pct=r.report.position_pct, ratio=ratio,
                            relation=rel, implied_report_mae_m=implied,
                            implied_vs_tracking=report.xy_tracking_m.compare(implied)))
    z = t.row("z")
    lo, hi = report.altitude_offset_m.bounds
    frac = z.report.position_pct / 100.0
    implied_alt = (lo / frac, hi / frac) if frac > 0 else (math.nan, math.nan)
    return Table1Conclusion(
        z_dominates_ours=_dominates([r.position_pct for r in rows]),
        z_dominates_report=_dominates([r.report.position_pct for r in rows]),
        z_velocity_dominates_ours=_dominates([r.velocity_pct for r in rows]),
        z_velocity_dominates_report=_dominates([r.report.velocity_pct for r in rows]),
        xy=tuple(xy),
        xy_under_10pct=ReadingCheck.of(report.xy_vs_simulator_pct, max(rows[0].position_pct, rows[1].position_pct)),
        report_z_implied_altitude_m=implied_alt, our_mean_altitude_m=z.mean_abs_position_m,
        altitude_relation=_relation(z.mean_abs_position_m, *implied_alt))


def _conclude_xy(x: XYExplanation, t: Table1) -> XYExplanationConclusion:
    full = x.full
    singles = x.single
    dominant, shares, explained, log_factor, log_explains, noise = [], [], [], [], [], []
    for k, axis in enumerate(("x", "y")):
        row = t.row(axis)
        full_pct = full.errors.position_pct[k] if full is not None else row.position_pct
        if singles:
            best = max(singles, key=lambda v: v.errors.position_pct[k])
            dominant.append(best.factors[0])
        else:
            dominant.append("")
        shares.append(tuple((v.factors[0], _ratio(v.errors.position_pct[k], full_pct)) for v in singles))
        explained.append(_ratio(full_pct, row.report.position_pct))
        log_factor.append(_ratio(row.logged_velocity_pct, row.velocity_pct))
        log_explains.append(_ratio(row.logged_velocity_pct, row.report.velocity_pct))
        nv = next((v for v in singles if v.factors == ("mocap_noise_m",)), None)
        noise.append(nv.errors.logged_velocity_pct[k] if nv is not None else math.nan)
    if all(math.isfinite(v) and v >= LOG_EXPLAINS_FRACTION for v in log_explains):
        log_verdict = Verdict.HOLDS
    elif all(math.isfinite(v) and v > 1.0 for v in log_factor):
        log_verdict = Verdict.PARTLY
    else:
        log_verdict = Verdict.DOES_NOT_HOLD
    mx, my = x.misalignment_s
    if not (math.isfinite(mx) and math.isfinite(my)):
        agrees = Relation.UNDEFINED
    else:
        agrees = Relation.WITHIN if abs(mx - my) <= MISALIGNMENT_AGREE_S else Relation.ABOVE
    return XYExplanationConclusion(dominant_factor=(dominant[0], dominant[1]), single_share=(shares[0], shares[1]),
                                   explained_fraction=(explained[0], explained[1]),
                                   log_factor=(log_factor[0], log_factor[1]),
                                   log_explains=(log_explains[0], log_explains[1]),
                                   noise_log_velocity_pct=(noise[0], noise[1]), log_verdict=log_verdict,
                                   misalignment_s=x.misalignment_s, misalignment_agrees=agrees)


def _premise(who: str, value: float, report: LabReportReadings) -> PremiseCheck:
    c = ReadingCheck.of(report.xy_tracking_m, value)
    verdict = {Relation.WITHIN: Verdict.HOLDS, Relation.BELOW: Verdict.HOLDS,
               Relation.UNDEFINED: Verdict.NOT_TESTED}.get(c.relation, Verdict.DOES_NOT_HOLD)
    return PremiseCheck(who=who, check=c, verdict=verdict)


def _conclude_margin(m: MarginFindings, body_radius_m: float, report: LabReportReadings) -> MarginClaim:
    claimed = tuple(x for x in m.margins if report.claimed_margins_m.compare(x) is Relation.WITHIN)
    rows = [r for r in m.rows if r.margin_m in claimed]
    n = sum(r.n for r in rows)
    failed = sum(r.n - r.n_success for r in rows)
    coll = sum(r.n_collisions for r in rows)
    worst = m.max_xy_error_m()
    required = worst + body_radius_m
    met = tuple(x for x in claimed if math.isfinite(required) and x >= required - 1e-9)
    tight = m.tightest(claimed) if claimed else None
    if not claimed or n == 0:
        verdict = Verdict.NOT_TESTED
    elif failed:
        verdict = Verdict.DOES_NOT_HOLD
    elif len(met) == len(claimed):
        verdict = Verdict.HOLDS
    else:
        verdict = Verdict.PARTLY
    return MarginClaim(controller=m.controller, claimed_flown=claimed, n_runs=n, n_failed=failed,
                       n_collisions=coll, min_clearance_m=tight.min_clearance_m if tight else math.nan,
                       tightest_world=tight.world if tight else "", worst_xy_error_m=worst,
                       required_margin_m=required, rule_met=met, premise=_premise(m.controller, worst, report),
                       verdict=verdict)


def _conclude_limit(m: MarginFindings, lat: LatencyFindings | None, latency_s: float,
                    report: LabReportReadings) -> LimitConclusion:
    xy, z = m.max_xy_error_m(), m.max_z_error_m()
    if not (math.isfinite(xy) and math.isfinite(z)):
        limit = Limit.UNDEFINED
    elif abs(xy - z) <= ERROR_TIE_M:
        limit = Limit.BOTH
    else:
        limit = Limit.ALTITUDE if z > xy else Limit.HORIZONTAL
    e0 = lat.at(0.0) if lat is not None else math.nan
    e1 = lat.at(latency_s) if lat is not None else math.nan
    thr = report.xy_tracking_m.value
    if not (math.isfinite(e0) and math.isfinite(e1)):
        xy_limit = XYLimit.UNDEFINED
    elif e0 > thr:
        xy_limit = XYLimit.TRACKING
    elif e1 > thr:
        xy_limit = XYLimit.LATENCY
    else:
        xy_limit = XYLimit.NONE
    return LimitConclusion(controller=m.controller, offset_m=m.mean_z_error_m(), max_xy_error_m=xy, max_z_error_m=z,
                           limit=limit, latency_s=latency_s, xy_without_latency_m=e0, xy_with_latency_m=e1,
                           latency_share=_ratio(e1 - e0, e1), xy_limit=xy_limit)


def _conclude_adaptive(base: LimitConclusion, other: LimitConclusion, claim_base: MarginClaim,
                       claim_other: MarginClaim, study_base: MarginFindings, study_other: MarginFindings
                       ) -> AdaptiveAnswer:
    ob, oa = base.offset_m, other.offset_m
    if not (math.isfinite(ob) and math.isfinite(oa)):
        removed = Verdict.NOT_TESTED
    elif abs(oa) <= OFFSET_REMOVED_M:
        removed = Verdict.HOLDS
    elif abs(oa) < abs(ob):
        removed = Verdict.PARTLY
    else:
        removed = Verdict.DOES_NOT_HOLD
    report_limit = {Limit.ALTITUDE: Verdict.HOLDS, Limit.BOTH: Verdict.PARTLY, Limit.HORIZONTAL: Verdict.DOES_NOT_HOLD,
                    Limit.UNDEFINED: Verdict.NOT_TESTED}[base.limit]
    clearance = []
    for m in study_base.margins:
        other_rows = {r.world: r for r in study_other.at(m)}
        for rb in study_base.at(m):
            ro = other_rows.get(rb.world)
            if ro is not None and math.isfinite(rb.min_clearance_m) and math.isfinite(ro.min_clearance_m):
                clearance.append((m, rb.world, rb.min_clearance_m, ro.min_clearance_m))
    gained = [a - b > ERROR_TIE_M for _, _, b, a in clearance]
    gain = (Verdict.NOT_TESTED if not gained else Verdict.HOLDS if all(gained) else
            Verdict.PARTLY if any(gained) else Verdict.DOES_NOT_HOLD)
    return AdaptiveAnswer(baseline=base.controller, adapted=other.controller, offset_baseline_m=ob,
                          offset_adapted_m=oa, offset_removed=removed, report_limit_claim=report_limit,
                          limit_baseline=base, limit_adapted=other, claim_baseline=claim_base,
                          claim_adapted=claim_other, clearance=tuple(clearance), clearance_gained=gain)


def conclude(findings: LabReportFindings, report: LabReportReadings = REPORT) -> Conclusions:
    """Every conclusion of the report from ``findings`` against the lab report's numbers ``report``."""
    from quadopt.studies.lab_report_extension import conclude_extension

    f = findings
    claims = tuple(_conclude_margin(m, f.body_radius_m, report) for m in f.margin_studies)
    lat_s = f.hardware.mocap_latency_s
    limits = tuple(_conclude_limit(m, f.latency_study(m.controller), lat_s, report) for m in f.margin_studies)
    crossings = tuple((lt.controller, crossing(lt.latencies_s, lt.max_xy_error_m, report.xy_tracking_m.value))
                      for lt in f.latency_studies)
    by_claim = {c.controller: c for c in claims}
    by_limit = {c.controller: c for c in limits}
    base = f.controllers[0]
    adaptive = tuple(_conclude_adaptive(by_limit[base], by_limit[c], by_claim[base], by_claim[c],
                                        f.margin_study(base), f.margin_study(c))
                     for c in f.controllers[1:] if base in by_limit and c in by_limit)
    return Conclusions(gains=_conclude_gains(f.gains, report.gains), step=_conclude_step(f.step, report),
                       offset=_conclude_offset(f, report), table1=_conclude_table1(f.table1, report),
                       xy_explanation=_conclude_xy(f.xy_explanation, f.table1),
                       premise_nominal=_premise("nominal simulation", f.nominal_max_xy_error_m, report),
                       margin_claims=claims, limits=limits, latency_crossings_s=crossings, adaptive=adaptive,
                       extension=conclude_extension(f.extension) if f.extension is not None else None)
