"""``quadopt report``'s renderer: findings and conclusions -> report.md (it formats; it decides nothing).

Every sentence that states a finding is chosen from a verdict of
:mod:`quadopt.studies.lab_report_findings` (a :class:`Relation`, :class:`Verdict`, :class:`Limit`
or :class:`XYLimit`) and prints the numbers that verdict used; every gain, parameter and reading
is printed from the object that holds it. The ``*_sentence`` functions are public so that tests
can feed them synthetic conclusions.
"""

from __future__ import annotations

import math

from quadopt.formatting import beside
from quadopt.studies.lab_report_extension import (
    TIME_TIE_S,
    ExtensionConclusion,
    ExtensionFindings,
    GeneratorAnswer,
    GeneratorSetting,
)
from quadopt.studies.lab_report_findings import (
    ERROR_TIE_M,
    MISALIGNMENT_AGREE_S,
    OFFSET_PREDICTION_REL_TOL,
    OFFSET_REMOVED_M,
    REPORT,
    TABLE1_FACTOR_TOL,
    AdaptiveAnswer,
    Conclusions,
    FigureRef,
    GainsCheck,
    LabReportFindings,
    LatencyFindings,
    Limit,
    LimitConclusion,
    MarginClaim,
    MarginFindings,
    OffsetConclusion,
    PremiseCheck,
    Reading,
    ReadingKind,
    Relation,
    StepConclusions,
    Table1,
    Table1Conclusion,
    Verdict,
    XYExplanation,
    XYExplanationConclusion,
    XYLimit,
)

__all__ = ["render_markdown", "render_table1", "reading_text", "gains_sentence", "plant_sentence",
           "step_sentences", "z_step_sentence", "offset_sentence", "table1_sentences", "xy_explanation_sentences",
           "premise_sentence", "savings_sentence", "margin_claim_sentence", "latency_sentence", "limit_sentence",
           "adaptive_answer_sentence", "adaptive_sentences", "clearance_sentence", "extension_sentences",
           "extension_table", "FACTOR_NAMES"]

#: How the report names the hardware-like plant's factors.
FACTOR_NAMES = {"mass_scale": "the mass error", "mocap_noise_m": "the motion-capture noise",
                "mocap_latency_s": "the motion-capture latency", "motor_time_constant": "the motor lag"}

_VERDICT_CLAIM = {Verdict.HOLDS: "holds", Verdict.PARTLY: "holds only in part", Verdict.DOES_NOT_HOLD: "does not hold",
                  Verdict.NOT_TESTED: "is not tested"}
_BAND = {Relation.BELOW: "below", Relation.WITHIN: "inside", Relation.ABOVE: "above",
         Relation.UNDEFINED: "not comparable with (not measured)"}


# ------------------------------------------------------------------ formatting


def _num(v: float, unit: str) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:.2f}" if unit == "m" else f"{v:g}"


def reading_text(r: Reading) -> str:
    """How the report states the reading ``r``: "≈ 2.5 s", "< 1.5 %", "0.10-0.15 m"."""
    u = f" {r.unit}"
    if r.kind is ReadingKind.APPROX:
        return f"≈ {_num(r.value, r.unit)}{u}"
    if r.kind is ReadingKind.BELOW:
        return f"< {_num(r.value, r.unit)}{u}"
    return f"{_num(r.value, r.unit)}-{_num(r.high, r.unit)}{u}"


def _bounds_text(r: Reading) -> str:
    lo, hi = r.bounds
    if r.kind is ReadingKind.BELOW:
        return f"at most {_num(hi, r.unit)} {r.unit}"
    return f"{lo:.3g}-{hi:.3g} {r.unit}"


def _m(v: float, signed: bool = False) -> str:
    if not math.isfinite(v):
        return "n/a"
    return f"{v:+.3f} m" if signed else f"{v:.3f} m"


def _ms(v: float) -> str:
    return f"{1000 * v:.0f} ms" if math.isfinite(v) else "n/a"


def _pct(v: float, digits: int = 2) -> str:
    return f"{v:.{digits}f} %" if math.isfinite(v) else "n/a"


def _margins(ms: tuple[float, ...] | list[float]) -> str:
    return ", ".join(f"{m:g}" for m in ms) + " m" if ms else "none"


def _vec(v: tuple[float, ...] | list[float]) -> str:
    return "diag(" + ", ".join(f"{x:.3g}" for x in v) + ")"


def _join(items: list[str]) -> str:
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]


def _times(r: float) -> str:
    return f"{r:.1f} times" if math.isfinite(r) else "n/a times"


# ------------------------------------------------------------------ sentences


def gains_sentence(g: GainsCheck) -> str:
    """The gains the controller flies (from the controller and the onboard loop) and whether they are the
    report's, from the check ``g``."""
    k = g.gains
    flown = (f"`{k.controller}` flies K_p = {_vec(k.kp)} 1/s², K_d = 2ζ√K_p = {_vec(k.kd)} 1/s (ζ = {k.damping:g}), "
             f"and the onboard loop K_R = {_vec(k.k_r)} 1/s², K_ω = {_vec(k.k_w)} 1/s")
    if g.verdict is Verdict.HOLDS:
        return flown + ": the report's final gains (eqs. 6-9)."
    r = g.report
    return (flown + f": not the report's final gains (eqs. 6-9: K_p = {_vec(r.kp)}, K_d = 2ζ√K_p with "
            f"ζ = {r.damping:g}, "
            f"K_R = {_vec(r.k_r)}, K_ω = {_vec(r.k_w)}); {_join(list(g.differing))} differ"
            f"{'s' if len(g.differing) == 1 else ''}, so this is not the lab's controller.")


def plant_sentence(f: LabReportFindings, o: OffsetConclusion) -> str:
    """The hardware-like plant's keys (from the findings ``f``) and its predicted altitude offset against the
    report's band (the offset conclusion ``o``)."""
    keys = ", ".join(f"`{k} = {v:g}`" for k, v in f.hardware.as_plant().items())
    band = REPORT.altitude_offset_m
    lo, hi = o.mass_scale_band
    return (f"The **hardware-like plant** stands in for the lab's Crazyflie (`studies/hardware.py`): {keys}. "
            f"Its mass error alone predicts a hover offset of g(m_p/m_m − 1)/K_p,z = {_m(o.predicted.value)}, "
            f"{_BAND[o.predicted.relation]} the report's {reading_text(band)} ({band.source}); that band asks for a "
            f"mass ratio of {lo:.3f}-{hi:.3f}, and the plant's is {o.mass_scale:g}. "
            "The **simulation** is the nominal plant with perfect motion capture.")


_STEP_WORDS = {"rise_time_s": ("shorter", "longer"), "settling_time_s": ("shorter", "longer"),
               "overshoot_pct": ("smaller", "larger"), "steady_state_error_pct": ("smaller", "larger")}
