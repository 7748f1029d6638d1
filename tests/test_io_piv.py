"""piv.h5 and profile.csv (granflow.io.piv): a PivResult written and read back is the same,
the file is valid NeXus, and granflow.piv.measure takes frames held in memory."""

import dataclasses

import h5py
import numpy as np
import pandas as pd
import pytest
from scenes import QUIET, render_once

import granflow
from granflow import config
from granflow.io import piv as piv_io
from granflow.io.hdf5 import read_provenance, write_provenance
from granflow.piv import PivResult, measure
from granflow.piv.drive import DriveReading
from granflow.stages import piv as stage
from granflow.stages._outputs import provenance

SETTINGS = ("camera.mm_per_px=0.4", "synth.frames=40", "piv.series_window=20")


@pytest.fixture(scope="module")
def scene(built_once):
    return render_once(built_once, *SETTINGS)


@pytest.fixture(scope="module")
def cfg():
    return config.load(None, SETTINGS)


@pytest.fixture(scope="module")
def result(scene, cfg):
    return measure(scene, cfg)


@pytest.fixture(scope="module")
def stage_file(scene, cfg, built_once):
    """The stage's piv.h5 of the scene, made once per session (the tests only read it)."""
    return built_once("io-piv-stage", lambda out: stage.run(cfg, [scene], out, QUIET)) \
        / "piv.h5"


def assert_same(a: PivResult, b: PivResult) -> None:
    for field in dataclasses.fields(PivResult):
        x, y = getattr(a, field.name), getattr(b, field.name)
        if field.name == "config":
            assert x.to_dict() == y.to_dict()
        elif isinstance(x, np.ndarray) or isinstance(y, np.ndarray):
            assert isinstance(x, np.ndarray) and isinstance(y, np.ndarray), field.name
            assert x.dtype == y.dtype and x.shape == y.shape, field.name
            np.testing.assert_array_equal(x, y, err_msg=field.name)
        else:
            assert x == y or (x != x and y != y), field.name  # NaN equals NaN here


def written(res: PivResult, path, cfg) -> None:
    with h5py.File(path, "w") as f:
        write_provenance(f, "piv", provenance(cfg, QUIET, threads=1))
        piv_io.write(f, res)


def test_measure_takes_a_path_an_array_and_a_list_of_frames_alike(scene, cfg, result):
    with h5py.File(scene) as f:
        stack = f["frames"][()]
        attrs = dict(f["frames"].attrs)
    told = cfg.updated({"camera.fps": float(attrs["fps"]),
                        "camera.mm_per_px": float(attrs["mm_per_px"]),
                        "camera.center_px": [float(x) for x in attrs["center_px"]]})
    for frames in (stack, list(stack)):
        res = measure(frames, told)
        assert res.input == "frames given in Python"
        assert res.calibration.method == "config+walls"
        # the same frames and the same claims: the same profile, to the bit
        np.testing.assert_array_equal(res.omega, result.omega)
        np.testing.assert_array_equal(res.omega_err, result.omega_err)
    assert result.calibration.method == "file+walls" and np.isfinite(result.omega).sum() > 20
    assert result.series_omega.shape == (result.series_t.size, result.r.size)
    with pytest.raises(granflow.InputError, match="records no frame rate"):
        measure(stack, cfg)  # an array says nothing of its frame rate
    with pytest.raises(TypeError, match="granflow Config"):
        measure(stack, {"camera": {"fps": 60}})


def test_a_result_written_then_read_is_the_same(result, cfg, tmp_path):
    written(result, tmp_path / "piv.h5", cfg)
    back = piv_io.read(tmp_path / "piv.h5")
    assert back.provenance is not None and back.provenance.threads == 1
    assert_same(back, dataclasses.replace(result, provenance=back.provenance))
    # the fields a clean recording leaves unset: a tilt's stretch, static marks, the drive,
    # a synthetic realisation's error
    full = dataclasses.replace(
        result, calibration=dataclasses.replace(result.calibration,
                                                stretch=((1.0, 0.01), (0.0, 0.98))),
        static_sectors_deg=np.array([[10.0, 25.0], [200.0, 215.5]]),
        drive=DriveReading(0.998, 0.002), omega_err_realisation=np.linspace(0, 1e-3,
                                                                               result.r.size))
    written(full, tmp_path / "full.h5", cfg)
    back = piv_io.read(tmp_path / "full.h5")
    assert_same(back, dataclasses.replace(full, provenance=back.provenance))
    empty = dataclasses.replace(result, drive=None, series_t=None, series_omega=None,
                                omega_err_scale=None, omega_subsets=None)
    written(empty, tmp_path / "empty.h5", cfg)
    back = piv_io.read(tmp_path / "empty.h5")
    assert_same(back, dataclasses.replace(empty, provenance=back.provenance))
    with h5py.File(tmp_path / "empty.h5") as f:
        assert "series" not in f and "omega_err_scale" not in f["profile"]


