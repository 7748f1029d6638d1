"""How often the mu_rel intervals of `granflow fit` hold the truth (run by `make bench`).

Pseudo-experiments with known mu_rel over mu_rel 0.4-1.1 and H 30-110 mm, in three input
classes, each fitted with a table of the default settings at its H (two tables on
independent streams per H: the table's own noise is part of what an interval covers):

- band-model profiles of 20 000 and of 100 000 slips (a simulate.h5 point; the fit knows
  their errors are a realisation's);
- rendered recordings: a band-model profile of 100 000 slips drawn by `granflow synth` and
  measured by `granflow piv` (60 frames at 0.25 mm/px), fitted from its piv.h5.

Reported per class: the share of 68 % and 95 % intervals holding the truth (with the
binomial error of that share; the 68 % share of chi^2 alone too, without the table's
noise in mu_rel), the median relative half-width, and both against mu_rel, H
and the table's cost (band-model class of 20 000 slips fitted with cheaper tables).
Targets (issue 10): 68 % coverage in 61-75 %, 95 % coverage >= 92 %, median half-width
<= 3 % wherever the profile constrains mu_rel. Results: benchmarks/results/coverage.json
and coverage.png. `python benchmarks/mu_rel_coverage.py --quick` runs a fifth of it;
`--more N` adds N 20 000-slip pseudo-experiments per stored table of the last full run;
`--refit` fits the last full run's pseudo-experiments again with the present tables.
"""

from __future__ import annotations

import json
import pickle
import sys
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_common import RESULTS as OUT  # noqa: E402
from bench_common import series_recording, write_truth_csv  # noqa: E402

from granflow import config  # noqa: E402
from granflow.band import Lattice, simulate_point  # noqa: E402
from granflow.band.cache import ResultCache  # noqa: E402
from granflow.executor import ThreadExecutor  # noqa: E402
from granflow.fitting.mu_rel import DataNoise, fit_mu_rel, model_tables  # noqa: E402
from granflow.fitting.profiles import read_profile  # noqa: E402

EXECUTOR = ThreadExecutor(2)
CACHE = ResultCache.from_config(config.load().run)


def band_runs(items, slips):
    """The pseudo-experiments' profiles, through the result cache (run.cache's default)."""
    task = CACHE.seeded(simulate_point, slips=slips, transient=500, batches=20)
    return EXECUTOR.map(task, items, cost=lambda run: run[0].n_nodes)


def make_table(h, slips, seed):
    """The table `granflow fit` builds at H (its defaults), of `slips` per run, on `seed`;
    timed (its cost is charted), so computed: none of its runs read from the cache."""
    cfg = config.load(None, (f"fit.slips={slips}", f"model.seed={seed}", "run.cache=off"))
    t = time.perf_counter()
    table = model_tables(cfg, [h], EXECUTOR)[h]
    return table, time.perf_counter() - t


def rendered(mu, h, seed, tmp: Path):
    """A band-model profile of 100 000 slips, drawn by synth and measured by piv."""
    truth = band_runs([(Lattice(57.0, 99.0, h, 2.0, float(mu), 16), seed)], 100_000)[0]
    csv = write_truth_csv(tmp / f"truth_{seed}.csv", truth, 0.15)
    return read_profile(series_recording(csv, h, mu, seed, tmp / f"s{seed}",
                                         tmp / f"p{seed}"), 0.15)