_STEP_NAMES = {"rise_time_s": "Rise time", "settling_time_s": "Settling time", "overshoot_pct": "Overshoot",
               "steady_state_error_pct": "Steady-state error"}


def _step_value(metric: str, v: float) -> str:
    return (f"{v:.2f} s" if metric.endswith("_s") else f"{v:.2f} %") if math.isfinite(v) else "n/a"


def step_sentences(s: StepConclusions) -> list[str]:
    """One sentence per Figure 1 metric of the step conclusions ``s``: each column against the report's
    reading, and which agree."""
    out = []
    for metric, reading in REPORT.step.items():
        below, above = _STEP_WORDS[metric]
        words = {Relation.BELOW: below, Relation.ABOVE: above, Relation.WITHIN: "agrees",
                 Relation.UNDEFINED: "not measured"}
        checks = [c for c in s.checks if c.metric == metric]
        parts = [f"{c.column} {_step_value(metric, c.check.value)} ({words[c.check.relation]})" for c in checks]
        agree = s.agreeing(metric)
        if len(agree) == len(checks):
            lead = "every column agrees"
        elif not agree:
            lead = "no column agrees"
        else:
            lead = f"{_join(list(agree))} agree{'s' if len(agree) == 1 else ''}"
        out.append(f"**{_STEP_NAMES[metric]}** (report {reading_text(reading)}; agreeing: {_bounds_text(reading)}): "
                   f"{lead}: {'; '.join(parts)}.")
    return out


def z_step_sentence(f: LabReportFindings, s: StepConclusions) -> str:
    """The z step per controller (the findings ``f``, the step conclusions ``s``) against the report's altitude band."""
    band = REPORT.altitude_offset_m
    parts = []
    for (ctrl, chk), zs in zip(s.z_offsets, f.step.z_steps):
        if chk.relation is Relation.UNDEFINED:
            parts.append(f"with `{ctrl}` it does not settle ({zs.status})")
        else:
            side = "short" if chk.value >= -0.0005 else "past the reference"
            pct = abs(zs.info.steady_state_error_pct)
            parts.append(f"with `{ctrl}` it settles {_m(abs(chk.value))} {side} ({pct:.1f} % "
                         f"of the step), {_BAND[chk.relation]} the report's {reading_text(band)}")
    return f"A {f.step.z_size_m:g} m step in z on the hardware-like plant: {'; '.join(parts)}."


def offset_sentence(o: OffsetConclusion) -> str:
    """The flown altitude offset of the offset conclusion ``o`` against the report's band and the PD prediction."""
    band = REPORT.altitude_offset_m
    pred = {Relation.WITHIN: f"within ±{100 * OFFSET_PREDICTION_REL_TOL:.0f} % of",
            Relation.BELOW: f"more than {100 * OFFSET_PREDICTION_REL_TOL:.0f} % below",
            Relation.ABOVE: f"more than {100 * OFFSET_PREDICTION_REL_TOL:.0f} % above",
            Relation.UNDEFINED: "not comparable with"}[o.flown_vs_predicted]
    return (f"The hardware-like flights sit a median {_m(o.flown.value)} below the simulation: "
            f"{_BAND[o.flown.relation]} the report's {reading_text(band)}, and {pred} the PD prediction "
            f"{_m(o.predicted.value)}.")


def table1_sentences(t: Table1, c: Table1Conclusion, o: OffsetConclusion) -> list[str]:
    """Table 1 ``t`` against the report's, from its conclusion ``c`` and the offset conclusion ``o``: where the
    largest error is, the offset, the altitude, x/y against the lab's."""
    z, x, y = t.row("z"), t.row("x"), t.row("y")
    ours = f"z {_pct(z.position_pct)} against x {_pct(x.position_pct)}, y {_pct(y.position_pct)}"
    rep = (f"z {_pct(z.report.position_pct)} against x {_pct(x.report.position_pct)}, "
           f"y {_pct(y.report.position_pct)}")
    if c.z_dominates_ours is Verdict.HOLDS and c.z_dominates_report is Verdict.HOLDS:
        s1 = f"As in the report ({rep}), z carries the largest position error ({ours})."
    elif c.z_dominates_ours is Verdict.HOLDS:
        s1 = f"z carries our largest position error ({ours}), unlike the report ({rep})."
    elif c.z_dominates_report is Verdict.HOLDS:
        s1 = f"Unlike the report ({rep}), z does not carry our largest position error ({ours})."
    else:
        s1 = f"Neither here ({ours}) nor in the report ({rep}) does z carry the largest position error."
    out = [s1, offset_sentence(o)]
    lo, hi = c.report_z_implied_altitude_m
    alt = (f"The report's z error of {_pct(z.report.position_pct)} with its {reading_text(REPORT.altitude_offset_m)} "
           f"offset implies a mean altitude of {lo:.2f}-{hi:.2f} m; our mazes fly at a mean "
           f"{c.our_mean_altitude_m:.2f} m, "
           f"{_BAND[c.altitude_relation]} that range")
    if o.flown.agrees and c.altitude_relation is Relation.ABOVE:
        alt += f", so the same offset is a smaller percentage here ({_pct(z.position_pct)})"
    elif o.flown.agrees and c.altitude_relation is Relation.BELOW:
        alt += f", so the same offset is a larger percentage here ({_pct(z.position_pct)})"
    out.append(alt + ".")
    rel = {Relation.BELOW: "smaller than", Relation.ABOVE: "larger than",
           Relation.WITHIN: f"comparable to (within a factor {TABLE1_FACTOR_TOL:g} of)",
           Relation.UNDEFINED: "not comparable with"}
    parts = []
    for a in c.xy:
        times = (f"{_times(a.ratio)} " if a.relation is Relation.BELOW else
                 f"{_times(1 / a.ratio if a.ratio else math.nan)} " if a.relation is Relation.ABOVE else "")
        parts.append(f"{a.axis} {_pct(a.ours_pct)}, {times}{rel[a.relation]} the lab's {_pct(a.report_pct)}")
    out.append("Our x/y position errors: " + "; ".join(parts) + ".")
    u = c.xy_under_10pct
    claim = "holds here too" if u.agrees else "does not hold here"
    out.append(f"The report's conclusion that x/y stay {reading_text(u.reading)} of the simulator ({u.reading.source}) "
               f"{claim}: our larger x/y position error is {_pct(u.value)}.")
    implied = [f"{_m(a.implied_report_mae_m)} ({a.axis}, {_BAND[a.implied_vs_tracking]} the bound)" for a in c.xy]
    dens = ", ".join(f"|{r.axis}| {r.mean_abs_position_m:.2f} m" for r in (x, y))
    s = (f"On our mazes' denominators (mean {dens}) the lab's percentages are mean errors of {_join(implied)}, "
         f"against the report's own {reading_text(REPORT.xy_tracking_m)} bound on x/y tracking")
    if any(a.implied_vs_tracking is Relation.ABOVE for a in c.xy):
        s += (": a mean lab-to-simulation difference above the report's largest x/y tracking error, so either the "
              "lab's mazes sat nearer the origin than ours or its Table 1 holds more than tracking (a misalignment of "
              "the logs, below)")
    out.append(s + ".")
    return out


