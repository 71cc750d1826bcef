"""``quadopt study run|report|list`` and ``quadopt report``: thin argparse shells over :mod:`studies`.

Registered through the entry-point group ``quadopt.commands`` (``study = "quadopt.studies.cli:register"``);
:func:`register` adds both top-level commands.
"""

from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

from quadopt.cli import EXIT_FAILED, EXIT_OK
from quadopt.cli._common import print_json
from quadopt.errors import StudyError
from quadopt.formatting import count
from quadopt.outputs import safe_stderr
from quadopt.studies.records import RUNS_DB, read_statuses

if TYPE_CHECKING:
    from quadopt.studies.runner import SweepSummary

__all__ = ["register"]


def register(sub: argparse._SubParsersAction) -> None:
    """Add the ``study`` command (``run``, ``report``, ``list``) and the ``report`` command to the
    subparsers ``sub``."""
    p = sub.add_parser("study", help="parameter sweeps: run a study spec, summarise its records",
                       description="Sweep missions on a cartesian grid of parameters from a TOML spec, on a "
                                   "process pool or a Dask cluster; resumable; one JSON record per run.")
    ss = p.add_subparsers(dest="study_command", required=True, metavar="SUBCOMMAND",
                          parser_class=type(p))
    r = ss.add_parser("run", help="run (or resume) a study", description="Run every unfinished run of a "
                      "study spec; finished runs (records in DIR/runs.sqlite) are skipped, so re-running resumes.")
    r.add_argument("spec", metavar="NAME_OR_PATH", help="a study TOML file or a shipped study's name "
                   "(`quadopt study list`)")
    r.add_argument("--out", metavar="DIR", help="output folder (default: ./<study name>)")
    r.add_argument("--workers", type=int, metavar="N", help="process-pool size (default: every core; 0: run "
                   "in this process)")
    r.add_argument("--scheduler", metavar="ADDRESS", help="run on a Dask cluster, e.g. tcp://HOST:8786 "
                   "(needs quadopt[cluster])")
    r.add_argument("--retry-errors", action="store_true", help="run again the runs recorded with status error")
    r.add_argument("--dry-run", action="store_true",
                   help="validate the spec and the output folder and print the spec's size; run nothing")
    r.add_argument("--max-runs", type=int, metavar="N", help="refuse a study of more runs than this "
                   "(default 1,000,000, about 1 GB while it runs)")
    r.add_argument("--no-progress", action="store_true", help="no progress bar")
    r.add_argument("--report", action="store_true", help="write the study report (runs.csv, summary.md, "
                   "figures) when done")
    r.add_argument("--json", action="store_true", help="print the sweep summary as one JSON object")
    r.set_defaults(func=_run)
    rep = ss.add_parser("report", help="summarise a study folder: runs.csv, summary.md, figures",
                        description="Write DIR/runs.csv (one row per run), DIR/summary.md (which compared value is "
                                    "better on each metric, with paired tests; trends against each swept number; "
                                    "tables pooled over worlds and per world) and the figures.")
    rep.add_argument("dir", metavar="DIR", help="a study output folder")
    rep.set_defaults(func=_report)
    ls = ss.add_parser("list", help="list the shipped study specs")
    ls.set_defaults(func=_list)

    lab = sub.add_parser("report", help="reproduce the lab report from simulation (figures, Table 1, margins)",
                         description="Reproduce the lab report from scratch: the step response of Figure 1, "
                                     "the maze figures 2-10, Table 1 (hardware-like plant against the nominal "
                                     "simulation) and the margin claim of the discussion, revisited with a "
                                     "controller that removes the altitude offset, into DIR/report.md.")
    lab.add_argument("--out", metavar="DIR", default="report", help="output folder (default: ./report)")
    lab.add_argument("--mazes", nargs="+", metavar="WORLD", help="mazes to fly (default: maze1 maze2 maze3)")
    lab.add_argument("--margins", nargs="+", type=float, metavar="M",
                     help="margins of the margin study, m (default: 0.3 0.2 0.15)")
    lab.add_argument("--repeats", type=int, default=3, metavar="N",
                     help="noise seeds per margin-study point (default 3)")
    lab.add_argument("--workers", type=int, metavar="N", help="process-pool size of the margin and latency "
                     "studies (default: every core; 0: in this process)")
    lab.add_argument("--controllers", nargs="+", metavar="NAME",
                     help="controllers of the margin and latency studies; the first is the report's and flies "
                          "the mazes (default: se3 se3-adaptive)")
    lab.add_argument("--generators", nargs="*", metavar="NAME",
                     help="generators of the extension study (section 6.1); the first is the baseline (default: "
                          "bangbang minjerk minsnap timeopt; none given: no extension)")
    lab.add_argument("--no-progress", action="store_true", help="no progress bars")
    lab.set_defaults(func=_lab_report)


