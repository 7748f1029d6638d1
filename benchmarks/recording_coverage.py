"""mu_rel intervals on recordings of both scene families, and the PIV's radial response
(issue 21 part 4; run by `make bench`).

Recordings of known mu_rel: a band-model profile of 100 000 slips (its own stream, through
the result cache) drawn by one of two renderers and measured by `granflow piv` with the
truth's scale and axis given (the user's calibration: the automatic geometry is measured
elsewhere, benchmarks/calibration_corpus.py):

- "synth": granflow's own renderer (configs/series-scene.toml: 60 frames at 0.25 mm/px);
- "camera": tests/camerascenes, written apart from granflow (a pinhole camera above the
  cell, several appearance variants, 40 frames of 512 px), following the same profile.

mu_rel low (0.4-0.6) and high (0.9-1.2), H where the default tables are in the result
cache (35, 50, 65, 80 mm). The recordings are kept in --work (resumable); then

1. the radial response: each ring's omega against the truth the renderer drew, the truth
   passed through the response the fit models (granflow.fitting.response: the ring's box,
   the working pixel's prefilter, a bead's footprint) and through none, and the footprint
   width that fits best, per family with its spread over recordings;
2. coverage: each recording fitted with the default table at its H in four measurement
   models: "before" (main's: no response, piv.h5's scale error taken as independent per
   ring), "response" (the model read through the rings), "common scale" (the scale error
   as one error common to all rings) and "after" (both, the fit's default now), and
   "measured width" (after, with fit.grain_sampling and the error floor set to the values
   step 4 measures): the share of 68 % and 95 % intervals holding the truth, with its
   binomial error, by family and region (mu_rel low 0.4-0.6, high 0.9-1.2);
3. where a recording's value comes from, step by step from the truth, each step a fit with
   the default table and model (the steps in units of the PIV fit's 68 % half-width): the
   realisation the renderer followed fitted alone (its columns with their own noise, no
   PIV: what the recording can tell at best), those columns read linearly through the
   rings with the PIV profile's noise (the weighting), the profile the renderer drew read
   through the rings (its interpolation between the columns: synth linear, the camera
   renderer PCHIP), and the PIV profile (the rings' own reading);
4. the width of the error model: fit.grain_sampling g and the floor f maximising the
   likelihood of the PIV's departures from the drawn truth read through the rings, averaged
   onto the model's columns as the fit compares them, var = (measurement error)^2 +
   (g d |d omega/dr|)^2 + f^2, per family and over both.

Every coverage counts the intervals as fit_mu_rel reports them (the table's noise in mu_rel
included) and of chi^2 alone (the table's noise left out). `--own`: only the band-model
profiles the recordings follow, each fitted alone (no recording: recording_own_fits.json).
Results: recording_coverage.json in --out. --quick: four recordings (one H), two per family.
"""

from __future__ import annotations

import dataclasses
import json
import os
import shutil
import sys
import time
from pathlib import Path

import numpy as np
from bench_common import RESULTS, series_recording, write_truth_csv

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from camerascenes import VARIANTS  # noqa: E402
from camerascenes import render as camera_render  # noqa: E402
from scenes import camera_truth_settings  # noqa: E402

import granflow  # noqa: E402
from granflow import config  # noqa: E402
from granflow.band import Lattice, simulate_point  # noqa: E402
from granflow.band.cache import ResultCache  # noqa: E402
from granflow.executor import ThreadExecutor  # noqa: E402
from granflow.fitting.mu_rel import DataNoise, fit_mu_rel, model_tables  # noqa: E402
from granflow.fitting.profiles import read_profile  # noqa: E402

EXECUTOR = ThreadExecutor(2)
HEIGHTS = (35.0, 50.0, 65.0, 80.0)
LOW, HIGH = (0.4, 0.6), (0.9, 1.2)
CAMERA_VARIANTS = ("beads_dark_walls", "beads_bright_walls", "beads_mixed_greys",
                   "beads_shadows")
OMEGA = 0.15


