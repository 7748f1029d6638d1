"""fit.h5 through granflow.io.fit: a FitResult written then read is the one written (every
array exactly, every attribute), written again it makes the same file, and the file is
valid NeXus (silx, nexusformat); the result objects convert to xarray."""

import dataclasses

import h5py
import numpy as np
import pandas as pd
import pytest

import granflow
from granflow import config
from granflow.fitting.analysis import fit
from granflow.fitting.items import load_items
from granflow.fitting.zones import Eq3
from granflow.io import fit as fit_io
from granflow.io.hdf5 import Provenance, write_provenance

RI, RO, OMEGA = 57.0, 99.0, 0.15
R = np.arange(57.5, 99.0, 1.0)
SMALL = ("model.cell_size=4", "fit.slips=400", "fit.mu_rel_points=5", "fit.replicas=2",
         "model.transient=100", "run.cache=off", "run.threads=2")


def _profile(path, params, seed):
    rng = np.random.default_rng(seed)
    w = params.omega(R, RI, RO) + rng.normal(0, 0.003, R.size)
    pd.DataFrame({"r_mm": R, "omega": OMEGA * w, "omega_err": np.full(R.size, OMEGA * 0.003)}
                 ).to_csv(path, index=False)
    return path


def _written(result, path):
    prov = Provenance(command_line="test", config_toml=config.to_toml(result.config),
                      threads=1, seeds=[result.config.model.seed])
    with h5py.File(path, "w") as f:
        write_provenance(f, "fit", prov)
        fit_io.write(f, result)
    return prov


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """A series of three profiles at one H, two of one material and one of another, with
    mu_rel (one small table); and one profile without mu_rel."""
    tmp = tmp_path_factory.mktemp("io_fit")
    specs = []
    for k, (xi, material) in enumerate([(7.0, "glass"), (9.0, "glass"), (8.0, "steel")]):
        path = _profile(tmp / f"p{k}.csv", Eq3(a_i=0.1, b_i=0.3, a_w=0.7, r_w=80, xi=xi), k)
        specs.append(f"{path}@H=40,material={material}")
    cfg = config.load(None, SMALL)
    series = fit(load_items(specs, cfg), cfg)
    cfg_one = config.load(None, ("fit.mu_rel=false",))
    single = fit(load_items([str(tmp / "p0.csv")], cfg_one), cfg_one)
    return tmp, {"series": series, "single": single}


def _equal(a, b, where="", skip=()):
    """Recursive equality of result objects: arrays exactly (NaN equal to NaN)."""
    if dataclasses.is_dataclass(a):
        assert type(a) is type(b), where
        for f in dataclasses.fields(a):
            if f.name not in skip:
                _equal(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}", skip)
    elif isinstance(a, dict):
        assert set(a) == set(b), where
        for k in a:
            _equal(a[k], b[k], f"{where}[{k}]", skip)
    elif isinstance(a, list | tuple):
        assert len(a) == len(b), where
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            _equal(x, y, f"{where}[{k}]", skip)
    elif isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        assert a.shape == b.shape, where
        if a.dtype.kind == "f":
            assert np.array_equal(a, b, equal_nan=True), where
        else:
            assert np.array_equal(a, b), where
    elif isinstance(a, float) and np.isnan(a):
        assert isinstance(b, float) and np.isnan(b), where
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


# what fit.h5 does not keep (io.fit.read says so): the data's errors on the lattice columns,
# the table's batches and cache count, the series laws' points and curves
NOT_STORED = ("data_err", "batches", "cached_runs", "x", "y", "y_err", "fn", "config",
              "provenance")


def _walk(path):
    found = {}
    with h5py.File(path) as f:
        def visit(name, obj):
            data = obj[()] if isinstance(obj, h5py.Dataset) else None
            found[name] = (data, {k: v for k, v in obj.attrs.items()
                                  if k not in ("date_utc",)})
        f.visititems(visit)
        found["/"] = (None, dict(f.attrs))
    return found


@pytest.mark.parametrize("name", ["series", "single"])
def test_a_result_written_then_read_is_the_one_written(results, name):
    tmp, made = results
    result = made[name]
    prov = _written(result, tmp / f"{name}.h5")
    back = fit_io.read(tmp / f"{name}.h5")
    _equal(result, back, name, skip=NOT_STORED)
    _equal(granflow.open_result(tmp / f"{name}.h5"), back, name)  # the library's reader
    assert back.config.to_dict() == result.config.to_dict()
    assert back.provenance == prov
    # the parts not stored are absent, not made up
    if result.config.fit.mu_rel:
        assert back.profiles[0].mu_rel.data_err is None
        assert back.profiles[0].table.batches is None
    # read and written again: the same file, every dataset and attribute
    _written(back, tmp / f"{name}_again.h5")
    first, again = _walk(tmp / f"{name}.h5"), _walk(tmp / f"{name}_again.h5")
    assert set(first) == set(again)
    for key, (data, attrs) in first.items():
        data2, attrs2 = again[key]
        if data is not None:
            assert data.dtype == data2.dtype, key
            _equal(data, data2, key)
        assert set(attrs) == set(attrs2), key
        for k in attrs:
            _equal(attrs[k], attrs2[k], f"{key}@{k}")


