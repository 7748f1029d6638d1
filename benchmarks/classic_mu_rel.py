"""Whether mu_rel can be fitted from a classic split-bottom cell's surface profile.

The cell of classic_cell.py (no inner cylinder, R_s = 85 mm, R_o = 105 mm, l = 2 mm,
16 neighbours). At H = 30, 45, 60 mm the band model runs at mu_rel = 0.4 ... 1.6 and
granflow.fitting.identifiability predicts the relative error of a fit of mu_rel from one
profile measured in rings of 1 mm to 0.003 Omega (the paper cell's promise), with the fit's
default table (4 replicas x 20 000 slips). Beside it, how far the profile's erf centre R_c
and width W move over the whole mu_rel range, in units of their own fit errors.
Writes classic_mu_rel.json into benchmarks/results (or --out); --quick: 8 000 slips a point.

Then (not with --quick) the fits' own intervals, before any recording: 18 band-model
profiles of 100 000 slips on their own streams (H = 45 mm, 12 mu_rel, and 60 mm, 6: the
profiles docs/classic-cell.md's recordings were drawn from), each fitted alone with the
default table at its H, with the error floor and without, and the share of 68 % and 95 %
intervals holding the truth, of chi^2 alone and as fit_mu_rel reports them, with the
table's noise in mu_rel as its own replicas measure it (the spread of the replicas' fits
over sqrt(R)), beyond the part the covariance carries, added in quadrature to each side.
Writes classic_own_fits.json.
"""

from __future__ import annotations

import json

import numpy as np
from bench_common import options

from granflow import config
from granflow.band import Lattice, simulate_point
from granflow.band.cache import ResultCache
from granflow.executor import ThreadExecutor
from granflow.fitting.classic import fit_classic
from granflow.fitting.identifiability import RING_NOISE, mu_rel_identifiability
from granflow.fitting.mu_rel import DataNoise, fit_mu_rel, model_tables

R_OUTER, R_SPLIT, CELL_SIZE = 105.0, 85.0, 2.0
MU_REL = np.array([0.4, 0.6, 0.8, 1.0, 1.3, 1.6])
FILL_HEIGHT = np.array([30.0, 45.0, 60.0])
TABLE_SLIPS = 4 * 20_000  # fit.replicas x fit.slips, the defaults


def main() -> None:
    args = options(__doc__)
    slips = 8_000 if args.quick else 20_000
    points = [[simulate_point(Lattice(0.0, R_OUTER, h, CELL_SIZE, mu, 16, R_SPLIT),
                              slips=slips, transient=500, batches=20, seed=20130923)
               for h in FILL_HEIGHT] for mu in MU_REL]
    r = points[0][0].lattice.r
    omega = np.array([[p.omega_norm for p in row] for row in points])
    err = np.array([[p.omega_norm_err for p in row] for row in points])
    rel = mu_rel_identifiability(MU_REL, FILL_HEIGHT, r, omega, err,
                                 np.full((MU_REL.size, FILL_HEIGHT.size), slips),
                                 table_slips=TABLE_SLIPS, noise=RING_NOISE)
    fits = [[fit_classic(r, p.omega_norm, p.omega_norm_err, R_OUTER, error_floor=0.002,
                         realisation=True)
             for p in row] for row in points]
    rows = []
    for k, h in enumerate(FILL_HEIGHT):
        r_c = np.array([fits[m][k].r_c for m in range(MU_REL.size)])
        r_c_err = np.array([fits[m][k].r_c_err for m in range(MU_REL.size)])
        width = np.array([fits[m][k].width for m in range(MU_REL.size)])
        width_err = np.array([fits[m][k].width_err for m in range(MU_REL.size)])
        rows.append({"H": float(h), "mu_rel": MU_REL.tolist(),
                     "relative_error": rel[:, k].tolist(),
                     "R_c": r_c.tolist(), "R_c_err": r_c_err.tolist(),
                     "W": width.tolist(), "W_err": width_err.tolist(),
                     "dome_fraction": [points[m][k].dome_fraction for m in range(MU_REL.size)],
                     "R_c_span_in_errors": float(np.ptp(r_c) / np.median(r_c_err)),
                     "W_span_in_errors": float(np.ptp(width) / np.median(width_err))})
        print(f"H = {h:g} mm: sigma(mu_rel)/mu_rel = "
              + ", ".join(f"{mu:g}: {e:.3g}" for mu, e in zip(MU_REL, rel[:, k], strict=True))
              + f"; R_c {r_c.min():.2f}-{r_c.max():.2f} mm (err {np.median(r_c_err):.2f}), "
              f"W {width.min():.2f}-{width.max():.2f} mm (err {np.median(width_err):.2f})")
    (args.out / "classic_mu_rel.json").write_text(json.dumps(
        {"slips": slips, "table_slips": TABLE_SLIPS, "ring_noise": RING_NOISE, "rows": rows},
        indent=1))
    if not args.quick:
        own_fits(args.out)


