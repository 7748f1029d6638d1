"""Speed and accuracy of `granflow piv`, beside OpenPIV on the same frames (make bench).

1. Frame pairs per second of the shipped measurement (granflow.piv.measure, from
   an uncompressed HDF5 recording: reading, calibration, drive check and all) at 1 Mpx
   (0.2 mm/px) and at the paper's 2830 x 2830 px (70 um/px); a pair is one (frame, lag)
   cross-spectrum, and each frame also counts once as a pair with its predecessor
   ("frames/s").
   The fixed cost of a recording (calibration from the walls, the drive check of the
   first DRIVE_FRAMES frames, estimation) is told apart from the cost per further frame by
   measuring two lengths (100 and 200 frames at 1 Mpx, 80 and 120 at 2830^2).
   The paper's case whole: a 600-frame 2830 x 2830 recording (rendered once into a
   temporary HDF5 file, uint8, chunked per frame), frames/s over the whole recording, fixed
   cost included; this tree against bench_common.BASELINE_COMMIT or --against REV (a
   temporary git worktree), each run in a subprocess (piv_timed.py) alternately, fastest
   of two; also the 1 Mpx recording of 200 frames. Wall and CPU seconds: the machine is
   shared, and its other load shows in wall time only.
2. Memory: peak RSS growth from 100 to 1000 frames (it must stay flat).
3. OpenPIV (extended_search_area_piv, 32 px windows, 50 % overlap, lag 4, vectors averaged
   over all pairs, then binned into the same rings) against granflow on the same frames:
   RMS error of omega/Omega against the synthetic truth, and seconds.
Results: benchmarks/results/piv.json.
"""

from __future__ import annotations

import argparse
import json
import math
import resource
import tempfile
import time
from pathlib import Path

import h5py
import numpy as np
from bench_common import BASELINE_COMMIT, baseline_tree, timed_in
from bench_common import RESULTS as OUT

from granflow import config
from granflow.piv import measure
from granflow.piv.correlation import CorrelationAccumulator
from granflow.piv.polar import Calibration, PolarSampler
from granflow.synthetic.scene import Renderer, build_scene
from granflow.synthetic.truth import ring_truth

OMEGA = 0.15
TIMED = Path(__file__).resolve().parent / "piv_timed.py"


def scene_frames(mm_per_px: float, n: int, size_px: int = 0):
    cfg = config.load(None, (f"camera.mm_per_px={mm_per_px}", f"synth.size_px={size_px}"))
    scene = build_scene(cfg)
    renderer = Renderer(scene, cfg)
    return cfg, scene, [renderer.frame(k) for k in range(n)]


