"""``quadopt study report``: statistics against numpy/scipy on synthetic records with known numbers,
sentences chosen from the numbers, figures that follow what varied, and a real (small) study."""

from __future__ import annotations

import csv
import importlib
import inspect
import json
import math
import re
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from scipy import stats as sps

from quadopt.errors import StudyError
from quadopt.outputs import save_figure, write_json
from quadopt.studies.records import STUDY_FILE, RecordStore, RunRecord
from quadopt.studies.report import comparison_sentence, render_summary, trend_sentence, write_study_report
from quadopt.studies.report_figures import MAX_FRONT_LABELS, category_styles, plot_pareto, study_figures
from quadopt.studies.report_stats import (
    METRIC_BY_KEY,
    MIN_PAIRS,
    Better,
    Direction,
    Verdict,
    analyse,
    compare,
    format_mean_spread,
    holm,
    limits_with_floor,
    pareto_front,
    rank_biserial,
    runs_from_records,
    signed_rank_test,
    study_design,
)

# ------------------------------------------------------------------------------------------ synthetic records


@dataclass
class Rec:
    """What the report reads of a record."""

    run_id: str
    repeat: int
    status: str
    params: dict[str, Any]
    metrics: dict[str, Any]
    message: str = ""
    study: str = "synthetic"
    extra: dict[str, Any] = field(default_factory=dict)


def synthetic(metric_fn: Callable[..., dict[str, float]], *, key: str = "trajectory", cats=("a", "b"),
              worlds=("w1", "w2", "w3"), sweep: dict[str, tuple] | None = None, repeats: int = 3,
              status_fn: Callable[..., str] | None = None, fixed: dict[str, Any] | None = None,
              extra_keys: dict[str, tuple] | None = None) -> list[Rec]:
    """One record per (category, extra key values, world, sweep point, repeat); its metrics are
    ``metric_fn(cat=..., world=..., point=..., rep=..., extra=...)``."""
    sweep = sweep if sweep is not None else {"accel": (1.0, 2.0)}
    extra_keys = extra_keys or {}
    recs = []
    for cat, ex, world, point, rep in product(cats, product(*extra_keys.values()), worlds,
                                              product(*sweep.values()), range(repeats)):
        params = {"world": world, key: cat, **dict(zip(extra_keys, ex)), **(fixed or {"planner": "astar"}),
                  **dict(zip(sweep, point))}
        kw = dict(cat=cat, world=world, point=dict(zip(sweep, point)), rep=rep, extra=dict(zip(extra_keys, ex)))
        status = status_fn(**kw) if status_fn else "success"
        recs.append(Rec(run_id=f"r{len(recs):05d}", repeat=rep, status=status, params=params,
                        metrics=metric_fn(**kw)))
    return recs


def write_folder(tmp: Path, recs: list[Rec], name: str = "synthetic") -> Path:
    """A study folder holding ``recs`` as run records, as ``quadopt study run`` writes it."""
    with RecordStore(tmp) as store:
        store.put_many([RunRecord(run_id=r.run_id, study=name, repeat=r.repeat, seed=r.repeat, params=r.params,
                                  config={}, status=r.status, message=r.message or r.status, error=None,
                                  metrics=r.metrics, wall_time_s=0.01, host="test", pid=1,
                                  started_at="2026-01-01T00:00:00+00:00", finished_at="2026-01-01T00:00:01+00:00",
                                  quadopt_version="0.1.0", python_version="3.11") for r in recs])
    write_json(tmp / STUDY_FILE, {"name": name, "description": "synthetic records", "source": "<test>",
                                         "n_runs": len(recs), "run_ids": [r.run_id for r in recs]})
    return tmp


WORLD_OFFSET = {"w1": 0.0, "w2": 0.02, "w3": 0.05}


def tracking(better: str = "a", gap: float = 0.01, noise: float = 0.001, seed: int = 0):
    """Metrics where ``better`` has a max 3-D error ``gap`` m below the other (per pair), with noise."""
    rng = np.random.default_rng(seed)

    def fn(cat, world, point, rep, extra):
        base = 0.05 + WORLD_OFFSET[world] + 0.02 * point.get("accel", 1.0)
        err = base + (0.0 if cat == better else gap) + noise * rng.standard_normal()
        return {"max_position_error_m": err, "position_rmse_m": 0.5 * err, "max_horizontal_error_m": 0.9 * err,
                "max_vertical_error_m": 0.1 * err, "min_clearance_m": 0.3 - err,
                "flight_time_s": 10.0 + 5.0 / point.get("accel", 1.0) + 10.0 * WORLD_OFFSET[world]
                + (0.5 if cat == "b" else 0.0),
                "path_length_m": 12.0}
    return fn


def runs_of(recs):
    return runs_from_records(recs)


# ------------------------------------------------------------------------------------------ design and statistics


def test_design_reads_what_varied() -> None:
    recs = synthetic(tracking(), sweep={"accel": (1.0, 2.0), "margin": (0.2,)})
    d = study_design(runs_of(recs))
    assert d.compared_keys == ("trajectory",) and d.categories == ("a", "b")
    assert d.panel_key == "world" and d.panels == ("w1", "w2", "w3")
    assert d.numeric_keys == ("accel",) and d.values["accel"] == (1.0, 2.0)  # margin has one value: fixed
    assert d.fixed == {"planner": "astar", "margin": 0.2}
    # only worlds vary: the worlds are what is compared, one panel
    only = study_design(runs_of(synthetic(tracking(), cats=("a",))))
    assert only.compared_keys == ("world",) and only.panel_key is None and only.panels == (None,)
    # two compared keys (a controller dimension): one category per combination
    two = study_design(runs_of(synthetic(tracking(), extra_keys={"controller": ("pid", "mpc")})))
    assert two.compared_keys == ("trajectory", "controller")
    assert two.categories == ("a / pid", "a / mpc", "b / pid", "b / mpc")


def test_pooled_and_point_statistics_match_numpy() -> None:
    recs = synthetic(tracking(noise=0.002, seed=3))
    a = analyse(runs_of(recs))
    for g in a.pooled["trajectory"]:
        v = np.array([r.metrics["max_position_error_m"] for r in recs if r.params["trajectory"] == g.label])
        s = g.metrics["max_position_error_m"]
        assert s.n == v.size == 18 and s.mean == pytest.approx(v.mean()) and s.sd == pytest.approx(v.std(ddof=1))
        assert s.min == v.min() and s.max == v.max()
    for p in a.points:
        v = np.array([r.metrics["position_rmse_m"] for r in recs if r.params["trajectory"] == p.label
                      and r.params["world"] == p.panel and r.params["accel"] == dict(p.point)["accel"]])
        assert p.n_runs == 3 and p.metrics["position_rmse_m"].mean == pytest.approx(v.mean())
    for g in a.by_panel["trajectory"]:
        v = [r.metrics["flight_time_s"] for r in recs if r.params["trajectory"] == g.label
             and r.params["world"] == g.panel]
        assert g.metrics["flight_time_s"].mean == pytest.approx(np.mean(v))


def test_failed_runs_count_for_success_rate_and_clearance_only() -> None:
    def status(cat, world, point, rep, extra):
        return "collision" if (cat == "b" and rep == 0) else "success"

    def metrics(cat, world, point, rep, extra):
        m = tracking()(cat, world, point, rep, extra)
        if cat == "b" and rep == 0:
            m.update(max_position_error_m=5.0, min_clearance_m=-0.01)  # a crash: huge error, negative clearance
        return m

    recs = synthetic(metrics, status_fn=status)
    a = analyse(runs_of(recs))
    b = {g.label: g for g in a.pooled["trajectory"]}["b"]
    assert b.n_runs == 18 and b.n_success == 12 and b.success_rate == pytest.approx(2 / 3)
    assert b.metrics["max_position_error_m"].max < 1.0  # the collided flights' error is left out
    assert b.metrics["min_clearance_m"].n == 18 and b.metrics["min_clearance_m"].min == -0.01  # ... not their clearance
    comps = {c.metric: c for c in a.comparisons["trajectory"]}
    sr = comps["success_rate"]
    assert sr.ranking == ("a", "b") and sr.headline.n_pairs == 18 and sr.headline.n_better == 6
    assert sr.verdict is Verdict.WINNER and sr.winner == "a"


def test_a_category_that_never_succeeds_is_named_not_ranked() -> None:
    recs = synthetic(tracking(), status_fn=lambda cat, **kw: "no_path" if cat == "b" else "success")
    for r in recs:
        if r.status != "success":
            r.metrics = {}
    comps = {c.metric: c for c in analyse(runs_of(recs)).comparisons["trajectory"]}
    err = comps["max_position_error_m"]
    assert err.ranking == ("a",) and err.missing == ("b",) and err.verdict is Verdict.TOO_FEW_PAIRS
    assert comparison_sentence(err).endswith("nothing to compare (only `a` has values). No values for `b` "
                                             "(no run that counts has a value).")
    assert comps["success_rate"].winner == "a"


def _independent_pairs(recs, metric: str, key: str, first: str, other: str):
    """The pairs, computed here without the module: same world, sweep point and repeat."""
    by = {}
    for r in recs:
        if r.status != "success":
            continue
        k = (r.params["world"], json.dumps({p: v for p, v in r.params.items() if p not in (key, "world")},
                                           sort_keys=True), r.repeat)
        by.setdefault(k, {})[r.params[key]] = r.metrics[metric]
    pairs = [(v[first], v[other]) for v in by.values() if first in v and other in v]
    return np.array(pairs)


