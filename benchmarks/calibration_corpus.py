"""The calibration against an independent renderer: every variant of tests/camerascenes
(a pinhole camera above the cell, written apart from granflow's own scenes) rendered with a
few seeds and measured by the shipped `granflow piv` CLI in three modes: axis and scale
"auto", scale given (the truth) with the axis "auto", both given. Per run: the exit code and
stderr, RMS and max of (omega - truth)/Omega over the rings kept, the share of rings whose
+-omega_err covers the truth, and from piv.h5's /calibration the pulls (measured - truth) /
stated error of the walls' scale and of each axis coordinate, and whether a tilt was
reported or rectified. Writes calibration_corpus.{json,png} into benchmarks/results (or
--out) and prints a summary; --quick: 2 seeds, 30 frames. With the environment variable
CORPUS_FROM=calibration_corpus.json the runs recorded there are summarised and charted
again, without measuring. With CORPUS_CALIBRATION=1 only the calibration is measured
(granflow.piv.geometry.calibrate in process, axis "auto" with the scale "auto" and given,
and both given: a correct axis must not be refused), on both
families: the camera scenes and granflow's own scene with tests/scenes.py's departures
(vignetting, a bright rim, shadows, tilted views); written to calibration_only.{json,png}
(the pulls of scale and axis per variant, the refusals by key), a minute a scene where the
whole corpus takes ten; CORPUS_FROM=calibration_only.json charts such a record again.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import h5py  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_common import options  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from camerascenes import VARIANTS, render  # noqa: E402
from scenes import LOOKS_CELL, LOOKS_MM, camera_truth_settings, granflow_looks  # noqa: E402

GRANFLOW = REPO / ".venv" / "bin" / "granflow"
LIMITS = (0.002, 0.005)  # omega/Omega rms: good, and the line beyond which a result is wrong
MODES = ("auto", "scale given", "both given")
TILT_WORDS = ("walls are ellipses", "flow turns as in an elliptic view")  # the walls', the flow's


def tilt_said(text: str) -> bool:
    return any(words in text for words in TILT_WORDS)


def mode_settings(mode: str, truth: dict) -> list[str]:
    """The --set options of one mode: the cell from the truth, the camera as the mode says."""
    auto = {"auto": ['camera.center_px="auto"', 'camera.mm_per_px="auto"'],
            "scale given": ['camera.center_px="auto"'], "both given": []}[mode]
    sets = camera_truth_settings(truth, scale=mode != "auto", axis=mode == "both given")
    return [arg for item in sets + auto for arg in ("--set", item)]


def _attr(attrs, key):
    value = attrs.get(key)
    if value is None:
        return None
    value = np.asarray(value)
    return value.tolist() if value.dtype.kind in "fiu" else str(value)


def axis_error(cal: dict, i: int) -> float:
    """The stated error of the axis used, coordinate i: the flow's where it is the flow's
    (piv.h5 written before the flow's axis have none), else the walls'."""
    if cal.get("center_px_from") == "flow":
        return cal["center_px_flow_err"][i]
    return cal["center_px_err"] if cal["center_px_err"] is not None else math.nan


def read_run(piv_h5: Path, truth: dict) -> dict:
    """The errors of a measured profile against the truth, and the calibration's pulls."""
    prof = truth["profile"]
    seen = prof.get("omega_norm_seen", prof["omega_norm"])  # what the grains show
    with h5py.File(piv_h5) as f:
        r = f["profile/r"][:]
        w = f["profile/omega_norm"][:]
        err = f["profile/omega_err"][:] / truth["omega"]
        cal = {k: _attr(f["calibration"].attrs, k) for k in
               ("center_px", "center_px_err", "mm_per_px", "mm_per_px_walls",
                "mm_per_px_walls_err", "stretch", "scale_method", "method", "center_px_from",
                "center_px_flow", "center_px_flow_err")}
    kept = np.isfinite(w)
    dev = w[kept] - np.interp(r[kept], prof["r_mm"], seen)
    out = {"rings": int(kept.sum()), "rings_total": int(len(r)),
           "rms": float(np.sqrt(np.mean(dev**2))) if kept.any() else None,
           "max": float(np.max(np.abs(dev))) if kept.any() else None,
           "coverage": float(np.mean(np.abs(dev) <= err[kept])) if kept.any() else None,
           "calibration": cal,
           "rings_r_mm": r[kept].tolist(), "rings_error": dev.tolist(),
           "rings_omega_err": err[kept].tolist()}  # per ring, in units of Omega
    pulls = {}
    if cal["mm_per_px_walls"] is not None and np.isfinite(cal["mm_per_px_walls_err"] or np.nan):
        pulls["scale"] = (cal["mm_per_px_walls"] - truth["mm_per_px"]) / cal["mm_per_px_walls_err"]
    for i, axis in enumerate("xy"):
        pulls[f"axis_{axis}"] = (cal["center_px"][i] - truth["center_px"][i]) \
            / axis_error(cal, i)
    out["pulls"] = {k: float(v) for k, v in pulls.items() if np.isfinite(v)}
    out["errors"] = {"scale_rel": (cal["mm_per_px"] / truth["mm_per_px"] - 1),
                     "axis_px": float(np.hypot(*(np.array(cal["center_px"])
                                                 - np.array(truth["center_px"]))))}
    return out


def measure(frames_h5: Path, truth: dict, mode: str, out: Path) -> dict:
    """One `granflow piv` run of the CLI, and what it wrote."""
    cmd = [str(GRANFLOW), "piv", str(frames_h5), "-q", "-o", str(out),
           *mode_settings(mode, truth)]
    start = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True)
    run = {"mode": mode, "exit": proc.returncode, "stderr": proc.stderr.strip()[-3000:],
           "seconds": time.perf_counter() - start}
    if proc.returncode == 0:
        run.update(read_run(out / "piv.h5", truth))
        stretch = run["calibration"]["stretch"]
        run["tilt_reported"] = stretch is not None or tilt_said(proc.stderr)
    else:
        run["tilt_reported"] = tilt_said(proc.stderr)
    return run


