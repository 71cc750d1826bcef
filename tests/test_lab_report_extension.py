"""The lab report's extension: the conclusion and its sentence follow the flights' numbers.

Synthetic findings (no flight): each case moves one number across its threshold (a flight time
past the baseline's, an x/y error past 0.10 m, a collision, a flatness violation) and checks that
the verdict and the printed words flip with it. The real run is in test_lab_report.py.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from quadopt.studies import lab_report_render as render
from quadopt.studies.lab_report_extension import ExtensionFindings, GeneratorRun, conclude_extension
from quadopt.studies.lab_report_findings import Verdict

MAZES = ("maze1", "maze2")
ACCELS = (1.0, 1.5, 3.0)


def _run(gen: str, world: str, accel: float, time_s: float, xy: float, status: str = "success",
         feasible: bool = True) -> GeneratorRun:
    return GeneratorRun(generator=gen, world=world, accel_m_s2=accel, status=status, flight_time_s=time_s,
                        max_xy_error_m=xy, max_z_error_m=0.1, min_clearance_m=0.3, generation_time_s=0.01,
                        feasible=feasible)


def _findings(times: dict[str, tuple[float, float, float]], errors: dict[str, tuple[float, float, float]],
              extra: tuple[GeneratorRun, ...] = ()) -> ExtensionFindings:
    """Each generator's per-maze flight time (the same in every maze) and x/y error per bound."""
    runs = [_run(g, w, a, times[g][k], errors[g][k]) for g in times for w in MAZES for k, a in enumerate(ACCELS)]
    keys = {(r.generator, r.world, r.accel_m_s2) for r in extra}
    runs = [r for r in runs if (r.generator, r.world, r.accel_m_s2) not in keys] + list(extra)
    return ExtensionFindings(controller="se3", controller_params=(("feedforward", True),), mazes=MAZES,
                             generators=tuple(times), accels_m_s2=ACCELS, report_accel_m_s2=1.5, threshold_m=0.10,
                             runs=tuple(runs))


BASE_T = {"bangbang": (18.0, 15.0, 10.0), "minsnap": (20.0, 17.0, 11.0), "timeopt": (16.0, 13.0, 8.0)}
BASE_E = {"bangbang": (0.09, 0.13, 0.3), "minsnap": (0.03, 0.04, 0.06), "timeopt": (0.03, 0.04, 0.07)}


def test_the_fastest_tracked_setting_is_the_fastest_under_the_threshold() -> None:
    f = _findings(BASE_T, BASE_E)
    assert f.fastest("bangbang").accel_m_s2 == 1.0  # 1.5 and 3 exceed 0.10 m
    assert f.fastest("minsnap").accel_m_s2 == 3.0
    c = conclude_extension(f)
    assert c.claim is Verdict.HOLDS and c.fastest_generator == "timeopt"
    ms = c.answer("minsnap")
    assert ms.sooner_pct == pytest.approx(100 * (1 - 22.0 / 36.0))  # two mazes: 2 x 11 against 2 x 18
    assert ms.sooner_at_report_accel_pct == pytest.approx(100 * (1 - 34.0 / 30.0))  # later at 1.5 m/s^2
    text = " ".join(render.extension_sentences(f, c))
    assert "The fastest is `timeopt`: 16.0 s at 3 m/s²" in text
    assert f"{100 * (1 - 22 / 36):.0f} % sooner than `bangbang`" in text
    assert f"{100 * (34 / 30 - 1):.0f} % later than `bangbang`" in text
    assert "the largest bound flown" in text  # 3 m/s^2 is the top of the sweep
    assert text.endswith("holds.")