def test_comparison_matches_scipy_and_an_independent_effect_size() -> None:
    recs = synthetic(tracking(better="a", gap=0.002, noise=0.003, seed=11))
    c = compare(runs_of(recs), "trajectory", METRIC_BY_KEY["max_position_error_m"])
    pairs = _independent_pairs(recs, "max_position_error_m", "trajectory", "a", "b")
    d = pairs[:, 1] - pairs[:, 0]  # positive: a better (lower)
    assert c.ranking == ("a", "b") and c.ranked_on == "common pairs"
    t = c.headline
    assert t.n_pairs == len(d) == 18 and t.n_better == (d > 0).sum() and t.n_worse == (d < 0).sum()
    ref = sps.wilcoxon(pairs[:, 0], pairs[:, 1])
    assert t.statistic == pytest.approx(ref.statistic) and t.p_value == pytest.approx(ref.pvalue)
    assert t.p_adjusted == pytest.approx(ref.pvalue)  # one test: Holm changes nothing
    # rank-biserial from the signed-rank sums T+ and T- (no ties in continuous data): (T+ - T-) / (n(n+1)/2)
    order = np.argsort(np.abs(d))
    ranks = np.empty(len(d))
    ranks[order] = np.arange(1, len(d) + 1)
    t_plus, t_minus = ranks[d > 0].sum(), ranks[d < 0].sum()
    assert t.rank_biserial == pytest.approx((t_plus - t_minus) / (len(d) * (len(d) + 1) / 2))
    assert min(t_plus, t_minus) == pytest.approx(ref.statistic)
    assert t.median_difference == pytest.approx(np.median(d))
    assert t.mean_best == pytest.approx(pairs[:, 0].mean()) and t.mean_other == pytest.approx(pairs[:, 1].mean())
    assert c.statistic == t.statistic and c.effect_size == t.rank_biserial and c.n_pairs == 18


def test_signed_rank_test_with_ties_is_scipys_exact_permutation_test() -> None:
    rng = np.random.default_rng(1)
    for n in (6, 9, 13):  # scipy enumerates every sign assignment for n <= 13 when magnitudes tie
        d = rng.choice([-3.0, -1.0, 1.0, 2.0, 2.0, 4.0, 5.0], size=n)
        ref = sps.wilcoxon(d)
        assert signed_rank_test(d) == pytest.approx((ref.statistic, ref.pvalue))
    d = rng.standard_normal(20)  # no ties: scipy's exact test
    ref = sps.wilcoxon(d)
    assert signed_rank_test(d) == pytest.approx((ref.statistic, ref.pvalue))
    d = np.array([1.0] * 30 + [-1.0] * 10)  # ties beyond 13: the exact conditional p, two-sided binomial here
    assert signed_rank_test(d)[1] == pytest.approx(sps.binomtest(30, 40).pvalue)


def test_rank_biserial_and_holm() -> None:
    assert rank_biserial(np.array([1.0, 2.0, 3.0])) == 1.0
    assert rank_biserial(np.array([-1.0, -2.0, 0.0])) == -1.0
    assert rank_biserial(np.array([1.0, -2.0])) == pytest.approx((1 - 2) / 3)
    assert math.isnan(rank_biserial(np.zeros(4)))
    # Holm: sorted p * (m - rank), running maximum, capped at 1
    assert holm([0.01, 0.04, 0.03]) == pytest.approx((0.03, 0.06, 0.06))
    assert holm([0.5, float("nan"), 0.2]) == pytest.approx((0.5, float("nan"), 0.4), nan_ok=True)
    assert holm([0.9, 0.8]) == (1.0, 1.0)


def test_several_categories_best_against_each_with_holm() -> None:
    gaps = {"fast": 0.0, "mid": 0.004, "slow": 0.02}
    rng = np.random.default_rng(5)

    def fn(cat, world, point, rep, extra):
        return {"max_position_error_m": 0.05 + WORLD_OFFSET[world] + gaps[cat] + 0.001 * rng.standard_normal()}

    recs = synthetic(fn, key="planner", cats=("slow", "mid", "fast"), fixed={"trajectory": "minsnap"})
    c = compare(runs_of(recs), "planner", METRIC_BY_KEY["max_position_error_m"])
    assert c.ranking == ("fast", "mid", "slow") and [t.other for t in c.tests] == ["mid", "slow"]
    raw = [sps.wilcoxon(*_independent_pairs(recs, "max_position_error_m", "planner", "fast", o).T).pvalue
           for o in ("mid", "slow")]
    assert [t.p_value for t in c.tests] == pytest.approx(raw)
    assert [t.p_adjusted for t in c.tests] == pytest.approx(holm(raw))
    assert c.verdict is Verdict.WINNER and c.winner == "fast"
    s = comparison_sentence(c)
    assert "`fast` wins" in s and "each of the other 2" in s and "runner-up `mid`" in s


def test_best_beats_the_runner_up_but_not_every_other() -> None:
    rng = np.random.default_rng(8)
    gaps = {"fast": 0.0, "mid": 0.01, "rare": 0.02}

    def fn(cat, world, point, rep, extra):
        return {"max_position_error_m": 0.05 + gaps[cat] + 0.001 * rng.standard_normal()}

    recs = [r for r in synthetic(fn, key="planner", cats=("fast", "mid", "rare"), fixed={"trajectory": "minsnap"})
            if r.params["planner"] != "rare" or (r.params["world"] == "w1" and r.params["accel"] == 1.0)]
    c = compare(runs_of(recs), "planner", METRIC_BY_KEY["max_position_error_m"])
    assert c.ranking == ("fast", "mid", "rare") and [t.verdict for t in c.tests] == [Verdict.WINNER,
                                                                                     Verdict.TOO_FEW_PAIRS]
    assert c.verdict is Verdict.NO_SIGNIFICANT_DIFFERENCE and c.winner is None
    s = comparison_sentence(c)
    assert "`fast` ranks first and is lower than the runner-up `mid`" in s and "too few pairs against `rare`" in s


def _verdict_and_sentence(recs, metric="max_position_error_m"):
    c = compare(runs_of(recs), "trajectory", METRIC_BY_KEY[metric])
    return c, comparison_sentence(c)


def test_the_winner_sentence_follows_the_numbers() -> None:
    c, s = _verdict_and_sentence(synthetic(tracking(better="a", gap=0.01, noise=1e-5)))
    assert c.winner == "a" and s.startswith("**max 3-D position error** (lower is better): `a` wins, lower than `b`")
    assert "better in 18 of 18 pairs" in s and "median paired difference 10.0 mm" in s and "r = +1.00" in s
    c, s = _verdict_and_sentence(synthetic(tracking(better="b", gap=0.01)))  # swap which is better
    assert c.winner == "b" and "`b` wins, lower than `a`" in s
    c, s = _verdict_and_sentence(synthetic(tracking(better="a", gap=0.0, noise=0.002, seed=1)))  # it vanishes
    assert c.verdict is Verdict.NO_SIGNIFICANT_DIFFERENCE and c.winner is None
    assert "no significant difference between" in s and "wins" not in s
    c, s = _verdict_and_sentence(synthetic(tracking(better="a", gap=0.0, noise=0.0)))  # identical values
    assert c.verdict is Verdict.NO_DIFFERENCE and "no difference" in s and "give the same value in every pair" in s
    # too few pairs: one world, one point, 3 repeats -> 3 pairs
    c, s = _verdict_and_sentence(synthetic(tracking(gap=0.01), worlds=("w1",), sweep={"accel": (1.0,)}))
    assert c.verdict is Verdict.TOO_FEW_PAIRS and c.winner is None and c.headline.n_pairs == 3 < MIN_PAIRS
    assert "too few pairs for a test" in s and "no winner claimed" in s
    assert math.isnan(c.p_value) and math.isnan(c.statistic)


def test_pairs_too_few_to_be_significant_after_the_correction_are_not_called_no_difference() -> None:
    """a beats b, c and d in all 6 pairs: exact Wilcoxon p = 2/2^6 = 0.031 each (scipy), so a beats b
    alone; against three, Holm multiplies the smallest p by 3 (0.094): no outcome of 6 pairs could be
    significant, and the report says the comparison is not testable, not that there is no difference."""
    import scipy.stats as sps

    gaps = {"a": 0.0, "b": 0.01, "c": 0.02, "d": 0.03}
    def fn(cat, world, point, rep, extra):
        return {"max_position_error_m": 0.05 + gaps[cat] + 1e-4 * rep + 1e-3 * int(world[1:])}

    small = dict(worlds=("w1", "w2"), sweep={"accel": (1.0,)}, repeats=3)
    assert sps.wilcoxon(np.full(6, 0.01), method="exact").pvalue == pytest.approx(2 / 2 ** 6)
    c, s = _verdict_and_sentence(synthetic(fn, cats=("a", "b"), **small))
    assert c.winner == "a" and c.headline.smallest_p == pytest.approx(2 / 64)
    c, s = _verdict_and_sentence(synthetic(fn, cats=("a", "b", "c", "d"), **small))
    assert [t.verdict for t in c.tests] == [Verdict.UNTESTABLE] * 3 and c.verdict is Verdict.UNTESTABLE
    assert c.headline.smallest_p == pytest.approx(3 * 2 / 64) and c.headline.p_adjusted == pytest.approx(3 * 2 / 64)
    assert "not testable between `a` and `b`: 6 non-zero paired differences allow p ≥ 0.094 at best after the " \
           "Holm correction over 3 tests" in s and "no significant difference" not in s
    assert "not testable against `c` and `d`" in s
    # unequal pair counts: 10 differences against b, 6 against c and d: the floors are Holm's of
    # 2/2^10, 2/2^6, 2/2^6 (0.0059, 0.0625, 0.0625): b can be beaten, c and d cannot
    from quadopt.studies.report_stats import PairedTest, _holm_floors, holm, smallest_signed_rank_p

    def t(n):
        return PairedTest("a", "x", n, n, 0, 0.0, 0.5, math.nan, 1.0, 0.01, 0.01, 0.0, 0.01, Verdict.WINNER)

    floors = _holm_floors([t(10), t(6), t(6)])
    assert floors == pytest.approx(list(holm([smallest_signed_rank_p(n) for n in (10, 6, 6)])))
    assert floors == pytest.approx([3 * 2 / 2 ** 10, 2 * 2 / 2 ** 6, 2 * 2 / 2 ** 6])
    assert floors[0] < 0.05 < floors[1]
    # twice the worlds: 12 pairs, p = 2/2^12 x 3, a wins
    c, s = _verdict_and_sentence(synthetic(fn, cats=("a", "b", "c", "d"),
                                           **{**small, "worlds": ("w1", "w2", "w3", "w4")}))
    assert c.winner == "a" and "wins" in s


