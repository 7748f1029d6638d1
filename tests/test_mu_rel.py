"""mu_rel intervals hold the truth as often as they claim (coverage on fixed seeds), one
mu_rel per material, and the pieces of the likelihood (granflow.fitting.mu_rel).

A coarse lattice (4 mm cells) keeps the runs to seconds; the likelihood is the same as on
the default lattice (benchmarks/mu_rel_coverage.py measures that one)."""

import functools

import numpy as np
import pytest
from model_results import assert_same
from scipy.stats import binom

from granflow import config
from granflow.band import Lattice, simulate_seeded
from granflow.executor import ThreadExecutor
from granflow.fitting.mu_rel import (
    DELTA_CHI2,
    DataNoise,
    ModelTable,
    MuRelFit,
    beyond_covariance,
    data_error,
    fit_mu_rel,
    joint_mu_rel,
    model_tables,
    refinement_points,
    shared_shift,
    shrunk_correlation,
    table_error,
    table_slips,
    widened,
)

CELL, SLIPS = 4.0, 4000


def runs(items, slips):
    task = functools.partial(simulate_seeded, slips=slips, transient=200, batches=20)
    return ThreadExecutor(2).map(task, items, cost=lambda run: run[0].n_nodes)


@functools.cache
def table(h: float):
    """The table `granflow fit` builds (refined where the profile moves fast)."""
    cfg = config.load(None, (f"model.cell_size={CELL}", f"fit.slips={SLIPS}",
                             "model.transient=200"))
    return model_tables(cfg, [h], ThreadExecutor(2))[h]


def pseudo(mus, h, slips, first_seed):
    """Band-model profiles at the given mu_rel, each on a stream the table never uses."""
    items = [(Lattice(57.0, 99.0, h, CELL, float(mu), 16), first_seed + k)
             for k, mu in enumerate(mus)]
    return runs(items, slips)


def fit(p, h):
    return fit_mu_rel(p.lattice.r, p.omega_norm, DataNoise(realisation=p.omega_norm_err),
                      table(h))