def _run(args: argparse.Namespace) -> int:
    from quadopt.errors import OutputError
    from quadopt.outputs import check_output_dir
    from quadopt.studies.runner import check_backend_choice, run_study
    from quadopt.studies.spec import load_spec

    if args.max_runs is not None and args.max_runs < 1:
        raise StudyError(f"--max-runs must be a whole number of runs >= 1, got {args.max_runs}")
    for option, value in (("--out", args.out), ("--scheduler", args.scheduler)):
        if value is not None and not value.strip():
            raise StudyError(f"{option}: empty; name a {'folder' if option == '--out' else 'scheduler address'} "
                             "or leave the option out")
    check_backend_choice(args.workers, args.scheduler)  # before the spec is read: also in a dry run
    spec = load_spec(args.spec, max_runs=args.max_runs)
    out = Path(args.out) if args.out else Path(spec.name)
    try:  # before any run (and in a dry run): a folder that cannot be written would lose every record
        check_output_dir(out, "--out", create=False, parents=True)
    except OutputError as exc:
        raise StudyError(str(exc)) from None
    if args.report:
        from quadopt.studies.report import check_report_outputs

        check_report_outputs(out)
    if args.dry_run:
        if args.json:
            print_json({"status": "checked", "study": spec.name, "source": spec.source, "n_points": spec.n_points,
                        "repeats": spec.repeats, "n_runs": spec.n_runs, "swept_keys": list(spec.swept_keys),
                        "out_dir": str(out)})
        else:
            sys.stdout.write(f"{spec.name} ({spec.source}): {count(spec.n_points, 'point')} x "
                             f"{count(spec.repeats, 'repeat')} = {count(spec.n_runs, 'run')}; "
                             f"swept: {', '.join(spec.swept_keys) or 'nothing'}\n")
        return EXIT_OK
    try:
        summary = run_study(spec, out, workers=args.workers, scheduler=args.scheduler,
                            progress=not args.no_progress, retry_errors=args.retry_errors)
    except KeyboardInterrupt:
        try:
            kept = len(set(read_statuses(out)) & {r.run_id for r in spec.runs()})
        except Exception:  # noqa: BLE001 - the message is a courtesy; the interrupt is what matters
            raise KeyboardInterrupt(f"every finished run is kept in {out}; the same command resumes") from None
        raise KeyboardInterrupt(f"{kept} of the {spec.n_runs} runs are recorded in {out} and kept; the same command "
                                "resumes") from None
    written = []
    if args.report:
        from quadopt.studies.report import write_study_report

        written = [str(p) for p in write_study_report(out)]
    status, code, notes = _outcome(summary)
    if args.json:
        print_json({"status": status, "exit_code": code, **summary.to_dict(), "report_files": written})
    else:
        s = summary
        counts = ", ".join(f"{v} {k}" for k, v in sorted(s.status_counts.items())) or "nothing new"
        sys.stdout.write(
            f"{s.study}: {s.n_runs} runs, {s.n_skipped} already recorded, {s.n_recorded} run now ({counts})"
            f"{f', {s.n_lost} lost (re-run to do them)' if s.n_lost else ''}; records in {Path(s.out_dir) / RUNS_DB}\n")
        if s.n_recorded:
            sys.stdout.write(f"{s.executor}: wall {s.wall_time_s:.1f} s, {s.flights_per_s:.1f} runs/s overall, "
                             f"{s.compute_flights_per_s:.1f} runs/s of worker time\n")
        for path in written:
            sys.stdout.write(f"wrote {path}\n")
    for note in notes:
        safe_stderr.write(f"quadopt study run: {note}\n")
    return code