def test_a_comparison_quotes_the_means_it_ranks_on() -> None:
    """A deterministic block (its repeats the same) counts once as a pair but every run counts in
    the ranking mean and the pooled table: the sentence quotes those means, not the pairs'."""
    def fn(cat, world, point, rep, extra):
        noisy = world == "w2"
        return {"max_position_error_m": (0.02 if cat == "a" else 0.05) * (3.0 if noisy else 1.0)
                + (1e-4 * rep if noisy else 0.0)}

    recs = synthetic(fn, worlds=("w1", "w2"), sweep={"accel": (1.0, 2.0, 3.0)}, repeats=3)
    c, s = _verdict_and_sentence(recs)
    a = [r.metrics["max_position_error_m"] for r in recs if r.params["trajectory"] == "a"]
    b = [r.metrics["max_position_error_m"] for r in recs if r.params["trajectory"] == "b"]
    assert c.means == pytest.approx((np.mean(a), np.mean(b)))
    assert c.headline.mean_best != pytest.approx(np.mean(a))  # the pairs weigh w1 less
    assert f"mean {np.mean(a) * 1e3:.1f} mm for `a`, {np.mean(b) * 1e3:.1f} mm for `b`" in s


def test_a_key_that_changes_no_pair_is_not_counted_as_evidence() -> None:
    """Flight time is set by the trajectory: sweeping the plant's mass beside it repeats each pair
    exactly, so each (world, accel) comparison counts once, not once per mass; a noisy metric keeps
    every pair, and so does success, whose equal outcomes are separate trials."""
    recs = synthetic(tracking(), repeats=1, extra_keys={"plant.mass_scale": (1.0, 1.1, 1.2)})
    t = compare(runs_of(recs), "trajectory", METRIC_BY_KEY["flight_time_s"])
    assert t.headline.n_pairs == 3 * 2  # worlds x accels
    e = compare(runs_of(recs), "trajectory", METRIC_BY_KEY["max_position_error_m"])
    assert e.headline.n_pairs == 3 * 2 * 3
    ok = compare(runs_of(recs), "trajectory", METRIC_BY_KEY["success_rate"])
    assert ok.headline.n_pairs == 3 * 2 * 3


def test_a_significant_difference_within_tolerance_is_no_winner() -> None:
    """b's max error is 0.1 mm above a's in every pair: significant, but under the 1 mm tolerance."""
    c, s = _verdict_and_sentence(synthetic(tracking(gap=1e-4, noise=1e-5)), "max_position_error_m")
    assert c.headline.p_adjusted < 0.05 and c.verdict is Verdict.BELOW_TOLERANCE and c.winner is None
    assert "no difference that matters" in s and "within the metric's 1.0 mm tolerance" in s
    big, s2 = _verdict_and_sentence(synthetic(tracking(gap=2e-3, noise=1e-5)), "max_position_error_m")
    assert big.winner == "a" and "wins" in s2


def test_ranks_significant_against_the_better_mean_is_no_winner() -> None:
    """b is 2 mm better than a in 17 of 18 pairs and 100 mm worse in one: a has the better mean, b
    wins by rank; the sentence says both, claims no winner, and does not say "no significant
    difference" beside p < 0.05. Checked against scipy's Wilcoxon on the same pairs."""
    def metrics(spike_m: float):
        gaps = {}

        def fn(cat, world, point, rep, extra):
            spike = world == "w1" and point["accel"] == 1.0 and rep == 0
            pair = (world, point["accel"], rep)
            gap = gaps.setdefault(pair, spike_m if spike else -2e-3 - 1e-5 * len(gaps))  # distinct magnitudes
            return {"max_position_error_m": 0.05 + 1e-3 * rep + (gap if cat == "b" else 0.0)}
        return fn, gaps

    fn, gaps = metrics(0.1)
    c, s = _verdict_and_sentence(synthetic(fn))
    t = c.headline
    assert c.ranking == ("a", "b") and c.winner is None and c.verdict is Verdict.OPPOSED
    assert (t.n_better, t.n_worse) == (1, 17) and t.rank_biserial < 0
    assert t.p_value == pytest.approx(sps.wilcoxon(list(gaps.values())).pvalue) and t.p_value < 0.05
    assert "no winner between `a` and `b`" in s and "`b` is better in most pairs" in s
    assert "no significant difference" not in s
    # the same pairs without the spike: b simply wins
    c2, s2 = _verdict_and_sentence(synthetic(metrics(-2e-3)[0]))
    assert c2.winner == "b" and "`b` wins" in s2


def test_pair_counts_say_how_many_differences_exceed_the_tolerance() -> None:
    """b is 0.1 mm worse in most pairs and 2 mm worse in the pairs of world w1: every pair counts
    for the rank test, and the sentence says how few of them differ by more than the 1 mm tolerance."""
    rng = np.random.default_rng(3)

    def fn(cat, world, point, rep, extra):
        gap = 0.0 if cat == "a" else (2e-3 if world == "w1" else 1e-4)
        return {"max_position_error_m": 0.05 + gap + 1e-6 * rng.standard_normal()}

    c, s = _verdict_and_sentence(synthetic(fn))
    t = c.headline
    assert (t.n_better, t.n_worse) == (18, 0) and (t.n_better_beyond, t.n_worse_beyond) == (6, 0)
    assert "better in 18 of 18 pairs, worse in 0 (by more than the 1.0 mm tolerance: better in 6, worse in 0)" in s
    c, s = _verdict_and_sentence(synthetic(tracking(gap=0.01, noise=1e-5)))  # every pair beyond: no clause
    assert "better in 18 of 18 pairs, worse in 0;" in s and "by more than" not in s


def test_a_difference_below_the_shown_decimals_is_not_printed_as_zero() -> None:
    """0.005 mm with the error's one decimal would read "0.0 mm": it is shown to one significant digit;
    a difference of float noise, below 1e-6 of the unit, stays 0."""
    c, s = _verdict_and_sentence(synthetic(tracking(gap=5e-6, noise=0.0)))
    assert c.headline.median_difference == pytest.approx(5e-6)
    assert "median paired difference 0.005 mm" in s and " 0 mm" not in s
    from quadopt.studies.report_stats import METRICS, shown_text

    error = next(m for m in METRICS if m.key == "max_position_error_m")
    assert (shown_text(0.005, error), shown_text(-0.005, error), shown_text(1e-7, error), shown_text(0.0, error)) == \
        ("0.005", "-0.005", "0", "0")  # 1e-7 mm: float noise


def test_higher_and_closer_to_zero_are_better_where_declared() -> None:
    c, s = _verdict_and_sentence(synthetic(tracking(better="b", gap=0.01)), "min_clearance_m")
    assert c.better is Better.HIGHER and c.winner == "b" and "higher is better" in s and "higher than `a`" in s
    rng = np.random.default_rng(2)

    def offset(cat, world, point, rep, extra):  # a sits 2 mm below, b 8 mm above: a is closer to zero
        return {"mean_z_error_m": (-0.002 if cat == "a" else 0.008) + 1e-4 * rng.standard_normal()}

    c, s = _verdict_and_sentence(synthetic(offset), "mean_z_error_m")
    assert c.winner == "a" and c.headline.median_difference == pytest.approx(0.006, abs=5e-4)
    assert "closer to zero" in s

    def swing(cat, world, point, rep, extra):  # b swings +-90 mm (mean near 0), a sits 10 mm low
        z = -0.010 if cat == "a" else (0.090 if point["accel"] == 1.0 else -0.090)
        return {"mean_z_error_m": z + 1e-4 * rng.standard_normal()}

    recs = synthetic(swing)
    c, s = _verdict_and_sentence(recs, "mean_z_error_m")
    b = [r.metrics["mean_z_error_m"] for r in recs if r.params["trajectory"] == "b"]
    assert abs(np.mean(b)) < 0.001 < 0.09 == pytest.approx(np.mean(np.abs(b)), abs=1e-3)  # the signed mean cancels
    assert c.ranking[0] == "a" and c.winner == "a" and c.means[1] == pytest.approx(np.mean(np.abs(b)))
    assert "mean magnitude 10.0 mm for `a`, 90.0 mm for `b`" in s


