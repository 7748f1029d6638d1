"""`granflow phase-diagram`: contract outputs, one zone detection with `granflow fit`,
resuming an interrupted sweep, refusing a foreign one, and bad grids."""

import json
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner
from figures import undrawn
from processes import interruptible
from sweeps import SMALL_PHASE, small_phase

from granflow import store
from granflow.cli import main
from granflow.store import locked

SMALL = SMALL_PHASE


# the runs here are tested for what they compute, resume and refuse, mostly the small grid
# again: its figures and zones are test_writes_the_contract's (conftest.lean_stages)
pytestmark = pytest.mark.usefixtures("lean_stages")


def phase(*args):
    return CliRunner().invoke(main, ["phase-diagram", *map(str, args)])


@pytest.fixture(scope="module")
def small(built_once):
    return small_phase(built_once)


def test_writes_the_contract(small):
    with h5py.File(small / "phase.h5") as f:
        assert f["mu_rel"][()].tolist() == [0.5, 0.8, 1.1]
        assert f["fill_height"][()].tolist() == [20, 40, 60]
        assert f["zones"].shape == (3, 3, 3) and f["zones"].dtype == bool
        assert f["zones"].attrs["order"] == "inner,outer,bulk"
        assert f["zone_weight"].shape == (3, 3, 3)
        v = f["variational"]
        assert v["R_c"].shape == (3,) and v["mu_rel_star"].shape == (3,)
        assert v.attrs["H_star"] == pytest.approx(79.9, abs=0.1)
        assert np.all(f["omega_norm_err"][()] <= 0.04 + 1e-12)
        # zones from the routes of the bands, Eq. 3's reading beside, and where they differ
        assert f["zones"].attrs["method"] == "routes"
        assert np.array_equal(f["zones"][()], f["zone_fraction"][()] >= 0.03)
        assert np.array_equal(f["zone_weight"][()], f["zone_fraction"][()])
        assert f["zones_eq3"].attrs["method"] == "eq3" and f["zones_eq3"].dtype == bool
        assert np.array_equal(f["zones_disagree"][()], f["zones"][()] != f["zones_eq3"][()])
        assert f.attrs["disagreement_share"] == pytest.approx(
            f["zones_disagree"][()].any(axis=-1).mean())
        nx = f["zone_map"]
        assert len(nx.attrs["axes"]) == f[nx.attrs["signal"]].ndim
        missing = []
        f.visititems(lambda name, obj: missing.append(name)
                     if isinstance(obj, h5py.Dataset) and "units" not in obj.attrs else None)
        assert missing == []
    for png in ("phase.png", "dissipation.png", "zones_eq3_vs_routes.png"):
        assert (small / png).stat().st_size > 0


def test_a_lean_rerun_writes_the_small_sweeps_phase_h5(small, tmp_path):
    """The rerun of the stored small grid, with the continuum minima and zone readings
    this process computed before (lean_stages), writes the diagram the small sweep's own
    run wrote: every dataset and attribute but the provenance and the run's time."""
    out = tmp_path / "copy"
    shutil.copytree(small / "phase_points", out / "phase_points")
    assert phase("-o", out, *SMALL).exit_code == 0
    assert phase("-o", out, *SMALL).exit_code == 0  # once more, every reading from memory

    def contents(path):
        found = {}

        def visit(name, obj):
            if not name.startswith("provenance"):
                if isinstance(obj, h5py.Dataset):
                    found[name] = obj[()]
                found.update({f"{name}@{k}": v for k, v in obj.attrs.items()})

        with h5py.File(path) as f:
            f.visititems(visit)
            found.update({f"@{k}": v for k, v in f.attrs.items() if k != "seconds"})
        return found

    a, b = contents(small / "phase.h5"), contents(out / "phase.h5")
    assert a.keys() == b.keys()
    assert {"variational/R_c", "zones_eq3", "@disagreement_share"} <= a.keys()
    for name in a:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert np.array_equal(x, y, equal_nan=x.dtype.kind == "f"), name


