"""A fit of profiles, as `granflow fit` runs it: the mu_rel tables at each H, each profile's
Eq. 3 zones and mu_rel, and for several profiles the series: the scaling laws in H per
material, mu_rel against the wall roughness, and one joint mu_rel per material."""

from __future__ import annotations

import functools
import logging
import time
from collections.abc import Sequence

import numpy as np

from granflow.band import Lattice
from granflow.config import Config
from granflow.errors import InputError
from granflow.executor import Executor, executor_or_open
from granflow.fitting import series as laws
from granflow.fitting.mu_rel import (
    DataNoise,
    JointFit,
    ModelTable,
    MuRelFit,
    data_error,
    fit_mu_rel,
    joint_mu_rel,
    model_tables,
    table_slips,
)
from granflow.fitting.result import (
    SERIES_UNITS,
    Candidates,
    FitItem,
    FitResult,
    ProfileFit,
    SeriesFit,
    contract_value,
)
from granflow.fitting.zones import CONTRACT_NAMES, FORMS, ZoneRules, fit_zones, select_zones
from granflow.progress import Progress

log = logging.getLogger(__name__)

# below this p-value a material's profiles are reported as not sharing one mu_rel
P_INCONSISTENT = 0.01
# the laws in H of each material, in the order a series lists them
LAWS_IN_H = ("xi_two_thirds", "xi_power", "r_w", "b_o", "b_i")


def fit(items: Sequence[FitItem], cfg: Config, *, executor: Executor | None = None,
        progress: Progress | None = None) -> FitResult:
    """Eq. 3 zones of every item, mu_rel from a band-model table at its H (fit.mu_rel), and
    with several items the series. The tables' runs go to `executor` (default: the one
    run.scheduler selects, opened for the tables); `progress` is told the tables' slips."""
    if not items:
        raise InputError("fit needs at least one profile")
    start = time.monotonic()
    tables, fitted = {}, {}
    if cfg.fit.mu_rel:
        with executor_or_open(executor, cfg.run) as ex:
            tables = mu_rel_tables(items, cfg, ex, progress=progress, fitted=fitted)
    fits = tuple(fit_profile(it, cfg, table=tables.get(it.fill_height),
                             mu_rel=fitted_with(fitted, it, tables.get(it.fill_height)))
                 for it in items)
    seconds = time.monotonic() - start
    log.info("fit: %d profile(s) in %.1f s", len(fits), seconds)
    series = fit_series(fits, cfg) if len(fits) > 1 else None
    return FitResult(fits, series, cfg, seconds)


def mu_rel_tables(items: Sequence[FitItem], cfg: Config, executor: Executor, *,
                  progress: Progress | None = None, fitted: dict | None = None
                  ) -> dict[float, ModelTable]:
    """One mu_rel table per distinct H, its slips per run sized by the most precise of
    the profiles at that H (table_slips); all their runs share the executor's workers.
    A focused table (fit.table_focus) fits the items to find its range: `fitted` keeps
    the last of those fits (fitted_with reads them back)."""
    slips = {}
    for h in sorted({it.fill_height for it in items}):
        lat = Lattice.of(cfg, h, cfg.model.mu_rel)  # the columns only: any mu_rel
        errors = [data_error(it.profile.r, it.profile.omega_norm,
                             DataNoise.of(it.profile, it.d_bulk), lat.r, lat.dr,
                             cfg.zones.error_floor) for it in items if it.fill_height == h]
        slips[h] = table_slips(errors, cfg)
        log.info("fit: the mu_rel table at H = %g mm runs %d slips per run (the profiles' "
                 "own error %.4f, fit.table_noise = %g)", h, slips[h], min(errors),
                 cfg.fit.table_noise)
    return model_tables(cfg, list(slips), executor,
                        advance=progress.advance if progress else None,
                        more_work=progress.extend if progress else None, slips=slips,
                        locate=functools.partial(_needed_intervals, items, cfg,
                                                 {} if fitted is None else fitted))


def fitted_with(fitted: dict, item: FitItem, table: ModelTable | None) -> MuRelFit | None:
    """The item's mu_rel fit that mu_rel_tables made against `table`, if it made one."""
    table_of, mu = fitted.get(id(item), (None, None))
    return mu if table is not None and table_of is table else None


