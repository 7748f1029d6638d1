"""Speed and accuracy of `granflow piv`, beside OpenPIV on the same frames (make bench).

1. Frame pairs per second at 1 Mpx (0.2 mm/px) and at the paper's 2830 x 2830 px
   (70 um/px), frames already in memory; a pair is one (frame, lag) cross-spectrum, and each
   frame also counts once as a pair with its predecessor ("frames/s").
2. Memory: peak RSS growth from 100 to 1000 frames (it must stay flat).
3. OpenPIV (extended_search_area_piv, 32 px windows, 50 % overlap, lag 4, vectors averaged
   over all pairs, then binned into the same rings) against granflow on the same frames:
   RMS error of omega/Omega against the synthetic truth, and seconds.
Results: benchmarks/results/piv.json.
"""

from __future__ import annotations

import json
import resource
import time
from pathlib import Path

import numpy as np

from granflow import config
from granflow.frames.synth import Renderer, build_scene
from granflow.frames.truth import ring_truth
from granflow.piv.correlation import CorrelationAccumulator, estimate_rings
from granflow.piv.polar import Calibration, PolarSampler
from granflow.piv.stage import _spectra

OUT = Path(__file__).parent / "results"
OMEGA = 0.15


def scene_frames(mm_per_px: float, n: int, size_px: int = 0):
    cfg = config.load(None, (f"camera.mm_per_px={mm_per_px}", f"synth.size_px={size_px}"))
    scene = build_scene(cfg)
    renderer = Renderer(scene, cfg)
    return cfg, scene, [renderer.frame(k) for k in range(n)]


def granflow_piv(cfg, scene, frames, threads=2):
    p, c = cfg["piv"], cfg["cell"]
    sampler = PolarSampler(frames[0].shape, Calibration(scene.centre, scene.mm_per_px, "bench"),
                           c["r_inner"], c["r_outer"], p["ring_width"], p["margin"],
                           c["d_bulk"], p["samples_per_grain"], p["prefilter"])
    acc = CorrelationAccumulator(sampler, p["lags"], len(frames), p["subsets"], 0, threads)
    t = time.perf_counter()
    for spec in _spectra(frames, sampler, None, threads):
        acc.add_spectrum(spec)
    seconds = time.perf_counter() - t
    est = estimate_rings(acc, acc.cross.sum(0), acc.pairs.sum(0), p["target_shift"],
                         p["max_shift"], p["min_peak_ratio"], acc.contrast(), p["min_contrast"],
                         acc.cross, acc.pairs)
    omega = est.shift * 2 * np.pi / sampler.n_theta * scene.fps
    return sampler, omega, seconds, int(acc.pairs.sum())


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
    p, c = cfg["piv"], cfg["cell"]
    sampler = PolarSampler(frames[0].shape, Calibration(scene.centre, scene.mm_per_px, "bench"),
                           c["r_inner"], c["r_outer"], p["ring_width"], p["margin"],
                           c["d_bulk"], p["samples_per_grain"], p["prefilter"])
    out = {}
    for n in (100, 1000):
        acc = CorrelationAccumulator(sampler, p["lags"], n, p["subsets"], 200, 2,
                                     window_estimate=lambda a, cross, pairs: np.zeros(1))
        for k in range(n):
            acc.add(frames[k % len(frames)])
        out[n] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        del acc
    return {"peak_rss_mb_after_100": out[100], "peak_rss_mb_after_1000": out[1000]}


def main():
    OUT.mkdir(exist_ok=True)
    results = {}
    cfg, scene, frames = scene_frames(0.2, 100)
    granflow_piv(cfg, scene, frames[:5])  # compile / load the kernels' cache
    sampler, omega, seconds, pairs = granflow_piv(cfg, scene, frames)
    err, flagged = rms_against_truth(scene, sampler.ring_edges, omega)
    results["1Mpx"] = {"frames": len(frames), "shape": frames[0].shape, "seconds": seconds,
                       "frames_per_s": len(frames) / seconds, "pairs_per_s": pairs / seconds,
                       "rms": err, "flagged": flagged}
    print(f"granflow 1 Mpx: {len(frames) / seconds:6.0f} frames/s, {pairs / seconds:6.0f} "
          f"pairs/s, RMS {err:.4f}")
    op, op_seconds, op_pairs = openpiv_profile(scene, frames, sampler.ring_edges)
    op_err, op_missing = rms_against_truth(scene, sampler.ring_edges, op)
    results["openpiv_1Mpx"] = {"pairs": op_pairs, "seconds": op_seconds,
                               "pairs_per_s": op_pairs / op_seconds, "rms": op_err,
                               "rings_without_vectors": op_missing}
    print(f"OpenPIV 1 Mpx:  {op_pairs / op_seconds:6.1f} pairs/s, RMS {op_err:.4f} "
          f"({op_missing} rings without vectors)")
    results["memory"] = memory_flat(cfg, scene, frames)
    print("peak RSS (MB) after 100 / 1000 frames: {peak_rss_mb_after_100:.0f} / "
          "{peak_rss_mb_after_1000:.0f}".format(**results["memory"]))
    del frames
    cfg, scene, frames = scene_frames(0.07, 40, size_px=2830)
    granflow_piv(cfg, scene, frames[:5])
    sampler, omega, seconds, pairs = granflow_piv(cfg, scene, frames)
    err, flagged = rms_against_truth(scene, sampler.ring_edges, omega)
    results["2830px"] = {"frames": len(frames), "shape": frames[0].shape, "seconds": seconds,
                         "frames_per_s": len(frames) / seconds, "pairs_per_s": pairs / seconds,
                         "rms": err, "flagged": flagged, "working_scale": sampler.scale}
    print(f"granflow 2830^2: {len(frames) / seconds:6.0f} frames/s, {pairs / seconds:6.0f} "
          f"pairs/s, RMS {err:.4f} (40 frames, working scale 1/{sampler.scale})")
    (OUT / "piv.json").write_text(json.dumps(results, indent=1, default=str))


if __name__ == "__main__":
    main()