def corpus(seeds, frames: int, work: Path, log, checkpoint) -> list[dict]:
    """All variants x seeds x modes; `checkpoint(runs)` after each scene (a long run
    stopped early keeps what it measured)."""
    runs = []
    for name in VARIANTS:
        for seed in seeds:
            scene = render(name, seed, work / f"{name}-{seed}", frames=frames)
            truth = json.loads((scene / "truth.json").read_text())
            for mode in MODES:
                run = measure(scene / "frames.h5", truth, mode, work / "piv")
                run.update(variant=name, seed=seed, round=truth["round"],
                           tilt_deg=truth["tilt_deg"])
                runs.append(run)
                log(run)
                shutil.rmtree(work / "piv", ignore_errors=True)
            shutil.rmtree(scene)
            checkpoint(runs)
    return runs


def _rms(values):
    values = np.asarray([v for v in values if v is not None and np.isfinite(v)])
    return (float(np.sqrt(np.mean(values**2))), len(values)) if len(values) else (None, 0)


def summarise(runs: list[dict]) -> dict:
    """The counts the rework is judged by."""
    s = {"runs": len(runs)}
    s["false_tilts"] = sorted({f"{r['variant']}/{r['seed']}/{r['mode']}" for r in runs
                               if r["round"] and r["tilt_reported"]})
    s["true_tilts_missed"] = sorted({f"{r['variant']}/{r['seed']}/{r['mode']}" for r in runs
                                     if not r["round"] and r["exit"] == 0
                                     and not r["tilt_reported"]})
    given = [r for r in runs if r["mode"] != "auto" and r["exit"] != 0]
    # the given scale (the truth) refused as disagreeing with the walls
    s["false_refusals_of_given_scale"] = sorted(
        f"{r['variant']}/{r['seed']}/{r['mode']}" for r in given
        if "disagrees with the walls" in r["stderr"])
    s["no_cell_found_with_scale_given"] = sorted(
        f"{r['variant']}/{r['seed']}/{r['mode']}" for r in given
        if "found no cell" in r["stderr"])
    reasons = {}
    for r in runs:
        if r["exit"] != 0:
            why = r["stderr"].splitlines()[-1][:90] if r["stderr"] else f"exit {r['exit']}"
            reasons[why] = reasons.get(why, 0) + 1
    s["refusals_by_message"] = dict(sorted(reasons.items(), key=lambda kv: -kv[1]))
    s["silent_errors"] = sorted(f"{r['variant']}/{r['seed']}/{r['mode']}" for r in runs
                                if r["exit"] == 0 and r["rms"] is not None
                                and r["rms"] > LIMITS[1])
    for mode in MODES:
        mine = [r for r in runs if r["mode"] == mode]
        ok = [r for r in mine if r["exit"] == 0 and r["rms"] is not None]
        rms = np.array([r["rms"] for r in ok])
        keys = [refusal_key(r["stderr"].splitlines()[-1] if r["stderr"] else "")
                for r in mine if r["exit"] != 0]
        entry = {"runs": len(mine), "refused": len(mine) - len(ok),
                 "refused_by_key": {k: keys.count(k) for k in sorted(set(keys))},
                 "rms_median": float(np.median(rms)) if len(ok) else None,
                 "within_0.002": int(np.sum(rms <= LIMITS[0])),
                 "within_0.005": int(np.sum(rms <= LIMITS[1])),
                 "coverage_median": float(np.median([r["coverage"] for r in ok]))
                 if ok else None}
        for q in ("scale", "axis_x", "axis_y"):
            entry[f"pull_rms_{q}"], entry[f"pull_n_{q}"] = _rms(
                [r.get("pulls", {}).get(q) for r in ok])
        s[mode] = entry
    return s


