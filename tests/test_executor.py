"""The executor layer on a real Dask engine: a `dask scheduler` and two `dask worker`
processes on the loopback address, and a LocalCluster. Results must be those of the
threads bit for bit; a worker killed mid-sweep must only cost time; an unreachable or
empty scheduler is one line and exit 2."""

import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from cluster import Cluster
from processes import interruptible
from sweeps import SMALL_PHASE, small_phase

from granflow.cli import main

# every test here starts a real Dask cluster; the runs are tested for what they compute (the
# threads' result bit for bit) and how they fail, not for their figures (conftest.lean_stages)
pytestmark = [pytest.mark.slow, pytest.mark.usefixtures("lean_stages")]

# every run here computes its points: a result read from the cache would not test the
# executor (tests/test_cache.py tests the cache on a cluster)
NO_CACHE = ["--set", "run.cache=off"]

SMALL = SMALL_PHASE  # with run.cache=off
# a fit table of 5 mu_rel x 2 replicas of small runs
TABLE = ["--set", "model.cell_size=4", "--set", "fit.mu_rel_points=5", "--set",
         "fit.replicas=2", "--set", "fit.slips=400", "--set", "model.transient=50", "-q", *NO_CACHE]
POINT_KEYS = ("omega_norm", "omega_norm_err", "slips", "zones", "zone_weight", "zone_fraction")


def invoke(*args):
    return CliRunner().invoke(main, [*map(str, args)])


def same_phase(a, b):
    with h5py.File(a / "phase.h5") as fa, h5py.File(b / "phase.h5") as fb:
        for key in POINT_KEYS:
            assert np.array_equal(fa[key][()], fb[key][()], equal_nan=True), key


@pytest.fixture(scope="module")
def _module_cluster(tmp_path_factory):
    made = []
    yield made
    for c in made:
        c.stop()


@pytest.fixture
def cluster(_module_cluster, tmp_path_factory):
    """The module's scheduler and two workers, started by the first test that asks: a
    worker a test killed is replaced, a cluster whose scheduler a test killed started anew
    (idle, a cluster still costs ~0.02 of a core: it lives for this module only)."""
    if _module_cluster and _module_cluster[-1].scheduler.poll() is not None:
        _module_cluster.pop().stop()
    if not _module_cluster:
        _module_cluster.append(Cluster(tmp_path_factory.mktemp("cluster"), workers=2))
    _module_cluster[-1].mend()
    return _module_cluster[-1]


@pytest.fixture(scope="module")
def on_threads(built_once):
    return small_phase(built_once)


@pytest.fixture(scope="module")
def profile_csv(tmp_path_factory, on_threads):
    with h5py.File(on_threads / "phase.h5") as f:
        r, w, e = f["r"][()], f["omega_norm"][1, 2], f["omega_norm_err"][1, 2]
    path = tmp_path_factory.mktemp("profile") / "p.csv"
    pd.DataFrame({"r_mm": r, "omega": 0.15 * w, "omega_err": 0.15 * e}).to_csv(path,
                                                                             index=False)
    return path


def test_phase_diagram_on_a_dask_cluster_is_the_threads_result(cluster, on_threads, tmp_path):
    result = invoke("phase-diagram", "-o", tmp_path, *SMALL, "--set",
                    f"run.scheduler={cluster.address!r}".replace("'", '"'))
    assert result.exit_code == 0, result.output
    same_phase(on_threads, tmp_path)
    with h5py.File(tmp_path / "phase.h5") as f:
        prov = f["provenance"].attrs
        assert prov["executor"] == "dask" and prov["scheduler_address"] == cluster.address
        assert prov["threads"] == 2


def test_fit_table_on_a_dask_cluster_is_the_threads_table(cluster, profile_csv, tmp_path):
    outs = {}
    for name, extra in (("threads", []), ("dask", ["--set", f'run.scheduler="{cluster.address}"'])):
        outs[name] = tmp_path / name
        result = invoke("fit", profile_csv, "-o", outs[name], *TABLE, *extra)
        assert result.exit_code == 0, result.output
    with h5py.File(outs["threads"] / "fit.h5") as a, h5py.File(outs["dask"] / "fit.h5") as b:
        table = "profiles/000/mu_rel/table/omega_norm"
        # 5 values to start, refined where the profile moves (the refinement runs on the
        # cluster too)
        mus = a["profiles/000/mu_rel/table/mu_rel"][()]
        assert mus.size > 5
        assert a[table].shape == (2, mus.size, b["profiles/000/mu_rel/table/r"].shape[0])
        assert np.array_equal(mus, b["profiles/000/mu_rel/table/mu_rel"][()])
        assert np.array_equal(a[table][()], b[table][()])
        assert a["mu_rel"].attrs["value"] == b["mu_rel"].attrs["value"]