def test_a_generator_that_is_no_sooner_flips_the_claim_to_partly_then_does_not_hold() -> None:
    slow = {**BASE_T, "minsnap": (40.0, 30.0, 19.0)}  # its fastest tracked 2 x 19 > bang-bang's 2 x 18
    c = conclude_extension(_findings(slow, BASE_E))
    assert c.answer("minsnap").faster is Verdict.DOES_NOT_HOLD and c.claim is Verdict.PARTLY
    text = " ".join(render.extension_sentences(_findings(slow, BASE_E), c))
    assert "holds only in part: for `timeopt`, not for `minsnap`." in text
    both = {**slow, "timeopt": (40.0, 30.0, 19.0)}
    c = conclude_extension(_findings(both, BASE_E))
    assert c.claim is Verdict.DOES_NOT_HOLD and c.fastest_generator == "bangbang"
    assert render.extension_sentences(_findings(both, BASE_E), c)[-1].endswith("does not hold.")


def test_an_error_over_the_threshold_a_collision_or_a_violation_is_not_tracked() -> None:
    f = _findings(BASE_T, BASE_E)
    assert f.setting("timeopt", 3.0).tracked
    over = _findings(BASE_T, {**BASE_E, "timeopt": (0.03, 0.04, 0.101)})
    assert not over.setting("timeopt", 3.0).tracked and over.fastest("timeopt").accel_m_s2 == 1.5
    hit = _findings(BASE_T, BASE_E, (_run("timeopt", "maze2", 3.0, 8.0, 0.05, status="collision"),))
    s = hit.setting("timeopt", 3.0)
    assert not s.tracked and (s.n_success, s.n_mazes) == (1, 2)
    bad = _findings(BASE_T, BASE_E, (_run("timeopt", "maze1", 3.0, 8.0, 0.05, feasible=False),))
    assert not bad.setting("timeopt", 3.0).tracked
    assert "(1/2 within limits)" in " ".join(render.extension_table(hit))
    # an error just over the bound shows the decimals that put it over: 0.1002, not 0.100
    near = _findings(BASE_T, {**BASE_E, "timeopt": (0.03, 0.04, 0.100222)})
    assert not near.setting("timeopt", 3.0).tracked and "0.1002 m" in " ".join(render.extension_table(near))
    from quadopt.formatting import beside

    assert beside(0.0999, 0.1) == "0.0999" and beside(0.1, 0.1) == "0.100" and beside(0.25, 0.1) == "0.250"
    assert beside(45.0051, 45.0, 1) == "45.01"  # not "45.0 deg exceeds 45.0 deg"


def test_nothing_tracked_is_not_tested_and_a_missing_trajectory_has_no_total() -> None:
    high = {g: (0.2, 0.3, 0.4) for g in BASE_E}
    f = _findings(BASE_T, high)
    c = conclude_extension(f)
    assert c.claim is Verdict.NOT_TESTED and c.fastest_generator == ""
    text = " ".join(render.extension_sentences(f, c))
    assert "No generator was tracked at any acceleration flown" in text
    assert "at 3 of 3 bounds the largest x/y error exceeded 0.10 m (smallest: 0.200 m at 1 m/s²)" in text
    gone = _findings(BASE_T, BASE_E, (_run("minsnap", "maze1", 1.5, math.nan, math.nan, status="infeasible"),))
    assert math.isnan(gone.setting("minsnap", 1.5).total_flight_time_s)
    c = conclude_extension(gone)
    assert math.isnan(c.answer("minsnap").sooner_at_report_accel_pct)
    assert "`minsnap` has no trajectory on every maze" in " ".join(render.extension_sentences(gone, c))


def test_a_baseline_never_tracked_makes_any_tracked_generator_faster_within_the_bound() -> None:
    """Bang-bang is quicker at 3 m/s^2 but never within 0.10 m: the claim is about tracked flights, and
    the report-acceleration comparison says which side is not tracked."""
    f = _findings(BASE_T, {**BASE_E, "bangbang": (0.2, 0.3, 0.4)})
    c = conclude_extension(f)
    assert c.baseline_fastest is None and c.claim is Verdict.HOLDS
    assert all(math.isnan(a.sooner_pct) for a in c.answers)
    text = " ".join(render.extension_sentences(f, c))
    assert "tracked where `bangbang` never is" in text and "while tracking within 0.10 m, holds." in text
    assert "it takes 34.0 s against 30.0 s (not tracked)" in text  # minsnap at 1.5 m/s^2 is tracked, bang-bang not