def chart(runs: list[dict], summary: dict, path: Path, quick: bool) -> None:
    names = list(dict.fromkeys(r["variant"] for r in runs))
    fig, (ax, *pax) = plt.subplots(1, 4, figsize=(19, 6.5),
                                   gridspec_kw={"width_ratios": [3.2, 1, 1, 1]})
    colours = dict(zip(MODES, ("C0", "C1", "C2"), strict=True))
    top = 0.3
    for k, mode in enumerate(MODES):
        for r in (r for r in runs if r["mode"] == mode):
            x = names.index(r["variant"]) + (k - 1) * 0.25
            if r["exit"] == 0 and r["rms"] is not None:
                ax.plot(x, max(r["rms"], 1e-5), "o", ms=4, color=colours[mode])
            else:
                ax.plot(x, top, "x", ms=6, color=colours[mode])
        ax.plot([], [], "o", color=colours[mode], label=f"{mode} (x at top: refused)")
    for limit, style in zip(LIMITS, (":", "--"), strict=True):
        ax.axhline(limit, color="k", ls=style, lw=0.8)
        ax.text(len(names) - 0.5, limit * 1.08, f"{limit:g} Omega", ha="right", fontsize=8)
    ax.set_yscale("log")
    ax.set_ylim(3e-5, 0.5)
    ax.set_xticks(range(len(names)))
    ax.set_xticklabels(names, rotation=70, ha="right", fontsize=7)
    ax.set_ylabel("RMS (omega - truth) / Omega over the rings kept")
    ax.legend(fontsize=8, loc="lower left")
    ax.set_title("granflow piv on the independent scenes" + (" (quick: 2 seeds)" if quick
                                                            else ""))
    grid = np.linspace(-6, 6, 241)
    for a, q in zip(pax, ("scale", "axis_x", "axis_y"), strict=True):
        for mode in MODES:
            vals = np.array([r["pulls"][q] for r in runs
                             if r["mode"] == mode and q in r.get("pulls", {})])
            if len(vals):
                a.hist(np.clip(vals, -6, 6), bins=np.linspace(-6, 6, 25), density=True,
                       histtype="step", color=colours[mode], label=f"{mode} ({len(vals)})")
        a.plot(grid, np.exp(-grid**2 / 2) / np.sqrt(2 * np.pi), "k-", lw=1, label="N(0, 1)")
        a.set_title(f"pull of {q.replace('_', ' ')} (clipped at +-6)", fontsize=9)
        a.set_xlabel("(measured - truth) / stated error")
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def print_summary(s: dict) -> None:
    print(f"calibration corpus: {s['runs']} runs")
    for key in ("false_tilts", "true_tilts_missed", "false_refusals_of_given_scale",
                "no_cell_found_with_scale_given", "silent_errors"):
        print(f"  {key.replace('_', ' ')}: {len(s[key])}" + (f"  ({', '.join(s[key])})"
                                                            if s[key] else ""))
    for why, n in s["refusals_by_message"].items():
        print(f"  refused {n}x: {why}")
    for mode in MODES:
        e = s[mode]
        med = "-" if e["rms_median"] is None else f"{e['rms_median']:.4f}"
        pulls = ", ".join(
            f"{q} {e[f'pull_rms_{q}']:.2f} (n={e[f'pull_n_{q}']})"
            if e[f"pull_rms_{q}"] is not None else f"{q} -"
            for q in ("scale", "axis_x", "axis_y"))
        print(f"  {mode}: refused {e['refused']}/{e['runs']} {e['refused_by_key']}, "
              f"median RMS {med}, "
              f"<=0.002: {e['within_0.002']}, <=0.005: {e['within_0.005']}; pull rms: {pulls}")


