"""The study report's figures, drawn from a computed :class:`~quadopt.studies.report_stats.StudyAnalysis`.

Each function formats one kind of figure data and returns a matplotlib :class:`~matplotlib.figure.Figure`
(no pyplot, no backend chosen), or None where it would be empty. Every compared category keeps
one colour *and* one marker in every figure (:func:`category_styles`); worlds are panels, never pooled.
"""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from quadopt.studies.report_stats import (
    METRIC_BY_KEY,
    SAFETY_KEY,
    Heatmap,
    LinePlot,
    MetricSpec,
    StudyAnalysis,
    StudyDesign,
    decimals_for,
    format_number,
    limits_with_floor,
    swept_text,
)

__all__ = ["CategoryStyle", "category_styles", "key_label", "plot_lines", "plot_heatmap", "plot_pareto",
           "plot_safety", "plot_strips", "StudyFigure", "study_figures"]

#: tab10, then tab20's light partners of its colours, written out so a style sheet cannot change
#: which colour a category gets: 20 colours before one repeats (with another marker).
COLOURS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22",
           "#17becf", "#aec7e8", "#ffbb78", "#98df8a", "#ff9896", "#c5b0d5", "#c49c94", "#f7b6d2", "#c7c7c7",
           "#dbdb8d", "#9edae5")
MARKERS = ("o", "s", "^", "D", "v", "P", "X", "*", "<", ">", "x")  # one round marker only
LINESTYLES = ("-", "--", ":", "-.")
MAX_FRONT_LABELS = 3  # swept points named at one place of the Pareto front; the rest are counted
#: Axis names of the swept keys the project knows; others show their key.
KEY_LABELS = {"margin": "safety margin [m]", "accel": "nominal acceleration [m/s²]",
              "time_limit_s": "planning time limit [s]", "resolution": "grid resolution [m]",
              "plant.mocap_latency_s": "motion-capture latency [s]", "plant.mocap_noise_m": "motion-capture noise [m]",
              "plant.mass_scale": "mass scale"}


@dataclass(frozen=True, slots=True)
class CategoryStyle:
    """How one compared category is drawn.

    Attributes:
        colour: matplotlib colour.
        marker: matplotlib marker.
    """

    colour: str
    marker: str


#: Width, inches, the legend takes at a figure's right (``loc="outside right upper"``) at the least.
_LEGEND_IN = 1.8


def _legend_width_in(handles: Sequence[Line2D]) -> float:
    """About the width of a legend of ``handles`` at 8 pt, inches: its longest label (about 17
    characters an inch) and the handle."""
    longest = max((len(str(h.get_label())) for h in handles), default=0)
    return max(_LEGEND_IN, longest / 17 + 0.7)


def _suptitle(fig: Figure, text: str, legend: float = _LEGEND_IN) -> None:
    """``fig``'s title, wrapped to the width left of the legend (``legend`` inches wide, 0 for none;
    about 11 characters an inch at 10 pt), so that a long title is neither cut at the figure's
    edges nor covered by the legend."""
    width = fig.get_figwidth() - legend - 0.2
    fig.suptitle(textwrap.fill(text, max(30, int(width * 11))), fontsize=10, x=0.1 / fig.get_figwidth(), ha="left")


