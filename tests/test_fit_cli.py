"""`granflow fit` from the command line: contract outputs, series laws, mu_rel recovery on
band-model profiles with known mu_rel, and refusals of bad input."""

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from granflow.cli import main
from granflow.fitting.zones import Eq3

RI, RO, OMEGA = 57.0, 99.0, 0.15
R = np.arange(57.5, 99.0, 1.0)
NO_MU = ["--set", "fit.mu_rel=false", "-q"]


def write_profile(path, params, seed=0, noise=0.003, r=R, with_err=True):
    rng = np.random.default_rng(seed)
    w = params.omega(r, RI, RO) + rng.normal(0, noise, r.size)
    table = {"r_mm": r, "omega": OMEGA * w}
    if with_err:
        table["omega_err"] = np.full(r.size, OMEGA * noise)
    pd.DataFrame(table).to_csv(path, index=False)
    return path


def invoke(*args):
    return CliRunner().invoke(main, ["fit", *map(str, args)])


def test_single_profile_writes_the_contract(tmp_path):
    csv = write_profile(tmp_path / "p.csv", Eq3(a_i=0.1, b_i=0.3, a_w=0.6, r_w=76, xi=9))
    result = invoke(csv, "-o", tmp_path / "out", *NO_MU)
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "out" / "fit.h5") as f:
        eq3 = f["eq3"].attrs
        assert eq3["zones"] == "inner,bulk"
        assert eq3["R_w"] == pytest.approx(76, abs=0.5)
        assert np.isnan(eq3["a_o"]) and np.isnan(eq3["b_o_err"])
        for name in ("a_i", "b_i", "a_w", "R_w", "xi"):
            assert eq3[name + "_err"] > 0
        assert {"value", "ci_low", "ci_high"} <= set(f["mu_rel"].attrs)
        assert f["profiles/000/selection/criterion"].shape == (7,)
        assert "provenance" in f and f.attrs["stage"] == "fit"
        missing = []
        f.visititems(lambda name, obj: missing.append(name)
                     if isinstance(obj, h5py.Dataset) and "units" not in obj.attrs else None)
        assert missing == []
    assert (tmp_path / "out" / "fit.png").stat().st_size > 0


def test_series_recovers_the_scaling_laws(tmp_path):
    # wide zone with xi = 1.2 H^(2/3) and R_w = R_o (1 - (H/R_o)^2)
    specs = []
    for k, h in enumerate([20, 30, 40, 55]):
        p = Eq3(a_w=0.9, r_w=RO * (1 - (h / RO) ** 2), xi=1.2 * h ** (2 / 3))
        specs.append(f"{write_profile(tmp_path / f'h{h}.csv', p, seed=k)}@H={h}")
    result = invoke(*specs, "-o", tmp_path / "out", *NO_MU)
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "out" / "fit.h5") as f:
        assert f["eq3"].attrs["zones"].tolist() == ["bulk"] * 4
        xi = f["series/law_xi_two_thirds"].attrs
        assert xi["c"] == pytest.approx(1.2, abs=3 * xi["c_err"] + 0.01)
        beta = f["series/law_xi_power"].attrs
        assert beta["beta"] == pytest.approx(2 / 3, abs=3 * beta["beta_err"] + 0.01)
        alpha = f["series/law_r_w"].attrs
        assert alpha["alpha"] == pytest.approx(2.0, abs=3 * alpha["alpha_err"] + 0.01)
        assert xi["determined"] and beta["determined"] and alpha["determined"]
        assert not f["series/law_b_o"].attrs["determined"]
        assert "needs at least" in f["series/law_b_o"].attrs["message"]
    table = pd.read_csv(tmp_path / "out" / "series.csv")
    assert list(table["H_mm"]) == [20, 30, 40, 55]
    assert (tmp_path / "out" / "series.png").stat().st_size > 0


@pytest.fixture(scope="module")
def band_profiles(built_once):
    """Band-model profiles at H = 80 mm with known mu_rel, on a stream the fit never uses."""
    def make(out):
        result = CliRunner().invoke(main, [
            "simulate", "-o", str(out), "-q", "--set", "sweep.mu_rel=[0.5, 0.8, 1.1]",
            "--set", "sweep.fill_height=[80]", "--set", "model.slips=100000",
            "--set", "model.seed=99"])
        assert result.exit_code == 0, result.output

    return built_once("fit-band-profiles", make) / "simulate.h5"