def xy_explanation_sentences(x: XYExplanation, c: XYExplanationConclusion, t: Table1,
                             f: LabReportFindings) -> list[str]:
    """Why our x/y Table 1 errors differ from the lab's: the plant variants and log shift ``x``, their
    conclusion ``c``, Table 1 ``t`` (the log velocity column) and the findings ``f`` (the plant)."""
    out = []
    parts = []
    for k, v in enumerate(x.single):
        key = v.factors[0]
        sx, sy = c.single_share[0][k][1], c.single_share[1][k][1]
        parts.append(f"{FACTOR_NAMES.get(key, key)} gives x/y {_pct(v.errors.position_pct[0])} / "
                     f"{_pct(v.errors.position_pct[1])} ({100 * sx:.0f} / {100 * sy:.0f} % of the full plant's)")
    if parts:
        dx, dy = (FACTOR_NAMES.get(d, d) for d in c.dominant_factor)
        dom = f"{dx} on both axes" if dx == dy else f"{dx} on x and {dy} on y"
        out.append("Each factor alone, against the nominal simulation: " + "; ".join(parts)
                   + f". The largest single contribution is {dom} (the factors do not add: each one alone can give "
                     "most of the full plant's error).")

    def share(v: float) -> str:
        return f"{v:.1f} times the lab's" if v >= 1 else f"{100 * v:.0f} % of the lab's"

    ex, ey = c.explained_fraction
    out.append(f"The full hardware-like plant gives {share(ex)} x position error and {share(ey)} y: the modelled "
               + ("effects account for it." if min(ex, ey) >= 1 else "effects account for only that part; the rest "
                  "lies in what the simulation does not model (aerodynamics, the thrust map) or in how the lab's "
                  "logs were compared."))
    mx, my = c.misalignment_s
    rx, ry = t.row("x").report.position_pct, t.row("y").report.position_pct
    if c.misalignment_agrees is Relation.WITHIN:
        out.append(f"Shifting the hardware-like log behind the simulation reproduces the lab's x ({_pct(rx)}) and y "
                   f"({_pct(ry)}) position errors at about the same shift (x {_ms(mx)}, y {_ms(my)}, within "
                   f"{_ms(MISALIGNMENT_AGREE_S)}): a time misalignment of the lab's logs of that size would explain "
                   "both.")
    elif c.misalignment_agrees is Relation.ABOVE:
        out.append(f"Shifting the hardware-like log behind the simulation reproduces the lab's x position error "
                   f"({_pct(rx)}) at a {_ms(mx)} shift and its y error ({_pct(ry)}) at {_ms(my)}: no single "
                   f"misalignment explains both (they differ by more than {_ms(MISALIGNMENT_AGREE_S)}).")
    else:
        missing = [a for a, v in (("x", mx), ("y", my)) if not math.isfinite(v)]
        found = [f"{a} at {_ms(v)}" for a, v in (("x", mx), ("y", my)) if math.isfinite(v)]
        out.append(f"No shift of the hardware-like log up to {_ms(x.max_shift_s)} reproduces the lab's "
                   f"{' and '.join(missing)} position error" + (f" (it reproduces {_join(found)})" if found else "")
                   + ".")
    xr, yr = t.row("x"), t.row("y")
    lx, ly = c.log_factor
    nx, ny = c.noise_log_velocity_pct
    hw = f.hardware
    s = (f"From the true state our x/y velocity errors are {_pct(xr.velocity_pct, 1)} / {_pct(yr.velocity_pct, 1)}; "
         f"computed as a lab computes them, from the motion-capture log (position with {1000 * hw.mocap_noise_m:g} mm "
         f"noise and {_ms(hw.mocap_latency_s)} delay, differentiated), they are {_pct(xr.logged_velocity_pct, 1)} / "
         f"{_pct(yr.logged_velocity_pct, 1)} ({lx:.1f} / {ly:.1f} times as much")
    if math.isfinite(nx):
        s += f"; the noise alone gives {_pct(nx, 1)} / {_pct(ny, 1)} from the log"
    ex, ey = c.log_explains
    s += (f"), {100 * ex:.0f} / {100 * ey:.0f} % of the lab's {_pct(xr.report.velocity_pct)} / "
          f"{_pct(yr.report.velocity_pct)}: ")
    s += {Verdict.HOLDS: "differentiating the log accounts for the lab's velocity errors.",
          Verdict.PARTLY: "differentiating the log accounts for a part of the lab's velocity errors, far more than "
                          "tracking does; the rest is not in this plant.",
          Verdict.DOES_NOT_HOLD: "the log does not raise the error above the true state's, so the lab's velocity "
                                 "errors do not come from differentiating its position.",
          Verdict.NOT_TESTED: "not measured."}[c.log_verdict]
    out.append(s)
    return out


def _z_velocity_sentence(t: Table1, c: Table1Conclusion) -> str:
    z, x, y = t.row("z"), t.row("x"), t.row("y")
    den = (f"mean |v_z| {z.mean_abs_velocity_m_s:.3f} m/s against |v_x| {x.mean_abs_velocity_m_s:.3f} and |v_y| "
           f"{y.mean_abs_velocity_m_s:.3f} m/s")
    if c.z_velocity_dominates_ours is Verdict.HOLDS and c.z_velocity_dominates_report is Verdict.HOLDS:
        return (f"In z the velocity error in % is the largest, here ({_pct(z.velocity_pct, 0)}) as in the report "
                f"({_pct(z.report.velocity_pct, 0)}), because its denominator is small ({den}).")
    return (f"The z velocity error in % is {_pct(z.velocity_pct, 0)} here and {_pct(z.report.velocity_pct, 0)} in the "
            f"report ({den}); it is {'' if c.z_velocity_dominates_ours is Verdict.HOLDS else 'not '}our largest "
            f"and {'' if c.z_velocity_dominates_report is Verdict.HOLDS else 'not '}the report's.")


def premise_sentence(p: PremiseCheck) -> str:
    """The x/y premise (tracking never above 0.10 m) for one set of flights, from the check ``p``."""
    who = "the nominal simulation" if p.who == "nominal simulation" else f"`{p.who}` on the hardware-like plant"
    word = {Verdict.HOLDS: "holds", Verdict.DOES_NOT_HOLD: "does not hold", Verdict.PARTLY: "holds in part",
            Verdict.NOT_TESTED: "is not tested"}[p.verdict]
    return (f"The premise, x/y tracking {reading_text(p.check.reading)}, {word} for {who}: largest x/y error "
            f"{_m(p.check.value)}.")