def category_styles(design: StudyDesign) -> dict[str, CategoryStyle]:
    """A distinct (colour, marker) for each of ``design``'s categories, in their order."""
    # past the colours, each round of them shifts the markers by 5 more, so that neighbours in the
    # order differ in shape as well; unique for 120 categories
    return {c: CategoryStyle(COLOURS[i % len(COLOURS)],
                             MARKERS[(i + 5 * (i // len(COLOURS))) % len(MARKERS)])
            for i, c in enumerate(design.categories)}


def key_label(key: str) -> str:
    """The axis name of the swept key ``key``."""
    return KEY_LABELS.get(key, key)


def _panel_title(design: StudyDesign, panel: str | None) -> str:
    if panel is not None:
        return str(panel)
    return str(design.fixed["world"]) if "world" in design.fixed else "all worlds"


def _held_text(held: Sequence[tuple[str, float]]) -> str:
    return ", ".join(f"{k} {swept_text(v)}" for k, v in held)


def _scale_y(ax, metric: MetricSpec, values: Sequence[float]) -> None:
    """A log axis for a ``log_scale`` metric spanning over a decade, else a span of at least ``min_span``."""
    v = np.asarray([x for x in values if np.isfinite(x)], dtype=float)
    if metric.log_scale and v.size and v.min() > 0 and v.max() > 10 * v.min():
        ax.set_yscale("log")
        return
    lo, hi = ax.get_ylim()
    if metric.min_span is not None:
        lo2, hi2 = limits_with_floor(lo, hi, metric.shown(metric.min_span))
        if (lo2, hi2) != (lo, hi):
            ax.set_ylim(lo2, hi2)


def _hollow(marker: str, colour: str) -> dict[str, object]:
    """Keyword arguments of ``Axes.plot`` drawing ``marker`` hollow in ``colour`` (a point where some
    runs failed); an unfilled marker (x, +) is drawn faint instead."""
    from matplotlib.markers import MarkerStyle

    if MarkerStyle(marker).is_filled():
        return {"marker": marker, "markerfacecolor": "white", "markeredgecolor": colour}
    return {"marker": marker, "color": colour, "alpha": 0.35}


def _category_handles(design: StudyDesign, styles: dict[str, CategoryStyle], line: bool = True) -> list[Line2D]:
    return [Line2D([], [], color=styles[c].colour, marker=styles[c].marker, linestyle="-" if line else "none",
                   label=c) for c in design.categories]


def plot_lines(analysis: StudyAnalysis, plot: LinePlot) -> Figure:
    """``plot``'s metrics against its swept key: a row per metric, a column per world, a line per
    category (colour and marker; a line style per value of the other swept keys); points are the
    mean over the repeats, bars their min to max. ``analysis`` gives the design (categories, worlds)."""
    design = analysis.design
    styles = category_styles(design)
    rows, cols = len(plot.metrics), len(design.panels)
    leg = _legend_width_in(_category_handles(design, styles))
    fig = Figure(figsize=(3.6 * cols + leg, 2.5 * rows + 1.2), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False, sharex=True)
    held_combos = list(dict.fromkeys(s.held for ss in plot.series.values() for s in ss))
    xv = design.values[plot.x_key]
    # a small sideways offset per category, so that bars at one x do not hide each other
    step = 0.012 * (max(xv) - min(xv)) if len(design.categories) > 1 else 0.0
    dodge = {c: (k - (len(design.categories) - 1) / 2) * step for k, c in enumerate(design.categories)}
    ls_of = {h: LINESTYLES[i % len(LINESTYLES)] for i, h in enumerate(held_combos)}
    missing = failed = False
    for i, mk in enumerate(plot.metrics):
        m = METRIC_BY_KEY[mk]
        drawn: list[float] = []  # the row's values: one y scale (log or linear) for all its worlds
        for j, panel in enumerate(design.panels):
            ax = axes[i, j]
            for s in plot.series[mk]:
                if s.panel != panel:
                    continue
                st = styles[s.category]
                mean = np.array([m.shown(x.mean) for x in s.stats])
                lo = np.array([m.shown(x.min) for x in s.stats])
                hi = np.array([m.shown(x.max) for x in s.stats])
                spread = [np.maximum(mean - lo, 0.0), np.maximum(hi - mean, 0.0)]
                ax.errorbar(np.asarray(s.x) + dodge[s.category], mean, yerr=spread, color=st.colour,
                            marker=st.marker, linestyle=ls_of[s.held], markersize=5, capsize=3, linewidth=1.3)
                drawn.extend(lo)
                drawn.extend(hi)
                part = [k for k, x in enumerate(s.x) if x in s.incomplete]
                if part:  # some runs failed there: the mean is over the others, and the marker is hollow
                    failed = True
                    ax.plot(np.asarray(s.x)[part] + dodge[s.category], mean[part], linestyle="none", markersize=5,
                            zorder=5, **_hollow(st.marker, st.colour))
                empty = [x + dodge[s.category] for x in s.empty]
                if empty:  # a value no run of the category has (every run failed there): marked, not dropped
                    missing = True
                    ax.plot(empty, [0.03] * len(empty), linestyle="none", marker="x", color=st.colour, markersize=7,
                            transform=ax.get_xaxis_transform(), clip_on=False)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(_panel_title(design, panel), fontsize=10)
            if j == 0:
                ax.set_ylabel(m.column, fontsize=9)
            if i == rows - 1:
                ax.set_xlabel(key_label(plot.x_key))
            ax.set_xticks(design.values[plot.x_key])
            ax.tick_params(labelsize=8)
        for ax in axes[i]:
            _scale_y(ax, m, drawn)
    handles = _category_handles(design, styles)
    if plot.held_keys and len(held_combos) > 1:
        handles += [Line2D([], [], color="0.35", linestyle=ls_of[h], label=_held_text(h)) for h in held_combos]
    fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    note = "mean over the runs that count (successful ones), bars: min to max"
    if plot.pooled_keys:
        note += f" (pooled over {', '.join(plot.pooled_keys)})"
    if failed:
        note += "; hollow: some runs there failed"
    if missing:
        note += "; ×: no value there (no run that counts, e.g. every run failed)"
    _suptitle(fig, f"Against {key_label(plot.x_key)}; {note}", max(leg, _legend_width_in(handles)))
    return fig


def _text_colour(rgba) -> str:
    r, g, b = rgba[:3]
    return "black" if 0.299 * r + 0.587 * g + 0.114 * b > 0.55 else "white"


def plot_heatmap(analysis: StudyAnalysis, hm: Heatmap) -> Figure:
    """``hm``: a panel per category (rows) and world (columns), the mean printed in each cell, one
    colour scale whose span is at least the metric's ``min_span``. ``analysis`` gives the design."""
    from matplotlib import colormaps
    from matplotlib.colors import Normalize

    design = analysis.design
    m = METRIC_BY_KEY[hm.metric]
    cats = list(dict.fromkeys(p.category for p in hm.panels))
    panels = list(dict.fromkeys(p.panel for p in hm.panels))
    fig = Figure(figsize=(0.75 * len(hm.x_values) * len(panels) + 2.5, 0.6 * len(hm.y_values) * len(cats) + 1.6),
                 layout="constrained")
    axes = fig.subplots(len(cats), len(panels), squeeze=False)
    cmap = colormaps["viridis"]
    norm = Normalize(m.shown(hm.limits[0]), m.shown(hm.limits[1]))
    styles = category_styles(design)
    d = decimals_for(float(np.nanmax([np.nanmax(np.abs(p.mean)) for p in hm.panels])) * m.scale, m, digits=3)
    im = None
    failed = False
    for p in hm.panels:
        ax = axes[cats.index(p.category), panels.index(p.panel)]
        z = m.shown(p.mean)
        im = ax.imshow(z, origin="lower", cmap=cmap, norm=norm, aspect="auto")
        for a in range(z.shape[0]):
            for b in range(z.shape[1]):
                ok = np.isfinite(z[a, b])
                text = format_number(z[a, b], d) if ok else "–"
                if p.n_success[a, b] < p.n_runs[a, b]:  # the mean is over the runs that succeeded: say how many
                    failed = True
                    text += f"\n{p.n_success[a, b]}/{p.n_runs[a, b]} ok"
                ax.text(b, a, text, ha="center", va="center", fontsize=8 if text.count("\n") == 0 else 7,
                        color=_text_colour(cmap(norm(z[a, b]))) if ok else "black")
        ax.set_xticks(range(len(hm.x_values)), [swept_text(v) for v in hm.x_values], fontsize=8)
        ax.set_yticks(range(len(hm.y_values)), [swept_text(v) for v in hm.y_values], fontsize=8)
        ax.set_xlabel(key_label(hm.x_key), fontsize=8)
        ax.set_ylabel(key_label(hm.y_key), fontsize=8)
        st = styles.get(p.category)
        ax.set_title(f"{p.category}, {_panel_title(design, p.panel)}", fontsize=9,
                     color=st.colour if st else "black")
    for ax in axes.ravel():
        if not ax.images:
            ax.set_visible(False)
    span, data = m.shown(hm.limits[1] - hm.limits[0]), m.shown(hm.data_span)
    label = m.column
    if hm.floored:
        label += (f"\nscale widened to {format_number(span, decimals_for(span, None, 2))} {m.unit}; "
                  f"cells differ by ≤ {format_number(data, decimals_for(data, None, 2))} {m.unit}")
    fig.colorbar(im, ax=axes.ravel().tolist(), label=label, shrink=0.9)
    note = "mean over the successful repeats"
    if hm.pooled_keys:
        note += f" and {', '.join(hm.pooled_keys)}"
    if failed:
        note += "; k/n ok: only k of the cell's n runs succeeded"
    _suptitle(fig, f"{m.label} [{m.unit}], {note}", legend=0.0)
    return fig


def plot_pareto(analysis: StudyAnalysis) -> Figure | None:
    """Mean flight time against mean max 3-D error per parameter point, a panel per world, the
    Pareto front (lower-left) ringed, joined and labelled with its swept values, from
    ``analysis.pareto``; None without data."""
    pp = analysis.pareto
    if pp is None:
        return None
    design = analysis.design
    styles = category_styles(design)
    mx, my = METRIC_BY_KEY[pp.x_metric], METRIC_BY_KEY[pp.y_metric]
    panels = [p for p in design.panels if any(q.panel == p for q in pp.points)]
    failed = False
    leg = _legend_width_in(_category_handles(design, styles))
    fig = Figure(figsize=(4.2 * len(panels) + leg, 4.2), layout="constrained")
    axes = fig.subplots(1, len(panels), squeeze=False)[0]
    for ax, panel in zip(axes, panels):
        pts = [q for q in pp.points if q.panel == panel]
        for cat in design.categories:
            st = styles[cat]
            for whole in (True, False):  # hollow: some runs of the point failed (never on the front)
                mine = [q for q in pts if q.category == cat and (q.success_rate >= 1.0) == whole]
                if mine:
                    failed = failed or not whole
                    look = {"color": st.colour, "marker": st.marker} if whole else _hollow(st.marker, st.colour)
                    ax.plot([mx.shown(q.x) for q in mine], [my.shown(q.y) for q in mine], linestyle="none",
                            markersize=5.5, zorder=3, **({"alpha": 0.85} | look))
        front = sorted((q for q in pts if q.on_front), key=lambda q: (q.x, q.y))
        fx, fy = [mx.shown(q.x) for q in front], [my.shown(q.y) for q in front]
        ax.step(fx, fy, where="post", color="black", linestyle="--", linewidth=1, zorder=2)
        ax.scatter(fx, fy, s=110, facecolors="none", edgecolors="black", linewidths=1.2, zorder=4)
        # points that coincide within the tolerances (a deterministic planner at two time limits) share a label
        labels: list[tuple[float, float, list[str]]] = []
        several = len({q.category for q in front}) > 1  # then each label names its category
        for q in front:
            if not q.point and not several:
                continue
            text = ", ".join(swept_text(v) for _, v in q.point)
            if several:
                text = f"{q.category}: {text}" if text else q.category
            near = next((lab for lab in labels if abs(lab[0] - q.x) <= (mx.tolerance or 0)
                         and abs(lab[1] - q.y) <= (my.tolerance or 0)), None)
            if near is None:
                labels.append((q.x, q.y, [text]))
            elif text not in near[2]:
                near[2].append(text)
        for x, y, texts in labels:
            more = f" (+{len(texts) - MAX_FRONT_LABELS} more)" if len(texts) > MAX_FRONT_LABELS else ""
            ax.annotate(" | ".join(texts[:MAX_FRONT_LABELS]) + more, (mx.shown(x), my.shown(y)),
                        textcoords="offset points", xytext=(7, 3), fontsize=7)
        ax.set_title(_panel_title(design, panel), fontsize=10)
        ax.set_xlabel(mx.column)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(my.column)
    handles = _category_handles(design, styles, line=False)
    handles.append(Line2D([], [], color="black", linestyle="--", marker="o", markerfacecolor="none",
                          markersize=9, label="Pareto front"))
    fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    ties = ""
    if mx.tolerance or my.tolerance:
        ties = (f"; differences up to {format_number(mx.shown(mx.tolerance or 0), 2)} {mx.unit} and "
                f"{format_number(my.shown(my.tolerance or 0), 1)} {my.unit} count as ties")
    named = f"; front labelled ({', '.join(design.numeric_keys)})" if design.numeric_keys else ""
    partial = ("; hollow: some runs of the point failed (means over the others; not on the front)"
               if failed else "")
    _suptitle(fig, f"Flight time against tracking error, mean per parameter point; lower-left is better{named}{ties}"
                   f"{partial}", leg)
    return fig


def plot_safety(analysis: StudyAnalysis) -> Figure | None:
    """Min clearance against the margin, a panel per world: the lowest over every run at each margin
    (line), the range (band), the margin itself and zero (a collision) as references, from
    ``analysis.safety``; None when the margin does not vary."""
    sp = analysis.safety
    if sp is None:
        return None
    design = analysis.design
    styles = category_styles(design)
    m = METRIC_BY_KEY["min_clearance_m"]
    margins = design.values[SAFETY_KEY]
    leg = _legend_width_in(_category_handles(design, styles))
    fig = Figure(figsize=(3.8 * len(design.panels) + leg, 3.8), layout="constrained")
    axes = fig.subplots(1, len(design.panels), squeeze=False, sharey=True)[0]
    for ax, panel in zip(axes, design.panels):
        for c in sp.curves:
            if c.panel != panel:
                continue
            st = styles[c.category]
            lo = [m.shown(s.min) for s in c.stats]
            hi = [m.shown(s.max) for s in c.stats]
            ax.fill_between(c.margin, lo, hi, color=st.colour, alpha=0.15, linewidth=0)
            ax.plot(c.margin, lo, color=st.colour, marker=st.marker, linewidth=1.4)
        xs = np.array([min(margins), max(margins)])
        ax.plot(xs, m.shown(xs), color="0.4", linestyle="--", linewidth=1)
        ax.axhline(0.0, color="#d62728", linewidth=1)
        ax.set_xticks(margins)
        ax.set_xlabel(key_label(SAFETY_KEY))
        ax.set_title(_panel_title(design, panel), fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel(f"{m.column}, lowest over runs")
    handles = _category_handles(design, styles)
    handles += [Line2D([], [], color="0.4", linestyle="--", label="clearance = margin"),
                Line2D([], [], color="#d62728", label="0: collision")]
    fig.legend(handles=handles, loc="outside right upper", fontsize=8)
    over = "repeats" + (f" and {', '.join(sp.pooled_keys)}" if sp.pooled_keys else "")
    _suptitle(fig, f"Safety: min clearance against the margin (line: lowest over {over}; band: range)", leg)
    return fig


def plot_strips(analysis: StudyAnalysis) -> Figure | None:
    """Every run's value per category, a row per metric and a column per world, the mean as a bar,
    from ``analysis.strips``; None when it has none."""
    sp = analysis.strips
    if sp is None:
        return None
    design = analysis.design
    styles = category_styles(design)
    cats = design.categories
    leg = _legend_width_in(_category_handles(design, styles))
    fig = Figure(figsize=(max(3.0, 0.45 * len(cats) + 1.4) * len(design.panels) + leg, 2.4 * len(sp.metrics) + 1.4),
                 layout="constrained")
    axes = fig.subplots(len(sp.metrics), len(design.panels), squeeze=False, sharex=True)
    for i, mk in enumerate(sp.metrics):
        m = METRIC_BY_KEY[mk]
        for j, panel in enumerate(design.panels):
            ax = axes[i, j]
            drawn: list[float] = []
            for k, c in enumerate(cats):
                v = sp.values.get((mk, panel, c))
                if not v:
                    continue
                y = m.shown(np.asarray(v))
                x = k + (np.linspace(-0.22, 0.22, y.size) if y.size > 1 else np.zeros(1))
                st = styles[c]
                ax.scatter(x, y, color=st.colour, marker=st.marker, s=14, alpha=0.7)
                ax.hlines(float(y.mean()), k - 0.32, k + 0.32, color="black", linewidth=1.2)
                drawn.extend(y)
            _scale_y(ax, m, drawn)
            ax.grid(alpha=0.3, axis="y")
            if i == 0:
                ax.set_title(_panel_title(design, panel), fontsize=10)
            if j == 0:
                ax.set_ylabel(m.column, fontsize=9)
            ax.set_xticks(range(len(cats)), cats if i == len(sp.metrics) - 1 else [""] * len(cats),
                          rotation=40 if len(cats) > 3 else 0, ha="right" if len(cats) > 3 else "center", fontsize=8)
            ax.tick_params(axis="y", labelsize=8)
    fig.legend(handles=_category_handles(design, styles, line=False), loc="outside right upper", fontsize=8)
    _suptitle(fig, "Every run per world (points: runs over all swept values and repeats; bar: mean)", leg)
    return fig


def _slug(text: str) -> str:
    return "".join(ch if ch.isalnum() else "_" for ch in text).strip("_")


@dataclass(frozen=True, slots=True)
class StudyFigure:
    """One figure of the report.

    Attributes:
        name: its file name.
        figure: the figure.
        caption: one sentence on what it shows.
    """

    name: str
    figure: Figure
    caption: str


def study_figures(analysis: StudyAnalysis) -> list[StudyFigure]:
    """Every figure ``analysis`` has data for (line plots, heatmaps, Pareto scatter, safety panel,
    per-world runs, in that order); none that would be empty."""
    d = analysis.design
    things = " / ".join(d.compared_keys)
    per_world = "a column per world, " if d.panel_key else ""
    per_line = f"a line per {things} (colour and marker)" if things else "one line"
    per_mark = f"a colour and marker per {things}" if things else "one colour"
    out: list[StudyFigure] = []
    for lp in analysis.line_plots:
        rows = ", ".join(METRIC_BY_KEY[k].label for k in lp.metrics)
        held = f"; a line style per {', '.join(lp.held_keys)}" if lp.held_keys else ""
        pooled = f"; pooled over {', '.join(lp.pooled_keys)}" if lp.pooled_keys else ""
        out.append(StudyFigure(
            f"lines_vs_{_slug(lp.x_key)}.png", plot_lines(analysis, lp),
            f"{rows} against {key_label(lp.x_key)}: {per_world}{per_line}{held}"
            f"{pooled}; the mean over the runs that count (the successful ones), bars from the lowest to the "
            "highest; a hollow marker where some runs failed."))
    panels = " and ".join([*d.compared_keys, *(["world"] if d.panel_key else [])]) or "study"
    for hm in analysis.heatmaps:
        m = METRIC_BY_KEY[hm.metric]
        name = _slug(hm.metric.removesuffix("_m").removesuffix("_s"))
        floor = (f"; the colour scale spans at least {format_number(m.shown(m.min_span), 0)} {m.unit}, so "
                 "smaller differences are not stretched") if m.min_span else ""
        out.append(StudyFigure(
            f"heatmap_{name}_{_slug(hm.y_key)}_x_{_slug(hm.x_key)}.png", plot_heatmap(analysis, hm),
            f"{m.label} over {hm.y_key} and {hm.x_key}: a panel per {panels}, the mean over the successful "
            f"repeats printed in each cell, with how many succeeded where some failed{floor}."))
    fig = plot_pareto(analysis)
    if fig is not None:
        out.append(StudyFigure("pareto_flight_time_vs_max_error.png", fig,
                               f"Flight time against max 3-D error, the mean per parameter point: {per_world}"
                               f"{per_mark}; the Pareto front (lower-left) of the points where every run succeeded "
                               "ringed, joined and labelled; hollow: some runs of the point failed."))
    fig = plot_safety(analysis)
    if fig is not None:
        out.append(StudyFigure("safety_min_clearance_vs_margin.png", fig,
                               f"Min clearance against the margin: {per_world}the lowest over the runs at each "
                               "margin (line) and their range (band); dashed: clearance = margin; red: zero "
                               "(a collision)."))
    fig = plot_strips(analysis)
    if fig is not None:
        out.append(StudyFigure("runs_by_world.png", fig,
                               f"Every run's value per {things}: {per_world}the bar is the mean; the spread within "
                               "a world, not between worlds."))
    return [StudyFigure(f.name, f.figure, f.caption[:1].upper() + f.caption[1:]) for f in out]