def test_eq3_zones_of_points_are_what_granflow_fit_finds_in_the_same_profile(small, tmp_path):
    with h5py.File(small / "phase.h5") as f:
        r = f["r"][()]
        zones = f["zones_eq3"][()]
        omega, err = f["omega_norm"][()], f["omega_norm_err"][()]
    drive = 0.15
    for a, b in [(0, 0), (1, 1), (2, 2), (0, 2)]:
        csv = tmp_path / f"p{a}{b}.csv"
        pd.DataFrame({"r_mm": r, "omega": drive * omega[a, b], "omega_err": drive * err[a, b]}
                     ).to_csv(csv, index=False)
        result = CliRunner().invoke(main, ["fit", str(csv), "-o", str(tmp_path / f"{a}{b}"),
                                           "--set", "fit.mu_rel=false", "-q"])
        assert result.exit_code == 0, result.output
        with h5py.File(tmp_path / f"{a}{b}" / "fit.h5") as f:
            fitted = f["eq3"].attrs["zones"].split(",")
        expected = [z for z, on in zip(("inner", "outer", "bulk"), zones[a, b], strict=True)
                    if on]
        assert fitted == expected


def test_same_result_for_one_and_two_threads(small, tmp_path):
    result = phase("-o", tmp_path, *SMALL, "--set", "run.threads=1")
    assert result.exit_code == 0, result.output
    with h5py.File(small / "phase.h5") as a, h5py.File(tmp_path / "phase.h5") as b:
        for key in ("omega_norm", "slips", "zones"):
            assert np.array_equal(a[key][()], b[key][()]), key


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "code", "said"), [(signal.SIGINT, 130, "interrupted"),
                                                    (signal.SIGTERM, 143, "terminated")])
def test_interrupted_sweep_continues_without_redoing_points(small, tmp_path, sig, code, said):
    """Ctrl-C, or SIGTERM as a batch queue sends at its time limit."""
    cmd = [sys.executable, "-m", "granflow.cli", "phase-diagram", "-o", str(tmp_path),
           *[s for s in SMALL if s != "-q"], "--set", "run.threads=1"]
    proc = interruptible(cmd, stderr=subprocess.PIPE, text=True)
    points = tmp_path / "phase_points"
    deadline = time.monotonic() + 120
    while len(list(points.glob("mu*.npz"))) < 2:
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "continues" in err and said in err
    assert not (tmp_path / "phase.h5").exists()
    kept = {p.name: p.stat().st_mtime_ns for p in points.glob("mu*.npz")}
    assert 2 <= len(kept) < 9

    result = phase("-o", tmp_path, *SMALL)
    assert result.exit_code == 0, result.output
    for name, mtime in kept.items():
        assert (points / name).stat().st_mtime_ns == mtime, f"{name} was run again"
    with h5py.File(small / "phase.h5") as a, h5py.File(tmp_path / "phase.h5") as b:
        assert np.array_equal(a["omega_norm"][()], b["omega_norm"][()])


