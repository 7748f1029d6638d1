"""mu_rel from a profile: the single-parameter fit of the band model at the profile's H.

The model is stochastic, so its misfit is never minimised slip by slip. Instead:

1. a table: the band model at `points` values of mu_rel across a range, in replicas on
   independent streams; within a replica every mu_rel has the same stream (common random
   numbers: neighbouring mu_rel see the same strengths, so the table's noise is smooth in
   mu_rel rather than jumping from value to value), refined where the profile moves by
   more than fit.mu_rel_step between neighbouring values (refinement_points);
2. a surrogate: at every lattice column a smoothing spline through the pooled table in
   mu_rel (penalty chosen by generalised cross-validation), weighted by the table's errors;
3. the misfit chi^2(mu) = r^T C^-1 r of the residual between the measured profile
   (averaged onto the lattice columns) and the surrogate, with the residual's full
   covariance C: the measurement's own (independent rings, or the correlation its time
   subsets show), the realisation noise of the measured profile and of the table (a
   band-model profile is a cumulative distribution of band ends: neighbouring columns share
   bands; the correlation is measured from the table's batches), and the error floor;
4. 68 % and 95 % intervals where chi^2 rises by 1 and 3.84 (times chi^2/dof where the
   model does not describe the data within their errors), widened by the table's noise in
   mu_rel as the table's own replicas measure it (table_error), beyond the part the
   covariance carries already (beyond_covariance). docs/fit.md gives the
   coverage these intervals were measured to have (benchmarks/mu_rel_coverage.py,
   classic_mu_rel.py, recording_coverage.py).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.optimize import brentq, minimize_scalar

from granflow.band import ERROR_PER_SLIP, Lattice, PointResult, recorded_slips, simulate_point
from granflow.band.cache import ResultCache
from granflow.config import SCHEMA
from granflow.fitting.response import RadialResponse
from granflow.fitting.smoothing import smoothing_spline

log = logging.getLogger(__name__)

if TYPE_CHECKING:
    from granflow.config import Config
    from granflow.executor import Executor


@dataclass
class ModelTable:
    """The band model at `mu_rel` (M values), in R replicas on independent streams
    (seed, seed + 1, ...), every replica with common random numbers across mu_rel."""

    fill_height: float
    mu_rel: np.ndarray  # (M,)
    r: np.ndarray  # (N,) column centres, mm
    cell_size: float
    omega_norm: np.ndarray  # (R, M, N)
    omega_norm_err: np.ndarray  # (R, M, N)
    slips: int  # per replica and point
    seed: int
    batches: np.ndarray | None  # (R, M, B, N): omega/Omega of each batch of each run (None:
    # read from a fit.h5, which does not keep them)
    cached_runs: int = 0  # of its R * M runs, those read from the result cache

    def pooled(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean over the replicas and its standard error."""
        n = self.omega_norm.shape[0]
        return (self.omega_norm.mean(axis=0),
                np.sqrt((self.omega_norm_err**2).sum(axis=0)) / n)

    def surrogate(self, replica: int | None, error_floor: float) -> Surrogate:
        """The surrogate through the pooled table (replica None) or through one replica,
        built once per table and error floor: every profile fitted against this table
        (the recordings of one H, a coverage study's cases) shares its splines."""
        built = self.__dict__.setdefault("_surrogates", {})  # not a field: not compared
        key = (replica, error_floor)
        if key not in built:
            mean, err = self.pooled() if replica is None else (
                self.omega_norm[replica], self.omega_norm_err[replica])
            built[key] = Surrogate(self.mu_rel, self.r, mean, err, error_floor)
        return built[key]

    def correlation(self, mu: float, at: np.ndarray, nearest: int = 3
                    ) -> tuple[np.ndarray, int]:
        """The correlation along r of the band model's realisation noise near `mu`, at the
        radii `at`, and the degrees of freedom it was estimated with: the batches of the
        `nearest` table points, each run centred on its own mean.

        Measured, not modelled: a profile is a cumulative distribution of band ends, but
        successive bands end near each other, so the batches' correlation reaches much
        further along r than independent band ends would give (docs/fit.md)."""
        near = np.sort(np.argsort(np.abs(self.mu_rel - mu))[:nearest])
        b = self.batches[:, near]  # (R, n, B, N)
        dev = b - b.mean(axis=2, keepdims=True)
        dev = dev.reshape(-1, dev.shape[-1])
        dev = np.stack([np.interp(at, self.r, row) for row in dev])
        dof = dev.shape[0] - self.batches.shape[0] * near.size
        cov = dev.T @ dev / dof
        sd = np.sqrt(np.diag(cov))
        sd[sd == 0] = np.inf  # a column every band passes: no noise, no correlation
        rho = cov / np.outer(sd, sd)
        np.fill_diagonal(rho, 1.0)
        return rho, dof


