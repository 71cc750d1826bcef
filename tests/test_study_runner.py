"""The sweep runner: complete records; errors recorded; resume; determinism; batches equal single
runs; damaged records and study files redone; worlds edited in place re-flown; SIGKILL mid-sweep."""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import quadopt.studies.runner as runner
from quadopt.errors import StudyError
from quadopt.outputs import write_json
from quadopt.pipeline import FlyConfig, fly
from quadopt.studies.records import LEGACY_RUNS_DIR, RUNS_DB, STUDY_FILE, TIMING_METRICS, RecordStore, read_records
from quadopt.studies.runner import BATCH_RUNS, BATCHES_PER_WORKER, batches, run_batch, run_point, run_study
from quadopt.studies.spec import load_spec, spec_from_mapping

SMALL = {"study": {"name": "small", "worlds": ["maze1"], "planners": ["astar"], "trajectories": ["bangbang"],
                   "repeats": 2, "seed": 7},
         "sweep": {"margin": [0.2, 0.3]},
         "plant": {"mocap_noise_m": 0.0005}}


def small_spec(**study):
    data = json.loads(json.dumps(SMALL))
    data["study"].update(study)
    return spec_from_mapping(data, source="<test>")


def metrics_without_timing(rec) -> dict:
    return {k: v for k, v in rec.metrics.items() if k not in TIMING_METRICS}


def test_small_study_writes_one_complete_record_per_run(tmp_path: Path) -> None:
    spec = small_spec()
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert (s.n_runs, s.n_recorded, s.n_skipped, s.n_lost) == (4, 4, 0, 0)
    assert s.status_counts == {"success": 4}
    recs = read_records(tmp_path)
    assert sorted(recs) == sorted(r.run_id for r in spec.runs())
    assert sorted(p.name for p in tmp_path.iterdir() if not p.name.startswith(".")) == [
        RUNS_DB, STUDY_FILE] or set(p.name for p in tmp_path.iterdir()) >= {RUNS_DB, STUDY_FILE}
    summary_keys = set(fly(FlyConfig(world="maze1", trajectory="bangbang")).summary())
    for rec in recs.values():
        d = rec.to_dict()
        for k in ("run_id", "study", "repeat", "seed", "params", "config", "status", "message", "error", "metrics",
                  "wall_time_s", "host", "pid", "started_at", "finished_at", "quadopt_version"):
            assert k in d, k
        assert d["study"] == "small" and d["status"] == "success" and d["error"] is None
        assert d["params"]["plant.mocap_noise_m"] == 0.0005 and d["config"]["seed"] == d["seed"]
        assert summary_keys <= set(d["metrics"]), summary_keys - set(d["metrics"])
        assert d["metrics"]["max_horizontal_error_m"] > 0 and d["wall_time_s"] > 0
        assert d["quadopt_version"] not in ("", "unknown")
    study = json.loads((tmp_path / "study.json").read_text())
    assert study["n_runs"] == 4 and sorted(study["run_ids"]) == sorted(recs)


def test_a_batch_gives_the_records_of_single_runs(tmp_path: Path) -> None:
    """Runs flown together (one plan, one trajectory, one batched simulator call) give exactly the
    metrics of the same runs flown alone; timing fields aside."""
    data = json.loads(json.dumps(SMALL))
    data["study"].update(controllers=["se3", "se3-adaptive"], repeats=3)
    data["sweep"]["plant.mass_scale"] = [1.0, 1.13]
    spec = spec_from_mapping(data, source="<test>")
    runs = spec.runs()
    units = batches(runs)
    assert len(units) == 2 and sum(len(u) for u in units) == len(runs) == 24  # one per margin
    together = {r.run_id: r for u in units for r in run_batch(u)}
    for run in runs[::3]:
        alone = run_point(run)
        assert alone.status == together[run.run_id].status == "success"
        assert metrics_without_timing(alone) == metrics_without_timing(together[run.run_id])


def test_batches_are_cut_finer_to_keep_workers_busy_but_never_within_a_seed() -> None:
    data = json.loads(json.dumps(SMALL))
    data["study"].update(controllers=["se3", "se3-adaptive"], repeats=3)
    runs = spec_from_mapping(data, source="<test>").runs()  # 2 margins (plans) x 2 controllers x 3 repeats
    assert len(runs) == 12
    # a plan's runs of one seed (the two controllers of a repeat: a compared pair) stay in one batch
    for min_batches, size, n_units in [(1, 64, 2), (8, 64, 6), (5, 64, 6), (12, 64, 6), (100, 64, 6), (1, 4, 4)]:
        units = batches(runs, size, min_batches=min_batches)
        assert sorted(r.run_id for u in units for r in u) == sorted(r.run_id for r in runs)
        assert len(units) == n_units, (min_batches, size)
        where = {r.run_id: k for k, u in enumerate(units) for r in u}
        for a in runs:
            for b in runs:
                if a.params["margin"] == b.params["margin"] and a.seed == b.seed:
                    assert where[a.run_id] == where[b.run_id]
        assert all(len({json.dumps(r.params["margin"]) for r in u}) == 1 and 1 <= len(u) <= size for u in units)
        assert max(map(len, units)) - min(map(len, units)) <= 2  # whole seeds of 2 runs each


