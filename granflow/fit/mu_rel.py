"""mu_rel from a profile: the single-parameter fit of the band model at the profile's H.

The model is stochastic, so its misfit is never minimised slip by slip. Instead:

1. a table: the band model at `points` values of mu_rel across a range, in replicas on
   independent streams; within a replica every mu_rel has the same stream (common random
   numbers: neighbouring mu_rel see the same strengths, so the table's noise is smooth in
   mu_rel rather than jumping from value to value);
2. a surrogate: at every lattice column a smoothing spline through the pooled table in
   mu_rel (penalty chosen by generalised cross-validation), weighted by the table's errors;
3. the misfit chi^2(mu) between the measured profile (averaged onto the lattice columns) and
   the surrogate, with the measurement's variance, minimised on a fine grid and refined;
4. a 68 % interval: the profile likelihood (where chi^2 rises by max(1, chi^2/dof) above
   its minimum; the Birge factor widens it when the model does not describe the data to
   within their errors) combined in quadrature with the spread of the values fitted to each
   replica alone, over sqrt(replicas): the table's own noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.interpolate import make_smoothing_spline
from scipy.optimize import brentq, minimize_scalar

from granflow.band import Lattice, PointResult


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

    def pooled(self) -> tuple[np.ndarray, np.ndarray]:
        """Mean over the replicas and its standard error."""
        n = self.omega_norm.shape[0]
        return (self.omega_norm.mean(axis=0),
                np.sqrt((self.omega_norm_err**2).sum(axis=0)) / n)


@dataclass
class MuRelFit:
    value: float
    ci_low: float
    ci_high: float
    chi2_min: float
    dof: int
    birge: float  # sqrt of the factor the likelihood interval was widened by
    model_sigma: float  # the model noise's share of the error of mu_rel (replica spread)
    replica_values: np.ndarray
    identifiable: bool
    message: str
    mu_grid: np.ndarray  # fine grid the misfit was evaluated on
    chi2_grid: np.ndarray
    r: np.ndarray  # radii compared
    data: np.ndarray
    data_err: np.ndarray
    model: np.ndarray  # surrogate at the best mu_rel
    model_err: np.ndarray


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
             neighbours: int, mu_values, replicas: int, seed: int) -> TablePlan:
        mus = tuple(float(mu) for mu in mu_values)
        lattices = tuple(Lattice(r_inner, r_outer, fill_height, cell_size, mu, neighbours)
                         for mu in mus)
        return cls(fill_height, mus, replicas, seed, lattices)

    def runs(self) -> list[tuple[Lattice, int]]:
        """(lattice, seed) pairs, replica-major; replica q runs on stream seed + q."""
        return [(lat, self.seed + q) for q in range(self.replicas) for lat in self.lattices]

    def assemble(self, results: list[PointResult]) -> ModelTable:
        """The table from the results of runs(), in the same order."""
        lat = self.lattices[0]
        shape = (self.replicas, len(self.mu_rel), lat.n_r)
        return ModelTable(self.fill_height, np.array(self.mu_rel), lat.r, lat.dr,
                          np.array([p.omega_norm for p in results]).reshape(shape),
                          np.array([p.omega_norm_err for p in results]).reshape(shape),
                          results[0].slips, self.seed)


class Surrogate:
    """omega/Omega(mu_rel) at every column: smoothing splines through one table."""

    def __init__(self, mu_rel, r, omega_norm, omega_norm_err, error_floor: float):
        self.mu_rel, self.r = mu_rel, r
        self.lo, self.hi = float(mu_rel[0]), float(mu_rel[-1])
        err = np.hypot(omega_norm_err, error_floor)
        self.splines = [make_smoothing_spline(mu_rel, omega_norm[:, j], w=1.0 / err[:, j] ** 2)
                        for j in range(r.size)]
        self.err = err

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


class _Misfit:
    """chi^2(mu_rel) of the measured profile against one surrogate; the model's variance
    enters only with `with_model_variance` (the replicas carry the model noise otherwise)."""

    def __init__(self, surrogate: Surrogate, rc, data, meas_var, cols, with_model_variance):
        self.s, self.rc, self.data, self.var, self.cols = surrogate, rc, data, meas_var, cols
        self.with_model = with_model_variance

    def model_at(self, mu):
        values, errs = self.s(mu)
        if self.cols is None:
            values = np.stack([np.interp(self.rc, self.s.r, v) for v in values])
            errs = np.stack([np.interp(self.rc, self.s.r, e) for e in errs])
        else:
            values, errs = values[:, self.cols], errs[:, self.cols]
        return values, errs

    def __call__(self, mu):
        values, errs = self.model_at(mu)
        var = self.var + (errs**2 if self.with_model else 0.0)
        return np.sum((self.data - values) ** 2 / var, axis=-1)

    def minimum(self, grid):
        curve = self(grid)
        k = int(np.argmin(curve))
        a, b = grid[max(k - 1, 0)], grid[min(k + 1, grid.size - 1)]
        best = minimize_scalar(lambda m: float(self(m)[0]), bounds=(a, b), method="bounded",
                               options={"xatol": 1e-6})
        return float(best.x), float(best.fun), curve, k


def fit_mu_rel(r, omega, err, table: ModelTable, *, error_floor: float = 0.002,
               fine: int = 2001) -> MuRelFit:
    """Fit mu_rel to the profile omega/Omega(r) (errors `err` or None) with the table.

    The value is the minimum of chi^2 against the pooled table. Its 68 % interval combines
    the measurement's share (profile likelihood: chi^2 within max(1, chi^2/dof) of the
    minimum, model variance left out) with the model noise's share (the spread of the values
    fitted to each replica alone, divided by sqrt(replicas)) in quadrature.
    """
    rc, data, data_err, cols = onto_columns(r, omega, err, table.r, table.cell_size)
    meas_var = (0.0 if data_err is None else data_err**2) + error_floor**2
    mean, mean_err = table.pooled()
    pooled = Surrogate(table.mu_rel, table.r, mean, mean_err, error_floor)
    grid = np.linspace(pooled.lo, pooled.hi, fine)
    misfit = _Misfit(pooled, rc, data, meas_var, cols, with_model_variance=False)
    mu_best, chi2_min, curve, k = misfit.minimum(grid)
    dof = max(rc.size - 1, 1)
    factor = max(1.0, chi2_min / dof)
    threshold = chi2_min + factor

    def crossing(side):
        idx = np.arange(k, -1, -1) if side < 0 else np.arange(k, fine)
        above = np.flatnonzero(curve[idx] > threshold)
        if above.size == 0:
            return None
        j = idx[above[0]]
        lo_, hi_ = sorted((grid[j], mu_best if j == k else grid[j - side]))
        return brentq(lambda m: float(misfit(m)[0]) - threshold, lo_, hi_)

    low, high = crossing(-1), crossing(+1)
    n_rep = table.omega_norm.shape[0]
    replica_values = np.array([
        _Misfit(Surrogate(table.mu_rel, table.r, table.omega_norm[q], table.omega_norm_err[q],
                          error_floor), rc, data, meas_var, cols, True).minimum(grid)[0]
        for q in range(n_rep)]) if n_rep > 1 else np.array([mu_best])
    model_sigma = float(replica_values.std(ddof=1) / np.sqrt(n_rep)) if n_rep > 1 else 0.0
    messages = []
    if low is None:
        messages.append(f"chi^2 stays within the interval's threshold down to the table's "
                        f"lower end mu_rel = {pooled.lo:g}")
    if high is None:
        messages.append(f"chi^2 stays within the interval's threshold up to the table's "
                        f"upper end mu_rel = {pooled.hi:g}")
    identifiable = low is not None and high is not None
    ci_low = ci_high = float("nan")
    if low is not None:
        ci_low = mu_best - float(np.hypot(mu_best - low, model_sigma))
    if high is not None:
        ci_high = mu_best + float(np.hypot(high - mu_best, model_sigma))
    values, errs = misfit.model_at(mu_best)
    return MuRelFit(
        value=mu_best, ci_low=ci_low, ci_high=ci_high, chi2_min=chi2_min, dof=dof,
        birge=float(np.sqrt(factor)), model_sigma=model_sigma, replica_values=replica_values,
        identifiable=identifiable,
        message="; ".join(messages) if messages else "constrained", mu_grid=grid,
        chi2_grid=curve, r=rc, data=data, data_err=np.sqrt(meas_var) * np.ones_like(data),
        model=values[0], model_err=errs[0])