def savings_sentence(m: MarginFindings) -> str:
    """What each smaller margin of the margin study ``m`` saves against the baseline (time and distance;
    signs chosen from the numbers)."""
    parts = []
    for margin in sorted((x for x in m.margins if x != m.baseline_margin_m), reverse=True):
        s = m.savings(margin)
        if not s.n_mazes:
            continue
        t = "faster" if s.time_s >= 0 else "slower"
        d = "less" if s.distance_m >= 0 else "more"
        parts.append(f"at {margin:g} m the mazes fly on average {abs(s.time_s):.2f} s ({abs(s.time_pct):.1f} %) {t} "
                     f"over {abs(s.distance_m):.2f} m ({abs(s.distance_pct):.1f} %) {d} distance")
    if not parts:
        return f"Only the baseline margin ({m.baseline_margin_m:g} m) was flown."
    text = "; ".join(parts)
    return text[0].upper() + text[1:] + f", against the {m.baseline_margin_m:g} m baseline."


def _runs(n: int) -> str:
    return "the 1 run" if n == 1 else f"all {n} runs"


def margin_claim_sentence(c: MarginClaim, body_radius_m: float) -> str:
    """The margin claim ``c`` for one controller: the verdict, then the numbers it rests on (the worst-case
    rule adds the body's half-span ``body_radius_m``, m)."""
    claimed = reading_text(REPORT.claimed_margins_m)
    if c.verdict is Verdict.NOT_TESTED:
        return f"**With `{c.controller}` the claim is not tested**: no margin in {claimed} was flown."
    at = _margins(c.claimed_flown)
    clearance = f"smallest clearance of the vehicle's centre {_m(c.min_clearance_m)} ({c.tightest_world})"
    rule = (f"the worst-case rule, margin ≥ largest x/y error + half-span = {_m(c.worst_xy_error_m)} + "
            f"{_m(body_radius_m)} = {_m(c.required_margin_m)}")
    unmet = [m for m in c.claimed_flown if m not in c.rule_met]
    if c.verdict is Verdict.HOLDS:
        return (f"**With `{c.controller}` the claim holds**: {_runs(c.n_runs)} at {at} succeeded (no collision; "
                f"{clearance}), and {rule}, is met at every claimed margin flown.")
    if c.verdict is Verdict.PARTLY:
        met = f"; it is met at {_margins(list(c.rule_met))}" if c.rule_met else ""
        return (f"**With `{c.controller}` the claim holds only in part**: {_runs(c.n_runs)} at {at} succeeded (no "
                f"collision; {clearance}), but {rule}, is not met at {_margins(unmet)}{met}: the flights support "
                "the smaller margin, the worst case does not guarantee it.")
    return (f"**With `{c.controller}` the claim does not hold**: {c.n_failed} of {c.n_runs} runs at {at} failed "
            f"({c.n_collisions} collision{'s' if c.n_collisions != 1 else ''}; {clearance}); {rule}, is met at "
            + (_margins(list(c.rule_met)) if c.rule_met else "none of them") + ".")


def latency_sentence(lat: LatencyFindings, crossing_s: float) -> str:
    """The largest x/y error against latency for one controller (the latency study ``lat``), and where it
    crosses 0.10 m (``crossing_s``, s; NaN: never)."""
    thr = REPORT.xy_tracking_m.value
    values = ", ".join(f"{_m(e)} at {_ms(x)}" for x, e in zip(lat.latencies_s, lat.max_xy_error_m))
    if not math.isfinite(crossing_s):
        where = f"stays under {thr:.2f} m over the latencies flown"
    elif crossing_s <= lat.latencies_s[0]:
        where = f"is above {thr:.2f} m already at {_ms(lat.latencies_s[0])}"
    else:
        where = f"reaches {thr:.2f} m at about {_ms(crossing_s)} of latency"
    return f"With `{lat.controller}` the largest x/y error is {values}: it {where}."


def _limit_words(lim: LimitConclusion) -> str:
    z, xy = _m(lim.max_z_error_m), _m(lim.max_xy_error_m)
    return {Limit.ALTITUDE: f"the altitude error is the larger (largest |z| {z} against x/y {xy})",
            Limit.HORIZONTAL: f"the x/y error is the larger (largest x/y {xy} against |z| {z})",
            Limit.BOTH: f"the altitude and x/y errors are comparable (largest |z| {z}, x/y {xy}: within "
                        f"{_m(ERROR_TIE_M)})",
            Limit.UNDEFINED: "the errors were not measured"}[lim.limit]


def _xy_limit_words(lim: LimitConclusion) -> str:
    thr = f"the report's {REPORT.xy_tracking_m.value:.2f} m"
    lat = (f"without latency the largest x/y error is {_m(lim.xy_without_latency_m)}, with the plant's "
           f"{_ms(lim.latency_s)} {_m(lim.xy_with_latency_m)} ({100 * lim.latency_share:.0f} % of it added by latency)")
    return {XYLimit.LATENCY: f"{lat}: the latency, not the controller's tracking, takes x/y over {thr}",
            XYLimit.TRACKING: f"{lat}: the controller's tracking alone exceeds {thr}, with or without latency",
            XYLimit.NONE: f"{lat}: x/y stays under {thr} either way",
            XYLimit.UNDEFINED: "the latency study did not measure the x/y error with and without latency"}[lim.xy_limit]


def limit_sentence(lim: LimitConclusion) -> str:
    """Which error limits the margin for one controller, and for x/y whether latency or tracking (the
    limit conclusion ``lim``)."""
    return (f"With `{lim.controller}` (altitude offset {_m(lim.offset_m, signed=True)}) {_limit_words(lim)}; "
            f"{_xy_limit_words(lim)}.")