@dataclass
class MuRelFit:
    value: float
    ci_low: float  # 68 % interval, the table's noise in mu_rel included (table_err)
    ci_high: float
    ci95_low: float
    ci95_high: float
    chi2_min: float
    dof: int
    birge: float  # sqrt of the factor the intervals were widened by
    replica_values: np.ndarray  # mu_rel fitted to each replica alone (a check of the table)
    identifiable: bool
    message: str
    mu_grid: np.ndarray  # fine grid the misfit was evaluated on
    chi2_grid: np.ndarray
    r: np.ndarray  # radii compared
    data: np.ndarray
    data_err: np.ndarray | None  # None: read from a fit.h5, which does not keep it
    model: np.ndarray  # surrogate at the best mu_rel
    model_err: np.ndarray
    table_err: float  # the table's noise in mu_rel (table_error)
    table_err_cov: float  # the part of it the covariance carries: the rest is in ci_* above
    ci_data_low: float  # the intervals of chi^2 alone, without the table's noise beyond
    # the covariance (beyond_covariance)
    ci_data_high: float
    ci95_data_low: float
    ci95_data_high: float

    def summary(self) -> str:
        """The value and 68 % interval with the table's noise in it, as the fit logs them."""
        return (f"mu_rel = {self.value:.4f} [{self.ci_low:.4f}, {self.ci_high:.4f}] (68 %, "
                f"with the table's noise in mu_rel {self.table_err:.4f}, "
                f"{self.table_err_cov:.4f} of it in the covariance)")


@dataclass(frozen=True)
class TablePlan:
    """The band-model runs one table needs: every mu_rel in every replica."""

    fill_height: float
    mu_rel: tuple[float, ...]
    replicas: int
    seed: int
    lattices: tuple[Lattice, ...]  # one per mu_rel

    @classmethod
    def make(cls, r_inner: float, r_outer: float, fill_height: float, cell_size: float,
             neighbours: int, mu_values, replicas: int, seed: int,
             r_split: float | None = None) -> TablePlan:
        """`r_split`: the bottom's split (None or r_outer: the paper's cell)."""
        mus = tuple(float(mu) for mu in mu_values)
        split = None if r_split == r_outer else r_split  # the paper's cell keeps its keys
        lattices = tuple(Lattice(r_inner, r_outer, fill_height, cell_size, mu, neighbours,
                                 split) for mu in mus)
        return cls(fill_height, mus, replicas, seed, lattices)

    def runs(self) -> list[tuple[Lattice, int]]:
        """(lattice, seed) pairs, replica-major; replica q runs on stream seed + q."""
        return [(lat, self.seed + q) for q in range(self.replicas) for lat in self.lattices]

    def assemble(self, results: list[PointResult]) -> ModelTable:
        """The table from the results of runs(), in the same order."""
        lat = self.lattices[0]
        shape = (self.replicas, len(self.mu_rel), lat.n_r)
        batches = np.array([p.batch_profiles for p in results])
        return ModelTable(self.fill_height, np.array(self.mu_rel), lat.r, lat.dr,
                          np.array([p.omega_norm for p in results]).reshape(shape),
                          np.array([p.omega_norm_err for p in results]).reshape(shape),
                          results[0].slips, self.seed,
                          batches.reshape(shape[:2] + batches.shape[1:]),
                          sum(p.from_cache for p in results))


# rounds of refinement: a gap of the starting grid is halved at most this often (to an
# eighth)
REFINE_ROUNDS = 3


# a table's runs take at least fit.slips / TABLE_SLIPS_SHARE[-1]: the coverage of the
# intervals was measured down to tables of a quarter of the default slips (docs/fit.md)
TABLE_SLIPS_SHARE = (4, 2)


def data_error(r, omega, noise: DataNoise, columns: np.ndarray, cell_size: float,
               error_floor: float) -> float:
    """A profile's own error in omega/Omega where it is largest, as the fit compares it:
    its measurement error (averaged onto the lattice columns), its realisation noise and
    the error floor in quadrature, at the 90th percentile over the columns (the columns a
    zone's edge crosses are the noisiest and the ones that decide mu_rel; the median
    would be the walls' pinned columns, a maximum one stray ring)."""
    rc, _, errs, cols = onto_columns(r, omega, noise.measurement, columns, cell_size)
    total = np.full(rc.size, error_floor**2)
    if errs is not None:
        total += np.asarray(errs, float) ** 2
    if noise.realisation is not None:
        total += _onto(r, noise.realisation, rc, cols) ** 2
    return float(np.quantile(np.sqrt(total), 0.9))


