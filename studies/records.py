"""Run records and their store: one SQLite database per study folder, in WAL mode.

A study's output folder holds ``study.json`` (the spec and the list of its run ids, written
atomically) and ``runs.sqlite``, one row per finished run (its JSON record). Each record is
committed in its own transaction the moment the run ends; SQLite's write-ahead log makes a
commit atomic and durable against a killed process (SIGKILL): a resumed sweep sees every
committed record whole and no other. ``synchronous=NORMAL`` keeps a commit to about a tenth
of a millisecond (a power loss may lose the last few commits, which a resume then re-runs).

Why not one JSON file per run (the earlier layout, still read on resume): with an fsync per
file, 100,000 records took about 400 s to write on the development machine (4 ms a file);
SQLite commits them in a few seconds. A record that cannot be read (a damaged database row, a
``runs/*.json`` file of the earlier layout holding ``null``, a list or broken JSON) is skipped
with a warning, so its run counts as not done and is run again.
"""

from __future__ import annotations

import functools
import json
import logging
import sqlite3
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from quadopt.errors import ResourceLimitError, StudyError
from quadopt.jsonable import read_bytes_limited, to_jsonable
from quadopt.outputs import write_json

__all__ = ["RunRecord", "RUNS_DB", "LEGACY_RUNS_DIR", "STUDY_FILE", "RecordStore", "read_records", "read_statuses",
           "read_study_file", "write_study_file", "TIMING_METRICS", "flat_metrics", "dotted_name"]

logger = logging.getLogger(__name__)

RUNS_DB = "runs.sqlite"
LEGACY_RUNS_DIR = "runs"
STUDY_FILE = "study.json"

#: Metrics that measure the computer rather than the mission: they vary between identical runs.
TIMING_METRICS = ("planning_time_s", "trajectory_time_s", "sim_wall_time_s", "controller_solve_time_median_s",
                  "controller_solve_time_p99_s")