def calibrate_only(path: Path, cell: dict, mm_per_px, truth_centre, truth_mm: float,
                   axis: str = '"auto"') -> dict:
    """calibrate() on one recording, the axis "auto" (or `axis`, as camera.center_px): the
    refusal, or the pulls of the walls' scale and of the axis against the truth, and
    whether a tilt was found."""
    import io
    import logging

    from granflow import config
    from granflow.errors import InputError
    from granflow.frames.readers import open_frames
    from granflow.piv.geometry import calibrate

    said = io.StringIO()
    handler = logging.StreamHandler(said)
    logging.getLogger("granflow").addHandler(handler)
    sets = [f"cell.{k}={v}" for k, v in cell.items()] + [
        "camera.fps=60", f"camera.mm_per_px={mm_per_px}", f"camera.center_px={axis}"]
    source = open_frames(str(path))
    try:
        cal = calibrate(config.load(None, sets), source, source.info)
    except InputError as exc:
        return {"refused": str(exc), "tilt": tilt_said(str(exc))}
    finally:
        logging.getLogger("granflow").removeHandler(handler)
    axis = [cal.center_px[i] - truth_centre[i] for i in (0, 1)]
    axis_err = (cal.center_px_flow_err if cal.center_px_from == "flow"
                else (cal.center_px_err, cal.center_px_err))
    rel, rel_err = cal.mm_per_px_walls / truth_mm - 1, cal.mm_per_px_walls_err / truth_mm
    return {"refused": None, "tilt": cal.stretch is not None, "scale_rel": rel,
            "scale_err_rel": rel_err, "axis_px": axis, "axis_err_px": max(axis_err),
            "axis_from": cal.center_px_from,
            "pulls": {"scale": rel / rel_err, "axis_x": axis[0] / axis_err[0],
                      "axis_y": axis[1] / axis_err[1]}, "said": said.getvalue()[-1500:]}


def granflow_scenes(work: Path, frames: int):
    """granflow's own scene and its departures (tests/scenes.py granflow_looks), each
    written to an HDF5 file: (name, frames.h5, axis, round)."""
    for name, frames_of, centre, deg in granflow_looks(work, frames):
        path = work / f"granflow_{name}.h5"
        with h5py.File(path, "w") as f:
            f.create_dataset("frames", data=frames_of).attrs["fps"] = 60.0
        yield name, path, centre, deg == 0