def test_a_damaged_stored_point_is_run_again_with_a_warning(small, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(small, out)
    stored = sorted((out / "phase_points").glob("mu*.npz"))
    stored[0].write_bytes(b"")  # a zero-byte file (disk full, or a copy cut short)
    stored[1].write_bytes(stored[1].read_bytes()[:300])  # truncated
    with np.load(stored[2]) as z:  # whole, but of another layout
        np.savez(stored[2], **{k: z[k] for k in z.files if k != "omega_norm"})
    (out / "phase.h5").unlink()
    result = phase("-o", out, *SMALL)
    assert result.exit_code == 0, result.output
    assert result.output.count("unreadable") == 3, result.output
    for path in stored[:3]:
        assert path.stat().st_size > 1000
    with h5py.File(small / "phase.h5") as a, h5py.File(out / "phase.h5") as b:
        for key in ("omega_norm", "slips", "zones"):
            assert np.array_equal(a[key][()], b[key][()]), key


def test_a_stored_point_of_another_point_or_config_is_run_again(small, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(small, out)
    points = out / "phase_points"
    a, b = points / "mu0.5_H20.npz", points / "mu0.8_H40.npz"
    a.rename(points / "swap")  # two points saved under each other's names
    b.rename(a)
    (points / "swap").rename(b)
    other = points / "mu1.1_H60.npz"
    with np.load(other) as z:  # whole, but made with another seed
        data = {k: z[k] for k in z.files}
    key = json.loads(str(data["key"]))
    key["arguments"]["seed"] += 1
    data["key"] = np.array(json.dumps(key, sort_keys=True, separators=(",", ":")))
    np.savez(other, **data)
    kept = {p.name: p.stat().st_mtime_ns for p in points.glob("mu*.npz")
            if p not in (a, b, other)}
    (out / "phase.h5").unlink()
    result = phase("-o", out, *SMALL)
    assert result.exit_code == 0, result.output
    assert "mu0.5_H20.npz is the point mu_rel = 0.8, H = 40.0 mm saved under another " \
           "point's name; running it again" in result.output
    assert "mu0.8_H40.npz is the point mu_rel = 0.5, H = 20.0 mm" in result.output
    assert ("mu1.1_H60.npz is from another config or granflow (it differs in "
            "arguments.seed); running it again") in result.output
    for name, mtime in kept.items():
        assert (points / name).stat().st_mtime_ns == mtime, f"{name} was run again"
    with h5py.File(small / "phase.h5") as f, h5py.File(out / "phase.h5") as g:
        for name in ("omega_norm", "omega_norm_err", "slips", "zones", "zone_fraction",
                     "dissipation"):
            assert np.array_equal(f[name][()], g[name][()]), name


def test_a_second_run_on_the_same_folder_is_refused(small, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(small, out)
    with locked(out / "phase_points"):  # as a run in progress holds it
        result = phase("-o", out, *SMALL)
    assert result.exit_code == 2, result.output
    assert "in use by another granflow run (pid" in result.output
    assert phase("-o", out, *SMALL).exit_code == 0  # the lock ends with its holder


def test_the_temporaries_of_killed_runs_are_removed(small, tmp_path):
    out = tmp_path / "copy"
    shutil.copytree(small, out)
    finished = subprocess.Popen(["true"])
    finished.wait()
    host = store.temporary_name(Path("x")).name.split(".")[2].rsplit("-", 1)[0]
    killed = out / "phase_points" / f".mu0.5_H20.{host}-{finished.pid}.tmp.npz"
    killed_h5 = out / f".phase.{host}-{finished.pid}.tmp.h5"
    alive = out / "phase_points" / f".mu0.5_H20.{host}-{os.getpid()}.tmp.npz"
    elsewhere = out / "phase_points" / f".mu0.5_H20.otherhost-{finished.pid}.tmp.npz"
    for path in (killed, killed_h5, alive, elsewhere):
        path.write_bytes(b"partial")
    result = phase("-o", out, *SMALL)
    assert result.exit_code == 0, result.output
    assert not killed.exists() and not killed_h5.exists()
    assert alive.exists() and elsewhere.exists()  # a live run's, another host's: kept


def test_a_sweep_from_another_config_is_refused(small, tmp_path):
    out = tmp_path / "copy"
    result = phase("-o", out, *SMALL, "--set", "sweep.fill_height=[20]")
    assert result.exit_code == 0
    result = phase("-o", out, *SMALL, "--set", "model.seed=5")
    assert result.exit_code == 2
    assert "different config" in result.output and "model.seed" in result.output


CLASSIC = ["--set", "cell.r_inner=0", "--set", "cell.r_outer=105", "--set", "cell.r_split=85",
           "--set", "sweep.mu_rel=[1.0]", "--set", "sweep.fill_height=[20]"]


@pytest.fixture(scope="module")
def classic_sweep(built_once):
    """The folder of a finished classic-cell sweep (the tests resume copies of it)."""

    def make(out):
        with undrawn():
            result = phase("-o", out, *SMALL, *CLASSIC)
        assert result.exit_code == 0, result.output

    return built_once("phase-small-classic", make)


@pytest.mark.parametrize(("change", "named"), [
    (["--set", "cell.r_split=75"], "cell.r_split"),  # another split inside
    (["--set", "cell.r_split=0"], "cell.r_split"),  # the split at the outer wall
    (["--set", "cell.r_inner=10"], "cell.r_inner"),  # an inner cylinder
])
def test_a_sweep_resumed_in_another_cell_geometry_is_refused(classic_sweep, tmp_path, change,
                                                             named):
    out = tmp_path / "classic"
    shutil.copytree(classic_sweep, out)
    result = phase("-o", out, *SMALL, *CLASSIC, *change)
    assert result.exit_code == 2, result.output
    assert "different config" in result.output and named in result.output
    # the same geometry resumes, every point from the store
    result = phase("-o", out, *SMALL, *CLASSIC)
    assert result.exit_code == 0, result.output


@pytest.mark.parametrize(("setting", "message"), [
    ("phase.mu_rel_range=[1.2, 0.4]", "low < high"),
    ("phase.fill_height_range=[50, 50]", "low < high"),
    ("sweep.mu_rel=[0.9, 0.5]", "increasing"),
    ("phase.fill_height_points=4000", "--force"),
])
def test_bad_grids_are_refused(tmp_path, setting, message):
    # run.cache=off: what the session's cache holds changes none of these refusals, and
    # looking each of the 68 000 points up costs the estimate more CPU than the whole test
    args = ["-o", tmp_path, "--set", setting, "-q", "--set", "run.cache=off"]
    if not setting.startswith("sweep."):
        args += ["--set", "sweep.mu_rel=[]"]
    result = phase(*args)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert not (tmp_path / "phase.h5").exists()


def test_measured_profiles_are_drawn_from_fit_files(small, tmp_path):
    # a profile of the grid (mu_rel 0.8, H 40) fitted with a coarse table, and a fit
    # without mu_rel; the diagram is run in its own folder over a copy of the stored points
    with h5py.File(small / "phase.h5") as f:
        r, w, e = f["r"][()], f["omega_norm"][1, 1], f["omega_norm_err"][1, 1]
    csv = tmp_path / "p.csv"
    pd.DataFrame({"r_mm": r, "omega": 0.15 * w, "omega_err": 0.15 * e}).to_csv(csv,
                                                                             index=False)
    coarse = ["-q", "--set", "model.cell_size=4", "--set", "fit.slips=500", "--set",
              "fit.mu_rel_points=6", "--set", "fit.replicas=2", "--set", "model.transient=100"]
    fitted = CliRunner().invoke(main, ["fit", f"{csv}@H=40", "-o", str(tmp_path / "fit"),
                                       *coarse])
    assert fitted.exit_code == 0, fitted.output
    bare = CliRunner().invoke(main, ["fit", str(csv), "-o", str(tmp_path / "bare"), "-q",
                                     "--set", "fit.mu_rel=false"])
    assert bare.exit_code == 0, bare.output
    out = tmp_path / "phase"
    shutil.copytree(small / "phase_points", out / "phase_points")
    result = phase("-o", out, *SMALL, "--fit", tmp_path / "fit" / "fit.h5",
                   "--fit", tmp_path / "bare" / "fit.h5")
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "fit" / "fit.h5") as f:
        mu = f["mu_rel"].attrs
        value, low, high = mu["value"], mu["ci_low"], mu["ci_high"]
        zones = f["eq3"].attrs["zones"]
    with h5py.File(out / "phase.h5") as f:
        g = f["measured"]
        # the fitted profile is drawn where its fit put it; the one without mu_rel is not
        assert g["mu_rel"][()].tolist() == [value]
        assert g["mu_rel_ci"][()].tolist() == [[low, high]]
        assert g["fill_height"][()].tolist() == [40.0]
        assert g["zones"][()].astype(str).tolist() == [zones]
        assert g["source"][()].astype(str).tolist() == [str(tmp_path / "fit" / "fit.h5")]
    assert 0.5 < value < 1.1  # a coarse table, but within the grid it came from
    # a missing fit file: one line, exit 2, and the diagram already there is left whole
    before = (out / "phase.h5").read_bytes()
    result = phase("-o", out, *SMALL, "--fit", tmp_path / "missing.h5")
    assert result.exit_code == 2
    assert "missing.h5" in result.output and "Traceback" not in result.output
    assert (out / "phase.h5").read_bytes() == before
