"""The band-model result cache (granflow.band.cache): a result read back is the computed
one bit for bit; any change of what the result depends on misses; damaged entries are
computed again; concurrent writers and Dask workers share it; run.cache = "off" writes
nothing; the stages record its use; `granflow cache` shows and clears it."""

import dataclasses
import logging
import multiprocessing
import os

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from granflow import cachedir, config
from granflow.band import Lattice, PointResult, simulate_point, simulate_to_precision
from granflow.band import cache as cache_module
from granflow.band.cache import ResultCache, point_key
from granflow.cachedir import default_folder
from granflow.cli import main

LAT = Lattice(57.0, 99.0, 40.0, 4.0, 0.8, 16)
POINT = {"slips": 2000, "transient": 100, "batches": 10, "seed": 3}
PRECISE = {"precision": 0.03, "block": 50, "min_blocks": 4, "max_slips": 5000,
           "transient": 100, "seed": 3}
SMALL = ["--set", "model.cell_size=4", "-q"]
# the stages' runs here are tested for what the cache holds and gives back, not for their
# figures or zone readings (conftest.lean_stages)
pytestmark = pytest.mark.usefixtures("lean_stages")


def assert_same(a: PointResult, b: PointResult) -> None:
    """Every field, arrays bit for bit (NaN where NaN)."""
    for f in dataclasses.fields(PointResult):
        if f.name in ("lattice", "from_cache"):
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if x is None or y is None:
            assert x is None and y is None, f.name
            continue
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape, f.name
        assert x.tobytes() == y.tobytes(), f.name


@pytest.mark.parametrize(("compute", "settings"), [
    (simulate_point, {**POINT, "field": True}),
    (simulate_point, POINT),
    (simulate_to_precision, PRECISE),
])
def test_a_result_read_back_is_the_computed_one_bit_for_bit(tmp_path, compute, settings):
    cache = ResultCache(tmp_path)
    first = cache.run(compute, LAT, **settings)
    again = cache.run(compute, LAT, **settings)
    plain = compute(LAT, **settings)
    assert not first.from_cache and again.from_cache and not plain.from_cache
    assert_same(again, plain)
    assert_same(first, plain)
    assert type(again.slips) is int and type(again.dissipation) is float
    assert len(cache.entries()) == 1 and cache.temporaries() == []


def test_a_cached_result_tells_on_progress_its_slips(tmp_path):
    cache = ResultCache(tmp_path)
    told = []
    cache.run(simulate_point, LAT, **POINT, on_progress=told.append)
    computed = sum(told)
    told.clear()
    cache.run(simulate_point, LAT, **POINT, on_progress=told.append)
    assert told == [computed] == [2000]


@pytest.mark.parametrize("change", [
    {"seed": 4}, {"slips": 2010}, {"transient": 101}, {"batches": 11}, {"field": True},
    {"lattice": {"mu_rel": 0.8000000000000002}}, {"lattice": {"fill_height": 44.0}},
    {"lattice": {"cell_size": 3.5}}, {"lattice": {"neighbours": 8}},
    {"lattice": {"r_inner": 58.0}}, {"lattice": {"r_outer": 98.0}},
    {"lattice": {"r_split": 85.0}}, {"lattice": {"r_inner": 0.0}},
    {"lattice": {"r_inner": 0.0, "r_split": 85.0}},
])
def test_a_changed_parameter_misses(tmp_path, change):
    cache = ResultCache(tmp_path)
    cache.run(simulate_point, LAT, **POINT)
    lat = dataclasses.replace(LAT, **change.pop("lattice", {}))
    res = cache.run(simulate_point, lat, **{**POINT, **change})
    assert not res.from_cache
    assert len(cache.entries()) == 2
    assert point_key(simulate_point, lat, **{**POINT, **change}) != point_key(
        simulate_point, LAT, **POINT)


@pytest.mark.parametrize("change", [{"precision": 0.025}, {"block": 60}, {"min_blocks": 5},
                                    {"max_slips": 6000}, {"max_round": 10}])
def test_a_changed_precision_target_misses(tmp_path, change):
    cache = ResultCache(tmp_path)
    cache.run(simulate_to_precision, LAT, **PRECISE)
    assert not cache.run(simulate_to_precision, LAT, **{**PRECISE, **change}).from_cache