def test_the_series_has_two_materials_and_their_joints(results):
    _, made = results
    series = made["series"].series
    assert list(series.laws) == ["glass", "steel"]  # the largest first
    assert [j.material for j in series.joints] == ["glass", "steel"]
    assert series.joints[0].members == [0, 1]
    # every column's units are the result's, stored and read back
    with h5py.File(_tmp_file(results)) as f:
        for key, unit in series.units.items():
            assert f[f"series/{key}"].attrs["units"] == unit
    assert series.units["xi"] == "mm" and series.units["a_i"] == "1/mm"
    assert series.units["a_w"] == "1" and series.units["H_mm"] == "mm"


def _tmp_file(results):
    tmp, made = results
    path = tmp / "units.h5"
    _written(made["series"], path)
    return path


def test_a_fit_h5_from_before_the_tables_noise_reads_its_intervals_as_chi2s(results):
    """A fit.h5 written before the table's noise entered the intervals (no table_err, no
    ci_data_*: its intervals are chi^2's alone) is read, not refused: its intervals become
    the chi^2 intervals and the table's noise NaN."""
    tmp, made = results
    path = tmp / "older.h5"
    _written(made["series"], path)
    new = ("table_err", "table_err_cov", "ci_data_low", "ci_data_high", "ci95_data_low",
           "ci95_data_high", "member_table_err")
    with h5py.File(path, "a") as f:
        def strip(_, obj):
            for key in new:
                if key in obj.attrs:
                    del obj.attrs[key]
        f.visititems(strip)
        strip(None, f)
    older = fit_io.read(path)
    for written, read in zip(made["series"].profiles, older.profiles, strict=True):
        mu = read.mu_rel
        assert np.isnan(mu.table_err) and np.isnan(mu.table_err_cov)
        w = written.mu_rel  # NaN where an interval stays open to the table's end
        np.testing.assert_array_equal([mu.ci_data_low, mu.ci_data_high, mu.ci95_data_low,
                                       mu.ci95_data_high],
                                      [w.ci_low, w.ci_high, w.ci95_low, w.ci95_high])
    for written, read in zip(made["series"].series.joints, older.series.joints, strict=True):
        np.testing.assert_array_equal([read.ci_data_low, read.ci_data_high],
                                      [written.ci_low, written.ci_high])
        assert np.isnan(read.table_err).all() and read.table_err.size == len(read.members)


def test_fit_h5_is_valid_nexus(results):
    from nexusformat.nexus import nxload
    from silx.io import nxdata

    path = _tmp_file(results)
    with h5py.File(path) as f:
        default = nxdata.get_default(f)
        assert default is not None and default.signal.name.endswith("/omega_norm")
        groups = []
        f.visititems(lambda name, obj: groups.append(obj) if isinstance(obj, h5py.Group)
                     and obj.attrs.get("NX_class") == "NXdata" else None)
        assert len(groups) >= 6  # three profiles' data and chi^2, and their entry links
        assert all(nxdata.is_valid_nxdata(g) for g in groups)
    root = nxload(str(path))
    entry = root["entry"]
    assert entry.nxclass == "NXentry"
    data = entry[entry.attrs["default"]]
    assert data.nxclass == "NXdata" and data.nxsignal.nxname == "omega_norm"
    root.nxfile.close()


def test_to_xarray_has_the_profiles_and_their_units(results):
    pytest.importorskip("xarray")
    _, made = results
    result = made["series"]
    ds = result.to_xarray()
    assert ds.sizes["profile"] == 3
    assert ds["xi"].attrs["units"] == "mm" and ds["fill_height"].attrs["units"] == "mm"
    np.testing.assert_array_equal(ds["mu_rel"].values,
                                  [p.mu_rel.value for p in result.profiles])
    one = result.profiles[0].to_xarray(RI, RO)
    np.testing.assert_array_equal(one["r"].values, R)
    assert one["r"].attrs["units"] == "mm"
    assert one["chi2"].dims == ("mu_grid",) and one["model"].dims == ("r_model",)
    assert one.attrs["zones"] == ",".join(result.profiles[0].best.zones)
    single = made["single"].to_xarray()
    assert "mu_rel" not in single and single.sizes["profile"] == 1


def test_a_result_read_back_draws_its_figures(results):
    from granflow.plots import fit as plots

    tmp, made = results
    _written(made["series"], tmp / "drawn.h5")
    back = fit_io.read(tmp / "drawn.h5")
    assert len(plots.fit_profiles(back).axes) == 3 * 4
    assert len(plots.report_profiles(back.profiles, RI, RO).axes) == 2
    page = plots.fit_series(back.series)
    assert len(page.axes) == 6
