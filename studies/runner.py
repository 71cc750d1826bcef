"""The sweep runner: every run of a study on a :class:`concurrent.futures.Executor`, resumable.

Each run is one full mission (plan -> prune -> trajectory -> closed-loop flight -> metrics).
Runs go to the workers in batches (:func:`batches`) of runs that share their plan and
trajectory and differ in plant, controller or repeat; :func:`run_batch`, a module-level
function taking picklable :class:`~quadopt.studies.spec.RunSpec` objects and returning
:class:`~quadopt.studies.records.RunRecord` objects, flies a batch with
:func:`quadopt.pipeline.fly_batch`: one plan per distinct planning input, one trajectory per
distinct generation input, one batched simulator call per shared reference and controller. A
local process pool and a Dask cluster run the same code, and a record is the same whether its
run was batched or flown alone. A run that raises becomes a record with status ``"error"`` and
its message; it never stops the sweep.

The parent process commits each batch's records (:mod:`quadopt.studies.records`, SQLite in WAL
mode) the moment its future completes, so remote workers need no shared disk. Running the same
study into the same folder again skips every run whose record exists: after a crash, a SIGKILL
or Ctrl-C the sweep resumes, and no finished run is lost or run twice. Seeds derive from the
study seed and the run id (which includes the world's content, so a world edited in place is
flown again), so the same spec gives the same metrics wherever and in whatever order it runs.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import dataclasses
import json
import logging
import math
import multiprocessing
import os
import platform
import shutil
import signal
import socket
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from functools import partial
from pathlib import Path
from typing import Any

import quadopt
from quadopt.errors import QuadoptError, ResourceLimitError, StudyError, WorldChangedError
from quadopt.jsonable import to_jsonable
from quadopt.outputs import safe_stderr
from quadopt.pipeline import FlyConfig, config_to_dict, fly_batch
from quadopt.resources import check_memory, memory_limit_bytes
from quadopt.studies.records import (
    STUDY_FILE,
    RecordStore,
    RunRecord,
    read_statuses,
    read_study_file,
    write_study_file,
)
from quadopt.studies.spec import RunSpec, StudySpec
from quadopt.world import World, load_world, world_digest

__all__ = ["run_point", "run_batch", "WorldChangedError", "run_each", "run_study", "check_backend_choice",
           "SweepSummary", "warm_up", "package_version", "InlineExecutor", "BATCH_RUNS"]

#: Most runs in one batch (one task of the pool): they share plans, trajectories and simulator calls.
BATCH_RUNS = 64
#: Memory of one pool worker with its kernels loaded and a batch in flight, bytes (measured about
#: 230 MB resident per worker on a 1440-run sweep with 8 workers).
WORKER_BYTES = 250e6
#: Fewest batches per worker a sweep is cut into (see :func:`batches`).
BATCHES_PER_WORKER = 8

logger = logging.getLogger(__name__)

_WARM: set[str] = set()


def package_version() -> str:
    """The quadopt version (:data:`quadopt.__version__`, the one place it is read)."""
    return quadopt.__version__


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="milliseconds")


def _record(run: RunSpec, status: str, message: str, config: dict[str, Any], metrics: dict[str, Any],
            error: str | None, wall_s: float, started: str) -> RunRecord:
    return RunRecord(run_id=run.run_id, study=run.study, repeat=run.repeat, seed=run.seed,
                     params=dict(run.params), config=to_jsonable(config), status=status, message=message,
                     error=error, metrics=to_jsonable(metrics), wall_time_s=wall_s,
                     host=socket.gethostname(), pid=os.getpid(), started_at=started, finished_at=_now(),
                     quadopt_version=package_version(), python_version=platform.python_version())


def _error(run: RunSpec, exc: BaseException, config: dict[str, Any], wall_s: float, started: str) -> RunRecord:
    message = f"{type(exc).__name__}: {exc}"
    logger.info("studies: run %s (%s) raised %s", run.run_id, run.params, message)  # the CLI sums them up
    tb = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__, limit=20))
    return _record(run, "error", message, config, {}, tb, wall_s, started)


def _flown_worlds(runs: Sequence[RunSpec], configs: Sequence[FlyConfig | None]
                  ) -> tuple[dict[int, World], dict[int, BaseException]]:
    """Each run's world, loaded once per file and checked against the digest its id was made
    from (:attr:`RunSpec.world_digest`), by run index: the runs fly these objects, never the file
    read again unchecked; and the runs whose world could not be loaded (gone, unreadable), with
    the error their records hold.

    Raises:
        WorldChangedError: a world's content changed since the spec was read.
    """
    loaded: dict[str, World | BaseException] = {}
    out: dict[int, World] = {}
    failed: dict[int, BaseException] = {}
    for i, (run, cfg) in enumerate(zip(runs, configs)):
        if cfg is None or not run.world_digest or not isinstance(cfg.world, str):
            continue
        w = loaded.get(cfg.world)
        if w is None:
            try:
                w = loaded[cfg.world] = load_world(cfg.world)
            except QuadoptError as exc:
                w = loaded[cfg.world] = exc
            if isinstance(w, World) and world_digest(w) != run.world_digest:
                raise WorldChangedError(f"studies: world {run.params.get('world')!r} ({cfg.world}) changed since the "
                                        "study started: its runs are not flown; run the study again to fly the new "
                                        "content (as new runs)")
        if isinstance(w, World):
            out[i] = w
        else:
            failed[i] = w
    return out, failed


def run_batch(runs: Sequence[RunSpec]) -> list[RunRecord]:
    """Fly the runs of a batch with :func:`quadopt.pipeline.fly_batch` (sharing plans,
    trajectories and simulator calls) and return one record per run, in order; never raises
    for a failing run.

    Each record's ``wall_time_s`` is its share of the batch's wall time. A run that raises is a
    record with status ``"error"``, its message and traceback; the others are unaffected.

    Raises:
        WorldChangedError: a world file's content is not the one the runs' ids were made from
            (edited during the sweep); nothing of the batch is flown.
    """
    started = _now()
    t0 = time.perf_counter()
    configs: list[FlyConfig | None] = []
    errors: dict[int, BaseException] = {}
    for i, run in enumerate(runs):
        try:
            configs.append(run.config())
        except Exception as exc:  # a run that cannot be posed is recorded, not fatal
            configs.append(None)
            errors[i] = exc
    worlds, unloadable = _flown_worlds(runs, configs)
    errors.update(unloadable)  # recorded as errors, not flown
    valid = [i for i, c in enumerate(configs) if c is not None and i not in errors]
    flown = [dataclasses.replace(c, world=worlds[i]) if i in worlds else c
             for i, c in ((i, configs[i]) for i in valid)]
    try:
        results = fly_batch(flown, return_exceptions=True)
    except Exception:  # noqa: BLE001 - an unexpected failure: fly the runs one by one to isolate it
        results = []
        for c in flown:
            try:
                results.append(fly_batch([c], return_exceptions=True)[0])
            except Exception as exc:  # noqa: BLE001
                results.append(exc)
    share = (time.perf_counter() - t0) / max(len(runs), 1)
    out: list[RunRecord] = []
    by_index = dict(zip(valid, results))
    for i, run in enumerate(runs):
        c = configs[i]
        config = config_to_dict(c) if c is not None else {}
        res = errors.get(i, by_index.get(i))
        if isinstance(res, BaseException):
            out.append(_error(run, res, config, share, started))
            continue
        summary = res.summary()
        out.append(_record(run, str(summary["status"]), str(summary["message"]), config, summary, None, share,
                           started))
    return out


def run_point(run: RunSpec) -> RunRecord:
    """Fly one run of a study and return its record; never raises for a failing run.

    Args:
        run: the run (its parameter point, repeat index and seed).
    Returns:
        The record: ``quadopt fly --json``'s metrics and status, or status ``"error"`` with the
        exception's message and traceback when planning, generation or flight raised.
    Raises:
        WorldChangedError: the run's world file changed since the spec was read (not flown).
    """
    return run_batch([run])[0]


def run_each(run_fn: Callable[[RunSpec], RunRecord], runs: Sequence[RunSpec]) -> list[RunRecord]:
    """Apply a per-run function to the runs of a batch (for :func:`run_study`'s ``run_fn``)."""
    return [run_fn(r) for r in runs]


def crash_record(run: RunSpec) -> RunRecord:
    """The error record of a run whose worker process died while flying it (alone in its pool)."""
    now = _now()
    return RunRecord(run_id=run.run_id, study=run.study, repeat=run.repeat, seed=run.seed,
                     params=dict(run.params), config={}, status="error",
                     message="the worker process died while flying this run (it ran alone, so it is the cause)",
                     error=None, metrics={}, wall_time_s=0.0, host=socket.gethostname(), pid=os.getpid(),
                     started_at=now, finished_at=now, quadopt_version=package_version(),
                     python_version=platform.python_version())


def warm_up(trajectories: tuple[str, ...] = ("bangbang",)) -> float:
    """Load the compiled kernels in this process by flying maze 1 twice (one batched simulator
    call) per generator of ``trajectories``; returns the time taken, s.

    Idempotent per process and generator. Failures are logged, not raised (the runs report them).
    """
    t0 = time.perf_counter()
    for name in trajectories:
        if name in _WARM:
            continue
        try:
            fly_batch([FlyConfig(world="maze1", planner="astar", trajectory=name, seed=s) for s in (0, 1)])
        except Exception as exc:  # noqa: BLE001 - warm-up is best effort
            logger.info("studies: warm-up with %s failed: %s", name, exc)  # the runs record why
        _WARM.add(name)
    return time.perf_counter() - t0


def _watch_parent(parent_pid: int, interval_s: float = 0.5) -> None:
    """Exit this worker when the sweep process is gone (SIGKILL leaves pool workers orphaned)."""
    ppid = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(interval_s)
            try:
                os.kill(parent_pid, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:
                pass
            if os.getppid() != ppid:
                os._exit(1)

    threading.Thread(target=watch, name="studies-parent-watch", daemon=True).start()


def _init_worker(parent_pid: int, trajectories: tuple[str, ...], log_level: int = logging.WARNING) -> None:
    """Process-pool initializer: leave Ctrl-C to the parent (which stops the pool and keeps every
    finished run; a terminal sends SIGINT to the whole group), log as the parent does (its level,
    each message led by its level), watch the parent, then warm up the compiled kernels."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    logging.basicConfig(level=log_level, format="%(levelname)s: %(message)s", stream=sys.stderr)
    _watch_parent(parent_pid)
    warm_up(trajectories)


class InlineExecutor(cf.Executor):
    """Runs each submitted call at once in this process (``workers=0``: debugging, tests).

    :func:`run_study` submits to it one run at a time, so each record is still stored as soon
    as its run ends.
    """

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future:
        """Call ``fn(*args, **kwargs)`` now; return a completed future."""
        fut: cf.Future = cf.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except BaseException as exc:  # noqa: BLE001 - delivered through the future
            fut.set_exception(exc)
        return fut


@dataclass(frozen=True)
class SweepSummary:
    """What one call of :func:`run_study` did.

    Attributes:
        study: study name.
        out_dir: the output folder.
        executor: "inline", "process pool (N workers)" or "dask <address> (N workers)".
        workers: parallel workers used: pool processes, Dask worker threads, 1 inline.
        n_runs: runs in the spec.
        n_skipped: runs whose record already existed (resumed).
        n_skipped_errors: of those, runs recorded with status ``"error"`` and not retried
            (``retry_errors`` off).
        n_recorded: runs run and recorded by this call.
        n_lost: runs whose worker failed (not recorded; a re-run does them).
        status_counts: statuses of the runs recorded by this call.
        skipped_status_counts: statuses of the spec's runs recorded before and not run again
            (with :attr:`status_counts`: every recorded run of the spec).
        error_messages: (message, count) of the runs that raised, most frequent first.
        wall_time_s: wall time of the whole call (start-up and warm-up included), s.
        steady_time_s: wall time from the first recorded unit (a batch of runs) to the last, s.
        steady_runs: runs recorded after the first unit: those :attr:`steady_time_s` ran.
        compute_time_s: sum of the recorded runs' own wall times, s.
    """

    study: str
    out_dir: str
    executor: str
    workers: int
    n_runs: int
    n_skipped: int
    n_recorded: int
    n_lost: int
    status_counts: dict[str, int] = field(default_factory=dict)
    error_messages: tuple[tuple[str, int], ...] = ()
    n_skipped_errors: int = 0
    wall_time_s: float = 0.0
    steady_time_s: float = 0.0
    compute_time_s: float = 0.0
    skipped_status_counts: dict[str, int] = field(default_factory=dict)
    steady_runs: int = 0

    @property
    def flights_per_s(self) -> float:
        """Recorded runs per second of the whole call."""
        return self.n_recorded / self.wall_time_s if self.wall_time_s > 0 else float("nan")

    @property
    def steady_flights_per_s_per_worker(self) -> float:
        """Runs per second per worker between the first and the last recorded unit (compiled, warm):
        the runs recorded after the first unit over the time they took; NaN with one unit."""
        if self.steady_runs < 1 or self.steady_time_s <= 0:
            return float("nan")
        return self.steady_runs / self.steady_time_s / self.workers

    @property
    def compute_flights_per_s(self) -> float:
        """Runs per second of a worker's own time: recorded runs / the sum of their wall times."""
        return self.n_recorded / self.compute_time_s if self.compute_time_s > 0 else float("nan")

    def to_dict(self) -> dict[str, Any]:
        """JSON-able form, with the rates."""
        d = {k: getattr(self, k) for k in self.__dataclass_fields__}
        d.update(flights_per_s=self.flights_per_s,
                 steady_flights_per_s_per_worker=self.steady_flights_per_s_per_worker,
                 compute_flights_per_s=self.compute_flights_per_s)
        return to_jsonable(d)


@dataclass
class _Backend:
    executor: cf.Executor
    label: str
    workers: int
    owned: bool
    close: Callable[[], None]
    restartable: bool = False
    #: cancel the units no worker has taken (None: cancel each future); a process pool's shutdown
    #: does it in its own thread, where cancelling its futures one by one races its breakage handling
    cancel_pending: Callable[[], None] | None = None
    #: stop now, the units being flown dropped (a second interrupt); None: :attr:`close`
    abort: Callable[[], None] | None = None


def _abort_pool(ex: cf.ProcessPoolExecutor, processes: dict[int, Any]) -> None:
    """Stop the pool ``ex`` at once: cancel what waits, terminate its worker ``processes`` (what
    they were flying is lost, and run again by a resume)."""
    procs = list(processes.values())
    ex.shutdown(wait=False, cancel_futures=True)
    for p in procs:
        p.terminate()
    for p in procs:
        p.join(timeout=5)


def _process_pool(workers: int, trajectories: tuple[str, ...], mp_context: str) -> _Backend:
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(mp_context),
                                initializer=_init_worker,
                                initargs=(os.getpid(), trajectories, logging.getLogger().getEffectiveLevel()))
    # CPython's pool keeps its workers in this dict, and forgets it at shutdown: held for an abort
    processes = getattr(ex, "_processes", None)
    processes = processes if isinstance(processes, dict) else {}  # (not "or {}": it is empty until the first task)
    return _Backend(ex, f"process pool ({workers} worker{'s' if workers != 1 else ''})", workers, True,
                    lambda: ex.shutdown(wait=True, cancel_futures=True), restartable=True,
                    cancel_pending=lambda: ex.shutdown(wait=False, cancel_futures=True),
                    abort=partial(_abort_pool, ex, processes))


def _dask(address: str, trajectories: tuple[str, ...], timeout_s: float) -> _Backend:
    try:
        from distributed import Client
    except ImportError:
        raise StudyError("--scheduler needs Dask distributed: pip install 'quadopt[cluster]'") from None
    try:
        client = Client(address, timeout=f"{timeout_s}s")
    except Exception as exc:  # noqa: BLE001 - OSError, TimeoutError, ValueError (a malformed address), or
        # distributed's own failure to start its IO loop (an AssertionError on a loaded machine)
        why = str(exc) or type(exc).__name__
        raise StudyError(f"cannot connect to the Dask scheduler at {address}: {why}") from None
    info = client.scheduler_info().get("workers", {})
    n = sum(int(w.get("nthreads", 1)) for w in info.values()) or 1  # worker threads: runs in parallel
    try:
        client.run(warm_up, trajectories)
    except Exception as exc:  # noqa: BLE001 - warm-up is best effort
        logger.warning("studies: warm-up on the Dask workers failed: %s", exc)
    ex = client.get_executor(pure=False)

    def close() -> None:
        ex.shutdown(wait=False)
        client.close()

    return _Backend(ex, f"dask {address} ({len(info)} workers, {n} threads)", n, True, close)


def _backend(workers: int | None, scheduler: str | None, executor: cf.Executor | None,
             trajectories: tuple[str, ...], mp_context: str, connect_timeout_s: float) -> _Backend:
    if executor is not None:
        return _Backend(executor, type(executor).__name__, workers or 1, False, lambda: None)
    if scheduler:
        return _dask(scheduler, trajectories, connect_timeout_s)
    n = _cpu_count() if workers is None else workers
    if n < 0:
        raise StudyError(f"--workers must be >= 0 (0: run in this process), got {workers}")
    if n == 0:
        return _Backend(InlineExecutor(), "inline", 1, True, lambda: None)
    fits = max(1, int(memory_limit_bytes() // WORKER_BYTES))
    if workers is None and n > fits:  # the default, one per core: as many as the memory limit holds
        logger.info("studies: %d workers (of %d cores) fit the memory limit at about %.0f MB each", fits, n,
                    WORKER_BYTES / 1e6)
        n = fits
    check_memory(f"{n} worker processes of about {WORKER_BYTES / 1e6:.0f} MB each", n * WORKER_BYTES,
                 "use fewer --workers")
    return _process_pool(n, trajectories, mp_context)


def _completed(executor: cf.Executor, unit_fn: Callable[[Sequence[RunSpec]], list[RunRecord]],
               units: list[tuple[RunSpec, ...]], in_flight: dict[cf.Future, tuple[RunSpec, ...]]):
    """Yield (unit, finished future) pairs as units end (one at a time on the inline executor);
    ``in_flight`` holds the submitted units the caller has not yet handled (:func:`_drain` reads it)."""
    if isinstance(executor, InlineExecutor):
        for u in units:
            yield u, executor.submit(unit_fn, u)
        return
    in_flight.update({executor.submit(unit_fn, u): u for u in units})
    for fut in cf.as_completed(list(in_flight)):
        yield in_flight[fut], fut
        del in_flight[fut]  # once the caller is done with it: an interrupt while it records drains it


def _drain(in_flight: dict[cf.Future, tuple[RunSpec, ...]], record: Callable[[list[RunRecord]], None],
           backend: _Backend) -> None:
    """On an interrupt: cancel the units not started, wait for the running ones (their workers
    finish them whatever the parent does) and record those that end with records; a second
    interrupt stops the wait (and the caller then stops the workers), and the units still
    running are run again by a resume."""
    if backend.cancel_pending is not None:
        backend.cancel_pending()
        waiting = list(in_flight)
    else:
        waiting = [f for f in in_flight if not f.cancel()]
    flying = sum(len(in_flight[f]) for f in waiting if not f.done())
    if flying:
        logger.warning("studies: interrupted; recording the runs the workers have taken (at most %d; Ctrl-C again "
                       "to stop them and leave them to a resume)", flying)
    remaining = set(waiting)
    while remaining:
        # polled: a future the pool cancels in its own thread never wakes a waiter (as_completed would hang)
        done, _ = cf.wait(remaining, timeout=0.2, return_when=cf.FIRST_COMPLETED)
        remaining = {f for f in remaining - done if not f.cancelled()}
        for fut in (f for f in waiting if f in done and not f.cancelled()):  # in the order submitted
            try:
                recs = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost unit: a resume runs it
                logger.debug("studies: a unit in flight ended without records: %s", exc)
                continue
            record(recs)


#: Parameters that do not change a run's plan: runs that differ only in these share it.
_NOT_PLANNING = ("trajectory", "accel", "times", "controller", "plant", "settle_time_s", "preroll_s",
                 "goal_tolerance_m")
_NOT_PLANNING_GROUPS = ("plant.", "trajectory_params.", "controller_params.")


def _sharing_key(run: RunSpec) -> str:
    """Runs with the same key share their plan (they differ in generator, plant, controller,
    repeat...): the batches are built from them."""
    keep = {k: v for k, v in run.params.items()
            if k not in _NOT_PLANNING and not k.startswith(_NOT_PLANNING_GROUPS)}
    return json.dumps(keep, sort_keys=True, default=repr)


def batches(runs: Sequence[RunSpec], size: int = BATCH_RUNS, min_batches: int = 1) -> list[tuple[RunSpec, ...]]:
    """The runs in batches, each of runs that share their plan (the same world, planner, margin,
    resolution, query and pruning), in the runs' order of first appearance; :func:`run_batch`
    then also shares trajectories and simulator calls within a batch.

    The runs of one plan and one seed (one repeat: a sampling planner's plan, the compared
    pairs) are never cut apart, so they fly one plan even where the planner runs to a wall-clock
    limit. Between seeds, a plan's runs are cut into batches of at most ``size`` runs and, where
    the plans alone give fewer than ``min_batches`` batches, into more, in proportion to their
    number: tasks for every worker, and a batch in flight when a sweep is interrupted is a part
    of it. A batch is larger than ``size`` only where one seed's runs alone are.
    """
    groups: dict[str, dict[int, list[RunSpec]]] = {}
    for r in runs:
        groups.setdefault(_sharing_key(r), {}).setdefault(r.seed, []).append(r)
    out: list[tuple[RunSpec, ...]] = []
    for by_seed in groups.values():
        units = list(by_seed.values())
        n_runs = sum(map(len, units))
        n = min(len(units), max(math.ceil(n_runs / size), math.ceil(min_batches * n_runs / max(len(runs), 1))))
        out.extend(_pack(units, n))
    return out


def _pack(units: list[list[RunSpec]], n: int) -> list[tuple[RunSpec, ...]]:
    """The ``units`` (lists of runs kept whole), in order, in ``n`` pieces of nearly equal numbers of runs."""
    total = sum(map(len, units))
    pieces: list[tuple[RunSpec, ...]] = []
    piece: list[RunSpec] = []
    done = 0
    for k, unit in enumerate(units):
        piece.extend(unit)
        still = n - len(pieces) - 1  # pieces to fill after this one
        if still == 0:
            continue
        if len(units) - k - 1 == still or done + len(piece) >= total * (len(pieces) + 1) / n:
            pieces.append(tuple(piece))
            done += len(piece)
            piece = []
    if piece:
        pieces.append(tuple(piece))
    return pieces


@contextlib.contextmanager
def _exclusive(out_dir: Path):
    """Hold an advisory lock on ``out_dir`` (released by the kernel even on SIGKILL)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    lock = out_dir / ".lock"
    try:
        f = open(lock, "w")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise StudyError(f"{out_dir}: cannot open the folder's lock file {lock}: {exc.strerror or exc}") from None
    with f:
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise StudyError(f"{out_dir}: another sweep is running in this folder") from None
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def _cpu_count() -> int:
    try:
        return len(os.sched_getaffinity(0)) or 1
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def _write_study_file(spec: StudySpec, out_dir: Path, runs: list[RunSpec]) -> None:
    """Write study.json; warn when the folder holds the runs of another spec (or another version of it)."""
    old = read_study_file(out_dir)
    raw = to_jsonable(spec.raw)
    if old is not None and old.get("spec") is not None and old.get("spec") != raw:
        logger.warning("studies: %s held the runs of another spec (%s, written %s); its records are kept, runs of "
                       "this spec that match theirs (same point, world content, seed) are reused, the others are "
                       "left out of this spec's report", out_dir, old.get("source", "?"), old.get("written_at", "?"))
    write_study_file(out_dir, {
        "name": spec.name, "source": spec.source, "description": spec.description,
        "n_points": spec.n_points, "n_runs": spec.n_runs, "swept_keys": list(spec.swept_keys),
        "spec": raw, "notes": list(spec.notes), "run_ids": [r.run_id for r in runs], "written_at": _now(),
        "quadopt_version": package_version()})


def check_backend_choice(workers: int | None, scheduler: str | None) -> None:
    """Refuse local workers beside a Dask scheduler (on a cluster its workers run the study).

    Raises:
        StudyError: both are given.
    """
    if scheduler is not None and workers is not None:
        raise StudyError(f"workers (--workers {workers}) and a scheduler (--scheduler): choose one (on a Dask "
                         "cluster its workers run the study)")


def run_study(spec: StudySpec, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              executor: cf.Executor | None = None, progress: bool = True, retry_errors: bool = False,
              run_fn: Callable[[RunSpec], RunRecord] | None = None, batch_size: int = BATCH_RUNS,
              mp_context: str = "spawn", max_pool_restarts: int = 3,
              on_record: Callable[[RunRecord], None] | None = None, connect_timeout_s: float = 10.0) -> SweepSummary:
    """Run every unfinished run of ``spec`` and store one record per run in ``out_dir/runs.sqlite``.

    Runs go to the workers in batches of runs that share their plan and trajectory
    (:func:`batches`), flown by :func:`run_batch`; each batch's records are committed together
    as it ends.

    Args:
        spec: the validated study.
        out_dir: output folder (created if its parent exists); records already in it are skipped.
        workers: process-pool size (default: every core); 0 runs in this process.
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``): run on that cluster instead.
        executor: any :class:`concurrent.futures.Executor` to use instead (not shut down here).
        progress: show a progress bar with rate and ETA on stderr.
        retry_errors: run again the runs whose record has status ``"error"``.
        run_fn: a picklable function mapping one RunSpec to its RunRecord, flown one run per task
            instead of the batches (tests, experiments).
        batch_size: most runs in a batch.
        mp_context: multiprocessing start method of the process pool.
        max_pool_restarts: times a broken process pool (a worker died) is replaced.
        on_record: called in this process with each record once it is stored.
        connect_timeout_s: how long to try to reach the Dask scheduler, s.
    Returns:
        What was done, with timings.
    Raises:
        StudyError: bad ``workers``, ``workers`` beside ``scheduler``, Dask missing or unreachable,
            ``out_dir`` not a folder we can create or write, or another sweep running in it.
        ResourceLimitError: more ``workers`` than the memory limit holds (the default, one per
            core, is cut to what it holds).
    """
    from quadopt.errors import OutputError
    from quadopt.outputs import check_output_dir

    check_backend_choice(workers, scheduler)
    out = Path(out_dir)
    created = not out.exists()
    try:
        check_output_dir(out, "study output folder", parents=True)
    except OutputError as exc:
        raise StudyError(str(exc)) from None
    with _exclusive(out):
        try:
            return _run_locked(spec, out, workers, scheduler, executor, progress, retry_errors, run_fn, batch_size,
                               mp_context, max_pool_restarts, on_record, connect_timeout_s)
        except (StudyError, ResourceLimitError):  # nothing ran (no workers, an unreachable cluster, too many
            # workers for the memory): leave no folder this call made
            if created and {p.name for p in out.iterdir()} <= {STUDY_FILE, ".lock"}:
                shutil.rmtree(out, ignore_errors=True)
            raise


def _run_locked(spec: StudySpec, out: Path, workers: int | None, scheduler: str | None,
                executor: cf.Executor | None, progress: bool, retry_errors: bool,
                run_fn: Callable[[RunSpec], RunRecord] | None, batch_size: int, mp_context: str,
                max_pool_restarts: int, on_record: Callable[[RunRecord], None] | None,
                connect_timeout_s: float) -> SweepSummary:
    from tqdm import tqdm

    t_start = time.perf_counter()
    runs = spec.runs()
    _write_study_file(spec, out, runs)
    done = read_statuses(out, clean=True)
    finished = {rid for rid, status in done.items() if not (retry_errors and status == "error")}
    pending = [r for r in runs if r.run_id not in finished]
    n_skipped = len(runs) - len(pending)
    ids = {r.run_id for r in runs}
    skipped = Counter(done[rid] for rid in finished & ids)
    n_skipped_errors = skipped.get("error", 0)
    if n_skipped:
        logger.info("studies: %s: %d of %d runs already recorded in %s; resuming", spec.name, n_skipped,
                    len(runs), out)
    unit_fn: Callable[[Sequence[RunSpec]], list[RunRecord]] = run_batch if run_fn is None else partial(run_each,
                                                                                                      run_fn)
    one_fn = run_point if run_fn is None else run_fn
    counts: Counter[str] = Counter()
    errors: Counter[str] = Counter()
    compute = 0.0
    t_first = t_last = None
    n_first = 0  # runs of the first recorded unit (not in the steady rate)
    n_lost = 0
    changed: set[str] = set()
    label, n_workers = "none", 0
    if pending:
        backend = _backend(workers, scheduler, executor, spec.trajectories, mp_context, connect_timeout_s)
        label, n_workers = backend.label, backend.workers
        bar = tqdm(total=len(runs), initial=n_skipped, desc=spec.name, unit="run", file=safe_stderr,
                   disable=not progress, dynamic_ncols=True, mininterval=0.25, smoothing=0.05)
        restarts = 0
        store = RecordStore(out)

        stored: set[str] = set()

        def record(recs: list[RunRecord]) -> None:
            nonlocal t_first, t_last, compute, n_first
            recs = [r for r in recs if r.run_id not in stored]  # a unit drained after an interrupt mid-record
            if not recs:
                return
            store.put_many(recs)
            stored.update(r.run_id for r in recs)
            now = time.perf_counter()
            if t_first is None:
                t_first, n_first = now, len(recs)
            t_last = now
            for rec in recs:
                compute += rec.wall_time_s
                counts[rec.status] += 1
                if rec.status == "error":
                    errors[rec.message] += 1
                if on_record is not None:
                    on_record(rec)
            bar.update(len(recs))
            if any(k != "success" for k in counts):
                bar.set_postfix_str(", ".join(f"{k} {v}" for k, v in sorted(counts.items())), refresh=False)

        units = batches(pending, batch_size if run_fn is None else 1,
                        min_batches=BATCHES_PER_WORKER * max(n_workers, 1))
        in_flight: dict[cf.Future, tuple[RunSpec, ...]] = {}
        aborted = False
        try:
            while units:
                broken: list[RunSpec] = []
                for unit, fut in _completed(backend.executor, unit_fn, units, in_flight):
                    try:
                        recs = fut.result()
                    except cf.BrokenExecutor as exc:
                        broken.extend(unit)
                        logger.debug("studies: %d runs lost with the pool: %s", len(unit), exc)
                        continue
                    except WorldChangedError as exc:
                        n_lost += len(unit)
                        if str(exc) not in changed:
                            changed.add(str(exc))
                            logger.warning("%s", exc)
                        continue
                    except Exception as exc:  # noqa: BLE001 - a worker died or the cluster lost it
                        n_lost += len(unit)
                        logger.warning("studies: %d runs were lost by their worker (%s: %s); a re-run will do them",
                                       len(unit), type(exc).__name__, exc)
                        continue
                    record(recs)
                units = []
                if broken:
                    if backend.restartable and restarts < max_pool_restarts:
                        restarts += 1
                        logger.warning("studies: a worker process died; restarting the pool (%d of %d) for "
                                       "%d unfinished runs", restarts, max_pool_restarts, len(broken))
                        backend.close()
                        backend = _process_pool(backend.workers, spec.trajectories, mp_context)
                        units = [(r,) for r in broken]  # one run per task now: find the one that kills
                    elif backend.restartable:
                        # the pool keeps breaking: fly the rest one at a time, so that a run which kills
                        # its worker is recorded as an error and the runs beside it are not lost
                        logger.warning("studies: the pool broke %d times; flying the %d unfinished runs one "
                                       "at a time", restarts + 1, len(broken))
                        backend.close()
                        backend = _process_pool(1, spec.trajectories, mp_context)
                        for run in broken:
                            one = backend.executor.submit(one_fn, run)
                            in_flight[one] = (run,)
                            try:
                                rec = one.result()
                            except cf.BrokenExecutor:
                                del in_flight[one]
                                rec = crash_record(run)
                                backend.close()
                                backend = _process_pool(1, spec.trajectories, mp_context)
                            except WorldChangedError as exc:
                                del in_flight[one]
                                n_lost += 1
                                if str(exc) not in changed:
                                    changed.add(str(exc))
                                    logger.warning("%s", exc)
                                continue
                            record([rec])
                            in_flight.pop(one, None)
                    else:
                        n_lost += len(broken)
                        logger.warning("studies: %d runs were lost with their workers; a re-run will do them",
                                       len(broken))
        except KeyboardInterrupt:  # Ctrl-C, or SIGTERM (quadopt.cli): keep what the workers finish
            try:
                _drain(in_flight, record, backend)
            except KeyboardInterrupt:  # a second one: stop now
                aborted = True
                raise
            raise
        finally:
            bar.close()
            store.close()
            if backend.owned:
                (backend.abort if aborted and backend.abort is not None else backend.close)()
    return SweepSummary(study=spec.name, out_dir=str(out), executor=label, workers=max(n_workers, 1),
                        n_runs=len(runs), n_skipped=n_skipped, n_recorded=sum(counts.values()), n_lost=n_lost,
                        status_counts=dict(counts), error_messages=tuple(errors.most_common()),
                        n_skipped_errors=n_skipped_errors, skipped_status_counts=dict(skipped),
                        wall_time_s=time.perf_counter() - t_start,
                        steady_time_s=(t_last - t_first) if t_first is not None else 0.0,
                        steady_runs=sum(counts.values()) - n_first, compute_time_s=compute)