def cases(quick: bool) -> list[dict]:
    """Family, mu_rel, H and seed of every recording: per family and H two low and two high
    mu_rel (one each with --quick, at one H)."""
    rng = np.random.default_rng(21)
    heights = HEIGHTS[1:2] if quick else HEIGHTS
    per = 1 if quick else 2
    out = []
    for h in heights:
        for family in ("synth", "camera"):
            for region, (lo, hi) in (("low", LOW), ("high", HIGH)):
                for k in range(per):
                    seed = 400_000 + 1000 * int(h) + 100 * (family == "camera") \
                        + 10 * (region == "high") + k
                    out.append({"family": family, "region": region, "H": h,
                                "mu_rel": round(float(rng.uniform(lo, hi)), 4), "seed": seed,
                                "variant": CAMERA_VARIANTS[(k + 2 * (region == "high")
                                                            + int(h)) % 4]
                                if family == "camera" else "series-scene"})
    return out


def truth_profile(case: dict):
    cache = ResultCache.from_config(config.load().run)
    lat = Lattice(57.0, 99.0, case["H"], 2.0, case["mu_rel"], 16)
    return cache.seeded(simulate_point, slips=100_000, transient=500, batches=20)(
        (lat, case["seed"]))


def record(case: dict, work: Path) -> Path:
    """The recording of one case, measured: work/<name>/piv.h5 beside truth.csv (the band
    profile on its columns) and, for the camera family, the renderer's truth.json."""
    name = f"{case['family']}_H{case['H']:g}_mu{case['mu_rel']:g}_s{case['seed']}"
    d = work / name
    if (d / "piv.h5").exists():
        return d
    d.mkdir(parents=True, exist_ok=True)
    p = truth_profile(case)
    csv = write_truth_csv(d / "truth.csv", p, OMEGA)
    if case["family"] == "synth":
        series_recording(csv, case["H"], case["mu_rel"], case["seed"], d / "synth", d)
        shutil.rmtree(d / "synth")  # 35 MB a recording; piv.h5 keeps what the fit needs
        return d
    # the camera renderer's table profile: the columns, held constant to the walls as
    # synth's interpolation holds them
    table = d / "camera_profile.csv"
    r = np.concatenate([[57.0], p.lattice.r, [99.0]])
    w = np.concatenate([p.omega_norm[:1], p.omega_norm, p.omega_norm[-1:]])
    np.savetxt(table, np.column_stack([r, w]), delimiter=",", header="r_mm,omega_norm",
               comments="")
    spec = {**VARIANTS[case["variant"]], "omega": OMEGA,
            "profile": {"kind": "table", "file": str(table)}}
    camera_render(spec, case["seed"], d / "camera")
    truth = json.loads((d / "camera" / "truth.json").read_text())
    cfg = config.load(None, camera_truth_settings(truth, scale=True, axis=True))
    granflow.measure(d / "camera" / "frames.h5", d, cfg, progress=False)
    (d / "camera" / "frames.h5").unlink()  # 10 MB a recording; the truth stays
    return d


def generate(quick: bool, work: Path) -> list[dict]:
    done = []
    for case in cases(quick):
        t = time.perf_counter()
        try:
            d = record(case, work)
        except Exception as exc:  # a recording refused is a result to report, not a stop
            print(f"{case}: {type(exc).__name__}: {exc}", flush=True)
            continue
        done.append({**case, "dir": str(d)})
        print(f"{d.name}: {time.perf_counter() - t:.0f} s", flush=True)
    return done


FOOTPRINTS = np.round(np.arange(0.0, 2.01, 0.25), 2)
# the paper cell's gap every 5 um: where a profile is read through the rings (the response)
FINE_R = np.linspace(57.0, 99.0, 8401)


def drawn_truth(case: dict):
    """omega/Omega(r) as the renderer drew it: synth interpolates the columns linearly
    (granflow.synthetic.scene), the camera renderer through its table by PCHIP."""
    d = Path(case["dir"])
    if case["family"] == "synth":
        cols = np.loadtxt(d / "truth.csv", delimiter=",", skiprows=1)
        return lambda r: np.interp(r, cols[:, 0], cols[:, 1] / OMEGA)
    prof = json.loads((d / "camera" / "truth.json").read_text())["profile"]
    return lambda r: np.interp(r, prof["r_mm"], prof["omega_norm"])


