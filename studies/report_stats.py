"""The findings of a study folder, computed: what varied, statistics, paired comparisons, figure data.

``quadopt study report`` computes one :class:`StudyAnalysis` from the records (:func:`analyse`)
and hands it to renderers (:mod:`quadopt.studies.report` for summary.md,
:mod:`quadopt.studies.report_figures` for the figures) that only format it.

What varied is read off the records (:func:`study_design`): a swept key with two or more
values is either *numeric* (margin, accel, time_limit_s, plant.KEY, ...: an axis of the
figures) or *categorical*. The categorical keys other than ``world`` are the *compared*
things (planner, trajectory, controller, ...: one colour each); ``world`` gives one panel
per world, never pooled into a spread. With no other categorical key, the worlds are what
is compared.

Statistics: every metric of :data:`METRICS` the records carry, over the successful runs of
a group, except :attr:`MetricSpec.over_all_runs` ones (min clearance: a collided flight is
exactly the one it has to show) taken over every run that has a value, and the success rate
over all runs.

Comparisons (:func:`compare`): runs of two categories of a compared key that share every
other parameter (world, the other compared keys, the swept values) and the repeat index
form a pair. Where both categories reproduce one value over a block's repeats (a
deterministic metric such as flight time), the block gives one pair, not one per repeat.
The categories are ranked by their mean over the pairs every category has; the first is
tested against each other one with the Wilcoxon signed-rank test (two-sided;
:func:`signed_rank_test`), the p-values Holm-corrected for those k - 1 tests. The effect
size is the matched-pairs rank-biserial correlation, oriented so that +1 means the first is
better in every pair, and the median paired difference.

Trends (:func:`trends`): for each swept numeric key, each category and each
:attr:`MetricSpec.trend` metric, the runs are averaged into cells (one block, i.e. one world and
one value of every other swept key, at one value of the key), each block is centred on its mean
(the difference between worlds is not read as scatter), and Spearman's rank correlation
between the key's value and the centred cells is tested by permuting the values within each
block (the repeats of a cell are not counted as independent evidence); the p-values
Holm-corrected over the categories of each key and metric (the comparisons, too, are corrected
within a metric). A significant correlation whose block-adjusted means change by more than the
metric's tolerance rises or falls.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections import Counter
from collections.abc import Hashable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from enum import Enum
from itertools import product
from typing import Any

import numpy as np
from scipy import stats as sps

from quadopt.errors import StudyError
from quadopt.studies.records import flat_metrics

__all__ = ["Better", "MetricSpec", "METRICS", "METRIC_BY_KEY", "SUCCESS_RATE", "WORLD_KEY", "SAFETY_KEY",
           "PARETO_METRICS", "MIN_PAIRS",
           "smallest_signed_rank_p", "ALPHA", "Run", "as_flat", "swept_text", "shown_text", "shown_decimals",
           "NOISE_FLOOR", "runs_from_records", "StudyDesign",
           "study_design",
           "Summary", "GroupStats", "group_stats", "Verdict", "PairedTest", "Comparison", "compare",
           "holm", "rank_biserial", "signed_rank_test", "LineSeries", "LinePlot", "HeatmapPanel", "Heatmap",
           "ParetoPoint", "ParetoPlot", "pareto_front", "SafetyCurve", "SafetyPlot", "StripPlot", "StudyAnalysis",
           "analyse", "Direction", "Trend", "trends", "smallest_trend_p", "value_label", "MIN_TREND_CELLS",
           "TREND_PERMUTATIONS",
           "MAX_HELD_LINES", "limits_with_floor", "decimals_for", "format_number", "format_mean_spread"]


# ------------------------------------------------------------------------------------------ metrics


class Better(Enum):
    """Which way a metric improves."""

    LOWER = "lower"
    """Smaller is better (errors, flight time, planning time)."""
    HIGHER = "higher"
    """Larger is better (success rate, clearance)."""
    CLOSER_TO_ZERO = "closer to zero"
    """A signed quantity whose magnitude is the error (mean z error, altitude offset)."""

    def oriented(self, value: np.ndarray) -> np.ndarray:
        """``value`` turned into a lower-is-better quantity (negated, or its magnitude)."""
        if self is Better.HIGHER:
            return -value
        if self is Better.CLOSER_TO_ZERO:
            return np.abs(value)
        return value


@dataclass(frozen=True, slots=True)
class MetricSpec:
    """How the report shows and judges one metric.

    Attributes:
        key: the record's metric key (SI units), or :data:`SUCCESS_RATE`.
        label: what the value is, as a column or axis name says it ("max 3-D position error").
        unit: the unit shown ("mm", "s", "%").
        scale: shown value per SI value (1000 for m -> mm).
        better: which way it improves.
        decimals: decimals shown, in ``unit``; None: four significant digits.
        min_span: smallest range, SI, a colour scale or axis spans (a smaller difference is not
            stretched over the full scale); None: the data's range.
        over_all_runs: statistics over every run with a value, not only the successful ones.
        safety: a safety metric (its worst case, the lowest value, is shown too).
        lines: shown in the line plots against the swept numeric keys.
        heatmap: shown in heatmaps over two swept numeric keys.
        relevant_to: compared keys the metric is about (planning time: planner); compared and
            shown in the figures only for them. Empty: always.
        tolerance: differences up to this, SI, count as ties on the Pareto front (a point
            slower by 0.01 s is not kept for being 0.2 mm more accurate); None: exact.
        log_scale: drawn on a logarithmic axis when its values span more than a decade.
        trend: its trend against each swept numeric key is tested and tabled (:func:`trends`).
        absent: why a category may have no value of it, as the report says so.
    """

    key: str
    label: str
    unit: str
    scale: float
    better: Better
    decimals: int | None = 1
    min_span: float | None = None
    over_all_runs: bool = False
    safety: bool = False
    lines: bool = False
    heatmap: bool = False
    relevant_to: tuple[str, ...] = ()
    tolerance: float | None = None
    log_scale: bool = False
    trend: bool = False
    absent: str = "no run that counts has a value"

    def relevant(self, keys: Iterable[str]) -> bool:
        """Whether the metric is about one of the compared ``keys`` (see :attr:`relevant_to`)."""
        return not self.relevant_to or bool(set(self.relevant_to) & set(keys))

    @property
    def column(self) -> str:
        """``label [unit]``."""
        return f"{self.label} [{self.unit}]"

    def shown(self, value_si: float) -> float:
        """``value_si`` in the shown unit."""
        return value_si * self.scale


SUCCESS_RATE = "success_rate"
WORLD_KEY = "world"
#: The swept key the safety panel puts on its x axis.
SAFETY_KEY = "margin"
#: The Pareto scatter: (x, y), both lower-is-better.
PARETO_METRICS = ("flight_time_s", "max_position_error_m")
#: Fewest non-zero paired differences the Wilcoxon test is run on (with 5, its smallest
#: two-sided p-value is 0.0625).
MIN_PAIRS = 6
#: Significance level of the comparisons (after the Holm correction).
ALPHA = 0.05

_ERR = dict(unit="mm", scale=1e3, decimals=1, min_span=0.01, tolerance=0.001)
#: Every metric the report knows, in the order it shows them; the one table of directions.
METRICS: tuple[MetricSpec, ...] = (
    MetricSpec(SUCCESS_RATE, "success rate", "%", 100.0, Better.HIGHER, decimals=0, min_span=0.2, trend=True),
    MetricSpec("max_position_error_m", "max 3-D position error", better=Better.LOWER, lines=True, heatmap=True,
               trend=True, **_ERR),
    MetricSpec("position_rmse_m", "3-D position RMSE", better=Better.LOWER, lines=True, heatmap=True, **_ERR),
    MetricSpec("max_horizontal_error_m", "max x/y position error", better=Better.LOWER, trend=True, **_ERR),
    MetricSpec("max_vertical_error_m", "max z position error", better=Better.LOWER, **_ERR),
    MetricSpec("mean_z_error_m", "mean z error", better=Better.CLOSER_TO_ZERO, lines=True, trend=True, **_ERR),
    MetricSpec("min_clearance_m", "min clearance", better=Better.HIGHER, over_all_runs=True, safety=True,
               lines=True, trend=True, **_ERR),
    MetricSpec("flight_time_s", "flight time", "s", 1.0, Better.LOWER, decimals=2, min_span=0.1, lines=True,
               tolerance=0.05, trend=True),
    MetricSpec("path_length_m", "path length", "m", 1.0, Better.LOWER, decimals=2, min_span=0.1, lines=True,
               relevant_to=("planner",)),
    MetricSpec("planning_time_s", "planning time", "ms", 1e3, Better.LOWER, decimals=None, lines=True,
               relevant_to=("planner",), log_scale=True),
    MetricSpec("controller_solve_time_median_s", "median controller solve time", "ms", 1e3, Better.LOWER,
               decimals=None, lines=True, relevant_to=("controller",), log_scale=True,
               absent="a compiled controller is not timed: its step runs inside the flight kernel"),
)
METRIC_BY_KEY: dict[str, MetricSpec] = {m.key: m for m in METRICS}


# ------------------------------------------------------------------------------------------ runs


@dataclass(frozen=True, slots=True)
class Run:
    """One run as the report reads it.

    Attributes:
        run_id: the run's id.
        repeat: repeat index.
        status: the run's status (``success`` or a failure).
        params: the swept point, key -> value (lists as JSON text, so every value is hashable).
        metrics: every numeric metric, flattened (``mae_m.x``), SI units, NaN when not defined.
    """

    run_id: str
    repeat: int
    status: str
    params: Mapping[str, Hashable]
    metrics: Mapping[str, float]

    @property
    def success(self) -> bool:
        """Whether the run succeeded."""
        return self.status == "success"

    def value(self, metric: MetricSpec) -> float:
        """The run's value of ``metric`` (SI): 1 or 0 for the success rate; NaN where the run has none
        or (unless ``metric.over_all_runs``) did not succeed."""
        ok = self.status == "success"
        if metric.key == SUCCESS_RATE:
            return 1.0 if ok else 0.0
        if not (ok or metric.over_all_runs):
            return math.nan
        return self.metrics.get(metric.key, math.nan)


def _number(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v)


def as_flat(metrics: Mapping[str, Any]) -> Mapping[str, Any]:
    """``metrics`` itself when it is flat already (records read ``light``,
    :meth:`~quadopt.studies.records.RecordStore.records`), else :func:`flat_metrics` of it; read only."""
    return metrics if not any(isinstance(v, dict) for v in metrics.values()) else flat_metrics(metrics)


def _numbers(flat: Mapping[str, Any]) -> dict[str, float]:
    """The numbers of a :func:`flat_metrics` mapping as floats, None as NaN (a bool, a string or a
    list is not a number)."""
    return {k: math.nan if v is None else float(v) for k, v in flat.items()
            if v is None or (isinstance(v, (int, float)) and not isinstance(v, bool))}


def _hashable(v: Any) -> Hashable:
    return json.dumps(v, sort_keys=True) if isinstance(v, (list, dict)) else v


def runs_from_records(records: Iterable[Any]) -> tuple[Run, ...]:
    """:class:`Run` of each record (a :class:`~quadopt.studies.records.RunRecord` or anything with its
    ``run_id``, ``repeat``, ``status``, ``params`` and ``metrics``), in the order given."""
    out = []
    for r in records:
        out.append(Run(run_id=str(r.run_id), repeat=int(r.repeat), status=str(r.status),
                       params={k: _hashable(v) for k, v in dict(r.params).items()},
                       metrics=_numbers(as_flat(r.metrics or {}))))
    return tuple(out)


# ------------------------------------------------------------------------------------------ design


@dataclass(frozen=True, slots=True)
class StudyDesign:
    """What varied between the runs of a study.

    Attributes:
        compared_keys: categorical swept keys whose values are compared (planner, trajectory,
            controller, ...; ``world`` when nothing else is), in the records' order.
        panel_key: ``world`` when the worlds vary and are not compared (one panel each), else None.
        numeric_keys: swept numeric keys with two or more values (the figures' axes).
        values: each swept key's values: categorical in order of appearance, numeric ascending.
        fixed: the parameters with one value, key -> value.
        categories: the compared things, one label each (values of the compared keys, joined by
            " / " when several are compared, a yes/no value as ``key=value``; "all runs" when
            nothing is).
        panels: the panel values (worlds), or (None,) for one panel.
    """

    compared_keys: tuple[str, ...]
    panel_key: str | None
    numeric_keys: tuple[str, ...]
    values: Mapping[str, tuple]
    fixed: Mapping[str, Hashable]
    categories: tuple[str, ...]
    panels: tuple[str | None, ...]
    _labels: dict[int, tuple[Run, str]] = field(default_factory=dict, init=False, repr=False, compare=False)

    def category(self, run: Run) -> str:
        """The label of ``run``'s compared thing."""
        if not self.compared_keys:
            return "all runs"
        hit = self._labels.get(id(run))  # the run is kept with its label, so its id is not reused
        if hit is None or hit[0] is not run:
            hit = self._labels[id(run)] = (run, _category(run, self.compared_keys))
        return hit[1]

    def panel(self, run: Run) -> str | None:
        """``run``'s panel (its world), or None for one panel."""
        return None if self.panel_key is None else str(run.params.get(self.panel_key))

    def point(self, run: Run) -> tuple[float, ...]:
        """``run``'s values of :attr:`numeric_keys`."""
        return tuple(float(run.params[k]) for k in self.numeric_keys)


def swept_text(value: float) -> str:
    """A swept numeric value as text: up to 15 significant digits, so that two values a study
    sweeps are never printed alike (``:g`` would print 0.2 and 0.2000000001 both as 0.2)."""
    return format(float(value), ".15g")


def value_label(key: str, value: Any) -> str:
    """How a compared value is named: itself, or, for a yes/no value, with its key
    (``feedforward=True``), which "True" alone would not say."""
    if isinstance(value, bool) or str(value) in ("True", "False"):
        return f"{key.rsplit('.', 1)[-1]}={value}"
    return str(value)


def _category(run: Run, keys: Sequence[str]) -> str:
    """The compared values of ``run`` (:func:`value_label`) joined by " / "."""
    return " / ".join(value_label(k, run.params.get(k)) for k in keys)


def study_design(runs: Sequence[Run]) -> StudyDesign:
    """Read off ``runs`` which parameters varied and how (see :class:`StudyDesign`).

    Raises:
        StudyError: ``runs`` is empty.
    """
    if not runs:
        raise StudyError("report: no runs to analyse")
    keys: list[str] = []
    for r in runs:
        keys.extend(k for k in r.params if k not in keys)
    values: dict[str, tuple] = {}
    fixed: dict[str, Hashable] = {}
    numeric: list[str] = []
    categorical: list[str] = []
    for k in keys:
        vals = [r.params.get(k) for r in runs]
        distinct = list(dict.fromkeys(vals))
        if len(distinct) < 2:
            fixed[k] = distinct[0]
            continue
        if all(_number(v) is not None for v in distinct):
            values[k] = tuple(sorted(float(v) for v in distinct))
            numeric.append(k)
        else:
            values[k] = tuple(str(v) for v in distinct)
            categorical.append(k)
    compared = [k for k in categorical if k != WORLD_KEY]
    panel_key = WORLD_KEY if WORLD_KEY in categorical and compared else None
    if not compared and WORLD_KEY in categorical:
        compared = [WORLD_KEY]
    if compared:
        categories = tuple(dict.fromkeys(_category(r, compared) for r in runs))
    else:
        categories = ("all runs",)
    panels = values[panel_key] if panel_key else (None,)
    return StudyDesign(compared_keys=tuple(compared), panel_key=panel_key, numeric_keys=tuple(numeric),
                       values=values, fixed=fixed, categories=categories, panels=tuple(panels))


# ------------------------------------------------------------------------------------------ statistics


@dataclass(frozen=True, slots=True)
class Summary:
    """Statistics of one metric over a group's values (SI units; NaN when ``n`` is 0).

    Attributes:
        n: finite values.
        mean: their mean.
        sd: sample standard deviation (ddof 1; NaN for one value).
        min: smallest.
        max: largest.
        median: median.
    """

    n: int
    mean: float
    sd: float
    min: float
    max: float
    median: float

    @classmethod
    def of(cls, values: Iterable[float]) -> Summary:
        """The statistics of the finite ones of ``values``."""
        v = np.fromiter(values, dtype=float)
        v = v[np.isfinite(v)]
        if not v.size:
            nan = math.nan
            return cls(0, nan, nan, nan, nan, nan)
        return cls(int(v.size), float(v.mean()), float(v.std(ddof=1)) if v.size > 1 else math.nan, float(v.min()),
                   float(v.max()), float(np.median(v)))


@dataclass(frozen=True, slots=True)
class GroupStats:
    """Statistics of a group of runs (a parameter point, or a category pooled over worlds).

    Attributes:
        label: the category (or the compared key's value) of the group.
        panel: the world, or None when pooled over worlds.
        point: the swept numeric values, (key, value) pairs; empty when pooled over them.
        n_runs: runs in the group.
        n_success: successful runs.
        metrics: metric key -> statistics (see the module docstring for which runs count).
        statuses: count of each status.
    """

    label: str
    panel: str | None
    point: tuple[tuple[str, float], ...]
    n_runs: int
    n_success: int
    metrics: Mapping[str, Summary]
    statuses: Mapping[str, int]

    @property
    def success_rate(self) -> float:
        """Fraction of successful runs."""
        return self.n_success / self.n_runs if self.n_runs else math.nan


def group_stats(runs: Sequence[Run], metrics: Sequence[MetricSpec], label: str, panel: str | None = None,
                point: tuple[tuple[str, float], ...] = ()) -> GroupStats:
    """:class:`GroupStats` of ``runs`` over ``metrics``, named ``label``, ``panel`` and ``point``."""
    return GroupStats(label=label, panel=panel, point=point, n_runs=len(runs),
                      n_success=sum(r.success for r in runs),
                      metrics={m.key: Summary.of(r.value(m) for r in runs) for m in metrics},
                      statuses=dict(Counter(r.status for r in runs)))


def _present(runs: Sequence[Run]) -> tuple[MetricSpec, ...]:
    """The metrics of :data:`METRICS` some run has a finite value of (the success rate always)."""
    out = []
    for m in METRICS:
        if m.key == SUCCESS_RATE or any(math.isfinite(r.metrics.get(m.key, math.nan)) for r in runs):
            out.append(m)
    return tuple(out)


# ------------------------------------------------------------------------------------------ comparisons


class Verdict(Enum):
    """What a comparison found."""

    WINNER = "winner"
    """The first-ranked category is significantly better than every other one."""
    NO_SIGNIFICANT_DIFFERENCE = "no significant difference"
    """A test ran, and the first-ranked is not significantly better than at least one other."""
    TOO_FEW_PAIRS = "too few pairs"
    """Fewer than :data:`MIN_PAIRS` non-zero paired differences against some category: no test."""
    NO_DIFFERENCE = "no difference"
    """Every paired difference is zero: the categories give the same values."""
    BELOW_TOLERANCE = "below tolerance"
    """Significant by rank, but the mean non-zero paired difference is not above the metric's
    tolerance (too small to matter, or even against the first-ranked): no winner is claimed."""
    OPPOSED = "ranks oppose the mean"
    """The rank test is significant the other way: the other category is better in most pairs,
    though the first-ranked has the better mean (a few large differences in its favour): no
    winner is claimed."""
    UNTESTABLE = "not testable"
    """A test ran, but no outcome of these pairs could be significant: the smallest p-value their
    number allows (:func:`smallest_signed_rank_p`), Holm-corrected over the comparison's tests
    (:attr:`PairedTest.smallest_p`), is not below alpha. Neither a winner nor the absence of a
    difference is claimed."""


@dataclass(frozen=True, slots=True)
class PairedTest:
    """The first-ranked category against one other, over their pairs.

    Attributes:
        best: the first-ranked category.
        other: the category it is tested against.
        n_pairs: pairs (a block whose repeats reproduce one value counts once, and a swept key that
            changes no pair is not counted: see :func:`_pairs`).
        n_better: pairs where ``best`` is better.
        n_worse: pairs where ``other`` is better.
        statistic: Wilcoxon's W (the smaller signed-rank sum); NaN when not tested.
        p_value: two-sided p-value; NaN when not tested.
        p_adjusted: Holm-adjusted p-value over the comparison's tests; NaN when not tested.
        rank_biserial: matched-pairs rank-biserial correlation, +1: ``best`` better in every pair.
        median_difference: median paired difference by which ``best`` is better, SI (positive:
            ``best`` better; for :attr:`Better.CLOSER_TO_ZERO`, of the magnitudes).
        mean_difference: the mean of the non-zero paired differences (the ones the test ranks),
            SI, positive when ``best`` is better: what the tolerance is judged on (a difference
            confined to some conditions is not "too small to matter" because the median pair, or
            the conditions where the two agree, show none).
        mean_best: ``best``'s mean over the pairs, SI.
        mean_other: ``other``'s mean over the pairs, SI.
        smallest_p: the smallest Holm-adjusted p-value these pairs could reach, whatever the signs
            of their differences (NaN: not tested); UNTESTABLE when not below alpha.
        n_better_beyond: of :attr:`n_better`, the pairs better by more than the metric's tolerance
            (None: not counted).
        n_worse_beyond: of :attr:`n_worse`, the pairs worse by more than the metric's tolerance
            (None: not counted).
        verdict: WINNER (``best`` significantly better, by more than the metric's tolerance),
            BELOW_TOLERANCE, OPPOSED, NO_SIGNIFICANT_DIFFERENCE, UNTESTABLE, TOO_FEW_PAIRS or
            NO_DIFFERENCE.
    """

    best: str
    other: str
    n_pairs: int
    n_better: int
    n_worse: int
    statistic: float
    p_value: float
    p_adjusted: float
    rank_biserial: float
    median_difference: float
    mean_difference: float
    mean_best: float
    mean_other: float
    verdict: Verdict
    smallest_p: float = math.nan
    n_better_beyond: int | None = None
    n_worse_beyond: int | None = None

    @property
    def n_nonzero(self) -> int:
        """Pairs with a non-zero difference."""
        return self.n_better + self.n_worse

    @property
    def significant(self) -> bool:
        """Whether ``best`` is significantly better than ``other``."""
        return self.verdict is Verdict.WINNER


@dataclass(frozen=True, slots=True)
class Comparison:
    """Which value of a compared key is best on one metric.

    Attributes:
        key: the compared key (planner, trajectory, controller, world).
        metric: the metric key.
        better: which way it improves.
        ranking: the categories, best first (by their mean over the pairs every category has;
            over each one's own runs where no pair has every category).
        means: each ranked category's mean over those pairs (or runs), SI; for
            :attr:`Better.CLOSER_TO_ZERO`, the mean magnitude (signed values of opposite signs
            would cancel and rank an error that swings both ways as none).
        ranked_on: "common pairs" or "own runs": what :attr:`ranking` is based on.
        tests: the first against each other, in :attr:`ranking` order.
        verdict: WINNER when every test is; otherwise the runner-up test's verdict, or
            NO_SIGNIFICANT_DIFFERENCE when that one is a win but another test is not.
        missing: categories with no value of the metric (not ranked).
        alpha: significance level.
    """

    key: str
    metric: str
    better: Better
    ranking: tuple[str, ...]
    means: tuple[float, ...]
    ranked_on: str
    tests: tuple[PairedTest, ...]
    verdict: Verdict
    missing: tuple[str, ...] = ()
    alpha: float = ALPHA

    @property
    def winner(self) -> str | None:
        """The winning category, or None when there is no significant winner."""
        return self.ranking[0] if self.verdict is Verdict.WINNER else None

    @property
    def best(self) -> str | None:
        """The first-ranked category."""
        return self.ranking[0] if self.ranking else None

    @property
    def runner_up(self) -> str | None:
        """The second-ranked category."""
        return self.ranking[1] if len(self.ranking) > 1 else None

    @property
    def headline(self) -> PairedTest | None:
        """The test of the first against the runner-up."""
        return self.tests[0] if self.tests else None

    @property
    def n_pairs(self) -> int:
        """Pairs of the first and the runner-up."""
        return self.tests[0].n_pairs if self.tests else 0

    @property
    def statistic(self) -> float:
        """Wilcoxon's W of the first against the runner-up."""
        return self.tests[0].statistic if self.tests else math.nan

    @property
    def p_value(self) -> float:
        """Holm-adjusted p-value of the first against the runner-up."""
        return self.tests[0].p_adjusted if self.tests else math.nan

    @property
    def effect_size(self) -> float:
        """Rank-biserial correlation of the first against the runner-up."""
        return self.tests[0].rank_biserial if self.tests else math.nan


def holm(p_values: Sequence[float]) -> tuple[float, ...]:
    """Holm-adjusted ``p_values`` (step-down, monotone, at most 1); NaN entries stay NaN, not counted."""
    p = np.asarray(p_values, dtype=float)
    out = np.full(p.shape, np.nan)
    idx = [i for i in np.argsort(p, kind="stable") if np.isfinite(p[i])]
    m = len(idx)
    running = 0.0
    for rank, i in enumerate(idx):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return tuple(float(x) for x in out)


def rank_biserial(d: np.ndarray) -> float:
    """Matched-pairs rank-biserial correlation of the paired differences ``d`` (zeros dropped):
    (sum of the ranks of |d| where d > 0 minus where d < 0) / (sum of all ranks); NaN without
    non-zero differences."""
    d = np.asarray(d, dtype=float)
    d = d[d != 0]
    if not d.size:
        return math.nan
    ranks = sps.rankdata(np.abs(d))
    return float((ranks[d > 0].sum() - ranks[d < 0].sum()) / ranks.sum())


def signed_rank_test(d: np.ndarray) -> tuple[float, float]:
    """Wilcoxon's signed-rank test of the non-zero paired differences ``d``: (W, two-sided p).

    W is the smaller of the positive and the negative rank sums, as :func:`scipy.stats.wilcoxon`
    gives it. Without ties, and with more than 50 differences, the p-value is scipy's (exact,
    resp. normal with the tie correction). With tied magnitudes and at most 50 differences it is
    the exact conditional p-value: the rank sum's distribution over all 2^n sign assignments of
    the mid-ranks, counted by dynamic programming (for n <= 13 this is what scipy's permutation
    test enumerates, without its cost of a second per call).
    """
    d = np.asarray(d, dtype=float)
    ranks = sps.rankdata(np.abs(d))
    t_plus, t_minus = float(ranks[d > 0].sum()), float(ranks[d < 0].sum())
    ties = len(np.unique(ranks)) < len(ranks)
    if not ties or d.size > 50:
        res = sps.wilcoxon(d, method="exact" if not ties and d.size <= 50 else "asymptotic")
        return float(res.statistic), float(res.pvalue)
    doubled = np.rint(2 * ranks).astype(int)  # mid-ranks are multiples of 1/2
    counts = np.zeros(int(doubled.sum()) + 1)
    counts[0] = 1.0
    for r in doubled:
        shifted = np.zeros_like(counts)
        shifted[r:] = counts[:-r]
        counts = counts + shifted
    centre = doubled.sum() / 2
    k = np.arange(counts.size)
    extreme = np.abs(k - centre) >= abs(2 * t_plus - centre) - 1e-9
    return min(t_plus, t_minus), float(min(1.0, counts[extreme].sum() / counts.sum()))


def smallest_signed_rank_p(n: int) -> float:
    """The smallest two-sided p-value Wilcoxon's signed-rank test gives ``n`` non-zero differences:
    2 / 2^n, every difference of one sign (ties in the magnitudes only raise it)."""
    return min(1.0, 2.0 ** (1 - n)) if n > 0 else 1.0


def _holm_floors(tests: Sequence[PairedTest]) -> list[float]:
    """The smallest Holm-adjusted p-value each of ``tests`` could reach, whatever its differences'
    signs (NaN where not tested): the Holm adjustment of each test's own smallest p
    (:func:`smallest_signed_rank_p`), since an adjusted p never falls when a raw p rises."""
    floors = [smallest_signed_rank_p(t.n_nonzero) if math.isfinite(t.p_value) else math.nan for t in tests]
    return list(holm(floors))


def _same(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Elementwise: ``a`` and ``b`` are equal up to rounding (relative 1e-9)."""
    return np.abs(a - b) <= 1e-9 * np.maximum(np.abs(a), np.abs(b))


def _pairs(a: Mapping[tuple, float], b: Mapping[tuple, float],
           collapse_inert: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Paired values of ``a`` and ``b`` (pair key: (block, repeat), a block being the other
    parameters as (key, value) items).

    With ``collapse_inert``, a swept key that leaves every pair exactly as it is (the plant's mass
    for the flight time, a value set by the trajectory alone) is dropped, repeatedly until none
    is left to drop, so that each comparison counts once and not once per value of that key; and
    a block whose repeats reproduce one value in both gives one pair. Both are off for a yes/no
    metric (success), whose equal outcomes are separate trials. Equality is exact: values of one
    computation repeat bit for bit, and values that differ at all are separate outcomes.
    """
    by_block: dict[tuple, dict[Any, tuple[float, float]]] = {}
    for k in a.keys() & b.keys():
        by_block.setdefault(k[0], {})[k[1]] = (a[k], b[k])
    blocks: dict[tuple, Mapping[Any, tuple[float, float]]] = dict(by_block)
    changed = collapse_inert
    while changed:  # dropping one key can leave another unchanging: to a fixed point
        changed = False
        for name in sorted({item[0] for block in blocks for item in block}):
            merged = _drop_inert(blocks, name)
            if merged is not None:
                blocks, changed = merged, True
    xa, xb = [], []
    for block in sorted(blocks, key=repr):
        vals = np.asarray([blocks[block][rep] for rep in sorted(blocks[block])])
        if collapse_inert and len(vals) > 1 and _same(vals[:, 0], vals[0, 0]).all() \
                and _same(vals[:, 1], vals[0, 1]).all():
            vals = vals[:1]
        xa.extend(vals[:, 0])
        xb.extend(vals[:, 1])
    return np.asarray(xa, dtype=float), np.asarray(xb, dtype=float)


def _drop_inert(blocks: Mapping[tuple, Mapping[Any, tuple[float, float]]], name: str
                ) -> dict[tuple, Mapping[Any, tuple[float, float]]] | None:
    """``blocks`` (block -> repeat -> pair of values) with the parameter ``name`` dropped from
    every block, when that merges some repeat of two blocks and every merged repeat holds one
    pair of values; None when it merges nothing or changes some pair."""
    reduced: dict[tuple, list[tuple]] = {}
    for block in blocks:
        reduced.setdefault(tuple(x for x in block if x[0] != name), []).append(block)
    out: dict[tuple, Mapping[Any, tuple[float, float]]] = {}
    merges = False
    for key, members in reduced.items():
        if len(members) == 1:
            out[key] = blocks[members[0]]
            continue
        mine: dict[Any, tuple[float, float]] = {}
        for block in members:
            for rep, v in blocks[block].items():
                seen = mine.setdefault(rep, v)
                if seen is not v:
                    if seen != v:
                        return None
                    merges = True
        out[key] = mine
    return out if merges else None


def _paired_test(best: str, other: str, a: Mapping[tuple, float], b: Mapping[tuple, float],
                 better: Better, collapse_inert: bool = True, tolerance: float = 0.0) -> PairedTest:
    va, vb = _pairs(a, b, collapse_inert)
    oa, ob = better.oriented(va), better.oriented(vb)
    d = ob - oa  # > 0: best better
    d[_same(oa, ob)] = 0.0
    nz = d[d != 0]
    n_better, n_worse = int((d > 0).sum()), int((d < 0).sum())
    stat = p = math.nan
    if not d.size:
        verdict = Verdict.TOO_FEW_PAIRS
    elif not nz.size:
        verdict = Verdict.NO_DIFFERENCE
    elif nz.size < MIN_PAIRS:
        verdict = Verdict.TOO_FEW_PAIRS
    else:
        stat, p = signed_rank_test(nz)
        verdict = Verdict.NO_SIGNIFICANT_DIFFERENCE  # settled after the Holm correction
    return PairedTest(best=best, other=other, n_pairs=int(d.size), n_better=n_better, n_worse=n_worse,
                      statistic=stat, p_value=p, p_adjusted=math.nan, rank_biserial=rank_biserial(d),
                      median_difference=float(np.median(d)) if d.size else math.nan,
                      mean_difference=float(np.mean(nz)) if nz.size else 0.0 if d.size else math.nan,
                      mean_best=float(va.mean()) if va.size else math.nan,
                      mean_other=float(vb.mean()) if vb.size else math.nan, verdict=verdict,
                      n_better_beyond=int((d > tolerance).sum()), n_worse_beyond=int((d < -tolerance).sum()))


def compare(runs: Sequence[Run], key: str, metric: MetricSpec, alpha: float = ALPHA) -> Comparison:
    """Compare the values of ``key`` on ``metric`` over ``runs`` (see the module docstring).

    Args:
        runs: the study's runs.
        key: the compared key (a categorical parameter).
        metric: the metric.
        alpha: significance level, after the Holm correction.
    """
    return _compare(runs, _paired_keys(runs, key), key, metric, alpha)


def _paired_keys(runs: Sequence[Run], key: str) -> list[tuple[str, tuple]]:
    """Each run's value of ``key`` (:func:`value_label`) and pair key (block, repeat), the block
    being its other parameters as sorted (key, repr(value)) items: the same for every metric."""
    return [(value_label(key, r.params.get(key)),
             (tuple(sorted((k, repr(x)) for k, x in r.params.items() if k != key)), r.repeat)) for r in runs]


def _compare(runs: Sequence[Run], keyed: Sequence[tuple[str, tuple]], key: str, metric: MetricSpec,
             alpha: float) -> Comparison:
    """:func:`compare` with each run's category and pair key given (:func:`_paired_keys`)."""
    cats = list(dict.fromkeys(c for c, _ in keyed))
    values: dict[str, dict[tuple, float]] = {c: {} for c in cats}
    for r, (cat, pair) in zip(runs, keyed):
        v = r.value(metric)
        if math.isfinite(v):
            values[cat][pair] = v
    have = [c for c in cats if values[c]]
    missing = tuple(c for c in cats if not values[c])
    common = set.intersection(*(set(values[c]) for c in have)) if have else set()

    size = abs if metric.better is Better.CLOSER_TO_ZERO else float  # a signed error: magnitudes cannot cancel

    def mean_of(c: str) -> float:  # in the runs' order, so that it repeats to the last bit
        return float(np.mean([size(v) for k, v in values[c].items() if not common or k in common]))

    means = {c: mean_of(c) for c in have}
    order = sorted(have, key=lambda c: (float(metric.better.oriented(np.asarray(means[c]))), have.index(c)))
    tests = [_paired_test(order[0], c, values[order[0]], values[c], metric.better, metric.key != SUCCESS_RATE,
                          metric.tolerance or 0.0)
             for c in order[1:]]
    adjusted = holm([t.p_value for t in tests])
    settled = []
    for t, pa, floor in zip(tests, adjusted, _holm_floors(tests)):
        verdict = t.verdict
        if floor >= alpha:  # False for NaN (not tested)
            verdict = Verdict.UNTESTABLE
        elif math.isfinite(pa):
            if pa < alpha and t.rank_biserial < 0:
                verdict = Verdict.OPPOSED
            else:
                verdict = Verdict.WINNER if pa < alpha and t.rank_biserial > 0 else Verdict.NO_SIGNIFICANT_DIFFERENCE
            if verdict is Verdict.WINNER and metric.tolerance is not None \
                    and not t.mean_difference > metric.tolerance:
                verdict = Verdict.BELOW_TOLERANCE
        settled.append(PairedTest(**{**{f: getattr(t, f) for f in PairedTest.__dataclass_fields__},
                                     "p_adjusted": pa, "smallest_p": floor, "verdict": verdict}))
    if not settled:
        verdict = Verdict.TOO_FEW_PAIRS
    elif all(t.verdict is Verdict.WINNER for t in settled):
        verdict = Verdict.WINNER
    elif settled[0].verdict is Verdict.WINNER:
        verdict = Verdict.NO_SIGNIFICANT_DIFFERENCE
    else:
        verdict = settled[0].verdict
    return Comparison(key=key, metric=metric.key, better=metric.better, ranking=tuple(order),
                      means=tuple(means[c] for c in order), ranked_on="common pairs" if common else "own runs",
                      tests=tuple(settled), verdict=verdict, missing=missing, alpha=alpha)


# ------------------------------------------------------------------------------------------ figure data


@dataclass(frozen=True, slots=True)
class LineSeries:
    """One line of a line plot: a category in a panel, against the plot's swept key.

    Attributes:
        category: the compared thing.
        panel: the world (None: one panel).
        held: the other swept numeric keys' values along this line, (key, value) pairs (empty
            when there are none or they are pooled).
        x: the swept key's values, ascending.
        stats: the metric's statistics over the repeats at each x.
        empty: the values at which the category has runs but none with a value (every run
            failed there, say): marked in the figure, not dropped silently.
        incomplete: the values of :attr:`x` at which some of the category's runs failed (the
            statistics are over the others): marked in the figure.
    """

    category: str
    panel: str | None
    held: tuple[tuple[str, float], ...]
    x: tuple[float, ...]
    stats: tuple[Summary, ...]
    empty: tuple[float, ...] = ()
    incomplete: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class LinePlot:
    """Metrics against one swept numeric key: a row per metric, a panel per world, a line per category.

    Attributes:
        x_key: the swept key on the x axis.
        metrics: metric keys, one row each.
        series: metric key -> its lines.
        held_keys: the other swept numeric keys, one line per combination of their values.
        pooled_keys: other swept numeric keys pooled into each point (too many combinations to
            draw a line each); their spread is then part of the point's spread.
    """

    x_key: str
    metrics: tuple[str, ...]
    series: Mapping[str, tuple[LineSeries, ...]]
    held_keys: tuple[str, ...]
    pooled_keys: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class HeatmapPanel:
    """One category in one world over two swept keys.

    Attributes:
        category: the compared thing.
        panel: the world (None: one panel).
        mean: mean of the metric per cell, SI, shape=(len(y_values), len(x_values)); NaN where no run.
        n: values per cell, shape=(len(y_values), len(x_values)).
        n_runs: runs per cell, same shape.
        n_success: successful runs per cell, same shape (below :attr:`n_runs`: the cell's
            mean is over the runs that succeeded, and the figure says how many).
    """

    category: str
    panel: str | None
    mean: np.ndarray
    n: np.ndarray
    n_runs: np.ndarray
    n_success: np.ndarray


@dataclass(frozen=True, slots=True)
class Heatmap:
    """A metric over two swept numeric keys, a panel per category and world, one colour scale.

    Attributes:
        metric: metric key.
        y_key: swept key on the rows.
        x_key: swept key on the columns.
        y_values: its values, ascending.
        x_values: its values, ascending.
        panels: one per category and world.
        limits: the colour scale's (low, high), SI: the data's range, widened to the metric's
            ``min_span`` around its middle when narrower.
        data_span: the data's range (max - min of the cells), SI.
        pooled_keys: other swept numeric keys averaged into each cell.
    """

    metric: str
    y_key: str
    x_key: str
    y_values: tuple[float, ...]
    x_values: tuple[float, ...]
    panels: tuple[HeatmapPanel, ...]
    limits: tuple[float, float]
    data_span: float
    pooled_keys: tuple[str, ...]

    @property
    def floored(self) -> bool:
        """Whether the colour scale was widened beyond the data's range."""
        return self.limits[1] - self.limits[0] > self.data_span * (1 + 1e-9)


@dataclass(frozen=True, slots=True)
class ParetoPoint:
    """A parameter point's mean flight time and error.

    Attributes:
        category: the compared thing.
        panel: the world (None: one panel).
        point: its swept numeric values, (key, value) pairs.
        x: mean of :data:`PARETO_METRICS`\\[0] (flight time, s).
        y: mean of :data:`PARETO_METRICS`\\[1] (max 3-D error, m).
        on_front: every run of the point succeeded and no other such point of its panel
            dominates it (lower-left is better); a point where some runs failed is never on the
            front (its means are over the runs that did not).
        success_rate: fraction of the point's runs that succeeded.
    """

    category: str
    panel: str | None
    point: tuple[tuple[str, float], ...]
    x: float
    y: float
    on_front: bool
    success_rate: float = 1.0


@dataclass(frozen=True, slots=True)
class ParetoPlot:
    """Flight time against max error, a panel per world, the Pareto front of each panel marked.

    Attributes:
        x_metric: metric key on x.
        y_metric: metric key on y.
        points: every parameter point with both means.
    """

    x_metric: str
    y_metric: str
    points: tuple[ParetoPoint, ...]


@dataclass(frozen=True, slots=True)
class SafetyCurve:
    """Min clearance against the margin for one category in one world.

    Attributes:
        category: the compared thing.
        panel: the world (None: one panel).
        margin: the margins, m, ascending.
        stats: min clearance over every run at that margin (repeats and the other swept keys).
    """

    category: str
    panel: str | None
    margin: tuple[float, ...]
    stats: tuple[Summary, ...]


@dataclass(frozen=True, slots=True)
class SafetyPlot:
    """Min clearance against the margin: the worst case (lowest) per category and world.

    Attributes:
        curves: one per category and world.
        pooled_keys: other swept numeric keys whose runs each margin's statistics cover.
    """

    curves: tuple[SafetyCurve, ...]
    pooled_keys: tuple[str, ...]


@dataclass(frozen=True, slots=True)
class StripPlot:
    """Every run's value per category, a panel per world (the spread within a world).

    Attributes:
        metrics: metric keys, one row each.
        values: (metric, panel, category) -> the runs' values, SI.
    """

    metrics: tuple[str, ...]
    values: Mapping[tuple[str, str | None, str], tuple[float, ...]]


#: Most combinations of the other swept keys drawn as separate lines (one line style each).
MAX_HELD_LINES = 4


def limits_with_floor(lo: float, hi: float, min_span: float | None) -> tuple[float, float]:
    """``(lo, hi)`` widened symmetrically to at least ``min_span`` (None: unchanged)."""
    if not (math.isfinite(lo) and math.isfinite(hi)):
        return lo, hi
    if min_span is not None and hi - lo < min_span:
        mid = 0.5 * (lo + hi)
        return mid - 0.5 * min_span, mid + 0.5 * min_span
    return lo, hi


def pareto_front(x: Sequence[float], y: Sequence[float], tol_x: float = 0.0, tol_y: float = 0.0) -> np.ndarray:
    """Mask of the points not dominated when lower ``x`` and lower ``y`` are better; NaN points are
    never on the front.

    Point b dominates a when it is worse by at most the tolerance in both and better by more than
    it in one (epsilon-dominance: b_x <= a_x + tol_x, b_y <= a_y + tol_y, and b_x < a_x - tol_x
    or b_y < a_y - tol_y). With zero tolerances this is the usual dominance. Domination strictly
    lowers x/tol_x + y/tol_y, so the front is never empty.

    Args:
        x: first objective.
        y: second objective.
        tol_x: differences in ``x`` up to this are ties.
        tol_y: differences in ``y`` up to this are ties.
    """
    x, y = np.asarray(x, dtype=float), np.asarray(y, dtype=float)
    ok = np.isfinite(x) & np.isfinite(y)
    on = ok.copy()
    for i in np.flatnonzero(ok):
        dom = (ok & (x <= x[i] + tol_x) & (y <= y[i] + tol_y)
               & ((x < x[i] - tol_x) | (y < y[i] - tol_y)))
        on[i] = not dom.any()
    return on


def _figure_metrics(design: StudyDesign, present: Sequence[MetricSpec], flag: str) -> tuple[MetricSpec, ...]:
    return tuple(m for m in present if getattr(m, flag) and m.relevant(design.compared_keys))


def _line_plots(runs: Sequence[Run], design: StudyDesign, metrics: Sequence[MetricSpec]) -> tuple[LinePlot, ...]:
    plots = []
    for xk in design.numeric_keys:
        others = [k for k in design.numeric_keys if k != xk]
        combos = list(product(*(design.values[k] for k in others)))
        held = tuple(others) if len(combos) <= MAX_HELD_LINES else ()
        pooled = () if held else tuple(others)
        groups: dict[tuple, list[Run]] = {}
        for r in runs:
            h = tuple((k, float(r.params[k])) for k in held)
            groups.setdefault((design.category(r), design.panel(r), h, float(r.params[xk])), []).append(r)
        series: dict[str, tuple[LineSeries, ...]] = {}
        for m in metrics:
            lines = []
            for cat, panel, h in dict.fromkeys(k[:3] for k in groups):
                xs = [x for x in design.values[xk] if (cat, panel, h, x) in groups]
                st = [Summary.of(r.value(m) for r in groups[(cat, panel, h, x)]) for x in xs]
                keep = [(x, s) for x, s in zip(xs, st) if s.n]
                if keep:
                    lines.append(LineSeries(category=cat, panel=panel, held=h, x=tuple(x for x, _ in keep),
                                            stats=tuple(s for _, s in keep),
                                            empty=tuple(x for x, s in zip(xs, st) if not s.n),
                                            incomplete=tuple(x for x, _ in keep if not all(
                                                r.success for r in groups[(cat, panel, h, x)]))))
            if lines:
                series[m.key] = tuple(lines)
        if series:
            plots.append(LinePlot(x_key=xk, metrics=tuple(m.key for m in metrics if m.key in series),
                                  series=series, held_keys=held, pooled_keys=pooled))
    return tuple(plots)


def _heatmaps(runs: Sequence[Run], design: StudyDesign, metrics: Sequence[MetricSpec]) -> tuple[Heatmap, ...]:
    keys = [k for k in design.numeric_keys if len(design.values[k]) >= 2]
    out = []
    for i, yk in enumerate(keys):
        for xk in keys[i + 1:]:
            yv, xv = design.values[yk], design.values[xk]
            pooled = tuple(k for k in keys if k not in (yk, xk))
            cells: dict[tuple, list[Run]] = {}
            for r in runs:
                cells.setdefault((design.category(r), design.panel(r), float(r.params[yk]), float(r.params[xk])),
                                 []).append(r)
            for m in metrics:
                panels = []
                for cat in design.categories:
                    for panel in design.panels:
                        mean = np.full((len(yv), len(xv)), np.nan)
                        n, n_runs, n_ok = (np.zeros((len(yv), len(xv)), dtype=int) for _ in range(3))
                        for a, y in enumerate(yv):
                            for b, x in enumerate(xv):
                                here = cells.get((cat, panel, y, x), ())
                                s = Summary.of(r.value(m) for r in here)
                                mean[a, b], n[a, b] = s.mean, s.n
                                n_runs[a, b], n_ok[a, b] = len(here), sum(r.success for r in here)
                        if n.any():
                            panels.append(HeatmapPanel(category=cat, panel=panel, mean=mean, n=n, n_runs=n_runs,
                                                       n_success=n_ok))
                if not panels:
                    continue
                z = np.concatenate([p.mean.ravel() for p in panels])
                z = z[np.isfinite(z)]
                lo, hi = float(z.min()), float(z.max())
                out.append(Heatmap(metric=m.key, y_key=yk, x_key=xk, y_values=yv, x_values=xv,
                                   panels=tuple(panels), limits=limits_with_floor(lo, hi, m.min_span),
                                   data_span=hi - lo, pooled_keys=pooled))
    return tuple(out)


def _pareto(points: Sequence[GroupStats]) -> ParetoPlot | None:
    xm, ym = PARETO_METRICS
    pts = [p for p in points if xm in p.metrics and ym in p.metrics and p.metrics[xm].n and p.metrics[ym].n]
    if not pts:
        return None
    tol = METRIC_BY_KEY[xm].tolerance or 0.0
    spans = [np.ptp([p.metrics[xm].mean for p in pts if p.panel == panel])
             for panel in dict.fromkeys(p.panel for p in pts)]
    if max(spans) <= tol:  # one flight time in every panel: no trade-off to draw
        return None
    out = []
    for panel in dict.fromkeys(p.panel for p in pts):
        mine = [p for p in pts if p.panel == panel]
        whole = np.array([p.n_success == p.n_runs for p in mine])
        front = pareto_front([p.metrics[xm].mean if w else math.nan for p, w in zip(mine, whole)],
                             [p.metrics[ym].mean for p in mine],
                             METRIC_BY_KEY[xm].tolerance or 0.0, METRIC_BY_KEY[ym].tolerance or 0.0)
        out.extend(ParetoPoint(category=p.label, panel=panel, point=p.point, x=p.metrics[xm].mean,
                               y=p.metrics[ym].mean, on_front=bool(f), success_rate=p.success_rate)
                   for p, f in zip(mine, front))
    return ParetoPlot(x_metric=xm, y_metric=ym, points=tuple(out))


def _safety(runs: Sequence[Run], design: StudyDesign) -> SafetyPlot | None:
    m = METRIC_BY_KEY["min_clearance_m"]
    if SAFETY_KEY not in design.numeric_keys:
        return None
    curves = []
    for cat in design.categories:
        for panel in design.panels:
            mine = [r for r in runs if design.category(r) == cat and design.panel(r) == panel]
            xs, st = [], []
            for x in design.values[SAFETY_KEY]:
                s = Summary.of(r.value(m) for r in mine if float(r.params[SAFETY_KEY]) == x)
                if s.n:
                    xs.append(x)
                    st.append(s)
            if xs:
                curves.append(SafetyCurve(category=cat, panel=panel, margin=tuple(xs), stats=tuple(st)))
    if not curves:
        return None
    return SafetyPlot(curves=tuple(curves), pooled_keys=tuple(k for k in design.numeric_keys if k != SAFETY_KEY))


def _strips(runs: Sequence[Run], design: StudyDesign, metrics: Sequence[MetricSpec]) -> StripPlot | None:
    if len(design.categories) < 2 or design.numeric_keys:  # the line plots show the categories then
        return None
    values: dict[tuple[str, str | None, str], tuple[float, ...]] = {}
    keys = []
    for m in metrics:
        if m.key == SUCCESS_RATE:
            continue
        for panel in design.panels:
            for cat in design.categories:
                v = tuple(x for x in (r.value(m) for r in runs if design.category(r) == cat
                                      and design.panel(r) == panel) if math.isfinite(x))
                if v:
                    values[(m.key, panel, cat)] = v
                    if m.key not in keys:
                        keys.append(m.key)
    return StripPlot(metrics=tuple(keys), values=values) if values else None


# ------------------------------------------------------------------------------------------ analysis


# ------------------------------------------------------------------------------------------ trends

#: Fewest cells (a block at one swept value, its repeats averaged) a trend is tested on.
MIN_TREND_CELLS = 4
#: Permutations of the trend test (its smallest p-value is 1 / (TREND_PERMUTATIONS + 1)).
TREND_PERMUTATIONS = 9999
#: Permuted ranks held at once (elements), so that a study of many cells stays small in memory.
_TREND_CHUNK_ELEMENTS = 1_000_000


class Direction(Enum):
    """How a metric moves as a swept value grows."""

    RISES = "rises"
    """Significant positive rank correlation, and a change larger than the metric's tolerance."""
    FALLS = "falls"
    """Significant negative rank correlation, and a change larger than the metric's tolerance."""
    BELOW_TOLERANCE = "below tolerance"
    """Significant, but the adjusted means change by no more than the metric's tolerance."""
    NO_SIGNIFICANT_TREND = "no significant trend"
    """Tested, not significant."""
    CONSTANT = "constant"
    """The same value in every cell of a block."""
    ONE_VALUE = "one value"
    """The category was flown at one value of the key only."""
    TOO_FEW_CELLS = "too few cells"
    """Fewer than :data:`MIN_TREND_CELLS` cells with a value: not tested."""
    TOO_FEW_ORDERS = "too few orders"
    """The cells allow so few orders of the values within their blocks that the smallest possible
    p-value is above :data:`ALPHA`: a test could not find anything, so none is run."""


@dataclass(frozen=True, slots=True)
class Trend:
    """One metric of one category against one swept numeric key.

    Attributes:
        key: the swept key.
        metric: the metric key.
        category: the compared thing.
        x: the key's values, ascending.
        means: the metric's mean at each value, adjusted for the blocks (least-squares means of
            the additive fit block + value over the cells: the plain mean when every block has every
            value), SI; NaN where no run has a value.
        n_runs: runs with a value.
        n_cells: cells (one block at one value, its repeats averaged) the test used.
        rho: Spearman's rank correlation of the value and the block-centred cell means (NaN: not tested).
        p_value: two-sided, from :data:`TREND_PERMUTATIONS` permutations of the values within
            each block (seeded, so reproducible), and never below :attr:`smallest_p` (the sampled
            estimate could undershoot what few orders allow).
        p_adjusted: Holm-adjusted over the tested trends of this key and metric (one per category).
        direction: what it says at :data:`ALPHA` and the metric's tolerance.
        n_blocks: blocks with two or more values of the key.
        n_rising: of those, blocks in which the metric rises with the key (Spearman > 0).
        n_falling: blocks in which it falls.
        smallest_p: the smallest p-value the permutation test can give on these cells
            (:func:`smallest_trend_p`), times :attr:`n_corrected`; NaN when not computed.
        n_corrected: 1, or the number of tests of the Holm family when that correction alone
            leaves this trend no chance (its smallest p times that number is above alpha).
        n_grid_cells: the cells of a full grid of this category's blocks and the key's values
            (blocks x values); more than :attr:`n_cells` when some have no value.
        n_filled: cells without a value at a value whose adjusted mean the additive fit gives
            all the same (from the other blocks); 0 when every adjusted mean is a plain mean.
    """

    key: str
    metric: str
    category: str
    x: tuple[float, ...]
    means: tuple[float, ...]
    n_runs: int
    n_cells: int
    rho: float
    p_value: float
    p_adjusted: float
    direction: Direction
    n_blocks: int = 0
    n_rising: int = 0
    n_falling: int = 0
    smallest_p: float = math.nan
    n_corrected: int = 1
    n_grid_cells: int = 0
    n_filled: int = 0

    @property
    def tested(self) -> bool:
        """Whether a permutation test ran (its p-value is finite)."""
        return math.isfinite(self.p_value)

    @property
    def change(self) -> float:
        """Largest minus smallest adjusted mean, SI (NaN with fewer than two)."""
        v = [m for m in self.means if math.isfinite(m)]
        return max(v) - min(v) if len(v) >= 2 else math.nan


def _rank_correlation(x: np.ndarray, yr: np.ndarray) -> np.ndarray:
    """Spearman's rho of the ranks ``x`` (..., n) with the ranks ``yr`` (n,) (their Pearson
    correlation), per leading index; 0 where either is constant."""
    xc = x - x.mean(axis=-1, keepdims=True)
    yc = yr - yr.mean()
    den = np.sqrt((xc * xc).sum(axis=-1) * (yc * yc).sum())
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(den > 0, (xc @ yc) / den, 0.0)


def _permutation_rho_test(xr: np.ndarray, yr: np.ndarray, blocks: np.ndarray) -> tuple[float, float]:
    """Spearman's rho of the ranks ``xr``, ``yr`` and its two-sided p-value by permuting ``xr`` within ``blocks``."""
    observed = float(_rank_correlation(xr, yr))
    rng = np.random.default_rng(0)
    order = np.argsort(blocks, kind="stable")
    offset = blocks.astype(float) * 2.0
    hits = 0
    done = 0
    chunk = max(1, _TREND_CHUNK_ELEMENTS // xr.size)
    while done < TREND_PERMUTATIONS:
        m = min(chunk, TREND_PERMUTATIONS - done)
        perm = np.argsort(rng.random((m, xr.size)) + offset, axis=1)  # grouped by block, shuffled within
        xp = np.empty((m, xr.size))
        xp[:, order] = xr[perm]
        hits += int(np.count_nonzero(np.abs(_rank_correlation(xp, yr)) >= abs(observed) - 1e-12))
        done += m
    return observed, (hits + 1) / (TREND_PERMUTATIONS + 1)


def _least_squares_means(blocks: np.ndarray, x: np.ndarray, y: np.ndarray, values: tuple[float, ...]
                         ) -> tuple[float, ...]:
    """Each value's mean under the additive fit y = block effect + value effect (least squares), averaged
    over the blocks: the plain mean when every block has every value, unbiased by a block missing some."""
    present = [v for v in values if np.any(x == v)]
    n_blocks = int(blocks.max()) + 1
    a = np.zeros((y.size, n_blocks + len(present) - 1))
    a[np.arange(y.size), blocks] = 1.0
    for j, v in enumerate(present[1:]):
        a[x == v, n_blocks + j] = 1.0
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    base = float(coef[:n_blocks].mean())
    effect = dict(zip(present, [0.0, *map(float, coef[n_blocks:])]))
    return tuple(base + effect[v] if v in effect else math.nan for v in values)


def smallest_trend_p(blocks: np.ndarray, xr: np.ndarray, yr: np.ndarray) -> float:
    """The smallest p-value the within-block permutation test of :func:`_permutation_rho_test`
    can reach on these cells: the share of the within-block orders of ``xr`` (the values' ranks;
    ``blocks``: a block id per cell, each cell at its own value) whose |rho| with ``yr`` (the
    metric's ranks) is the largest there is.

    The largest rho comes from ordering the values like the metric in every block, the smallest
    from ordering them against it (rearrangement inequality); each is reached by as many orders as
    the metric's ties allow, and both count when their magnitudes agree.
    """
    orders = 1.0
    ties = 1.0
    up, down = xr.astype(float).copy(), xr.astype(float).copy()
    for b in np.unique(blocks):
        idx = np.flatnonzero(blocks == b)
        orders *= math.factorial(idx.size)
        for n in np.unique(yr[idx], return_counts=True)[1]:
            ties *= math.factorial(int(n))
        xs = np.sort(xr[idx])
        up[idx[np.argsort(yr[idx], kind="stable")]] = xs
        down[idx[np.argsort(-yr[idx], kind="stable")]] = xs

    hi, lo = abs(float(_rank_correlation(up, yr))), abs(float(_rank_correlation(down, yr)))
    extreme = ties * (2.0 if math.isclose(hi, lo, rel_tol=1e-12, abs_tol=1e-12) else 1.0)
    return min(1.0, extreme / orders)


def _trend_categories(design: StudyDesign) -> tuple[str, ...]:
    """The categories trends are read per: the design's, or "all runs" when the worlds are compared
    only because nothing else is (then they are the blocks, as they are beside a compared key)."""
    return ("all runs",) if design.compared_keys == (WORLD_KEY,) else design.categories


def _trend_rows(runs: Sequence[Run], design: StudyDesign, key: str) -> dict[str, list[tuple[Run, tuple]]]:
    """``runs`` by trend category (:func:`_trend_categories`), each with its trend cell: (block,
    value of ``key``), a block being the world and the values of the other swept numeric keys."""
    others = [k for k in design.numeric_keys if k != key]
    pooled = design.compared_keys == (WORLD_KEY,)
    rows: dict[str, list[tuple[Run, tuple]]] = {cat: [] for cat in _trend_categories(design)}
    for r in runs:
        world = str(r.params.get(WORLD_KEY)) if pooled else design.panel(r)
        block = (world, *(float(r.params[k]) for k in others))
        rows.setdefault("all runs" if pooled else design.category(r), []).append((r, (block, float(r.params[key]))))
    return rows


def _trend_cells(rows: Sequence[tuple[Run, tuple]], metric: MetricSpec) -> dict[tuple, list[float]]:
    """The finite values of ``metric`` of one category's :func:`_trend_rows` by cell."""
    cells: dict[tuple, list[float]] = {}
    for r, cell in rows:
        v = r.value(metric)
        if math.isfinite(v):
            cells.setdefault(cell, []).append(v)
    return cells


def _trend_numbers(cells: Mapping[tuple, list[float]], values: tuple[float, ...]
                   ) -> tuple[tuple[float, ...], int, int, float, float, Direction | None, float]:
    """(adjusted means, runs, cells, rho, p, a direction decided without a test or None, smallest p)
    of :func:`_trend_cells`' ``cells`` over the swept ``values``."""
    n_runs = sum(len(v) for v in cells.values())
    if not cells:
        return tuple(math.nan for _ in values), 0, 0, math.nan, math.nan, Direction.TOO_FEW_CELLS, math.nan
    keys = list(cells)
    block_ids = {b: i for i, b in enumerate(dict.fromkeys(b for b, _ in keys))}
    blocks = np.array([block_ids[b] for b, _ in keys])
    x = np.array([xv for _, xv in keys])
    y = np.array([float(np.mean(cells[k])) for k in keys])
    centred = y.copy()
    for b in range(len(block_ids)):
        centred[blocks == b] -= y[blocks == b].mean()
    means = _least_squares_means(blocks, x, y, values)
    floor = smallest_trend_p(blocks, sps.rankdata(x), sps.rankdata(centred))
    if np.ptp(x) == 0:
        return means, n_runs, len(keys), math.nan, math.nan, Direction.ONE_VALUE, floor
    if len(keys) < MIN_TREND_CELLS:
        return means, n_runs, len(keys), math.nan, math.nan, Direction.TOO_FEW_CELLS, floor
    if np.ptp(centred) <= 1e-12 * max(1.0, float(np.abs(y).max())):
        return means, n_runs, len(keys), math.nan, math.nan, Direction.CONSTANT, floor
    if floor > ALPHA:
        return means, n_runs, len(keys), math.nan, math.nan, Direction.TOO_FEW_ORDERS, floor
    rho, p = _permutation_rho_test(sps.rankdata(x), sps.rankdata(centred), blocks)
    # sampled permutations can undershoot what the few orders there are allow: never below that
    return means, n_runs, len(keys), rho, max(p, floor), None, floor


def _filled(cells: Mapping[tuple, list[float]], values: tuple[float, ...], means: tuple[float, ...]
            ) -> tuple[int, int]:
    """(cells of the full grid of blocks x ``values``, those without a value at a value whose
    adjusted mean in ``means`` is a number: the cells the additive fit fills in)."""
    blocks = {b for b, _ in cells}
    have: dict[float, int] = {}
    for _, xv in cells:
        have[xv] = have.get(xv, 0) + 1
    filled = sum(len(blocks) - have.get(x, 0) for x, mean in zip(values, means) if math.isfinite(mean))
    return len(blocks) * len(values), filled


def _block_directions(cells: Mapping[tuple, list[float]]) -> tuple[int, int, int]:
    """(blocks with two or more values of the key, those where the metric rises, those where it
    falls) of :func:`_trend_cells`' ``cells``."""
    blocks: dict[tuple, dict[float, list[float]]] = {}
    for (block, xv), v in cells.items():
        blocks.setdefault(block, {})[xv] = v
    n = up = down = 0
    for by_x in blocks.values():
        if len(by_x) < 2:
            continue
        n += 1
        xs = sorted(by_x)
        ys = [float(np.mean(by_x[xv])) for xv in xs]
        if np.ptp(ys) == 0:
            continue
        rho = float(sps.spearmanr(xs, ys).statistic) if len(xs) > 2 else float(np.sign(ys[1] - ys[0]))
        up += rho > 0
        down += rho < 0
    return n, up, down


@dataclass(slots=True)
class _FamilyRow:
    """One category's trend numbers while its Holm family is settled (internal): its cells and
    what :func:`_trend_numbers` gives of them."""

    category: str
    cells: dict[tuple, list[float]]
    means: tuple[float, ...]
    n_runs: int
    n_cells: int
    rho: float
    p: float
    decided: Direction | None
    floor: float
    n_corrected: int = 1


def _drop_hopeless(family: list[_FamilyRow], alpha: float) -> None:
    """Untest the trends of a Holm family that could not be significant: with m tests, the best a
    trend can get is m times its smallest p. Each such one becomes TOO_FEW_ORDERS with that
    corrected floor; the others stay in the family."""
    tested = [r for r in family if math.isfinite(r.p)]
    m = len(tested)
    for r in tested:
        if m * r.floor > alpha:
            r.rho = r.p = math.nan
            r.decided = Direction.TOO_FEW_ORDERS
            r.floor = min(1.0, m * r.floor)
            r.n_corrected = m


def trends(runs: Sequence[Run], design: StudyDesign, metrics: Sequence[MetricSpec], alpha: float = ALPHA
           ) -> tuple[Trend, ...]:
    """Every :attr:`MetricSpec.trend` metric of ``metrics`` against every swept numeric key of
    ``design``, per category, over ``runs``; significant at ``alpha`` after the Holm correction,
    moving when its adjusted means also change by more than the metric's tolerance."""
    out = []
    for key in design.numeric_keys:
        rows = _trend_rows(runs, design, key)
        values = design.values[key]
        for m in (m for m in metrics if m.trend):
            family = []
            for cat in _trend_categories(design):
                cells = _trend_cells(rows[cat], m)
                family.append(_FamilyRow(cat, cells, *_trend_numbers(cells, values)))
            _drop_hopeless(family, alpha)
            for r, pa in zip(family, holm([r.p for r in family])):
                nb, up, down = _block_directions(r.cells)
                grid, filled = _filled(r.cells, values, r.means)
                t = Trend(key=key, metric=m.key, category=r.category, x=values, means=r.means, n_runs=r.n_runs,
                          n_cells=r.n_cells, rho=r.rho, p_value=r.p, p_adjusted=pa,
                          direction=Direction.NO_SIGNIFICANT_TREND, n_blocks=nb, n_rising=up, n_falling=down,
                          smallest_p=r.floor, n_corrected=r.n_corrected, n_grid_cells=grid, n_filled=filled)
                if r.decided is not None:
                    d = r.decided
                elif pa >= alpha:
                    d = Direction.NO_SIGNIFICANT_TREND
                elif m.tolerance is not None and not t.change > m.tolerance:
                    d = Direction.BELOW_TOLERANCE
                else:
                    d = Direction.RISES if r.rho > 0 else Direction.FALLS
                out.append(dataclasses.replace(t, direction=d))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class StudyAnalysis:
    """Everything ``quadopt study report`` says about a study, computed.

    Attributes:
        design: what varied.
        metrics: the metrics the records carry, in :data:`METRICS` order.
        n_runs: runs analysed.
        statuses: count of each status.
        points: statistics per category, world and swept numeric values (over the repeats).
        pooled: compared key -> statistics per value, pooled over worlds, swept values and repeats.
        by_panel: compared key -> statistics per world and value (empty without world panels).
        comparisons: compared key -> one comparison per metric relevant to it.
        trends: each trend metric against each swept numeric key, per category.
        line_plots: one per swept numeric key with two or more values.
        heatmaps: one per metric and pair of swept numeric keys (none with fewer than two keys).
        pareto: the flight time vs max error scatter, or None without those metrics or when the
            points of every panel have one flight time (within its tolerance: no trade-off to draw).
        safety: min clearance against the margin, or None when the margin does not vary.
        strips: every run's value per category and world; None with one category, or when a
            numeric key is swept (the line plots show each category per world then).
        alpha: significance level of the comparisons.
    """

    design: StudyDesign
    metrics: tuple[MetricSpec, ...]
    n_runs: int
    statuses: Mapping[str, int]
    points: tuple[GroupStats, ...]
    pooled: Mapping[str, tuple[GroupStats, ...]]
    by_panel: Mapping[str, tuple[GroupStats, ...]]
    comparisons: Mapping[str, tuple[Comparison, ...]]
    trends: tuple[Trend, ...]
    line_plots: tuple[LinePlot, ...]
    heatmaps: tuple[Heatmap, ...]
    pareto: ParetoPlot | None
    safety: SafetyPlot | None
    strips: StripPlot | None
    alpha: float = ALPHA


def analyse(runs: Sequence[Run], alpha: float = ALPHA) -> StudyAnalysis:
    """Compute the report's findings from ``runs`` (see the module docstring).

    Args:
        runs: the study's runs (:func:`runs_from_records`).
        alpha: significance level of the comparisons.

    Raises:
        StudyError: ``runs`` is empty, or ``alpha`` is not in (0, 1).
    """
    if not 0.0 < alpha < 1.0:
        raise StudyError(f"report: alpha must be in (0, 1), got {alpha!r}")
    runs = tuple(runs)
    design = study_design(runs)
    present = _present(runs)

    groups: dict[tuple, list[Run]] = {}
    for r in runs:
        groups.setdefault((design.category(r), design.panel(r), design.point(r)), []).append(r)
    points = tuple(group_stats(g, present, cat, panel, tuple(zip(design.numeric_keys, pt)))
                   for (cat, panel, pt), g in groups.items())

    pooled, by_panel, comparisons = {}, {}, {}
    for key in design.compared_keys:
        vals = design.values[key]
        pooled[key] = tuple(group_stats([r for r in runs if str(r.params.get(key)) == v], present,
                                        value_label(key, v)) for v in vals)
        if design.panel_key is not None:
            by_panel[key] = tuple(
                group_stats(g, present, value_label(key, v), w) for w in design.panels for v in vals
                if (g := [r for r in runs if str(r.params.get(key)) == v and design.panel(r) == w]))
        keyed = _paired_keys(runs, key)
        comparisons[key] = tuple(_compare(runs, keyed, key, m, alpha) for m in present if m.relevant([key]))

    return StudyAnalysis(
        design=design, metrics=present, n_runs=len(runs), statuses=dict(Counter(r.status for r in runs)),
        points=points, pooled=pooled, by_panel=by_panel, comparisons=comparisons,
        trends=trends(runs, design, present, alpha),
        line_plots=_line_plots(runs, design, _figure_metrics(design, present, "lines")),
        heatmaps=_heatmaps(runs, design, _figure_metrics(design, present, "heatmap")),
        pareto=_pareto(points), safety=_safety(runs, design),
        strips=_strips(runs, design, _figure_metrics(design, present, "lines")), alpha=alpha)


# ------------------------------------------------------------------------------------------ numbers


def decimals_for(value: float, metric: MetricSpec | None = None, digits: int = 4) -> int:
    """Decimals to show ``value`` (already in the shown unit) with: the metric's, or enough for
    ``digits`` significant digits."""
    if metric is not None and metric.decimals is not None:
        return metric.decimals
    if not math.isfinite(value) or value == 0:
        return digits - 1
    rounded = abs(float(f"{value:.{digits}g}"))  # 9.9999 -> 10: the exponent of what is shown
    return max(0, digits - 1 - int(math.floor(math.log10(rounded))))


def format_number(value: float, decimals: int) -> str:
    """``value`` with ``decimals`` decimals; "nan" shown as "–", and a value that rounds to zero as "0"."""
    if not math.isfinite(value):
        return "–"
    text = f"{value:.{decimals}f}"
    if float(text) == 0:
        return "0"
    return text


#: Below this (in the shown unit) a value is float noise and shown as 0.
NOISE_FLOOR = 1e-6


def shown_decimals(value: float, metric: MetricSpec) -> int:
    """Decimals to show ``value`` (in ``metric``'s unit) with: the metric's, or, where those round it
    to zero and it is not float noise (:data:`NOISE_FLOOR`), one significant digit (0.04 mm, not 0)."""
    d = decimals_for(value, metric)
    if format_number(value, d) == "0" and math.isfinite(value) and abs(value) >= NOISE_FLOOR:
        d = decimals_for(value, None, digits=1)
    return d


def shown_text(value: float, metric: MetricSpec) -> str:
    """``value`` (in ``metric``'s unit) as text with :func:`shown_decimals`."""
    return format_number(value, shown_decimals(value, metric))


def format_mean_spread(mean_si: float, spread_si: float, metric: MetricSpec) -> str:
    """``mean_si ± spread_si`` (SI) in ``metric``'s unit, the spread with the mean's decimals
    (:func:`shown_decimals`: a mean of -0.04 mm is not shown as 0; a spread that rounds to zero,
    such as 2e-15, shows as 0); the mean alone when the spread is NaN (one value); "–" for a NaN mean."""
    m, s = metric.shown(mean_si), metric.shown(spread_si)
    if not math.isfinite(m):
        return "–"
    d = shown_decimals(m, metric)
    return f"{format_number(m, d)} ± {format_number(s, d)}" if math.isfinite(s) else format_number(m, d)