@dataclass(frozen=True)
class RunRecord:
    """The outcome of one study run (one row of ``runs.sqlite``).

    Attributes:
        run_id: the run's stable id.
        study: study name.
        repeat: repeat index.
        seed: the run's seed.
        params: the parameter point (``world``, ``planner``, ``trajectory``, ``controller``,
            FlyConfig fields, ``plant.KEY``, ...).
        config: every field of the FlyConfig flown (defaults included).
        status: ``quadopt fly``'s status (success, missed_goal, no_path, infeasible, collision,
            diverged, controller_failed), or ``error`` when the run raised.
        message: a sentence on the outcome (the exception's message for ``error``).
        error: the traceback when the run raised, else None.
        metrics: every field of ``quadopt fly --json`` (JSON-able; NaN stored as null).
        wall_time_s: wall time of the run in its worker, s (a share of its batch's).
        host: worker host name.
        pid: worker process id.
        started_at: UTC start time, ISO 8601.
        finished_at: UTC end time, ISO 8601.
        quadopt_version: quadopt's version.
        python_version: the worker's Python version.
        extra: keys of a stored record this version does not know.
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
        """The JSON-able mapping stored (a fresh structure: nothing is shared with the record)."""
        return to_jsonable({name: getattr(self, name) for name in self.__dataclass_fields__})

    @classmethod
    def from_dict(cls, d: Any) -> RunRecord:
        """Rebuild a record read back (unknown keys are kept in ``extra``).

        Raises:
            ValueError: ``d`` is not a record (not an object, or a field missing or of the wrong type).
        """
        if not isinstance(d, dict):
            raise ValueError(f"a record must be a JSON object, got {type(d).__name__}")
        names = set(cls.__dataclass_fields__)
        known = {k: v for k, v in d.items() if k in names}
        extra = known.pop("extra", None)
        extra = dict(extra) if isinstance(extra, dict) else {}
        extra.update({k: v for k, v in d.items() if k not in names})
        missing = sorted(names - set(known) - {"extra"})
        if missing:
            raise ValueError(f"a record needs the fields {missing}")
        if not isinstance(known["run_id"], str) or not isinstance(known["params"], dict) \
                or not isinstance(known["metrics"], dict) or not isinstance(known["status"], str):
            raise ValueError("a record's run_id and status must be strings, its params and metrics objects")
        for f in ("repeat", "seed"):  # whole numbers (a bool is not one)
            if not isinstance(known[f], int) or isinstance(known[f], bool):
                raise ValueError(f"a record's {f} must be a whole number, got {known[f]!r}")
        return cls(**known, extra=extra)


@functools.lru_cache(maxsize=4096)
def dotted_name(prefix: str, key: Any) -> str:
    """The flat name of ``key`` inside the metric ``prefix`` (``mae_m.x``; ``key`` alone at the
    top): one string per name, however many records carry it (records read back share them)."""
    return f"{prefix}.{key}" if prefix else str(key)


def flat_metrics(metrics: Mapping[str, Any], prefix: str = "", out: dict[str, Any] | None = None) -> dict[str, Any]:
    """``metrics`` with nested objects flattened to dotted names (``mae_m.x``; :func:`dotted_name`),
    every other value as it is (numbers, strings, lists, None).

    Args:
        metrics: a record's metrics (SI values; nested objects allowed).
        prefix: the dotted name of ``metrics`` itself ("" at the top).
        out: the mapping to fill (a new one by default); returned.
    """
    out = {} if out is None else out
    for k, v in metrics.items():
        name = dotted_name(prefix, k)
        if isinstance(v, dict):
            flat_metrics(v, name, out)
        else:
            out[name] = v
    return out


def _shared_keys(value: Any, keys: dict[str, str]) -> Any:
    """``value`` with the keys of its (nested) objects taken from ``keys``, one string each."""
    if not isinstance(value, dict):
        return value
    return {keys.setdefault(k, k): _shared_keys(v, keys) if isinstance(v, dict) else v for k, v in value.items()}


def _lightened(d: Any, keys: dict[str, str]) -> Any:
    """The stored record ``d`` without its config and traceback, its params' keys from ``keys`` (one
    string each) and its metrics flattened (:func:`flat_metrics`): what a report reads."""
    if isinstance(d, dict):
        d["config"] = {}
        d["error"] = None
        d["params"] = _shared_keys(d.get("params"), keys)
        if isinstance(d.get("metrics"), dict):
            d["metrics"] = flat_metrics(d["metrics"])
    return d


class RecordStore:
    """The records of one study folder (``runs.sqlite``), written by one process at a time.

    Args:
        out_dir: the study folder (it must exist).
    Raises:
        StudyError: the database cannot be opened or is not a database.
    """

    def __init__(self, out_dir: str | Path):
        self.path = Path(out_dir) / RUNS_DB
        try:
            self._db = sqlite3.connect(self.path, timeout=30.0)
            # a damaged row reads as text that is not JSON (skipped and run again), not as a crash
            self._db.text_factory = lambda b: b.decode("utf-8", errors="replace")
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=NORMAL")
            self._db.execute("CREATE TABLE IF NOT EXISTS runs (run_id TEXT PRIMARY KEY, status TEXT, record TEXT)")
            self._db.commit()
        except sqlite3.Error as exc:
            raise StudyError(f"{self.path}: cannot open the run records: {exc}") from None

    def put(self, record: RunRecord) -> None:
        """Store ``record``, replacing the run's earlier record, in its own committed transaction."""
        text = json.dumps(record.to_dict(), allow_nan=False)
        try:
            with self._db:
                self._db.execute("INSERT OR REPLACE INTO runs (run_id, status, record) VALUES (?, ?, ?)",
                                 (record.run_id, record.status, text))
        except sqlite3.Error as exc:
            raise StudyError(f"{self.path}: cannot store the record of run {record.run_id}: {exc}") from None

    def put_many(self, records: list[RunRecord]) -> None:
        """Store ``records`` in one committed transaction (all or none)."""
        rows = [(r.run_id, r.status, json.dumps(r.to_dict(), allow_nan=False)) for r in records]
        try:
            with self._db:
                self._db.executemany("INSERT OR REPLACE INTO runs (run_id, status, record) VALUES (?, ?, ?)", rows)
        except sqlite3.Error as exc:
            raise StudyError(f"{self.path}: cannot store {len(rows)} records: {exc}") from None

    def records(self, light: bool = False) -> dict[str, RunRecord]:
        """Every readable record, by run id (an unreadable one is skipped with a warning).

        Args:
            light: leave out each record's ``config`` (every FlyConfig field, a third of a
                record) and the traceback of error records, and hold its metrics flattened to
                dotted names (:func:`flat_metrics`, whose names every record shares), for
                reports of large studies.
        """
        out: dict[str, RunRecord] = {}
        bad = 0
        keys: dict[str, str] = {}  # one string per metric and parameter name, not one per record
        try:
            for rid, text in self._db.execute("SELECT run_id, record FROM runs"):  # row by row: not all texts at once
                try:
                    d = json.loads(text)
                    rec = RunRecord.from_dict(_lightened(d, keys) if light else d)
                except (ValueError, TypeError, RecursionError):
                    bad += 1
                    continue
                if rec.run_id != rid:
                    bad += 1
                    continue
                out[rid] = rec
        except sqlite3.Error as exc:
            raise StudyError(f"{self.path}: cannot read the run records: {exc} (a damaged database: move it away to "
                             "run the study again from scratch)") from None
        if bad:
            logger.warning("studies: %s: skipping %d unreadable records; their runs will be run again", self.path, bad)
        return out

    def statuses(self) -> dict[str, str]:
        """Run id -> status of every readable record: what a resume needs, read row by row without
        keeping the records (an unreadable one is left out with a warning, so its run is done again)."""
        out: dict[str, str] = {}
        bad = 0
        try:
            for rid, text in self._db.execute("SELECT run_id, record FROM runs"):
                try:
                    rec = RunRecord.from_dict(json.loads(text))
                except (ValueError, TypeError, RecursionError):
                    bad += 1
                    continue
                if rec.run_id == rid:
                    out[rid] = rec.status
                else:
                    bad += 1
        except sqlite3.Error as exc:
            raise StudyError(f"{self.path}: cannot read the run records: {exc} (a damaged database: move it away to "
                             "run the study again from scratch)") from None
        if bad:
            logger.warning("studies: %s: skipping %d unreadable records; their runs will be run again", self.path, bad)
        return out

    def close(self) -> None:
        """Close the database."""
        self._db.close()

    def __enter__(self) -> RecordStore:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