@pytest.mark.slow
def test_intervals_hold_the_truth_as_often_as_they_claim():
    rng = np.random.default_rng(5)
    n = 48
    hits68 = hits95 = 0
    for h in (40.0, 80.0):
        mus = rng.uniform(0.4, 1.1, n // 2)
        for mu, p in zip(mus, pseudo(mus, h, 2 * SLIPS, 7000 + int(h)), strict=True):
            f = fit(p, h)
            hits68 += f.ci_low <= mu <= f.ci_high
            hits95 += f.ci95_low <= mu <= f.ci95_high
    # the coverage of n independent intervals is binomial: accept what a correct 68 % (95 %)
    # interval gives in 99.7 % of such studies
    assert binom.ppf(0.0015, n, 0.68) <= hits68 <= binom.ppf(0.9985, n, 0.68), hits68
    assert hits95 >= binom.ppf(0.0015, n, 0.95), hits95


def own_error(p):
    return data_error(p.lattice.r, p.omega_norm, DataNoise(realisation=p.omega_norm_err),
                      p.lattice.r, p.lattice.dr, config.SCHEMA["zones"]["error_floor"].default)


def test_a_table_is_sized_by_the_most_precise_profile_and_never_beyond_fit_slips():
    cfg = config.load(None, ("fit.slips=20000", "fit.replicas=4", "fit.table_noise=0.5"))
    # the pooled table's largest error 1.35 / sqrt(4 * slips) against half the profile's
    assert table_slips([0.02], cfg) == 5000  # needs 4556
    assert table_slips([0.014], cfg) == 10000  # needs 9298
    assert table_slips([0.02, 0.009], cfg) == 20000  # the precise one decides
    assert table_slips([0.001], cfg) == 20000  # more would be needed: capped
    assert table_slips([0.05], cfg.updated({"fit.table_noise": 0.0})) == 20000
    assert table_slips([0.05], config.load()) == config.load().fit.slips  # off by default


def test_the_profile_error_is_its_noisiest_columns():
    lat = Lattice(57.0, 99.0, 40.0, 2.0, 0.8, 16)
    p = runs([(lat, 31)], 3000)[0]
    total = np.hypot(p.omega_norm_err, config.SCHEMA["zones"]["error_floor"].default)
    assert own_error(p) == pytest.approx(np.quantile(total, 0.9), rel=1e-12)
    assert np.median(total) < own_error(p) <= total.max()


def test_a_sized_table_is_as_precise_as_it_promises():
    """The rule's constant against the model: a table sized for a noisy profile has, at
    that profile's mu_rel, a pooled error within fit.table_noise of the profile's own."""
    h, mu = 40.0, 0.6
    lat = Lattice(57.0, 99.0, h, 2.0, mu, 16)
    data = runs([(lat, 41)], 1500)[0]
    cfg = config.load(None, ("fit.slips=20000", "fit.replicas=4", "fit.table_noise=0.5"))
    slips = table_slips([own_error(data)], cfg)
    assert slips < 20000
    replicas = runs([(lat, cfg.model.seed + q) for q in range(4)], slips)
    pooled = np.sqrt(sum(r.omega_norm_err**2 for r in replicas)) / 4
    assert pooled.max() <= cfg.fit.table_noise * own_error(data)


@pytest.mark.slow
def test_noisy_profiles_with_the_table_sized_to_them_keep_their_coverage():
    """1 000-slip profiles, each fitted alone as `granflow fit` would: with the table the
    rule sizes to it at fit.table_noise = 0.5 (a half or a quarter of fit.slips for most);
    their intervals must hold the truth as often as they claim. (They do, within this
    band, at 29 and 43 of 48 where the full table gives 34 and 46: docs/fit.md.)"""
    rng = np.random.default_rng(6)
    n = 48
    cfg = config.load(None, (f"model.cell_size={CELL}", f"fit.slips={4 * SLIPS}",
                             "model.transient=200", "fit.table_noise=0.5"))
    hits68 = hits95 = smaller = 0
    for h in (40.0, 80.0):
        mus = rng.uniform(0.4, 1.1, n // 2)
        cases = pseudo(mus, h, SLIPS // 4, 8000 + int(h))
        sizes = [table_slips([own_error(p)], cfg) for p in cases]
        smaller += sum(s < 4 * SLIPS for s in sizes)
        tables = {s: model_tables(cfg, [h], ThreadExecutor(2), slips={h: s})[h]
                  for s in set(sizes)}
        for mu, p, s in zip(mus, cases, sizes, strict=True):
            f = fit_mu_rel(p.lattice.r, p.omega_norm,
                           DataNoise(realisation=p.omega_norm_err), tables[s])
            hits68 += f.ci_low <= mu <= f.ci_high
            hits95 += f.ci95_low <= mu <= f.ci95_high
    assert smaller >= 0.75 * n, smaller
    assert binom.ppf(0.0015, n, 0.68) <= hits68 <= binom.ppf(0.9985, n, 0.68), hits68
    assert hits95 >= binom.ppf(0.0015, n, 0.95), hits95


def test_one_material_at_several_heights_shares_one_mu_rel_and_another_is_caught():
    hs = (40.0, 60.0, 80.0)
    same = [fit(pseudo([0.7], h, 4 * SLIPS, 9100 + int(h))[0], h) for h in hs]
    joint = joint_mu_rel("a", [0, 1, 2], same, list(hs))
    assert joint.ci_low <= 0.7 <= joint.ci_high or abs(joint.value - 0.7) < 0.03
    assert joint.p_constant > 0.01
    # the joint interval is narrower than any member's
    assert joint.ci_high - joint.ci_low < min(f.ci_high - f.ci_low for f in same)
    other = fit(pseudo([1.3], 60.0, 4 * SLIPS, 9300)[0], 60.0)
    mixed = joint_mu_rel("a", [0, 1, 2, 3], [*same, other], [*hs, 60.0])
    assert mixed.p_constant < 0.01
    assert int(np.nanargmax(np.abs(mixed.pulls))) == 3


def test_the_table_measures_the_band_models_correlation_along_r():
    t = table(60.0)
    rho, dof = t.correlation(0.8, t.r)
    assert dof == 3 * 4 * 19  # three table points, four runs of 20 batches each
    assert np.allclose(np.diag(rho), 1.0) and np.allclose(rho, rho.T)
    # neighbouring columns share most of their bands: strongly correlated, and more so than
    # far columns
    inner = np.diag(rho, 1)[2:-2]
    assert inner.mean() > 0.6
    assert inner.mean() > np.abs(np.diag(rho, 5)).mean()


def test_shrunk_correlation_keeps_what_the_subsets_show_and_drops_what_they_cannot():
    rng = np.random.default_rng(3)
    independent = rng.standard_normal((8, 20))
    rho = shrunk_correlation(independent)
    assert np.abs(rho[~np.eye(20, dtype=bool)]).max() < 0.2
    common = rng.standard_normal((8, 1)) + 0.2 * rng.standard_normal((8, 20))  # rho 0.96
    rho = shrunk_correlation(common)
    off = ~np.eye(20, dtype=bool)
    sample = np.corrcoef(common.T)[off]
    # shrunk towards 0, never past it, and a strong correlation stays strong
    assert np.all(rho[off] <= sample + 1e-12) and rho[off].mean() > 0.5


def front_table(mus, err):
    """A table whose profile is an edge moving outwards as mu_rel falls, fast below 0.6."""
    r = np.arange(58.0, 99.0, 2.0)
    edge = 60.0 + 30.0 * np.exp(-(np.asarray(mus) - 0.3) / 0.15)
    omega = 0.5 * (1 - np.tanh((r[None, :] - edge[:, None]) / 3.0))
    shape = (1, len(mus), r.size)
    return ModelTable(80.0, np.asarray(mus, float), r, 2.0, omega.reshape(shape),
                      np.full(shape, err), 1000, 0, np.zeros(shape[:2] + (2, r.size)))


def test_a_tables_surrogates_are_built_once_and_fit_as_fresh_ones_do():
    """Every profile fitted against one table shares its splines (ModelTable.surrogate):
    the fits are bit for bit those against a fresh copy of the table, at each error floor
    (a floor is part of the splines' weights: its own surrogates)."""
    rng = np.random.default_rng(8)
    mus = np.linspace(0.3, 1.6, 14)
    front = front_table(mus, 0.01).omega_norm[0][:, ::3]  # every third column: 7
    shape = (2, *front.shape)
    fields = dict(fill_height=80.0, mu_rel=mus, r=np.arange(58.0, 99.0, 6.0), cell_size=6.0,
                  omega_norm=front + 0.01 * rng.standard_normal(shape),
                  omega_norm_err=np.full(shape, 0.01), slips=1000, seed=0,
                  batches=0.045 * rng.standard_normal((2, mus.size, 20, front.shape[1])))
    shared = ModelTable(**fields)
    data = front[int(np.argmin(np.abs(mus - 0.8)))]
    noise = DataNoise(measurement=np.full(data.size, 0.005))
    for floor, seed in ((0.002, 1), (0.002, 2), (0.01, 1)):
        profile = data + 0.005 * np.random.default_rng(seed).standard_normal(data.size)
        once = fit_mu_rel(shared.r, profile, noise, shared, error_floor=floor)
        fresh = fit_mu_rel(shared.r, profile, noise, ModelTable(**fields), error_floor=floor)
        assert_same(once, fresh)
    assert shared.surrogate(None, 0.002) is shared.surrogate(None, 0.002)
    assert shared.surrogate(0, 0.002) is not shared.surrogate(0, 0.01)
    assert shared.surrogate(0, 0.002) is not shared.surrogate(1, 0.002)


def test_the_table_is_refined_where_the_profile_moves_and_only_there():
    mus = np.linspace(0.3, 1.6, 14)
    t = front_table(mus, 1e-4)
    mean = t.omega_norm[0]
    jump = np.abs(np.diff(mean, axis=0)).max(axis=1)
    new = refinement_points(t, 0.08)
    assert np.allclose(new, 0.5 * (mus[:-1] + mus[1:])[jump > 0.08])
    assert 0 < new.size < mus.size - 1 and new.max() < 0.9  # the fast end only
    assert refinement_points(t, 0.0).size == 0
    # a jump within 3 standard errors of the table's noise is not refined for it
    noisy = jump.max() / (3 * np.sqrt(2)) * 1.01
    assert refinement_points(front_table(mus, noisy), 0.08).size == 0
    assert refinement_points(front_table(mus, 0.9 * noisy), 0.08).size > 0


def test_refined_tables_leave_no_jump_above_the_step_but_at_the_finest_gap():
    t = table(60.0)
    start = np.linspace(0.3, 1.6, 14)
    assert set(np.round(start, 9)) <= set(np.round(t.mu_rel, 9))
    assert t.mu_rel.size > start.size and np.all(np.diff(t.mu_rel) > 0)
    mean, err = t.pooled()
    jump = np.abs(np.diff(mean, axis=0))
    wide = ((jump > 0.08) & (jump > 3 * np.hypot(err[1:], err[:-1]))).any(axis=1)
    finest = (start[1] - start[0]) / 8
    assert np.allclose(np.diff(t.mu_rel)[wide], finest)


def parabola_fit(value, sigma, noise, noise_cov=0.0):
    """A MuRelFit whose chi^2 is the parabola ((mu - value) / sigma)^2, whose table's
    noise in mu_rel is `noise`, `noise_cov` of it in the covariance (so in sigma)
    already; its intervals as fit_mu_rel forms them."""
    grid = np.linspace(0.3, 1.6, 2001)
    added = beyond_covariance(noise, noise_cov)
    ci = {level: widened(value, value - np.sqrt(d) * sigma, value + np.sqrt(d) * sigma,
                         added, level) for level, d in DELTA_CHI2.items()}
    return MuRelFit(value, *ci[68], *ci[95], 0.0, 20, 1.0, np.full(4, value), True, "",
                    grid, ((grid - value) / sigma) ** 2, grid[:1], grid[:1], None, grid[:1],
                    grid[:1], noise, noise_cov, value - sigma, value + sigma, value - 1.96 * sigma,
                    value + 1.96 * sigma)


def test_the_tables_noise_is_the_replicas_spread_beyond_the_covariance_on_each_side():
    values = np.array([0.80, 0.84, 0.78, 0.82])
    s = np.std(values, ddof=1) / 2
    assert table_error(values) == pytest.approx(s, rel=1e-12)
    assert np.isnan(table_error(values[:1]))
    low, high = widened(0.8, 0.79, 0.83, s, 68)
    assert (0.8 - low, high - 0.8) == pytest.approx((np.hypot(0.01, s), np.hypot(0.03, s)))
    low, high = widened(0.8, 0.79, 0.83, s, 95)
    assert high - 0.8 == pytest.approx(np.hypot(0.03, 1.96 * s), rel=1e-3)
    assert np.isnan(widened(0.8, np.nan, 0.83, s, 68)[0])
    # only what the covariance does not carry already is added
    assert beyond_covariance(0.05, 0.03) == pytest.approx(0.04)
    assert beyond_covariance(0.02, 0.03) == 0.0
    assert np.isnan(beyond_covariance(float("nan"), 0.01))


def test_a_shared_shift_widens_a_parabola_by_its_noise_in_quadrature():
    grid = np.linspace(0.3, 1.6, 2001)
    curve = ((grid - 0.9) / 0.02) ** 2
    shifted = shared_shift(grid, curve, 0.015)
    exact = (grid - 0.9) ** 2 / (0.02**2 + 0.015**2)
    near = np.abs(grid - 0.9) < 0.1
    assert np.allclose(shifted[near], exact[near], atol=2e-3 * exact[near].max())
    assert shared_shift(grid, curve, float("nan")) is curve


def test_recordings_at_one_height_do_not_average_their_tables_noise_down():
    """n profiles of chi^2 variance sigma^2 (c^2 of it the table's, as the covariance
    carries it) sharing one table of noise s in mu_rel: the joint variance is
    (sigma^2 - c^2) / n + s^2 (the table's noise is common to them); n profiles at n
    heights, each its own table: (sigma^2 - c^2 + s^2) / n."""
    sigma, s, c, n = 0.02, 0.015, 0.01, 4
    fits = [parabola_fit(0.9, sigma, s, c) for _ in range(n)]
    one_table = joint_mu_rel("a", list(range(n)), fits, [60.0] * n)
    half = 0.5 * (one_table.ci_high - one_table.ci_low)
    assert half == pytest.approx(np.sqrt((sigma**2 - c**2) / n + s**2), rel=0.01)
    assert 0.5 * (one_table.ci_data_high - one_table.ci_data_low) == pytest.approx(
        sigma / np.sqrt(n), rel=0.01)
    assert np.allclose(one_table.table_err, np.sqrt(s**2 - c**2 / n))
    heights = joint_mu_rel("a", list(range(n)), fits, [30.0, 45.0, 60.0, 75.0])
    half = 0.5 * (heights.ci_high - heights.ci_low)
    assert half == pytest.approx(np.sqrt((sigma**2 - c**2 + s**2) / n), rel=0.01)
    # one profile alone: the joint interval is its own
    alone = joint_mu_rel("a", [0], fits[:1], [60.0])
    assert (alone.ci_low, alone.ci_high) == pytest.approx((fits[0].ci_low, fits[0].ci_high),
                                                          abs=2e-4)


def test_the_constancy_test_counts_the_tables_noise_where_it_differs():
    """Two profiles 0.05 apart (data error 0.02 each, table noise 0.02): at one H they share
    the table's shift, which cannot reconcile them (chi^2 = 0.05^2 / (2 * 0.02^2)); at two
    H their tables are independent (chi^2 = 0.05^2 / (2 * (0.02^2 + 0.02^2)))."""
    from scipy.stats import chi2

    fits = [parabola_fit(0.85, 0.02, 0.02), parabola_fit(0.90, 0.02, 0.02)]
    same = joint_mu_rel("a", [0, 1], fits, [60.0, 60.0])
    apart = joint_mu_rel("a", [0, 1], fits, [45.0, 60.0])
    assert same.p_constant == pytest.approx(chi2.sf(0.05**2 / (2 * 0.02**2), 1), rel=0.02)
    assert apart.p_constant == pytest.approx(chi2.sf(0.05**2 / (4 * 0.02**2), 1), rel=0.02)
    assert same.value == pytest.approx(0.875, abs=1e-3)


@pytest.mark.slow
def test_intervals_with_the_tables_noise_hold_the_truth_where_that_noise_dominates():
    """Profiles of 32 000 slips against tables of 4 x 1 000 (the table's noise in mu_rel
    0.5-1 times the chi^2 interval's half-width), each case with a table of its own (model.seed):
    the cases are independent, so the coverage is binomial. The intervals with the table's
    noise beyond the covariance hold the truth at the nominal rate. (On this lattice the
    covariance carries most of that noise already, a median share of 0.8 of the interval's
    variance, and the intervals of chi^2 alone do not under-cover here: 45 of 60 at 68 %;
    on the default lattice they do, docs/fit.md.)"""
    rng = np.random.default_rng(12)
    n = 40
    hits68 = hits95 = 0
    for k in range(n):
        h = (40.0, 80.0)[k % 2]
        cfg = config.load(None, (f"model.cell_size={CELL}", "fit.slips=1000",
                                 "model.transient=200", f"model.seed={3000 + 10 * k}",
                                 "run.cache=off"))
        tab = model_tables(cfg, [h], ThreadExecutor(1))[h]
        mu = float(rng.uniform(0.4, 1.1))
        p = pseudo([mu], h, 32 * 1000, 600_000 + k)[0]
        f = fit_mu_rel(p.lattice.r, p.omega_norm, DataNoise(realisation=p.omega_norm_err),
                       tab)
        assert 0 <= f.table_err_cov <= 0.5 * (f.ci_data_high - f.ci_data_low) + 1e-12
        assert f.ci_low <= f.ci_data_low and f.ci_high >= f.ci_data_high
        hits68 += f.ci_low <= mu <= f.ci_high
        hits95 += f.ci95_low <= mu <= f.ci95_high
    assert binom.ppf(0.0015, n, 0.68) <= hits68 <= binom.ppf(0.9985, n, 0.68), hits68
    assert hits95 >= binom.ppf(0.0015, n, 0.95), hits95


def test_focused_points_cover_the_interval_and_its_margin():
    from granflow.fitting.mu_rel import focused_points

    base = np.linspace(0.3, 1.6, 14)
    kept = focused_points(base, 0.44, 0.47, 0.1)
    assert kept[0] <= 0.34 and kept[-1] >= 0.57  # the margin, bracketed by grid values
    assert np.isin(kept, base).all() and kept.size == 5  # 0.3 .. 0.7: the spline's 5
    kept = focused_points(base, 0.93, 1.02, 0.1)
    assert kept[0] == pytest.approx(0.8) and kept[-1] == pytest.approx(1.2)
    assert focused_points(base, -np.inf, 0.5, 0.1)[0] == base[0]
    assert focused_points(base, 1.5, np.inf, 0.1)[-1] == base[-1]
    assert focused_points(base, 1.58, 1.59, 0.1).size == 5


@pytest.mark.slow
def test_a_focused_table_never_loses_the_truths_region():
    """Profiles of known mu_rel at several H, each fitted alone with the table focused on
    it (fit.table_focus = 0.1): the focused table's range holds the truth and the whole
    table's 95 % interval, its runs are the whole table's, its intervals hold the truth as
    often as a 68 % interval may, and its values move by a part of their half-width (the
    table's noise through a spline over fewer values: 0.25 on average here, docs/fit.md)."""
    cfg = config.load(None, (f"model.cell_size={CELL}", f"fit.slips={SLIPS}",
                             "model.transient=200", "fit.table_focus=0.1"))
    shifts, hits = [], 0
    mus = (0.4, 0.55, 0.75, 0.95, 1.2, 1.45)
    for h in (40.0, 60.0, 80.0):
        whole = table(h)
        for mu, p in zip(mus, pseudo(mus, h, 4 * SLIPS, 9500 + int(h)), strict=True):
            full = fit(p, h)

            def locate(tables, p=p, h=h):
                f = fit_mu_rel(p.lattice.r, p.omega_norm,
                               DataNoise(realisation=p.omega_norm_err), tables[h])
                return {h: (np.nan_to_num(f.ci95_low, nan=-np.inf),
                            np.nan_to_num(f.ci95_high, nan=np.inf))}

            part = model_tables(cfg, [h], ThreadExecutor(2), locate=locate)[h]
            assert part.mu_rel[0] <= np.nan_to_num(full.ci95_low, nan=whole.mu_rel[0])
            assert part.mu_rel[-1] >= np.nan_to_num(full.ci95_high, nan=whole.mu_rel[-1])
            assert part.mu_rel[0] <= mu <= part.mu_rel[-1]
            kept = np.isin(whole.mu_rel, part.mu_rel)
            assert kept.sum() == part.mu_rel.size < whole.mu_rel.size
            assert np.array_equal(whole.omega_norm[:, kept], part.omega_norm)
            focused = fit_mu_rel(p.lattice.r, p.omega_norm,
                                 DataNoise(realisation=p.omega_norm_err), part)
            hits += focused.ci_low <= mu <= focused.ci_high
            if full.identifiable:
                shifts.append((focused.value - full.value) / (0.5 * (full.ci_high
                                                                     - full.ci_low)))
    n = len(mus) * 3
    assert binom.ppf(0.0015, n, 0.68) <= hits <= binom.ppf(0.9985, n, 0.68), hits
    assert len(shifts) >= 12 and np.abs(shifts).mean() < 0.5, shifts