def granflow_piv(cfg, scene, frames, threads=2, centre=None):
    """The shipped `granflow piv` measurement (granflow.piv.measure: reading,
    calibration, checks, correlation, estimation) of `frames`, written as a plain HDF5
    recording at the scene's scale and axis (or `centre`, what the PIV is told).
    Returns (PivResult, omega, seconds, frame pairs); InputError if it is refused."""
    centre = scene.centre if centre is None else centre
    cfg = cfg.updated({"camera.mm_per_px": scene.mm_per_px,
                       "camera.center_px": [float(centre[0]), float(centre[1])],
                       "run.threads": threads})
    with tempfile.TemporaryDirectory(prefix="granflow-bench-") as tmp:
        path = Path(tmp) / "frames.h5"
        with h5py.File(path, "w") as f:
            ds = f.create_dataset("frames", data=np.asarray(frames))
            ds.attrs["fps"] = scene.fps
        t = time.perf_counter()
        m = measure(str(path), cfg)
        seconds = time.perf_counter() - t
    pairs = sum(max(0, m.frames - lag) for lag in cfg.piv.lags if lag <= max(1, m.frames // 3))
    return m, m.omega, seconds, pairs


def rms_against_truth(scene, edges, omega):
    truth = ring_truth(scene.truth_r, scene.truth_omega, scene.truth_weight, edges)
    ok = np.isfinite(omega)
    if not ok.any():
        return float("nan"), int(omega.size)
    return float(np.sqrt(np.mean(((omega[ok] - truth[ok]) / OMEGA) ** 2))), int((~ok).sum())


def openpiv_profile(scene, frames, edges, lag=4, window=32, pairs=30):
    from openpiv import pyprocess

    shape = frames[0].shape
    x, y = pyprocess.get_coordinates(shape, window, window // 2)
    u_sum = np.zeros(x.shape)
    v_sum = np.zeros(x.shape)
    t = time.perf_counter()
    for k in range(pairs):
        u, v, _ = pyprocess.extended_search_area_piv(
            frames[k].astype(np.int32), frames[k + lag].astype(np.int32), window_size=window,
            overlap=window // 2, search_area_size=window, sig2noise_method="peak2peak")
        u_sum += np.nan_to_num(u)
        v_sum += np.nan_to_num(v)
    seconds = time.perf_counter() - t
    cx, cy = scene.centre
    X, Y = x - cx, -(y - cy)  # y of get_coordinates is the image row (0.26: downwards)
    best = None
    for sign in (1.0, -1.0):  # the sign convention of v: keep the one that turns forward
        U, V = u_sum / pairs, sign * v_sum / pairs
        om = (X * V - Y * U) / np.maximum(X**2 + Y**2, 1e-9) * scene.fps / lag
        r = np.hypot(X, Y) * scene.mm_per_px
        ring = np.digitize(r, edges) - 1
        prof = np.array([np.nanmean(om[ring == k]) if np.any(ring == k) else np.nan
                         for k in range(len(edges) - 1)])
        if best is None or np.nansum(prof) > np.nansum(best):
            best = prof
    return best, seconds, pairs


def memory_flat(cfg, scene, frames):
    p, c = cfg.piv, cfg.cell
    sampler = PolarSampler(frames[0].shape, Calibration(scene.centre, scene.mm_per_px, "bench"),
                           r_inner=c.r_inner, r_outer=c.r_outer, ring_width=p.ring_width,
                           margin=p.margin, d_bulk=c.d_bulk,
                           samples_per_grain=p.samples_per_grain, prefilter=p.prefilter)
    out = {}
    for n in (100, 1000):
        acc = CorrelationAccumulator(sampler, p.lags, n, p.subsets, 200, 2,
                                     window_estimate=lambda a, cross, pairs: np.zeros(1))
        for k in range(n):
            acc.add(frames[k % len(frames)])
        out[n] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        del acc
    return {"peak_rss_mb_after_100": out[100], "peak_rss_mb_after_1000": out[1000]}


def throughput(cfg, scene, frames, short: int) -> dict:
    """The shipped measurement of all `frames` and of the first `short`: its wall time, and
    from the difference the cost per further frame against the fixed cost of a recording
    (reading set-up, calibration from the walls, drive check, estimation). Fastest of
    three: the difference of two times is sensitive to the shared machine's noise."""
    times = {}
    for n in (short, len(frames)):
        best = math.inf
        for _ in range(3):
            res, omega, seconds, pairs = granflow_piv(cfg, scene, frames[:n])
            best = min(best, seconds)
        times[n] = (best, pairs)
    n = len(frames)
    rate = (n - short) / (times[n][0] - times[short][0])
    err, flagged = rms_against_truth(scene, res.ring_edges, omega)
    return {"frames": n, "shape": frames[0].shape, "seconds": times[n][0],
            "frames_per_s": n / times[n][0], "pairs_per_s": times[n][1] / times[n][0],
            "marginal_frames_per_s": rate, "fixed_seconds": times[n][0] - n / rate,
            "rms": err, "flagged": flagged, "working_scale": res.working_scale,
            "ring_edges": res.ring_edges}


def render_recording(path: Path, mm_per_px: float, n: int, size_px: int = 0):
    """Render `n` frames into an HDF5 recording (uint8, chunked per frame) one at a time;
    returns (cfg, scene)."""
    cfg = config.load(None, (f"camera.mm_per_px={mm_per_px}", f"synth.size_px={size_px}"))
    scene = build_scene(cfg)
    renderer = Renderer(scene, cfg)
    first = renderer.frame(0)
    with h5py.File(path, "w") as f:
        ds = f.create_dataset("frames", (n,) + first.shape, np.uint8, chunks=(1,) + first.shape)
        ds.attrs["fps"] = scene.fps
        ds[0] = first
        for k in range(1, n):
            ds[k] = renderer.frame(k)
    return cfg, scene


def timed_stage(tree: Path | None, path: Path, scene, threads=2, max_frames=0) -> dict:
    """The shipped measurement of a recording in a subprocess (piv_timed.py): with this
    tree's granflow (tree None) or with the one in `tree`."""
    cx, cy = scene.centre
    return timed_in(tree, TIMED, [str(path), str(scene.mm_per_px), str(float(cx)),
                                  str(float(cy)), str(threads), str(max_frames)])


def against_baseline(path: Path, scene, tree: Path | None, rev: str = BASELINE_COMMIT,
                     repeats: int = 2) -> dict:
    """This tree and `rev` (in `tree`) on the same recording, alternately, fastest of `repeats`
    (after a short run of each that compiles or loads its kernels' cache)."""
    versions = {"this": None} if tree is None else {"baseline": tree, "this": None}
    for where in versions.values():
        timed_stage(where, path, scene, max_frames=10)
    best: dict = {}
    for _ in range(repeats):
        for name, where in versions.items():
            r = timed_stage(where, path, scene)
            if name not in best or r["seconds"] < best[name]["seconds"]:
                best[name] = r
    out = {}
    for name, r in best.items():
        err, flagged = rms_against_truth(scene, np.array(r["ring_edges"]), np.array(r["omega"]))
        out[name] = {"frames": r["frames"], "seconds": r["seconds"],
                     "cpu_seconds": r["cpu_seconds"],
                     "frames_per_s": r["frames"] / r["seconds"], "rms": err,
                     "flagged": flagged, "working_scale": r["working_scale"]}
        print(f"  {name:4s}: {r['frames']} frames in {r['seconds']:.2f} s "
              f"({r['frames'] / r['seconds']:.1f} frames/s overall, {r['cpu_seconds']:.1f} "
              f"CPU s), RMS {err:.4f}", flush=True)
    if "baseline" in out:
        out["speedup"] = out["baseline"]["seconds"] / out["this"]["seconds"]
        print(f"  {out['speedup']:.2f} x {rev}'s speed", flush=True)
    return out


def report(name: str, r: dict) -> None:
    print(f"granflow {name}: {r['frames']} frames in {r['seconds']:.2f} s "
          f"({r['frames_per_s']:.0f} frames/s, {r['pairs_per_s']:.0f} pairs/s); "
          f"{r['marginal_frames_per_s']:.0f} frames/s beyond a fixed "
          f"{r['fixed_seconds']:.2f} s; RMS {r['rms']:.4f} (working scale 1/"
          f"{r['working_scale']})", flush=True)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--against", default=BASELINE_COMMIT, metavar="REV",
                        help=f"the version the whole recordings are measured against "
                             f"(default {BASELINE_COMMIT}; e.g. main)")
    rev = parser.parse_args().against
    OUT.mkdir(exist_ok=True)
    results = {}
    # both lengths beyond the drive check's first DRIVE_FRAMES frames: the difference is
    # the steady cost per frame
    cfg, scene, frames = scene_frames(0.2, 200)
    granflow_piv(cfg, scene, frames[:5])  # compile / load the kernels' cache
    results["1Mpx"] = throughput(cfg, scene, frames, 100)
    report("1 Mpx", results["1Mpx"])
    edges = results["1Mpx"].pop("ring_edges")
    op, op_seconds, op_pairs = openpiv_profile(scene, frames[:100], edges)
    op_err, op_missing = rms_against_truth(scene, edges, op)
    results["openpiv_1Mpx"] = {"pairs": op_pairs, "seconds": op_seconds,
                               "pairs_per_s": op_pairs / op_seconds, "rms": op_err,
                               "rings_without_vectors": op_missing}
    print(f"OpenPIV 1 Mpx:  {op_pairs / op_seconds:6.1f} pairs/s, RMS {op_err:.4f} "
          f"({op_missing} rings without vectors)")
    results["memory"] = memory_flat(cfg, scene, frames)
    print("peak RSS (MB) after 100 / 1000 frames: {peak_rss_mb_after_100:.0f} / "
          "{peak_rss_mb_after_1000:.0f}".format(**results["memory"]))
    with tempfile.TemporaryDirectory(prefix="granflow-bench-") as tmp, baseline_tree(rev) as tree:
        small = Path(tmp) / "frames_1Mpx.h5"
        with h5py.File(small, "w") as f:
            f.create_dataset("frames", data=np.asarray(frames)).attrs["fps"] = scene.fps
        del frames
        print(f"1 Mpx, 200 frames, this tree against {rev}:", flush=True)
        results["1Mpx_vs_baseline"] = against_baseline(small, scene, tree, rev)
        big = Path(tmp) / "frames_2830px.h5"
        cfg, scene = render_recording(big, 0.07, 600, size_px=2830)
        print(f"2830^2, 600 frames, this tree against {rev}:", flush=True)
        results["2830px_600_vs_baseline"] = against_baseline(big, scene, tree, rev)
        with h5py.File(big, "r") as f:
            frames = list(f["frames"][:120])
    results["2830px"] = throughput(cfg, scene, frames, 80)
    results["2830px"].pop("ring_edges")
    report("2830^2", results["2830px"])
    (OUT / "piv.json").write_text(json.dumps(results, indent=1, default=str))


if __name__ == "__main__":
    main()
