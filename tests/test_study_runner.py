"""The sweep runner: complete, atomic records; errors recorded; resume; determinism; SIGKILL mid-sweep."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

import quadopt.studies.runner as runner
from quadopt.pipeline import FlyConfig, fly
from quadopt.studies.records import RUNS_DIR, TIMING_METRICS, read_records, write_json_atomic
from quadopt.studies.runner import run_point, run_study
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
    files = sorted((tmp_path / RUNS_DIR).iterdir())
    assert [f.stem for f in files] == sorted(r.run_id for r in spec.runs())  # no temp files left
    summary_keys = set(fly(FlyConfig(world="maze1", trajectory="bangbang")).summary())
    for f in files:
        d = json.loads(f.read_text())
        for k in ("run_id", "study", "repeat", "seed", "params", "config", "status", "message", "error", "metrics",
                  "wall_time_s", "host", "pid", "started_at", "finished_at", "quadopt_version"):
            assert k in d, k
        assert d["study"] == "small" and d["status"] == "success" and d["error"] is None
        assert d["params"]["plant.mocap_noise_m"] == 0.0005 and d["config"]["seed"] == d["seed"]
        assert summary_keys <= set(d["metrics"]), summary_keys - set(d["metrics"])
        assert d["metrics"]["max_horizontal_error_m"] > 0 and d["wall_time_s"] > 0
        assert d["quadopt_version"] not in ("", "unknown")
    study = json.loads((tmp_path / "study.json").read_text())
    assert study["n_runs"] == 4 and sorted(study["run_ids"]) == [f.stem for f in files]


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
    files = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in (tmp_path / RUNS_DIR).iterdir()}
    victim = spec.runs()[2].run_id
    (tmp_path / RUNS_DIR / f"{victim}.json").unlink()
    (tmp_path / RUNS_DIR / f".{victim}.json.abc.tmp").write_text('{"half": ')  # a killed writer's leftover
    seen = []
    s = run_study(spec, tmp_path, workers=0, progress=False, on_record=lambda r: seen.append(r.run_id))
    assert seen == [victim] and s.n_skipped == 3 and s.n_recorded == 1
    after = {f.name: (f.stat().st_mtime_ns, f.read_bytes()) for f in (tmp_path / RUNS_DIR).iterdir()}
    assert set(after) == set(files)  # the temp file is cleaned up
    for name, v in files.items():
        if not name.startswith(victim):
            assert after[name] == v  # untouched
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert s.n_recorded == 0 and s.n_skipped == 4 and s.executor == "none"


def test_a_raising_run_becomes_an_error_record(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    real = runner.fly

    def flaky(config):
        if config.margin == 0.2:
            raise RuntimeError("simulated failure inside fly")
        return real(config)

    monkeypatch.setattr(runner, "fly", flaky)
    spec = small_spec()
    s = run_study(spec, tmp_path, workers=0, progress=False)
    assert s.status_counts == {"error": 2, "success": 2}
    errs = [r for r in read_records(tmp_path).values() if r.status == "error"]
    assert len(errs) == 2
    for r in errs:
        assert r.message == "RuntimeError: simulated failure inside fly"
        assert "Traceback" in r.error and r.params["margin"] == 0.2 and r.metrics == {}
    # error records count as done, unless asked to retry them
    monkeypatch.setattr(runner, "fly", real)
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
    write_json_atomic(path, {"a": 1})

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(json, "dump", boom)
    with pytest.raises(OSError):
        write_json_atomic(path, {"a": 2})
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
    runs_dir = out / RUNS_DIR
    cmd = [sys.executable, "-m", "quadopt", "study", "run", "margin_vs_accel", "--out", str(out), "--workers", "2"]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    try:
        deadline = time.monotonic() + 120
        count = 0
        while time.monotonic() < deadline and proc.poll() is None:
            count = len([p for p in runs_dir.glob("*.json")]) if runs_dir.is_dir() else 0
            if count >= n // 3:
                break
            time.sleep(0.005)
        assert proc.poll() is None, f"the sweep ended before it could be killed ({count} records)"
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        before = {p.name: p.read_bytes() for p in runs_dir.glob("*.json")}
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
    assert summary["n_skipped"] >= len(before) and summary["n_skipped"] + summary["n_recorded"] == n
    files = sorted(runs_dir.iterdir())
    assert [f.stem for f in files] == sorted(x.run_id for x in spec.runs())  # one each, no temp files
    points = set()
    for f in files:
        d = json.loads(f.read_text())  # none corrupt
        assert d["run_id"] == f.stem and d["status"] == "success"
        points.add((json.dumps(d["params"], sort_keys=True), d["repeat"]))
        if f.name in before:
            assert f.read_bytes() == before[f.name]  # finished runs were not run again
    assert len(points) == n


def test_study_cli_errors_and_dry_run(tmp_path: Path) -> None:
    def cli(*args: str) -> subprocess.CompletedProcess:
        return subprocess.run([sys.executable, "-m", "quadopt", *args], capture_output=True, text=True, timeout=120)

    r = cli("study", "report", str(tmp_path))
    assert r.returncode == 2 and "no run records" in r.stderr
    r = cli("study", "run", "margin_vs_accel", "--dry-run")
    assert r.returncode == 0 and "144 runs" in r.stdout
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
    with pytest.raises(StudyError, match="taken: cannot create the output folder"):
        run_study(small_spec(), tmp_path / "taken", workers=0, progress=False)