@pytest.mark.usefixtures("lean_stages")  # its figures: the contract tests above
@pytest.mark.slow
def test_mu_rel_is_recovered_within_three_percent(band_profiles, tmp_path):
    # the default table (most of this test's CPU): its own noise in mu_rel (table_err) is
    # 0.19 / 0.39 / 1.07 % of 0.5 / 0.8 / 1.1 here; half its slips would put 1.1's at 1.5 %,
    # the 3 % bound at two of its standard errors: its size stays
    truths = [0.5, 0.8, 1.1]
    # three walls: each profile is its own material, with a joint fit of its own
    specs = [f"{band_profiles}@mu_rel={mu},material=m{mu}" for mu in truths]
    result = invoke(*specs, "-o", tmp_path, "-q")
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "fit.h5") as f:
        g = f["mu_rel"].attrs
        value, low, high = g["value"], g["ci_low"], g["ci_high"]
        assert g["identifiable"].all()
        assert np.all(g["ci95_low"] < low) and np.all(g["ci95_high"] > high)
        assert f["profiles/000/mu_rel"].attrs["ci95_low"] == g["ci95_low"][0]
        mus = f["profiles/000/mu_rel/table/mu_rel"][()]
        assert set(np.round(np.linspace(0.3, 1.6, 14), 9)) <= set(np.round(mus, 9))
        assert f["profiles/000/mu_rel/table/omega_norm"].shape == (4, mus.size, 21)
        assert f["mu_rel"].attrs["table_points"].tolist() == [mus.size] * 3
        joint = f["mu_rel_joint"]
        assert sorted(joint) == ["m0.5", "m0.8", "m1.1"]
        for mu, v in zip(truths, value, strict=True):
            j = joint[f"m{mu}"].attrs
            assert j["value"] == pytest.approx(v, abs=2e-3) and j["material"] == f"m{mu}"
            assert np.isnan(j["p_constant"])  # one profile: nothing to test
            assert j["ci95_low"] < j["ci_low"] < j["value"] < j["ci_high"] < j["ci95_high"]
        assert joint.attrs["material"] == "m0.5"  # the first material's, on the group
    for mu, v, lo, hi in zip(truths, value, low, high, strict=True):
        assert abs(v / mu - 1) < 0.03, (mu, v)
        assert lo < v < hi
        assert abs(v - mu) < 3 * 0.5 * (hi - lo), (mu, v, lo, hi)


@pytest.mark.usefixtures("lean_stages")  # its figures: the contract tests above
def test_a_profile_that_does_not_constrain_mu_rel_says_so(tmp_path):
    # all of the surface at rest (the inner route) while the table's mu_rel all give a flow
    r = np.arange(58.0, 99.0, 2.0)
    pd.DataFrame({"r_mm": r, "omega": np.zeros(r.size), "omega_err": np.full(r.size, 0.001)}
                 ).to_csv(tmp_path / "rest.csv", index=False)
    result = invoke(tmp_path / "rest.csv", "-o", tmp_path, "--set", "cell.fill_height=30",
                    "--set", "model.cell_size=4", "--set", "fit.slips=400", "--set",
                    "fit.mu_rel_points=5", "--set", "fit.replicas=2",
                    "--set", "model.transient=100")
    assert result.exit_code == 0, result.output
    assert "not constrained" in result.output
    with h5py.File(tmp_path / "fit.h5") as f:
        assert not f["mu_rel"].attrs["identifiable"]


@pytest.mark.usefixtures("lean_stages")  # its figures: the contract tests above
def test_a_fit_that_does_not_converge_says_so(tmp_path, monkeypatch):
    import granflow.fitting.zones as zones

    real = zones.least_squares

    def failing(*args, **kwargs):
        res = real(*args, **kwargs)
        res.status = 0
        res.message = "the maximum number of function evaluations is exceeded"
        return res

    monkeypatch.setattr(zones, "least_squares", failing)
    csv = write_profile(tmp_path / "p.csv", Eq3(a_w=0.9, r_w=80, xi=8))
    result = invoke(csv, "-o", tmp_path / "out", "--set", "fit.mu_rel=false")
    assert result.exit_code == 0, result.output
    assert "did not converge" in result.output
    with h5py.File(tmp_path / "out" / "fit.h5") as f:
        assert not f["eq3"].attrs["converged"]
        assert np.isnan(f["eq3"].attrs["R_w"])


def _bad_tables(tmp_path):
    good = {"r_mm": R, "omega": OMEGA * np.linspace(1, 0, R.size),
            "omega_err": np.full(R.size, 1e-3)}
    cases = {}

    def case(name, **change):
        table = {**good, **change}
        path = tmp_path / f"{name}.csv"
        pd.DataFrame(table).to_csv(path, index=False)
        cases[name] = path

    omega_nan = good["omega"].copy()
    omega_nan[5] = np.nan
    case("nan", omega=omega_nan)
    omega_inf = good["omega"].copy()
    omega_inf[3] = np.inf
    case("inf", omega=omega_inf)
    case("outside", r_mm=R + 5)
    case("decreasing", r_mm=R[::-1].copy())
    case("negative_err", omega_err=-good["omega_err"])
    pd.DataFrame({"r_mm": R[:5], "omega": good["omega"][:5]}).to_csv(tmp_path / "few.csv",
                                                                        index=False)
    cases["few"] = tmp_path / "few.csv"
    pd.DataFrame({"radius": R, "omega": good["omega"]}).to_csv(tmp_path / "col.csv",
                                                               index=False)
    cases["missing_column"] = tmp_path / "col.csv"
    case("backwards", omega=-good["omega"])  # a clockwise drive read with the wrong sign
    (tmp_path / "garbage.h5").write_bytes(b"\x00\x01not hdf5" * 10)
    cases["unreadable"] = tmp_path / "garbage.h5"
    cases["missing"] = tmp_path / "nope.csv"
    return cases