def table_slips(errors, cfg: Config) -> int:
    """Slips per run of a table for profiles whose own errors (data_error) are `errors`:
    the fewest of fit.slips / 4, / 2 and fit.slips whose pooled error over the replicas,
    at its largest over r (ERROR_PER_SLIP / sqrt(replicas * slips)), is at most
    fit.table_noise times the most precise profile's. A noisy recording gets a cheaper
    table; a table never gets more than fit.slips."""
    f = cfg.fit
    if f.table_noise == 0:
        return f.slips
    need = (ERROR_PER_SLIP / (f.table_noise * min(errors))) ** 2 / f.replicas
    return next((f.slips // k for k in TABLE_SLIPS_SHARE if f.slips // k >= need), f.slips)


def _table_run(run: tuple[Lattice, int], on_progress=None, *, cache: ResultCache,
               slips: dict[float, int], **settings) -> PointResult:
    """One run of a table: the slips of its height (the task an executor maps)."""
    lattice, seed = run
    return cache.run(simulate_point, lattice, seed=seed, on_progress=on_progress,
                     slips=slips[lattice.fill_height], **settings)


# what a focused table must cover at each H: the locating fits' 95 % intervals, (low, high)
# in mu_rel (-inf / inf: not constrained on that side)
Locate = Callable[[dict[float, ModelTable]], dict[float, tuple[float, float]]]


def model_tables(cfg: Config, heights, executor: Executor,
                 advance: Callable[[int], None] | None = None,
                 more_work: Callable[[int], None] | None = None,
                 slips: dict[float, int] | None = None,
                 locate: Locate | None = None) -> dict[float, ModelTable]:
    """The mu_rel table of every fill height in `heights`, as [fit] and [model] set it:
    fit.mu_rel_points values over fit.mu_rel_range, fit.replicas replicas of fit.slips
    slips each (or `slips[H]`: table_slips), refined where the profile moves fast
    (refinement_points); all the tables' runs share the executor's workers, and go
    through the result cache run.cache names. `more_work(slips)` is told of each round's
    runs before they start (a progress bar's total grows by them).

    With fit.table_focus > 0 and `locate` (the interval each H's profiles need, fitted
    with the tables given), only the part of the range the profiles reach is run: a
    locating pass (the first replica at the starting grid), then every replica at the
    grid values within fit.table_focus of the located interval (focused_points), refined
    as the full table is; a range is widened and run again while a fit with the focused
    table comes within half the margin of its end. Every run is one the full table has
    (same lattice, stream and slips): the two share the result cache."""
    f, m, c = cfg.fit, cfg.model, cfg.cell
    hs = sorted(set(heights))
    per_h = {h: (slips or {}).get(h, f.slips) for h in hs}
    task = functools.partial(_table_run, cache=ResultCache.from_config(cfg.run), slips=per_h,
                             transient=m.transient, batches=m.batches)
    done: dict[float, dict[float, dict[int, PointResult]]] = {h: {} for h in hs}

    def plan(h, mus, first: int = 0, replicas: int = f.replicas) -> TablePlan:
        """Replicas first .. first + replicas - 1 at `mus` (replica q: stream seed + q)."""
        return TablePlan.make(c.r_inner, c.r_outer, h, m.cell_size, m.neighbours, mus,
                              replicas, m.seed + first, c.r_split)

    def run(plans: list[TablePlan]) -> None:
        plans = [p for p in plans if p.mu_rel]
        runs = [one for p in plans for one in p.runs()]  # one pass over the workers
        if not runs:
            return
        if more_work is not None:
            more_work(sum(recorded_slips(per_h[lat.fill_height], m.batches)
                          for lat, _ in runs))
        results = iter(executor.map(task, runs, cost=lambda run: run[0].n_nodes,
                                    advance=advance))
        for p in plans:
            for q in range(p.seed - m.seed, p.seed - m.seed + p.replicas):
                for mu in p.mu_rel:  # the order of runs(): replica-major
                    done[p.fill_height].setdefault(mu, {})[q] = next(results)

    def complete(h, mus) -> list[TablePlan]:
        """Every replica of `mus` not run yet (the locating pass ran the first)."""
        rest = [mu for mu in mus if 0 in done[h].get(mu, {})]
        return [plan(h, [mu for mu in mus if mu not in done[h]]),
                plan(h, [mu for mu in rest if len(done[h][mu]) < f.replicas], first=1,
                     replicas=f.replicas - 1)]

    def tables_of(kept) -> dict[float, ModelTable]:
        out = {}
        for h in hs:
            mus = [mu for mu in sorted(done[h]) if len(done[h][mu]) == f.replicas
                   and kept[h][0] <= mu <= kept[h][-1]]
            out[h] = _assemble(h, {mu: [done[h][mu][q] for q in range(f.replicas)]
                                   for mu in mus}, f.replicas, c, m)
        return out

    base = np.linspace(*f.mu_rel_range, f.mu_rel_points)
    # a gap of the starting grid is halved at most REFINE_ROUNDS times
    finest = 1.5 * (base[-1] - base[0]) / (base.size - 1) / 2**REFINE_ROUNDS
    focus = f.table_focus if locate is not None else 0.0
    need: dict[float, tuple[float, float]] = {}
    if focus > 0:
        run([plan(h, base, replicas=1) for h in hs])
        locating = {h: _assemble(h, {mu: [done[h][mu][0]] for mu in base}, 1, c, m)
                    for h in hs}
        need = locate(locating)
    kept = {h: focused_points(base, *need.get(h, (-np.inf, np.inf)), focus) for h in hs}
    while True:
        run([p for h in hs for p in complete(h, kept[h])])
        tables = tables_of(kept)
        while True:  # refined as the full table: to the finest gap, wherever it moves
            mids = {h: [mu for mu in refinement_points(tables[h], f.mu_rel_step, finest)
                        if mu not in done[h]] for h in hs}
            if not any(mids.values()):
                break
            run([plan(h, mus) for h, mus in mids.items()])
            tables = tables_of(kept)
        if focus <= 0:
            return tables
        grown = {}
        for h, (lo, hi) in locate(tables).items():
            t = tables[h].mu_rel
            if (lo - focus / 2 < t[0] and t[0] > base[0]) or (
                    hi + focus / 2 > t[-1] and t[-1] < base[-1]):
                need[h] = (min(need[h][0], lo), max(need[h][1], hi))
                grown[h] = focused_points(base, *need[h], focus)
        if not grown:
            return tables
        log.info("fit: the focused mu_rel table widened at H = %s mm (a fit reached its "
                 "end)", ", ".join(f"{h:g}" for h in grown))
        kept.update(grown)


def focused_points(base: np.ndarray, low: float, high: float, margin: float
                   ) -> np.ndarray:
    """The values of the starting grid `base` a table focused on [low, high] runs: those
    within `margin` of it and the next one beyond each end (so the table covers the
    margin), at least the 5 a smoothing spline needs."""
    lo = int(np.searchsorted(base, low - margin, side="right")) - 1
    hi = int(np.searchsorted(base, high + margin, side="left"))
    lo, hi = max(lo, 0), min(hi, base.size - 1)
    while hi - lo < min(5, base.size) - 1:
        lo, hi = (lo - 1, hi) if lo > 0 and (hi == base.size - 1 or lo + hi > base.size - 1) \
            else (lo, hi + 1)
    return base[lo:hi + 1]


def _assemble(h: float, by_mu: dict[float, list[PointResult]], replicas: int, c, m
              ) -> ModelTable:
    mus = sorted(by_mu)
    plan = TablePlan.make(c.r_inner, c.r_outer, h, m.cell_size, m.neighbours, mus,
                          replicas, m.seed, c.r_split)
    return plan.assemble([by_mu[mu][q] for q in range(replicas) for mu in mus])


def refinement_points(table: ModelTable, step: float, finest: float = 0.0) -> np.ndarray:
    """Midpoints of the table's gaps across which the pooled profile changes by more
    than `step` (omega/Omega) at some column, and by more than 3 standard errors there
    (a noisy table is not refined for its noise); 0: none. Gaps no wider than `finest`
    are left as they are. The surrogate interpolates in mu_rel at fixed r, so where a
    zone's edge moves by more than that between two table values it blurs the edge, and
    the fitted mu_rel is biased (docs/fit.md)."""
    if step <= 0 or table.mu_rel.size < 2:
        return np.empty(0)
    mean, err = table.pooled()
    jump = np.abs(np.diff(mean, axis=0))
    noise = np.hypot(err[1:], err[:-1])
    wide = np.flatnonzero(((jump > step) & (jump > 3 * noise)).any(axis=1)
                          & (np.diff(table.mu_rel) > finest))
    return 0.5 * (table.mu_rel[wide] + table.mu_rel[wide + 1])


class Surrogate:
    """omega/Omega(mu_rel) at every column: smoothing splines through one table."""

    def __init__(self, mu_rel, r, omega_norm, omega_norm_err, error_floor: float):
        self.mu_rel, self.r = mu_rel, r
        self.lo, self.hi = float(mu_rel[0]), float(mu_rel[-1])
        # the floor only bounds the weights: a column pinned at 0 or 1 has no error at all
        weight = 1.0 / np.hypot(omega_norm_err, error_floor) ** 2
        self.splines = [smoothing_spline(mu_rel, omega_norm[:, j], weight[:, j])
                        for j in range(r.size)]
        self.err = np.asarray(omega_norm_err, float)

    def __call__(self, mu) -> tuple[np.ndarray, np.ndarray]:
        mu = np.atleast_1d(np.asarray(mu, float))
        values = np.stack([s(mu) for s in self.splines], axis=-1)
        errs = np.stack([np.interp(mu, self.mu_rel, self.err[:, j])
                         for j in range(self.r.size)], axis=-1)
        return values, errs


def onto_columns(r, omega, err, columns, cell_size: float):
    """Average a measured profile onto lattice columns (inverse-variance weights, unweighted
    without errors); columns with no measured point inside are dropped. A profile sampled
    more coarsely than the lattice is kept at its own radii instead, each compared with the
    model interpolated there. Returns radii, values, errors (None without errors), and the
    index of the columns (None when the model must be interpolated)."""
    r = np.asarray(r, float)
    spacing = float(np.median(np.diff(r))) if r.size > 1 else np.inf
    if spacing > cell_size:
        return r, np.asarray(omega, float), err, None
    which = np.floor((r - (columns[0] - 0.5 * cell_size)) / cell_size).astype(int)
    keep = (which >= 0) & (which < columns.size)
    w = np.ones_like(r) if err is None else 1.0 / np.maximum(np.asarray(err, float), 1e-12) ** 2
    sum_w = np.bincount(which[keep], w[keep], minlength=columns.size)
    sum_wy = np.bincount(which[keep], (w * omega)[keep], minlength=columns.size)
    count = np.bincount(which[keep], minlength=columns.size)
    used = count > 0
    values = sum_wy[used] / sum_w[used]
    if err is None:
        errs = None
    else:
        errs = 1.0 / np.sqrt(sum_w[used])
    return columns[used], values, errs, np.flatnonzero(used)


@dataclass
class DataNoise:
    """What is known of a measured profile's errors.

    measurement: errors independent from point to point unless its `subsets` show a
    correlation (PIV rings: the time subsets of frame pairs, shrunk_correlation);
    realisation: the noise of the finite average the profile is (a band-model profile's
    batch-means error, or the realisation a synthetic recording was rendered from),
    correlated along r as the band model's is (ModelTable.correlation)."""

    measurement: np.ndarray | None = None
    subsets: np.ndarray | None = None  # (S, points): independent parts of the measurement
    realisation: np.ndarray | None = None
    grain_size: float | None = None  # mm: a profile measured on the grains (grain_sampling)
    # the measurement's part common to every point (a PIV scale error: r * sigma_s / s *
    # |d omega/dr|), fully correlated along r, with the sign of the model's slope
    systematic: np.ndarray | None = None

    @classmethod
    def of(cls, profile, grain_size: float) -> DataNoise:
        """The noise a granflow.fitting.profiles.Profile declares; a measured one (PIV) is of grains
        of `grain_size` (d_bulk)."""
        if profile.err_kind == "realisation":
            return cls(realisation=profile.omega_norm_err)
        err, common = profile.omega_norm_err, profile.scale_err
        if err is not None and common is not None:
            err = np.sqrt(np.maximum(err**2 - common**2, 0.0))
        return cls(measurement=err, subsets=profile.subsets, systematic=common,
                   realisation=profile.realisation_err, grain_size=grain_size)


def shrunk_correlation(parts: np.ndarray) -> np.ndarray:
    """The correlation across points of S independent parts of a measurement, shrunk
    towards independence with the analytic intensity of Schäfer & Strimmer (2005): a
    handful of subsets cannot estimate a full correlation matrix, only where it is strong."""
    x = np.asarray(parts, float)
    s = x.shape[0]
    dev = x - x.mean(axis=0)
    sd = dev.std(axis=0, ddof=1)
    sd[sd == 0] = np.inf
    z = dev / sd
    rho = z.T @ z / (s - 1)
    off = ~np.eye(rho.shape[0], dtype=bool)
    # variance of each sample correlation from the products of the standardised parts
    w = np.einsum("ki,kj->kij", z, z)
    var = s / (s - 1) ** 3 * ((w - w.mean(axis=0)) ** 2).sum(axis=0)
    denom = (rho[off] ** 2).sum()
    lam = 1.0 if denom == 0 else float(np.clip(var[off].sum() / denom, 0.0, 1.0))
    out = (1 - lam) * rho
    np.fill_diagonal(out, 1.0)
    return out


class _Misfit:
    """chi^2(mu_rel) = r^T C^-1 r of the measured profile against one surrogate, with the
    covariance C of the residual fixed at `mu_cov`: the measurement's (its own
    correlation), the realisation noise of the profile and of the table (both with the
    band model's correlation near mu_cov, ModelTable.correlation), and the error floor,
    independent."""

    def __init__(self, surrogate: Surrogate, table: ModelTable, rc, data, noise: DataNoise,
                 cols, error_floor: float, grain_sampling: float,
                 reading: np.ndarray | None = None):
        self.s, self.table, self.rc, self.data, self.cols = surrogate, table, rc, data, cols
        self.noise, self.floor, self.grain_sampling = noise, error_floor, grain_sampling
        self.reading = reading  # (compared points, columns): the PIV's reading of the model
        self.inv, self.dof = None, 0

    def model_at(self, mu):
        values, errs = self.s(mu)
        if self.reading is not None:
            # the model as the PIV would read it (granflow.fitting.response); its error
            # taken as the weighted mean of the columns' (they are strongly correlated)
            return values @ self.reading.T, errs @ np.abs(self.reading).T
        if self.cols is None:
            values = np.stack([np.interp(self.rc, self.s.r, v) for v in values])
            errs = np.stack([np.interp(self.rc, self.s.r, e) for e in errs])
        else:
            values, errs = values[:, self.cols], errs[:, self.cols]
        return values, errs

    def covariance(self, mu_cov: float, table: bool = True) -> np.ndarray:
        """The residual's covariance at mu_cov (table = False: without the table's own
        realisation noise)."""
        model, model_err = (x[0] for x in self.model_at(mu_cov))
        rho, self.dof = self.table.correlation(mu_cov, self.rc)
        n = self.noise
        independent = np.full(self.rc.size, self.floor**2)
        if n.grain_size is not None and self.rc.size > 1:
            # grains sit at discrete radii (layers, near the walls above all): the grains a
            # PIV ring averages move as the flow does a fraction of a grain away, which in
            # shear is grain_sampling * d * |d omega/dr| (measured on rendered scenes)
            slope = np.abs(np.gradient(model, self.rc))
            independent = independent + (self.grain_sampling * n.grain_size * slope) ** 2
        cov = np.diag(independent)
        if n.systematic is not None:
            # a scale error moves every radius by the same share: each point by its own
            # slope's sign times the stated size
            common = n.systematic * np.sign(np.gradient(model, self.rc))
            cov += np.outer(common, common)
        if n.measurement is not None:
            rho_m = np.eye(self.rc.size) if n.subsets is None else shrunk_correlation(
                n.subsets)
            cov += rho_m * np.outer(n.measurement, n.measurement)
        realisation = model_err**2 if table else np.zeros_like(model_err)
        if n.realisation is not None:
            realisation = realisation + n.realisation**2
        sd = np.sqrt(realisation)
        return cov + rho * np.outer(sd, sd)

    def fix_covariance(self, mu_cov: float) -> None:
        cov = self.covariance(mu_cov)
        # the inverse of a covariance estimated from n samples is too large on average by
        # (n - 1)/(n - p - 2) (Hartlap, Simon & Schneider 2007); the correlation here is
        hartlap = max(self.dof - self.rc.size - 1, 1) / max(self.dof, 1)
        self.inv = hartlap * np.linalg.inv(cov)

    def __call__(self, mu):
        values, _ = self.model_at(mu)
        res = self.data - values
        return np.einsum("ki,ij,kj->k", res, self.inv, res)

    def minimum(self, grid):
        curve = self(grid)
        k = int(np.argmin(curve))
        a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        best = minimize_scalar(lambda m: float(self(m)[0]), bounds=(a, b), method="bounded",
                               options={"xatol": 1e-6})
        return float(best.x), float(best.fun), curve, k

    def table_share(self, mu: float) -> float:
        """The share of the table's realisation noise in the variance of mu_rel that this
        covariance gives, linearised at mu: 1 - (J^T C^-1 J) / (J^T C0^-1 J), J the
        surrogate's slope in mu_rel and C0 the covariance without the table's term."""
        step = 1e-3 * (self.s.hi - self.s.lo)
        ends = np.clip([mu - step, mu + step], self.s.lo, self.s.hi)
        values = self.model_at(ends)[0]
        slope = (values[1] - values[0]) / (ends[1] - ends[0])
        info = [slope @ np.linalg.solve(self.covariance(mu, table=t), slope)
                for t in (True, False)]
        return float(np.clip(1.0 - info[0] / info[1], 0.0, 1.0)) if info[1] > 0 else 0.0


# chi^2 rise of the 68 % and 95 % intervals of one parameter
DELTA_CHI2 = {68: 1.0, 95: 3.841}


def table_error(replica_values: np.ndarray) -> float:
    """The pooled table's noise in mu_rel: the spread of the replicas' own fits (each
    replica's surrogate against the same data) over sqrt(R). The data are common to the
    replicas, so only the table's noise spreads them; it includes what the covariance's
    per-column table term cannot, the noise's correlation across mu_rel through the
    surrogate (docs/fit.md, "The table's noise in mu_rel"). NaN with fewer than two
    replicas fitted."""
    v = np.asarray(replica_values, float)
    v = v[np.isfinite(v)]
    if v.size < 2:
        return float("nan")
    return float(np.std(v, ddof=1) / np.sqrt(v.size))


def beyond_covariance(table_err: float, table_err_cov: float) -> float:
    """The part of the table's noise in mu_rel (table_error) that the covariance's
    per-column table term does not already carry (table_err_cov): in quadrature, 0 where
    the covariance carries it all, NaN without a table_err (one replica)."""
    return float(np.sqrt(max(table_err**2 - table_err_cov**2, 0.0))) if np.isfinite(
        table_err) else float("nan")


def widened(value: float, low: float, high: float, noise: float, level: int
            ) -> tuple[float, float]:
    """An interval of chi^2 alone with a further noise added in quadrature to each side,
    at its level's width (noise is a standard error); a side that is not constrained
    (NaN) stays so, and without a noise (NaN: one replica) the interval is unchanged."""
    if not np.isfinite(noise):
        return low, high
    z = np.sqrt(DELTA_CHI2[level]) * noise
    return value - np.hypot(value - low, z), value + np.hypot(high - value, z)


def fit_mu_rel(r, omega, noise: DataNoise, table: ModelTable, *,
               error_floor: float = SCHEMA["zones"]["error_floor"].default,
               grain_sampling: float = SCHEMA["fit"]["grain_sampling"].default,
               response: RadialResponse | None = None, fine: int = 2001) -> MuRelFit:
    """Fit mu_rel to the profile omega/Omega(r) with the table.

    chi^2(mu) against the pooled table with the full covariance of the residual (_Misfit),
    fixed at a first estimate of mu_rel and refitted once with it fixed at the result; the
    value is its minimum, the 68 % and 95 % intervals where it rises by 1 and 3.84, times
    max(1, chi^2/dof) where the model does not describe the data within their errors, and
    the table's noise in mu_rel (table_error) beyond what the covariance carries of it
    (beyond_covariance) added in quadrature to each side.
    With the `response` of the rings r (a PIV profile's), the model is compared as the PIV
    reads it: passed through the rings' response and averaged onto the columns as the data.
    """
    err = noise.measurement
    rc, data, data_err, cols = onto_columns(r, omega, err, table.r, table.cell_size)
    reading = None
    if response is not None:
        rings = response.matrix(table.r)
        reading = rings if cols is None else np.stack(
            [onto_columns(r, rings[:, j], err, table.r, table.cell_size)[1]
             for j in range(table.r.size)], axis=1)
    on_cols = DataNoise(measurement=data_err, grain_size=noise.grain_size)
    if noise.systematic is not None:
        on_cols.systematic = onto_columns(r, noise.systematic, err, table.r,
                                          table.cell_size)[1]
    if noise.realisation is not None:
        on_cols.realisation = _onto(r, noise.realisation, rc, cols)
    if noise.subsets is not None and err is not None:
        # each part averaged onto the columns as the profile is (finite parts only)
        parts = [onto_columns(r, part, err, table.r, table.cell_size)[1]
                 for part in noise.subsets if np.all(np.isfinite(part))]
        if len(parts) >= 3 and all(p.shape == data.shape for p in parts):
            on_cols.subsets = np.array(parts)

    def fitted(surrogate: Surrogate, mu_cov: float):
        misfit = _Misfit(surrogate, table, rc, data, on_cols, cols, error_floor,
                         grain_sampling, reading)
        misfit.fix_covariance(mu_cov)
        return misfit, misfit.minimum(grid)

    pooled = table.surrogate(None, error_floor)
    grid = np.linspace(pooled.lo, pooled.hi, fine)
    # the covariance depends on mu_rel: first at the table's middle, then at that estimate
    _, (mu_first, *_) = fitted(pooled, float(np.median(table.mu_rel)))
    misfit, (mu_best, chi2_min, curve, k) = fitted(pooled, mu_first)
    dof = max(rc.size - 1, 1)
    factor = max(1.0, chi2_min / dof)

    def crossing(side, threshold):
        j = _first_above(curve, k, threshold, side)
        if j is None:
            return None
        lo_, hi_ = sorted((grid[j], mu_best if j == k else grid[j - side]))
        return brentq(lambda m: float(misfit(m)[0]) - threshold, lo_, hi_)

    bounds = {level: (crossing(-1, chi2_min + factor * d), crossing(+1, chi2_min + factor * d))
              for level, d in DELTA_CHI2.items()}
    low, high = bounds[68]
    replica_values = np.array([
        fitted(table.surrogate(q, error_floor), mu_best)[1][0]
        for q in range(table.omega_norm.shape[0])])
    messages = []
    if low is None:
        messages.append(f"chi^2 stays within the interval's threshold down to the table's "
                        f"lower end mu_rel = {pooled.lo:g}")
    if high is None:
        messages.append(f"chi^2 stays within the interval's threshold up to the table's "
                        f"upper end mu_rel = {pooled.hi:g}")
    nan = float("nan")

    def edge(x):
        return nan if x is None else float(x)

    values, errs = misfit.model_at(mu_best)
    cov = misfit.covariance(mu_best)
    data_ci = {level: tuple(edge(x) for x in b) for level, b in bounds.items()}
    # the table's noise in mu_rel the replicas show, and the part of it the covariance
    # carries already (its share of the interval's variance): only the rest is added
    table_err = table_error(replica_values)
    sides = [abs(x - mu_best) for x in data_ci[68] if np.isfinite(x)]
    table_err_cov = (float(np.sqrt(misfit.table_share(mu_best)) * np.mean(sides))
                     if sides else 0.0)
    added = beyond_covariance(table_err, table_err_cov)
    ci = {level: widened(mu_best, *b, added, level) for level, b in data_ci.items()}
    return MuRelFit(
        value=mu_best, ci_low=ci[68][0], ci_high=ci[68][1], ci95_low=ci[95][0],
        ci95_high=ci[95][1], chi2_min=chi2_min, dof=dof,
        birge=float(np.sqrt(factor)), replica_values=replica_values,
        identifiable=low is not None and high is not None,
        message="; ".join(messages) if messages else "constrained", mu_grid=grid,
        chi2_grid=curve, r=rc, data=data, data_err=np.sqrt(np.diag(cov)),
        model=values[0], model_err=errs[0], table_err=table_err, table_err_cov=table_err_cov,
        ci_data_low=data_ci[68][0], ci_data_high=data_ci[68][1],
        ci95_data_low=data_ci[95][0], ci95_data_high=data_ci[95][1])


def _first_above(curve: np.ndarray, k: int, threshold: float, side: int) -> int | None:
    """The first grid index from the minimum k towards `side` (-1 down, +1 up) where
    `curve` exceeds `threshold`, or None if it stays below to the grid's end."""
    idx = np.arange(k, -1, -1) if side < 0 else np.arange(k, curve.size)
    above = np.flatnonzero(curve[idx] > threshold)
    return None if above.size == 0 else int(idx[above[0]])


def _onto(r, values, rc, cols) -> np.ndarray:
    """A realisation error given at the profile's radii, on the columns it is compared on
    (it is common to all points of a column, so it is interpolated, not averaged down)."""
    if cols is None:
        return np.asarray(values, float)
    return np.interp(rc, np.asarray(r, float), np.asarray(values, float))


@dataclass
class JointFit:
    """One mu_rel for the profiles of one material, and whether they agree on it."""

    material: str
    members: list[int]  # indices of the profiles in the series
    value: float
    ci_low: float  # the tables' noise in mu_rel included, correlated within one table
    ci_high: float
    ci95_low: float
    ci95_high: float
    chi2_min: float
    p_constant: float  # of "every profile has this one mu_rel" (NaN for one profile)
    pulls: np.ndarray  # per member: its value less the joint value of the others, over
    # both 68 % half-widths in quadrature (NaN for one profile)
    message: str
    ci_data_low: float  # the interval of the summed chi^2 alone, without the tables' noise
    ci_data_high: float
    table_err: np.ndarray  # per member: the shift in mu_rel its table's noise gives
    # the members of that table together (shared_shift)


def shared_shift(grid: np.ndarray, curve: np.ndarray, noise: float) -> np.ndarray:
    """chi^2(mu) of profiles that share one table whose noise moves all their mu_rel by
    one common shift d of standard error `noise`: min over d of curve(mu - d) + (d/noise)^2
    (the shift profiled out; for a parabola of variance s^2 a parabola of s^2 + noise^2).
    Unchanged without a noise (0 or NaN)."""
    if not np.isfinite(noise) or noise <= 0:
        return curve
    shift = grid[:, None] - grid[None, :]
    return (curve[None, :] + (shift / noise) ** 2).min(axis=1)


def joint_mu_rel(material: str, members: list[int], fits: list[MuRelFit],
                 tables: list[float]) -> JointFit:
    """The mu_rel that the profiles of one material share: the sum of their chi^2(mu)
    curves (each scaled by its own factor max(1, chi^2/dof), as its intervals are),
    minimised, with intervals where the sum rises by 1 and 3.84. The profiles fitted
    against one table (`tables`: its key per profile, the fill height) share that table's
    noise: their summed curve gets one common shift (shared_shift) of that noise in mu_rel
    (the members' table_err weighted as their chi^2) less what the summed curve carries of
    it already (each member's table_err_cov, as if independent), so several recordings at
    one H do not average it down; tables of different H are independent. Constancy
    in H (the paper's claim) is tested by how much the sum at the joint value exceeds the
    sum of each profile's own minimum: chi^2 with (profiles - 1) degrees of freedom. Each
    profile's pull is taken against the joint value of the others (a profile that differs
    drags the joint value of all towards itself, the more so the more the tables' noise
    widens the others)."""
    from scipy.stats import chi2 as chi2_dist

    grid = fits[0].mu_grid
    curves = [f.chi2_grid for f in fits]
    if any(f.mu_grid.shape != grid.shape or not np.allclose(f.mu_grid, grid) for f in fits):
        # focused tables (fit.table_focus) span different ranges: the range they share,
        # which holds every member's interval (each table covers its material's)
        lo, hi = max(f.mu_grid[0] for f in fits), min(f.mu_grid[-1] for f in fits)
        if not lo < hi:
            raise ValueError("the profiles' mu_rel tables share no range")
        grid = np.linspace(lo, hi, max(f.mu_grid.size for f in fits))
        curves = [np.interp(grid, f.mu_grid, f.chi2_grid) for f in fits]
    scaled = np.array([c / f.birge**2 for c, f in zip(curves, fits, strict=True)])
    keys = np.asarray(tables, float)
    everyone = np.ones(len(fits), bool)
    shifted, noise = _shared_total(grid, scaled, keys, fits, everyone)
    data_ci = _minimum_and_intervals(grid, scaled.sum(axis=0))[2][68]
    value, chi2_min, ci = _minimum_and_intervals(grid, shifted)
    own = np.array([f.chi2_grid.min() / f.birge**2 for f in fits])  # over its own range
    p = float("nan")
    pulls = np.full(len(fits), np.nan)
    if len(fits) > 1:
        p = float(chi2_dist.sf(chi2_min - own.sum(), len(fits) - 1))
        for k, f in enumerate(fits):
            others = everyone.copy()
            others[k] = False
            rest = _shared_total(grid, scaled, keys, fits, others)[0]
            v, _, rest_ci = _minimum_and_intervals(grid, rest)
            (lo, hi) = rest_ci[68]
            half = np.hypot(0.5 * (f.ci_high - f.ci_low), 0.5 * (hi - lo))
            pulls[k] = (f.value - v) / half if np.isfinite(half) and half > 0 else np.nan
    lo, hi = ci[68]
    message = "constrained" if np.isfinite(lo) and np.isfinite(hi) else (
        "the joint chi^2 stays within its threshold to an end of the table")
    return JointFit(material, list(members), value, lo, hi, *ci[95], chi2_min, p, pulls,
                    message, *data_ci, noise)


def _shared_total(grid: np.ndarray, scaled: np.ndarray, keys: np.ndarray,
                  fits: list[MuRelFit], use: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The summed chi^2 curve of the profiles `use` selects, those of one table (one key)
    shifted together by that table's noise beyond what their curves carry (joint_mu_rel),
    and that noise per profile (NaN where not used or not known)."""
    half = np.array([0.5 * (f.ci_data_high - f.ci_data_low) for f in fits])
    err = np.array([f.table_err for f in fits])
    err_cov = np.array([f.table_err_cov for f in fits])
    noise = np.full(len(fits), np.nan)
    total = np.zeros_like(grid)
    for key in np.unique(keys[use]):
        group = use & (keys == key)
        known = group & np.isfinite(err) & np.isfinite(half) & (half > 0)
        if known.any():
            w = half[known] ** -2 / np.sum(half[known] ** -2)
            noise[group] = beyond_covariance(float(w @ err[known]),
                                             float(np.sqrt(w**2 @ err_cov[known] ** 2)))
        total += shared_shift(grid, scaled[group].sum(axis=0), noise[group][0])
    return total, noise


def _minimum_and_intervals(grid: np.ndarray, total: np.ndarray):
    """The minimum of a chi^2 curve on a grid (the parabola through its three lowest
    points), its value there, the 68 % and 95 % intervals where it rises by 1 and 3.84
    (linear between grid points; NaN where it stays below to an end)."""
    k = int(np.argmin(total))
    value = float(grid[k])
    if 0 < k < grid.size - 1:
        y0, y1, y2 = total[k - 1:k + 2]
        denom = y0 - 2 * y1 + y2
        if denom > 0:
            value += 0.5 * (y0 - y2) / denom * (grid[1] - grid[0])
    chi2_min = float(np.interp(value, grid, total))

    def edge(side, rise):
        j = _first_above(total, k, chi2_min + rise, side)
        if j is None:
            return float("nan")
        if j == k:
            return float(grid[j])
        i = j - side  # the last grid point inside
        frac = (chi2_min + rise - total[i]) / (total[j] - total[i])
        return float(grid[i] + frac * (grid[j] - grid[i]))

    ci = {level: (edge(-1, d), edge(+1, d)) for level, d in DELTA_CHI2.items()}
    return value, chi2_min, ci