def measured(case: dict):
    prof = read_profile(Path(case["dir"]) / "piv.h5", OMEGA)
    if prof.realisation_err is None:  # the camera's recordings: the truth's own error
        cols = np.loadtxt(Path(case["dir"]) / "truth.csv", delimiter=",", skiprows=1)
        prof.realisation_err = np.interp(prof.r, cols[:, 0], cols[:, 2] / OMEGA)
    return prof


def response_study(done: list[dict]) -> dict:
    """Each ring's omega against the drawn truth read at the ring's centre and through the
    response with footprints FOOTPRINTS (in units of d_bulk / 2): chi^2 per ring, rms
    over the steep rings (|d omega/dr| d_bulk > 0.05), and the footprint fitting best."""
    rows = []
    for case in done:
        prof, truth = measured(case), drawn_truth(case)
        err = np.hypot(prof.omega_norm_err, prof.realisation_err)
        steep = np.abs(np.gradient(truth(FINE_R), FINE_R))
        steep = np.interp(prof.r, FINE_R, steep) * prof.response.d_bulk > 0.05
        point = truth(prof.r)
        row = {"family": case["family"], "region": case["region"], "H": case["H"],
               "mu_rel": case["mu_rel"], "rings": int(prof.r.size),
               "steep_rings": int(steep.sum()),
               "point": {"chi2_per_ring": float(np.mean(((prof.omega_norm - point) / err) ** 2)),
                         "rms_steep": float(np.sqrt(np.mean((prof.omega_norm - point)[steep] ** 2)))
                         if steep.any() else None},
               "footprints": {}}
        for c in FOOTPRINTS:
            resp = dataclasses.replace(prof.response, footprint=float(c))
            pred = resp.read(FINE_R, truth(FINE_R))
            dev = prof.omega_norm - pred
            row["footprints"][str(c)] = {
                "chi2_per_ring": float(np.mean((dev / err) ** 2)),
                "rms_steep": float(np.sqrt(np.mean(dev[steep] ** 2))) if steep.any() else None,
                "rms_wall_rings": float(np.sqrt(np.mean(dev[[0, 1, -2, -1]] ** 2)))}
        chi = [row["footprints"][str(c)]["chi2_per_ring"] for c in FOOTPRINTS]
        k = int(np.argmin(chi))
        if 0 < k < len(FOOTPRINTS) - 1:  # the parabola's vertex through the three nearest
            y0, y1, y2 = chi[k - 1:k + 2]
            step = FOOTPRINTS[1] - FOOTPRINTS[0]
            row["best_footprint"] = float(FOOTPRINTS[k] + 0.5 * step * (y0 - y2)
                                          / (y0 - 2 * y1 + y2))
        else:
            row["best_footprint"] = float(FOOTPRINTS[k])
        rows.append(row)
    summary = {}
    for family in ("synth", "camera", "both"):
        sel = [r for r in rows if family in ("both", r["family"])]
        if not sel:
            continue
        best = np.array([r["best_footprint"] for r in sel])
        summary[family] = {
            "n": len(sel), "best_footprint_mean": float(best.mean()),
            "best_footprint_sd": float(best.std(ddof=1)) if len(sel) > 1 else None,
            "best_footprint_err": float(best.std(ddof=1) / np.sqrt(len(sel)))
            if len(sel) > 1 else None,
            "chi2_per_ring": {name: float(np.mean([r[name]["chi2_per_ring"] if name == "point"
                                                   else r["footprints"][name]["chi2_per_ring"]
                                                   for r in sel]))
                              for name in ("point", *map(str, FOOTPRINTS))},
            "rms_steep": {name: float(np.sqrt(np.nanmean([
                (r["point"] if name == "point" else r["footprints"][name])["rms_steep"] ** 2
                for r in sel if r["steep_rings"]]))) for name in ("point", *map(str, FOOTPRINTS))},
        }
        s = summary[family]
        print(f"response, {family}: n {s['n']}, best footprint {s['best_footprint_mean']:.2f} "
              f"+- {s['best_footprint_err'] or 0:.2f} (sd {s['best_footprint_sd'] or 0:.2f}); "
              f"chi2/ring point {s['chi2_per_ring']['point']:.2f}, footprint 1: "
              f"{s['chi2_per_ring']['1.0']:.2f}; rms steep point {s['rms_steep']['point']:.4f}"
              f", footprint 1: {s['rms_steep']['1.0']:.4f}", flush=True)
    return {"rows": rows, "summary": summary}


