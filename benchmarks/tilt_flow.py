"""The flow as a witness of a tilted camera (issue 21): the 2 phi harmonic of the grains'
apparent angular displacement, sector by sector (granflow.piv.tilt.flow_witness), on both
scene families: every variant of tests/camerascenes (round and tilted) over seeds 1-2, and
granflow's own scene with tests/scenes.py's round and tilted looks. Each recording is read
about its true axis and scale, unrectified. Per recording: eps_flow +- its error and phase
against the truth, its significance |eps| / err, and the witness's CPU time against the
whole PIV measurement's (axis and scale given). Writes tilt_flow.json into
benchmarks/results (or --out) and prints the pull distribution and the false-tilt count at
each threshold; --quick: seed 1 only. TILT_FRAMES sets the frames (default 30), TILT_ONLY
a comma-separated list of variant names ("granflow" for granflow's scenes).
"""

from __future__ import annotations

import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from bench_common import options

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))
from camerascenes import VARIANTS, render  # noqa: E402
from scenes import (  # noqa: E402
    LOOKS_CELL,
    LOOKS_MM,
    granflow_looks,
    homography_ellipse,
    tilt_homography,
)

from granflow import config  # noqa: E402
from granflow.errors import InputError  # noqa: E402
from granflow.frames.readers import open_frames  # noqa: E402
from granflow.piv.geometry import first_ring_radius  # noqa: E402
from granflow.piv.measurement import measure  # noqa: E402
from granflow.piv.polar import Calibration  # noqa: E402
from granflow.piv.tilt import WITNESS_SECTORS, flow_witness  # noqa: E402

THRESHOLDS = (3.0, 4.0, 5.0)  # significance |eps| / err at which a tilt would be called


def witness(stack: np.ndarray, cell: dict, fps: float, centre, mm: float) -> dict:
    """eps_flow of one recording about the given axis and scale (granflow.piv.tilt.flow_witness,
    unrectified), with its CPU seconds and those of the whole PIV measurement (which runs
    the witness too) with that axis and scale given."""
    sets = [f"cell.{k}={v}" for k, v in cell.items()] + [
        f"camera.fps={fps}", f"camera.mm_per_px={mm}", "piv.refine_center=false",
        f"camera.center_px=[{centre[0]:.4f}, {centre[1]:.4f}]"]
    cfg = config.load(None, sets)
    cal = Calibration((float(centre[0]), float(centre[1])), mm, "config")
    t0 = time.process_time()
    seen = flow_witness(open_frames(stack), cal, cfg, first_ring_radius(cfg.cell))
    flow = None if seen is None else seen.tilt
    t1 = time.process_time()
    try:
        measure(stack, cfg)
    except InputError:  # the cost ratio only
        pass
    t2 = time.process_time()
    out = {"witness_cpu_s": t1 - t0, "piv_cpu_s": t2 - t1}
    if flow is None:
        return out | {"eps": None}
    return out | {"eps": flow.eps, "err": flow.err, "phase_deg": flow.phase_deg,
                  "vector": flow.vector.tolist(), "cov": flow.cov.tolist(),
                  "significance": flow.significance, "rings_used": flow.rings,
                  "birge": flow.birge}


def truth_vector(eps: float, phase_deg: float) -> np.ndarray:
    return eps * np.array([math.cos(2 * math.radians(phase_deg)),
                           math.sin(2 * math.radians(phase_deg))])


def granflow_scenes(work: Path, frames: int):
    """granflow's own scene and its looks (tests/scenes.py granflow_looks) with the tilted
    views' true ellipticity and phase: (name, stack, axis, scale, eps_true, phase_true)."""
    for name, stack, centre, deg in granflow_looks(work, frames):
        eps, phase = (homography_ellipse(tilt_homography(centre, deg, LOOKS_MM), centre)
                      if deg else (0.0, 0.0))
        yield name, stack, centre, LOOKS_MM, eps, phase