def simulate(heights, tables_per_h, per_table, rendered_per_table, cheap):
    """Tables and pseudo-experiments; each pseudo-experiment meets its own table (the
    table's noise is part of what an interval must cover, so tables are varied too)."""
    rng = np.random.default_rng(2013)
    cases, costs = [], {}
    with tempfile.TemporaryDirectory() as tmp:
        for h in heights:
            for q in range(tables_per_h):
                seed = 20130923 + 100 * q  # q = 0: the default table
                tables = {}
                for slips in (20_000, *(cheap if q == 0 else ())):
                    tables[slips], seconds = make_table(h, slips, seed)
                    costs.setdefault(slips, []).append(seconds)
                for slips in (20_000, 100_000):
                    mus = rng.uniform(0.4, 1.1, per_table)
                    runs = [(Lattice(57.0, 99.0, h, 2.0, float(mu), 16),
                             50_000 + 1000 * int(h) + 100 * q + k) for k, mu in enumerate(mus)]
                    for mu, p in zip(mus, band_runs(runs, slips), strict=True):
                        cases.append({"class": f"band {slips // 1000}k", "mu_rel": float(mu),
                                      "H": h, "tables": tables, "r": p.lattice.r,
                                      "omega": p.omega_norm,
                                      "noise": DataNoise(realisation=p.omega_norm_err)})
                for k, mu in enumerate(rng.uniform(0.4, 1.1, rendered_per_table)):
                    prof = rendered(mu, h, 70_000 + 100 * int(h) + 10 * q + k, Path(tmp))
                    cases.append({"class": "rendered", "mu_rel": float(mu), "H": h,
                                  "tables": tables, "r": prof.r, "omega": prof.omega_norm,
                                  "noise": DataNoise.of(prof, 2.0)})
            print(f"H = {h:g} mm simulated, {len(cases)} pseudo-experiments", flush=True)
    return cases, {k: float(np.mean(v)) for k, v in costs.items()}


def fit_all(cases, **options):
    rows = []
    for c in cases:
        for slips, table in c["tables"].items():
            if slips != 20_000 and c["class"] != "band 20k":
                continue
            f = fit_mu_rel(c["r"], c["omega"], c["noise"], table, **options)
            rows.append({"class": c["class"], "mu_rel": c["mu_rel"], "H": c["H"],
                         "value": f.value, "ci_low": f.ci_low, "ci_high": f.ci_high,
                         "ci95_low": f.ci95_low, "ci95_high": f.ci95_high,
                         "table_err": f.table_err, "ci_data_low": f.ci_data_low,
                         "ci_data_high": f.ci_data_high, "identifiable": bool(f.identifiable),
                         "chi2_dof": f.chi2_min / f.dof, "table_slips": slips})
    return rows


def summary(rows):
    hold68 = [r["ci_low"] <= r["mu_rel"] <= r["ci_high"] for r in rows]
    hold95 = [r["ci95_low"] <= r["mu_rel"] <= r["ci95_high"] for r in rows]
    # the 68 % intervals of chi^2 alone, without the table's noise in mu_rel
    data68 = [r["ci_data_low"] <= r["mu_rel"] <= r["ci_data_high"] for r in rows]
    n = len(rows)
    width = [0.5 * (r["ci_high"] - r["ci_low"]) / r["value"] for r in rows if r["identifiable"]]
    return {"n": n, "coverage68": float(np.mean(hold68)) if n else np.nan,
            "coverage68_err": float(np.sqrt(0.68 * 0.32 / n)) if n else np.nan,
            "coverage95": float(np.mean(hold95)) if n else np.nan,
            "coverage68_data": float(np.mean(data68)) if n else np.nan,
            "median_half_width": float(np.median(width)) if width else np.nan,
            "identifiable": float(np.mean([r["identifiable"] for r in rows])) if n else np.nan}


