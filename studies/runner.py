"""The sweep runner: every run of a study on a :class:`concurrent.futures.Executor`, resumable.

Each run is one full mission, :func:`quadopt.pipeline.fly` (plan -> prune -> trajectory ->
closed-loop flight -> metrics), executed by :func:`run_point`, a module-level function that
takes one picklable :class:`~quadopt.studies.spec.RunSpec` and returns one
:class:`~quadopt.studies.records.RunRecord`, so a local process pool and a Dask cluster run the same
code. A run that raises becomes a record with status ``"error"`` and its message; it never
stops the sweep.

The parent process writes each record atomically (:mod:`quadopt.studies.records`) the moment its
future completes, so remote workers need no shared disk. Running the same study into the same
folder again skips every run whose record exists: after a crash, a SIGKILL or Ctrl-C the sweep
resumes, and no finished run is lost or run twice. Seeds derive from the study seed and the
run id, so the same spec gives the same metrics wherever and in whatever order it runs.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import multiprocessing
import os
import platform
import socket
import sys
import threading
import time
import traceback
from collections import Counter
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Any, Callable

import quadopt
from quadopt.errors import StudyError
from quadopt.pipeline import FlyConfig, config_to_dict, fly
from quadopt.studies.records import (STUDY_FILE, RunRecord, read_records, to_jsonable, write_json_atomic,
                             write_record)
from quadopt.studies.spec import RunSpec, StudySpec

__all__ = ["run_point", "run_study", "SweepSummary", "warm_up", "package_version", "InlineExecutor"]

logger = logging.getLogger(__name__)

_WARM: set[str] = set()


def package_version() -> str:
    """The quadopt version (:data:`quadopt.__version__`, the one place it is read)."""
    return quadopt.__version__


def _now() -> str:
    return datetime.now(timezone.utc).isoformat(timespec="milliseconds")


def run_point(run: RunSpec) -> RunRecord:
    """Fly one run of a study and return its record; never raises for a failing run.

    Args:
        run: the run (its parameter point, repeat index and seed).
    Returns:
        The record: ``quadopt fly --json``'s metrics and status, or status ``"error"`` with the
        exception's message and traceback when planning, generation or flight raised.
    """
    started = _now()
    t0 = time.perf_counter()
    config: dict[str, Any] = {}
    metrics: dict[str, Any] = {}
    error = None
    try:
        cfg = run.config()
        config = config_to_dict(cfg)
        result = fly(cfg)
        metrics = result.summary()
        status, message = str(metrics["status"]), str(metrics["message"])
    except Exception as exc:  # a failed run is recorded, not fatal
        status, message = "error", f"{type(exc).__name__}: {exc}"
        error = traceback.format_exc(limit=20)
        logger.warning("studies: run %s (%s) raised %s", run.run_id, run.params, message)
    return RunRecord(run_id=run.run_id, study=run.study, repeat=run.repeat, seed=run.seed,
                     params=dict(run.params), config=to_jsonable(config), status=status, message=message,
                     error=error, metrics=to_jsonable(metrics), wall_time_s=time.perf_counter() - t0,
                     host=socket.gethostname(), pid=os.getpid(), started_at=started, finished_at=_now(),
                     quadopt_version=package_version(), python_version=platform.python_version())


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
    """Load the compiled kernels in this process by flying maze 1 once per generator of
    ``trajectories``; returns the time taken, s.

    Idempotent per process and generator. Failures are logged, not raised (the runs report them).
    """
    t0 = time.perf_counter()
    for name in trajectories:
        if name in _WARM:
            continue
        try:
            fly(FlyConfig(world="maze1", planner="astar", trajectory=name))
        except Exception as exc:  # noqa: BLE001 - warm-up is best effort
            logger.warning("studies: warm-up with %s failed: %s", name, exc)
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


def _init_worker(parent_pid: int, trajectories: tuple[str, ...]) -> None:
    """Process-pool initializer: watch the parent, then warm up the compiled kernels."""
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
        n_recorded: runs run and recorded by this call.
        n_lost: runs whose worker failed (not recorded; a re-run does them).
        status_counts: statuses of the runs recorded by this call.
        wall_time_s: wall time of the whole call (start-up and warm-up included), s.
        steady_time_s: wall time from the first recorded run to the last, s.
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
    wall_time_s: float = 0.0
    steady_time_s: float = 0.0
    compute_time_s: float = 0.0

    @property
    def flights_per_s(self) -> float:
        """Recorded runs per second of the whole call."""
        return self.n_recorded / self.wall_time_s if self.wall_time_s > 0 else float("nan")

    @property
    def steady_flights_per_s_per_worker(self) -> float:
        """Runs per second per worker between the first and the last recorded run (compiled, warm)."""
        if self.n_recorded < 2 or self.steady_time_s <= 0:
            return float("nan")
        return (self.n_recorded - 1) / self.steady_time_s / self.workers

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


def _process_pool(workers: int, trajectories: tuple[str, ...], mp_context: str) -> _Backend:
    ex = cf.ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context(mp_context),
                                initializer=_init_worker, initargs=(os.getpid(), trajectories))
    return _Backend(ex, f"process pool ({workers} workers)", workers, True,
                    lambda: ex.shutdown(wait=True, cancel_futures=True), restartable=True)


def _dask(address: str, trajectories: tuple[str, ...], timeout_s: float) -> _Backend:
    try:
        from distributed import Client
    except ImportError:
        raise StudyError("--scheduler needs Dask distributed: pip install 'quadopt[cluster]'") from None
    try:
        client = Client(address, timeout=f"{timeout_s}s")
    except (OSError, TimeoutError, ValueError) as exc:  # ValueError: a malformed address
        raise StudyError(f"cannot connect to the Dask scheduler at {address}: {exc}") from None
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
    return _process_pool(n, trajectories, mp_context)


def _completed(executor: cf.Executor, run_fn: Callable[[RunSpec], RunRecord], runs: list[RunSpec]):
    """Yield (run, finished future) pairs as runs end (one at a time on the inline executor)."""
    if isinstance(executor, InlineExecutor):
        for r in runs:
            yield r, executor.submit(run_fn, r)
        return
    futures = {executor.submit(run_fn, r): r for r in runs}
    for fut in cf.as_completed(futures):
        yield futures.pop(fut), fut


@contextlib.contextmanager
def _exclusive(out_dir: Path):
    """Hold an advisory lock on ``out_dir`` (released by the kernel even on SIGKILL)."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock
        yield
        return
    with open(out_dir / ".lock", "w") as f:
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
    write_json_atomic(out_dir / STUDY_FILE, to_jsonable({
        "name": spec.name, "source": spec.source, "description": spec.description,
        "n_points": spec.n_points, "n_runs": spec.n_runs, "swept_keys": list(spec.swept_keys),
        "spec": spec.raw, "run_ids": [r.run_id for r in runs], "written_at": _now(),
        "quadopt_version": package_version()}))