def test_a_deterministic_metric_gives_one_pair_per_block() -> None:
    recs = synthetic(tracking(), repeats=4)  # flight time ignores the repeat
    c = compare(runs_of(recs), "trajectory", METRIC_BY_KEY["flight_time_s"])
    assert c.headline.n_pairs == 3 * 2  # worlds x accels, not x 4 repeats
    assert c.verdict is Verdict.WINNER and c.winner == "a"
    e = compare(runs_of(recs), "trajectory", METRIC_BY_KEY["max_position_error_m"])
    assert e.headline.n_pairs == 3 * 2 * 4  # noisy: every repeat is a pair


_HASH_SEED_SCRIPT = """
import numpy as np
from quadopt.studies.report_stats import METRIC_BY_KEY, Run, compare
rng = np.random.default_rng(3)
runs = [Run(run_id=f"r{i}", repeat=i % 20, status="success",
            params={"world": f"w{i // 400}", "trajectory": "ab"[i // 20 % 2], "accel": float(i // 40 % 10)},
            metrics={"max_position_error_m": float(rng.uniform(0.01, 0.1))}) for i in range(2000)]
c = compare(runs, "trajectory", METRIC_BY_KEY["max_position_error_m"])
t = c.tests[0]
print([x.hex() for x in (*c.means, t.mean_difference, t.mean_best, t.mean_other, t.median_difference)])
"""


def test_comparison_repeats_to_the_last_bit_whatever_the_hash_seed() -> None:
    # the pairs are summed in one order, not in the order of a set of string-keyed tuples
    import os
    import subprocess
    import sys
    out = {subprocess.run([sys.executable, "-c", _HASH_SEED_SCRIPT], capture_output=True, text=True, check=True,
                          env=dict(os.environ, PYTHONHASHSEED=str(seed))).stdout for seed in (1, 2, 3)}
    assert len(out) == 1, out


def test_irrelevant_and_absent_metrics_are_not_compared_or_shown() -> None:
    recs = synthetic(lambda **kw: {"max_position_error_m": 0.05, "planning_time_s": 0.002})
    a = analyse(runs_of(recs))
    keys = {c.metric for c in a.comparisons["trajectory"]}
    assert keys == {"success_rate", "max_position_error_m"}  # planning time is about planners
    assert [m.key for m in a.metrics] == ["success_rate", "max_position_error_m", "planning_time_s"]
    md = render_summary(a, {"name": "x"}, recs)
    assert "min clearance [mm]" not in md and "flight time [s]" not in md and a.safety is None and a.pareto is None
    assert "max 3-D position error [mm], mean ± SD" in md and "planning time [ms], mean ± SD" in md


def test_a_pipe_in_a_name_stays_in_its_table_cell() -> None:
    """A world file named ``we|ird.json``: every table row of summary.md has as many cells as its
    header (the pipe is escaped), and the name is shown as it is."""
    worlds = {"we|ird.json": 0.0, "w2": 0.02, "w3": 0.05}

    def fn(cat, world, point, rep, extra):
        return tracking()(cat, "w1" if world == "we|ird.json" else world, point, rep, extra)

    recs = synthetic(fn, worlds=tuple(worlds))
    md = render_summary(analyse(runs_of(recs)), {"name": "pipe|name"}, recs)
    rows = [ln for ln in md.splitlines() if ln.startswith("|")]
    assert any("we\\|ird.json" in ln for ln in rows)
    cells = [len(re.split(r"(?<!\\)\|", ln)) for ln in rows]
    heads = [i for i, ln in enumerate(rows) if ln.startswith("|---")]  # each follows its table's header
    assert heads
    for h in heads:  # each table: header and separator, then rows until the next header
        end = next((k - 1 for k in heads if k > h), len(rows))
        assert len(set(cells[h - 1:end])) == 1, rows[h - 1:end]


def test_the_altitude_offset_is_trended_against_a_swept_mass() -> None:
    """The sag g (m_plant/m_model - 1) / Kp_z grows with the mass: summary.md says the mean z
    error falls (more negative) with plant.mass_scale for the PD controller and not for one that
    removes it."""
    rng = np.random.default_rng(4)

    def fn(cat, world, point, rep, extra):
        sag = 9.81 * (point["plant.mass_scale"] - 1.0) / 11.0 if cat == "a" else 0.0
        return {**tracking()(cat, world, point, rep, extra), "mean_z_error_m": -sag + 1e-4 * rng.standard_normal()}

    a = analyse(runs_of(synthetic(fn, sweep={"plant.mass_scale": (0.9, 1.0, 1.1, 1.2)}, repeats=1)))
    t = {tr.category: tr for tr in a.trends if tr.metric == "mean_z_error_m" and tr.key == "plant.mass_scale"}
    assert t["a"].direction is Direction.FALLS and t["b"].direction is not Direction.FALLS
    assert t["a"].means[-1] - t["a"].means[0] == pytest.approx(-9.81 * 0.3 / 11.0, abs=1e-3)
    assert "mean z error" in render_summary(a, {"name": "x"}, [])


def test_controller_dimension_is_compared_on_its_own_metrics() -> None:
    def fn(cat, world, point, rep, extra):
        m = tracking()(cat, world, point, rep, extra)
        m["controller_solve_time_median_s"] = ((2e-4 if extra["controller"] == "mpc" else 1e-5) * (1 + 0.1 * rep)
                                               * (1 + WORLD_OFFSET[world]) * point["accel"])
        m["mean_z_error_m"] = ((-0.01 if extra["controller"] == "pid" else -0.001)
                               * (1 + WORLD_OFFSET[world] + 0.01 * rep) * point["accel"])
        return m

    a = analyse(runs_of(synthetic(fn, extra_keys={"controller": ("pid", "mpc")})))
    assert set(a.comparisons) == {"trajectory", "controller"}
    ctl = {c.metric: c for c in a.comparisons["controller"]}
    assert ctl["controller_solve_time_median_s"].winner == "pid" and ctl["mean_z_error_m"].winner == "mpc"
    assert "controller_solve_time_median_s" not in {c.metric for c in a.comparisons["trajectory"]}
    assert {g.label for g in a.pooled["controller"]} == {"pid", "mpc"}


# ------------------------------------------------------------------------------------------ numbers


def test_numbers_are_formatted_to_their_precision() -> None:
    ft, err = METRIC_BY_KEY["flight_time_s"], METRIC_BY_KEY["max_position_error_m"]
    pt = METRIC_BY_KEY["planning_time_s"]
    assert format_mean_spread(13.82, 2.176e-15, ft) == "13.82 ± 0"
    assert format_mean_spread(13.8249, 0.1234, ft) == "13.82 ± 0.12"
    assert format_mean_spread(0.04231, 0.00049, err) == "42.3 ± 0.5"
    assert format_mean_spread(0.04231, 0.00001, err) == "42.3 ± 0"
    assert format_mean_spread(0.002190, 0.000576, pt) == "2.190 ± 0.576"  # ms, four significant digits
    # a mean the metric's decimals round to zero keeps one significant digit, as the sentences do
    # (-0.04 mm, not 0), its spread with as many decimals; float noise is 0
    assert format_mean_spread(-0.00001, 0.0, err) == "-0.01 ± 0"
    assert format_mean_spread(-0.00004, 0.00002, err) == "-0.04 ± 0.02"
    assert format_mean_spread(-1e-12, 0.0, err) == "0 ± 0"
    assert format_mean_spread(float("nan"), float("nan"), err) == "–"


def test_colour_limits_have_a_floor() -> None:
    assert limits_with_floor(0.0420, 0.0425, 0.01) == pytest.approx((0.03725, 0.04725))
    assert limits_with_floor(0.01, 0.10, 0.01) == (0.01, 0.10)
    assert limits_with_floor(1.0, 2.0, None) == (1.0, 2.0)


def test_pareto_front_against_brute_force() -> None:
    rng = np.random.default_rng(0)
    x, y = rng.random(60), rng.random(60)
    front = pareto_front(x, y)
    brute = [not any((x[j] <= x[i] and y[j] <= y[i] and (x[j] < x[i] or y[j] < y[i])) for j in range(60))
             for i in range(60)]
    assert front.tolist() == brute
    # with tolerances: a point slower by 1 s that is only 0.2 mm better is not on the front
    f = pareto_front([10.0, 11.0, 20.0], [0.050, 0.0498, 0.030], tol_x=0.05, tol_y=0.001)
    assert f.tolist() == [True, False, True]
    assert pareto_front([1.0, 1.0 + 1e-3], [1.0, 1.0 + 1e-3], 0.01, 0.01).any()  # never empty
    assert not pareto_front([np.nan], [1.0]).any()


# ------------------------------------------------------------------------------------------ figures


def _legend_pairs(fig) -> list[tuple[str, str, str]]:
    out = []
    for leg in fig.legends:
        for h, t in zip(leg.legend_handles, leg.get_texts()):
            if h.get_marker() not in (None, "None", "none", ""):
                out.append((t.get_text(), str(h.get_color()), str(h.get_marker())))
    return out


def test_figures_follow_what_varied(tmp_path: Path) -> None:
    one = analyse(runs_of(synthetic(tracking(), sweep={"accel": (1.0, 2.0, 3.0)})))
    names = [f.name for f in study_figures(one)]
    assert names == ["lines_vs_accel.png", "pareto_flight_time_vs_max_error.png"]  # one swept key: no heatmap
    assert one.heatmaps == ()
    two = analyse(runs_of(synthetic(tracking(), sweep={"margin": (0.2, 0.3), "accel": (1.0, 2.0, 3.0)})))
    names = [f.name for f in study_figures(two)]
    assert {"lines_vs_margin.png", "lines_vs_accel.png", "heatmap_max_position_error_margin_x_accel.png",
            "heatmap_position_rmse_margin_x_accel.png", "safety_min_clearance_vs_margin.png"} <= set(names)
    hm = two.heatmaps[0]
    assert (hm.y_key, hm.x_key) == ("margin", "accel")
    assert len(hm.panels) == 2 * 3 and hm.panels[0].mean.shape == (2, 3)
    # a swept key with one value gets no line plot, and nothing at all is swept: per-world strips
    flat = analyse(runs_of(synthetic(tracking(), sweep={"accel": (1.5,)})))
    assert [f.name for f in study_figures(flat)] == ["pareto_flight_time_vs_max_error.png", "runs_by_world.png"]