def calibration_corpus(seeds, frames: int, work: Path, log, checkpoint) -> list[dict]:
    """Both families, each recording in both modes; `checkpoint(runs)` after each."""
    cell_keys = ("r_inner", "r_outer", "d_bulk", "d_wall")
    runs = []
    scenes = []
    for name, path, centre, round_ in granflow_scenes(work, frames):
        scenes.append(("granflow", name, 0, path, LOOKS_CELL, centre, LOOKS_MM, round_))
    for name in VARIANTS:
        for seed in seeds:
            scene = render(name, seed, work / f"{name}-{seed}", frames=frames)
            truth = json.loads((scene / "truth.json").read_text())
            scenes.append(("camera", name, seed, scene / "frames.h5",
                           {k: truth[k] for k in cell_keys}, truth["center_px"],
                           truth["mm_per_px"], truth["round"]))
    for family, name, seed, path, cell, centre, mm, round_ in scenes:
        # both given: the correct axis must not be refused (refine_center moves it)
        truth_axis = f"[{centre[0]:.4f}, {centre[1]:.4f}]"
        for mode, given, axis in (("auto", '"auto"', '"auto"'),
                                  ("scale given", f"{mm:.8g}", '"auto"'),
                                  ("both given", f"{mm:.8g}", truth_axis)):
            run = calibrate_only(path, cell, given, centre, mm, axis)
            run.update(family=family, variant=name, seed=seed, mode=mode, round=round_)
            runs.append(run)
            log(run)
        checkpoint(runs)
    return runs


def summarise_calibration(runs: list[dict]) -> dict:
    """Per family and mode: refusals by the key they name, false and missed tilts, the
    pulls' RMS and their share within 2, the walls' scale errors kept beyond 0.2 %."""
    out = {}
    for family in ("granflow", "camera"):
        for mode in ("auto", "scale given", "both given"):
            mine = [r for r in runs if r["family"] == family and r["mode"] == mode]
            kept = [r for r in mine if not r["refused"]]
            names = {"camera.center_px": 0, "camera.mm_per_px": 0, "no cell found": 0,
                     "other": 0}
            for r in mine:
                if r["refused"]:
                    names[refusal_key(r["refused"])] += 1
            entry = {"runs": len(mine), "refused": names,
                     "false_tilts": sum(1 for r in mine if r["round"] and r["tilt"]),
                     "tilts_missed": sum(1 for r in kept if not r["round"] and not r["tilt"]),
                     "scale_off_0.2%_kept": sum(1 for r in kept if abs(r["scale_rel"]) > 0.002)}
            for q in ("scale", "axis_x", "axis_y"):
                pulls = np.array([r["pulls"][q] for r in kept])
                entry[f"pull_{q}"] = None if not len(pulls) else {
                    "rms": float(np.sqrt(np.mean(pulls**2))), "n": len(pulls),
                    "within_2": float(np.mean(np.abs(pulls) < 2))}
            out[f"{family} / {mode}"] = entry
    return out


def chart_calibration(runs: list[dict], path: Path, quick: bool) -> None:
    """Per variant of both families, the pulls of the walls' scale and of the axis (x and
    y) in both modes, and the refusals by the key they name (at the top, clipped at +-6)."""
    names = list(dict.fromkeys((r["family"], r["variant"]) for r in runs))
    fig, axes = plt.subplots(3, 1, figsize=(max(12, 0.32 * len(names) + 3), 10), sharex=True)
    modes = {"auto": ("C0", -0.15), "scale given": ("C1", 0.15)}
    marks = {"camera.center_px": "x", "camera.mm_per_px": "+", "no cell found": "s",
             "other": "d"}
    for ax, q in zip(axes, ("scale", "axis_x", "axis_y"), strict=True):
        ax.axhspan(-2, 2, color="0.9", zorder=0)
        for mode, (colour, dx) in modes.items():
            for r in (r for r in runs if r["mode"] == mode):
                x = names.index((r["family"], r["variant"])) + dx
                if r["refused"]:
                    key = refusal_key(r["refused"])
                    ax.plot(x, 6.6, marks[key], color=colour, ms=5, mfc="none")
                else:
                    ax.plot(x, float(np.clip(r["pulls"][q], -6, 6)), "o", color=colour,
                            ms=4, mfc="none" if r["tilt"] else colour)
        ax.set_ylim(-6.5, 7.2)
        ax.set_ylabel(f"pull of the {q.replace('_', ' ')}")
        ax.axvline(sum(f == "granflow" for f, _ in names) - 0.5, color="k", lw=0.8)
    for mode, (colour, _) in modes.items():
        axes[0].plot([], [], "o", color=colour, label=f"{mode} (hollow: a tilt found)")
    for key, m in marks.items():
        axes[0].plot([], [], m, color="k", mfc="none", label=f"refused: {key}")
    fig.legend(*axes[0].get_legend_handles_labels(), fontsize=8, ncol=6, loc="lower center")
    axes[0].set_title("calibration alone, both families: (measured - truth) / stated error "
                      "(grey: within +-2; left of the line granflow's scenes, right the "
                      "camera scenes" + (", quick: seeds 1, 2)" if quick else ")"))
    axes[-1].set_xticks(range(len(names)))
    axes[-1].set_xticklabels([f"{v}" + ("" if f == "camera" else " (granflow)")
                              for f, v in names], rotation=70, ha="right", fontsize=7)
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    fig.savefig(path, dpi=100)
    plt.close(fig)