def main():
    args = options(__doc__)
    seeds = [1] if args.quick else [1, 2]
    frames = int(os.environ.get("TILT_FRAMES", 30))
    only = [v for v in os.environ.get("TILT_ONLY", "").split(",") if v]
    cell_keys = ("r_inner", "r_outer", "d_bulk", "d_wall")
    runs = []

    def record(run):
        runs.append(run)
        v = np.array(run["vector"]) if run.get("eps") is not None else None
        if v is not None:
            cov = np.array(run["cov"])
            d = v - truth_vector(run["eps_true"], run["phase_true"])
            run["pull_x"], run["pull_y"] = (d / np.sqrt(np.diag(cov))).tolist()
            print(f"{run['family']:>8} {run['variant']:>20} {run['seed']}: eps "
                  f"{run['eps']:.5f} +- {run['err']:.5f} at {run['phase_deg']:5.1f} deg (z "
                  f"{run['significance']:5.1f}, birge {run['birge']:.2f}) truth "
                  f"{run['eps_true']:.5f} at "
                  f"{run['phase_true']:5.1f}; pulls {run['pull_x']:+.2f} {run['pull_y']:+.2f};"
                  f" cpu {run['witness_cpu_s']:.1f} / {run['piv_cpu_s']:.1f} s", flush=True)
        else:
            print(f"{run['family']:>8} {run['variant']:>20} {run['seed']}: no estimate", flush=True)
        (args.out / "tilt_flow.json").write_text(json.dumps(
            {"quick": args.quick, "seeds": seeds, "sectors": WITNESS_SECTORS, "frames": frames,
             "runs": runs}, indent=1))

    with tempfile.TemporaryDirectory(prefix="tilt_flow_") as work:
        work = Path(work)
        if not only or "granflow" in only:
            for name, stack, centre, mm, eps, phase in granflow_scenes(work, frames):
                run = witness(stack, LOOKS_CELL, 60.0, centre, mm)
                record(run | {"family": "granflow", "variant": name, "seed": 0,
                              "round": bool(eps == 0), "eps_true": float(eps),
                              "phase_true": float(phase)})
        for name in VARIANTS:
            if only and name not in only:
                continue
            for seed in seeds:
                scene = render(name, seed, work / f"{name}-{seed}", frames=frames)
                truth = json.loads((scene / "truth.json").read_text())
                with h5py.File(scene / "frames.h5") as f:
                    stack = f["frames"][()]
                eps = 1 - truth["mm_per_px"] / truth["mm_per_px_minor"]
                run = witness(stack, {k: truth[k] for k in cell_keys}, truth["fps"],
                              truth["center_px"], truth["mm_per_px"])
                record(run | {"family": "camera", "variant": name, "seed": seed,
                              "round": truth["round"], "eps_true": eps,
                              "phase_true": truth["camera"]["tilt_azimuth_deg"] % 180})
    summary(runs)


def summary(runs):
    done = [r for r in runs if r.get("eps") is not None]
    px = np.array([r["pull_x"] for r in done])
    py = np.array([r["pull_y"] for r in done])
    print(f"{len(done)} of {len(runs)} recordings estimated; pulls x: mean {px.mean():+.2f} "
          f"rms {np.sqrt(np.mean(px**2)):.2f}, y: mean {py.mean():+.2f} rms "
          f"{np.sqrt(np.mean(py**2)):.2f}; |pull| > 3: {int(np.sum(np.abs(px) > 3))} x, "
          f"{int(np.sum(np.abs(py) > 3))} y")
    for z in THRESHOLDS:
        false = [f"{r['family']}/{r['variant']}/{r['seed']}" for r in done
                 if r["round"] and r["significance"] > z]
        found = [f"{r['variant']}/{r['seed']}" for r in done
                 if not r["round"] and r["significance"] > z]
        tilted = [r for r in done if not r["round"]]
        print(f"z > {z:g}: false tilts {len(false)} {false}; tilts found {len(found)} of "
              f"{len(tilted)} {found}")
    cost = [r["witness_cpu_s"] / r["piv_cpu_s"] for r in runs]
    print(f"the witness's CPU / the whole PIV measurement's (which includes it): median "
          f"{np.median(cost):.2f}, max {np.max(cost):.2f}")


if __name__ == "__main__":
    main()