def test_the_steady_rate_counts_the_runs_after_the_first_batch(tmp_path: Path) -> None:
    """Two generators of one repeat share a plan and a seed, so each margin's two runs are one
    batch, recorded together: the steady rate is the second batch's 2 runs over the time between
    the two batches (not n - 1 = 3 runs)."""
    spec = small_spec(trajectories=["bangbang", "minsnap"], repeats=1)
    units = batches(spec.runs(), BATCH_RUNS, min_batches=BATCHES_PER_WORKER)
    assert [len(u) for u in units] == [2, 2]
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert s.n_recorded == 4 and s.steady_runs == 2
    assert s.steady_flights_per_s_per_worker == pytest.approx(2 / s.steady_time_s)


def test_a_compared_pair_flies_one_plan_of_an_anytime_planner(tmp_path: Path) -> None:
    """RRT* runs to its wall-clock limit, so two plans with one seed can differ: the runs of a
    pair (the two controllers of a repeat) share one plan, on a pool cut into many batches too."""
    data = json.loads(json.dumps(SMALL))
    data["study"].update(planners=["ompl-rrtstar"], controllers=["se3", "se3-adaptive"], repeats=3,
                         time_limit_s=0.05)
    data["sweep"] = {"plant.mass_scale": [1.0, 1.1]}
    spec = spec_from_mapping(data, source="<test>")
    run_study(spec, tmp_path, workers=0, progress=False, batch_size=2)
    recs = read_records(tmp_path)
    by_seed: dict[int, set[float]] = {}
    for r in recs.values():
        by_seed.setdefault(r.seed, set()).add(r.metrics["path_length_m"])
    assert len(by_seed) == 3 and all(len(lengths) == 1 for lengths in by_seed.values()), by_seed


def test_same_spec_and_seed_give_the_same_metrics(tmp_path: Path) -> None:
    spec = small_spec()
    run_study(spec, tmp_path / "a", workers=0, progress=False)
    run_study(small_spec(), tmp_path / "b", workers=0, progress=False)
    a, b = read_records(tmp_path / "a"), read_records(tmp_path / "b")
    assert a.keys() == b.keys()
    for rid in a:
        assert metrics_without_timing(a[rid]) == metrics_without_timing(b[rid])
    # repeats differ (their noise seeds do), and a record equals a direct run of its config
    recs = sorted(a.values(), key=lambda r: (r.params["margin"], r.repeat))
    assert recs[0].metrics["position_rmse_m"] != recs[1].metrics["position_rmse_m"]
    direct = fly(spec.runs()[0].config()).summary()
    rec = a[spec.runs()[0].run_id]
    assert rec.metrics["position_rmse_m"] == direct["position_rmse_m"]
    # another study seed gives other seeds, hence other noise
    c = run_study(small_spec(seed=8), tmp_path / "c", workers=0, progress=False)
    assert c.n_recorded == 4
    assert not set(read_records(tmp_path / "c")) & set(a)


def test_resume_skips_finished_runs(tmp_path: Path) -> None:
    spec = small_spec()
    run_study(spec, tmp_path, workers=0, progress=False)
    before = read_records(tmp_path)
    victim = spec.runs()[2].run_id
    with RecordStore(tmp_path) as store:
        store._db.execute("DELETE FROM runs WHERE run_id = ?", (victim,))
        store._db.commit()
    seen = []
    s = run_study(spec, tmp_path, workers=0, progress=False, on_record=lambda r: seen.append(r.run_id))
    assert seen == [victim] and s.n_skipped == 3 and s.n_recorded == 1
    after = read_records(tmp_path)
    for rid, rec in before.items():
        if rid != victim:
            assert after[rid] == rec  # untouched
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert s.n_recorded == 0 and s.n_skipped == 4 and s.executor == "none"


@pytest.mark.parametrize("damage", ["null", "[]", "7", '{"half": ', '{"run_id": 3}', "\udcff", "repeat=x", "seed=1.5"])
def test_damaged_records_are_redone_not_fatal(tmp_path: Path, damage: str, caplog) -> None:
    """A record that is not a record (in the database, or a runs/*.json file of the earlier layout;
    a field of the wrong type, such as a repeat "x", which crashed the report) is skipped with a
    warning and its run flown again; nothing crashes."""
    spec = small_spec()
    run_study(spec, tmp_path, workers=0, progress=False)
    victim = spec.runs()[1].run_id
    if "=" in damage:  # the real record with one field of the wrong type
        field_name, value = damage.split("=")
        d = read_records(tmp_path)[victim].to_dict()
        d[field_name] = json.loads(value) if value[0].isdigit() else value
        damage = json.dumps(d)
    with RecordStore(tmp_path) as store:
        store._db.execute("UPDATE runs SET record = ? WHERE run_id = ?", (damage.encode("utf-8", "surrogateescape")
                                                                          if damage == "\udcff" else damage, victim))
        store._db.commit()
    legacy = tmp_path / LEGACY_RUNS_DIR
    legacy.mkdir()
    (legacy / "0123456789abcdef.json").write_bytes(b"\xff\xfe not utf-8")
    (legacy / "fedcba9876543210.json").write_text("[]")
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert s.n_recorded == 1 and s.n_skipped == 3
    assert "unreadable" in caplog.text
    from quadopt.studies.report import write_study_report

    assert any(p.name == "summary.md" for p in write_study_report(tmp_path))