def chart(rows, costs):
    classes = ["band 20k", "band 100k", "rendered"]
    default = [r for r in rows if r["table_slips"] == 20_000]
    fig, axes = plt.subplots(2, 3, figsize=(15, 8), constrained_layout=True)
    for col, (key, edges) in enumerate((("mu_rel", np.linspace(0.4, 1.1, 5)),
                                        ("H", np.array([20, 40, 60, 80, 100, 120])))):
        for cls in classes:
            sel = [r for r in default if r["class"] == cls]
            mids, cov, err, wid = [], [], [], []
            for lo, hi in zip(edges[:-1], edges[1:], strict=True):
                part = [r for r in sel if lo <= r[key] < hi]
                if not part:
                    continue
                s = summary(part)
                mids.append(0.5 * (lo + hi))
                cov.append(s["coverage68"])
                err.append(np.sqrt(0.68 * 0.32 / s["n"]))
                wid.append(100 * s["median_half_width"])
            axes[0, col].errorbar(mids, cov, yerr=err, fmt="o-", capsize=2, label=cls)
            axes[1, col].plot(mids, wid, "o-", label=cls)
        axes[0, col].axhspan(0.61, 0.75, color="tab:green", alpha=0.15, label="target 61-75 %")
        axes[0, col].set(xlabel=key, ylabel="68 % coverage", ylim=(0, 1),
                         title=f"coverage against {key}")
        axes[1, col].axhline(3, color="tab:red", lw=0.8, ls=":", label="3 % target")
        axes[1, col].set(xlabel=key, ylabel="median half-width (%)",
                         title=f"interval width against {key}")
        axes[0, col].legend(fontsize=7)
        axes[1, col].legend(fontsize=7)
    ax, bx = axes[0, 2], axes[1, 2]
    slips = sorted(costs)
    per = [summary([r for r in rows if r["class"] == "band 20k" and r["table_slips"] == s])
           for s in slips]
    secs = [costs[s] for s in slips]
    ax.errorbar(secs, [p["coverage68"] for p in per], yerr=[p["coverage68_err"] for p in per],
                fmt="o-k", capsize=2, label="68 %")
    ax.plot(secs, [p["coverage95"] for p in per], "s--k", label="95 %")
    for s, x, p in zip(slips, secs, per, strict=True):
        ax.annotate(f"{s // 1000}k slips", (x, p["coverage68"]), xytext=(4, -10),
                    textcoords="offset points", fontsize=7)
    ax.axhspan(0.61, 0.75, color="tab:green", alpha=0.15)
    ax.set(xlabel="table cost (s on 2 cores, one H)", ylabel="coverage", ylim=(0, 1),
           title="coverage against table cost (band 20k profiles)")
    ax.legend(fontsize=7)
    bx.plot(secs, [100 * p["median_half_width"] for p in per], "o-k")
    bx.axhline(3, color="tab:red", lw=0.8, ls=":")
    bx.set(xlabel="table cost (s on 2 cores, one H)", ylabel="median half-width (%)",
           title="interval width against table cost")
    fig.savefig(OUT / "coverage.png", dpi=110)


def more_band_cases(per_table: int) -> None:
    """`--more N`: N more 20 000-slip pseudo-experiments per stored default table (the
    tables of the last full run, coverage_cases.pkl), on new streams (900 000 +), fitted
    and summed up with that run's: the class's coverage from three times the cases."""
    with open(OUT / "coverage_cases.pkl", "rb") as fh:
        cases, _ = pickle.load(fh)
    tables = {}
    for c in cases:
        own = tables.setdefault(c["H"], [])
        if all(c["tables"][20_000] is not t for t in own):
            own.append(c["tables"][20_000])
    rng = np.random.default_rng(77)
    more = []
    for h, own in tables.items():
        for q, table in enumerate(own):
            mus = rng.uniform(0.4, 1.1, per_table)
            runs = [(Lattice(57.0, 99.0, h, 2.0, float(mu), 16),
                     900_000 + 1000 * int(h) + 100 * q + k) for k, mu in enumerate(mus)]
            for mu, p in zip(mus, band_runs(runs, 20_000), strict=True):
                more.append({"class": "band 20k", "mu_rel": float(mu), "H": h,
                             "tables": {20_000: table}, "r": p.lattice.r,
                             "omega": p.omega_norm,
                             "noise": DataNoise(realisation=p.omega_norm_err)})
    new = fit_all(more)
    old = [r for r in fit_all([c for c in cases if c["class"] == "band 20k"])
           if r["table_slips"] == 20_000]
    result = {"more": summary(new), "first run": summary(old), "pooled": summary(old + new),
              "rows": new}
    for name, s in result.items():
        if name != "rows":
            print(f"band 20k, {name}: n {s['n']}, 68 % coverage {100 * s['coverage68']:.1f} "
                  f"± {100 * s['coverage68_err']:.1f} %, 95 % {100 * s['coverage95']:.1f} %, "
                  f"median half-width {100 * s['median_half_width']:.2f} %")
    (OUT / "coverage_more.json").write_text(json.dumps(result, indent=1))


