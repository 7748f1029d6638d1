"""Where the PIV's profile error comes from on the camera scenes that miss 0.002 Omega rms,
and on granflow's own scenes (docs/piv.md, "Where a profile's error comes from"). Each
recording is measured in process (granflow.piv.measure) with the true scale and axis given,
the axis refined from the walls (the default) and used as it is (piv.refine_center = false:
what is left is the PIV's own), at 30 and 120 frames (1/sqrt(N) noise or a floor), and the
camera scenes also at twice the pixels (1024 px: 9 px per bead instead of 4.5). Per run:
the RMS of (omega - truth)/Omega over the rings kept and its share in the wall rings (within
2 mm of a wall), the steep zone (|d omega/dr| > 0.03 / mm) and the rest; the random part
stated (omega_err_stat) and the expected error (PivResult.expected_error). The camera
scenes share their beads per seed, so a variant less beads_dark_walls, ring by ring, is
what its appearance costs: for lens distortion and an unrectified tilt it is set against
the radius error each predicts (distortion: r k rho^2, rho the ring's radius in px; tilt: the
circle's mean radius r (1 - cos tilt) / 2, both times the truth's slope). Writes
piv_floor.json into benchmarks/results (or --out) and prints a table; --quick: three camera
variants and one granflow scene at 30 frames.
"""

from __future__ import annotations

import json
import math
import sys
import tempfile
from pathlib import Path

import h5py
import numpy as np
from bench_common import options

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from camerascenes import VARIANTS, render  # noqa: E402
from camerascenes.profiles import omega_norm  # noqa: E402
from scenes import camera_truth_settings, shadowed  # noqa: E402
from scenes import render as granflow_render  # noqa: E402

# the variants above 0.002 Omega in last round's CLI corpus (scale given, axis auto), and
# the dark walls they share their beads with
CAMERA = ("beads_shadows", "beads_metal_walls", "beads_barrel", "beads_tilt3", "beads_tilt5",
          "beads_rest", "photo_grass", "beads_off_centre", "beads_dark_walls")
FINE = ("beads_rest", "beads_off_centre", "beads_dark_walls")  # also at 1024 px
GRANFLOW = {"erf, 0.25 mm/px": ("camera.mm_per_px=0.25",),
            "steep, 0.25 mm/px": ("camera.mm_per_px=0.25", "synth.r_w=64", "synth.xi=5"),
            "steep, 0.4 mm/px": ("camera.mm_per_px=0.4", "synth.r_w=64", "synth.xi=5")}
STEEP = 0.03  # |d omega/dr| per mm beyond which a ring is in the steep zone
OMEGA_GF = 0.15  # granflow's scene's drive (rad/s)


def zones(r, error, slope, r_inner, r_outer) -> dict:
    """RMS of `error` over all rings, and each zone's rms and share of the squares."""
    ok = np.isfinite(error)
    r, error, slope = r[ok], error[ok], slope[ok]
    wall = (r - r_inner < 2.0) | (r_outer - r < 2.0)
    steep = (np.abs(slope) > STEEP) & ~wall
    total = float(np.sum(error**2))
    out = {"rms": float(np.sqrt(np.mean(error**2))), "rings": int(ok.sum())}
    for name, m in (("wall", wall), ("steep", steep), ("rest", ~wall & ~steep)):
        out[name] = {"rms": float(np.sqrt(np.mean(error[m]**2))) if m.any() else None,
                     "share": float(np.sum(error[m]**2) / total) if total else 0.0,
                     "mean": float(np.mean(error[m])) if m.any() else None}
    return out


def expected(res) -> dict:
    from granflow.piv.measurement import RADIAL_PX, RADIAL_PX_EXPECTED

    return res.expected_error(RADIAL_PX_EXPECTED / RADIAL_PX)


def camera_run(name: str, frames: int, size: int, refine: bool, work: Path) -> dict:
    from granflow import config
    from granflow.piv import measure

    scene = render(name, 1, work / f"{name}-{frames}-{size}", frames=frames, size_px=size)
    truth = json.loads((scene / "truth.json").read_text())
    sets = camera_truth_settings(truth, scale=True, axis=True)
    res = measure(scene / "frames.h5", config.load(
        None, sets + ([] if refine else ["piv.refine_center=false"])))
    p = VARIANTS[name]
    prof = truth["profile"]
    seen = np.interp(res.r, prof["r_mm"], prof.get("omega_norm_seen", prof["omega_norm"]))
    error = res.omega_norm - seen
    slope = np.gradient(omega_norm(p["profile"], p["r_inner"], p["r_outer"], res.r), res.r)
    axis = np.hypot(*(np.array(res.calibration.center_px) - truth["center_px"]))
    return {"family": "camera", "variant": name, "frames": frames, "size_px": size,
            "refine": refine, "mm_per_px": truth["mm_per_px"], "axis_off_px": float(axis),
            "rectified": res.calibration.stretch is not None,
            **zones(res.r, error, slope, p["r_inner"], p["r_outer"]),
            "expected": expected(res), "r": res.r.tolist(), "error": error.tolist(),
            "slope": slope.tolist()}


