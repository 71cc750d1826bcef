"""``quadopt study report DIR``: a study folder's records -> runs.csv, summary.md and figures.

Compute returns data (:func:`load_rows`, :func:`summarise`); plotting consumes it. Tracking
error and flight time statistics are taken over the successful runs of a point (a collided
flight's tracking error covers only part of the mission); the success rate over all of them.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from quadopt.errors import StudyError
from quadopt.studies.records import STUDY_FILE, RunRecord, read_records

__all__ = ["load_rows", "PointStats", "summarise", "write_study_report", "plot_error_over_margin_accel",
           "plot_time_vs_error", "plot_planners"]

logger = logging.getLogger(__name__)

_RECORD_COLUMNS = ("run_id", "study", "repeat", "seed", "status", "message", "wall_time_s", "host", "pid",
                   "started_at", "finished_at", "quadopt_version", "python_version")
#: Statistics of summary.md: (metric, label).
SUMMARY_METRICS = (("position_rmse_m", "RMSE [m]"), ("max_position_error_m", "max error [m]"),
                   ("flight_time_s", "flight time [s]"), ("path_length_m", "path [m]"),
                   ("planning_time_s", "planning [s]"))


def _flatten(prefix: str, value: Any, out: dict[str, Any]) -> None:
    if isinstance(value, dict):
        for k, v in value.items():
            _flatten(f"{prefix}.{k}" if prefix else str(k), v, out)
    elif isinstance(value, list):
        out[prefix] = json.dumps(value)
    else:
        out[prefix] = value


def _row(rec: RunRecord) -> dict[str, Any]:
    row: dict[str, Any] = {k: getattr(rec, k) for k in _RECORD_COLUMNS}
    for k, v in rec.params.items():
        row[k] = json.dumps(v) if isinstance(v, list) else v
    flat: dict[str, Any] = {}
    _flatten("", rec.metrics, flat)
    for k, v in flat.items():
        row.setdefault(k, v)
    return row


def load_rows(out_dir: Path) -> tuple[list[dict[str, Any]], dict[str, Any], list[str]]:
    """The study folder ``out_dir``'s records as flat rows (in the spec's run order), its study.json, and
    the parameter columns (the records' ``params`` keys, in order).

    Raises:
        StudyError: ``out_dir`` holds no records.
    """
    out_dir = Path(out_dir)
    records = read_records(out_dir)
    if not records:
        raise StudyError(f"{out_dir}: no run records in {out_dir / 'runs'} (run `quadopt study run` first)")
    info: dict[str, Any] = {}
    if (out_dir / STUDY_FILE).is_file():
        info = json.loads((out_dir / STUDY_FILE).read_text(encoding="utf-8"))
    order = {rid: i for i, rid in enumerate(info.get("run_ids", []))}
    if order:  # records of an earlier version of the spec, not in the current one, are left out
        stale = [rid for rid in records if rid not in order]
        if stale:
            logger.warning("studies: %s: leaving out %d records that are not runs of the current spec",
                           out_dir, len(stale))
        records = {rid: r for rid, r in records.items() if rid in order}
        if not records:
            raise StudyError(f"{out_dir}: none of the records are runs of the spec in {STUDY_FILE}")
    recs = sorted(records.values(), key=lambda r: (order.get(r.run_id, len(order)), r.run_id))
    param_keys: list[str] = []
    for r in recs:
        param_keys.extend(k for k in r.params if k not in param_keys)
    return [_row(r) for r in recs], info, param_keys


@dataclass(frozen=True)
class PointStats:
    """Statistics of one parameter point over its repeats.

    Attributes:
        params: the point's swept parameters.
        n: runs recorded.
        n_success: runs with status success.
        mean: mean of each :data:`SUMMARY_METRICS` metric over successful runs (NaN if none).
        std: sample standard deviation (ddof 1; 0 for one run, NaN if none).
        statuses: count of each status.
    """

    params: dict[str, Any]
    n: int
    n_success: int
    mean: dict[str, float]
    std: dict[str, float]
    statuses: dict[str, int]

    @property
    def success_rate(self) -> float:
        """Fraction of successful runs."""
        return self.n_success / self.n if self.n else float("nan")


def _varying(rows: list[dict[str, Any]], param_keys: list[str]) -> list[str]:
    """The parameters that differ between rows (the study's swept keys), in spec order."""
    return [k for k in param_keys if len({str(r.get(k)) for r in rows}) > 1]


def _float(v: Any) -> float:
    try:
        x = float(v)
    except (TypeError, ValueError):
        return float("nan")
    return x


def summarise(rows: list[dict[str, Any]], keys: list[str]) -> list[PointStats]:
    """Group ``rows`` by the values of ``keys`` (the swept parameters) and take statistics."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(tuple(str(r.get(k)) for k in keys), []).append(r)
    out = []
    for members in groups.values():
        ok = [r for r in members if r["status"] == "success"]
        mean, std = {}, {}
        for m, _ in SUMMARY_METRICS:
            vals = np.array([_float(r.get(m)) for r in ok])
            vals = vals[np.isfinite(vals)]
            mean[m] = float(vals.mean()) if vals.size else float("nan")
            std[m] = float(vals.std(ddof=1)) if vals.size > 1 else (0.0 if vals.size else float("nan"))
        out.append(PointStats(params={k: members[0].get(k) for k in keys}, n=len(members), n_success=len(ok),
                              mean=mean, std=std, statuses=dict(Counter(r["status"] for r in members))))
    return out


def _fmt(x: Any) -> str:
    if isinstance(x, float):
        return "nan" if not math.isfinite(x) else f"{x:.4g}"
    return str(x)


def _write_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    columns: list[str] = []
    for r in rows:
        columns.extend(k for k in r if k not in columns)
    with open(path, "w", newline="", encoding="utf-8") as f:
        w = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in columns})


def _grid(rows: list[dict[str, Any]], metric: str, generator: str) -> tuple[list[float], list[float], np.ndarray]:
    ok = [r for r in rows if r.get("trajectory") == generator and r["status"] == "success"]
    margins = sorted({_float(r.get("margin")) for r in rows if math.isfinite(_float(r.get("margin")))})
    accels = sorted({_float(r.get("accel")) for r in rows if math.isfinite(_float(r.get("accel")))})
    z = np.full((len(margins), len(accels)), np.nan)
    for i, m in enumerate(margins):
        for j, a in enumerate(accels):
            v = [_float(r.get(metric)) for r in ok if _float(r.get("margin")) == m and _float(r.get("accel")) == a]
            v = [x for x in v if math.isfinite(x)]
            if v:
                z[i, j] = float(np.mean(v))
    return margins, accels, z


def plot_error_over_margin_accel(rows: list[dict[str, Any]]) -> Any:
    """Heatmaps of mean tracking error (RMSE and max, m) over margin x acceleration, one column per generator.

    Cells average the successful runs of every other parameter (worlds, repeats); returns the
    figure, or None when the rows carry no margin or acceleration.
    """
    from matplotlib.figure import Figure

    gens = sorted({r.get("trajectory") for r in rows if r.get("trajectory")})
    margins = {_float(r.get("margin")) for r in rows} - {float("nan")}
    accels = {_float(r.get("accel")) for r in rows}
    if not gens or not any(math.isfinite(m) for m in margins) or not any(math.isfinite(a) for a in accels) \
            or len({str(r.get("margin")) for r in rows}) * len({str(r.get("accel")) for r in rows}) < 2:
        return None
    metrics = (("position_rmse_m", "position RMSE [m]"), ("max_position_error_m", "max position error [m]"))
    fig = Figure(figsize=(4.2 * len(gens) + 1, 7), constrained_layout=True)
    axes = fig.subplots(len(metrics), len(gens), squeeze=False)
    for row_i, (metric, label) in enumerate(metrics):
        grids = [_grid(rows, metric, g) for g in gens]
        finite = np.concatenate([g[2].ravel() for g in grids])
        finite = finite[np.isfinite(finite)]
        vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
        for col, (g, (margins, accels, z)) in enumerate(zip(gens, grids)):
            ax = axes[row_i, col]
            im = ax.imshow(z, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax, aspect="auto")
            ax.set_xticks(range(len(accels)), [f"{a:g}" for a in accels])
            ax.set_yticks(range(len(margins)), [f"{m:g}" for m in margins])
            for i in range(z.shape[0]):
                for j in range(z.shape[1]):
                    txt = "-" if not np.isfinite(z[i, j]) else f"{z[i, j]:.3f}"
                    ax.text(j, i, txt, ha="center", va="center", color="w", fontsize=8)
            ax.set_xlabel("acceleration [m/s$^2$]")
            ax.set_ylabel("safety margin [m]")
            ax.set_title(f"{g}: {label}", fontsize=10)
        fig.colorbar(im, ax=list(axes[row_i]), label=label, shrink=0.9)
    return fig


def plot_time_vs_error(rows: list[dict[str, Any]]) -> Any:
    """Flight time [s] against position RMSE [m] of every successful run in ``rows``, one colour per generator."""
    from matplotlib.figure import Figure

    ok = [r for r in rows if r["status"] == "success"]
    if not ok:
        return None
    fig = Figure(figsize=(7, 5), constrained_layout=True)
    ax = fig.subplots()
    markers = "osD^v<>p*"
    worlds = sorted({str(r.get("world")) for r in ok})
    for k, g in enumerate(sorted({str(r.get("trajectory")) for r in ok})):
        for w_i, w in enumerate(worlds):
            pts = [(r["flight_time_s"], r["position_rmse_m"]) for r in ok
                   if str(r.get("trajectory")) == g and str(r.get("world")) == w]
            if pts:
                x, y = zip(*pts)
                ax.scatter(x, y, color=f"C{k}", marker=markers[w_i % len(markers)], s=22, alpha=0.75,
                           label=f"{g}, {w}" if len(worlds) > 1 else g)
    ax.set_xlabel("flight time [s]")
    ax.set_ylabel("position RMSE [m]")
    ax.set_title("Flight time against tracking error")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2 if len(worlds) > 1 else 1)
    return fig


def plot_planners(rows: list[dict[str, Any]]) -> Any:
    """Box plots per planner of path length [m], planning time [s] and flight time [s] (successful runs of ``rows``)."""
    from matplotlib.figure import Figure

    planners = list(dict.fromkeys(str(r.get("planner")) for r in rows))
    ok = [r for r in rows if r["status"] == "success"]
    if len(planners) < 2 or not ok:
        return None
    panels = (("path_length_m", "path length [m]"), ("planning_time_s", "planning time [s]"),
              ("flight_time_s", "flight time [s]"))
    fig = Figure(figsize=(4 * len(panels), 0.45 * len(planners) + 2.5), constrained_layout=True)
    axes = fig.subplots(1, len(panels), sharey=True)
    for ax, (metric, label) in zip(axes, panels):
        data = [[_float(r.get(metric)) for r in ok if str(r.get("planner")) == p] for p in planners]
        data = [[x for x in d if math.isfinite(x)] or [float("nan")] for d in data]
        ax.boxplot(data, orientation="horizontal", tick_labels=planners)
        ax.set_xlabel(label)
        ax.grid(alpha=0.3, axis="x")
    axes[0].set_title("Planners (all worlds)", fontsize=10)
    return fig


def _markdown(rows: list[dict[str, Any]], info: dict[str, Any], keys: list[str], stats: list[PointStats],
              figures: list[Path]) -> str:
    name = info.get("name") or rows[0]["study"]
    counts = Counter(r["status"] for r in rows)
    expected = info.get("n_runs")
    lines = [f"# Study `{name}`", ""]
    if info.get("description"):
        lines += [info["description"], ""]
    lines += [f"- runs recorded: {len(rows)}" + (f" of {expected}" if expected else ""),
              f"- statuses: {', '.join(f'{k} {v}' for k, v in sorted(counts.items()))}",
              f"- spec: `{info.get('source', '?')}`; quadopt {', '.join(sorted({str(r['quadopt_version']) for r in rows}))}; "
              f"hosts: {', '.join(sorted({str(r['host']) for r in rows}))}",
              "- per-run table: [runs.csv](runs.csv)", ""]
    for fig in figures:
        lines += [f"![{fig.stem}]({fig.name})", ""]
    lines += ["## Per parameter point", "",
              "Mean ± standard deviation over the successful runs of each point; success rate over all.", ""]
    head = keys + ["n", "success"] + [lab for _, lab in SUMMARY_METRICS]
    lines += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for s in stats:
        cells = [_fmt(s.params[k]) for k in keys] + [str(s.n), f"{100 * s.success_rate:.0f} %"]
        cells += [f"{_fmt(s.mean[m])} ± {_fmt(s.std[m])}" for m, _ in SUMMARY_METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    bad = [r for r in rows if r["status"] != "success"]
    if bad:
        lines += ["", "## Runs that did not succeed", "", "| run | " + " | ".join(keys) + " | status | message |",
                  "|" + "---|" * (len(keys) + 3)]
        for r in bad[:50]:
            msg = str(r.get("message", "")).replace("|", "/").replace("\n", " ")[:160]
            lines.append(f"| {r['run_id']} | " + " | ".join(_fmt(r.get(k)) for k in keys) + f" | {r['status']} | {msg} |")
        if len(bad) > 50:
            lines.append(f"| ... {len(bad) - 50} more in runs.csv | |")
    return "\n".join(lines) + "\n"


def write_study_report(out_dir: Path) -> list[Path]:
    """Write ``runs.csv``, ``summary.md`` and the figures into the study folder ``out_dir``; returns their paths."""
    out_dir = Path(out_dir)
    rows, info, param_keys = load_rows(out_dir)
    keys = _varying(rows, param_keys)
    stats = summarise(rows, keys)
    written = [out_dir / "runs.csv"]
    _write_csv(written[0], rows)
    figures = []
    for name, fig in (("tracking_error_margin_accel.png", plot_error_over_margin_accel(rows)),
                      ("flight_time_vs_tracking_error.png", plot_time_vs_error(rows)),
                      ("planners.png", plot_planners(rows))):
        if fig is not None:
            fig.savefig(out_dir / name, dpi=110)
            figures.append(out_dir / name)
    md = out_dir / "summary.md"
    md.write_text(_markdown(rows, info, keys, stats, figures), encoding="utf-8")
    return written + [md] + figures