def adaptive_answer_sentence(a: AdaptiveAnswer) -> str:
    """The answer of issue 10.6 from the answer object ``a``: does the margin claim hold once the altitude
    offset is removed?"""
    off = f"{_m(a.offset_adapted_m, signed=True)} against {_m(a.offset_baseline_m, signed=True)} with `{a.baseline}`"
    offset = {Verdict.HOLDS: f"`{a.adapted}` removes the altitude offset ({off})",
              Verdict.PARTLY: f"`{a.adapted}` reduces the altitude offset but does not remove it ({off}; removed "
                              f"means within {_m(OFFSET_REMOVED_M)})",
              Verdict.DOES_NOT_HOLD: f"`{a.adapted}` does not reduce the altitude offset ({off})",
              Verdict.NOT_TESTED: "the altitude offset was not measured"}[a.offset_removed]
    c = a.claim_adapted
    claim = (f"the margin claim ({REPORT.baseline_margin_m:g} m → {reading_text(REPORT.claimed_margins_m)}) "
             f"{_VERDICT_CLAIM[c.verdict]}")
    thr = REPORT.xy_tracking_m.value
    if c.verdict is Verdict.NOT_TESTED:
        why = "no claimed margin was flown"
    else:
        premise = "under" if c.premise.verdict is Verdict.HOLDS else "over"
        flights = (f"{_runs(c.n_runs)} at {_margins(c.claimed_flown)} succeeded" if not c.n_failed else
                   f"{c.n_failed} of {c.n_runs} runs at {_margins(c.claimed_flown)} failed ({c.n_collisions} "
                   f"collision{'s' if c.n_collisions != 1 else ''})")
        why = (f"its largest x/y error is {_m(c.worst_xy_error_m)}, {premise} the report's {thr:.2f} m, so the "
               f"worst-case rule asks for a margin of {_m(c.required_margin_m)}; {flights} (smallest clearance "
               f"{_m(c.min_clearance_m)})")
    lim = a.limit_adapted
    z, xy = _m(lim.max_z_error_m), _m(lim.max_xy_error_m)
    largest = {Limit.HORIZONTAL: f"the largest error is then x/y ({xy} against |z| {z})",
               Limit.ALTITUDE: f"the altitude still carries the largest error ({z} against x/y {xy})",
               Limit.BOTH: f"the altitude and x/y errors are then comparable (|z| {z}, x/y {xy})",
               Limit.UNDEFINED: "the errors were not measured"}[lim.limit]
    e0 = _m(lim.xy_without_latency_m)
    driver = {XYLimit.LATENCY: f", and what takes x/y over {thr:.2f} m is the {_ms(lim.latency_s)} motion-capture "
                               f"latency ({e0} without it), not the x/y tracking",
              XYLimit.TRACKING: f", and the x/y tracking exceeds {thr:.2f} m even without latency ({e0})",
              XYLimit.NONE: f", and x/y stays under {thr:.2f} m with or without latency",
              XYLimit.UNDEFINED: ""}[lim.xy_limit]
    joiner = "and" if (a.offset_removed is Verdict.HOLDS) == (c.verdict is Verdict.HOLDS) else "but"
    first, second = offset[0].upper() + offset[1:], largest[0].upper() + largest[1:]
    return f"**Answer.** {first}, {joiner} {claim}: {why}. {second}{driver}."


def adaptive_sentences(a: AdaptiveAnswer) -> list[str]:
    """The 10.6 section from the answer object ``a``: the answer, the report's limiting-factor conclusion with
    and without the offset, the premise."""
    report_claim = {Verdict.HOLDS: "holds here", Verdict.PARTLY: "holds only in part here",
                    Verdict.DOES_NOT_HOLD: "does not hold here",
                    Verdict.NOT_TESTED: "is not tested here"}[a.report_limit_claim]
    lb, la = a.limit_baseline, a.limit_adapted
    return [adaptive_answer_sentence(a),
            f"The report names the altitude offset as the limiting factor (section 5). With `{a.baseline}` "
            f"(offset {_m(lb.offset_m, signed=True)}) that {report_claim}: {_limit_words(lb)}; {_xy_limit_words(lb)}.",
            f"Once the offset is removed, with `{a.adapted}` (offset {_m(la.offset_m, signed=True)}): "
            f"{_limit_words(la)}; {_xy_limit_words(la)}.",
            clearance_sentence(a),
            premise_sentence(a.claim_baseline.premise) + " " + premise_sentence(a.claim_adapted.premise)]


def clearance_sentence(a: AdaptiveAnswer) -> str:
    """What removing the offset does to the smallest clearance, maze by maze at each margin (the
    answer object ``a``)."""
    if a.clearance_gained is Verdict.NOT_TESTED:
        return "The clearances of the two controllers were not compared (no maze flown by both at one margin)."
    tie = _m(ERROR_TIE_M)
    by_margin: dict[float, list[str]] = {}
    for m, w, d in a.clearance_gains:  # the decimals that show on which side of the tie each one lies
        by_margin.setdefault(m, []).append(f"{w} {'+' if d >= 0 else '-'}{beside(abs(d), ERROR_TIE_M)} m")
    changes = "; ".join(f"at {m:g} m, {', '.join(parts)}" for m, parts in by_margin.items())
    n = len(a.clearance_gains)
    gained = [(m, w) for m, w, d in a.clearance_gains if d > ERROR_TIE_M]
    lost = [(m, w) for m, w, d in a.clearance_gains if d < -ERROR_TIE_M]
    lead = f"Maze by maze, going from `{a.baseline}` to `{a.adapted}` changes the smallest clearance by: {changes}; "
    losses = (f"; it loses more than {tie} in {len(lost)} ({_pairs_named(lost)})" if lost else "")
    if a.clearance_gained is Verdict.HOLDS:
        return lead + (f"removing the offset gains more than {tie} of clearance in every maze at every margin: the "
                       "altitude offset cost clearance wherever it was flown.")
    if a.clearance_gained is Verdict.PARTLY:
        return lead + (f"removing the offset gains more than {tie} of clearance in {len(gained)} of the {n} mazes and "
                       f"margins ({_pairs_named(gained)}){losses}: the altitude offset cost clearance in some "
                       "places only.")
    return lead + f"removing the offset gains no more than {tie} of clearance in any maze at any margin{losses}."


def _pairs_named(pairs: list[tuple[float, str]]) -> str:
    return ", ".join(f"{w} at {m:g} m" for m, w in pairs)


def _word(v: Verdict) -> str:
    return v.value.replace("_", " ")


def _adaptive_table(a: AdaptiveAnswer) -> list[str]:
    cb, ca, lb, la = a.claim_baseline, a.claim_adapted, a.limit_baseline, a.limit_adapted
    thr = REPORT.xy_tracking_m.value
    rows = [("altitude offset (mean z error) [m]", f"{lb.offset_m:+.3f}", f"{la.offset_m:+.3f}"),
            ("largest vertical error [m]", f"{lb.max_z_error_m:.3f}", f"{la.max_z_error_m:.3f}"),
            (f"largest x/y error [m] (report: under {thr:.2f})", f"{lb.max_xy_error_m:.3f}",
             f"{la.max_xy_error_m:.3f}"),
            ("x/y premise", _word(cb.premise.verdict), _word(ca.premise.verdict)),
            ("largest x/y error without latency [m]", f"{lb.xy_without_latency_m:.3f}",
             f"{la.xy_without_latency_m:.3f}"),
            (f"largest x/y error at {_ms(lb.latency_s)} latency [m]", f"{lb.xy_with_latency_m:.3f}",
             f"{la.xy_with_latency_m:.3f}"),
            ("larger error", lb.limit.value, la.limit.value),
            ("what keeps x/y over the bound", lb.xy_limit.value, la.xy_limit.value),
            (f"runs failed / collisions at {_margins(ca.claimed_flown)}",
             f"{cb.n_failed}/{cb.n_runs} / {cb.n_collisions}",
             f"{ca.n_failed}/{ca.n_runs} / {ca.n_collisions}"),
            ("smallest clearance there [m]", f"{cb.min_clearance_m:.3f}", f"{ca.min_clearance_m:.3f}"),
            ("worst-case margin (x/y error + half-span) [m]", f"{cb.required_margin_m:.3f}",
             f"{ca.required_margin_m:.3f}"),
            ("margin claim", _word(cb.verdict), _word(ca.verdict))]
    return [f"| | `{a.baseline}` | `{a.adapted}` |", "|---|---|---|"] + [f"| {q} | {x} | {y} |" for q, x, y in rows]


