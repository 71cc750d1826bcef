"""Run records and their storage: one JSON file per run, written atomically.

A study's output folder holds ``study.json`` (the spec and the list of its run ids) and
``runs/<run_id>.json``, one file per finished run. Each file is written to a temporary file
in the same folder, flushed to disk, then renamed over its final name with
:func:`os.replace`, which is atomic on POSIX: a reader (or a resumed sweep) sees either the
whole record or none, even if the writer is killed with SIGKILL. Temporary files left by a
killed writer start with a dot and are ignored and later removed.
"""

from __future__ import annotations

import json
import logging
import os
import tempfile
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any


from quadopt.jsonable import to_jsonable

__all__ = ["RunRecord", "RUNS_DIR", "STUDY_FILE", "to_jsonable", "write_json_atomic", "write_record",
           "read_records", "record_path", "TIMING_METRICS"]

logger = logging.getLogger(__name__)

RUNS_DIR = "runs"
STUDY_FILE = "study.json"

#: Metrics that measure the computer rather than the mission: they vary between identical runs.
TIMING_METRICS = ("planning_time_s", "trajectory_time_s", "sim_wall_time_s")


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one study run (what ``runs/<run_id>.json`` holds).

    Attributes:
        run_id: the run's stable id.
        study: study name.
        repeat: repeat index.
        seed: the run's seed.
        params: the parameter point (``world``, ``planner``, ``trajectory``, FlyConfig fields,
            ``plant.KEY``, ...).
        config: every field of the FlyConfig flown (defaults included).
        status: ``quadopt fly``'s status (success, no_path, infeasible, collision, diverged), or
            ``error`` when the run raised.
        message: a sentence on the outcome (the exception's message for ``error``).
        error: the traceback when the run raised, else None.
        metrics: every field of ``quadopt fly --json`` plus the study's extra metrics (JSON-able;
            NaN stored as null).
        wall_time_s: wall time of the run in its worker, s.
        host: worker host name.
        pid: worker process id.
        started_at: UTC start time, ISO 8601.
        finished_at: UTC end time, ISO 8601.
        quadopt_version: installed quadopt version.
        python_version: the worker's Python version.
    """

    run_id: str
    study: str
    repeat: int
    seed: int
    params: dict[str, Any]
    config: dict[str, Any]
    status: str
    message: str
    error: str | None
    metrics: dict[str, Any]
    wall_time_s: float
    host: str
    pid: int
    started_at: str
    finished_at: str
    quadopt_version: str
    python_version: str
    extra: dict[str, Any] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """The JSON-able mapping stored on disk."""
        return to_jsonable(asdict(self))

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunRecord:
        """Rebuild a record read from disk (unknown keys are kept in ``extra``)."""
        names = set(cls.__dataclass_fields__)
        known = {k: v for k, v in d.items() if k in names}
        extra = dict(known.pop("extra", None) or {})
        extra.update({k: v for k, v in d.items() if k not in names})
        return cls(**known, extra=extra)


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as JSON to ``path`` atomically (temporary file, fsync, :func:`os.replace`)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(obj, f, indent=1, allow_nan=False)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def record_path(out_dir: Path, run_id: str) -> Path:
    """Where the record of ``run_id`` lives in the study folder ``out_dir``."""
    return Path(out_dir) / RUNS_DIR / f"{run_id}.json"


def write_record(out_dir: Path, record: RunRecord) -> Path:
    """Store ``record`` in ``out_dir/runs/`` atomically; returns its path."""
    path = record_path(out_dir, record.run_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json_atomic(path, record.to_dict())
    return path


def read_records(out_dir: Path, clean: bool = False) -> dict[str, RunRecord]:
    """Every readable record in ``out_dir/runs/``, by run id.

    A file that does not parse (it cannot come from :func:`write_record`, but a disk may fail)
    is skipped with a warning, so its run counts as not done. With ``clean``, temporary files
    left by a killed writer are removed.
    """
    runs = Path(out_dir) / RUNS_DIR
    out: dict[str, RunRecord] = {}
    if not runs.is_dir():
        return out
    for path in sorted(runs.iterdir()):
        if path.name.startswith("."):
            if clean and path.name.endswith(".tmp"):
                path.unlink(missing_ok=True)
            continue
        if path.suffix != ".json":
            continue
        try:
            rec = RunRecord.from_dict(json.loads(path.read_text(encoding="utf-8")))
        except (OSError, ValueError, TypeError) as exc:
            logger.warning("studies: skipping unreadable record %s: %s", path, exc)
            continue
        if rec.run_id != path.stem:
            logger.warning("studies: skipping %s: it holds run %s", path, rec.run_id)
            continue
        out[rec.run_id] = rec
    return out