def _needed_intervals(items: Sequence[FitItem], cfg: Config, fitted: dict,
                      tables: dict[float, ModelTable]) -> dict[float, tuple[float, float]]:
    """What a focused table at each H must cover (fit.table_focus): the 95 % intervals of
    the profiles at that H fitted with `tables`, and those of the same material at any
    other H (its joint fit sums the profiles' chi^2 over the range their tables share);
    a side a fit leaves open reaches the range's end (-inf / inf)."""
    by_material: dict[str, tuple[float, float]] = {}
    for it in items:
        table = tables[it.fill_height]
        mu = mu_rel_of(it, cfg, table)
        fitted[id(it)] = (table, mu)
        lo = mu.ci95_low if np.isfinite(mu.ci95_low) else -np.inf
        hi = mu.ci95_high if np.isfinite(mu.ci95_high) else np.inf
        old = by_material.get(it.material, (np.inf, -np.inf))
        by_material[it.material] = (min(old[0], lo), max(old[1], hi))
    need: dict[float, tuple[float, float]] = {}
    for it in items:
        lo, hi = by_material[it.material]
        old = need.get(it.fill_height, (np.inf, -np.inf))
        need[it.fill_height] = (min(old[0], lo), max(old[1], hi))
    return need


def mu_rel_of(item: FitItem, cfg: Config, table: ModelTable) -> MuRelFit:
    """One profile's mu_rel against `table`, as [fit] and [zones] set the fit."""
    p = item.profile
    return fit_mu_rel(p.r, p.omega_norm, DataNoise.of(p, item.d_bulk), table,
                      error_floor=cfg.zones.error_floor,
                      grain_sampling=cfg.fit.grain_sampling,
                      response=p.response if cfg.fit.radial_response else None)


def fit_profile(item: FitItem, cfg: Config, *, table: ModelTable | None = None,
                mu_rel: MuRelFit | None = None) -> ProfileFit:
    """One profile: the subset of Eq. 3 zones it supports (fit.form, zones.*), the same zones
    in the other form, and mu_rel against `table` (the band model at its H) if given
    (`mu_rel`: that fit, made already)."""
    p, c = item.profile, cfg.cell
    rules = ZoneRules.from_config(cfg)
    form = cfg.fit.form
    sel = select_zones(p.r, p.omega_norm, p.omega_norm_err, c.r_inner, c.r_outer,
                       rules, form=form)
    other = next(f for f in FORMS if f != form)
    other_fit = fit_zones(p.r, p.omega_norm, p.omega_norm_err, sel.best.zones, c.r_inner,
                          c.r_outer, form=other, free_offset=rules.free_offset,
                          error_floor=rules.error_floor)
    best = sel.best
    if not best.converged:
        log.warning("fit: %s: the Eq. 3 fit did not converge (%s); its parameters are "
                    "reported as NaN", p.source, best.message)
    else:
        log.info("fit: %s: zones %s (%s), weights %s", p.source, "+".join(best.zones),
                 rules.criterion.upper(),
                 ", ".join(f"{z} {best.weights[z]:.3f}" for z in best.zones))
        if best.at_bound:
            log.warning("fit: %s: %s at a bound of its physical range", p.source,
                        ", ".join(best.at_bound))
    mu = None
    if table is not None:
        mu = mu_rel if mu_rel is not None else mu_rel_of(item, cfg, table)
        if mu.identifiable:
            log.info("fit: %s: %s at H = %g mm", p.source, mu.summary(), item.fill_height)
            if (mu.ci_high - mu.ci_low) > 0.2 * mu.value:
                log.warning("fit: %s: mu_rel is only weakly constrained at H = %g mm "
                            "(68 %% interval wider than 20 %%)", p.source, item.fill_height)
        else:
            log.warning("fit: %s: mu_rel is not constrained by this profile at H = %g mm: "
                        "%s", p.source, item.fill_height, mu.message)
    return ProfileFit(item, best, other_fit, Candidates.of(sel), mu, table)


def materials_by_size(material: np.ndarray) -> list[str]:
    """The materials of a series, the one with the most profiles first (ties by name)."""
    names, counts = np.unique(material, return_counts=True)
    return [str(n) for n in names[np.argsort(-counts, kind="stable")]]