def test_the_key_holds_the_model_version_and_nothing_that_keeps_the_result(monkeypatch):
    key = point_key(simulate_point, LAT, **POINT)
    # defaults filled in, chunking (which never changes a result) left out, 40 == 40.0
    assert key == point_key(simulate_point, LAT, **POINT, field=False, chunk=7)
    assert key == point_key(simulate_point, Lattice(57, 99, 40, 4, 0.8, 16), **POINT)
    # the split given at the outer wall is the paper's cell: the key it had before r_split
    assert key == point_key(simulate_point, dataclasses.replace(LAT, r_split=LAT.r_outer),
                            **POINT)
    assert key != point_key(simulate_to_precision, LAT, **PRECISE)
    monkeypatch.setattr(cache_module, "MODEL_VERSION", cache_module.MODEL_VERSION + 1)
    assert point_key(simulate_point, LAT, **POINT) != key


def _entry(tmp_path):
    cache = ResultCache(tmp_path)
    computed = cache.run(simulate_point, LAT, **POINT)
    return cache, computed, cache.entries()[0]


@pytest.mark.parametrize("damage", ["truncated", "empty", "flipped", "other key", "no zip"])
def test_a_damaged_entry_is_computed_again(tmp_path, caplog, damage):
    cache, computed, path = _entry(tmp_path)
    data = path.read_bytes()
    if damage == "truncated":
        path.write_bytes(data[: len(data) // 2])
    elif damage == "empty":
        path.write_bytes(b"")
    elif damage == "flipped":  # one bit of the profile's values (the zip's CRC sees it)
        k = data.index(computed.omega_norm.tobytes()) + 13
        path.write_bytes(data[:k] + bytes([data[k] ^ 0x01]) + data[k + 1:])
    elif damage == "other key":  # a whole entry, of another point, under this name
        other = ResultCache(tmp_path / "other")
        other.run(simulate_point, LAT, **{**POINT, "seed": 9})
        path.write_bytes(other.entries()[0].read_bytes())
    else:
        path.write_bytes(b"not an npz file at all")
    with caplog.at_level(logging.DEBUG, logger="granflow.band.cache"):
        res = cache.run(simulate_point, LAT, **POINT)
    assert not res.from_cache
    assert_same(res, computed)
    assert any(path.name in r.getMessage() and "computing it again" in r.getMessage()
               for r in caplog.records)
    again = cache.run(simulate_point, LAT, **POINT)  # rewritten whole
    assert again.from_cache
    assert_same(again, computed)


def test_a_checksum_that_does_not_match_is_refused(tmp_path):
    cache, _, path = _entry(tmp_path)
    with np.load(path) as z:
        data = {k: z[k] for k in z.files}
    data["omega_norm"] = data["omega_norm"] + 1e-12  # valid npz, altered values
    np.savez(path, **data)
    assert not cache.run(simulate_point, LAT, **POINT).from_cache


def _write_many(folder: str, times: int, start) -> None:
    cache = ResultCache(cache_module.Path(folder))
    result = simulate_point(LAT, **POINT)
    key = point_key(simulate_point, LAT, **POINT)
    start.wait()
    for _ in range(times):
        cache._write(cache.path(key), key, result)


def test_two_processes_writing_one_entry_leave_a_valid_one(tmp_path):
    ctx = multiprocessing.get_context("fork")
    start = ctx.Barrier(2)
    procs = [ctx.Process(target=_write_many, args=(str(tmp_path), 40, start))
             for _ in range(2)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=120)
        assert p.exitcode == 0
    cache = ResultCache(tmp_path)
    assert len(cache.entries()) == 1 and cache.temporaries() == []
    res = cache.run(simulate_point, LAT, **POINT)
    assert res.from_cache
    assert_same(res, simulate_point(LAT, **POINT))


def test_an_unwritable_cache_warns_once_and_computes(tmp_path, caplog, monkeypatch):
    monkeypatch.setattr(cachedir, "_warned", set())
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    cache = ResultCache(blocker / "cache")  # a folder under a file: never writable
    with caplog.at_level(logging.WARNING, logger="granflow.band.cache"):
        a = cache.run(simulate_point, LAT, **POINT)
        b = cache.run(simulate_point, LAT, **{**POINT, "seed": 4})
    assert not a.from_cache and not b.from_cache
    assert_same(a, simulate_point(LAT, **POINT))
    warnings = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(warnings) == 1 and "cannot write into" in warnings[0].getMessage()


def test_a_full_disk_warns_and_leaves_no_temporary(tmp_path, caplog, monkeypatch):
    monkeypatch.setattr(cachedir, "_warned", set())

    def full(*args, **kwargs):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(cache_module.np, "savez", full)
    cache = ResultCache(tmp_path)
    with caplog.at_level(logging.WARNING, logger="granflow.band.cache"):
        res = cache.run(simulate_point, LAT, **POINT)
    assert not res.from_cache
    assert "No space left" in caplog.text
    assert cache.entries() == [] and cache.temporaries() == []


def test_where_the_cache_lives(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_folder() == tmp_path / "xdg" / "granflow"
    assert ResultCache.of("").folder == tmp_path / "xdg" / "granflow"
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/ignored")  # the spec: absolute only
    assert default_folder() == cache_module.Path.home() / ".cache" / "granflow"
    assert ResultCache.of("off").folder is None
    assert ResultCache.of(str(tmp_path / "mine")).folder == tmp_path / "mine"
    assert ResultCache.from_config(config.load(None, ("run.cache=off",)).run).folder is None


def test_the_session_cache_is_not_the_users():
    assert not str(default_folder()).startswith(str(cache_module.Path.home() / ".cache"))


def test_run_cache_must_be_a_string():
    result = CliRunner().invoke(main, ["simulate", "--set", "run.cache=false", "-q"])
    assert result.exit_code == 2
    assert 'run.cache must be "" (the user\'s cache folder), a folder path or "off"' \
        in result.output
    assert len(result.output.strip().splitlines()) == 1


def simulate(out, *extra):
    result = CliRunner().invoke(main, ["simulate", "-o", str(out), *SMALL, "--set",
                                       "sweep.mu_rel=[0.6, 1.0]", "--set", "model.slips=2000",
                                       *extra])
    assert result.exit_code == 0, result.output
    with h5py.File(out / "simulate.h5") as f:
        data = {k: f[k][()] for k in f if isinstance(f[k], h5py.Dataset)}
        return data, dict(f["provenance"].attrs)


def test_simulate_twice_reads_the_second_from_the_cache(tmp_path):
    folder = tmp_path / "cache"
    first, p1 = simulate(tmp_path / "a", "--set", f"run.cache={folder}")
    second, p2 = simulate(tmp_path / "b", "--set", f"run.cache={folder}")
    plain, p3 = simulate(tmp_path / "c", "--set", "run.cache=off")
    assert (p1["cached_results"], p1["computed_results"]) == (0, 2)
    assert (p2["cached_results"], p2["computed_results"]) == (2, 0)
    assert p2["cache"] == str(folder) and p3["cache"] == "off"
    assert set(first) == set(second) == set(plain)
    for key in first:
        assert np.array_equal(second[key], plain[key], equal_nan=True), key
        assert np.array_equal(first[key], plain[key], equal_nan=True), key


def test_run_cache_off_writes_nothing(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    simulate(tmp_path / "a", "--set", "run.cache=off")
    assert not (tmp_path / "xdg" / "granflow").exists()
    simulate(tmp_path / "b")  # the default place, once it is on
    assert len(ResultCache.of("").entries()) == 2


def _profile_csv(path, mu, seed):
    lat = Lattice(57.0, 99.0, 40.0, 4.0, mu, 16)
    p = simulate_point(lat, slips=4000, transient=100, batches=20, seed=seed)
    pd.DataFrame({"r_mm": lat.r, "omega": 0.15 * p.omega_norm,
                  "omega_err": 0.15 * p.omega_norm_err}).to_csv(path, index=False)
    return f"{path}@H=40"


TABLE = ["--set", "fit.mu_rel_points=6", "--set", "fit.replicas=2", "--set", "fit.slips=600",
         "--set", "model.transient=100"]


def test_a_second_fit_at_a_tabled_height_reads_its_table_from_the_cache(tmp_path):
    folder = tmp_path / "cache"
    provs, tables = [], []
    for k, (mu, extra) in enumerate([(0.6, f"run.cache={folder}"),
                                     (0.9, f"run.cache={folder}"), (0.9, "run.cache=off")]):
        spec = _profile_csv(tmp_path / f"p{k}.csv", mu, seed=50 + k)
        out = tmp_path / f"fit{k}"
        result = CliRunner().invoke(main, ["fit", spec, "-o", str(out), *SMALL, *TABLE,
                                           "--set", extra])
        assert result.exit_code == 0, result.output
        with h5py.File(out / "fit.h5") as f:
            provs.append(dict(f["provenance"].attrs))
            g = f["profiles/000/mu_rel/table"]
            tables.append({k: g[k][()] for k in g if isinstance(g[k], h5py.Dataset)})
    runs = provs[0]["computed_results"]
    assert runs >= 12 and provs[0]["cached_results"] == 0
    # the table does not depend on the profile fitted (its refinement neither, here)
    assert (provs[1]["cached_results"], provs[1]["computed_results"]) == (runs, 0)
    assert (provs[2]["cache"], provs[2]["cached_results"]) == ("off", 0)
    for key in tables[0]:
        assert np.array_equal(tables[1][key], tables[2][key]), key


def test_a_second_phase_diagram_from_a_fresh_folder_reads_every_point(tmp_path):
    folder = tmp_path / "cache"
    grid = [*SMALL, "--set", "sweep.mu_rel=[0.5, 1.0]", "--set", "sweep.fill_height=[20, 40]",
            "--set", "phase.precision=0.04", "--set", "phase.block=50"]
    data, provs = [], []
    for k, where in enumerate([str(folder), str(folder), "off"]):
        out = tmp_path / f"phase{k}"
        result = CliRunner().invoke(main, ["phase-diagram", "-o", str(out), *grid, "--set",
                                           f"run.cache={where}"])
        assert result.exit_code == 0, result.output
        with h5py.File(out / "phase.h5") as f:
            data.append({k: f[k][()] for k in ("omega_norm", "omega_norm_err", "slips",
                                                "zones", "zone_weight", "zone_fraction")})
            provs.append(dict(f["provenance"].attrs))
    assert (provs[0]["cached_results"], provs[0]["computed_results"]) == (0, 4)
    assert (provs[1]["cached_results"], provs[1]["computed_results"]) == (4, 0)
    for key in data[0]:
        assert np.array_equal(data[1][key], data[2][key], equal_nan=True), key


@pytest.mark.slow
def test_dask_workers_write_into_and_read_from_the_cache(tmp_path):
    """A LocalCluster's worker processes (loopback) run the points: the client writes
    nothing, so the entries are theirs; a second run on the cluster reads them all."""
    folder = tmp_path / "cache"
    local = ["--set", 'run.scheduler="local"', "--set", "run.threads=2"]
    _, p1 = simulate(tmp_path / "a", "--set", f"run.cache={folder}", *local)
    assert p1["executor"] == "local"
    assert (p1["cached_results"], p1["computed_results"]) == (0, 2)
    assert len(ResultCache(folder).entries()) == 2
    second, p2 = simulate(tmp_path / "b", "--set", f"run.cache={folder}", *local)
    assert (p2["cached_results"], p2["computed_results"]) == (2, 0)
    plain, _ = simulate(tmp_path / "c", "--set", "run.cache=off")
    for key in plain:
        assert np.array_equal(second[key], plain[key], equal_nan=True), key


def test_granflow_cache_shows_and_clears_only_its_entries(tmp_path):
    folder = tmp_path / "cache"
    simulate(tmp_path / "a", "--set", f"run.cache={folder}")
    foreign = folder / "notes.txt"
    foreign.write_text("not granflow's")
    (folder / "band" / "README").write_text("nor this")
    runner = CliRunner()
    shown = runner.invoke(main, ["cache", "--set", f"run.cache={folder}"])
    assert shown.exit_code == 0, shown.output
    assert str(folder) in shown.output and "entries: 2 (" in shown.output
    listed = runner.invoke(main, ["cache", "-v", "--set", f"run.cache={folder}"])
    assert listed.output.count('"compute":"simulate_point"') == 2
    cleared = runner.invoke(main, ["cache", "--clear", "--set", f"run.cache={folder}"])
    assert cleared.exit_code == 0 and "removed 2 entries" in cleared.output
    assert ResultCache(folder).entries() == []
    assert foreign.read_text() == "not granflow's"
    assert (folder / "band" / "README").exists()
    again = runner.invoke(main, ["cache", "--set", f"run.cache={folder}"])
    assert "entries: 0 (0 bytes)" in again.output


def test_granflow_cache_off_and_bad_config():
    runner = CliRunner()
    off = runner.invoke(main, ["cache", "--set", "run.cache=off"])
    assert off.exit_code == 0 and "off" in off.output
    bad = runner.invoke(main, ["cache", "--set", "run.cahce=off"])
    assert bad.exit_code == 2 and "did you mean 'run.cache'" in bad.output
    assert "Traceback" not in bad.output
    helped = runner.invoke(main, ["cache", "--help"])
    assert helped.exit_code == 0 and "--clear" in helped.output


def test_entries_are_readable_by_every_user_of_a_shared_cache(tmp_path):
    cache, _, path = _entry(tmp_path)
    assert os.stat(path).st_mode & 0o777 == 0o644
