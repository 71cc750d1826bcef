"""``quadopt report``: conclusions chosen from the numbers, and one real (reduced) run.

The conclusion tests feed synthetic findings (no flight) to :func:`conclude` and the renderer and
check that each conclusion, and its sentence, flips when its numbers cross the threshold. The
end-to-end test flies one maze at two margins once and checks that report.md prints the numbers
the result object holds.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from quadopt.metrics import StepInfo
from quadopt.studies import lab_report_render as render
from quadopt.studies.hardware import HARDWARE_PLANT, HardwarePlant
from quadopt.studies.lab_report import LabReportOptions, table1, write_lab_report
from quadopt.studies.lab_report_findings import (
    REPORT,
    AxisErrors,
    ControllerGains,
    ControllerStep,
    LabReportFindings,
    LatencyFindings,
    Limit,
    MarginFindings,
    MarginRow,
    MazeFindings,
    PlantVariantErrors,
    Reading,
    ReadingKind,
    Relation,
    StepFindings,
    Verdict,
    XYExplanation,
    XYLimit,
    conclude,
    crossing,
)

OPTS = LabReportOptions(mazes=("maze1",), margins=(0.3, 0.15), repeats=1, workers=0, progress=False,
                        generators=("bangbang", "minsnap", "timeopt"), extension_accels=(1.0,))
FACTORS = tuple(HARDWARE_PLANT.as_plant())


# ------------------------------------------------------------------ synthetic findings


def _info(rise: float = 1.5, settling: float = 2.6, overshoot: float = 0.0, ss_pct: float = 0.0,
          ss_m: float = 0.0) -> StepInfo:
    return StepInfo(rise_time_s=rise, settling_time_s=settling, overshoot_pct=overshoot, peak_time_s=3.0,
                    final_value=1.0, steady_state_error_m=ss_m, steady_state_error_pct=ss_pct)


def _errors(px: float = 0.4, py: float = 0.5, pz: float = 10.7, vx: float = 5.8, vy: float = 5.8,
            lvx: float = 18.0, lvy: float = 18.0) -> AxisErrors:
    return AxisErrors(position_pct=(px, py, pz), velocity_pct=(vx, vy, 37.0), logged_velocity_pct=(lvx, lvy, 400.0),
                      position_mae_m=(0.01, 0.01, 0.117))


def _maze(z_offset: float = 0.117, sim_xy: float = 0.09, errors: AxisErrors | None = None) -> MazeFindings:
    return MazeFindings(world="maze1", n_waypoints=8, path_length_m=13.4, pruned_length_m=12.6, flight_time_s=14.9,
                        sim_status="success", hardware_status="success", sim_rmse_m=0.05, hardware_rmse_m=0.14,
                        sim_max_xy_error_m=sim_xy, hardware_max_xy_error_m=0.13, z_offset_m=z_offset,
                        mean_abs_position_m=(2.5, 1.8, 1.1), mean_abs_velocity_m_s=(0.3, 0.25, 0.025),
                        errors=errors or _errors(), n_samples=2000)


def _rows(ctrl: str, xy: float = 0.14, z: float = 0.13, mean_z: float = -0.118, collisions: int = 0,
          margins: tuple[float, ...] = (0.3, 0.2, 0.15), time_at: dict[float, float] | None = None) -> MarginFindings:
    time_at = time_at or {}
    rows = tuple(MarginRow(controller=ctrl, world="maze1", margin_m=m, n=3, n_success=3 - collisions,
                           n_collisions=collisions, flight_time_s=time_at.get(m, 15.0 - 5 * (0.3 - m)),
                           path_length_m=13.0, pruned_length_m=12.6 - 8 * (0.3 - m), max_xy_error_m=xy,
                           max_z_error_m=z, mean_z_error_m=mean_z, min_clearance_m=m - 0.02,
                           statuses=("success",) if not collisions else ("collision", "success"))
                 for m in margins)
    return MarginFindings(controller=ctrl, baseline_margin_m=margins[0], rows=rows)


def _latency(ctrl: str, e0: float = 0.09, e20: float = 0.14) -> LatencyFindings:
    return LatencyFindings(controller=ctrl, margin_m=0.3, latencies_s=(0.0, 0.01, 0.02, 0.03),
                           max_xy_error_m=(e0, (e0 + e20) / 2, e20, e20 + (e20 - e0) / 2))


def _gains(kp: tuple[float, float, float] = (5.0, 5.0, 11.0)) -> ControllerGains:
    return ControllerGains(controller="se3", kp=kp, kd=tuple(2 * math.sqrt(k) for k in kp), damping=1.0,
                           k_r=(500.0,) * 3, k_w=(70.0,) * 3)


def _variants(errors: AxisErrors, misalignment: tuple[float, float] = (0.5, 0.16)) -> XYExplanation:
    single = tuple(PlantVariantErrors(factors=(k,), errors=_errors(px=0.1 * (i + 1), py=0.1 * (i + 1),
                                                                   lvx=15.0 if k == "mocap_noise_m" else 5.0))
                   for i, k in enumerate(FACTORS))
    return XYExplanation(variants=single + (PlantVariantErrors(FACTORS, errors),), full_factors=FACTORS,
                         misalignment_s=misalignment, max_shift_s=1.0)


def _findings(*, hardware: HardwarePlant = HARDWARE_PLANT, gains: ControllerGains | None = None,
              settling: float = 2.6, z_ss: tuple[float, float] = (0.116, 0.0), maze: MazeFindings | None = None,
              se3: MarginFindings | None = None, adaptive: MarginFindings | None = None,
              lat_se3: LatencyFindings | None = None, lat_adaptive: LatencyFindings | None = None,
              misalignment: tuple[float, float] = (0.5, 0.16)) -> LabReportFindings:
    maze = maze or _maze()
    step = StepFindings(axis="y", size_m=1.0, simulated=_info(settling=settling), hardware=_info(1.25, 2.63),
                        ideal=_info(1.5, 2.61), linearised=_info(1.39, 2.76), z_size_m=0.5,
                        z_steps=(ControllerStep("se3", _info(ss_m=z_ss[0], ss_pct=100 * z_ss[0] / 0.5)),
                                 ControllerStep("se3-adaptive", _info(ss_m=z_ss[1], ss_pct=100 * z_ss[1] / 0.5))))
    return LabReportFindings(
        mazes=("maze1",), accel_m_s2=1.5, margin_m=0.3, resolution_m=0.125, preroll_s=3.0, repeats=3,
        controllers=("se3", "se3-adaptive"), vehicle_mass_kg=0.03, body_radius_m=0.069, hardware=hardware,
        gains=gains or _gains(), step=step, maze_results=(maze,), table1=table1([maze]),
        xy_explanation=_variants(maze.errors, misalignment),
        margin_studies=(se3 or _rows("se3"), adaptive or _rows("se3-adaptive", xy=0.145, z=0.02, mean_z=0.0)),
        latency_studies=(lat_se3 or _latency("se3"), lat_adaptive or _latency("se3-adaptive", 0.09, 0.145)),
        wall_time_s=1.0)


def _md(f: LabReportFindings) -> str:
    return render.render_markdown(f, conclude(f))


# ------------------------------------------------------------------ the readings


@pytest.mark.parametrize("reading, x, rel", [
    (Reading("t", "s", ReadingKind.APPROX, 2.5), 2.6, Relation.WITHIN),
    (Reading("t", "s", ReadingKind.APPROX, 2.5), 2.8, Relation.ABOVE),
    (Reading("t", "s", ReadingKind.APPROX, 2.5), 2.2, Relation.BELOW),
    (Reading("e", "%", ReadingKind.BELOW, 1.5), 1.4, Relation.WITHIN),
    (Reading("e", "%", ReadingKind.BELOW, 1.5), 1.6, Relation.ABOVE),
    (Reading("o", "m", ReadingKind.RANGE, 0.10, 0.15), 0.09, Relation.BELOW),
    (Reading("o", "m", ReadingKind.RANGE, 0.10, 0.15), float("nan"), Relation.UNDEFINED),
])
def test_a_reading_compares_with_its_declared_tolerance(reading, x, rel) -> None:
    assert reading.compare(x) is rel


def test_crossing_interpolates_and_says_never() -> None:
    assert crossing([0.0, 0.01], [0.09, 0.11], 0.10) == pytest.approx(0.005)
    assert math.isnan(crossing([0.0, 0.01], [0.05, 0.06], 0.10))
    assert crossing([0.0, 0.01], [0.2, 0.3], 0.10) == 0.0


# ------------------------------------------------------------------ each conclusion flips with its numbers


def test_gains_sentence_flips_when_the_controller_is_not_the_reports() -> None:
    same = conclude(_findings()).gains
    other = conclude(_findings(gains=_gains(kp=(6.0, 6.0, 11.0)))).gains
    assert same.verdict is Verdict.HOLDS and other.verdict is Verdict.DOES_NOT_HOLD
    assert other.differing == ("K_p", "K_d")
    assert ": the report's final gains" in render.gains_sentence(same)
    assert "not the report's final gains" in render.gains_sentence(other)
    assert "diag(6, 6, 11)" in render.gains_sentence(other)  # printed from the object


def test_step_settling_flips_between_agrees_and_longer() -> None:
    ok = conclude(_findings(settling=2.5)).step
    slow = conclude(_findings(settling=3.5)).step
    assert ok.check("simulated", "settling_time_s").relation is Relation.WITHIN
    assert slow.check("simulated", "settling_time_s").relation is Relation.ABOVE
    line = lambda s: next(x for x in render.step_sentences(s) if x.startswith("**Settling"))  # noqa: E731
    assert "simulated, hardware-like and ideal agree: simulated 2.50 s (agrees)" in line(ok)
    assert ": hardware-like and ideal agree: simulated 3.50 s (longer)" in line(slow)


def test_z_step_sentence_flips_with_the_band() -> None:
    inside = _findings(z_ss=(0.12, 0.0))
    above = _findings(z_ss=(0.2, 0.0))
    si, sa = render.z_step_sentence(inside, conclude(inside).step), render.z_step_sentence(above, conclude(above).step)
    assert "`se3` it settles 0.120 m short (24.0 % of the step), inside" in si
    assert "`se3` it settles 0.200 m short (40.0 % of the step), above" in sa


def test_offset_flips_inside_and_outside_the_reports_band() -> None:
    inside, above = conclude(_findings(maze=_maze(z_offset=0.117))), conclude(_findings(maze=_maze(z_offset=0.2)))
    assert inside.offset.flown.relation is Relation.WITHIN and above.offset.flown.relation is Relation.ABOVE
    assert "0.117 m below the simulation: inside the report's 0.10-0.15 m, and within ±10 % of" in \
        render.offset_sentence(inside.offset)
    assert "0.200 m below the simulation: above the report's 0.10-0.15 m, and more than 10 % above" in \
        render.offset_sentence(above.offset)


def test_predicted_offset_reads_the_hardware_plant() -> None:
    light = HardwarePlant(mass_scale=1.05)
    c = conclude(_findings()).offset
    cl = conclude(_findings(hardware=light)).offset
    assert c.predicted.value == pytest.approx(HARDWARE_PLANT.altitude_offset_m())
    assert c.predicted.relation is Relation.WITHIN and cl.predicted.relation is Relation.BELOW
    assert c.mass_scale == HARDWARE_PLANT.mass_scale
    lo, hi = c.mass_scale_band
    assert HARDWARE_PLANT.altitude_offset_m() == pytest.approx(
        HardwarePlant(mass_scale=lo).altitude_offset_m() + (HARDWARE_PLANT.mass_scale - lo)
        * (HardwarePlant(mass_scale=hi).altitude_offset_m() - HardwarePlant(mass_scale=lo).altitude_offset_m())
        / (hi - lo))
    assert HardwarePlant(mass_scale=lo).altitude_offset_m() == pytest.approx(REPORT.altitude_offset_m.value)
    f = _findings(hardware=light)
    assert "0.045 m, below the report's" in render.plant_sentence(f, cl)
    assert "inside the report's" in render.plant_sentence(_findings(), c)


def test_table1_xy_ratio_flips_between_smaller_and_comparable() -> None:
    small = conclude(_findings()).table1
    near = conclude(_findings(maze=_maze(errors=_errors(px=6.0, py=3.0)))).table1
    assert small.axis("x").relation is Relation.BELOW and near.axis("x").relation is Relation.WITHIN
    assert small.axis("x").ratio == pytest.approx(REPORT.table1_row("x").position_pct / 0.4)
    t = table1([_maze()])
    s_small = " ".join(render.table1_sentences(t, small, conclude(_findings()).offset))
    t_near = table1([_maze(errors=_errors(px=6.0, py=3.0))])
    s_near = " ".join(render.table1_sentences(t_near, near, conclude(_findings()).offset))
    assert "x 0.40 %, 20.0 times smaller than the lab's 7.99 %" in s_small
    assert "x 6.00 %, comparable to (within a factor 2 of) the lab's 7.99 %" in s_near


def test_table1_under_10pct_claim_and_z_dominance_flip() -> None:
    ok = conclude(_findings()).table1
    bad = conclude(_findings(maze=_maze(errors=_errors(px=12.0, py=11.0, pz=10.7)))).table1
    assert ok.xy_under_10pct.agrees and not bad.xy_under_10pct.agrees
    assert ok.z_dominates_ours is Verdict.HOLDS and bad.z_dominates_ours is Verdict.DOES_NOT_HOLD
    t_bad = table1([_maze(errors=_errors(px=12.0, py=11.0, pz=10.7))])
    s_bad = " ".join(render.table1_sentences(t_bad, bad, conclude(_findings()).offset))
    assert "does not hold here: our larger x/y position error is 12.00 %" in s_bad
    assert "Unlike the report" in s_bad


def test_log_velocity_explanation_flips_with_the_log_column() -> None:
    part = conclude(_findings()).xy_explanation
    full = conclude(_findings(maze=_maze(errors=_errors(lvx=47.0, lvy=50.0)))).xy_explanation
    none = conclude(_findings(maze=_maze(errors=_errors(lvx=5.0, lvy=5.0)))).xy_explanation
    assert (part.log_verdict, full.log_verdict, none.log_verdict) == (Verdict.PARTLY, Verdict.HOLDS,
                                                                       Verdict.DOES_NOT_HOLD)
    assert part.log_factor[0] == pytest.approx(18.0 / 5.8)

    def text(f: LabReportFindings) -> str:
        c = conclude(f)
        return " ".join(render.xy_explanation_sentences(f.xy_explanation, c.xy_explanation, f.table1, f))

    assert "accounts for a part of the lab's velocity errors" in text(_findings())
    assert "differentiating the log accounts for the lab's velocity errors." in text(
        _findings(maze=_maze(errors=_errors(lvx=47.0, lvy=50.0))))
    assert "do not come from differentiating" in text(_findings(maze=_maze(errors=_errors(lvx=5.0, lvy=5.0))))


def test_misalignment_sentence_flips_between_one_shift_and_two() -> None:
    def text(m: tuple[float, float]) -> tuple[Relation, str]:
        f = _findings(misalignment=m)
        c = conclude(f)
        return c.xy_explanation.misalignment_agrees, " ".join(
            render.xy_explanation_sentences(f.xy_explanation, c.xy_explanation, f.table1, f))

    rel, s = text((0.5, 0.16))
    assert rel is Relation.ABOVE and "at a 500 ms shift and its y error (3.56 %) at 160 ms: no single" in s
    rel, s = text((0.30, 0.28))
    assert rel is Relation.WITHIN and "at about the same shift (x 300 ms, y 280 ms" in s
    rel, s = text((float("nan"), 0.16))
    assert rel is Relation.UNDEFINED and "up to 1000 ms reproduces the lab's x position error" in s


def test_dominant_factor_is_the_largest_variant() -> None:
    c = conclude(_findings()).xy_explanation
    assert c.dominant_factor == (FACTORS[-1], FACTORS[-1])  # the synthetic variants grow with the index


def test_xy_premise_flips_under_and_over_the_reports_bound() -> None:
    under, over = conclude(_findings(maze=_maze(sim_xy=0.09))), conclude(_findings(maze=_maze(sim_xy=0.12)))
    assert under.premise_nominal.verdict is Verdict.HOLDS and over.premise_nominal.verdict is Verdict.DOES_NOT_HOLD
    assert "< 0.10 m, holds for the nominal simulation: largest x/y error 0.090 m" in \
        render.premise_sentence(under.premise_nominal)
    assert "< 0.10 m, does not hold for the nominal simulation: largest x/y error 0.120 m" in \
        render.premise_sentence(over.premise_nominal)


@pytest.mark.parametrize("rows, verdict, needle", [
    (_rows("se3", xy=0.05), Verdict.HOLDS, "the claim holds**: all 6 runs at 0.2, 0.15 m succeeded"),
    (_rows("se3", xy=0.12), Verdict.PARTLY, "is not met at 0.15 m; it is met at 0.2 m"),
    (_rows("se3", xy=0.14), Verdict.PARTLY, "= 0.209 m, is not met at 0.2, 0.15 m:"),
    (_rows("se3", xy=0.05, collisions=1), Verdict.DOES_NOT_HOLD, "the claim does not hold**: 2 of 6 runs"),
    (_rows("se3", margins=(0.3, 0.25)), Verdict.NOT_TESTED, "not tested**: no margin in 0.15-0.20 m was flown"),
])
def test_margin_claim_flips_with_errors_collisions_and_margins(rows, verdict, needle) -> None:
    f = _findings(se3=rows)
    claim = conclude(f).margin_claim("se3")
    assert claim.verdict is verdict
    assert needle in render.margin_claim_sentence(claim, f.body_radius_m)
    assert needle in _md(f)


def test_savings_sign_is_chosen_from_the_numbers() -> None:
    faster = render.savings_sentence(_rows("se3"))
    slower = render.savings_sentence(_rows("se3", time_at={0.3: 15.0, 0.2: 16.0, 0.15: 17.0}))
    assert "at 0.2 m the mazes fly on average 0.50 s (3.3 %) faster" in faster.lower()
    assert "at 0.2 m the mazes fly on average 1.00 s (6.7 %) slower" in slower.lower()


def test_adaptive_answer_flips_when_the_offset_is_not_removed() -> None:
    removed = conclude(_findings()).adaptive[0]
    kept = conclude(_findings(adaptive=_rows("se3-adaptive", xy=0.145, z=0.13, mean_z=-0.11))).adaptive[0]
    halved = conclude(_findings(adaptive=_rows("se3-adaptive", xy=0.145, z=0.07, mean_z=-0.06))).adaptive[0]
    assert removed.offset_removed is Verdict.HOLDS
    assert halved.offset_removed is Verdict.PARTLY
    assert kept.offset_removed is Verdict.PARTLY  # |-0.11| < |-0.118|: smaller, not removed
    worse = conclude(_findings(adaptive=_rows("se3-adaptive", mean_z=-0.13))).adaptive[0]
    assert worse.offset_removed is Verdict.DOES_NOT_HOLD
    assert "`se3-adaptive` removes the altitude offset (+0.000 m against -0.118 m" in \
        render.adaptive_answer_sentence(removed)
    assert "reduces the altitude offset but does not remove it (-0.060 m" in render.adaptive_answer_sentence(halved)
    assert "does not reduce the altitude offset (-0.130 m" in render.adaptive_answer_sentence(worse)


def test_adaptive_answer_flips_when_the_margin_claim_holds() -> None:
    part = conclude(_findings()).adaptive[0]
    holds = conclude(_findings(adaptive=_rows("se3-adaptive", xy=0.07, z=0.02, mean_z=0.0),
                               lat_adaptive=_latency("se3-adaptive", 0.05, 0.07))).adaptive[0]
    assert part.claim_adapted.verdict is Verdict.PARTLY and holds.claim_adapted.verdict is Verdict.HOLDS
    assert "but the margin claim (0.3 m → 0.15-0.20 m) holds only in part: its largest x/y error is 0.145 m, over" \
        in render.adaptive_answer_sentence(part)
    assert "and the margin claim (0.3 m → 0.15-0.20 m) holds: its largest x/y error is 0.070 m, under" \
        in render.adaptive_answer_sentence(holds)


@pytest.mark.parametrize("e0, e20, xy_limit, needle", [
    (0.09, 0.145, XYLimit.LATENCY, "what takes x/y over 0.10 m is the 20 ms motion-capture latency (0.090 m without"),
    (0.12, 0.145, XYLimit.TRACKING, "the x/y tracking exceeds 0.10 m even without latency (0.120 m)"),
    (0.05, 0.08, XYLimit.NONE, "x/y stays under 0.10 m with or without latency"),
])
def test_latency_or_tracking_flips_with_the_latency_free_error(e0, e20, xy_limit, needle) -> None:
    a = conclude(_findings(lat_adaptive=_latency("se3-adaptive", e0, e20))).adaptive[0]
    assert a.limit_adapted.xy_limit is xy_limit
    assert a.limit_adapted.latency_share == pytest.approx((e20 - e0) / e20)
    assert needle in render.adaptive_answer_sentence(a)


@pytest.mark.parametrize("z, limit, verdict, needle", [
    (0.20, Limit.ALTITUDE, Verdict.HOLDS, "that holds here: the altitude error is the larger"),
    (0.135, Limit.BOTH, Verdict.PARTLY, "that holds only in part here: the altitude and x/y errors are comparable"),
    (0.05, Limit.HORIZONTAL, Verdict.DOES_NOT_HOLD, "that does not hold here: the x/y error is the larger"),
])
def test_the_reports_limiting_factor_flips_with_which_error_is_larger(z, limit, verdict, needle) -> None:
    a = conclude(_findings(se3=_rows("se3", xy=0.14, z=z))).adaptive[0]
    assert a.limit_baseline.limit is limit and a.report_limit_claim is verdict
    assert needle in " ".join(render.adaptive_sentences(a))


def test_clearance_gain_flips_with_the_clearances() -> None:
    def rows(ctrl: str, extra: float, worlds: tuple[str, ...] = ("maze1",)) -> MarginFindings:
        m = _rows(ctrl, xy=0.145, z=0.02, mean_z=0.0)
        return replace(m, rows=tuple(replace(r, world=w, min_clearance_m=r.min_clearance_m + extra
                                             + (0.1 if w == "maze2" else 0.0)) for r in m.rows for w in worlds))

    gained = conclude(_findings(adaptive=rows("se3-adaptive", 0.05))).adaptive[0]
    same = conclude(_findings(adaptive=rows("se3-adaptive", 0.0))).adaptive[0]
    assert gained.clearance_gained is Verdict.HOLDS and same.clearance_gained is Verdict.DOES_NOT_HOLD
    assert gained.clearance_gains[0] == pytest.approx((0.3, "maze1", 0.05))
    assert "at 0.3 m, maze1 +0.050 m" in render.clearance_sentence(gained)
    assert "gains more than 0.010 m of clearance in every maze at every margin" in render.clearance_sentence(gained)
    assert "gains no more than 0.010 m of clearance in any maze at any margin." in render.clearance_sentence(same)
    m = rows("se3-adaptive", 0.0)
    part = replace(m, rows=tuple(replace(r, min_clearance_m=r.min_clearance_m + (0.05 if r.margin_m == 0.2 else 0))
                                 for r in m.rows))
    a = conclude(_findings(adaptive=part)).adaptive[0]
    assert a.clearance_gained is Verdict.PARTLY
    assert "in 1 of the 3 mazes and margins (maze1 at 0.2 m)" in render.clearance_sentence(a)
    # maze by maze, not the smallest over the mazes: the baseline's tightest maze is maze1 and the
    # compared one's is maze1 too, but in maze2 (0.1 m clearer for both) the compared one loses
    # 0.03 m at every margin while gaining 0.05 m in maze1: part, with the losses named
    base = rows("se3", 0.0, ("maze1", "maze2"))
    other = replace(base, controller="se3-adaptive",
                    rows=tuple(replace(r, controller="se3-adaptive",
                                       min_clearance_m=r.min_clearance_m + (0.05 if r.world == "maze1" else -0.03))
                               for r in base.rows))
    a = conclude(_findings(se3=base, adaptive=other)).adaptive[0]
    assert a.clearance_gained is Verdict.PARTLY and len(a.clearance) == 6
    s = render.clearance_sentence(a)
    assert "in 3 of the 6 mazes and margins" in s and "it loses more than 0.010 m in 3 (maze2 at 0.3 m" in s


def test_latency_sentence_flips_with_the_crossing() -> None:
    lat = _latency("se3", 0.09, 0.14)
    c = crossing(lat.latencies_s, lat.max_xy_error_m, 0.10)
    assert c == pytest.approx(0.004)
    assert "reaches 0.10 m at about 4 ms" in render.latency_sentence(lat, c)
    low = _latency("se3", 0.05, 0.08)
    assert "stays under 0.10 m" in render.latency_sentence(low, crossing(low.latencies_s, low.max_xy_error_m, 0.10))


def test_only_the_reports_controller_skips_the_revisit() -> None:
    f = replace(_findings(), controllers=("se3",), margin_studies=(_rows("se3"),), latency_studies=(_latency("se3"),))
    c = conclude(f)
    assert c.adaptive == ()
    assert "conclusion was not revisited" in render.render_markdown(f, c)


# ------------------------------------------------------------------ the hardware plant


def test_hardware_variants_switch_off_the_other_factors() -> None:
    lat = HARDWARE_PLANT.only("mocap_latency_s").as_plant()
    assert lat["mocap_latency_s"] == HARDWARE_PLANT.mocap_latency_s
    assert lat["mass_scale"] == 1.0 and lat["mocap_noise_m"] == 0.0
    with pytest.raises(KeyError, match="unknown factor"):
        HARDWARE_PLANT.only("drag")
    m = HardwarePlant.mass_scale_for_offset(HARDWARE_PLANT.altitude_offset_m())
    assert m == pytest.approx(HARDWARE_PLANT.mass_scale)


# ------------------------------------------------------------------ one real, reduced run


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    return write_lab_report(out, OPTS)


def _links(md: str) -> list[str]:
    return re.findall(r"\]\(([^)]+)\)", md)


def test_report_md_links_existing_figures(report) -> None:
    md = report.markdown_path.read_text(encoding="utf-8")
    for link in _links(md):
        assert (report.out_dir / link).is_file(), link
    assert len(report.figures) == 9  # step, margin figure, maze1's five and the extension's two
    for fig in report.figures:
        assert fig.stat().st_size > 5_000 and f"figures/{fig.name}" in md


def test_report_md_prints_the_numbers_of_the_result_object(report) -> None:
    md = report.markdown_path.read_text(encoding="utf-8")
    f, c = report.findings, report.conclusions
    assert md == render.render_markdown(f, c)
    for r in f.table1.rows:
        assert (f"| {r.axis.upper()} | {r.report.position_pct:.2f} % | {r.position_pct:.2f} % | "
                f"{r.report.velocity_pct:.2f} % | {r.velocity_pct:.2f} % | {r.logged_velocity_pct:.2f} % |") in md
    for m in f.margin_studies:
        for r in m.rows:
            assert (f"| {m.controller} | {r.world} | {r.margin_m:g} | {r.n_success}/{r.n} | {r.n_collisions} | "
                    f"{r.flight_time_s:.2f} |") in md
            assert f"| {r.max_xy_error_m:.3f} | {r.max_z_error_m:.3f} | {r.mean_z_error_m:+.3f} |" in md
    a = c.adaptive[0]
    assert f"({a.offset_adapted_m:+.3f} m against {a.offset_baseline_m:+.3f} m with `se3`)" in md
    assert f"its largest x/y error is {a.claim_adapted.worst_xy_error_m:.3f} m" in md
    step = f.step.simulated
    assert f"| simulated, nominal plant | {step.rise_time_s:.2f} | {step.settling_time_s:.2f} |" in md


def test_the_report_reads_the_hardware_plants_mass_error(report) -> None:
    f, c = report.findings, report.conclusions
    assert f.hardware == HARDWARE_PLANT
    se3_z = dict((s.controller, s.info) for s in f.step.z_steps)["se3"]
    assert se3_z.steady_state_error_m == pytest.approx(HARDWARE_PLANT.altitude_offset_m(), rel=0.05)
    assert c.offset.predicted.value == pytest.approx(HARDWARE_PLANT.altitude_offset_m())
    assert f.maze_results[0].z_offset_m == pytest.approx(HARDWARE_PLANT.altitude_offset_m(), rel=0.05)


def test_the_adaptive_controller_flies_the_same_margin_study(report) -> None:
    f = report.findings
    assert [m.controller for m in f.margin_studies] == list(OPTS.controllers)
    base, adapted = (f.margin_study(x) for x in OPTS.controllers)
    assert [(r.world, r.margin_m, r.n) for r in base.rows] == [(r.world, r.margin_m, r.n) for r in adapted.rows]
    assert abs(adapted.mean_z_error_m()) < abs(base.mean_z_error_m())
    assert all(r.n_success == r.n == 1 for r in base.rows + adapted.rows)
    assert (report.out_dir / "margin_study" / "runs.sqlite").is_file()


def test_cli_report_command(tmp_path: Path) -> None:
    r = subprocess.run([sys.executable, "-m", "quadopt", "report", "--out", str(tmp_path), "--mazes", "maze2",
                        "--margins", "0.3", "0.2", "--repeats", "1", "--workers", "0", "--no-progress",
                        "--generators", "bangbang", "minjerk"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert re.search(r"^\| Z \| [\d.]+ % \| [\d.]+ % \|", r.stdout, re.M)
    assert re.search(r"^se3-adaptive: margin claim \w+, altitude offset removed: \w+", r.stdout, re.M)
    assert (tmp_path / "report.md").is_file() and (tmp_path / "figures" / "fig04_maze2_3d.png").is_file()
    assert re.search(r"^extension: faster than bangbang: (holds|partly|does_not_hold|not_tested); fastest tracked: "
                     r"(bangbang|minjerk|none)$", r.stdout, re.M)
    assert (tmp_path / "figures" / "extension_speed.png").is_file()


def test_the_extension_flies_every_generator_at_every_bound(report) -> None:
    """The extension's table and sentences print the study's own records."""
    from quadopt.studies.records import read_records

    e, c = report.findings.extension, report.conclusions.extension
    assert e is not None and c is not None and e.accels_m_s2 == (1.0, 1.5)
    recs = read_records(report.out_dir / "extension_study")
    assert len(recs) == len(e.runs) == 3 * 2
    by = {(r.params["trajectory"], float(r.params["accel"])): r for r in recs.values()}
    for run in e.runs:
        rec = by[(run.generator, run.accel_m_s2)]
        assert run.flight_time_s == rec.metrics["flight_time_s"] and run.status == rec.status
    # timeopt is never slower than minimum snap (its initial guess) at the same bound
    for a in e.accels_m_s2:
        assert e.run("timeopt", "maze1", a).flight_time_s <= e.run("minsnap", "maze1", a).flight_time_s + 1e-9
    md = report.markdown_path.read_text(encoding="utf-8")
    assert " ".join(render.extension_sentences(e, c)) in md
    s = e.setting("bangbang", 1.5)
    assert f"{s.total_flight_time_s:.1f} s, {s.max_xy_error_m:.3f} m" in md


def test_a_reused_folder_reports_only_the_runs_asked_for(tmp_path: Path) -> None:
    """Records left by an earlier ``quadopt report`` with more repeats are not counted again."""
    from quadopt.studies.lab_report import _margin_study

    opts = replace(OPTS, controllers=("se3",))
    more, _ = _margin_study(replace(opts, repeats=2), tmp_path)
    assert all(r.n == 2 for r in more[0].rows)
    fewer, _ = _margin_study(opts, tmp_path)
    assert all(r.n == r.n_success == 1 for r in fewer[0].rows) and len(fewer[0].rows) == len(OPTS.margins)


@pytest.mark.parametrize("kw, needle", [
    (dict(mazes=()), "at least one maze"),
    (dict(margins=(0.3, 0.3)), "distinct"),
    (dict(margins=(-0.1,)), ">= 0"),
    (dict(repeats=0), "repeats"),
    (dict(workers=-1), "workers"),
    (dict(controllers=()), "controllers"),
    (dict(controllers=("se3", "no-such-controller")), "unknown controller"),
    (dict(latencies=(-0.01,)), "latencies"),
    (dict(generators=("bangbang", "no-such-generator")), "unknown trajectory"),
    (dict(generators=("minsnap", "minsnap")), "distinct"),
    (dict(generators=("bangbang",)), "at least one to compare"),
    (dict(extension_accels=(0.0,)), "extension_accels"),
    (dict(extension_controller_params=(("no_such_gain", 1.0),)), "extension_controller_params"),
])
def test_bad_options_are_refused_before_any_flight(kw, needle) -> None:
    from quadopt.errors import StudyError

    with pytest.raises(StudyError, match=needle):
        replace(OPTS, **kw)


def test_a_maze_given_as_a_path_names_its_figures_inside_the_figures_folder() -> None:
    """--mazes /abs/w1/neg.json: the figures are named for the file (neg_3d.png in figures/), never
    with a folder in the name; two files of one name are told apart by their whole path."""
    from quadopt.studies.lab_report import _figure_stem

    assert _figure_stem("maze1", ("maze1", "maze2")) == "maze1"
    assert _figure_stem("/tmp/x/w1/neg.json", ("/tmp/x/w1/neg.json",)) == "neg"
    both = ("a/neg.json", "b/neg.json")
    a, b = _figure_stem(both[0], both), _figure_stem(both[1], both)
    assert (a, b) == ("neg", "neg_2")
    close = ("w.1/m.json", "w_1/m.json", "m.json", "m_2.json")  # no two are given one name
    assert len({_figure_stem(w, close) for w in close}) == 4
    assert _figure_stem("../we|ird name.json", ("../we|ird name.json",)) == "we_ird_name"