def test_the_stages_file_read_and_written_again_is_the_same_file(stage_file, tmp_path):
    res = granflow.open_result(stage_file)
    assert isinstance(res, PivResult)
    written(res, tmp_path / "again.h5", res.config)
    with h5py.File(stage_file) as a, h5py.File(tmp_path / "again.h5") as b:
        names = []
        a.visit(names.append)
        other = []
        b.visit(other.append)
        assert sorted(names) == sorted(other)
        for name in ["", *names]:
            if name.startswith("provenance"):
                continue
            x, y = a[name] if name else a, b[name] if name else b
            if isinstance(x, h5py.Dataset):
                assert x.dtype == y.dtype and x[()].tobytes() == y[()].tobytes(), name
            assert set(x.attrs) == set(y.attrs), name
            for key in x.attrs:
                assert np.array_equal(x.attrs[key], y.attrs[key]), (name, key)
        assert isinstance(a["profile"].get("omega_errors", getlink=True), h5py.SoftLink)
        assert isinstance(b["profile"].get("omega_errors", getlink=True), h5py.SoftLink)
        assert read_provenance(a).command_line == "granflow test"


def test_the_table_holds_the_profile(stage_file):
    res = granflow.open_result(stage_file)
    table = pd.read_csv(stage_file.parent / "profile.csv")
    assert list(table.columns) == ["r_mm", "omega", "omega_err", "flag"]
    for column, values in (("r_mm", res.r), ("omega", res.omega),
                           ("omega_err", res.omega_err)):
        # the table's 8 significant digits, exactly
        np.testing.assert_array_equal(table[column], [float(f"{x:.8g}") for x in values])
    np.testing.assert_array_equal(table["flag"], res.flag)


def test_piv_h5_is_valid_nexus(stage_file):
    from nexusformat.nexus import nxload
    from silx.io import nxdata

    with h5py.File(stage_file) as f:
        default = nxdata.get_default(f)  # through /entry, the file's default
        assert default is not None and default.signal.name == "/entry/profile/omega"
        np.testing.assert_array_equal(default.signal[()], f["profile/omega"][()])
        assert nxdata.is_valid_nxdata(f["profile"]) and nxdata.is_valid_nxdata(f["series"])
    root = nxload(str(stage_file))
    entry = root["entry"]
    assert entry.nxclass == "NXentry"
    assert entry["profile"].nxclass == "NXdata"
    assert entry["profile"].nxsignal.nxname == "omega"
    assert entry["series"].nxsignal.shape[1] == entry["profile"].nxsignal.shape[0]


def test_open_result_names_a_kind_it_cannot_read_yet(tmp_path, cfg, stage_file):
    with h5py.File(tmp_path / "x.h5", "w") as f:
        write_provenance(f, "calibrate", provenance(cfg, QUIET))
    with pytest.raises(granflow.InputError, match="a 'calibrate' result, which granflow "
                                                  "cannot read"):
        granflow.open_result(tmp_path / "x.h5")
    with pytest.raises(granflow.InputError, match="expected 'fit'"):
        granflow.open_result(stage_file, "fit")
    with pytest.raises(granflow.InputError, match="no such file"):
        granflow.open_result(tmp_path / "none.h5")


def test_to_xarray_keeps_units_and_coordinates(result):
    ds = result.to_xarray()
    np.testing.assert_array_equal(ds["r"].values, result.r)
    np.testing.assert_array_equal(ds["omega"].values, result.omega)
    np.testing.assert_array_equal(ds["omega_err"].values, result.omega_err)
    np.testing.assert_array_equal(ds["series_omega"].values, result.series_omega)
    assert ds["omega"].dims == ("r",) and ds["series_omega"].dims == ("t", "r")
    assert ds["omega"].attrs["units"] == "rad/s" and ds["r"].attrs["units"] == "mm"
    assert ds["t"].attrs["units"] == "s" and ds["lag"].attrs["units"] == "frames"
    assert ds.attrs["mm_per_px"] == result.calibration.mm_per_px
    np.testing.assert_allclose(ds["omega_norm"].values * result.config.cell.omega,
                               result.omega, rtol=1e-15)


def test_the_figures_draw_into_given_axes(result):
    from matplotlib.figure import Figure

    from granflow.plots import piv as plots

    fig = Figure()
    ax = fig.subplots()
    assert plots.profile(result, ax=ax) is ax
    ok = result.flag == 0
    drawn = ax.containers[0].lines[0].get_ydata()  # the error bars' points
    np.testing.assert_array_equal(drawn, (result.omega / result.config.cell.omega)[ok])
    assert ax.get_title() == f"surface profile: {result.input}"
    fig2 = Figure()
    axes = fig2.subplots(1, 2)
    assert plots.series(result, ax=axes[0]) is axes[0]
    assert plots.series_at_radii(result, ax=axes[1]) is axes[1]
    assert len(axes[1].lines) == 4
    assert len(plots.profile_page(result).axes) == 3
    assert isinstance(plots.lags(result), Figure)
    with pytest.raises(ValueError, match="no time series"):
        plots.series(dataclasses.replace(result, series_t=None, series_omega=None))