def test_pareto_front_names_few_of_many_coinciding_points(tmp_path: Path) -> None:
    # every point flies the same: all 40 of one category coincide on the front, one place to label
    def fn(cat, world, point, rep, extra):
        return {"max_position_error_m": 0.03 + 0.01 * (cat == "b"), "flight_time_s": 20.0 + (cat == "b")}
    a = analyse(runs_of(synthetic(fn, worlds=("w1",), repeats=1,
                                  sweep={"accel": tuple(0.5 + 0.25 * i for i in range(8)),
                                         "margin": (0.1, 0.2, 0.3, 0.4, 0.5)})))
    fig = plot_pareto(a)
    texts = [t.get_text() for ax in fig.axes for t in ax.texts]
    assert len(texts) == 1 and texts[0].count("|") == MAX_FRONT_LABELS - 1
    assert texts[0].endswith(f"(+{40 - MAX_FRONT_LABELS} more)")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # matplotlib warns when the layout collapses
        save_figure(fig, tmp_path / "p.png", dpi=60)


def test_pareto_labels_name_the_category_and_one_flight_time_draws_no_front() -> None:
    # a (both accelerations) and b at accel 1 coincide: one place, each named; b alone is fastest at accel 2
    def fn(cat, world, point, rep, extra):
        fast = cat == "b" and point["accel"] == 2.0
        return {"max_position_error_m": 0.03 + 0.02 * fast, "flight_time_s": 20.0 - 5.0 * fast}

    a = analyse(runs_of(synthetic(fn, worlds=("w1",), repeats=1)))
    texts = sorted(t.get_text() for ax in plot_pareto(a).axes for t in ax.texts)
    assert texts == ["a: 1 | a: 2 | b: 1", "b: 2"]  # a flies both accelerations alike
    same = analyse(runs_of(synthetic(lambda **kw: {"max_position_error_m": 0.03 + 0.01 * kw["point"]["accel"],
                                                    "flight_time_s": 20.0}, worlds=("w1",), repeats=1)))
    assert same.pareto is None and not any(f.name.startswith("pareto") for f in study_figures(same))
    # one flight time per world, different between worlds: still nothing to trade in any panel
    per_world = analyse(runs_of(synthetic(lambda **kw: {"max_position_error_m": 0.03 + 0.01 * kw["point"]["accel"],
                                                         "flight_time_s": 10.0 + int(kw["world"][1:])},
                                          worlds=("w1", "w2"), repeats=1, cats=("a", "b"))))
    assert per_world.design.panels == ("w1", "w2") and per_world.pareto is None


def test_heatmap_scale_does_not_stretch_a_sub_millimetre_difference() -> None:
    def fn(cat, world, point, rep, extra):  # cells differ by at most 0.5 mm
        return {"max_position_error_m": 0.042 + 0.0005 * (point["margin"] == 0.3) * (point["accel"] == 2.0)}

    a = analyse(runs_of(synthetic(fn, sweep={"margin": (0.2, 0.3), "accel": (1.0, 2.0)})))
    hm = next(h for h in a.heatmaps if h.metric == "max_position_error_m")
    assert hm.data_span == pytest.approx(0.0005) and hm.limits[1] - hm.limits[0] == pytest.approx(0.01)
    assert hm.floored
    fig = next(f.figure for f in study_figures(a) if f.name.startswith("heatmap_max_position"))
    texts = {t.get_text() for ax in fig.axes for t in ax.texts}
    assert {"42.0", "42.5"} <= texts  # the values are printed in the cells, in mm
    cbar = fig.axes[-1]
    assert "scale widened to 10 mm" in cbar.get_ylabel()


@pytest.mark.parametrize("n_cats", [2, 7, 12])
def test_categories_are_distinguishable_in_every_figure(n_cats: int) -> None:
    cats = tuple(f"p{i}" for i in range(n_cats))
    recs = synthetic(tracking(better="p0"), key="planner", cats=cats, fixed={"trajectory": "minsnap"},
                     sweep={"margin": (0.2, 0.3), "time_limit_s": (0.25, 1.0)}, repeats=2)
    for r in recs:  # the planners differ in flight time too: a trade-off for the Pareto figure
        r.metrics["flight_time_s"] += 0.1 * cats.index(r.params["planner"])
    a = analyse(runs_of(recs))
    styles = category_styles(a.design)
    assert len({(s.colour, s.marker) for s in styles.values()}) == n_cats
    figs = study_figures(a)
    assert {f.name for f in figs} >= {"lines_vs_margin.png", "lines_vs_time_limit_s.png",
                                      "pareto_flight_time_vs_max_error.png", "safety_min_clearance_vs_margin.png"}
    for f in figs:
        if f.name.startswith("heatmap_"):  # one panel per category, titled by it
            titles = {ax.get_title().split(",")[0] for ax in f.figure.axes if ax.get_title()}
            assert set(cats) <= titles
            continue
        pairs = [p for p in _legend_pairs(f.figure) if p[0] in cats]
        assert [p[0] for p in pairs] == list(cats), f.name
        assert len({p[1:] for p in pairs}) == n_cats, f.name
        panel_titles = [ax.get_title() for ax in f.figure.axes if ax.get_title()]
        assert {"w1", "w2", "w3"} <= set(panel_titles), f.name  # a panel per world, not pooled


def test_sixty_categories_have_sixty_styles_and_a_colour_returns_with_another_shape() -> None:
    from quadopt.studies.report_stats import StudyDesign
    cats = tuple(f"c{i}" for i in range(60))
    design = StudyDesign(compared_keys=("planner",), panel_key=None, numeric_keys=(), values={}, fixed={},
                         categories=cats, panels=(None,))
    styles = category_styles(design)
    assert len({(s.colour, s.marker) for s in styles.values()}) == 60
    # 20 colours; a colour comes back every 20 categories with another shape, not the neighbouring one
    assert len({styles[f"c{i}"].colour for i in range(20)}) == 20
    assert styles["c0"].colour == styles["c20"].colour and styles["c0"].marker == "o"
    assert styles["c20"].marker not in ("o", "s")


def test_a_row_of_line_plots_shares_its_y_scale() -> None:
    # planning time spans decades in w1 only: every world's panel of that row is on a log axis
    def fn(cat, world, point, rep, extra):
        m = tracking()(cat, world, point, rep, extra)
        m["planning_time_s"] = (1e-3 if cat == "a" else 1.0) if world == "w1" else 0.010 + 0.001 * (cat == "b")
        return m
    a = analyse(runs_of(synthetic(fn, key="planner", fixed={"trajectory": "minsnap"})))
    lp = next(p for p in a.line_plots if "planning_time_s" in p.metrics)
    from quadopt.studies.report_figures import plot_lines
    fig = plot_lines(a, lp)
    row = lp.metrics.index("planning_time_s")
    axes = [ax for ax in fig.axes if ax.get_subplotspec() is not None
            and ax.get_subplotspec().rowspan.start == row]
    assert len(axes) == 3 and {ax.get_yscale() for ax in axes} == {"log"}


def test_a_line_per_category_and_held_value_with_the_repeat_spread() -> None:
    recs = synthetic(tracking(noise=0.002, seed=4), sweep={"margin": (0.2, 0.3), "accel": (1.0, 2.0, 3.0)})
    a = analyse(runs_of(recs))
    lp = next(p for p in a.line_plots if p.x_key == "accel")
    assert lp.held_keys == ("margin",) and lp.pooled_keys == ()
    series = lp.series["max_position_error_m"]
    assert len(series) == 2 * 3 * 2  # categories x worlds x margins
    s = next(x for x in series if x.category == "b" and x.panel == "w2" and x.held == (("margin", 0.3),))
    v = [r.metrics["max_position_error_m"] for r in recs if r.params["trajectory"] == "b"
         and r.params["world"] == "w2" and r.params["margin"] == 0.3 and r.params["accel"] == 2.0]
    st = s.stats[s.x.index(2.0)]
    assert st.n == 3 and st.mean == pytest.approx(np.mean(v)) and (st.min, st.max) == (min(v), max(v))


# ------------------------------------------------------------------------------------------ the whole report


def test_runs_csv_blanks_another_plugins_own_parameter(tmp_path: Path) -> None:
    """``controller_params.mpc.horizon_s`` is part of every point (ids and pairs stay aligned) but
    reaches only mpc's missions: se3's rows leave it empty."""
    recs = synthetic(tracking(), key="controller", cats=("se3", "mpc"),
                     fixed={"planner": "astar", "controller_params.mpc.horizon_s": 0.5})
    write_study_report(write_folder(tmp_path, recs))
    rows = list(csv.DictReader(open(tmp_path / "runs.csv", encoding="utf-8")))
    got = {(r["controller"], r["controller_params.mpc.horizon_s"]) for r in rows}
    assert got == {("se3", ""), ("mpc", "0.5")}