#: The largest file of the earlier layout read as a run's record, bytes.
MAX_LEGACY_RECORD_BYTES = 10 * 10**6


def _legacy_records(out_dir: Path, clean: bool, light: bool = False) -> Iterator[RunRecord]:
    """Records of the earlier layout, ``runs/<run_id>.json`` (unreadable ones skipped with a warning;
    ``light``: as :meth:`RecordStore.records`)."""
    runs = out_dir / LEGACY_RUNS_DIR
    if not runs.is_dir():
        return
    keys: dict[str, str] = {}
    for path in sorted(runs.iterdir()):
        if path.name.startswith("."):
            if clean and path.name.endswith(".tmp"):
                path.unlink(missing_ok=True)
            continue
        if path.suffix != ".json":
            continue
        if not path.is_file() or path.stat().st_size > MAX_LEGACY_RECORD_BYTES:
            logger.warning("studies: skipping %s: not a regular file of at most %d MB (a run's record is a few kB)",
                           path, MAX_LEGACY_RECORD_BYTES // 10**6)
            continue
        try:
            d = json.loads(path.read_text(encoding="utf-8"))
            rec = RunRecord.from_dict(_lightened(d, keys) if light else d)
        except (OSError, ValueError, TypeError, RecursionError) as exc:
            logger.warning("studies: skipping unreadable record %s: %s", path, exc)
            continue
        if rec.run_id != path.stem:
            logger.warning("studies: skipping %s: it holds run %s", path, rec.run_id)
            continue
        yield rec


def read_records(out_dir: str | Path, clean: bool = False, light: bool = False) -> dict[str, RunRecord]:
    """Every readable record of the study folder ``out_dir``, by run id: those of ``runs.sqlite``,
    and of a ``runs/`` folder of JSON files written by an earlier version (``clean``: remove the
    temporary files a killed writer of that layout left; ``light``: as :meth:`RecordStore.records`)."""
    out_dir = Path(out_dir)
    out = {r.run_id: r for r in _legacy_records(out_dir, clean, light)}
    if (out_dir / RUNS_DB).is_file():
        with RecordStore(out_dir) as store:
            out.update(store.records(light=light))
    return out


def read_statuses(out_dir: str | Path, clean: bool = False) -> dict[str, str]:
    """Run id -> status of every readable record of the study folder ``out_dir`` (as
    :func:`read_records`, ``clean`` included, without keeping the records: a resume of a large study
    needs only these)."""
    out_dir = Path(out_dir)
    out = {r.run_id: r.status for r in _legacy_records(out_dir, clean)}
    if (out_dir / RUNS_DB).is_file():
        with RecordStore(out_dir) as store:
            out.update(store.statuses())
    return out


def read_study_file(out_dir: str | Path) -> dict[str, Any] | None:
    """The study folder ``out_dir``'s ``study.json`` as a mapping, or None (with a warning) when it is missing
    or damaged (not UTF-8, not JSON, not an object): the runner rewrites it, the report does without."""
    path = Path(out_dir) / STUDY_FILE
    if not path.is_file():
        return None
    try:
        data = json.loads(read_bytes_limited(path, str(path)).decode("utf-8"))
    except (OSError, ValueError, RecursionError, ResourceLimitError) as exc:
        logger.warning("studies: %s is unreadable (%s); ignoring it", path, exc)
        return None
    if not isinstance(data, dict):
        logger.warning("studies: %s holds a %s, not an object; ignoring it", path, type(data).__name__)
        return None
    return data


def write_study_file(out_dir: str | Path, info: dict[str, Any]) -> Path:
    """Write the mapping ``info`` as the study folder ``out_dir``'s ``study.json``, atomically."""
    return write_json(Path(out_dir) / STUDY_FILE, to_jsonable(info))
