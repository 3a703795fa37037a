"""``sitegen build --scheduler``: the analysis on a Dask cluster (DESIGN: serially, in local
processes, or on a Dask cluster), here a real ``distributed`` cluster of worker processes on
127.0.0.1. Only the analysis runs there; the store is written by the building process."""

from __future__ import annotations

import socket

import pandas as pd
import pytest
from distributed import LocalCluster

from sitegen import build as build_mod
from sitegen.catalog import load_catalog
from sitegen.config import load_config
from sitegen.errors import SitegenError
from sitegen.store import Store
from test_build import BALL, _build, _project


@pytest.fixture(scope="module")
def cluster():
    """Two single-threaded worker processes (spawned: they import sitegen afresh, as a remote
    worker would), listening on the loopback interface only."""
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0") as c:
        yield c


def _tasks_run(cluster) -> int:
    """How many of sitegen's analysis tasks a worker of the cluster computed (the scheduler's
    transitions from processing to memory): the evidence that a crop went to the cluster rather
    than being analysed in the test process."""
    return sum(1 for t in cluster.scheduler.transition_log
               if str(t[0]).startswith("sitegen-analyse-") and t[1:3] == ("processing", "memory"))


def _rows(n):
    return [f"crop{i},ph-1,Liver,{'Chemical' if i % 2 else 'Rapid HPF'},,a,"
            f"{BALL.format(r=80 + 16 * i)}\n" for i in range(1, n + 1)]


def test_dask_build_matches_the_serial_one(tmp_path, cluster, capsys):
    rows = _rows(3)
    (tmp_path / "serial").mkdir()
    (tmp_path / "dask").mkdir()
    serial = _project(tmp_path / "serial", rows)
    on_dask = _project(tmp_path / "dask", rows)
    assert _build(serial) == 0
    capsys.readouterr()
    before = _tasks_run(cluster)
    assert _build(on_dask, "--scheduler", cluster.scheduler_address) == 0
    err = capsys.readouterr().err
    assert f"analysis on the Dask cluster at {cluster.scheduler_address} (2 worker(s))" in err
    assert _tasks_run(cluster) == before + 3   # one task per crop, on the cluster
    a = Store(tmp_path / "serial" / "results")
    b = Store(tmp_path / "dask" / "results")
    pd.testing.assert_frame_equal(
        a.read_per_crop().sort_values("crop").reset_index(drop=True),
        b.read_per_crop().sort_values("crop").reset_index(drop=True))
    assert b.list_crops() == ["crop1", "crop2", "crop3"]
    # A second run finds everything fresh and sends nothing to the cluster.
    capsys.readouterr()
    assert _build(on_dask, "--scheduler", cluster.scheduler_address) == 0
    err = capsys.readouterr().err
    assert "analysis: 0 stale crop(s), 3 fresh" in err
    assert "analysis on the Dask cluster" not in err
    assert _tasks_run(cluster) == before + 3


def test_a_crop_that_fails_on_the_cluster_fails_alone(tmp_path, cluster, capsys):
    rows = _rows(2) + [f"crop9,ph-1,Liver,Chemical,,a,{tmp_path}/no/such/crop9\n"]
    cfg = _project(tmp_path, rows)
    before = _tasks_run(cluster)
    assert _build(cfg, "--scheduler", cluster.scheduler_address) == 1
    assert _tasks_run(cluster) == before + 3   # the failing crop failed there too
    err = capsys.readouterr().err
    assert "crop9: FAILED:" in err and "crop9" in err.split("FAILED:")[1].splitlines()[0]
    assert "1 of 3 crops failed: crop9" in err
    assert sorted(Store(tmp_path / "results").read_per_crop()["crop"]) == ["crop1", "crop2"]


def test_an_unreachable_scheduler_is_one_clear_error(tmp_path):
    with socket.socket() as s:  # a loopback port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = _project(tmp_path, _rows(1))
    config = load_config(cfg)
    catalog = load_catalog(config.path("catalog"))
    address = f"tcp://127.0.0.1:{port}"
    # The refused connection is told as such, at once: not after the Client's 30 s of retries.
    with pytest.raises(SitegenError, match=f"cannot reach the Dask scheduler at {address}: "
                                           r"nothing listens there \(connection refused\)"):
        build_mod.analyse_stale(config, catalog, list(catalog), Store(tmp_path / "results"),
                                scheduler=address, connect_timeout_s=30)
    assert not (tmp_path / "results" / "membrane_topology_per_crop.csv").exists()