def test_report_of_a_synthetic_folder(tmp_path: Path) -> None:
    recs = synthetic(tracking(better="a", gap=0.01), sweep={"margin": (0.2, 0.3), "accel": (1.0, 2.0)})
    (tmp_path / "tracking_error_margin_accel.png").write_bytes(b"old")  # a figure of the old report
    paths = write_study_report(write_folder(tmp_path, recs))
    names = [p.name for p in paths]
    assert names[:2] == ["runs.csv", "summary.md"] and not (tmp_path / "tracking_error_margin_accel.png").exists()
    assert all(p.is_file() and p.stat().st_size > 0 for p in paths)
    rows = list(csv.DictReader(open(tmp_path / "runs.csv", encoding="utf-8")))
    assert len(rows) == len(recs)
    assert {"run_id", "trajectory", "margin", "accel", "max_horizontal_error_m"} <= set(rows[0])
    md = (tmp_path / "summary.md").read_text(encoding="utf-8")
    assert "- **max 3-D position error** (lower is better): `a` wins, lower than `b`" in md
    assert "## Pooled by trajectory" in md and "## By world and trajectory" in md
    head = next(line for line in md.splitlines() if line.startswith("| trajectory |"))
    cols = [c.strip() for c in head.strip("|").split("|")]
    assert cols[:3] == ["trajectory", "runs", "successful runs"]
    assert {"max 3-D position error [mm], mean ± SD", "max x/y position error [mm], mean ± SD",
            "min clearance [mm], mean ± SD", "min clearance [mm], lowest", "flight time [s], mean ± SD"} <= set(cols)
    # the x/y column holds the horizontal error, not the 3-D one
    pooled = md.split("## Pooled by trajectory")[1]
    row_a = next(line for line in pooled.splitlines() if line.startswith("| a |"))
    cells = dict(zip(cols, (c.strip() for c in row_a.strip("|").split("|"))))
    a3d = [r.metrics["max_position_error_m"] for r in recs if r.params["trajectory"] == "a"]
    axy = [r.metrics["max_horizontal_error_m"] for r in recs if r.params["trajectory"] == "a"]
    assert cells["max 3-D position error [mm], mean ± SD"].startswith(f"{1000 * np.mean(a3d):.1f} ± ")
    assert cells["max x/y position error [mm], mean ± SD"].startswith(f"{1000 * np.mean(axy):.1f} ± ")
    assert cells["successful runs"] == "36 (100 %)"  # 3 worlds x 2 margins x 2 accels x 3 repeats
    assert md.count("\n| ") < 40  # tables per category, not a row per parameter point (72 points)
    for p in paths[2:]:
        assert f"]({p.name})" in md


def test_a_read_only_study_folder_is_said_as_such_before_the_records_are_opened(tmp_path: Path) -> None:
    from conftest import read_only

    (tmp_path / "s").mkdir()
    folder = write_folder(tmp_path / "s", synthetic(tracking()))
    with read_only(folder), pytest.raises(StudyError, match="not writable"):
        write_study_report(folder)
    assert not (folder / "summary.md").exists()


def test_failed_runs_are_listed(tmp_path: Path) -> None:
    recs = synthetic(tracking(), status_fn=lambda cat, rep, **kw: "no_path" if cat == "b" and rep == 1 else "success")
    for r in recs:
        if r.status != "success":
            r.metrics = {}
            r.message = "no path | blocked"
    write_study_report(write_folder(tmp_path, recs))
    md = (tmp_path / "summary.md").read_text(encoding="utf-8")
    assert "## Runs that did not succeed" in md and md.count("| no_path | no path \\| blocked |") == 6  # escaped


def test_study_report_writes_csv_summary_and_figures(tmp_path: Path) -> None:
    """A real, small study (moved here from test_study_runner): two generators, two swept keys."""
    from quadopt.studies.runner import run_study
    from quadopt.studies.spec import spec_from_mapping

    data = {"study": {"name": "small", "worlds": ["maze1"], "planners": ["astar"],
                      "trajectories": ["bangbang", "minsnap"], "repeats": 2, "seed": 7},
            "sweep": {"margin": [0.2, 0.3], "accel": [1.0, 2.0]}, "plant": {"mocap_noise_m": 0.0005}}
    spec = spec_from_mapping(data, source="<test>")
    run_study(spec, tmp_path, workers=0, progress=False)
    paths = write_study_report(tmp_path)
    names = {p.name for p in paths}
    assert {"runs.csv", "summary.md", "lines_vs_margin.png", "lines_vs_accel.png",
            "heatmap_max_position_error_margin_x_accel.png", "pareto_flight_time_vs_max_error.png",
            "safety_min_clearance_vs_margin.png"} <= names
    rows = list(csv.DictReader(open(tmp_path / "runs.csv", encoding="utf-8")))
    assert len(rows) == spec.n_runs == 16
    for col in ("run_id", "status", "world", "trajectory", "margin", "accel", "plant.mocap_noise_m", "seed",
                "position_rmse_m", "max_position_error_m", "flight_time_s", "mae_pct.z", "velocity_mae_pct.x",
                "wall_time_s", "host", "quadopt_version"):
        assert col in rows[0], col
    md = (tmp_path / "summary.md").read_text(encoding="utf-8")
    assert "| bangbang | 8 | 8 (100 %) |" in md and "| minsnap | 8 | 8 (100 %) |" in md
    assert "### trajectory" in md and "**max 3-D position error**" in md
    for p in paths:
        assert p.stat().st_size > 0


MODULES = ["quadopt.studies.report", "quadopt.studies.report_stats", "quadopt.studies.report_figures"]


@pytest.mark.parametrize("modname", MODULES)
def test_public_functions_document_their_arguments(modname: str) -> None:
    mod = importlib.import_module(modname)
    assert mod.__doc__
    missing = []
    for name, obj in vars(mod).items():
        if name.startswith("_") or getattr(obj, "__module__", None) != mod.__name__:
            continue
        if not obj.__doc__:
            missing.append(f"{name}: no docstring")
        elif inspect.isfunction(obj):
            for p in inspect.signature(obj).parameters:
                if p not in obj.__doc__:
                    missing.append(f"{name}: argument {p!r} undocumented")
    assert not missing, "\n".join(missing)


# ------------------------------------------------------------------------------------------ trends against swept values


def _trend_recs(slope: float, noise: float, world_offset: float = 5.0, n_rep: int = 3) -> list[Rec]:
    """max x/y error = world offset + slope * accel + noise; flight time constant per world."""
    rng = np.random.default_rng(0)
    offsets = {"w1": 0.0, "w2": world_offset, "w3": 2 * world_offset}

    def fn(cat, world, point, rep, extra):
        e = 0.05 + 0.01 * offsets[world] + slope * point["accel"] + noise * rng.standard_normal()
        return {"max_horizontal_error_m": e, "flight_time_s": 10.0 + offsets[world]}

    return synthetic(fn, cats=("a", "b"), sweep={"accel": (1.0, 2.0, 3.0, 4.0)}, repeats=n_rep)


def test_a_trend_is_read_within_worlds_and_its_direction_follows_the_slope() -> None:
    from quadopt.studies.report_stats import Direction, trends

    for slope, want in ((0.01, Direction.RISES), (-0.01, Direction.FALLS), (0.0, Direction.NO_SIGNIFICANT_TREND)):
        runs = runs_from_records(_trend_recs(slope, noise=0.002))
        t = {x.metric: x for x in trends(runs, study_design(runs), list(METRIC_BY_KEY.values())) if x.category == "a"}
        assert t["max_horizontal_error_m"].direction is want, (slope, t["max_horizontal_error_m"])
        assert t["flight_time_s"].direction is Direction.CONSTANT  # differs between worlds only
    # the world offsets (0.05 m between worlds) dwarf the slope; over cells (repeats averaged),
    # centred per world, rho is scipy's Spearman of the centred cell means
    runs = runs_from_records(_trend_recs(0.01, noise=0.002))
    t = next(t for t in trends(runs, study_design(runs), list(METRIC_BY_KEY.values()))
             if t.metric == "max_horizontal_error_m" and t.category == "a")
    runs = [r for r in runs if r.params["trajectory"] == "a"]
    cells: dict = {}
    for r in runs:
        cells.setdefault((r.params["world"], r.params["accel"]), []).append(r.metrics["max_horizontal_error_m"])
    keys = sorted(cells)
    x = np.array([a for _, a in keys])
    y = np.array([np.mean(cells[k]) for k in keys])
    w = np.array([wd for wd, _ in keys])
    yc = y - np.array([y[w == v].mean() for v in w])
    assert t.n_cells == 12 and t.n_runs == 36
    assert t.rho == pytest.approx(sps.spearmanr(x, yc).statistic)
    assert t.rho > 0.9 > sps.spearmanr(x, y).statistic
    assert t.means == pytest.approx(tuple(float(np.mean(y[x == a])) for a in (1.0, 2.0, 3.0, 4.0)))


def test_repeats_are_not_independent_evidence() -> None:
    """One world, four values, three identical repeats: rho = 1, but the within-block permutation p of
    4 ordered values is at best 2/4! = 0.083 (above alpha: no test is run and the report says it could
    not be), not the asymptotic p of 12 'independent' runs."""
    from quadopt.studies.report_stats import Direction, trends

    recs = synthetic(lambda cat, world, point, rep, extra: {"max_horizontal_error_m": 0.01 * point["accel"]},
                     worlds=("w1",), sweep={"accel": (1.0, 2.0, 3.0, 4.0)}, repeats=3)
    runs = runs_from_records(recs)
    t = next(t for t in trends(runs, study_design(runs), [METRIC_BY_KEY["max_horizontal_error_m"]]))
    assert t.n_cells == 4 and t.smallest_p == pytest.approx(2 / 24)
    assert t.direction is Direction.TOO_FEW_ORDERS and not t.tested