def _setting_text(s: GeneratorSetting, top_m_s2: float) -> str:
    top = ", the largest bound flown: a larger one may be sooner still" if s.accel_m_s2 >= top_m_s2 else ""
    return f"{s.total_flight_time_s:.1f} s at {s.accel_m_s2:g} m/s² (largest x/y error {_m(s.max_xy_error_m)}{top})"


def _sooner_text(sooner_s: float, sooner_pct: float, baseline: str) -> str:
    if not math.isfinite(sooner_s):
        return "n/a"
    if abs(sooner_s) <= TIME_TIE_S:
        return f"as soon as `{baseline}`, within {TIME_TIE_S:g} s"
    pct = abs(sooner_pct)
    amount = f"{pct:.0f} %" if pct >= 1 else f"{pct:.1f} %"
    return f"{amount} {'sooner' if sooner_s > 0 else 'later'} than `{baseline}`"


def _why_untracked(f: ExtensionFindings, generator: str) -> str:
    """Why no setting of ``generator`` is tracked, from its flights."""
    settings = f.settings(generator)
    failing = [s for s in settings if s.n_success < s.n_mazes]
    over = [s for s in settings if s.n_success == s.n_mazes and not s.tracked]
    reasons: dict[str, int] = {}
    for r in f.runs:
        if r.generator == generator and (r.status != "success" or not r.feasible):
            why = r.status if r.status != "success" else "outside the flatness limits"
            reasons[why] = reasons.get(why, 0) + 1
    parts = []
    if failing:
        parts.append(f"at {len(failing)} of {len(settings)} bounds a maze did not succeed ("
                     + ", ".join(f"{k} {v}" for k, v in sorted(reasons.items())) + ")")
    if over:
        best = min(over, key=lambda s: s.max_xy_error_m)
        parts.append(f"at {len(over)} of {len(settings)} bounds the largest x/y error exceeded "
                     f"{f.threshold_m:.2f} m (smallest: {beside(best.max_xy_error_m, f.threshold_m)} m at "
                     f"{best.accel_m_s2:g} m/s²)")
    return "; ".join(parts) if parts else "no flights"


def _at_report_text(f: ExtensionFindings, a: GeneratorAnswer, base_at: GeneratorSetting, baseline: str) -> str:
    at = a.at_report_accel
    head = f"at the report's {f.report_accel_m_s2:g} m/s² "
    if math.isfinite(a.sooner_at_report_accel_s):
        def total(s: GeneratorSetting) -> str:
            return f"{s.total_flight_time_s:.1f} s" + ("" if s.tracked else " (not tracked)")

        return (head + f"it takes {total(at)} against {total(base_at)}, "
                f"{_sooner_text(a.sooner_at_report_accel_s, a.sooner_at_report_accel_pct, baseline)}")
    missing = [f"`{g}`" for g, s in ((a.generator, at), (baseline, base_at))
               if not math.isfinite(s.total_flight_time_s)]
    return head + f"{_join(missing)} has no trajectory on every maze"


def extension_sentences(f: ExtensionFindings, c: ExtensionConclusion) -> list[str]:
    """The extension's findings: the fastest generator, each against the baseline, and the claim's verdict."""
    n = len(f.mazes)
    top = max(f.accels_m_s2)
    thr = f"{f.threshold_m:.2f} m"
    out = [f"A setting is *tracked* when every maze ({n}) reached the goal without collision, inside the flatness "
           f"limits, with the largest x/y error at most {thr} (the report's bound)."]
    base = c.baseline_fastest
    if c.fastest_generator:
        best = base if c.fastest_generator == c.baseline else c.answer(c.fastest_generator).fastest
        assert best is not None  # the fastest generator has a tracked setting by construction
        out.append(f"The fastest is `{c.fastest_generator}`: {_setting_text(best, top)} over the mazes.")
    else:
        out.append(f"No generator was tracked at any acceleration flown ({_join([f'{a:g}' for a in f.accels_m_s2])} "
                   "m/s²).")
    out.append(f"`{c.baseline}` (the baseline): " + (
        f"{_setting_text(base, top)}." if base is not None else
        f"no acceleration flown was tracked: {_why_untracked(f, c.baseline)}."))
    for a in c.answers:
        at_text = _at_report_text(f, a, c.baseline_at_report_accel, c.baseline)
        if a.fastest is None:
            out.append(f"`{a.generator}`: no acceleration flown was tracked: {_why_untracked(f, a.generator)}; "
                       f"{at_text}.")
        elif base is None:
            out.append(f"`{a.generator}`: {_setting_text(a.fastest, top)}, tracked where `{c.baseline}` never is; "
                       f"{at_text}.")
        else:
            out.append(f"`{a.generator}`: {_setting_text(a.fastest, top)}, "
                       f"{_sooner_text(a.sooner_s, a.sooner_pct, c.baseline)}; {at_text}.")
    holds = [f"`{a.generator}`" for a in c.answers if a.faster is Verdict.HOLDS]
    fails = [f"`{a.generator}`" for a in c.answers if a.faster is Verdict.DOES_NOT_HOLD]
    untested = [f"`{a.generator}`" for a in c.answers if a.faster is Verdict.NOT_TESTED]
    if c.baseline == REPORT.generator:
        claim = (f"So the report's proposal, that a generator with continuous movement between waypoints flies the "
                 f"mazes sooner than `{c.baseline}` while tracking within {thr}, {_VERDICT_CLAIM[c.claim]}")
    else:  # the report's proposal is against its own generator; this baseline tests another claim
        claim = (f"So the claim that another generator flies the mazes sooner than `{c.baseline}` (the baseline here, "
                 f"not the report's `{REPORT.generator}`: the report's proposal is not what is tested) while tracking "
                 f"within {thr} {_VERDICT_CLAIM[c.claim]}")
    if c.claim is Verdict.PARTLY:
        claim += f": for {_join(holds)}, not for {_join(fails)}"
    if untested and c.claim is not Verdict.NOT_TESTED:
        claim += f" (not tested for {_join(untested)}: neither it nor `{c.baseline}` was tracked)"
    out.append(claim + ".")
    return out


def extension_table(f: ExtensionFindings) -> list[str]:
    """Per generator and acceleration bound: total flight time and largest x/y error (bold: tracked)."""
    lines = ["| generator | " + " | ".join(f"{a:g} m/s²" for a in f.accels_m_s2) + " |",
             "|---|" + "---|" * len(f.accels_m_s2)]
    for g in f.generators:
        cells = []
        for s in f.settings(g):
            if not math.isfinite(s.total_flight_time_s):
                cells.append(f"{s.n_success}/{s.n_mazes} within limits")
                continue
            text = f"{s.total_flight_time_s:.1f} s, {beside(s.max_xy_error_m, f.threshold_m)} m"
            if s.n_success < s.n_mazes:
                text += f" ({s.n_success}/{s.n_mazes} within limits)"
            cells.append(f"**{text}**" if s.tracked else text)
        lines.append(f"| `{g}` | " + " | ".join(cells) + " |")
    return lines