def refit_cases() -> None:
    """`--refit`: the stored pseudo-experiments of the last full run (coverage_cases.pkl)
    fitted again with the table the fit builds now at each H (one per H, the default
    seed): the coverage of a changed table or likelihood without simulating the cases
    again. Per class, and below mu_rel = 0.75 where the profile moves fastest."""
    with open(OUT / "coverage_cases.pkl", "rb") as fh:
        cases, _ = pickle.load(fh)
    tables = {h: make_table(h, 20_000, 20130923)[0] for h in sorted({c["H"] for c in cases})}
    rows = fit_all([{**c, "tables": {20_000: tables[c["H"]]}} for c in cases])
    result = {"table_points": {str(h): int(t.mu_rel.size) for h, t in tables.items()},
              "classes": {}, "rows": rows}
    for cls in ("band 20k", "band 100k", "rendered"):
        for region, keep in (("all", lambda r: True), ("mu_rel < 0.75",
                                                      lambda r: r["mu_rel"] < 0.75)):
            s = summary([r for r in rows if r["class"] == cls and keep(r)])
            result["classes"][f"{cls}, {region}"] = s
            print(f"{cls:9s} {region:13s}: n {s['n']:3d}, 68 % coverage "
                  f"{100 * s['coverage68']:.0f} %, 95 % {100 * s['coverage95']:.0f} %, median "
                  f"half-width {100 * s['median_half_width']:.2f} %", flush=True)
    (OUT / "coverage_refit.json").write_text(json.dumps(result, indent=1))


def main() -> None:
    if "--more" in sys.argv:
        return more_band_cases(int(sys.argv[sys.argv.index("--more") + 1]))
    if "--refit" in sys.argv:
        return refit_cases()
    quick = "--quick" in sys.argv
    OUT.mkdir(exist_ok=True)
    heights = [50.0, 90.0] if quick else [30.0, 50.0, 70.0, 90.0, 110.0]
    tables_per_h, per_table, rendered_per_table = (1, 6, 2) if quick else (2, 5, 3)
    start = time.perf_counter()
    cases, costs = simulate(heights, tables_per_h, per_table, rendered_per_table,
                            cheap=[] if quick else [5_000, 10_000])
    with open(OUT / "coverage_cases.pkl", "wb") as fh:  # to refit without simulating again
        pickle.dump((cases, costs), fh)
    rows = fit_all(cases)
    result = {"seconds": time.perf_counter() - start, "table_seconds": costs,
              "classes": {}, "rows": rows}
    for cls in ("band 20k", "band 100k", "rendered"):
        for slips in sorted(costs):
            part = [r for r in rows if r["class"] == cls and r["table_slips"] == slips]
            if part:
                s = summary(part)
                result["classes"][f"{cls}, table {slips // 1000}k"] = s
                print(f"{cls:9s} table {slips // 1000:3d}k: n {s['n']:3d}, 68 % coverage "
                      f"{100 * s['coverage68']:.0f} ± {100 * s['coverage68_err']:.0f} %, 95 % "
                      f"{100 * s['coverage95']:.0f} %, median half-width "
                      f"{100 * s['median_half_width']:.2f} %, identifiable "
                      f"{100 * s['identifiable']:.0f} %", flush=True)
    (OUT / ("coverage_quick.json" if quick else "coverage.json")).write_text(
        json.dumps(result, indent=1))
    chart(rows, costs)
    return cases


if __name__ == "__main__":
    main()
