"""``quadopt report``'s extension (the lab report's section 6.1): faster trajectories than bang-bang.

The report proposes "a more aggressive trajectory generation method, such as minimum jerk or
snap, that would enable continuous movement between waypoints", because bang-bang stops at every
waypoint. The extension study flies every generator through every maze (the report's A* path,
margin and pruning, the hardware-like plant) at each acceleration bound of a sweep; a setting is
*tracked* when every maze reached the goal without collision, inside the flatness limits, with the
largest x/y error at most the report's 0.10 m. Each generator's fastest tracked setting is the one
with the smallest total flight time over the mazes; the claim holds for a generator whose fastest
tracked flights are sooner than bang-bang's.

Plain frozen dataclasses (no flights, no files) and one :func:`conclude_extension`, like
:mod:`quadopt.studies.lab_report_findings`; the flights are :mod:`quadopt.studies.lab_report`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from quadopt.studies.lab_report_findings import FigureRef, Verdict

__all__ = ["GeneratorRun", "GeneratorSetting", "ExtensionFindings", "GeneratorAnswer", "ExtensionConclusion",
           "conclude_extension", "TIME_TIE_S"]


@dataclass(frozen=True, slots=True)
class GeneratorRun:
    """One maze flown by one generator at one acceleration bound (hardware-like plant).

    Attributes:
        generator: registered name.
        world: maze.
        accel_m_s2: the generator's acceleration parameter (bang-bang's nominal acceleration, the
            polynomial generators' acceleration limit, timeopt's extra bound), m/s^2.
        status: the flight's status (``success``, ``collision``, ``infeasible``, ...).
        flight_time_s: the trajectory's duration, s (NaN: no trajectory).
        max_xy_error_m: largest x/y error against the reference, m.
        max_z_error_m: largest |z| error, m.
        min_clearance_m: smallest distance to an un-inflated obstacle, m.
        generation_time_s: trajectory generation wall time, s.
        feasible: the trajectory is within the flatness limits (thrust, tilt, body rates, speed).
    """

    generator: str
    world: str
    accel_m_s2: float
    status: str
    flight_time_s: float
    max_xy_error_m: float
    max_z_error_m: float
    min_clearance_m: float
    generation_time_s: float
    feasible: bool = True


@dataclass(frozen=True, slots=True)
class GeneratorSetting:
    """One generator at one acceleration bound over every maze.

    Attributes:
        generator: registered name.
        accel_m_s2: acceleration bound, m/s^2.
        n_mazes: mazes flown.
        n_success: mazes that ended ``success`` with a trajectory inside the flatness limits.
        total_flight_time_s: sum of the flight times over the mazes, s (NaN if one has none).
        max_xy_error_m: largest x/y error over the mazes, m.
        tracked: every maze succeeded (inside the flatness limits) with a flight time, and the
            largest x/y error is at most the threshold.
    """

    generator: str
    accel_m_s2: float
    n_mazes: int
    n_success: int
    total_flight_time_s: float
    max_xy_error_m: float
    tracked: bool


@dataclass(frozen=True, slots=True)
class ExtensionFindings:
    """The extension study's flights.

    Attributes:
        controller: the controller flown (the report's).
        controller_params: its parameters set for the study, (key, value) pairs.
        mazes: mazes flown.
        generators: generators flown; the first is the baseline (the report's bang-bang).
        accels_m_s2: acceleration bounds swept, m/s^2, ascending.
        report_accel_m_s2: the report's bang-bang acceleration, m/s^2 (one of ``accels_m_s2``).
        threshold_m: the largest x/y error a tracked setting may have, m (the report's 0.10 m).
        runs: every flight.
        figures: the extension's figures.
    """

    controller: str
    controller_params: tuple[tuple[str, Any], ...]
    mazes: tuple[str, ...]
    generators: tuple[str, ...]
    accels_m_s2: tuple[float, ...]
    report_accel_m_s2: float
    threshold_m: float
    runs: tuple[GeneratorRun, ...]
    figures: tuple[FigureRef, ...] = ()

    @property
    def baseline(self) -> str:
        """The generator the others are compared with."""
        return self.generators[0]

    def run(self, generator: str, world: str, accel_m_s2: float) -> GeneratorRun | None:
        """The flight of ``generator`` through ``world`` at ``accel_m_s2`` (None: not flown)."""
        return next((r for r in self.runs if r.generator == generator and r.world == world
                     and r.accel_m_s2 == accel_m_s2), None)

    def setting(self, generator: str, accel_m_s2: float) -> GeneratorSetting:
        """``generator`` at ``accel_m_s2`` over every maze."""
        runs = [r for r in (self.run(generator, w, accel_m_s2) for w in self.mazes) if r is not None]
        ok = [r for r in runs if r.status == "success" and r.feasible]
        times = [r.flight_time_s for r in runs]
        total = math.fsum(times) if len(runs) == len(self.mazes) and all(map(math.isfinite, times)) else math.nan
        errs = [r.max_xy_error_m for r in runs if math.isfinite(r.max_xy_error_m)]
        worst = max(errs) if len(errs) == len(self.mazes) else math.nan
        tracked = (len(ok) == len(self.mazes) and len(runs) == len(self.mazes) and math.isfinite(worst)
                   and worst <= self.threshold_m and math.isfinite(total))
        return GeneratorSetting(generator=generator, accel_m_s2=accel_m_s2, n_mazes=len(runs), n_success=len(ok),
                                total_flight_time_s=total, max_xy_error_m=worst, tracked=tracked)

    def settings(self, generator: str) -> tuple[GeneratorSetting, ...]:
        """``generator`` at every acceleration bound, ascending."""
        return tuple(self.setting(generator, a) for a in self.accels_m_s2)

    def fastest(self, generator: str) -> GeneratorSetting | None:
        """``generator``'s tracked setting with the smallest total flight time (None: none is tracked)."""
        tracked = [s for s in self.settings(generator) if s.tracked]
        return min(tracked, key=lambda s: (s.total_flight_time_s, s.accel_m_s2)) if tracked else None


#: Two total flight times within this many seconds of each other are a tie (neither is sooner):
#: the flight-time tolerance of the study report.
TIME_TIE_S = 0.05


@dataclass(frozen=True, slots=True)
class GeneratorAnswer:
    """One generator against the baseline.

    Attributes:
        generator: registered name.
        fastest: its fastest tracked setting (None: none).
        at_report_accel: its setting at the report's acceleration (tracked or not).
        sooner_s: how much sooner its fastest tracked flights are than the baseline's, s
            (negative: later; NaN when either has none).
        sooner_pct: the same in % of the baseline's total.
        sooner_at_report_accel_s: the same at the report's acceleration, tracked or not, s
            (NaN: a total is missing).
        sooner_at_report_accel_pct: that in % of the baseline's total there.
        faster: HOLDS when its fastest tracked flights are sooner than the baseline's by more
            than :data:`TIME_TIE_S`, or it has a tracked setting and the baseline none;
            DOES_NOT_HOLD when they are not sooner, or when it has no tracked setting and the
            baseline has; NOT_TESTED when neither has one.
    """

    generator: str
    fastest: GeneratorSetting | None
    at_report_accel: GeneratorSetting
    sooner_s: float
    sooner_pct: float
    sooner_at_report_accel_s: float
    sooner_at_report_accel_pct: float
    faster: Verdict


@dataclass(frozen=True, slots=True)
class ExtensionConclusion:
    """The report's extension claim against the flights.

    Attributes:
        baseline: the baseline generator.
        baseline_fastest: its fastest tracked setting (None: none).
        baseline_at_report_accel: its setting at the report's acceleration.
        answers: one per other generator, in the order flown.
        fastest_generator: the generator (baseline included) whose fastest tracked flights are the
            soonest ("" when no setting is tracked; the first flown among ties).
        claim: "a generator with continuous movement between waypoints flies the mazes sooner than
            bang-bang, tracking within the report's bound", over the answers that are tested:
            HOLDS when each holds, PARTLY when some do, DOES_NOT_HOLD when none does,
            NOT_TESTED when no answer is tested (no tracked setting on either side) or there is
            nothing to compare.
    """

    baseline: str
    baseline_fastest: GeneratorSetting | None
    baseline_at_report_accel: GeneratorSetting
    answers: tuple[GeneratorAnswer, ...]
    fastest_generator: str
    claim: Verdict

    def answer(self, generator: str) -> GeneratorAnswer:
        """The answer of ``generator``."""
        return next(a for a in self.answers if a.generator == generator)


def _sooner(time_s: float, baseline_s: float) -> tuple[float, float]:
    """(seconds, % of the baseline) by which ``time_s`` is sooner than ``baseline_s`` (NaN: one is missing)."""
    if not (math.isfinite(time_s) and math.isfinite(baseline_s)) or baseline_s <= 0:
        return math.nan, math.nan
    return baseline_s - time_s, 100.0 * (1.0 - time_s / baseline_s)


def conclude_extension(f: ExtensionFindings) -> ExtensionConclusion:
    """The extension's conclusion from its findings ``f``."""
    base = f.fastest(f.baseline)
    base_report = f.setting(f.baseline, f.report_accel_m_s2)
    answers = []
    for g in f.generators[1:]:
        fast = f.fastest(g)
        at = f.setting(g, f.report_accel_m_s2)
        s_s, s_pct = _sooner(fast.total_flight_time_s, base.total_flight_time_s) if (
            fast is not None and base is not None) else (math.nan, math.nan)
        if fast is None:
            faster = Verdict.NOT_TESTED if base is None else Verdict.DOES_NOT_HOLD
        elif base is None or s_s > TIME_TIE_S:
            faster = Verdict.HOLDS
        else:
            faster = Verdict.DOES_NOT_HOLD
        r_s, r_pct = _sooner(at.total_flight_time_s, base_report.total_flight_time_s)
        answers.append(GeneratorAnswer(generator=g, fastest=fast, at_report_accel=at, sooner_s=s_s, sooner_pct=s_pct,
                                       sooner_at_report_accel_s=r_s, sooner_at_report_accel_pct=r_pct,
                                       faster=faster))
    candidates = [s for s in (base, *(a.fastest for a in answers)) if s is not None]
    fastest = min(candidates, key=lambda s: s.total_flight_time_s).generator if candidates else ""
    tested = [a.faster for a in answers if a.faster is not Verdict.NOT_TESTED]
    if not tested:
        claim = Verdict.NOT_TESTED
    elif all(v is Verdict.HOLDS for v in tested):
        claim = Verdict.HOLDS
    elif any(v is Verdict.HOLDS for v in tested):
        claim = Verdict.PARTLY
    else:
        claim = Verdict.DOES_NOT_HOLD
    return ExtensionConclusion(baseline=f.baseline, baseline_fastest=base, baseline_at_report_accel=base_report,
                               answers=tuple(answers), fastest_generator=fastest, claim=claim)