def test_unbalanced_blocks_show_the_within_block_direction() -> None:
    """w1 sits 0.5 m above w2 and is flown only at the low values: raw means would fall with accel,
    the within-world trend (and the adjusted means shown) rise."""
    from quadopt.studies.report_stats import Direction, trends

    def fn(cat, world, point, rep, extra):
        return {"max_horizontal_error_m": (0.5 if world == "w1" else 0.0) + 0.01 * point["accel"] + 1e-4 * rep}

    recs = [r for r in synthetic(fn, worlds=("w1", "w2", "w3"), sweep={"accel": (1.0, 2.0, 3.0, 4.0)}, repeats=2)
            if not (r.params["world"] == "w1" and r.params["accel"] > 2.0)]
    runs = runs_from_records(recs)
    t = next(t for t in trends(runs, study_design(runs), [METRIC_BY_KEY["max_horizontal_error_m"]])
             if t.category == "a")
    raw = [np.mean([r.metrics["max_horizontal_error_m"] for r in recs if r.params["trajectory"] == "a"
                    and r.params["accel"] == a]) for a in (1.0, 4.0)]
    assert raw[0] > raw[1]  # pooled means fall: worlds, not accel
    assert t.direction is Direction.RISES and t.means[-1] > t.means[0]
    assert t.means[-1] - t.means[0] == pytest.approx(0.03, abs=1e-3)


def test_a_trend_says_when_the_fit_fills_in_cells_without_a_value() -> None:
    from quadopt.studies.report_stats import Direction, trends
    recs = _trend_recs(0.01, noise=0.002)
    full = runs_from_records(recs)
    t = next(t for t in trends(full, study_design(full), [METRIC_BY_KEY["max_horizontal_error_m"]])
             if t.category == "a")
    assert (t.n_grid_cells, t.n_filled, t.direction) == (12, 0, Direction.RISES)
    assert "fills" not in trend_sentence(t)
    # every run of category a at accel 4 in w1 failed: that cell has no value, its mean is the fit's
    for r in recs:
        if r.params["trajectory"] == "a" and r.params["world"] == "w1" and r.params["accel"] == 4.0:
            r.status = "collision"
    holed = runs_from_records(recs)
    t = next(t for t in trends(holed, study_design(holed), [METRIC_BY_KEY["max_horizontal_error_m"]])
             if t.category == "a")
    assert (t.n_grid_cells, t.n_cells, t.n_filled) == (12, 11, 1)
    assert "of the 12 cells of its blocks and values, 1 has no value and the additive fit fills it in" \
        in trend_sentence(t)
    # one block: a value nobody has stays without a mean, and nothing is said to be filled in
    one = [r for r in recs if r.params["world"] == "w1"]
    runs = runs_from_records(one)
    t = next(t for t in trends(runs, study_design(runs), [METRIC_BY_KEY["max_horizontal_error_m"]])
             if t.category == "a")
    assert math.isnan(t.means[-1]) and (t.n_grid_cells, t.n_cells, t.n_filled) == (4, 3, 0)
    assert "fills" not in trend_sentence(t)


def test_small_changes_one_value_and_too_few_cells_are_not_called_trends(tmp_path: Path) -> None:
    from quadopt.studies.report import trend_cell, trend_section
    from quadopt.studies.report_stats import Direction, trends

    tiny = runs_from_records(_trend_recs(1e-5, noise=0.0))  # significant, 30 um over the sweep: under 1 mm
    t = next(t for t in trends(tiny, study_design(tiny), [METRIC_BY_KEY["max_horizontal_error_m"]]))
    assert t.direction is Direction.BELOW_TOLERANCE and "within the metric's 1.0 mm tolerance" in trend_cell(t)
    few = runs_from_records(_trend_recs(0.01, 0.002, n_rep=1)[:3])
    assert all(t.direction in (Direction.TOO_FEW_CELLS, Direction.CONSTANT, Direction.ONE_VALUE)
               for t in analyse(few).trends)
    one = [r for r in _trend_recs(0.01, 0.002) if r.params["trajectory"] == "a" or r.params["accel"] == 1.0]
    runs = runs_from_records(one)
    t = next(t for t in trends(runs, study_design(runs), [METRIC_BY_KEY["max_horizontal_error_m"]])
             if t.category == "b")
    assert t.direction is Direction.ONE_VALUE and trend_cell(t) == "flown at one accel only"
    text = "\n".join(trend_section(analyse(runs_from_records(_trend_recs(0.01, 0.002)))))
    assert "| a | max x/y position error [mm] |" in text and re.search(r"\*\*rises\*\* by (29|30)\.\d mm", text)
    assert "- `a`: max x/y position error rises with accel (" in text
    text = "\n".join(trend_section(analyse(runs_from_records(_trend_recs(-0.01, 0.002)))))
    assert "**falls**" in text and "falls with accel" in text and "**rises**" not in text


def test_trends_that_cannot_be_tested_are_not_called_absent() -> None:
    """One world and three values: three cells, no test; the section says so rather than "no
    metric moves". Two values in two worlds: a test could reach p = 0.5 at best, so none is run."""
    rise = lambda cat, world, point, rep, extra: {"max_horizontal_error_m": 0.01 * point["lat"] + 1e-5 * rep}  # noqa: E731
    recs = synthetic(rise, worlds=("w1",), sweep={"lat": (0.0, 0.015, 0.03)})
    md = render_summary(analyse(runs_of(recs)), {"name": "x"}, recs)
    assert "No trend against lat could be tested" in md and "No metric moves significantly with lat" not in md
    recs2 = synthetic(rise, worlds=("w1", "w2"), sweep={"lat": (0.0, 0.03)})
    a2 = analyse(runs_of(recs2))
    t = next(t for t in a2.trends if t.metric == "max_horizontal_error_m")
    assert t.direction is Direction.TOO_FEW_ORDERS and t.smallest_p == pytest.approx(0.5)
    assert "smallest possible p = 0.500" in render_summary(a2, {"name": "x"}, recs2)


def test_success_rate_has_a_trend() -> None:
    """Success falls from every run to none as the swept latency grows, in three worlds."""
    lats = (0.0, 0.05, 0.1, 0.15, 0.2)
    recs = synthetic(lambda **kw: {"max_position_error_m": 0.05}, worlds=("w1", "w2", "w3"), sweep={"lat": lats},
                     status_fn=lambda cat, world, point, rep, extra: "success" if point["lat"] < 0.12 else "collision")
    a = analyse(runs_of(recs))
    t = next(t for t in a.trends if t.metric == "success_rate" and t.category == "a")
    assert t.direction is Direction.FALLS and t.means[0] == pytest.approx(1.0) and t.means[-1] == pytest.approx(0.0)
    assert "success rate falls with lat" in render_summary(a, {"name": "x"}, recs)


def test_flights_inside_their_margin_are_listed() -> None:
    def fn(cat, world, point, rep, extra):
        m = tracking()(cat, world, point, rep, extra)
        m["margin"] = 0.3
        if cat == "b" and world == "w1":
            m["min_clearance_m"] = 0.187
            m["warnings"] = ["the flight came 0.187 m from an obstacle or bound, inside the 0.3 m safety margin"]
        return m

    recs = synthetic(fn)
    md = render_summary(analyse(runs_of(recs)), {"name": "x"}, recs)
    section = md.split("## Flights inside their safety margin")[1].split("\n## ")[0]
    assert "6 of the 36 successful runs" in section  # b in w1: 2 accels x 3 repeats
    assert section.count("| 300.0 | 187.0 |") == 6 and "| margin [mm] | min clearance [mm] |" in section
    assert "## Flights inside their safety margin" not in render_summary(
        analyse(runs_of(synthetic(tracking()))), {"name": "x"}, synthetic(tracking()))


def test_runs_on_a_generators_fallback_are_listed() -> None:
    why = "no stage gave a verified trajectory: the minimum-snap initial guess is returned"

    def fn(cat, world, point, rep, extra):
        m = tracking()(cat, world, point, rep, extra)
        m["trajectory_fallback"] = cat == "a" and point["accel"] == 2.0 and rep == 0
        if m["trajectory_fallback"]:
            m["warnings"] = [f"generation: a returned its fallback: {why}"]
        return m

    recs = synthetic(fn)
    md = render_summary(analyse(runs_of(recs)), {"name": "x"}, recs)
    section = md.split("## Runs whose generator returned its fallback")[1].split("\n## ")[0]
    assert "3 of the 36 runs flew the fallback trajectory of their generator (`a`)" in section  # one per world
    assert section.count(f"| {why} |") == 3
    assert "fallback" not in render_summary(analyse(runs_of(synthetic(tracking()))), {"name": "x"},
                                            synthetic(tracking()))


def test_yes_no_categories_are_named_by_their_key() -> None:
    recs = synthetic(tracking(better=True), key="controller_params.feedforward", cats=(True, False))
    a = analyse(runs_of(recs))
    assert a.design.categories == ("feedforward=True", "feedforward=False")
    assert {g.label for g in a.pooled["controller_params.feedforward"]} == {"feedforward=True", "feedforward=False"}
    err = next(c for c in a.comparisons["controller_params.feedforward"] if c.metric == "max_position_error_m")
    assert err.winner == "feedforward=True" and "`feedforward=True` wins" in comparison_sentence(err)