# (H, mu_rel, seed) of the profiles of docs/classic-cell.md's 18 recordings
OWN_CASES = ((45.0, 0.5, 101), (45.0, 1.0, 102), (45.0, 0.7, 103), (45.0, 1.3, 104),
             (45.0, 0.6, 105), (45.0, 1.15, 106), (45.0, 0.45, 107), (45.0, 0.55, 108),
             (45.0, 0.8, 109), (45.0, 0.9, 110), (45.0, 1.05, 111), (45.0, 1.25, 112),
             (60.0, 0.5, 201), (60.0, 0.65, 202), (60.0, 0.8, 203), (60.0, 0.95, 204),
             (60.0, 1.1, 205), (60.0, 1.3, 206))


def intervals(fit) -> dict:
    """The fit's intervals, of chi^2 alone ("ci68", "ci95") and as fit_mu_rel reports them,
    with the table's noise in mu_rel (the replicas' spread over sqrt(R)) beyond what the
    covariance carries of it ("table_spread_cov") added in quadrature to each side
    ("ci68_spread", "ci95_spread")."""
    return {"value": fit.value, "ci68": [fit.ci_data_low, fit.ci_data_high],
            "ci95": [fit.ci95_data_low, fit.ci95_data_high],
            "chi2_dof": fit.chi2_min / fit.dof, "table_spread": fit.table_err,
            "table_spread_cov": fit.table_err_cov,
            "ci68_spread": [fit.ci_low, fit.ci_high], "ci95_spread": [fit.ci95_low,
                                                                    fit.ci95_high]}


def own_fits(out) -> None:
    """The module docstring's second part: the classic profiles' own fits."""
    cfg = config.load(None, ("cell.r_inner=0", f"cell.r_outer={R_OUTER}",
                             f"cell.r_split={R_SPLIT}"))
    cache = ResultCache.from_config(cfg.run)
    tables = model_tables(cfg, sorted({h for h, _, _ in OWN_CASES}), ThreadExecutor(2))
    rows = []
    for h, mu, seed in OWN_CASES:
        p = cache.seeded(simulate_point, slips=100_000, transient=500, batches=20)(
            (Lattice(0.0, R_OUTER, h, CELL_SIZE, mu, 16, R_SPLIT), seed))
        row = {"H": h, "mu_rel": mu, "seed": seed}
        for name, floor in (("floor", cfg.zones.error_floor), ("no floor", 1e-6)):
            row[name] = intervals(fit_mu_rel(
                p.lattice.r, p.omega_norm, DataNoise(realisation=p.omega_norm_err), tables[h],
                error_floor=floor))
        rows.append(row)
    summary = {}
    for name in ("floor", "no floor"):
        for ci in ("ci68", "ci95", "ci68_spread", "ci95_spread"):
            summary[f"{name}, {ci}"] = int(sum(r[name][ci][0] <= r["mu_rel"] <= r[name][ci][1]
                                               for r in rows))
        print(f"own fits, {name}: 68 % {summary[name + ', ci68']}/{len(rows)}, 95 % "
              f"{summary[name + ', ci95']}/{len(rows)}; with the table's spread: 68 % "
              f"{summary[name + ', ci68_spread']}/{len(rows)}, 95 % "
              f"{summary[name + ', ci95_spread']}/{len(rows)}", flush=True)
    (out / "classic_own_fits.json").write_text(json.dumps({"rows": rows, "summary": summary},
                                                          indent=1))


if __name__ == "__main__":
    main()
