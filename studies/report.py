"""``quadopt study report DIR``: a study folder's records -> runs.csv, summary.md and figures.

Compute, then render: :func:`~quadopt.studies.report_stats.analyse` turns the records into a
:class:`~quadopt.studies.report_stats.StudyAnalysis` (what varied, pooled tables, paired
comparisons with their verdicts, figure data); :func:`render_summary` formats it as markdown,
choosing each sentence from a comparison's verdict and numbers, and
:func:`~quadopt.studies.report_figures.study_figures` draws it. runs.csv keeps one row per
run for spreadsheets.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from quadopt.errors import OutputError, StudyError
from quadopt.formatting import count
from quadopt.generation import FALLBACK_WARNING
from quadopt.metrics import INSIDE_MARGIN
from quadopt.outputs import atomic_write, check_files_replaceable, check_output_dir, save_figure, write_text
from quadopt.studies.point_keys import applies
from quadopt.studies.records import STUDY_FILE, RunRecord, read_records, read_study_file
from quadopt.studies.report_figures import key_label, study_figures
from quadopt.studies.report_stats import (
    ALPHA,
    METRIC_BY_KEY,
    MIN_PAIRS,
    MIN_TREND_CELLS,
    SUCCESS_RATE,
    TREND_PERMUTATIONS,
    Better,
    Comparison,
    Direction,
    GroupStats,
    MetricSpec,
    PairedTest,
    StudyAnalysis,
    Trend,
    Verdict,
    analyse,
    as_flat,
    format_mean_spread,
    format_number,
    runs_from_records,
    shown_text,
    swept_text,
)

__all__ = ["load_records", "load_rows", "write_study_report", "render_summary", "comparison_sentence",
           "trend_cell", "trend_sentence", "trend_section", "FIGURE_PATTERNS", "check_report_outputs"]

logger = logging.getLogger(__name__)

_RECORD_COLUMNS = ("run_id", "study", "repeat", "seed", "status", "message", "wall_time_s", "host", "pid",
                   "started_at", "finished_at", "quadopt_version", "python_version")
#: File names of the figures this module writes (older ones that are no longer written are removed).
FIGURE_PATTERNS = ("lines_vs_*.png", "heatmap_*.png", "pareto_flight_time_vs_max_error.png",
                   "safety_min_clearance_vs_margin.png", "runs_by_world.png",
                   # names of the report before issue 12
                   "tracking_error_margin_accel.png", "flight_time_vs_tracking_error.png", "planners.png")


# ------------------------------------------------------------------------------------------ records


def load_records(out_dir: Path) -> tuple[list[RunRecord], dict[str, Any]]:
    """The study folder ``out_dir``'s records (in the spec's run order) and its study.json
    (empty when missing or damaged).

    Records of runs not in the current spec (another spec, or an earlier version of this one,
    run into the same folder) are left out, and the warning says how many and why; they are
    named in ``info["left_out"]`` (run ids) for the summary.

    Raises:
        StudyError: ``out_dir`` is not a folder, holds no records, or none of the spec's.
    """
    out_dir = Path(out_dir)
    if not out_dir.is_dir():
        raise StudyError(f"{out_dir}: not a study folder (it does not exist or is a file)")
    records = read_records(out_dir, light=True)
    if not records:
        raise StudyError(f"{out_dir}: no run records in it (run `quadopt study run SPEC --out {out_dir}` first)")
    info: dict[str, Any] = read_study_file(out_dir) or {}
    run_ids = info.get("run_ids") if isinstance(info.get("run_ids"), list) else []
    order = {rid: i for i, rid in enumerate(run_ids)}
    if order:
        stale = sorted(rid for rid in records if rid not in order)
        if stale:
            logger.warning("studies: %s: leaving out %d records that are not runs of the spec in %s (another spec, "
                           "or this spec before its parameters, worlds or seed changed): %s%s", out_dir,
                           len(stale), STUDY_FILE, ", ".join(stale[:5]), " ..." if len(stale) > 5 else "")
        info["left_out"] = stale
        records = {rid: r for rid, r in records.items() if rid in order}
        if not records:
            raise StudyError(f"{out_dir}: none of the records are runs of the spec in {STUDY_FILE}")
    recs = sorted(records.values(), key=lambda r: (order.get(r.run_id, len(order)), r.run_id))
    return recs, info


def _row(rec: RunRecord) -> dict[str, Any]:
    row: dict[str, Any] = {k: getattr(rec, k) for k in _RECORD_COLUMNS}
    for k, v in rec.params.items():  # blank where it does not apply (another plugin's own parameter)
        row[k] = None if not applies(rec.params, k) else json.dumps(v) if isinstance(v, list) else v
    for k, v in as_flat(rec.metrics).items():
        row.setdefault(k, json.dumps(v) if isinstance(v, list) else v)
    return row


def load_rows(out_dir: Path) -> tuple[list[dict[str, Any]], dict[str, Any], list[str]]:
    """The study folder ``out_dir``'s records as flat rows (runs.csv's), its study.json, and the
    parameter columns (the records' ``params`` keys, in order).

    Raises:
        StudyError: ``out_dir`` holds no records.
    """
    recs, info = load_records(out_dir)
    param_keys: list[str] = []
    for r in recs:
        param_keys.extend(k for k in r.params if k not in param_keys)
    return [_row(r) for r in recs], info, param_keys


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    columns: list[str] = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_write(path) as f:
        w = csv.DictWriter(f, fieldnames=columns, restval="", lineterminator="\n")  # None is written as ""
        w.writeheader()
        w.writerows(rows)


# ------------------------------------------------------------------------------------------ sentences


def _p(p: float) -> str:
    if not math.isfinite(p):
        return "–"
    return f"{p:.3f}" if p >= 0.001 else f"{p:.1e}"


def _diff(value_si: float, m: MetricSpec) -> str:
    unit = "percentage points" if m.key == SUCCESS_RATE else m.unit
    return f"{shown_text(m.shown(value_si), m)} {unit}"


def _value(value_si: float, m: MetricSpec) -> str:
    return f"{shown_text(m.shown(value_si), m)} {m.unit}"


def _word(better: Better) -> str:
    return {Better.LOWER: "lower", Better.HIGHER: "higher", Better.CLOSER_TO_ZERO: "closer to zero"}[better]


def _names(names: Sequence[str]) -> str:
    q = [f"`{n}`" for n in names]
    return q[0] if len(q) == 1 else ", ".join(q[:-1]) + " and " + q[-1]


def _test_numbers(t: PairedTest, m: MetricSpec, adjusted: bool) -> str:
    p = f"Holm-adjusted p = {_p(t.p_adjusted)}" if adjusted else f"p = {_p(t.p_adjusted)}"
    return (f"{_better_worse(t, m)}; median paired difference {_diff(t.median_difference, m)}; rank-biserial "
            f"r = {t.rank_biserial:+.2f}; Wilcoxon W = {t.statistic:g}, {p}")


def _holm_words(c: Comparison) -> str:
    n = sum(math.isfinite(x.p_value) for x in c.tests)
    return f" after the Holm correction over {n} tests" if n > 1 else ""


def _better_worse(t: PairedTest, m: MetricSpec) -> str:
    """The pairs' signs, and how many of them exceed the tolerance when not all do."""
    s = f"better in {t.n_better} of {count(t.n_pairs, 'pair')}, worse in {t.n_worse}"
    if m.tolerance and t.n_better_beyond is not None and t.n_worse_beyond is not None \
            and (t.n_better_beyond, t.n_worse_beyond) != (t.n_better, t.n_worse):
        s += (f" (by more than the {_value(m.tolerance, m)} tolerance: better in {t.n_better_beyond}, "
              f"worse in {t.n_worse_beyond})")
    return s


def comparison_sentence(c: Comparison) -> str:
    """The sentence summary.md gives for ``c``, chosen by its verdict and filled with its numbers."""
    s = _comparison_sentence(c)
    if c.missing:
        s += f" No values for {_names(c.missing)} ({METRIC_BY_KEY[c.metric].absent})."
    return s


def _comparison_sentence(c: Comparison) -> str:
    m = METRIC_BY_KEY[c.metric]
    head = f"**{m.label}** ({_word(c.better)} is better)"
    if not c.tests:
        only = f"only `{c.ranking[0]}` has values" if c.ranking else "no category has values"
        return f"{head}: nothing to compare ({only})."
    t = c.headline
    several = len(c.tests) > 1
    over = "over the runs every category has" if c.ranked_on == "common pairs" else "over its own runs"
    mean = "mean magnitude" if c.better is Better.CLOSER_TO_ZERO else "mean"
    means = (f"{mean} {_value(c.means[0], m)} for `{t.best}`, {_value(c.means[c.ranking.index(t.other)], m)} for "
             f"`{t.other}` ({over})")
    if all(x.verdict is Verdict.NO_DIFFERENCE for x in c.tests):
        every = "both" if len(c.ranking) == 2 else f"all {len(c.ranking)}"
        return (f"{head}: no difference: {_names(c.ranking)} ({every}) give the same value in every pair "
                f"({count(t.n_pairs, 'pair')}; mean {_value(t.mean_best, m)}).")
    if c.verdict is Verdict.WINNER:
        if several:
            worst_p = max(x.p_adjusted for x in c.tests)
            s = (f"{head}: `{c.best}` wins, {_word(c.better)} than each of the other {len(c.tests)} "
                 f"(Holm-adjusted p ≤ {_p(worst_p)}). Against the runner-up `{t.other}`: {means}; "
                 f"{_test_numbers(t, m, True)}.{_other_means(c, m)}")
        else:
            s = (f"{head}: `{c.best}` wins, {_word(c.better)} than `{t.other}`: {means}; "
                 f"{_test_numbers(t, m, False)}.")
        return s
    if t.verdict is Verdict.NO_DIFFERENCE:
        s = (f"{head}: no difference between `{t.best}` and `{t.other}`: the same value in all "
             f"{count(t.n_pairs, 'pair')} "
             f"({means}).")
    elif t.verdict is Verdict.BELOW_TOLERANCE and t.mean_difference < 0:
        s = (f"{head}: no winner between `{t.best}` and `{t.other}`: `{t.best}` is better in most pairs (the rank "
             f"test is significant) but worse on average over them (mean non-zero paired difference "
             f"{_diff(t.mean_difference, m)}; {means}; {_test_numbers(t, m, several)}).")
    elif t.verdict is Verdict.BELOW_TOLERANCE:
        s = (f"{head}: no difference that matters between `{t.best}` and `{t.other}`: significant, but the mean "
             f"non-zero paired difference, {_diff(t.mean_difference, m)}, is within the metric's "
             f"{_value(m.tolerance or 0.0, m)} tolerance ({means}; {_test_numbers(t, m, several)}); no winner "
             "claimed.")
    elif t.verdict is Verdict.OPPOSED:
        s = (f"{head}: no winner between `{t.best}` and `{t.other}`: `{t.best}` ranks first by mean, but `{t.other}` "
             f"is better in most pairs, significantly so by the rank test ({means}; {_test_numbers(t, m, several)}).")
    elif t.verdict is Verdict.UNTESTABLE:
        s = (f"{head}: not testable between `{t.best}` and `{t.other}`: "
             f"{count(t.n_nonzero, 'non-zero paired difference')} allow p ≥ {_p(t.smallest_p)} at best"
             f"{_holm_words(c)}, not below α = {c.alpha:g}, whatever the differences; {means}; {_better_worse(t, m)}; "
             "no winner claimed, nor an absence of a difference (more repeats, worlds or swept values would "
             "allow a test).")
    elif t.verdict is Verdict.TOO_FEW_PAIRS:
        s = (f"{head}: too few pairs for a test between `{t.best}` and `{t.other}`: "
             f"{count(t.n_nonzero, 'non-zero paired difference')} of {count(t.n_pairs, 'pair')} (the Wilcoxon "
             f"test needs {MIN_PAIRS}); {means}; no winner claimed.")
    elif t.verdict is Verdict.NO_SIGNIFICANT_DIFFERENCE:
        s = (f"{head}: no significant difference between `{t.best}` (ranked first by mean) and `{t.other}`: {means}; "
             f"{_test_numbers(t, m, several)}.")
    else:  # the runner-up is beaten, another one is not
        s = (f"{head}: `{t.best}` ranks first and is {_word(c.better)} than the runner-up `{t.other}` ({means}; "
             f"{_test_numbers(t, m, several)}), but is not shown better than every other.")
    if several:
        rest = c.tests[1:]
        beaten = [x for x in rest if x.verdict is Verdict.WINNER]
        nsd = [x for x in rest if x.verdict is Verdict.NO_SIGNIFICANT_DIFFERENCE]
        few = [x for x in rest if x.verdict is Verdict.TOO_FEW_PAIRS]
        untestable = [x for x in rest if x.verdict is Verdict.UNTESTABLE]
        same = [x for x in rest if x.verdict is Verdict.NO_DIFFERENCE]
        small = [x for x in rest if x.verdict is Verdict.BELOW_TOLERANCE]
        opposed = [x for x in rest if x.verdict is Verdict.OPPOSED]
        parts = []
        if beaten:
            parts.append(f"significantly {_word(c.better)} than {_names([x.other for x in beaten])} "
                         f"(Holm-adjusted p ≤ {_p(max(x.p_adjusted for x in beaten))})")
        if nsd:
            low = min(x.p_adjusted for x in nsd)
            parts.append(f"no significant difference from {_names([x.other for x in nsd])} "
                         f"(Holm-adjusted p {'= 1' if low >= 1.0 else '≥ ' + _p(low)})")
        if few:
            parts.append(f"too few pairs against {_names([x.other for x in few])}")
        if untestable:
            parts.append(f"not testable against {_names([x.other for x in untestable])} (too few pairs for "
                         "significance after the correction)")
        if same:
            parts.append(f"the same values as {_names([x.other for x in same])}")
        if small:
            parts.append(f"a significant difference within the {_value(m.tolerance or 0.0, m)} tolerance from "
                         f"{_names([x.other for x in small])}")
        if opposed:
            parts.append(f"a better mean than {_names([x.other for x in opposed])}, but worse in most pairs, "
                         f"significantly by rank (Holm-adjusted p ≤ {_p(max(x.p_adjusted for x in opposed))})")
        if parts:
            whom = "the others" if len(rest) > 1 else f"`{rest[0].other}`"
            s += f" `{t.best}` against {whom}: " + "; ".join(parts) + "."
        s += _other_means(c, m)
    return s


def _other_means(c: Comparison, m: MetricSpec) -> str:
    """The means of the categories beyond the first two (every category's mean is said)."""
    rest = c.ranking[2:]
    if not rest:
        return ""
    said = ", ".join(f"{_value(c.means[c.ranking.index(x)], m)} for `{x}`" for x in rest)
    return f" {'Mean' if c.better is not Better.CLOSER_TO_ZERO else 'Mean magnitude'}{'s' if len(rest) > 1 else ''} " \
           f"of the others: {said}."


def trend_cell(t: Trend) -> str:
    """The trend column of ``t``'s row: its direction, with the numbers it was read from."""
    m = METRIC_BY_KEY[t.metric]
    if t.direction is Direction.CONSTANT:
        return "the same in every cell of a block"
    if t.direction is Direction.ONE_VALUE:
        return f"flown at one {t.key} only"
    if t.direction is Direction.TOO_FEW_CELLS:
        return f"not tested ({t.n_cells} cells; needs {MIN_TREND_CELLS})"
    if t.direction is Direction.TOO_FEW_ORDERS:
        after = f" after the Holm correction over {t.n_corrected} categories" if t.n_corrected > 1 else ""
        return (f"not testable: {t.n_cells} cells allow too few orders within their blocks (smallest possible "
                f"p{after} = {_p(t.smallest_p)}, above α = {ALPHA:g}); more swept values or blocks would allow one")
    numbers = (f"ρ = {t.rho:+.2f}, Holm-adjusted p = {_p(t.p_adjusted)}, {t.n_cells} cells of {t.n_runs} runs; "
               f"rises in {t.n_rising}, falls in {t.n_falling} of {t.n_blocks} blocks")
    if t.direction is Direction.NO_SIGNIFICANT_TREND:
        return f"no significant trend ({numbers})"
    if t.direction is Direction.BELOW_TOLERANCE:
        return (f"significant but within the metric's {_value(m.tolerance or 0.0, m)} tolerance (changes by "
                f"{_diff(t.change, m)}; {numbers})")
    return f"**{t.direction.value}** by {_diff(t.change, m)} ({numbers})"


def trend_sentence(t: Trend) -> str:
    """One sentence on ``t``: how its metric moves from the lowest to the highest swept value."""
    m = METRIC_BY_KEY[t.metric]
    ends = [(x, v) for x, v in zip(t.x, t.means) if math.isfinite(v)]
    filled = (f"; of the {t.n_grid_cells} cells of its blocks and values, {t.n_filled} "
              f"{'has' if t.n_filled == 1 else 'have'} no value and the additive fit fills "
              f"{'it' if t.n_filled == 1 else 'them'} in") if t.n_filled else ""
    span = (f" ({_value(ends[0][1], m)} at {t.key} = {swept_text(ends[0][0])}, {_value(ends[-1][1], m)} at "
            f"{swept_text(ends[-1][0])}{filled})") if len(ends) >= 2 else ""
    who = f"`{t.category}`: " if t.category != "all runs" else ""
    if t.direction in (Direction.RISES, Direction.FALLS):
        return f"{who}{m.label} {t.direction.value} with {t.key}{span}."
    if t.direction is Direction.BELOW_TOLERANCE:
        return f"{who}{m.label} changes with {t.key} by no more than its tolerance{span}."
    if t.direction is Direction.NO_SIGNIFICANT_TREND:
        return f"{who}{m.label} shows no significant trend with {t.key}{span}."
    if t.direction is Direction.CONSTANT:
        return f"{who}{m.label} does not change with {t.key}{span}."
    return f"{who}{m.label} against {t.key}: {trend_cell(t)}."


def trend_section(a: StudyAnalysis) -> list[str]:
    """summary.md's "against the swept values" section: a table per swept key, then its moving metrics."""
    tested = sum(math.isfinite(t.p_value) for t in a.trends)
    lines = ["## Against the swept values", "",
             "Per compared category: the metric's mean at each swept value, adjusted for the blocks (a block: one "
             "world and one value of every other swept key; the adjusted mean is the plain mean over worlds, the "
             "other swept values and repeats when every block has every value). The trend is Spearman's rank "
             "correlation ρ between the value and the metric, over cells (a block at one value, its repeats "
             "averaged) each block centred on its mean, tested by permuting the values within each block "
             f"({TREND_PERMUTATIONS} permutations, so p ≥ {1 / (TREND_PERMUTATIONS + 1):.0e}; with few blocks "
             "and values the smallest possible p is larger: three values in three blocks give 2/216 at best); "
             f"p-values Holm-corrected over the categories of each key and metric "
             f"({count(tested, 'trend') + ' tested' if tested else 'here no trend could be tested'}), at "
             f"α = {a.alpha:g}. A metric rises or falls when the trend is significant and its adjusted means "
             "change by more than the metric's tolerance; the blocks in which it rises and falls are counted "
             "beside. "
             + _which_runs(a), ""]
    for key in a.design.numeric_keys:
        rows = [t for t in a.trends if t.key == key]
        if not rows:
            continue
        xs = rows[0].x
        lines += [f"### {key}", ""]
        lines += _table(["category", "metric", *(swept_text(x) for x in xs), "trend"],
                        [[t.category, METRIC_BY_KEY[t.metric].column,
                          *(_value(v, METRIC_BY_KEY[t.metric]).removesuffix(f" {METRIC_BY_KEY[t.metric].unit}")
                            if math.isfinite(v) else "–" for v in t.means), trend_cell(t)] for t in rows])
        moving = [t for t in rows if t.direction in (Direction.RISES, Direction.FALLS)]
        lines += [""] + [f"- {trend_sentence(t)}" for t in moving] + ([""] if moving else [])
        tested = [t for t in rows if t.tested]
        untested = [t for t in rows if t.direction in (Direction.TOO_FEW_CELLS, Direction.TOO_FEW_ORDERS)]
        if not moving and not tested:
            why = ("the cells allow too few orders for any test to reach significance, alone or after the correction "
                   "over the categories (repeats are averaged into one cell per block and value)" if untested
                   else "every metric is constant or flown at one value")
            lines += [f"No trend against {key} could be tested: {why}; the table's means are all there is.", ""]
        elif not moving:
            also = f"; {len(untested)} could not be tested" if untested else ""
            n = len(tested)
            lines += [f"No metric moves significantly with {key} by more than its tolerance ({n} trend"
                      f"{'s' if n != 1 else ''} tested{also}).", ""]
    return lines


# ------------------------------------------------------------------------------------------ markdown


def _cell(v: Any) -> str:
    if isinstance(v, float):
        return swept_text(v)
    return str(v)


def _escaped(text: str) -> str:
    """``text`` fit for a Markdown table cell: a pipe escaped, no line break."""
    return str(text).replace("\\", "\\\\").replace("|", "\\|").replace("\n", " ")


def _table(head: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    """A Markdown table of ``head`` and ``rows``, every cell escaped (a world named ``a|b`` stays one cell)."""
    def line(cells: Sequence[str]) -> str:
        return "| " + " | ".join(_escaped(c) for c in cells) + " |"
    return [line(head), "|" + "---|" * len(head)] + [line(r) for r in rows]


def _stat_columns(metrics: Sequence[MetricSpec]) -> list[str]:
    head = ["runs", "successful runs"]
    for m in metrics:
        if m.key == SUCCESS_RATE:
            continue
        head.append(f"{m.column}, mean ± SD")
        if m.safety:
            head.append(f"{m.column}, lowest")
    return head


def _stat_cells(g: GroupStats, metrics: Sequence[MetricSpec]) -> list[str]:
    cells = [str(g.n_runs), f"{g.n_success} ({format_number(100 * g.success_rate, 0)} %)"]
    for m in metrics:
        if m.key == SUCCESS_RATE:
            continue
        s = g.metrics[m.key]
        cells.append(format_mean_spread(s.mean, s.sd, m) if s.n else "–")
        if m.safety:
            cells.append(_value(s.min, m).removesuffix(f" {m.unit}") if s.n else "–")
    return cells


def _tolerances(metrics: Sequence[MetricSpec]) -> str:
    """The metrics' tolerances, grouped by value ("1.0 mm for the errors and clearance, 0.05 s for flight time")."""
    by: dict[str, list[str]] = {}
    for m in metrics:
        if m.tolerance is not None:
            by.setdefault(_value(m.tolerance, m), []).append(m.label)
    return "; ".join(f"{v} for {', '.join(labels)}" for v, labels in by.items()) or "none set"


def _which_runs(a: StudyAnalysis) -> str:
    every = [m.label for m in a.metrics if m.over_all_runs]
    text = "Metrics are taken over the successful runs"
    if every:
        text += f", {' and '.join(every)} over every run that has a value (a collision included)"
    return text + ", the success rate over all runs."


def render_summary(a: StudyAnalysis, info: dict[str, Any], records: Sequence[RunRecord],
                   figures: Sequence[tuple[Path, str]] = ()) -> str:
    """summary.md of the analysis ``a``: study facts from ``info`` (study.json) and ``records``, the
    comparisons' sentences, the pooled and per-world tables, the ``figures`` ((path, caption) pairs)
    and the failed runs."""
    d = a.design
    name = info.get("name") or (records[0].study if records else "?")
    expected = info.get("n_runs")
    lines = [f"# Study `{name}`", ""]
    if info.get("description"):
        lines += [info["description"], ""]
    counts = ", ".join(f"{k} {v}" for k, v in sorted(a.statuses.items()))
    lines += [f"- runs recorded: {a.n_runs}" + (f" of {expected}" if expected else "") + f" ({counts})",
              f"- spec: `{info.get('source', '?')}`; quadopt "
              f"{', '.join(sorted({str(getattr(r, 'quadopt_version', '?')) for r in records}))}; hosts: "
              f"{', '.join(sorted({str(getattr(r, 'host', '?')) for r in records}))}"]
    if d.compared_keys:
        lines.append("- compared: " + "; ".join(f"{k} ({', '.join(d.values[k])})" for k in d.compared_keys))
    lines.extend(f"- note: {n}" for n in info.get("notes") or ())
    if d.panel_key:
        lines.append(f"- worlds, each its own panel: {', '.join(d.values[d.panel_key])}")
    if d.numeric_keys:
        lines.append("- swept: " + "; ".join(f"{k} ({', '.join(swept_text(v) for v in d.values[k])})"
                                             for k in d.numeric_keys))
    if d.fixed:
        lines.append("- fixed: " + ", ".join(f"{k} = {_cell(v)}" for k, v in d.fixed.items()))
    grids = _world_grids(records, set(d.fixed) | set(d.values))
    if grids:
        lines.append("- flown on, from the world files or the defaults: " + "; ".join(grids))
    left_out = info.get("left_out") or []
    if left_out:
        lines.append(f"- left out: {len(left_out)} records in this folder that are not runs of this spec (another "
                     "spec, or this one before its parameters, worlds or seed changed): "
                     + ", ".join(f"`{r}`" for r in left_out[:10]) + (" ..." if len(left_out) > 10 else ""))
    lines += ["- per-run table: [runs.csv](runs.csv)", ""]

    if a.comparisons:
        lines += ["## Which is better", "",
                  "Runs of two categories that share every other parameter (world, the swept values) and the repeat "
                  "index form a pair; a block whose repeats reproduce one value in both (a deterministic metric such "
                  "as flight time) gives one pair, and a swept key that leaves every pair exactly as it is (the plant "
                  "for the flight time) is not counted as more pairs. The categories are ranked by their mean over "
                  "the pairs every category has (the means quoted); "
                  "the first is tested against each other one with the two-sided Wilcoxon signed-rank "
                  f"test, Holm-corrected over those tests (not across metrics), at α = {a.alpha:g}. A test needs "
                  f"{MIN_PAIRS} non-zero paired differences, and is not testable when even differences all of one "
                  "sign could not be significant after the correction (n differences give p ≥ 2/2^n, times the "
                  "tests). Effect size: the matched-pairs rank-biserial "
                  "correlation r "
                  "(+1: the first is better in every pair) and the median paired difference (positive: the first is "
                  "better). A significant difference whose mean non-zero paired difference is within the metric's "
                  "tolerance "
                  f"({_tolerances(a.metrics)}) is too small to matter: no winner is claimed; nor is one where the "
                  "test is significant the other way (the first by mean is worse in most pairs). " + _which_runs(a),
                  ""]
        for key, comps in a.comparisons.items():
            lines += [f"### {key}", ""]
            lines += [f"- {comparison_sentence(c)}" for c in comps]
            lines.append("")

    if a.trends:
        lines += trend_section(a)
    for key, groups in a.pooled.items():
        over = [x for x in ("worlds" if d.panel_key else None,
                            *(k for k in d.compared_keys if k != key), *d.numeric_keys) if x]
        lines += [f"## Pooled by {key}", "",
                  "Over " + (", ".join(over) + " and " if over else "") + "repeats: mean ± SD. "
                  + _which_runs(a) + (f" The SD includes the differences between {' and '.join(over)}"
                                      + (" (per world below)." if key in a.by_panel else ".") if over else ""), ""]
        lines += _table([key] + _stat_columns(a.metrics), [[g.label] + _stat_cells(g, a.metrics) for g in groups])
        lines.append("")
    for key, groups in a.by_panel.items():
        lines += [f"## By world and {key}", "", "Within each world: mean ± SD over "
                  + (", ".join([*(k for k in d.compared_keys if k != key), *d.numeric_keys]) + " and " if
                     [*(k for k in d.compared_keys if k != key), *d.numeric_keys] else "") + "repeats.", ""]
        lines += _table(["world", key] + _stat_columns(a.metrics),
                        [[str(g.panel), g.label] + _stat_cells(g, a.metrics) for g in groups])
        lines.append("")
    if not a.pooled:  # nothing compared: one table for the study
        lines += ["## All runs", ""]
        lines += _table(list(d.numeric_keys) + _stat_columns(a.metrics),
                        [[swept_text(v) for _, v in g.point] + _stat_cells(g, a.metrics) for g in a.points])
        lines.append("")
    if figures:
        lines += ["## Figures", ""]
        for f, caption in figures:
            lines += [f"![{f.stem}]({f.name})", "", f"*{caption}*", ""]
    keys = list(d.compared_keys) + ([d.panel_key] if d.panel_key else []) + list(d.numeric_keys)
    inside = [r for r in records if r.status == "success"
              and any(INSIDE_MARGIN in str(w) for w in (r.metrics.get("warnings") or []))]
    if inside:
        n_ok = sum(r.status == "success" for r in records)
        lines += ["## Flights inside their safety margin", "",
                  f"{len(inside)} of the {n_ok} successful runs came closer to an obstacle or bound than the margin "
                  "their path was planned with (the path kept it; the tracking error did not):", ""]
        swept_margin = "margin" in keys  # shown in its own column already
        lines += _run_table(inside, keys, (() if swept_margin else ("margin [mm]",)) + ("min clearance [mm]",),
                            lambda r: ([] if swept_margin else [_mm(r.metrics.get("margin"))])
                            + [_mm(r.metrics.get("min_clearance_m"))])
    fell_back = [r for r in records if r.metrics.get("trajectory_fallback") is True]
    if fell_back:
        gens = ", ".join(f"`{g}`" for g in dict.fromkeys(str(r.params.get("trajectory")) for r in fell_back))
        lines += ["## Runs whose generator returned its fallback", "",
                  f"{len(fell_back)} of the {len(records)} runs flew the fallback trajectory of their generator "
                  f"({gens}), not its own (timeopt: the minimum-snap initial guess); they are counted as that "
                  "generator's runs above (`trajectory_fallback` in runs.csv):", ""]
        lines += _run_table(fell_back, keys, ("why",), lambda r: [_fallback_reason(r)])
    bad = [r for r in records if r.status != "success"]
    if bad:
        lines += ["## Runs that did not succeed", ""]
        lines += _run_table(bad, keys, ("status", "message"),
                            lambda r: [r.status, _table_text(str(r.message or ""))])
    return "\n".join(lines)


def _run_table(records: Sequence[RunRecord], keys: Sequence[str], columns: Sequence[str],
               cells: Callable[[RunRecord], list[str]], most: int = 50) -> list[str]:
    """Lines of a table of ``records`` (the first ``most``): run id, the values of ``keys``, the
    repeat, then ``columns`` filled by ``cells``; the number left out is said below it."""
    rows = [[r.run_id] + [_cell(r.params.get(k)) for k in keys] + [str(r.repeat)] + cells(r) for r in records[:most]]
    lines = _table(["run", *(key_label(k) for k in keys), "repeat", *columns], rows)  # with the keys' units
    if len(records) > most:
        lines.append(f"\n... {len(records) - most} more in runs.csv")
    return [*lines, ""]


def _table_text(text: str) -> str:
    """``text`` shortened for a table cell: no line break, at most 160 characters (:func:`_table` escapes it)."""
    return text.replace("\n", " ")[:160]


def _world_grids(records: Sequence[RunRecord], set_keys: set[str]) -> list[str]:
    """For a margin or resolution the spec neither fixes nor sweeps: each world's value as its
    runs flew it (the world file's, else the report's default), e.g. "maze1: margin 0.3 m"."""
    out = []
    for key in ("margin", "resolution"):
        if key in set_keys:
            continue
        per_world: dict[str, list[str]] = {}
        for r in records:
            v = r.metrics.get(key)
            if v is None:
                continue
            text = (f"{v:g} m" if isinstance(v, (int, float)) else
                    f"{v[0]:g} m" if isinstance(v, list) and len(set(v)) == 1 else f"{v} m")
            seen = per_world.setdefault(str(r.params.get("world")), [])
            if text not in seen:
                seen.append(text)
        if per_world:
            out.append(f"{key} " + ", ".join(f"{w} {' / '.join(v)}" for w, v in per_world.items()))
    return out


def _mm(value_m: Any) -> str:
    """A length in metres as millimetres with one decimal; "–" when it is not a number."""
    return f"{1e3 * value_m:.1f}" if isinstance(value_m, (int, float)) and math.isfinite(value_m) else "–"


def _fallback_reason(rec: RunRecord) -> str:
    """The reason a run's generator returned its fallback, from its warnings (for a table cell)."""
    text = next((str(w) for w in rec.metrics.get("warnings") or [] if FALLBACK_WARNING in str(w)), "")
    return _table_text(text.split(": ", 2)[-1])


def check_report_outputs(out_dir: Path) -> None:
    """Refuse, before any run or analysis, a study folder in which the report's files could not be
    written (``summary.md`` a folder, say).

    Args:
        out_dir: the study folder (a missing one passes).
    Raises:
        StudyError: such a file.
    """
    try:
        check_files_replaceable(out_dir, "study report", ("runs.csv", "summary.md"), FIGURE_PATTERNS)
    except OutputError as exc:
        raise StudyError(str(exc)) from None


def write_study_report(out_dir: Path) -> list[Path]:
    """Write ``runs.csv``, ``summary.md`` and the figures into the study folder ``out_dir``; returns
    their paths (runs.csv, summary.md, then the figures). Figures of an earlier report that this
    one does not write (their data no longer varies) are removed.

    Raises:
        StudyError: ``out_dir`` holds no records of its spec.
    """
    out_dir = Path(out_dir)
    if out_dir.is_dir():  # a folder that cannot take the report is said as such, before the records are opened
        try:
            check_output_dir(out_dir, "study report", create=False)
        except OutputError as exc:
            raise StudyError(str(exc)) from None
    records, info = load_records(out_dir)
    check_report_outputs(out_dir)
    csv_path = out_dir / "runs.csv"
    _write_csv(csv_path, [_row(r) for r in records])  # the rows are freed before the analysis
    analysis = analyse(runs_from_records(records))
    figures: list[tuple[Path, str]] = []
    for sf in study_figures(analysis):
        path = out_dir / sf.name
        save_figure(sf.figure, path, dpi=110)
        figures.append((path, sf.caption))
    written = [p for p, _ in figures]
    for pattern in FIGURE_PATTERNS:
        for old in out_dir.glob(pattern):
            if old not in written:
                logger.info("studies: %s: removing %s (not part of this report)", out_dir, old.name)
                old.unlink()
    md = out_dir / "summary.md"
    write_text(md, render_summary(analysis, info, records, figures))
    return [csv_path, md, *written]