@pytest.mark.parametrize("content", [b"{not json", b"[1, 2]", b"\xff\xfe\x00", b"null"])
def test_a_damaged_study_file_is_rewritten_and_reported_without(tmp_path: Path, content: bytes, caplog) -> None:
    spec = small_spec()
    run_study(spec, tmp_path, workers=0, progress=False)
    (tmp_path / STUDY_FILE).write_bytes(content)
    from quadopt.studies.report import write_study_report

    assert any(p.name == "summary.md" for p in write_study_report(tmp_path))  # reported from the records
    assert "ignoring it" in caplog.text
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert s.n_skipped == 4 and json.loads((tmp_path / STUDY_FILE).read_text())["n_runs"] == 4


def test_a_world_edited_in_place_is_flown_again(tmp_path: Path) -> None:
    from quadopt.world import load_world

    world = tmp_path / "w.json"
    load_world("maze1").save(world)
    data = json.loads(json.dumps(SMALL))
    data["study"].update(worlds=[str(world)], repeats=1)
    first = run_study(spec_from_mapping(data, source="<test>"), tmp_path / "out", workers=0, progress=False)
    assert first.n_recorded == 2
    same = run_study(spec_from_mapping(data, source="<test>"), tmp_path / "out", workers=0, progress=False)
    assert same.n_skipped == 2 and same.n_recorded == 0
    d = json.loads(world.read_text())
    d["blocks"][0]["extents"][1] += 0.05  # one wall 5 cm thicker
    world.write_text(json.dumps(d))
    edited = run_study(spec_from_mapping(data, source="<test>"), tmp_path / "out", workers=0, progress=False)
    assert edited.n_skipped == 0 and edited.n_recorded == 2


def test_another_spec_in_the_same_folder_warns_and_is_left_out_of_the_report(tmp_path: Path, caplog) -> None:
    run_study(small_spec(), tmp_path, workers=0, progress=False)
    other = small_spec(seed=99)
    run_study(other, tmp_path, workers=0, progress=False)
    assert "held the runs of another spec" in caplog.text
    from quadopt.studies.report import write_study_report

    caplog.clear()
    write_study_report(tmp_path)
    assert "leaving out 4 records" in caplog.text
    assert "left out: 4 records" in (tmp_path / "summary.md").read_text()


def test_a_study_whose_every_run_errors_exits_non_zero(tmp_path: Path) -> None:
    from quadopt.world import load_world

    world = tmp_path / "gone.json"
    load_world("maze1").save(world)
    spec_file = tmp_path / "s.toml"
    spec_file.write_text(f'[study]\nname = "doomed"\nworlds = ["{world}"]\ntrajectories = ["bangbang"]\n')
    spec = load_spec(spec_file)
    world.unlink()  # validated, then gone: every run raises WorldError
    s = run_study(spec, tmp_path / "out", workers=0, progress=False)
    assert s.status_counts == {"error": 1} and "WorldError" in s.error_messages[0][0]


def test_a_sweep_too_large_is_refused_at_once(tmp_path: Path) -> None:
    from quadopt.errors import StudyError

    big = tmp_path / "big.toml"
    values = ", ".join(str(0.1 + 0.001 * j) for j in range(1000))
    big.write_text(f'[study]\nname = "big"\n[sweep]\nmargin = [{values}]\naccel = [{values}]\n'
                   f'settle_time_s = [{values}]\ngoal_tolerance_m = [{values}]\n')
    t0 = time.perf_counter()
    with pytest.raises(StudyError, match="1e\\+12 runs .* exceed the limit of 1,000,000"):
        load_spec(big)
    assert time.perf_counter() - t0 < 5.0  # counted, not built
    cp = subprocess.run([sys.executable, "-m", "quadopt", "study", "run", str(big), "--dry-run"],
                        capture_output=True, text=True, timeout=60)
    assert cp.returncode == 2 and "exceed the limit" in cp.stderr and "Traceback" not in cp.stderr