def run_study(spec: StudySpec, out_dir: str | Path, *, workers: int | None = None, scheduler: str | None = None,
              executor: cf.Executor | None = None, progress: bool = True, retry_errors: bool = False,
              run_fn: Callable[[RunSpec], RunRecord] = run_point, mp_context: str = "spawn",
              max_pool_restarts: int = 3, on_record: Callable[[RunRecord], None] | None = None,
              connect_timeout_s: float = 10.0) -> SweepSummary:
    """Run every unfinished run of ``spec`` and store one record per run in ``out_dir/runs/``.

    Args:
        spec: the validated study.
        out_dir: output folder (created); records already in it are skipped.
        workers: process-pool size (default: every core); 0 runs in this process.
        scheduler: a Dask scheduler address (``tcp://HOST:PORT``): run on that cluster instead.
        executor: any :class:`concurrent.futures.Executor` to use instead (not shut down here).
        progress: show a progress bar with rate and ETA on stderr.
        retry_errors: run again the runs whose record has status ``"error"``.
        run_fn: the picklable function mapping a RunSpec to a RunRecord.
        mp_context: multiprocessing start method of the process pool.
        max_pool_restarts: times a broken process pool (a worker died) is replaced.
        on_record: called in this process with each record once it is stored.
        connect_timeout_s: how long to try to reach the Dask scheduler, s.
    Returns:
        What was done, with timings.
    Raises:
        StudyError: bad ``workers``, Dask missing or unreachable, ``out_dir`` not a folder we can
            create, or another sweep running in it.
    """
    out = Path(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise StudyError(f"{out}: cannot create the output folder: {exc.strerror or exc}") from None
    with _exclusive(out):
        return _run_locked(spec, out, workers, scheduler, executor, progress, retry_errors, run_fn, mp_context,
                           max_pool_restarts, on_record, connect_timeout_s)


def _run_locked(spec: StudySpec, out: Path, workers: int | None, scheduler: str | None,
                executor: cf.Executor | None, progress: bool, retry_errors: bool,
                run_fn: Callable[[RunSpec], RunRecord], mp_context: str, max_pool_restarts: int,
                on_record: Callable[[RunRecord], None] | None, connect_timeout_s: float) -> SweepSummary:
    from tqdm import tqdm

    t_start = time.perf_counter()
    runs = spec.runs()
    _write_study_file(spec, out, runs)
    done = read_records(out, clean=True)
    finished = {rid for rid, rec in done.items() if not (retry_errors and rec.status == "error")}
    pending = [r for r in runs if r.run_id not in finished]
    n_skipped = len(runs) - len(pending)
    if n_skipped:
        logger.info("studies: %s: %d of %d runs already recorded in %s; resuming", spec.name, n_skipped,
                    len(runs), out)
    counts: Counter[str] = Counter()
    compute = 0.0
    t_first = t_last = None
    n_lost = 0
    label, n_workers = "none", 0
    if pending:
        backend = _backend(workers, scheduler, executor, spec.trajectories, mp_context, connect_timeout_s)
        label, n_workers = backend.label, backend.workers
        bar = tqdm(total=len(runs), initial=n_skipped, desc=spec.name, unit="run", file=sys.stderr,
                   disable=not progress, dynamic_ncols=True, mininterval=0.25, smoothing=0.05)
        restarts = 0

        def record(rec: RunRecord) -> None:
            nonlocal t_first, t_last, compute
            write_record(out, rec)
            now = time.perf_counter()
            t_first = now if t_first is None else t_first
            t_last = now
            compute += rec.wall_time_s
            counts[rec.status] += 1
            if on_record is not None:
                on_record(rec)
            bar.update(1)
            if any(k != "success" for k in counts):
                bar.set_postfix_str(", ".join(f"{k} {v}" for k, v in sorted(counts.items())), refresh=False)

        try:
            while pending:
                broken: list[RunSpec] = []
                for run, fut in _completed(backend.executor, run_fn, pending):
                    try:
                        rec = fut.result()
                    except cf.BrokenExecutor as exc:
                        broken.append(run)
                        logger.debug("studies: run %s lost with the pool: %s", run.run_id, exc)
                        continue
                    except Exception as exc:  # noqa: BLE001 - a worker died or the cluster lost it
                        n_lost += 1
                        logger.warning("studies: run %s was lost by its worker (%s: %s); a re-run will do it",
                                       run.run_id, type(exc).__name__, exc)
                        continue
                    record(rec)
                pending = []
                if broken:
                    if backend.restartable and restarts < max_pool_restarts:
                        restarts += 1
                        logger.warning("studies: a worker process died; restarting the pool (%d of %d) for "
                                       "%d unfinished runs", restarts, max_pool_restarts, len(broken))
                        backend.close()
                        backend = _process_pool(backend.workers, spec.trajectories, mp_context)
                        pending = broken
                    elif backend.restartable:
                        # the pool keeps breaking: fly the rest one at a time, so that a run which kills
                        # its worker is recorded as an error and the runs beside it are not lost
                        logger.warning("studies: the pool broke %d times; flying the %d unfinished runs one "
                                       "at a time", restarts + 1, len(broken))
                        backend.close()
                        backend = _process_pool(1, spec.trajectories, mp_context)
                        for run in broken:
                            try:
                                rec = backend.executor.submit(run_fn, run).result()
                            except cf.BrokenExecutor:
                                rec = crash_record(run)
                                backend.close()
                                backend = _process_pool(1, spec.trajectories, mp_context)
                            record(rec)
                    else:
                        n_lost += len(broken)
                        logger.warning("studies: %d runs were lost with their workers; a re-run will do them",
                                       len(broken))
        finally:
            bar.close()
            if backend.owned:
                backend.close()
    return SweepSummary(study=spec.name, out_dir=str(out), executor=label, workers=max(n_workers, 1),
                        n_runs=len(runs), n_skipped=n_skipped, n_recorded=sum(counts.values()), n_lost=n_lost,
                        status_counts=dict(counts), wall_time_s=time.perf_counter() - t_start,
                        steady_time_s=(t_last - t_first) if t_first is not None else 0.0,
                        compute_time_s=compute)
