"""`granflow fit` of the classic split-bottom cell (granflow.fitting.classic): Fenistein and
van Hecke's erf profile recovered from synthetic profiles of known truth and from band-model
profiles over seeds within their stated errors, the dome said as such, the series laws, and
fit.h5 written and read back."""

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from granflow.band import Lattice, simulate_point
from granflow.cli import main
from granflow.fitting.classic import centre_law, erf_profile, fit_classic, width_law

R_OUTER, R_SPLIT = 105.0, 85.0
CLASSIC = ["--set", "cell.r_inner=0", "--set", f"cell.r_outer={R_OUTER:g}", "--set",
           f"cell.r_split={R_SPLIT:g}"]
R = np.arange(0.5, R_OUTER, 1.0)  # rings of 1 mm from the axis
Z = 3.0  # the tests' statistical margin, in standard errors


def test_an_erf_profile_with_independent_noise_is_recovered_within_its_errors():
    rng = np.random.default_rng(7)
    truth = np.array([60.0, 12.0, 1.0])
    est, err = [], []
    for _ in range(60):
        y = erf_profile(R, *truth) + rng.normal(0, 0.01, R.size)
        fit = fit_classic(R, y, np.full(R.size, 0.01), R_OUTER, error_floor=0.0)
        assert fit.converged and not fit.dome
        est.append([fit.r_c, fit.width, fit.amplitude])
        err.append([fit.r_c_err, fit.width_err, fit.amplitude_err])
    pulls = (np.array(est) - truth) / np.array(err)
    # honest errors: pulls of mean 0 and spread 1 (60 seeds: the spread within 0.7-1.3)
    assert np.all(np.abs(pulls.mean(axis=0)) < Z / np.sqrt(60))
    assert np.all((0.7 < pulls.std(axis=0, ddof=1)) & (pulls.std(axis=0, ddof=1) < 1.3))


def test_a_surface_that_does_not_shear_is_a_dome_not_a_fit():
    rng = np.random.default_rng(3)
    flat = rng.normal(0, 0.01, R.size)  # the whole surface at rest with the ring
    for err in (np.full(R.size, 0.01), None):
        fit = fit_classic(R, flat, err, R_OUTER, error_floor=0.002)
        assert fit.dome and np.isnan(fit.r_c) and np.isnan(fit.width)
        assert "dome" in fit.message
    # a zone that carries a few per cent of the surface is not a dome
    weak = erf_profile(R, 40.0, 15.0, 0.1) + rng.normal(0, 0.01, R.size)
    fit = fit_classic(R, weak, np.full(R.size, 0.01), R_OUTER, error_floor=0.002)
    assert not fit.dome and fit.amplitude == pytest.approx(0.1, abs=Z * fit.amplitude_err)


def band_fits(h, slips, seeds):
    lat = Lattice(0.0, R_OUTER, h, 4.0, 1.0, 16, R_SPLIT)
    out = []
    for seed in seeds:
        p = simulate_point(lat, slips=slips, transient=500, batches=20, seed=seed)
        out.append(fit_classic(lat.r, p.omega_norm, p.omega_norm_err, R_OUTER,
                               error_floor=0.002, realisation=True))
    return out


@pytest.mark.parametrize("h", [30.0, 50.0])
def test_band_model_profiles_give_r_c_and_w_within_their_stated_errors(h):
    """Twenty realisations (known truth: the fit of a run 25 times longer on its own
    stream): the estimates scatter as their errors say, around the truth."""
    fits = band_fits(h, 4000, range(20))
    (truth,) = band_fits(h, 100_000, [991])
    for name in ("R_c", "W"):
        est, err = np.array([f.value(name) for f in fits]).T
        value, value_err = truth.value(name)
        # the spread over seeds against the stated error: a chi with 19 dof, 3 sigma
        ratio = est.std(ddof=1) / np.median(err)
        assert 1 - Z / np.sqrt(38) < ratio < 1 + Z / np.sqrt(38), (name, ratio)
        # the mean over seeds against the truth, with both their errors
        tol = Z * np.hypot(est.std(ddof=1) / np.sqrt(est.size), value_err)
        assert abs(est.mean() - value) < tol, (name, est.mean(), value, tol)


def test_deep_band_model_profiles_are_domes_and_shallow_ones_are_not():
    shallow, = band_fits(20.0, 4000, [1])
    deep, = band_fits(100.0, 4000, [1])  # H/R_s = 1.2: nearly every band closes below
    assert not shallow.dome and shallow.amplitude > 0.95
    assert deep.dome and np.isnan(deep.r_c)


def test_the_series_laws_recover_their_exponents():
    h = np.array([10.0, 20.0, 30.0, 40.0, 50.0])
    r_c = R_SPLIT * (1 - 0.9 * (h / R_SPLIT) ** 2.5)
    width = 1.5 * h ** (2 / 3)
    rng = np.random.default_rng(5)
    centre = centre_law(h, r_c + rng.normal(0, 0.05, h.size), np.full(h.size, 0.05), R_SPLIT)
    grow = width_law(h, width + rng.normal(0, 0.05, h.size), np.full(h.size, 0.05))
    assert centre.determined and grow.determined
    assert centre.params["alpha"] == pytest.approx(2.5, abs=Z * centre.errors["alpha"])
    assert grow.params["beta"] == pytest.approx(2 / 3, abs=Z * grow.errors["beta"])