def test_the_smallest_trend_p_is_the_share_of_the_most_extreme_orders() -> None:
    """Brute force over every within-block order, for unequal blocks and tied metric values."""
    from itertools import permutations

    from quadopt.studies.report_stats import smallest_trend_p

    rng = np.random.default_rng(5)
    for _ in range(60):
        sizes = rng.integers(1, 5, rng.integers(1, 4))
        blocks = np.repeat(np.arange(sizes.size), sizes)
        xr = sps.rankdata(rng.permutation(blocks.size) + 0.0)
        yr = sps.rankdata(rng.integers(0, 3, blocks.size) if rng.random() < 0.5 else rng.random(blocks.size))

        def rho(x: np.ndarray, y: np.ndarray = yr) -> float:
            xc, yc = x - x.mean(), y - y.mean()
            den = np.sqrt((xc * xc).sum() * (yc * yc).sum())
            return float(xc @ yc / den) if den > 0 else 0.0

        groups = [np.flatnonzero(blocks == b) for b in range(sizes.size)]
        values = []
        for combo in product(*(permutations(xr[g]) for g in groups)):
            x = xr.copy()
            for g, perm in zip(groups, combo):
                x[g] = perm
            values.append(abs(rho(x)))
        values = np.asarray(values)
        want = float(np.mean(values >= values.max() - 1e-12))
        assert smallest_trend_p(blocks, xr, yr) == pytest.approx(want), (sizes, yr)


def test_a_trend_the_holm_correction_leaves_no_chance_is_untested() -> None:
    """Three values in three worlds: alone a test could reach 2/216 = 0.009, but with eight
    categories Holm multiplies that by 8 (0.074 > 0.05): none is run, and the report says why."""
    def rise(cat, world, point, rep, extra):
        return {"max_horizontal_error_m": 0.01 * point["accel"] * (1 + 0.1 * int(cat[1:]))}

    recs = synthetic(rise, cats=tuple(f"g{i}" for i in range(8)), sweep={"accel": (1.0, 2.0, 3.0)}, repeats=1)
    a = analyse(runs_of(recs))
    ts = [t for t in a.trends if t.metric == "max_horizontal_error_m"]
    assert len(ts) == 8 and all(t.direction is Direction.TOO_FEW_ORDERS and t.n_corrected == 8 for t in ts)
    assert ts[0].smallest_p == pytest.approx(8 * 2 / 216)
    md = render_summary(a, {"name": "x"}, recs)
    assert "after the Holm correction over 8 categories = 0.074" in md
    assert "No trend against accel could be tested" in md
    two = analyse(runs_of(synthetic(rise, cats=("g0", "g1"), sweep={"accel": (1.0, 2.0, 3.0)}, repeats=1)))
    assert {t.direction for t in two.trends if t.metric == "max_horizontal_error_m"} == {Direction.RISES}


def test_pooled_table_says_what_its_spread_covers() -> None:
    one = synthetic(tracking(), worlds=("w1",))
    md = render_summary(analyse(runs_of(one)), {"name": "x"}, one)
    assert "The SD includes the differences between accel." in md and "per world" not in md
    three = synthetic(tracking())
    md = render_summary(analyse(runs_of(three)), {"name": "x"}, three)
    assert "The SD includes the differences between worlds and accel (per world below)." in md


def test_the_margin_and_resolution_a_world_file_set_are_shown() -> None:
    def fn(cat, world, point, rep, extra):
        m = tracking()(cat, world, point, rep, extra)
        m["margin"] = 0.25 if world == "w2" else 0.3
        m["resolution"] = [0.1, 0.1, 0.1] if world == "w2" else [0.125, 0.125, 0.125]
        return m
    recs = synthetic(fn)
    md = render_summary(analyse(runs_of(recs)), {"name": "x"}, recs)
    assert ("- flown on, from the world files or the defaults: margin w1 0.3 m, w2 0.25 m, w3 0.3 m; "
            "resolution w1 0.125 m, w2 0.1 m, w3 0.125 m") in md
    fixed = synthetic(fn, fixed={"planner": "astar", "margin": 0.3, "resolution": 0.125})
    assert "flown on" not in render_summary(analyse(runs_of(fixed)), {"name": "x"}, fixed)


def test_a_value_where_every_run_of_a_category_failed_is_marked_in_the_line_plot() -> None:
    from quadopt.studies.report_figures import plot_lines

    recs = synthetic(lambda cat, world, point, rep, extra: {"max_position_error_m": 0.05 * point["accel"]},
                     status_fn=lambda cat, world, point, rep, extra:
                     "collision" if cat == "b" and point["accel"] == 2.0 else "success")
    for r in recs:
        if r.status != "success":
            r.metrics = {}
    a = analyse(runs_of(recs))
    lines = {(s.category, s.panel): s for s in a.line_plots[0].series["max_position_error_m"]}
    assert lines["b", "w1"].x == (1.0,) and lines["b", "w1"].empty == (2.0,) and lines["a", "w1"].empty == ()
    fig = plot_lines(a, a.line_plots[0])
    assert "×: no value there" in " ".join(fig._suptitle.get_text().split())
    ok = analyse(runs_of(synthetic(lambda **kw: {"max_position_error_m": 0.05})))
    assert "×" not in plot_lines(ok, ok.line_plots[0])._suptitle.get_text()


def test_a_point_where_some_runs_failed_is_marked_and_never_on_the_pareto_front() -> None:
    """b at accel 3 is the fastest, and its surviving runs the most accurate, but 2 of its 3 runs
    collide: it is hollow in the line plot and the Pareto scatter, never on the front, and its
    heatmap cell says 1/3 ok."""
    from quadopt.studies.report_figures import plot_heatmap, plot_lines

    def fn(cat, world, point, rep, extra):
        fast = cat == "b" and point["accel"] == 3.0
        return {"max_position_error_m": 0.01 if fast else 0.03 + 0.01 * point["accel"],
                "flight_time_s": 20.0 / point["accel"] - (1.0 if cat == "b" else 0.0)}

    recs = synthetic(fn, worlds=("w1",), sweep={"accel": (1.0, 2.0, 3.0), "margin": (0.2, 0.3)},
                     status_fn=lambda cat, world, point, rep, extra:
                     "collision" if cat == "b" and point["accel"] == 3.0 and rep > 0 else "success")
    a = analyse(runs_of(recs))
    partial = [q for q in a.pareto.points if q.category == "b" and dict(q.point)["accel"] == 3.0]
    assert len(partial) == 2 and all(q.success_rate == pytest.approx(1 / 3) and not q.on_front for q in partial)
    # the front is that of the points whose runs all succeeded, by brute force
    whole = [q for q in a.pareto.points if q.success_rate == 1.0]
    brute = {(q.category, q.point) for q in whole
             if not any(o.x <= q.x and o.y <= q.y and (o.x < q.x or o.y < q.y) for o in whole)}
    assert {(q.category, q.point) for q in a.pareto.points if q.on_front} == brute
    assert "hollow: some runs of the point failed" in " ".join(plot_pareto(a)._suptitle.get_text().split())
    lp = next(p for p in a.line_plots if p.x_key == "accel")
    line = next(x for x in lp.series["max_position_error_m"] if x.category == "b" and x.held == (("margin", 0.2),))
    assert line.incomplete == (3.0,) and line.stats[line.x.index(3.0)].n == 1
    assert all(x.incomplete == () for x in lp.series["max_position_error_m"] if x.category == "a")
    assert "hollow: some runs there failed" in " ".join(plot_lines(a, lp)._suptitle.get_text().split())
    hm = next(h for h in a.heatmaps if h.metric == "max_position_error_m")
    b = next(p for p in hm.panels if p.category == "b")
    assert (hm.y_key, hm.x_key) == ("accel", "margin")
    assert b.n_runs.tolist() == [[3, 3]] * 3 and b.n_success.tolist() == [[3, 3], [3, 3], [1, 1]]
    texts = [t.get_text() for ax in plot_heatmap(a, hm).axes for t in ax.texts]
    assert sum("1/3 ok" in t for t in texts) == 2 and not any("3/3" in t for t in texts)
    ok = analyse(runs_of(synthetic(fn, worlds=("w1",), sweep={"accel": (1.0, 2.0, 3.0)})))
    assert "hollow" not in plot_pareto(ok)._suptitle.get_text()


def test_a_trend_p_value_is_never_below_what_the_orders_allow() -> None:
    """Three values in three blocks: 216 orders, the best two-sided p is 2/216; the sampled
    permutations (9999) must not report less."""
    from quadopt.studies.report_stats import trends

    recs = synthetic(lambda cat, world, point, rep, extra: {"min_clearance_m": 0.1 + point["margin"]},
                     cats=("a",), sweep={"margin": (0.15, 0.25, 0.35)}, repeats=1)
    runs = runs_from_records(recs)
    t = next(t for t in trends(runs, study_design(runs), [METRIC_BY_KEY["min_clearance_m"]]))
    assert t.smallest_p == pytest.approx(2 / 216) and t.p_value >= t.smallest_p and t.tested


def test_every_category_mean_is_said_in_a_comparison_of_three() -> None:
    """c always collides: its 0 % success is said, not only the two that tie at 100 %."""
    recs = synthetic(tracking(), cats=("a", "b", "c"), worlds=("w1",), sweep={"accel": (1.0,)},
                     status_fn=lambda cat, world, point, rep, extra: "collision" if cat == "c" else "success")
    c, s = _verdict_and_sentence(recs, "success_rate")
    assert c.ranking[-1] == "c" and "Mean of the others: 0 % for `c`." in s
    c3, s3 = _verdict_and_sentence(synthetic(tracking(), cats=("a", "b", "c", "d")))
    assert c3.winner == "a" and "Means of the others:" in s3 and all(f"for `{x}`" in s3 for x in "bcd")