def default_tables(done: list[dict]) -> dict:
    """The default mu_rel table at every H of the recordings (through the result cache)."""
    tables = {}
    for h in sorted({case["H"] for case in done}):
        t = time.perf_counter()
        tables[h] = model_tables(config.load(), [h], EXECUTOR)[h]
        print(f"table at H = {h:g} mm: {time.perf_counter() - t:.0f} s", flush=True)
    return tables


def coverage(done: list[dict], tables: dict, width: dict) -> dict:
    """Every recording fitted with the default table at its H, with and without the
    response, and with the error model's width measured (`width`: width_study's both
    families); the shares of intervals holding the truth by family and region."""
    rows = []
    widths = {"grain_sampling": width["grain_sampling"], "error_floor": width["floor"]}
    for case in done:
        h = case["H"]
        prof = measured(case)
        split = DataNoise.of(prof, prof.response.d_bulk)  # the scale error common to all
        folded = dataclasses.replace(split, measurement=prof.omega_norm_err, systematic=None)
        for model, noise, response, options in (
                ("before", folded, None, {}), ("response", folded, prof.response, {}),
                ("common scale", split, None, {}), ("after", split, prof.response, {}),
                ("measured width", split, prof.response, widths)):
            f = fit_mu_rel(prof.r, prof.omega_norm, noise, tables[h], response=response,
                           **options)
            rows.append(fit_row(case, model, f))
    return {"rows": rows, "summary": shares(rows, MODELS)}


def fit_row(case: dict, model: str, f) -> dict:
    """One fit of one case: its intervals as fit_mu_rel reports them (the table's noise in
    mu_rel included) and of chi^2 alone (ci_data_*), and its pull."""
    return {**{k: case[k] for k in ("family", "region", "H", "mu_rel", "seed", "variant")},
            "model": model, "value": f.value, "ci_low": f.ci_low, "ci_high": f.ci_high,
            "ci95_low": f.ci95_low, "ci95_high": f.ci95_high, "table_err": f.table_err,
            "ci_data_low": f.ci_data_low, "ci_data_high": f.ci_data_high,
            "ci95_data_low": f.ci95_data_low, "ci95_data_high": f.ci95_data_high,
            "identifiable": bool(f.identifiable), "chi2_dof": f.chi2_min / f.dof,
            "pull": (f.value - case["mu_rel"]) / (0.5 * (f.ci_high - f.ci_low))
            if f.identifiable else None}


def shares(rows: list[dict], models) -> dict:
    """share() of the rows of each model, by family and region, printed."""
    result = {}
    for model in models:
        for family in ("synth", "camera", "both"):
            for region in ("low", "high", "all"):
                sel = [r for r in rows if r["model"] == model and family in ("both", r["family"])
                       and region in ("all", r["region"])]
                if sel:
                    result[f"{model}, {family}, {region}"] = share(sel)
    for key, s in result.items():
        print(f"{key:28s}: n {s['n']:2d}, 68 % {s['hold68']:2d} ({100 * s['coverage68']:.0f} "
              f"+- {100 * s['coverage68_err']:.0f} %; chi^2 alone {s['hold68_data']:2d}), "
              f"95 % {s['hold95']:2d} ({100 * s['coverage95']:.0f} +- "
              f"{100 * s['coverage95_err']:.0f} %; chi^2 alone {s['hold95_data']:2d}), "
              f"mean pull {s['mean_pull']:+.2f}, median chi2/dof {s['median_chi2_dof']:.2f}",
              flush=True)
    return result