def test_granflow_fit_of_a_classic_series_writes_and_reads_back(tmp_path):
    from granflow.io import fit as fit_io

    rng = np.random.default_rng(11)
    specs = []
    for h, r_c, w, a in [(20.0, 81.0, 9.0, 1.0), (40.0, 71.0, 15.0, 1.0),
                         (60.0, 51.0, 22.0, 0.75), (90.0, 40.0, 20.0, 0.0)]:
        y = erf_profile(R, r_c, w, a) + rng.normal(0, 0.003, R.size)
        path = tmp_path / f"h{h:g}.csv"
        pd.DataFrame({"r_mm": R, "omega": 0.15 * y,
                      "omega_err": np.full(R.size, 0.15 * 0.003)}).to_csv(path, index=False)
        specs.append(f"{path}@H={h:g}")
    out = tmp_path / "fit"
    run = CliRunner().invoke(main, ["fit", *specs, *CLASSIC, "--set", "fit.mu_rel=false", "-q",
                                    "-o", str(out)])
    assert run.exit_code == 0, run.output
    assert {p.name for p in out.iterdir()} >= {"fit.h5", "fit.png", "series.png"}
    with h5py.File(out / "fit.h5") as f:
        a = f["classic"].attrs
        np.testing.assert_array_equal(a["dome"], [False, False, False, True])
        assert a["R_c"][1] == pytest.approx(71.0, abs=Z * a["R_c_err"][1])
        assert a["W"][2] == pytest.approx(22.0, abs=Z * a["W_err"][2])
        assert np.isnan(a["R_c"][3])
        assert f["classic/law_r_c"].attrs["n_points"] == 3  # the dome left out
        assert "erf" in f["profiles/000/data"] and "erf" not in f["profiles/003/data"]
        # the contract's /eq3: the zone as Eq. 3's bulk zone, the dome with none
        e = f["eq3"].attrs
        assert list(e["zones"]) == ["bulk", "bulk", "bulk", ""]
        np.testing.assert_array_equal(e["R_w"], a["R_c"])
        np.testing.assert_array_equal(e["xi"], a["W"])
        np.testing.assert_array_equal(e["a_w"][:3], a["amplitude"][:3])
        assert np.isnan(e["a_i"]).all() and np.isnan(e["b_o_err"]).all()
    back = fit_io.read(out / "fit.h5")
    assert [p.fit.dome for p in back.profiles] == [False, False, False, True]
    assert back.profiles[1].fit.r_c == pytest.approx(71.0, abs=1.0)
    assert [law.name for law in back.laws] == ["r_c", "w"]
    # the report of the run folder shows the classic fit's own section
    report = CliRunner().invoke(main, ["report", str(tmp_path), "-o", str(tmp_path / "r"),
                                       "-q"])
    assert report.exit_code == 0, report.output
    page = (tmp_path / "r" / "index.html").read_text()
    assert "Shear zone of the classic cell" in page and "a dome" in page
    assert "src='classic_series.png'" in page


@pytest.mark.usefixtures("lean_stages")  # its figures: the classic series test above
@pytest.mark.slow
def test_mu_rel_of_classic_band_model_profiles_is_recovered(tmp_path):
    """Band-model profiles of the classic cell at known mu_rel (40 000 slips on a stream the
    tables never use), fitted against the classic cell's own tables (the default table, on
    a 4 mm lattice): the truth inside the 95 % interval and within 3 %."""
    cell = [*CLASSIC, "--set", "model.cell_size=4", "--set", "run.cache=off", "-q"]
    sim = tmp_path / "sim"
    run = CliRunner().invoke(main, ["simulate", *cell, "--set", "sweep.mu_rel=[0.5, 1.2]",
                                    "--set", "sweep.fill_height=[45]", "--set",
                                    "model.slips=40000", "--set", "model.seed=77", "-o",
                                    str(sim)])
    assert run.exit_code == 0, run.output
    out = tmp_path / "fit"
    run = CliRunner().invoke(main, ["fit", f"{sim}/simulate.h5@mu_rel=0.5",
                                    f"{sim}/simulate.h5@mu_rel=1.2", *cell, "-o", str(out)])
    assert run.exit_code == 0, run.output
    with h5py.File(out / "fit.h5") as f:
        a = f["mu_rel"].attrs
        # the tables are the classic cell's: a band of the paper's cell would end elsewhere
        assert "mu_rel" in f["profiles/000"] and f["classic"].attrs["r_split"] == R_SPLIT
        for k, truth in enumerate([0.5, 1.2]):
            assert a["identifiable"][k]
            assert a["ci95_low"][k] <= truth <= a["ci95_high"][k]
            assert a["value"][k] == pytest.approx(truth, rel=0.03)


