"""The same runner on a Dask LocalCluster (two worker processes on loopback): same metrics as the process pool."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from quadopt.studies.records import TIMING_METRICS, read_records
from quadopt.studies.runner import run_study
from quadopt.studies.spec import spec_from_mapping

distributed = pytest.importorskip("distributed")

SPEC = {"study": {"name": "dask_small", "worlds": ["maze1", "maze2"], "planners": ["astar"],
                  "trajectories": ["bangbang", "minsnap"], "repeats": 2, "seed": 11},
        "sweep": {"accel": [1.5, 3.0]},
        "plant": {"mocap_noise_m": 0.0005}}


@pytest.fixture(scope="module")
def cluster():
    c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                                 dashboard_address=":0")  # any free port: never clash with 8787
    try:
        yield c
    finally:
        c.close()


def _metrics(out: Path) -> dict[str, dict]:
    return {rid: {k: v for k, v in r.metrics.items() if k not in TIMING_METRICS}
            for rid, r in read_records(out).items()}


def test_dask_cluster_gives_the_process_pool_metrics(tmp_path: Path, cluster) -> None:
    spec = spec_from_mapping(SPEC, source="<test>")
    d = run_study(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False)
    assert d.n_recorded == spec.n_runs == 16 and d.status_counts == {"success": 16}
    assert d.executor.startswith("dask tcp://127.0.0.1") and d.workers == 2
    p = run_study(spec, tmp_path / "pool", workers=2, progress=False)
    assert p.n_recorded == 16
    dm, pm = _metrics(tmp_path / "dask"), _metrics(tmp_path / "pool")
    assert dm.keys() == pm.keys() and dm == pm
    pids = {r.pid for r in read_records(tmp_path / "dask").values()}
    with distributed.Client(cluster) as client:
        worker_pids = set(client.run(os.getpid).values())
    assert pids and pids <= worker_pids and os.getpid() not in pids  # flown by the cluster's workers
    # resuming on the cluster skips everything
    assert run_study(spec, tmp_path / "dask", scheduler=cluster.scheduler_address, progress=False).n_skipped == 16


def test_cli_scheduler_option(tmp_path: Path, cluster) -> None:
    spec_file = tmp_path / "s.toml"
    spec_file.write_text('[study]\nname = "cli_dask"\nworlds = ["maze1"]\ntrajectories = ["bangbang"]\n'
                         'repeats = 2\n[sweep]\nmargin = [0.2, 0.3]\n')
    r = subprocess.run([sys.executable, "-m", "quadopt", "study", "run", str(spec_file), "--out", str(tmp_path / "o"),
                        "--scheduler", cluster.scheduler_address, "--json", "--no-progress"],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    s = json.loads(r.stdout)
    assert s["n_recorded"] == 4 and s["executor"].startswith("dask")


def test_unreachable_scheduler_is_a_clear_error(tmp_path: Path) -> None:
    from quadopt.errors import StudyError

    spec = spec_from_mapping({"study": {"name": "x"}}, source="<test>")
    with pytest.raises(StudyError, match="cannot connect to the Dask scheduler at tcp://127.0.0.1:9"):
        run_study(spec, tmp_path, scheduler="tcp://127.0.0.1:9", progress=False, connect_timeout_s=1.0)
    with pytest.raises(StudyError, match="at foo: missing port"):
        run_study(spec, tmp_path, scheduler="foo", progress=False, connect_timeout_s=1.0)
    # a folder the failed call made is not left behind; one that was there stays
    with pytest.raises(StudyError, match="cannot connect"):
        run_study(spec, tmp_path / "new", scheduler="tcp://127.0.0.1:9", progress=False, connect_timeout_s=1.0)
    assert not (tmp_path / "new").exists() and tmp_path.is_dir()