def granflow_runs(name: str, sets, frames: int, work: Path):
    """granflow's scene, plain and shadowed (tests/scenes.py), axis kept and refined."""
    from granflow import config
    from granflow.piv import measure
    from granflow.synthetic.truth import ring_truth

    mm = float(sets[0].split("=")[1])
    path = granflow_render(work / f"gf-{len(sets)}-{mm}-{frames}", *sets,
                           f"synth.frames={frames}", "synth.center_offset_px=[4.3,-3.1]")
    with h5py.File(path) as f:
        centre = f["frames"].attrs["center_px"]
        stack = f["frames"][()]
        t = f["truth"]
        truth = (t["r"][()], t["omega"][()], t["weight"][()])
        r_cont, w_cont = t["r"][()], t["omega_continuum"][()]
    for look, frames_of in (("plain", stack), ("shadowed", shadowed(stack, centre, mm))):
        for refine in (True, False):
            cfg = config.load(None, (f"camera.mm_per_px={mm}", "camera.fps=60",
                                     f"camera.center_px=[{centre[0]}, {centre[1]}]",
                                     f"piv.refine_center={str(refine).lower()}"))
            res = measure(frames_of, cfg)
            error = (res.omega - ring_truth(*truth, res.ring_edges)) / OMEGA_GF
            slope = np.gradient(np.interp(res.r, r_cont, w_cont) / OMEGA_GF, res.r)
            yield {"family": "granflow", "variant": f"{name}, {look}", "frames": frames,
                   "size_px": stack.shape[1], "refine": refine, "mm_per_px": mm,
                   **zones(res.r, error, slope, 57.0, 99.0), "expected": expected(res)}


def appearance_costs(runs: list[dict]) -> list[dict]:
    """Per camera variant (axis kept, 512 px): its rings' errors less beads_dark_walls' of
    the same frames count, against what distortion or an unrectified tilt predicts."""
    out = []
    base = {r["frames"]: r for r in runs if r["family"] == "camera" and not r["refine"]
            and r["size_px"] == 512 and r["variant"] == "beads_dark_walls"}
    for run in runs:
        if run["family"] != "camera" or run["refine"] or run["size_px"] != 512 \
                or run["variant"] == "beads_dark_walls" or run["frames"] not in base:
            continue
        b = base[run["frames"]]
        if len(b["r"]) != len(run["r"]):
            continue
        p = VARIANTS[run["variant"]]
        r, slope = np.array(run["r"]), np.array(run["slope"])
        dr = np.zeros_like(r)
        if p["distortion"]:
            k = p["distortion"] / (math.sqrt(2) * run["size_px"] / 2) ** 2
            dr = -k * (r / run["mm_per_px"]) ** 2 * r
        elif p["tilt_deg"] and not run["rectified"]:
            dr = r * (1 - math.cos(math.radians(p["tilt_deg"]))) / 2
        predicted = slope * dr
        cost = np.array(run["error"]) - np.array(b["error"])
        entry = {"variant": run["variant"], "frames": run["frames"],
                 "cost_rms": float(np.sqrt(np.nanmean(cost**2)))}
        if np.any(predicted):
            ok = np.isfinite(cost)
            entry.update(predicted_rms=float(np.sqrt(np.mean(predicted**2))),
                         correlation=float(np.corrcoef(cost[ok], predicted[ok])[0, 1]),
                         rms_less_predicted=float(np.sqrt(np.nanmean(
                             (np.array(run["error"]) - predicted) ** 2))))
        out.append(entry)
    return out


def line(run: dict) -> str:
    z = " ".join(f"{k} {run[k]['rms']:.4f} ({100 * run[k]['share']:.0f} %)"
                 if run[k]["rms"] is not None else f"{k} -" for k in ("wall", "steep", "rest"))
    return (f"{run['family']:>8} {run['variant']:>26} {run['size_px']:>4} px "
            f"{run['frames']:>3} fr axis {'refined' if run['refine'] else 'kept   '}: "
            f"{run['rms']:.4f} | {z} | random {run['expected']['random']:.4f} "
            f"expected {run['expected']['total']:.4f}")


def main():
    args = options(__doc__)
    camera, fine, gf = (CAMERA[-3:], (), dict(list(GRANFLOW.items())[-1:])) if args.quick \
        else (CAMERA, FINE, GRANFLOW)
    frame_counts = (30,) if args.quick else (30, 120)
    runs = []

    def keep(run):
        runs.append(run)
        print(line(run), flush=True)

    with tempfile.TemporaryDirectory(prefix="piv_floor_") as tmp:
        work = Path(tmp)
        for name in camera:
            keep(camera_run(name, 30, 512, True, work))
            for frames in frame_counts:
                keep(camera_run(name, frames, 512, False, work))
            if name in fine:
                keep(camera_run(name, 30, 1024, False, work))
        for name, sets in gf.items():
            for frames in frame_counts:
                for run in granflow_runs(name, sets, frames, work):
                    keep(run)
    costs = appearance_costs(runs)
    for c in costs:
        extra = (f", predicted {c['predicted_rms']:.4f} (correlation {c['correlation']:.2f}; "
                 f"the variant less it {c['rms_less_predicted']:.4f})" if "correlation" in c
                 else "")
        print(f"appearance cost {c['variant']:>18} {c['frames']:>3} fr: {c['cost_rms']:.4f}"
              f"{extra}")
    (args.out / "piv_floor.json").write_text(json.dumps(
        {"quick": args.quick, "runs": runs, "appearance_costs": costs}, indent=1))


if __name__ == "__main__":
    main()