# ------------------------------------------------------------------ tables


def render_table1(t: Table1) -> str:
    """Table 1 ``t`` beside the report's (markdown)."""
    lines = ["| Axis | Position errors (report) | Position errors (simulated) | Velocity errors (report) | "
             "Velocity errors (simulated) | Velocity errors (simulated, from the mocap log) |",
             "|---|---|---|---|---|---|"]
    for r in t.rows:
        lines.append(f"| {r.axis.upper()} | {_pct(r.report.position_pct)} | {_pct(r.position_pct)} | "
                     f"{_pct(r.report.velocity_pct)} | {_pct(r.velocity_pct)} | {_pct(r.logged_velocity_pct)} |")
    return "\n".join(lines)


def _step_table(f: LabReportFindings) -> list[str]:
    lines = ["| | rise time [s] | settling time [s] | overshoot [%] | steady-state error [%] |",
             "|---|---|---|---|---|",
             "| report (Figure 1, hardware) | " + " | ".join(reading_text(r).rsplit(" ", 1)[0]
                                                           for _, r in REPORT.step.items()) + " |"]
    labels = {"simulated": "simulated, nominal plant", "hardware-like": "simulated, hardware-like plant",
              "ideal": "ideal critically damped s² + K_d s + K_p", "linearised": "linearised with the attitude loop"}
    for col, i in f.step.columns():
        lines.append(f"| {labels[col]} | {i.rise_time_s:.2f} | {i.settling_time_s:.2f} | {i.overshoot_pct:.2f} | "
                     f"{abs(i.steady_state_error_pct):.3f} |")
    return lines


def _variants_table(x: XYExplanation, t: Table1) -> list[str]:
    lines = ["| plant (against the nominal simulation) | pos x | pos y | vel x | vel y | vel x (mocap log) | "
             "vel y (mocap log) |", "|---|---|---|---|---|---|---|"]
    for v in x.variants:
        name = ("full hardware-like plant" if set(v.factors) == set(x.full_factors)
                else " + ".join(FACTOR_NAMES.get(k, k) for k in v.factors) + " alone")
        e = v.errors
        lines.append(f"| {name} | " + " | ".join(_pct(e.position_pct[k]) for k in (0, 1)) + " | "
                     + " | ".join(_pct(e.velocity_pct[k]) for k in (0, 1)) + " | "
                     + " | ".join(_pct(e.logged_velocity_pct[k]) for k in (0, 1)) + " |")
    rx, ry = t.row("x").report, t.row("y").report
    lines.append(f"| the lab (report's Table 1) | {_pct(rx.position_pct)} | {_pct(ry.position_pct)} | "
                 f"{_pct(rx.velocity_pct)} | {_pct(ry.velocity_pct)} | | |")
    return lines


def _margin_table(studies: tuple[MarginFindings, ...]) -> list[str]:
    lines = ["| controller | maze | margin [m] | success | collisions | flight time [s] | saved [s] | "
             "pruned path [m] | saved [m] | max x/y error [m] | max vertical error [m] | mean z error [m] | "
             "min clearance [m] |",
             "|" + "---|" * 13]
    for m in studies:
        base = {r.world: r for r in m.at(m.baseline_margin_m)}
        for r in m.rows:
            b = base.get(r.world)
            if r.margin_m == m.baseline_margin_m:
                st = sl = "baseline"
            elif b is not None:
                dt, dl = b.flight_time_s - r.flight_time_s, b.pruned_length_m - r.pruned_length_m
                st = f"{dt:.2f} ({100 * dt / b.flight_time_s:.1f} %)"
                sl = f"{dl:.2f} ({100 * dl / b.pruned_length_m:.1f} %)"
            else:
                st = sl = "-"
            lines.append(f"| {m.controller} | {r.world} | {r.margin_m:g} | {r.n_success}/{r.n} | {r.n_collisions} | "
                         f"{r.flight_time_s:.2f} | {st} | {r.pruned_length_m:.2f} | {sl} | {r.max_xy_error_m:.3f} | "
                         f"{r.max_z_error_m:.3f} | {r.mean_z_error_m:+.3f} | {r.min_clearance_m:.3f} |")
    return lines


def _latency_table(studies: tuple[LatencyFindings, ...]) -> list[str]:
    if not studies:
        return []
    lats = studies[0].latencies_s
    lines = ["| max x/y error [m] at latency | " + " | ".join(_ms(x) for x in lats) + " |",
             "|---|" + "---|" * len(lats)]
    for s in studies:
        lines.append(f"| `{s.controller}` | " + " | ".join(f"{s.at(x):.3f}" for x in lats) + " |")
    return lines


def _study_link(f: LabReportFindings, name: str) -> str:
    s = next((s for s in f.studies if s.name == name), None)
    if s is None:
        return f"`{name}/`"
    md = next((p for p in s.files if p.name == "summary.md"), None)
    if md is not None:
        return f"[{md.as_posix()}]({md.as_posix()})"
    return f"`{s.folder.as_posix()}/` (its summary could not be written: {s.error})"


def _figure(ref: FigureRef) -> list[str]:
    p = ref.path.as_posix()
    return [f"![{ref.caption}]({p})", "", f"*{ref.caption}*", ""]


# ------------------------------------------------------------------ the document