def test_a_generator_that_fails_everywhere_does_not_hold_and_says_why() -> None:
    """minsnap collides in maze2 at every bound while bang-bang is tracked: not faster, and the reason is named."""
    crash = tuple(_run("minsnap", "maze2", a, t, 0.03, status="collision") for a, t in zip(ACCELS, (9.0, 7.0, 5.0)))
    f = _findings(BASE_T, BASE_E, crash)
    c = conclude_extension(f)
    assert c.answer("minsnap").faster is Verdict.DOES_NOT_HOLD and c.claim is Verdict.PARTLY
    text = " ".join(render.extension_sentences(f, c))
    assert "`minsnap`: no acceleration flown was tracked: at 3 of 3 bounds a maze did not succeed (collision 3)" in text
    assert "(not tracked) against" in text  # its report-acceleration total is not a tracked one
    assert "for `timeopt`, not for `minsnap`." in text


def test_a_tie_is_neither_sooner_nor_later() -> None:
    """Within TIME_TIE_S of the baseline's total the verdict is 'no sooner' and the text says 'as soon as'."""
    from quadopt.studies.lab_report_extension import TIME_TIE_S

    for delta, verdict in ((-0.02, Verdict.DOES_NOT_HOLD), (0.02, Verdict.DOES_NOT_HOLD),
                           (-0.5, Verdict.HOLDS), (0.5, Verdict.DOES_NOT_HOLD)):
        per_maze = 18.0 + delta / len(MAZES)  # bang-bang's tracked setting: 18 s a maze at 1 m/s^2
        times = {"bangbang": BASE_T["bangbang"], "minsnap": (per_maze, 100.0, 100.0)}
        errs = {"bangbang": BASE_E["bangbang"], "minsnap": (0.03, 0.2, 0.2)}
        f = _findings(times, errs)
        c = conclude_extension(f)
        assert c.answer("minsnap").faster is verdict, delta
        text = " ".join(render.extension_sentences(f, c))
        assert (f"as soon as `bangbang`, within {TIME_TIE_S:g} s" in text) is (abs(delta) <= TIME_TIE_S)


def test_the_table_bolds_exactly_the_tracked_settings() -> None:
    f = _findings(BASE_T, BASE_E)
    rows = {line.split(" | ")[0].strip("| `"): line for line in render.extension_table(f)[2:]}
    assert rows["bangbang"].count("**") == 2  # only 1 m/s^2
    assert rows["minsnap"].count("**") == 2 * len(ACCELS)
    f2 = replace(f, threshold_m=0.05)
    assert render.extension_table(f2)[-1].count("**") == 2 * 2  # timeopt: 0.03 and 0.04 m only


def test_the_reports_proposal_is_named_only_against_its_own_generator() -> None:
    """With minsnap first (the baseline) and bang-bang compared, "bang-bang is not sooner" is not
    the report's proposal failing: the sentence says what was tested instead."""
    order = {"minsnap": BASE_T["minsnap"], "bangbang": BASE_T["bangbang"]}
    f = _findings(order, BASE_E)
    c = conclude_extension(f)
    assert c.baseline == "minsnap" and c.claim is Verdict.DOES_NOT_HOLD  # bang-bang's 2 x 18 s > minsnap's 2 x 11 s
    last = render.extension_sentences(f, c)[-1]
    assert "the report's proposal" not in last.split("(")[0]
    assert last.startswith("So the claim that another generator flies the mazes sooner than `minsnap`")
    assert "not the report's `bangbang`" in last and last.endswith("does not hold.")
    c2 = conclude_extension(_findings(BASE_T, BASE_E))  # bang-bang first: the report's proposal
    assert render.extension_sentences(_findings(BASE_T, BASE_E), c2)[-1].startswith("So the report's proposal")