EXPECT = {"nan": "NaN", "inf": "infinite", "outside": "outside the gap",
          "decreasing": "increasing", "negative_err": "negative", "few": "fewer than",
          "missing_column": "missing column", "unreadable": "not a readable HDF5",
          "missing": "no such",
          "backwards": "omega turns against the drive (down to -1 Omega"}


@pytest.mark.parametrize("name", list(EXPECT))
def test_bad_profiles_are_refused_with_one_line(tmp_path, name):
    path = _bad_tables(tmp_path)[name]
    result = invoke(path, "-o", tmp_path / "out", *NO_MU)
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and EXPECT[name] in lines[0], result.output
    assert not (tmp_path / "out" / "fit.h5").exists()


@pytest.mark.parametrize("spec", ["@H=abc", "@X=3", "@H=-5", "@H"])
def test_bad_per_file_settings_are_refused(tmp_path, spec):
    csv = write_profile(tmp_path / "p.csv", Eq3(a_w=0.9, r_w=80, xi=8))
    result = invoke(f"{csv}{spec}", "-o", tmp_path / "out", *NO_MU)
    assert result.exit_code == 2, result.output
    assert not (tmp_path / "out" / "fit.h5").exists()


def test_no_profile_is_bad_usage(tmp_path):
    result = invoke("-o", tmp_path, *NO_MU)
    assert result.exit_code == 2


@pytest.mark.usefixtures("lean_stages")  # its figures: the contract tests above
@pytest.mark.parametrize(("profile_slips", "table_noise", "sized"),
                         [(300, 0.5, True), (300, 0.0, False), (200_000, 0.5, False)])
def test_the_table_is_sized_by_the_profile_noise(tmp_path, profile_slips, table_noise, sized):
    from granflow.band import Lattice, simulate_point

    lat = Lattice(RI, RO, 40.0, 4.0, 0.7, 16)
    p = simulate_point(lat, slips=profile_slips, transient=100, batches=20, seed=12)
    csv = tmp_path / "p.csv"
    pd.DataFrame({"r_mm": lat.r, "omega": OMEGA * p.omega_norm,
                  "omega_err": OMEGA * p.omega_norm_err}).to_csv(csv, index=False)
    result = invoke(f"{csv}@H=40", "-o", tmp_path / "out", "--set", "model.cell_size=4",
                    "--set", "fit.slips=8000", "--set", "fit.mu_rel_points=6", "--set",
                    f"fit.table_noise={table_noise}", "--set", "run.cache=off", "-q")
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "out" / "fit.h5") as f:
        slips = f["mu_rel"].attrs["slips_per_run"]
        assert f["profiles/000/mu_rel/table"].attrs["slips"] == slips
    assert (slips < 8000) == sized and slips in (2000, 4000, 8000)


@pytest.mark.usefixtures("lean_stages")  # its figures: the contract tests above
def test_a_focused_table_runs_part_of_the_range_and_says_which(tmp_path):
    from granflow.band import Lattice, simulate_point

    lat = Lattice(RI, RO, 40.0, 4.0, 0.9, 16)
    p = simulate_point(lat, slips=20_000, transient=100, batches=20, seed=13)
    csv = tmp_path / "p.csv"
    pd.DataFrame({"r_mm": lat.r, "omega": OMEGA * p.omega_norm,
                  "omega_err": OMEGA * p.omega_norm_err}).to_csv(csv, index=False)
    tables = {}
    for focus in (0.0, 0.1):
        out = tmp_path / f"out{focus}"
        result = invoke(f"{csv}@H=40", "-o", out, "--set", "model.cell_size=4", "--set",
                        "fit.slips=4000", "--set", f"fit.table_focus={focus}", "-q")
        assert result.exit_code == 0, result.output
        with h5py.File(out / "fit.h5") as f:
            a = f["mu_rel"].attrs
            mus = f["profiles/000/mu_rel/table/mu_rel"][()]
            assert a["table_focus"] == focus
            assert (a["table_low"], a["table_high"]) == (mus[0], mus[-1])
            assert mus[0] <= a["ci95_low"] < a["ci95_high"] <= mus[-1]
            tables[focus] = mus, f["profiles/000/mu_rel/table/omega_norm"][()]
    (whole, whole_omega), (part, part_omega) = tables[0.0], tables[0.1]
    assert part.size < whole.size and np.isin(part, whole).all()
    # the same runs as the whole table's, bit for bit
    assert np.array_equal(part_omega, whole_omega[:, np.isin(whole, part)])


@pytest.mark.parametrize("value", ["-0.1", "11"])
def test_a_table_focus_out_of_range_is_refused(tmp_path, value):
    result = invoke(write_profile(tmp_path / "p.csv", Eq3(a_w=0.9, r_w=80, xi=8)), "-o",
                    tmp_path / "out", "--set", f"fit.table_focus={value}", "-q")
    assert result.exit_code == 2, result.output
    assert not (tmp_path / "out" / "fit.h5").exists()