def test_a_classic_fit_given_to_the_phase_diagram_is_refused_in_one_line(tmp_path):
    y = erf_profile(R, 71.0, 15.0)
    csv = tmp_path / "p.csv"
    pd.DataFrame({"r_mm": R, "omega": 0.15 * y}).to_csv(csv, index=False)
    run = CliRunner().invoke(main, ["fit", f"{csv}@H=40", *CLASSIC, "--set",
                                    "fit.mu_rel=false", "-q", "-o", str(tmp_path / "fit")])
    assert run.exit_code == 0, run.output
    run = CliRunner().invoke(main, ["phase-diagram", *CLASSIC, "--fit",
                                    str(tmp_path / "fit" / "fit.h5"), "-q", "-o",
                                    str(tmp_path / "phase")])
    assert run.exit_code == 2 and "classic cell's fit" in run.output, run.output
    assert "Traceback" not in run.output and not (tmp_path / "phase" / "phase.h5").exists()


@pytest.mark.parametrize("h", [55.0, 65.0])
def test_the_amplitude_is_the_share_of_bands_that_reach_the_surface(h):
    """Near the dome transition A < 1: the disc carries the surface at the axis only where
    a band reaches the surface, so A is 1 - the dome share the model counts (independently
    of the profile)."""
    lat = Lattice(0.0, R_OUTER, h, 4.0, 1.0, 16, R_SPLIT)
    p = simulate_point(lat, slips=8000, transient=500, batches=20, seed=4)
    fit = fit_classic(lat.r, p.omega_norm, p.omega_norm_err, R_OUTER, error_floor=0.002,
                      realisation=True)
    assert 0.05 < p.dome_fraction < 0.95  # a point where both are common
    assert abs(fit.amplitude - (1 - p.dome_fraction)) < Z * np.hypot(fit.amplitude_err,
                                                                       p.dome_fraction_err)


def test_the_classic_fit_reads_a_piv_profile_through_its_rings(monkeypatch):
    """A PIV profile (rings of 1 mm from 8 d off the axis, with the response piv.h5 gives)
    of an analytic classic table's profile, read through the rings: with fit.radial_response
    the classic fit compares the model as the rings read it and gives the truth back, as
    fit_mu_rel does with that response; without, it compares the columns' values."""
    from granflow import config
    from granflow.fitting import classic
    from granflow.fitting.mu_rel import DataNoise, ModelTable, fit_mu_rel
    from granflow.fitting.profiles import Profile
    from granflow.fitting.response import RadialResponse
    from granflow.fitting.result import FitItem

    rng = np.random.default_rng(13)
    mus = np.round(np.linspace(0.3, 1.6, 14), 6)
    cols = np.arange(1.0, R_OUTER, 2.0)
    # the zone moves inwards and widens with mu_rel (an analytic stand-in for the model)
    omega = erf_profile(cols[None, :], 80.0 - 6.0 * (mus[:, None] - 0.3),
                        6.0 + 3.0 * (mus[:, None] - 0.3))
    shape = (2, mus.size, cols.size)
    table = ModelTable(45.0, mus, cols, 2.0, np.broadcast_to(omega, shape).copy(),
                       np.full(shape, 1e-4), 20_000, 0,
                       1e-4 * rng.standard_normal((2, mus.size, 100, cols.size)))
    truth = 0.7
    k = int(np.argmin(abs(mus - truth)))
    assert mus[k] == truth
    edges = np.arange(16.0, R_OUTER + 0.5, 1.0)
    resp = RadialResponse(edges[:-1], edges[1:], 0.0, R_OUTER, 0.25, 1.0, 2.0)
    ring_r = 0.5 * (edges[:-1] + edges[1:])
    data = resp.matrix(cols) @ omega[k]
    err = np.full(ring_r.size, 0.002)
    item = FitItem(Profile(ring_r, data, err, "rings.h5", response=resp), 45.0, 0.15, 2.0,
                   2.0)
    monkeypatch.setattr(classic, "mu_rel_tables", lambda *a, **kw: {45.0: table})
    kw = {"error_floor": 0.002, "grain_sampling": 0.08}
    fits = {}
    for on in (True, False):
        cfg = config.load(None, ("cell.r_inner=0", f"cell.r_outer={R_OUTER:g}",
                                 f"cell.r_split={R_SPLIT:g}", "cell.fill_height=45",
                                 f"fit.radial_response={str(on).lower()}"))
        (fits[on],) = classic.fit_classic_items([item], cfg).profiles
        direct = fit_mu_rel(ring_r, data, DataNoise.of(item.profile, 2.0), table,
                            response=resp if on else None, **kw)
        assert fits[on].mu_rel.value == pytest.approx(direct.value, abs=1e-9)
    with_r, without = fits[True].mu_rel, fits[False].mu_rel
    assert with_r.ci_low <= truth <= with_r.ci_high
    assert with_r.chi2_min < without.chi2_min