def series_table(fits: Sequence[ProfileFit]) -> dict[str, np.ndarray]:
    """One row per profile: H, bead sizes, eta, zones, Eq. 3 parameters, mu_rel, material
    (the columns of SERIES_UNITS)."""
    cols: dict[str, list] = {k: [] for k in SERIES_UNITS}
    for res in fits:
        it, best = res.item, res.best
        cols["source"].append(it.profile.source)
        cols["H_mm"].append(it.fill_height)
        cols["d_bulk_mm"].append(it.d_bulk)
        cols["d_wall_mm"].append(it.d_wall)
        cols["eta"].append(it.eta)
        cols["zones"].append(",".join(best.zones))
        for name in CONTRACT_NAMES:
            v, e = contract_value(best, name)
            cols[name].append(v)
            cols[name + "_err"].append(e)
        mu = res.mu_rel
        good = mu is not None and mu.identifiable
        cols["mu_rel"].append(mu.value if good else np.nan)
        cols["mu_rel_low"].append(mu.ci_low if good else np.nan)
        cols["mu_rel_high"].append(mu.ci_high if good else np.nan)
        cols["mu_rel_err"].append(0.5 * (mu.ci_high - mu.ci_low) if good else np.nan)
        cols["material"].append(it.material)
    return {k: np.array(v) for k, v in cols.items()}


def fit_series(fits: Sequence[ProfileFit], cfg: Config) -> SeriesFit:
    """The laws in H of each material's profiles, each material's joint mu_rel (with
    fit.mu_rel) and mu_rel against the wall roughness over the materials."""
    t = series_table(fits)
    r_outer = cfg.cell.r_outer
    # the laws in H hold for one material each; the one with the most profiles comes first
    names = materials_by_size(t["material"])
    in_h = {}
    for name in names:
        member = t["material"] == name
        h = t["H_mm"][member]

        def col(key, member=member):
            return t[key][member], t[key + "_err"][member]

        in_h[name] = [laws.width_law(h, *col("xi"), free=False),
                      laws.width_law(h, *col("xi"), free=True),
                      laws.centre_law(h, *col("R_w"), t["xi"][member],
                                      cfg.cell.r_inner, r_outer),
                      laws.outer_decay_law(h, *col("b_o")),
                      laws.inner_decay_law(h, *col("b_i"))]
        for law in in_h[name]:
            law.eta = float(t["eta"][member][0])
    joints = [joint_fit(name, fits) for name in names] if cfg.fit.mu_rel else []
    # mu_rel against the wall roughness: each material's joint value
    eta = [float(t["eta"][t["material"] == j.material][0]) for j in joints]
    roughness = laws.roughness_law(np.array(eta), np.array([j.value for j in joints]),
                                   np.array([0.5 * (j.ci_high - j.ci_low) for j in joints]))
    for name, law in [(n, law) for n in names for law in in_h[n]] + [("all", roughness)]:
        values = ", ".join(f"{k} = {v:.4g} ± {law.errors[k]:.2g}"
                           for k, v in law.params.items())
        log.info("fit: series law %s (%s): %s%s", law.formula, name, law.message,
                 f" ({values})" if values else "")
    first = t["material"] == names[0]
    summary = laws.mu_rel_summary(t["mu_rel"][first], t["mu_rel_err"][first])
    return SeriesFit(t, dict(SERIES_UNITS), in_h, roughness, summary, first, joints)


def joint_fit(material: str, fits: Sequence[ProfileFit]) -> JointFit:
    """The joint mu_rel of one material's profiles, logged with its test of constancy."""
    members = [k for k, res in enumerate(fits) if res.item.material == material]
    if not members or any(fits[k].mu_rel is None for k in members):
        raise InputError(f"no profile of material '{material}' with a mu_rel fit")
    hs = [fits[k].item.fill_height for k in members]
    # the profiles at one H were fitted against one table: they share its noise
    joint = joint_mu_rel(material, members, [fits[k].mu_rel for k in members], hs)
    log.info("fit: material %s: joint mu_rel = %.4f [%.4f, %.4f] (68 %%, the tables' noise "
             "included; %.4f-%.4f without) from %d profiles at H = %s mm; constant in H: "
             "p = %.3g", material, joint.value, joint.ci_low, joint.ci_high,
             joint.ci_data_low, joint.ci_data_high, len(members),
             ", ".join(f"{x:g}" for x in hs), joint.p_constant)
    if len(members) > 2 and joint.p_constant < P_INCONSISTENT:
        worst = int(np.nanargmax(np.abs(joint.pulls)))
        log.warning("fit: material %s: its profiles do not share one mu_rel (p = %.2g); %s "
                    "sits %.1f errors from the others' joint value: another material, or "
                    "another cell?", material, joint.p_constant,
                    fits[members[worst]].item.profile.source, joint.pulls[worst])
    return joint