@pytest.mark.parametrize("address", ["nonsense", "tcp://10.0.0.5", "10.0.0.5:port"])
def test_an_address_that_names_no_scheduler_is_refused_before_anything_runs(tmp_path, capsys,
                                                                           address):
    """An address without a port (or with a port that is not a number) is refused at once, in
    one line that says how to write one: distributed's Client, given it, failed half-way
    through its start, and its clean-up then waited 60 s and printed a traceback at exit."""
    cfg = _project(tmp_path, _rows(1))
    assert _build(cfg, "--scheduler", address) == 2
    err = capsys.readouterr().err
    assert f"--scheduler {address!r} is not a Dask scheduler's address" in err, err
    assert "write it as tcp://HOST:PORT" in err and "Traceback" not in err
    assert not (tmp_path / "results" / "membrane_topology_per_crop.csv").exists()


def test_workers_and_scheduler_together_are_refused(tmp_path, capsys):
    cfg = _project(tmp_path, _rows(1))
    assert _build(cfg, "--workers", "2", "--scheduler", "tcp://127.0.0.1:1") == 2
    assert "choose either --workers (local processes) or --scheduler" in capsys.readouterr().err


def test_ctrl_c_during_a_dask_build_stops_it_at_once_and_releases_its_tasks(tmp_path, monkeypatch,
                                                                          capsys):
    """A Ctrl-C while a crop runs on the cluster ends the build at once (exit 130, one line),
    keeps the crop that had finished, records nothing of the one cut short, and leaves no task of
    this build on the scheduler: closing the client releases them, so a cluster shared with
    others is not left computing a result nobody will collect. The cluster is the test's own,
    since its worker goes on sleeping in the cut-short task until the cluster is closed."""
    import os
    import signal
    import threading
    import time

    real = build_mod._analyze_job

    def job(args, real=real):
        # crop2 takes far longer than the test waits (a worker thread cannot be interrupted);
        # crop1 is analysed as usual. Defined here so that it travels to the worker by value.
        import time as _time
        if args[2].crop == "crop2":
            _time.sleep(90)
        return real(args)

    monkeypatch.setattr(build_mod, "_analyze_job", job)
    cfg = _project(tmp_path, _rows(2))
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
                      dashboard_address=":0") as own:
        scheduler = own.scheduler

        def ours(crop: str) -> list:
            return [t for key, t in list(scheduler.tasks.items())
                    if str(key).startswith(f"sitegen-analyse-{crop}-")]

        fired = threading.Event()

        def interrupt_when_crop1_is_in_and_crop2_runs():
            deadline = time.monotonic() + 120
            while time.monotonic() < deadline:
                # crop1's task is released once its result was handled (stored); crop2's runs.
                stored = Store(tmp_path / "results").list_crops()
                if (any(t.state == "processing" for t in ours("crop2"))
                        and not ours("crop1") and "crop1" in stored):
                    time.sleep(0.5)
                    fired.set()
                    os.kill(os.getpid(), signal.SIGINT)
                    return
                time.sleep(0.05)

        watcher = threading.Thread(target=interrupt_when_crop1_is_in_and_crop2_runs, daemon=True)
        watcher.start()
        start = time.monotonic()
        code = _build(cfg, "--scheduler", own.scheduler_address)
        elapsed = time.monotonic() - start
        watcher.join(timeout=5)
        assert fired.is_set(), "crop2 never ran on the cluster while crop1 was stored"
        assert code == 130
        err = capsys.readouterr().err
        assert "interrupted; what was finished is kept" in err
        assert "Traceback" not in err
        assert elapsed < 60   # crop2 alone would have taken 90 s
        deadline = time.monotonic() + 10
        while ours("crop2") and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not ours("crop2"), [t.state for t in ours("crop2")]
    store = Store(tmp_path / "results")
    assert store.list_crops() == ["crop1"]
    assert list(store.read_per_crop()["crop"]) == ["crop1"]