def render_markdown(f: LabReportFindings, c: Conclusions) -> str:
    """report.md from the ``f``-indings and the ``c``-onclusions drawn from them."""
    md: list[str] = ["# Quadrotor planning and control: the lab report reproduced in simulation", ""]
    md += [f"Generated by `quadopt report` in {f.wall_time_s:.0f} s. Pipeline as in the report: A* on a "
           f"{f.resolution_m:g} m grid with a {f.margin_m:g} m margin, waypoint pruning, bang-bang at {f.accel_m_s2:g} "
           f"m/s², on a simulated Crazyflie 2.0 ({1000 * f.vehicle_mass_kg:.0f} g model); every flight hovers "
           f"{f.preroll_s:g} s before its mission, as the lab's vehicle took off and settled first. "
           + gains_sentence(c.gains), "", plant_sentence(f, c.offset), ""]

    md += ["## 1. Step response (Figure 1)", ""]
    md += [line for ref in f.figures if ref.report_number == 1 for line in _figure(ref)]
    md += [f"A {f.step.size_m:g} m step in {f.step.axis} from hover (the report read its values off a step inside "
           "a cube "
           f"trajectory flown on hardware). Rise 10-90 %, settling into ±2 % of the step, overshoot and steady-state "
           f"error in % of the step; the ideal loop has ω_n = √K_p = {f.gains.natural_frequency_xy:.2f} rad/s.", ""]
    md += _step_table(f) + [""]
    md += [f"- {line}" for line in step_sentences(c.step)] + ["", z_step_sentence(f, c.step), ""]

    md += ["## 2. Maze paths (Figures 2-10)", "",
           "Dense A* path red, pruned waypoints purple, hardware-like flight black, simulated flight green. The "
           "figures the report shows for maze path 3 only (velocity, orientation, angular velocity) are given for "
           "every maze.", ""]
    for m in f.maze_results:
        md += [f"### {m.world}", "",
               f"{m.n_waypoints} waypoints, A* path {m.path_length_m:.2f} m, pruned {m.pruned_length_m:.2f} m, flight "
               f"time {m.flight_time_s:.2f} s. Simulation: {m.sim_status}, RMSE {_m(m.sim_rmse_m)}, largest x/y error "
               f"{_m(m.sim_max_xy_error_m)}. Hardware-like: {m.hardware_status}, RMSE {_m(m.hardware_rmse_m)}, "
               f"largest x/y error {_m(m.hardware_max_xy_error_m)}, altitude {_m(m.z_offset_m)} below the simulation "
               "(median).", ""]
        for ref in m.figures:
            md += _figure(ref)

    t = f.table1
    md += ["## 3. Table 1: hardware-like flight against the simulation", "",
           "Mean absolute error per axis of the hardware-like flight against the simulated flight, in % of the mean "
           "absolute simulated value on that axis (`quadopt.metrics.tracking_errors(hardware, simulation)`), averaged "
           f"over {', '.join(t.mazes)}. The last column computes the velocity error from what a motion-capture log "
           "holds instead of the true state: the noisy, delayed position, differentiated.", "", render_table1(t), "",
           "Per maze:", "", "| maze | pos x | pos y | pos z | vel x | vel y | vel z | z offset [m] |",
           "|---|---|---|---|---|---|---|---|"]
    for m in f.maze_results:
        e = m.errors
        md.append(f"| {m.world} | " + " | ".join(_pct(v) for v in (*e.position_pct, *e.velocity_pct))
                  + f" | {m.z_offset_m:.3f} |")
    md += ["", "**Agreement.** " + " ".join(table1_sentences(t, c.table1, c.offset)), "",
           "**Why the x/y errors differ, from measured quantities.** Each hardware-like factor was flown alone "
           "through the same mazes and compared with the same nominal simulation:", ""]
    md += _variants_table(f.xy_explanation, t) + [""]
    md += [" ".join(xy_explanation_sentences(f.xy_explanation, c.xy_explanation, t, f)) + " "
           + _z_velocity_sentence(t, c.table1), ""]

    r = REPORT
    md += ["## 4. The discussion's claim: a smaller margin", "",
           f"> At the speed used for the experiment the tracking in the x/y-directions was never greater than "
           f"{r.xy_tracking_m.value:.2f} m. As such, the margin used for path planning could have been decreased from "
           f"{r.baseline_margin_m:g} m to {reading_text(r.claimed_margins_m)}.", "",
           f"Each maze flown with the hardware-like plant at margins {_margins(f.margin_studies[0].margins)} "
           f"({f.repeats} noise seed{'s' if f.repeats != 1 else ''} each) with "
           f"{_join([f'`{x}`' for x in f.controllers])}, by the study runner (records and their summary: "
           f"{_study_link(f, 'margin_study')}). Flight time is the trajectory's duration; distance the pruned waypoint "
           "path bang-bang flies; errors are against the reference over the runs; clearance from the vehicle's "
           "centre to the un-inflated obstacles; mean z error is the altitude offset (negative: below).", ""]
    md += _margin_table(f.margin_studies) + [""]
    md += [line for ref in f.figures if ref.report_number is None for line in _figure(ref)]
    md += [savings_sentence(f.margin_studies[0]), "", premise_sentence(c.premise_nominal), ""]
    for claim in c.margin_claims:
        md += [margin_claim_sentence(claim, f.body_radius_m), ""]
    md += [f"Largest x/y error at the {f.margin_m:g} m margin against motion-capture latency (the rest of the "
           f"hardware-like plant fixed; {_study_link(f, 'latency_study')}):", ""]
    md += _latency_table(f.latency_studies) + [""]
    crossings = dict(c.latency_crossings_s)
    md += [" ".join(latency_sentence(lat, crossings.get(lat.controller, math.nan)) for lat in f.latency_studies), ""]

    for k, a in enumerate(c.adaptive):
        md += [f"## {5 + k}. The conclusion revisited with `{a.adapted}` (the altitude offset removed)", "",
               f"The margin study flown a second time, with `{a.adapted}` on the same hardware-like plant (same mazes, "
               f"margins, seeds and latency study; the rows above).", ""]
        sentences = adaptive_sentences(a)
        md += [sentences[0], ""] + _adaptive_table(a) + ["", "\n\n".join(sentences[1:]), ""]
    if not c.adaptive:
        md += ["No controller besides the report's was flown, so the conclusion was not revisited without the altitude "
               "offset.", ""]

    if f.extension is not None and c.extension is not None:
        e = f.extension
        params = ", ".join(f"{k}={v!r}" for k, v in e.controller_params) or "defaults"
        md += [f"## {5 + len(c.adaptive)}. The extension: faster trajectories than bang-bang (section 6.1)", "",
               "> Given another session in the lab, we would attempt a more aggressive trajectory generation "
               "method, such as minimum jerk or snap, that would enable continuous movement between waypoints.", "",
               f"Each generator ({_join([f'`{g}`' for g in e.generators])}) through the same A* waypoints of "
               f"{_join(list(e.mazes))} at each acceleration bound on the hardware-like plant, flown by "
               f"`{e.controller}` ({params}); the bound is each generator's `accel` (for the built-in ones: "
               "bang-bang's nominal acceleration, minimum jerk's and snap's acceleration limit, timeopt's extra bound "
               f"besides the flatness limits; records: {_study_link(f, 'extension_study')}). Total flight time over "
               "the mazes and largest x/y error; bold where tracked (every maze at the goal, no collision, inside the "
               "flatness limits, x/y within the report's bound); \"a/b within limits\": of b mazes, a ended at "
               "the goal with a trajectory inside the flatness limits:", ""]
        md += extension_table(e) + [""]
        md += [line for ref in e.figures for line in _figure(ref)]
        md += [" ".join(extension_sentences(e, c.extension)), ""]

    md += ["## Files", "", "- figures: " + ", ".join(f"[{ref.path.name}]({ref.path.as_posix()})"
                                                   for ref in f.all_figures())]
    for s in f.studies:
        if s.files:
            md.append(f"- {s.name}: " + ", ".join(f"[{p.name}]({p.as_posix()})" for p in s.files))
        else:
            md.append(f"- {s.name}: records in `{s.folder.as_posix()}/runs.sqlite` (summary not written: {s.error})")
    md.append("")
    return "\n".join(md)