def test_simulate_on_a_local_cluster_is_the_threads_result(tmp_path):
    sweep = ["--set", "model.cell_size=4", "--set", "sweep.mu_rel=[0.6, 1.0]", "--set",
             "sweep.fill_height=[30, 70]", "--set", "model.slips=1000", "-q", *NO_CACHE]
    for name, extra in (("threads", []), ("local", ["--set", 'run.scheduler="local"'])):
        result = invoke("simulate", "-o", tmp_path / name, *sweep, *extra)
        assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "threads/simulate.h5") as a, \
            h5py.File(tmp_path / "local/simulate.h5") as b:
        for key in ("omega_norm", "omega_norm_err", "end_fraction", "dissipation"):
            assert np.array_equal(a[key][()], b[key][()]), key
        assert b["provenance"].attrs["executor"] == "local"


def _phase_process(out, scheduler):
    cmd = [sys.executable, "-m", "granflow.cli", "phase-diagram", "-o", str(out), *SMALL,
           "--set", f'run.scheduler="{scheduler}"']
    return interruptible(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)


def _points(out) -> int:
    return len(list((out / "phase_points").glob("mu*.npz")))


def _wait_for_points(proc, out, n):
    deadline = time.monotonic() + 120
    while _points(out) < n:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline
        time.sleep(0.05)


def test_a_worker_killed_mid_sweep_has_its_points_rerun_elsewhere(cluster, on_threads,
                                                                  tmp_path):
    with cluster.gate(tmp_path / "gate") as gate:
        proc = _phase_process(tmp_path / "dask", cluster.address)
        # a point in flight on each worker (one thread each), none finished
        held = gate.wait_held(2, proc)
        assert _points(tmp_path / "dask") == 0
        cluster.kill_worker(held[0][1])
        gate.open()
        _, err = proc.communicate(timeout=300)
    assert proc.returncode == 0, err
    assert _points(tmp_path / "dask") == 9
    same_phase(on_threads, tmp_path / "dask")


def test_ctrl_c_stops_the_cluster_tasks_and_keeps_the_finished_points(cluster, tmp_path):
    out = tmp_path / "dask"
    with cluster.gate(tmp_path / "gate", let_through=1) as gate:
        proc = _phase_process(out, cluster.address)
        _wait_for_points(proc, out, 1)
        held = gate.wait_held(2, proc)  # the next point on each worker, in flight
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 130, err
        assert "Traceback" not in err and "continues" in err
        gate.open()
        # the stop flag reaches the running tasks at their next progress report
        deadline = time.monotonic() + 30
        while gate.cancelled() != {number for number, _ in held}:
            assert time.monotonic() < deadline, (gate.cancelled(), held)
            time.sleep(0.05)
    with cluster.client() as client:
        deadline = time.monotonic() + 30
        while any(client.processing().values()):  # and the scheduler drops the rest
            assert time.monotonic() < deadline, client.processing()
            time.sleep(0.1)
    assert _points(out) == 1


@pytest.mark.parametrize(("scheduler", "message"), [
    ("tcp://127.0.0.1:9", "cannot reach the Dask scheduler at tcp://127.0.0.1:9"),
    ("no-port-given", "run.scheduler must be"),
])
def test_an_unreachable_or_malformed_scheduler_is_one_line_and_exit_2(tmp_path, scheduler,
                                                                     message):
    result = invoke("phase-diagram", "-o", tmp_path, *SMALL, "--set",
                    f'run.scheduler="{scheduler}"', "--set", "run.connect_timeout=2")
    assert result.exit_code == 2, result.output
    assert message in result.output and "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (tmp_path / "phase_points").exists()


def test_a_scheduler_without_workers_is_refused(tmp_path):
    empty = Cluster(tmp_path / "c", workers=0)
    try:
        result = invoke("simulate", "-o", tmp_path / "out", "-q", "--set",
                        "model.cell_size=4", "--set", f'run.scheduler="{empty.address}"',
                        "--set", "run.connect_timeout=2")
    finally:
        empty.stop()
    assert result.exit_code == 2, result.output
    assert "has no workers" in result.output
    assert not (tmp_path / "out" / "simulate.h5").exists()


def test_a_scheduler_lost_mid_sweep_is_one_line_exit_1_and_the_points_are_kept(cluster,
                                                                               tmp_path):
    with cluster.gate(tmp_path / "gate", let_through=1) as gate:
        proc = _phase_process(tmp_path / "dask", cluster.address)
        _wait_for_points(proc, tmp_path / "dask", 1)
        gate.wait_held(2, proc)  # the run still going when its scheduler goes
        cluster.scheduler.send_signal(signal.SIGKILL)
        cluster.scheduler.wait(timeout=30)
        _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1, err
    assert "Traceback" not in err and " - ERROR - " not in err
    assert err.strip().splitlines()[-1].startswith(
        f"granflow: error: lost the Dask scheduler at {cluster.address} mid-run "
        "(run.scheduler); the finished points are kept in")
    assert _points(tmp_path / "dask") == 1
