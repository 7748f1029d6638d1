"""`granflow phase-diagram`: contract outputs, one zone detection with `granflow fit`,
resuming an interrupted sweep, refusing a foreign one, and bad grids."""

import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from granflow.cli import main

# a coarse lattice and a loose precision: seconds, not minutes
SMALL = ["--set", "model.cell_size=4", "--set", "sweep.mu_rel=[0.5, 0.8, 1.1]",
         "--set", "sweep.fill_height=[20, 40, 60]", "--set", "phase.precision=0.04",
         "--set", "phase.block=50", "-q"]


def phase(*args):
    return CliRunner().invoke(main, ["phase-diagram", *map(str, args)])


@pytest.fixture(scope="module")
def small(tmp_path_factory):
    out = tmp_path_factory.mktemp("phase")
    result = phase("-o", out, *SMALL)
    assert result.exit_code == 0, result.output
    return out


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
        missing = []
        f.visititems(lambda name, obj: missing.append(name)
                     if isinstance(obj, h5py.Dataset) and "units" not in obj.attrs else None)
        assert missing == []
    for png in ("phase.png", "dissipation.png"):
        assert (small / png).stat().st_size > 0


def test_points_are_classified_as_granflow_fit_classifies_the_same_profile(small, tmp_path):
    with h5py.File(small / "phase.h5") as f:
        r = f["r"][()]
        zones = f["zones"][()]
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


def test_interrupted_sweep_continues_without_redoing_points(small, tmp_path):
    cmd = [sys.executable, "-m", "granflow.cli", "phase-diagram", "-o", str(tmp_path),
           *[s for s in SMALL if s != "-q"], "--set", "run.threads=1"]
    proc = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    points = tmp_path / "phase_points"
    deadline = time.monotonic() + 120
    while len(list(points.glob("mu*.npz"))) < 2:
        assert proc.poll() is None, "the sweep ended before it could be interrupted"
        assert time.monotonic() < deadline
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and "continues" in err
    assert not (tmp_path / "phase.h5").exists()
    kept = {p.name: p.stat().st_mtime_ns for p in points.glob("mu*.npz")}
    assert 2 <= len(kept) < 9

    result = phase("-o", tmp_path, *SMALL)
    assert result.exit_code == 0, result.output
    for name, mtime in kept.items():
        assert (points / name).stat().st_mtime_ns == mtime, f"{name} was run again"
    with h5py.File(small / "phase.h5") as a, h5py.File(tmp_path / "phase.h5") as b:
        assert np.array_equal(a["omega_norm"][()], b["omega_norm"][()])


def test_a_sweep_from_another_config_is_refused(small, tmp_path):
    out = tmp_path / "copy"
    result = phase("-o", out, *SMALL, "--set", "sweep.fill_height=[20]")
    assert result.exit_code == 0
    result = phase("-o", out, *SMALL, "--set", "model.seed=5")
    assert result.exit_code == 2
    assert "different config" in result.output and "model.seed" in result.output


@pytest.mark.parametrize(("setting", "message"), [
    ("phase.mu_rel_range=[1.2, 0.4]", "low < high"),
    ("phase.fill_height_range=[50, 50]", "low < high"),
    ("sweep.mu_rel=[0.9, 0.5]", "increasing"),
    ("phase.fill_height_points=4000", "--force"),
])
def test_bad_grids_are_refused(tmp_path, setting, message):
    args = ["-o", tmp_path, "--set", setting, "-q"]
    if not setting.startswith("sweep."):
        args += ["--set", "sweep.mu_rel=[]"]
    result = phase(*args)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert not (tmp_path / "phase.h5").exists()


def test_measured_profiles_are_drawn_from_fit_files(small, tmp_path):
    fit_dir = tmp_path / "fit"
    with h5py.File(small / "phase.h5") as f:
        r, w, e = f["r"][()], f["omega_norm"][1, 1], f["omega_norm_err"][1, 1]
    csv = tmp_path / "p.csv"
    pd.DataFrame({"r_mm": r, "omega": 0.15 * w, "omega_err": 0.15 * e}).to_csv(csv,
                                                                             index=False)
    result = CliRunner().invoke(main, ["fit", str(csv), "-o", str(fit_dir), "-q", "--set",
                                       "fit.mu_rel=false"])
    assert result.exit_code == 0
    result = phase("-o", small, *SMALL, "--fit", fit_dir / "fit.h5")
    assert result.exit_code == 0, result.output  # no mu_rel in it: nothing to draw, no error
    result = phase("-o", small, *SMALL, "--fit", tmp_path / "missing.h5")
    assert result.exit_code == 2