def test_a_raising_run_becomes_an_error_record(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = runner.fly_batch

    def flaky(configs, **kw):  # a bug in the pipeline for some runs of a batch
        if any(c.margin == 0.2 for c in configs):
            raise RuntimeError("simulated failure inside fly")
        return real(configs, **kw)

    monkeypatch.setattr(runner, "fly_batch", flaky)
    spec = small_spec()
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert s.status_counts == {"error": 2, "success": 2}
    errs = [r for r in read_records(tmp_path).values() if r.status == "error"]
    assert len(errs) == 2
    for r in errs:
        assert r.message == "RuntimeError: simulated failure inside fly"
        assert "Traceback" in r.error and r.params["margin"] == 0.2 and r.metrics == {}
    # error records count as done, unless asked to retry them
    monkeypatch.setattr(runner, "fly_batch", real)
    assert run_study(spec, tmp_path, workers=0, progress=False).n_recorded == 0
    s = run_study(spec, tmp_path, workers=0, progress=False, retry_errors=True)
    assert s.n_recorded == 2 and s.status_counts == {"success": 2}


def test_error_in_a_pool_worker_is_recorded(tmp_path: Path) -> None:
    """A world file that disappears after validation: the worker's fly raises WorldError."""
    from quadopt.world import load_world

    world = tmp_path / "gone.json"
    load_world("maze1").save(world)
    data = json.loads(json.dumps(SMALL))
    data["study"].update(worlds=[str(world)], repeats=1)
    spec = spec_from_mapping(data, source="<test>")
    world.unlink()
    s = run_study(spec, tmp_path / "out", workers=1, progress=False)
    assert s.status_counts == {"error": 2} and s.n_lost == 0
    for r in read_records(tmp_path / "out").values():
        assert r.message.startswith("WorldError:") and "gone.json" in r.message and r.pid != os.getpid()


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "r.json"
    write_json(path, {"a": 1})

    def boom(*a, **k):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(json, "dump", boom)
    with pytest.raises(OSError, match="No space left"):
        write_json(path, {"a": 2})
    assert json.loads(path.read_text()) == {"a": 1}
    assert [p.name for p in tmp_path.iterdir()] == ["r.json"]


def test_run_point_is_picklable_and_returns_a_record() -> None:
    import pickle

    run = small_spec().runs()[0]
    rec = pickle.loads(pickle.dumps(run_point))(pickle.loads(pickle.dumps(run)))
    assert rec.run_id == run.run_id and rec.status == "success"


def die_once_then_run(run):
    """Kill the worker process the first time (a segfault, the OOM killer), then run normally."""
    marker = Path(os.environ["STUDY_TEST_MARKER"])
    if run.repeat == 1 and not marker.exists():
        marker.write_text("died")
        os._exit(1)
    return run_point(run)


def test_a_dead_worker_restarts_the_pool_and_loses_nothing(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("STUDY_TEST_MARKER", str(tmp_path / "marker"))
    spec = small_spec()
    s = run_study(spec, tmp_path / "out", workers=1, progress=False, run_fn=die_once_then_run)
    assert (tmp_path / "marker").exists()
    assert s.n_lost == 0 and s.n_recorded == 4 and s.status_counts == {"success": 4}
    assert sorted(read_records(tmp_path / "out")) == sorted(r.run_id for r in spec.runs())


def always_die_on_repeat_1_of_first_point(run):
    """A poison run: kills its worker process every time it is flown."""
    if run.repeat == 1 and run.params == small_spec().runs()[0].params:
        os._exit(1)
    return run_point(run)


def test_a_run_that_always_kills_its_worker_is_recorded_and_costs_no_other_run(tmp_path: Path) -> None:
    spec = small_spec()
    s = run_study(spec, tmp_path / "out", workers=2, progress=False, run_fn=always_die_on_repeat_1_of_first_point,
                  max_pool_restarts=1)
    recs = read_records(tmp_path / "out")
    assert sorted(recs) == sorted(r.run_id for r in spec.runs())  # every run has exactly one record
    bad = [r for r in recs.values() if r.status == "error"]
    assert len(bad) == 1 and bad[0].repeat == 1 and "worker process died" in bad[0].message
    assert s.n_lost == 0 and s.status_counts == {"success": len(recs) - 1, "error": 1}


def slow_run(run):
    """A run that takes a while in its worker: it is still being flown when the parent is interrupted."""
    time.sleep(0.5)
    return run_point(run)


def test_an_interrupt_records_the_runs_being_flown_and_a_resume_does_the_rest(tmp_path: Path) -> None:
    data = json.loads(json.dumps(SMALL))
    data["study"]["repeats"] = 3
    data["sweep"]["margin"] = [0.2, 0.25, 0.3]
    spec = spec_from_mapping(data, source="<test>")  # 9 runs, one per task: more than the pool takes at once
    out = tmp_path / "out"
    seen: list[str] = []

    def interrupt_after_first(rec) -> None:
        seen.append(rec.run_id)
        if len(seen) == 1:
            raise KeyboardInterrupt  # as Ctrl-C or SIGTERM (quadopt.cli) arrives between two records

    with pytest.raises(KeyboardInterrupt):
        run_study(spec, out, workers=1, progress=False, run_fn=slow_run, on_record=interrupt_after_first)
    before = read_records(out)
    # the first run, and those the pool had taken (the worker flies them whatever the parent does),
    # are kept, each recorded once; those not taken were cancelled
    assert len(before) >= 2 and sorted(seen) == sorted(before), (seen, sorted(before))
    assert len(before) < spec.n_runs
    s = run_study(spec, out, workers=1, progress=False)
    assert s.n_skipped == len(before) and s.n_recorded == spec.n_runs - len(before)
    after = read_records(out)
    assert sorted(after) == sorted(r.run_id for r in spec.runs())
    assert all(after[rid] == rec for rid, rec in before.items())


def very_slow_run(run):
    """A run that keeps its worker busy for seconds."""
    time.sleep(4.0)
    return run_point(run)


def test_a_second_interrupt_stops_the_workers_at_once(tmp_path: Path) -> None:
    """The first interrupt waits for the run the worker has in hand (4 s); a second one, half a
    second later, stops the worker instead: run_study ends within a couple of seconds of it, no
    worker is left, that run is not recorded, and a resume does every other run, once."""
    import multiprocessing
    import threading

    spec = small_spec()
    out = tmp_path / "out"
    seen: list[str] = []
    second: list[float] = []

    def interrupt_twice(rec) -> None:
        seen.append(rec.run_id)
        if len(seen) == 1:
            def again() -> None:
                second.append(time.monotonic())
                os.kill(os.getpid(), signal.SIGINT)  # the second Ctrl-C, while the first one's drain waits
            threading.Timer(0.5, again).start()
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(spec, out, workers=1, progress=False, run_fn=very_slow_run, on_record=interrupt_twice)
    ended = time.monotonic()
    assert second and ended - second[0] < 3.0  # not the 3.5 s left of the run in hand
    assert seen == sorted(read_records(out)) and len(seen) == 1 and not multiprocessing.active_children()
    s = run_study(spec, out, workers=0, progress=False)
    assert s.n_skipped == 1 and s.n_recorded == spec.n_runs - 1
    assert sorted(read_records(out)) == sorted(r.run_id for r in spec.runs())


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def test_sigkill_mid_sweep_then_resume_gives_exactly_one_record_per_run(tmp_path: Path) -> None:
    spec = load_spec("margin_vs_accel")
    n = spec.n_runs
    out = tmp_path / "mva"
    cmd = [sys.executable, "-m", "quadopt", "study", "run", "margin_vs_accel", "--out", str(out), "--workers", "2"]
    out.mkdir()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        count = 0
        while time.monotonic() < deadline and proc.poll() is None:
            count = len(read_records(out)) if (out / RUNS_DB).is_file() else 0
            if count >= n // 3:
                break
            time.sleep(0.01)
        assert proc.poll() is None, f"the sweep ended before it could be killed ({count} records)"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        before = read_records(out)
        assert 0 < len(before) < n, len(before)
        # the orphaned pool workers notice and exit
        t = time.monotonic()
        while _group_alive(proc.pid) and time.monotonic() - t < 15:
            time.sleep(0.1)
        assert not _group_alive(proc.pid), "pool workers outlived the killed sweep"
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
    r = subprocess.run(cmd + ["--json", "--no-progress"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    summary = json.loads(r.stdout)
    assert summary["status"] == "completed" and summary["exit_code"] == 0
    assert summary["n_skipped"] >= len(before) and summary["n_skipped"] + summary["n_recorded"] == n
    after = read_records(out)
    assert sorted(after) == sorted(x.run_id for x in spec.runs())  # one each
    points = set()
    for rid, rec in after.items():
        assert rec.status == "success"
        points.add((json.dumps(rec.params, sort_keys=True), rec.repeat))
        if rid in before:
            assert rec == before[rid]  # finished runs were not run again
    assert len(points) == n


def test_study_cli_errors_and_dry_run(tmp_path: Path) -> None:
    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "quadopt", *args], capture_output=True, text=True, timeout=120)

    r = cli("study", "report", str(tmp_path))
    assert r.returncode == 2 and "no run records" in r.stderr
    r = cli("study", "report", str(tmp_path / "missing"))
    assert r.returncode == 2 and "not a study folder" in r.stderr
    r = cli("study", "run", "margin_vs_accel", "--out", str(tmp_path / "no" / "such" / "dir"), "--dry-run")
    assert r.returncode == 0 and not (tmp_path / "no").exists()  # folders above are made by a run (mkdir -p)
    (tmp_path / "afile").write_text("x")
    r = cli("study", "run", "margin_vs_accel", "--out", str(tmp_path / "afile"))
    assert r.returncode == 2 and "is a file, not a folder" in r.stderr
    r = cli("study", "run", "margin_vs_accel", "--dry-run")
    assert r.returncode == 0 and "72 points x 2 repeats = 144 runs" in r.stdout
    one = tmp_path / "one.toml"
    one.write_text('[study]\nname = "one"\nworlds = ["maze1"]\n')
    r = cli("study", "run", str(one), "--dry-run")
    assert r.returncode == 0 and "1 point x 1 repeat = 1 run;" in r.stdout
    r = cli("study", "run", "margin_vs_accel", "--dry-run", "--out", str(tmp_path / "afile" / "o"))
    assert r.returncode == 2 and "--out" in r.stderr  # the output folder is checked in a dry run too
    r = cli("study", "run", "margin_vs_accel", "--dry-run", "--json")
    d = json.loads(r.stdout)
    assert r.returncode == 0 and (d["status"], d["n_points"], d["repeats"], d["n_runs"]) == ("checked", 72, 2, 144)
    (tmp_path / "locked" / ".lock").mkdir(parents=True)  # the lock file's name taken by a folder
    r = cli("study", "run", str(one), "--out", str(tmp_path / "locked"))
    assert r.returncode == 2 and "cannot open the folder's lock file" in r.stderr and "Traceback" not in r.stderr
    r = cli("study", "run", str(one), "--workers", "0", "--scheduler", "tcp://127.0.0.1:1", "--out", str(tmp_path))
    assert r.returncode == 2 and r.stderr.startswith("quadopt study run: error: workers (--workers 0) and a "
                                                     "scheduler (--scheduler): choose one")
    r = cli("study", "report", str(tmp_path / "missing"))
    assert r.stderr.startswith("quadopt study report: error:")  # the command as typed, subcommand included
    bad = tmp_path / "bad.toml"
    bad.write_text('[study]\nname = "b"\n[sweep]\nmargin = []\n')
    r = cli("study", "run", str(bad), "--out", str(tmp_path / "o"))
    assert r.returncode == 2 and f"{bad}: [sweep] margin: empty list" in r.stderr
    assert not (tmp_path / "o").exists()  # nothing ran
    r = cli("study", "list")
    assert r.returncode == 0 and "margin_vs_accel" in r.stdout


def test_a_second_sweep_in_the_same_folder_is_refused(tmp_path: Path) -> None:
    fcntl = pytest.importorskip("fcntl")
    from quadopt.errors import StudyError

    with open(tmp_path / ".lock", "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        with pytest.raises(StudyError, match="another sweep is running"):
            run_study(small_spec(), tmp_path, workers=0, progress=False)
    assert run_study(small_spec(), tmp_path, workers=0, progress=False).n_recorded == 4


def test_an_output_path_that_is_a_file_is_a_clear_error(tmp_path: Path) -> None:
    from quadopt.errors import StudyError

    (tmp_path / "taken").write_text("not a folder")
    with pytest.raises(StudyError, match="taken: is a file, not a folder"):
        run_study(small_spec(), tmp_path / "taken", workers=0, progress=False)


def test_a_sweep_whose_every_run_fails_exits_4_with_one_summary_line_and_resumes_with_retry(tmp_path) -> None:
    import os
    import subprocess
    import sys

    spec = tmp_path / "s.toml"
    spec.write_text('[study]\nname = "s"\nworlds = ["maze1"]\ntrajectories = ["bangbang"]\n'
                    '[sweep]\naccel = [1.0, 2.0]\n')
    cmd = [sys.executable, "-m", "quadopt", "study", "run", str(spec), "--out", str(tmp_path / "o"), "--workers", "0",
           "--no-progress"]
    env = {**os.environ, "QUADOPT_MEMORY_LIMIT_GB": "0.001"}
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=env)
    assert r.returncode == 4 and r.stderr.count("\n") == 1
    assert r.stderr.startswith("quadopt study run: every one of the 2 runs raised an error")
    assert "1 MB limit" in r.stderr
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=300)  # the limit lifted: nothing new without
    assert r.returncode == 4 and "2 runs recorded earlier with status error were not run again" in r.stderr
    assert "none of the 2 recorded runs of the spec succeeded (2 error)" in r.stderr  # still none: still failed
    r = subprocess.run(cmd + ["--retry-errors"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0 and "2 run now (2 success)" in r.stdout


def test_a_sweep_in_which_no_run_succeeds_exits_4(tmp_path) -> None:
    """Every run planned and recorded, none succeeded (a wall between start and goal): exit 4 and one line."""
    import os
    import subprocess
    import sys

    world = tmp_path / "walled.json"
    world.write_text(json.dumps({"bounds": {"extents": [0, 4, 0, 2, 0, 2]},
                                 "blocks": [{"extents": [1.9, 2.1, 0, 2, 0, 2]}],
                                 "start": [0.5, 1, 1], "goal": [3.5, 1, 1]}))
    spec = tmp_path / "s.toml"
    spec.write_text(f'[study]\nname = "s"\nworlds = ["{world}"]\ntrajectories = ["bangbang"]\n'
                    '[sweep]\naccel = [1.0, 2.0]\n')
    r = subprocess.run([sys.executable, "-m", "quadopt", "study", "run", str(spec), "--out", str(tmp_path / "o"),
                        "--workers", "0", "--no-progress"], capture_output=True, text=True, timeout=300,
                       env=dict(os.environ))
    assert r.returncode == 4, r.stderr
    assert r.stderr.count("\n") == 1 and "none of the 2 recorded runs of the spec succeeded (2 no_path)" in r.stderr
    assert "nan" not in r.stdout and "runs/s" in r.stdout
    r = subprocess.run([sys.executable, "-m", "quadopt", "study", "run", str(spec), "--out", str(tmp_path / "o"),
                        "--workers", "0", "--no-progress", "--json"], capture_output=True, text=True, timeout=300)
    out = json.loads(r.stdout)  # the JSON says it failed, as the exit code does
    assert r.returncode == 4 and out["status"] == "failed" and out["exit_code"] == 4 and out["n_skipped"] == 2


@pytest.mark.parametrize("signame", ["SIGINT", "SIGTERM"])
def test_ctrl_c_says_what_was_kept_and_the_same_command_resumes(tmp_path, signame) -> None:
    import os
    import signal
    import sqlite3
    import subprocess
    import sys
    import time

    spec = tmp_path / "s.toml"
    spec.write_text('[study]\nname = "s"\nworlds = ["maze1"]\ntrajectories = ["bangbang"]\nrepeats = 400\n'
                    '[sweep]\naccel = [1.0, 2.0, 3.0]\n')
    out = tmp_path / "o"
    cmd = [sys.executable, "-m", "quadopt", "study", "run", str(spec), "--out", str(out), "--workers", "0",
           "--no-progress"]
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and p.poll() is None:
        try:
            with sqlite3.connect(out / "runs.sqlite") as db:
                if db.execute("SELECT COUNT(*) FROM runs").fetchone()[0] > 0:
                    break
        except sqlite3.Error:
            pass
        time.sleep(0.2)
    p.send_signal(getattr(signal, signame))
    _, err = p.communicate(timeout=120)
    assert p.returncode == 130, err
    kept = re.search(r"interrupted: (\d+) of the 1200 runs are recorded in .* and kept; the same command resumes",
                     err)
    assert kept and 0 < int(kept.group(1)) < 1200, err
    with sqlite3.connect(out / "runs.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM runs").fetchone()[0] == int(kept.group(1))


def test_losing_the_race_for_a_new_folder_leaves_the_winners_folder(tmp_path: Path, monkeypatch) -> None:
    """Sweep B finds no folder; sweep A creates and locks it before B's lock: B fails, A's folder stays."""
    import fcntl

    import quadopt.outputs as outputs
    from quadopt.errors import StudyError

    out = tmp_path / "race"
    held = []
    real = outputs.check_output_dir

    def a_wins(path, option, create=True, parents=False):
        result = real(path, option, create=create, parents=parents)
        f = open(Path(path) / ".lock", "w")  # noqa: SIM115 - held to the end of the test, as sweep A would
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        (Path(path) / "study.json").write_text("{}")
        held.append(f)
        return result

    monkeypatch.setattr(outputs, "check_output_dir", a_wins)
    with pytest.raises(StudyError, match="another sweep is running"):
        run_study(small_spec(), out, workers=0, progress=False)
    assert (out / "study.json").is_file()
    held[0].close()


def test_a_study_folder_is_created_with_the_folders_above_it(tmp_path: Path, capsys) -> None:
    """`quadopt study run NAME --out runs/NAME` works where runs/ does not exist yet (mkdir -p),
    and a file in the way is refused before any run."""
    from quadopt.cli import main

    out = tmp_path / "runs" / "deeper" / "s"
    s = run_study(small_spec(), out, workers=0, progress=False)
    assert s.n_recorded == s.n_runs == len(list(read_records(out))) == small_spec().n_runs
    (tmp_path / "file").write_text("x")
    assert main(["study", "run", "latency", "--out", str(tmp_path / "file" / "s"), "--dry-run", "--json"]) == 2
    assert "is a file, not a folder" in json.loads(capsys.readouterr().out)["message"]


def test_a_world_file_edited_during_a_sweep_is_not_flown_under_the_old_ids(tmp_path: Path, caplog) -> None:
    """A run's id covers its world's content when the spec was read; a worker finding other content
    flies none of that world's runs (a re-run flies the new content as new runs) and the flights it
    does fly are of the content it checked, not of the file read again."""
    from quadopt.studies.runner import WorldChangedError
    from quadopt.world import load_world

    src = load_world("maze1").to_dict()
    wfile = tmp_path / "mine.json"
    wfile.write_text(json.dumps(src))
    spec = spec_from_mapping({"study": {"name": "edit", "worlds": [str(wfile)], "trajectories": ["bangbang"],
                                        "repeats": 1}, "sweep": {"margin": [0.2, 0.3]}}, source="<test>")
    runs = spec.runs()
    assert all(r.world_digest for r in runs)
    before = run_batch(runs[:1])[0]
    moved = dict(src, goal=[0.6, 3.4, 1.0])
    wfile.write_text(json.dumps(moved))
    with pytest.raises(WorldChangedError, match="changed since the study started"):
        run_batch(runs[:1])
    s = run_study(spec, tmp_path / "out", workers=0, progress=False)
    assert (s.n_recorded, s.n_lost) == (0, 2) and "changed since the study started" in caplog.text
    # the new content is new runs, flown to its own goal
    again = spec_from_mapping({"study": {"name": "edit", "worlds": [str(wfile)], "trajectories": ["bangbang"],
                                         "repeats": 1}, "sweep": {"margin": [0.2, 0.3]}}, source="<test>")
    assert {r.run_id for r in again.runs()}.isdisjoint({r.run_id for r in runs})
    after = run_batch(again.runs()[:1])[0]
    assert after.metrics["pruned_length_m"] < before.metrics["pruned_length_m"] - 1.0


def test_a_world_file_unreadable_at_the_check_is_an_error_never_read_again_unchecked(tmp_path: Path,
                                                                                     monkeypatch) -> None:
    """A writer that truncates, then rewrites: the check sees half a file. The run is recorded as
    that error; the simulator never gets the path to read again (it would read the new content)."""
    from quadopt.world import World, load_world

    wfile = tmp_path / "mine.json"
    wfile.write_text(json.dumps(load_world("maze1").to_dict()))
    spec = spec_from_mapping({"study": {"name": "t", "worlds": [str(wfile)], "trajectories": ["bangbang"],
                                        "repeats": 1}}, source="<test>")
    real = runner.fly_batch

    def only_checked(configs, **kw):
        assert all(isinstance(c.world, World) for c in configs), "a world file read again unchecked"
        return real(configs, **kw)

    monkeypatch.setattr(runner, "fly_batch", only_checked)
    assert run_batch(spec.runs())[0].status == "success"  # checked content is flown
    wfile.write_text('{"bounds": {"ext')  # half written
    rec = run_batch(spec.runs())[0]
    assert rec.status == "error" and rec.message.startswith("WorldError:") and "malformed JSON" in rec.message
    assert rec.config["world"] == str(wfile)


def test_a_report_file_that_cannot_be_written_is_refused_before_any_run(tmp_path: Path, capsys) -> None:
    from quadopt.cli import main
    from quadopt.studies.lab_report import check_lab_report_outputs

    for name in ("summary.md", "runs.csv", "lines_vs_margin.png"):
        out = tmp_path / name.replace(".", "_")
        (out / name).mkdir(parents=True)
        assert main(["study", "run", "margin_vs_accel", "--out", str(out), "--report", "--json"]) == 2
        assert f"{name} is not a regular file" in json.loads(capsys.readouterr().out)["message"]
        assert not (out / RUNS_DB).exists()  # nothing ran
        assert main(["study", "run", "margin_vs_accel", "--out", str(out), "--dry-run"]) == 0  # no report asked
        capsys.readouterr()
    (tmp_path / "lab" / "latency_study" / "summary.md").mkdir(parents=True)
    with pytest.raises(StudyError, match="summary.md is not a regular file"):
        check_lab_report_outputs(tmp_path / "lab")


def test_a_resumed_sweep_whose_every_run_failed_still_fails_and_empty_options_are_refused(tmp_path: Path,
                                                                                          capsys) -> None:
    from quadopt.cli import main

    spec = tmp_path / "allfail.toml"
    spec.write_text('[study]\nname = "allfail"\nworlds = ["maze1"]\ntrajectories = ["bangbang"]\n'
                    '[plant]\nmass_scale = 3.0\n')  # three times the mass: no flight gets off the ground
    out = str(tmp_path / "o")
    assert main(["study", "run", str(spec), "--out", out, "--workers", "0", "--no-progress"]) == 4
    assert main(["study", "run", str(spec), "--out", out, "--workers", "0", "--no-progress"]) == 4  # resumed
    assert "none of the 1 recorded runs of the spec succeeded" in capsys.readouterr().err
    for argv in (["study", "run", str(spec), "--out", ""], ["study", "run", str(spec), "--scheduler", " "],
                 ["report", "--out", ""]):
        assert main([*argv, "--json"] if argv[0] == "study" else argv) == 2, argv
        assert "empty" in capsys.readouterr().err


def test_a_legacy_record_that_is_a_device_is_skipped_not_read(tmp_path: Path) -> None:
    from quadopt.studies.records import read_statuses

    (tmp_path / LEGACY_RUNS_DIR).mkdir()
    (tmp_path / LEGACY_RUNS_DIR / "zero.json").symlink_to("/dev/zero")  # endless: would fill the memory
    assert read_statuses(tmp_path) == {} and read_records(tmp_path) == {}


def test_more_workers_than_the_memory_limit_holds_are_refused_and_the_default_is_cut(tmp_path: Path,
                                                                                      monkeypatch) -> None:
    from quadopt.errors import ResourceLimitError

    with pytest.raises(ResourceLimitError, match="100 worker processes"):
        run_study(small_spec(), tmp_path / "o", workers=100, progress=False)
    assert not (tmp_path / "o").exists()  # the folder it made is gone again
    assert runner.WORKER_BYTES * 100 > 2e9  # above the default limit
    started = []
    monkeypatch.setattr(runner, "_process_pool", lambda n, *a: started.append(n) or runner._Backend(
        runner.InlineExecutor(), "inline", n, True, lambda: None))
    monkeypatch.setattr(runner, "_cpu_count", lambda: 64)  # the default on a big machine: what the limit holds
    run_study(small_spec(), tmp_path / "p", progress=False)
    assert started == [int(2e9 // runner.WORKER_BYTES)]
    s = run_study(small_spec(), tmp_path / "p", workers=100, progress=False)  # nothing left to run: no pool
    assert s.n_skipped == s.n_runs and started == [int(2e9 // runner.WORKER_BYTES)]


def test_a_plant_key_replacing_a_named_plants_value_is_said_in_the_summary(tmp_path: Path) -> None:
    from quadopt.studies.report import write_study_report

    spec = spec_from_mapping({"study": {"name": "np", "worlds": ["maze1"], "trajectories": ["bangbang"],
                                        "repeats": 1}, "sweep": {"plant": ["nominal", "hardware-like"]},
                              "plant": {"mocap_latency_s": 0.0}}, source="<test>")
    run_study(spec, tmp_path, workers=0, progress=False)
    write_study_report(tmp_path)
    from quadopt.studies.hardware import PLANT_PRESETS

    md = (tmp_path / "summary.md").read_text()
    was = PLANT_PRESETS["hardware-like"]["mocap_latency_s"]
    assert f"- note: [plant] mocap_latency_s = 0.0 replaces hardware-like's mocap_latency_s = {was:g} in its runs, " \
           "which are still labelled hardware-like" in md