def own_fits(quick: bool) -> dict:
    """`--own`: the band-model profiles the recordings follow, each fitted alone with the
    default table at its H (no rendering, no PIV; no recording needed): what the table and
    the likelihood give before any measurement, with and without the table's noise."""
    done = cases(quick)
    tables = default_tables(done)
    rows = []
    for case in done:
        p = truth_profile(case)
        rows.append(fit_row(case, "own", fit_mu_rel(
            p.lattice.r, p.omega_norm, DataNoise(realisation=p.omega_norm_err),
            tables[case["H"]])))
    return {"rows": rows, "summary": shares(rows, ("own",))}


def chain_study(done: list[dict], tables: dict) -> dict:
    """Where each recording's mu_rel comes from (module docstring, step 3): the fits of the
    realisation alone, of its columns read linearly through the rings, of the drawn profile
    through the rings, and of the PIV profile; the mean of each step by family and region
    in units of the PIV fit's 68 % half-width."""
    rows = []
    for case in done:
        table, prof = tables[case["H"]], measured(case)
        cols = np.loadtxt(Path(case["dir"]) / "truth.csv", delimiter=",", skiprows=1)
        noise = DataNoise.of(prof, prof.response.d_bulk)
        own = fit_mu_rel(cols[:, 0], cols[:, 1] / OMEGA,
                         DataNoise(realisation=cols[:, 2] / OMEGA), table)
        linear = prof.response.read(FINE_R, np.interp(FINE_R, cols[:, 0], cols[:, 1] / OMEGA))
        drawn = prof.response.read(FINE_R, drawn_truth(case)(FINE_R))
        fits = {"own": own}
        for name, values in (("linear", linear), ("drawn", drawn), ("piv", prof.omega_norm)):
            fits[name] = fit_mu_rel(prof.r, values, noise, table, response=prof.response)
        half = 0.5 * (fits["piv"].ci_high - fits["piv"].ci_low)
        rows.append({**{k: case[k] for k in ("family", "region", "H", "mu_rel", "variant")},
                     **{name: f.value for name, f in fits.items()}, "piv_half_width": half,
                     "own_half_width": 0.5 * (own.ci_high - own.ci_low)})
    steps = (("realisation", "own", "mu_rel"), ("weighting", "linear", "own"),
             ("interpolation", "drawn", "linear"), ("rings", "piv", "drawn"),
             ("total", "piv", "mu_rel"))
    summary = {}
    for family in ("synth", "camera"):
        for region in ("low", "high"):
            sel = [r for r in rows if r["family"] == family and r["region"] == region]
            if not sel:
                continue
            summary[f"{family}, {region}"] = s = {
                name: float(np.mean([(r[a] - r[b]) / r["piv_half_width"] for r in sel]))
                for name, a, b in steps}
            s["n"] = len(sel)
            print(f"chain, {family}, {region} (n {len(sel)}), in PIV half-widths: "
                  + ", ".join(f"{name} {s[name]:+.2f}" for name, *_ in steps), flush=True)
    return {"rows": rows, "summary": summary}


