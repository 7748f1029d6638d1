"""The surface profile of the classic split-bottom cell (the split inside the container, or no
inner cylinder): one zone, Fenistein and van Hecke's (Nature 425, 256, 2003)

    omega/Omega = A (1 + erf((R_c - r) / W)) / 2

in granflow's convention (omega/Omega the inner part's rotation relative to the outer part:
1 on the disc's side, 0 on the ring's; their cell, whose outer part turns, measures one minus
it). A is the share of the surface the disc carries at the axis: 1 when every band reaches
the surface, less when some close below it (the dome, granflow.band.lattice), and near 0
when the surface no longer shears at all. Such a profile is said to be a dome, never fitted:
its R_c and W mean nothing.

mu_rel, with fit.mu_rel, as for the paper's cell (granflow.fitting.mu_rel) against band-model
tables of the same classic cell: its surface profile does depend on it (the bottom's
roughness moves R_c; benchmarks/classic_mu_rel.py). A PIV profile is compared with the model
as its rings read it (fit.radial_response), as in the paper's cell.

A series in H gives the exponents of Fenistein and van Hecke's laws, 1 - R_c/R_s against
H/R_s (theirs: 5/2) and W against H (theirs: 2/3), each with a free prefactor.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares
from scipy.special import erf

from granflow.config import Config
from granflow.errors import InputError
from granflow.executor import Executor, executor_or_open
from granflow.fitting import series as laws
from granflow.fitting.analysis import fitted_with, mu_rel_of, mu_rel_tables
from granflow.fitting.mu_rel import ModelTable, MuRelFit
from granflow.fitting.result import FitItem
from granflow.progress import Progress

log = logging.getLogger(__name__)

NAMES = ("R_c", "W", "amplitude")
UNITS = {"R_c": "mm", "W": "mm", "amplitude": "1"}


def erf_profile(r, r_c: float, width: float, amplitude: float = 1.0) -> np.ndarray:
    """A (1 + erf((R_c - r) / W)) / 2 at radii r (mm)."""
    return 0.5 * amplitude * (1.0 + erf((r_c - np.asarray(r, float)) / width))


def _jacobian(r, r_c: float, width: float, amplitude: float) -> np.ndarray:
    """d profile / d (R_c, W, A), one row per radius."""
    u = (r_c - r) / width
    g = amplitude * np.exp(-u * u) / math.sqrt(math.pi)
    return np.column_stack([g / width, -g * u / width, 0.5 * (1.0 + erf(u))])


@dataclass(frozen=True)
class ClassicFit:
    """One classic-cell profile: R_c, W and A with their standard errors (NaN for a dome or a
    fit that did not converge), chi^2 and its degrees of freedom."""

    r_c: float
    r_c_err: float
    width: float
    width_err: float
    amplitude: float
    amplitude_err: float
    chi2: float
    dof: int
    converged: bool
    dome: bool  # the surface does not shear: the zone closes below it
    message: str
    weighted: bool = True  # the data carried errors

    def value(self, name: str) -> tuple[float, float]:
        """(value, error) of R_c, W or amplitude."""
        attr = {"R_c": "r_c", "W": "width", "amplitude": "amplitude"}[name]
        return getattr(self, attr), getattr(self, attr + "_err")

    def curve(self, r) -> np.ndarray | None:
        """The fitted profile at r (None for a dome or an unconverged fit)."""
        if not self.converged or self.dome:
            return None
        return erf_profile(r, self.r_c, self.width, self.amplitude)


def _nan_fit(chi2: float, dof: int, converged: bool, dome: bool, message: str,
             weighted: bool, amplitude: float = float("nan"),
             amplitude_err: float = float("nan")) -> ClassicFit:
    nan = float("nan")
    return ClassicFit(nan, nan, nan, nan, amplitude, amplitude_err, chi2, dof, converged,
                      dome, message, weighted)


def realisation_covariance(omega, err) -> np.ndarray:
    """The covariance along r of a band-model profile (omega = the share of bands ending
    beyond r, domes ending nowhere): an empirical distribution's, Cov(omega_i, omega_j) =
    omega_j (1 - omega_i) / N for r_i <= r_j, as correlation times the profile's own
    errors (which carry N and the bands' correlation from slip to slip)."""
    w = np.clip(np.asarray(omega, float), 1e-9, 1 - 1e-9)
    w = np.minimum.accumulate(w)  # cumulative: never rising outwards
    hi, lo = np.maximum.outer(w, w), np.minimum.outer(w, w)
    rho = np.sqrt(lo * (1 - hi) / (hi * (1 - lo)))
    e = np.asarray(err, float)
    return rho * np.outer(e, e)


def fit_classic(r, omega, err, r_outer: float, *, error_floor: float,
                min_weight: float = 0.03, realisation: bool = False) -> ClassicFit:
    """Least-squares fit of A (1 + erf((R_c - r)/W))/2 to omega/Omega at radii r (mm,
    increasing) with standard errors err (None: unweighted), `error_floor` added in
    quadrature. Bounds: R_c within [0, r_outer], W between half the point spacing and
    r_outer, A in [0, 2]. Errors from the Jacobian at the optimum, times sqrt(chi^2/dof) when
    that exceeds 1 (or always, without errors).

    A dome: the erf does not beat a flat surface by the Bayesian information criterion
    (chi^2 + k ln n, k = 3 against 1), or the disc carries less than `min_weight` of the
    surface (A). A zone whose centre and most of its width lie outside the data is not
    fitted either (NaN, said in the message).

    `realisation`: the errors are a band-model profile's (batch means), correlated along r
    as an empirical distribution's (realisation_covariance); else independent."""
    r = np.asarray(r, float)
    omega = np.asarray(omega, float)
    weighted = err is not None
    n = r.size
    if weighted and realisation:
        cov = realisation_covariance(omega, err) + error_floor**2 * np.eye(n)
    else:
        sigma = np.hypot(err, error_floor) if weighted else np.ones_like(omega)
        cov = np.diag(np.asarray(sigma, float) ** 2)
    # residuals whitened by the covariance's Cholesky factor: chi^2 = |L^-1 (model - data)|^2
    try:
        chol = np.linalg.cholesky(cov)
    except np.linalg.LinAlgError:
        raise InputError("the profile has errors of 0 and zones.error_floor is 0: its "
                         "covariance is singular; set zones.error_floor > 0") from None

    def whiten(a):
        return solve_triangular(chol, a, lower=True)

    dof = n - len(NAMES)
    # a flat surface: the generalised least-squares mean
    ones, data = whiten(np.ones(n)), whiten(omega)
    flat = float(ones @ data / (ones @ ones))
    chi2_flat = float(np.sum((data - flat * ones) ** 2))

    spacing = float(np.median(np.diff(r)))
    lower = np.array([0.0, 0.5 * spacing, 0.0])
    upper = np.array([r_outer, r_outer, 2.0])
    top = float(np.max(omega))
    # the start: the half-height crossing of the profile's top, a zone a tenth of the radius
    half = np.flatnonzero(omega >= 0.5 * top)
    r_start = float(r[half[-1]]) if half.size else 0.5 * r_outer
    x0 = np.clip([r_start, 0.1 * r_outer, max(top, 1e-3)], lower + 1e-9, upper - 1e-9)

    def residual(x):
        return whiten(erf_profile(r, *x)) - data

    def jacobian(x):
        return whiten(_jacobian(r, *x))

    res = least_squares(residual, x0, jac=jacobian, bounds=(lower, upper), x_scale="jac",
                        method="trf", max_nfev=2000)
    if res.status <= 0 or not np.isfinite(res.cost):
        return _nan_fit(float("inf"), dof, False, False, f"did not converge: {res.message}",
                        weighted)
    chi2 = 2.0 * float(res.cost)
    scale = chi2 / max(dof, 1)
    if weighted:
        scale = max(scale, 1.0)
    try:
        cov = np.linalg.inv(res.jac.T @ res.jac) * scale
        errors = np.sqrt(np.where(np.diag(cov) >= 0, np.diag(cov), np.nan))
    except np.linalg.LinAlgError:
        errors = np.full(len(NAMES), np.nan)
    r_c, width, amplitude = map(float, res.x)
    if _bic(chi2, n, len(NAMES), weighted) >= _bic(chi2_flat, n, 1, weighted) \
            or amplitude < min_weight:
        return _nan_fit(chi2, dof, True, True,
                        "a dome: the surface does not shear (the zone closes below it)",
                        weighted, amplitude, float(errors[2]))
    if r_c + width < r[0] or r_c - width > r[-1]:
        return _nan_fit(chi2, dof, True, False, "the zone lies outside the profile's radii",
                        weighted)
    hit = [nm for nm, x, lo, hi in zip(NAMES, res.x, lower, upper, strict=True)
           if x - lo < 1e-6 * (hi - lo) or hi - x < 1e-6 * (hi - lo)]
    message = "converged" + (f"; {', '.join(hit)} at a bound of its range" if hit else "")
    return ClassicFit(r_c, float(errors[0]), width, float(errors[1]), amplitude,
                      float(errors[2]), chi2, dof, True, False, message, weighted)


def _bic(chi2: float, n: int, k: int, weighted: bool) -> float:
    """chi^2 + k ln n; without errors n ln(RSS/n) stands for chi^2 (as zones' criteria)."""
    misfit = chi2 if weighted else n * math.log(max(chi2, 1e-300) / n)
    return misfit + k * math.log(n)


# the laws a classic series gives, in the order fit.h5 lists them
LAWS = ("r_c", "w")


def centre_law(h, r_c, r_c_err, r_split: float) -> laws.Law:
    """1 - R_c/R_s = c (H/R_s)^alpha over the profiles that are not domes."""
    h, r_c, r_c_err = (np.asarray(a, float) for a in (h, r_c, r_c_err))
    return laws.fit_law("r_c", "1 - R_c/R_s = c (H/R_s)^alpha",
                        lambda x, c, a: c * x**a, ["c", "alpha"], h / r_split,
                        1.0 - r_c / r_split, r_c_err / r_split, [1.0, 2.5],
                        ([0, 0], [np.inf, 10]))


def width_law(h, width, width_err) -> laws.Law:
    """W = c H^beta over the profiles that are not domes."""
    return laws.fit_law("w", "W = c H^beta", lambda x, c, b: c * x**b, ["c", "beta"],
                        h, width, width_err, [1.0, 0.67], ([0, 0], [np.inf, 3]))


@dataclass(frozen=True)
class ClassicProfileFit:
    """One profile: its erf fit, and mu_rel against the band model's table at its H (None
    with fit.mu_rel = false)."""

    item: FitItem
    fit: ClassicFit
    mu_rel: MuRelFit | None = None
    table: ModelTable | None = None


@dataclass(frozen=True)
class ClassicFitResult:
    """What `granflow fit` finds in a classic cell: each profile's fit and, with several,
    the two laws in H (LAWS; None for one profile)."""

    profiles: tuple[ClassicProfileFit, ...]
    laws: tuple[laws.Law, ...] | None
    config: Config
    seconds: float
    provenance: object = None  # known for a result read from its file

    @property
    def r_split(self) -> float:
        return self.config.cell.r_split


def fit_classic_items(items: Sequence[FitItem], cfg: Config, *,
                      executor: Executor | None = None, progress: Progress | None = None
                      ) -> ClassicFitResult:
    """Every item's erf fit (zones.error_floor, zones.min_weight), its mu_rel against the
    band model's table of the classic cell at its H (fit.mu_rel; the tables' runs on
    `executor`, default the one run.scheduler selects) and, with several items, the laws in
    H over those that are not domes."""
    start = time.monotonic()
    tables, fitted = {}, {}
    if cfg.fit.mu_rel:
        with executor_or_open(executor, cfg.run) as ex:
            tables = mu_rel_tables(items, cfg, ex, progress=progress, fitted=fitted)
    fits = []
    for it in items:
        p = it.profile
        res = fit_classic(p.r, p.omega_norm, p.omega_norm_err, cfg.cell.r_outer,
                          error_floor=cfg.zones.error_floor, min_weight=cfg.zones.min_weight,
                          realisation=p.err_kind == "realisation")
        if res.dome:
            log.info("fit: %s: H = %g mm, %s (A = %.3g)", p.source, it.fill_height,
                     res.message, res.amplitude)
        elif not res.converged:
            log.warning("fit: %s: the erf fit did not converge (%s); its parameters are "
                        "reported as NaN", p.source, res.message)
        else:
            log.info("fit: %s: H = %g mm, R_c = %.2f ± %.2f mm, W = %.2f ± %.2f mm, A = %.3f "
                     "(%s)", p.source, it.fill_height, res.r_c, res.r_c_err, res.width,
                     res.width_err, res.amplitude, res.message)
        table = tables.get(it.fill_height)
        mu = None
        if table is not None:
            mu = fitted_with(fitted, it, table) or mu_rel_of(it, cfg, table)
            log.info("fit: %s: %s%s", p.source, mu.summary(),
                     "" if mu.identifiable else f": {mu.message}")
        fits.append(ClassicProfileFit(it, res, mu, table))
    series = None
    if len(fits) > 1:
        h = np.array([f.item.fill_height for f in fits])
        cols = {name: np.array([f.fit.value(name) for f in fits]) for name in ("R_c", "W")}
        series = (centre_law(h, *cols["R_c"].T, cfg.cell.r_split),
                  width_law(h, *cols["W"].T))
        for law in series:
            values = ", ".join(f"{k} = {v:.4g} ± {law.errors[k]:.2g}"
                               for k, v in law.params.items())
            log.info("fit: series law %s: %s%s", law.formula, law.message,
                     f" ({values})" if values else "")
    return ClassicFitResult(tuple(fits), series, cfg, time.monotonic() - start)