def refusal_key(message: str) -> str:
    """The key a calibration's refusal names (or that it found no cell)."""
    if "found no cell" in message:
        return "no cell found"
    return next((k for k in ("camera.mm_per_px", "camera.center_px")
                 if f"set {k}" in message), "other")


def main():
    args = options(__doc__)
    if os.environ.get("CORPUS_CALIBRATION"):
        seeds = [1, 2] if args.quick else [1, 2, 3, 4, 5]

        def say(run):
            what = ("refused: " + run["refused"].splitlines()[-1][-60:] if run["refused"] else
                    f"scale {100 * run['scale_rel']:+.2f} +- {100 * run['scale_err_rel']:.2f} %"
                    f", axis ({run['axis_px'][0]:+.2f}, {run['axis_px'][1]:+.2f}) +- "
                    f"{run['axis_err_px']:.2f} px{'  tilt' if run['tilt'] else ''}")
            print(f"{run['family']:>8} {run['variant']:>20} {run['seed']} {run['mode']:>11}: "
                  f"{what}", flush=True)

        def record(runs, complete=False):
            (args.out / "calibration_only.json").write_text(json.dumps(
                {"quick": args.quick, "seeds": seeds, "complete": complete,
                 "summary": summarise_calibration(runs), "runs": runs}, indent=1))

        if os.environ.get("CORPUS_FROM"):
            recorded = json.loads(Path(os.environ["CORPUS_FROM"]).read_text())
            runs, seeds, args.quick = recorded["runs"], recorded["seeds"], recorded["quick"]
        else:
            with tempfile.TemporaryDirectory(prefix="calibration_only_") as work:
                runs = calibration_corpus(seeds, 30, Path(work), say, record)
        record(runs, complete=True)
        chart_calibration(runs, args.out / "calibration_only.png", args.quick)
        print(json.dumps(summarise_calibration(runs), indent=1))
        return
    seeds = [1, 2] if args.quick else [1, 2, 3, 4, 5]
    frames = 30 if args.quick else 50

    def log(run):
        rms = "refused" if run["exit"] else f"{run['rms']:.4f}"
        print(f"{run['variant']:>22} seed {run['seed']} {run['mode']:>11}: {rms}"
              f"{'  tilt' if run['tilt_reported'] else ''}", flush=True)

    def write(runs, complete):
        (args.out / "calibration_corpus.json").write_text(json.dumps(
            {"quick": args.quick, "seeds": seeds, "frames": frames, "complete": complete,
             "summary": summarise(runs), "runs": runs}, indent=1))

    if os.environ.get("CORPUS_FROM"):
        recorded = json.loads(Path(os.environ["CORPUS_FROM"]).read_text())
        runs, seeds, frames = recorded["runs"], recorded["seeds"], recorded["frames"]
        args.quick = recorded["quick"]
    else:
        with tempfile.TemporaryDirectory(prefix="calibration_corpus_") as work:
            runs = corpus(seeds, frames, Path(work), log, lambda runs: write(runs, False))
    write(runs, True)
    summary = summarise(runs)
    chart(runs, summary, args.out / "calibration_corpus.png", args.quick)
    print_summary(summary)


if __name__ == "__main__":
    main()