def _outcome(summary: SweepSummary) -> tuple[str, int, list[str]]:
    """The sweep's status (``completed``, ``failed``: every run raised, or none of the spec's
    recorded runs succeeded; ``incomplete``: runs were lost), its exit code, and the lines said on stderr."""
    notes = []
    if summary.n_skipped_errors:
        notes.append(f"{summary.n_skipped_errors} runs recorded earlier with status error were not run again "
                     "(--retry-errors runs them again)")
    errors = summary.status_counts.get("error", 0)
    if errors:
        every = errors == summary.n_recorded
        share = f"every one of the {errors}" if every else f"{errors} of the {summary.n_recorded}"
        notes.append(f"{share} runs raised an error (recorded with status error); the first messages: "
                     + "; ".join(f"{n} x {m}" for m, n in summary.error_messages[:3]))
        if every:
            return "failed", EXIT_FAILED, notes
    mine = Counter(summary.skipped_status_counts) + Counter(summary.status_counts)  # run now or before (a resume)
    if mine and not mine.get("success", 0):
        counts = ", ".join(f"{v} {k}" for k, v in sorted(mine.items()))
        notes.append(f"none of the {mine.total()} recorded runs of the spec succeeded ({counts}); the records are "
                     "kept and reported like any others")
        return "failed", EXIT_FAILED, notes
    if summary.n_lost:
        return "incomplete", EXIT_FAILED, notes
    return "completed", EXIT_OK, notes


def _report(args: argparse.Namespace) -> int:
    from quadopt.studies.report import write_study_report

    for path in write_study_report(Path(args.dir)):
        sys.stdout.write(f"wrote {path}\n")
    return EXIT_OK


def _list(args: argparse.Namespace) -> int:
    from quadopt.studies.spec import load_spec, shipped_specs

    for name in shipped_specs():
        s = load_spec(name, check_problems=False)
        sys.stdout.write(f"{name:22s} {s.n_runs:5d} runs  {s.description}\n")
    return EXIT_OK


def _lab_report(args: argparse.Namespace) -> int:
    from quadopt.outputs import check_output_dir
    from quadopt.studies.lab_report import LabReportOptions, write_lab_report

    opts = LabReportOptions.from_args(mazes=args.mazes, margins=args.margins, repeats=args.repeats,
                                      workers=args.workers, progress=not args.no_progress,
                                      controllers=args.controllers, generators=args.generators)
    if not args.out.strip():
        raise StudyError("--out: empty; name a folder or leave the option out (default: ./report)")
    check_output_dir(args.out, "--out", parents=True)
    report = write_lab_report(Path(args.out), opts)
    sys.stdout.write(report.table1_text + "\n")
    for answer in report.conclusions.adaptive:
        sys.stdout.write(f"{answer.adapted}: margin claim {answer.claim_adapted.verdict.value}, altitude offset "
                         f"removed: {answer.offset_removed.value}, x/y limit: {answer.limit_adapted.xy_limit.value}\n")
    ext = report.conclusions.extension
    if ext is not None:
        sys.stdout.write(f"extension: faster than {ext.baseline}: {ext.claim.value}; fastest tracked: "
                         f"{ext.fastest_generator or 'none'}\n")
    sys.stdout.write(f"wrote {report.markdown_path} ({len(report.figures)} figures) in {report.wall_time_s:.1f} s\n")
    return EXIT_OK