def width_study(done: list[dict], tables: dict) -> dict:
    """fit.grain_sampling g and the floor f measured (module docstring, step 4): maximum
    likelihood over the columns of the recordings, per family and over both, with the
    mean chi^2 per column at the measured values and at the defaults."""
    from scipy.optimize import minimize

    from granflow.config import SCHEMA
    from granflow.fitting.mu_rel import onto_columns

    columns = {}
    for case in done:
        table, prof = tables[case["H"]], measured(case)
        pred = prof.response.read(FINE_R, drawn_truth(case)(FINE_R))
        own = prof.omega_norm_err if prof.scale_err is None else np.sqrt(
            np.maximum(prof.omega_norm_err**2 - prof.scale_err**2, 0.0))
        rc, dev, err, _ = onto_columns(prof.r, prof.omega_norm - pred, own, table.r,
                                       table.cell_size)
        model = onto_columns(prof.r, pred, own, table.r, table.cell_size)[1]
        steep = np.abs(np.gradient(model, rc)) * prof.response.d_bulk
        columns.setdefault(case["family"], []).append((dev, err, steep))
    columns["both"] = columns.get("synth", []) + columns.get("camera", [])

    def variance(p, err, steep):
        return err**2 + (p[0] * steep) ** 2 + p[1] ** 2

    def nll(p, sel):
        total = 0.0
        for dev, err, steep in sel:
            var = variance(np.abs(p), err, steep)
            total += float(np.sum(dev**2 / var + np.log(var)))
        return total

    def chi2(p, sel):
        return float(np.mean(np.concatenate([dev**2 / variance(p, err, steep)
                                             for dev, err, steep in sel])))

    defaults = (SCHEMA["fit"]["grain_sampling"].default, SCHEMA["zones"]["error_floor"].default)
    out = {}
    for family, sel in columns.items():
        if not sel:
            continue
        best = np.abs(minimize(nll, [0.05, 0.001], args=(sel,), method="Nelder-Mead",
                               options={"xatol": 1e-6, "fatol": 1e-6}).x)
        out[family] = {"grain_sampling": float(best[0]), "floor": float(best[1]),
                       "columns": int(sum(dev.size for dev, _, _ in sel)),
                       "chi2_per_column": chi2(best, sel),
                       "chi2_per_column_defaults": chi2(defaults, sel)}
        print(f"width, {family}: grain_sampling {best[0]:.3f}, floor {best[1]:.5f} over "
              f"{out[family]['columns']} columns; chi2/column {out[family]['chi2_per_column']:.2f}"
              f" (defaults {defaults}: {out[family]['chi2_per_column_defaults']:.2f})",
              flush=True)
    return out


MODELS = ("before", "response", "common scale", "after", "measured width")


def share(rows: list[dict]) -> dict:
    """Counts and shares of intervals holding the truth; the binomial error of the share at
    the nominal rate (68 %, 95 %), and the mean pull."""
    n = len(rows)
    h68 = sum(r["ci_low"] <= r["mu_rel"] <= r["ci_high"] for r in rows)
    h95 = sum(r["ci95_low"] <= r["mu_rel"] <= r["ci95_high"] for r in rows)
    d68 = sum(r["ci_data_low"] <= r["mu_rel"] <= r["ci_data_high"] for r in rows)
    d95 = sum(r["ci95_data_low"] <= r["mu_rel"] <= r["ci95_data_high"] for r in rows)
    pulls = [r["pull"] for r in rows if r["pull"] is not None]
    return {"n": n, "hold68": int(h68), "hold95": int(h95), "hold68_data": int(d68),
            "hold95_data": int(d95), "coverage68": h68 / n,
            "coverage68_err": float(np.sqrt(0.68 * 0.32 / n)), "coverage95": h95 / n,
            "coverage95_err": float(np.sqrt(0.95 * 0.05 / n)),
            "mean_pull": float(np.mean(pulls)) if pulls else float("nan"),
            "median_chi2_dof": float(np.median([r["chi2_dof"] for r in rows]))}


def main() -> None:
    quick = "--quick" in sys.argv
    out = Path(sys.argv[sys.argv.index("--out") + 1]) if "--out" in sys.argv else RESULTS
    work = Path(sys.argv[sys.argv.index("--work") + 1]) if "--work" in sys.argv else \
        out / ("recordings_quick" if quick else "recordings")
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if "--own" in sys.argv:
        result = {**own_fits(quick), "seconds": time.perf_counter() - start}
        name = "recording_own_fits_quick.json" if quick else "recording_own_fits.json"
        (out / name).write_text(json.dumps(result, indent=1))
        return
    done = generate(quick, work)
    if "--generate-only" in sys.argv:
        return
    if not done:
        sys.exit("recording_coverage: no recording was measured (see above)")
    tables = default_tables(done)
    width = width_study(done, tables)
    result = {"cases": done, "response": response_study(done), "width": width,
              "coverage": coverage(done, tables, width["both"]),
              "chain": chain_study(done, tables), "seconds": time.perf_counter() - start}
    name = "recording_coverage_quick.json" if quick else "recording_coverage.json"
    (out / name).write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    main()
