"""The `granflow piv` stage: a recording in, omega(r) with errors out."""

from __future__ import annotations

import collections
import itertools
import logging
import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from granflow import config as config_mod
from granflow import plots
from granflow.context import RunContext, check_memory, resolve_threads
from granflow.errors import InputError
from granflow.frames.readers import FrameInfo, open_frames
from granflow.piv.calibration import find_axis, mean_frame
from granflow.piv.correlation import (
    FLAG_NAMES,
    CorrelationAccumulator,
    RingEstimate,
    estimate_rings,
)
from granflow.piv.polar import Calibration, PolarSampler, check_axis
from granflow.store import Provenance, atomic_path, mark_nxdata, put, save_figure, write_result

log = logging.getLogger(__name__)


def _setting(cfg, key: str, from_file):
    """An explicit config value wins; then what the recording says; then the default."""
    section, name = key.split(".")
    if key in getattr(cfg, "explicit", ()) or from_file is None:
        return cfg[section][name]
    return from_file


def calibrate(cfg, source, info: FrameInfo, mm_per_px: float) -> Calibration:
    """The axis: given (config, or the recording's metadata) and refined from the walls
    unless piv.refine_center is false, or found from the walls ("auto")."""
    c = cfg["cell"]
    r_i, r_o = c["r_inner"] / mm_per_px, c["r_outer"] / mm_per_px
    centre = _setting(cfg, "camera.center_px", info.center_px)
    if centre != "auto":
        given = (float(centre[0]), float(centre[1]))
        check_axis(info.shape, given, r_o)
        method = "config" if "camera.center_px" in getattr(cfg, "explicit", ()) else "file"
        if not cfg["piv"]["refine_center"]:
            return Calibration(given, mm_per_px, method)
        mean = mean_frame(iter(source), 50)
        try:
            fit = find_axis(mean, r_i, r_o, start=given)
        except InputError:
            log.warning("piv: the walls could not be fitted; using the given axis (%.2f, "
                        "%.2f) px as it is", *given)
            return Calibration(given, mm_per_px, method)
        moved = math.hypot(fit.center_px[0] - given[0], fit.center_px[1] - given[1])
        if moved > max(5.0, 0.02 * r_o):
            log.warning("piv: the walls put the axis %.1f px from the given (%.2f, %.2f) px; "
                        "keeping the given axis", moved, *given)
            return Calibration(given, mm_per_px, method)
        log.info("piv: axis refined from the walls by %.2f px to (%.2f, %.2f) px", moved,
                 *fit.center_px)
        return Calibration(fit.center_px, mm_per_px, method + "+walls")
    fit = find_axis(mean_frame(iter(source), 50), r_i, r_o)
    log.info("auto axis: centre (%.2f, %.2f) px, walls at %.1f and %.1f px (%.2f and %.2f mm "
             "at %g mm/px), edge residual %.2f px", *fit.center_px, fit.r_inner_px,
             fit.r_outer_px, fit.r_inner_px * mm_per_px, fit.r_outer_px * mm_per_px,
             mm_per_px, fit.residual_px)
    if abs(fit.r_outer_px / r_o - 1) > 0.03:
        log.warning("auto axis: the outer wall is at %.1f mm, not cell.r_outer = %g mm: check "
                    "camera.mm_per_px", fit.r_outer_px * mm_per_px, c["r_outer"])
    return Calibration(fit.center_px, mm_per_px, "auto")


@dataclass
class Measurement:
    """What `granflow piv` measured, before it is written."""

    info: FrameInfo
    calibration: Calibration
    fps: float
    sampler: PolarSampler
    frames: int
    rings: RingEstimate
    contrast: np.ndarray
    sign: float  # +1: counter-clockwise as displayed is forward
    omega: np.ndarray  # rad/s
    omega_err_stat: np.ndarray
    omega_err_radius: np.ndarray
    series: tuple[np.ndarray, np.ndarray] | None  # (t in s, omega per window and ring)
    to_omega: float = 1.0  # rad/s per sample per frame

    @property
    def omega_err(self) -> np.ndarray:
        return np.hypot(self.omega_err_stat, self.omega_err_radius)


def run(cfg, input_spec: str, out_dir: Path, ctx: RunContext) -> Path:
    threads = resolve_threads(cfg["run"]["threads"])
    m = measure(cfg, input_spec, ctx, threads)
    return write(cfg, m, input_spec, Path(out_dir), ctx, threads)


def measure(cfg, input_spec: str, ctx: RunContext, threads: int) -> Measurement:
    p, c = cfg["piv"], cfg["cell"]
    source = open_frames(input_spec)
    info = source.info
    fps = float(_setting(cfg, "camera.fps", info.fps))
    mm = float(_setting(cfg, "camera.mm_per_px", info.mm_per_px))
    n_frames = info.count
    if p["max_frames"] and (n_frames is None or n_frames > p["max_frames"]):
        n_frames = p["max_frames"]
    if n_frames is not None and n_frames < 3:
        raise InputError(f"{info.description} has {n_frames} frame(s); the shortest lag "
                         "needs at least 3")
    cal = calibrate(cfg, source, info, mm)
    sampler = PolarSampler(info.shape, cal, c["r_inner"], c["r_outer"], p["ring_width"],
                           p["margin"], c["d_bulk"], p["samples_per_grain"], p["prefilter"])
    lags = [lag for lag in p["lags"] if n_frames is None or lag <= max(1, n_frames // 3)]
    if not lags:
        raise InputError(f"{info.description} has {n_frames} frames: too few for the lags "
                         f"{p['lags']} (a lag may be at most a third of the recording)")
    history = (max(lags) + 1 + 4 * threads) * sampler.n_rows * sampler.n_modes * 8
    sums = (p["subsets"] + 2) * len(lags) * sampler.n_rings * sampler.n_modes * 16
    check_memory(history + sums, cfg["run"]["memory_fraction"],
                 "use shorter piv.lags, wider rings or fewer piv.samples_per_grain")
    log.info("piv: %s, %s frames of %d x %d px at %g fps, %g mm/px; working scale 1/%d, "
             "%d rings x %d angular samples", info.description, n_frames or "?",
             info.shape[1], info.shape[0], fps, mm, sampler.scale, sampler.n_rings,
             sampler.n_theta)

    def window_shifts(acc: CorrelationAccumulator, cross: np.ndarray,
                      pairs: np.ndarray) -> np.ndarray:
        est = estimate_rings(acc, cross, pairs, p["target_shift"], p["max_shift"],
                             p["min_peak_ratio"], acc.contrast(), p["min_contrast"])
        return est.shift

    acc = CorrelationAccumulator(sampler, lags, n_frames, p["subsets"], p["series_window"],
                                 workers=threads, window_estimate=window_shifts)
    bar = ctx.progress(n_frames, "piv", "frames")
    for spec in _spectra(source, sampler, n_frames, threads):
        acc.add_spectrum(spec)
        bar.advance()
    bar.close()
    if acc.frames < 3:
        raise InputError(f"{info.description}: only {acc.frames} frame(s) could be read")
    contrast = acc.contrast()
    est = estimate_rings(acc, acc.cross.sum(axis=0), acc.pairs.sum(axis=0), p["target_shift"],
                         p["max_shift"], p["min_peak_ratio"], contrast, p["min_contrast"],
                         acc.cross, acc.pairs)
    to_omega = 2 * math.pi / sampler.n_theta * fps  # samples per frame -> rad/s
    sign = _direction(p["direction"], est.shift)
    omega = sign * est.shift * to_omega
    for flag, name in FLAG_NAMES.items():
        n_bad = int(np.count_nonzero(est.flag & flag))
        if n_bad:
            log.warning("piv: %d of %d rings flagged: %s", n_bad, sampler.n_rings, name)
    series = None
    if acc.series:
        series = (np.array([(start + p["series_window"] / 2) / fps for start, _ in acc.series]),
                  np.array([shift for _, shift in acc.series]) * sign * to_omega)
    elif p["series_window"]:
        log.warning("piv: the recording is shorter than one series window (%d frames)",
                    p["series_window"])
    return Measurement(info, cal, fps, sampler, acc.frames, est, contrast, sign, omega,
                       est.shift_err * to_omega, radius_error(sampler, omega), series,
                       to_omega)


def write(cfg, m: Measurement, input_spec: str, out_dir: Path, ctx: RunContext,
          threads: int) -> Path:
    """piv.h5, profile.csv, piv.png (and piv_series.png), each written atomically."""
    omega_drive = cfg["cell"]["omega"]
    sampler, est = m.sampler, m.rings
    prov = Provenance(command_line=ctx.command_line, config_toml=config_mod.to_toml(cfg),
                      threads=threads)
    truth, realisation = _synthetic_truth(input_spec, sampler)
    path = out_dir / "piv.h5"
    with write_result(path, "piv", prov) as f:
        g = f.create_group("profile")
        put(g, "r", sampler.ring_r, "mm", long_name="ring centre radius")
        put(g, "omega", m.omega, "rad/s", long_name="surface angular velocity")
        put(g, "omega_err", m.omega_err, "rad/s",
            long_name="standard error: omega_err_stat and omega_err_radius in quadrature")
        put(g, "omega_err_stat", m.omega_err_stat, "rad/s",
            long_name="statistical error from independent subsets of frame pairs")
        put(g, "omega_err_radius", m.omega_err_radius, "rad/s",
            long_name="from the radius a ring stands for, known to 1/sqrt(12) working px, "
                      "times the local gradient")
        put(g, "omega_norm", m.omega / omega_drive, "1", long_name="omega / cell.omega")
        put(g, "r_lo", sampler.ring_edges[:-1], "mm")
        put(g, "r_hi", sampler.ring_edges[1:], "mm")
        put(g, "flag", est.flag, "1",
            meaning="; ".join(f"{k}: {v}" for k, v in FLAG_NAMES.items()) + " (bits)")
        put(g, "lag", est.lag, "frames", long_name="frame lag used for each ring")
        put(g, "peak_ratio", est.ratio, "1")
        put(g, "correlation", est.strength, "1", long_name="normalised correlation peak")
        put(g, "contrast", m.contrast, "1", long_name="texture rms / mean intensity")
        if est.subset_shift is not None:
            put(g, "omega_subsets", m.sign * est.subset_shift * m.to_omega, "rad/s",
                long_name="omega of each independent subset of frame pairs (subset, ring), "
                          "at the ring's lag: their spread is omega_err_stat, their "
                          "correlation across rings the measurement's")
        if realisation is not None:
            put(g, "omega_err_realisation", realisation, "rad/s",
                long_name="standard error of the finite realisation a synthetic recording "
                          "follows (frames.h5 /truth): noise in the flow drawn, which no "
                          "time subset shows")
        g["omega_errors"] = h5py.SoftLink("/profile/omega_err")  # the NeXus name
        mark_nxdata(g, "omega", ["r"], title="surface profile")
        cg = f.create_group("calibration")
        cg.attrs["center_px"] = np.array(m.calibration.center_px)
        cg.attrs["method"] = m.calibration.method
        cg.attrs["mm_per_px"] = m.calibration.mm_per_px
        cg.attrs["fps"] = m.fps
        cg.attrs["working_scale"] = sampler.scale
        cg.attrs["n_theta"] = sampler.n_theta
        cg.attrs["direction_sign"] = m.sign
        f.attrs["input"] = m.info.description
        f.attrs["frames"] = m.frames
        if m.series is not None:
            sg = f.create_group("series")
            put(sg, "t", m.series[0], "s", long_name="window centre")
            put(sg, "omega", m.series[1], "rad/s", long_name="omega per window and ring")
            put(sg, "r", sampler.ring_r, "mm")
            sg.attrs["window_frames"] = cfg["piv"]["series_window"]
            mark_nxdata(sg, "omega", ["t", "r"], title="time-resolved profile")
    with atomic_path(out_dir / "profile.csv") as tmp:
        import pandas as pd

        pd.DataFrame({"r_mm": sampler.ring_r, "omega": m.omega, "omega_err": m.omega_err,
                      "flag": est.flag}).to_csv(tmp, index=False, float_format="%.8g")
    save_figure(plots.piv_profile(sampler.ring_r, m.omega / omega_drive,
                                  m.omega_err / omega_drive, est.flag, est.lag,
                                  m.info.description,
                                  None if truth is None else truth / omega_drive),
                out_dir / "piv.png")
    if m.series is not None:
        save_figure(plots.piv_series(m.series[0], sampler.ring_r, m.series[1] / omega_drive),
                    out_dir / "piv_series.png")
    log.info("wrote %s", path)
    return path


def _spectra(source, sampler: PolarSampler, n_frames: int | None, threads: int):
    """The frames' angular spectra, in order. With more than one thread, frames ahead are
    unwrapped and transformed on `threads` workers (OpenCV kept single-threaded inside each,
    which measured faster than sharing its pool) while the caller accumulates; the
    accumulation stays in frame order, so the result does not depend on the thread count."""
    import cv2

    frames = itertools.islice(iter(source), n_frames)
    if threads <= 1:
        for frame in frames:
            yield sampler.spectrum(frame, 1)
        return
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            pending: collections.deque = collections.deque()
            for frame in frames:
                pending.append(pool.submit(sampler.spectrum, frame, 1))
                if len(pending) > 2 * threads:  # a bounded look-ahead keeps memory flat
                    yield pending.popleft().result()
            while pending:
                yield pending.popleft().result()
    finally:
        cv2.setNumThreads(cv_threads)


def _synthetic_truth(input_spec: str, sampler: PolarSampler
                     ) -> tuple[np.ndarray | None, np.ndarray | None]:
    """The rings' true omega when the input is a `granflow synth` file (else None), and
    the standard error of the finite realisation it was rendered from, where it has one."""
    from granflow.frames.truth import ring_truth

    path = Path(str(input_spec).split(":", 1)[0])
    if path.suffix.lower() not in (".h5", ".hdf5"):
        return None, None
    with h5py.File(path, "r") as f:
        if "truth" not in f:
            return None, None
        t = f["truth"]
        truth = ring_truth(t["r"][()], t["omega"][()], t["weight"][()], sampler.ring_edges)
        realisation = None
        if "omega_err_realisation" in t:
            realisation = np.interp(sampler.ring_r, t["r"][()], t["omega_err_realisation"][()])
        return truth, realisation


def radius_error(sampler: PolarSampler, omega: np.ndarray) -> np.ndarray:
    """The error from where a ring's grains 'count' radially, known to about a pixel
    (rms 1/sqrt(12) working px): that position error times the local gradient."""
    grad = np.full(omega.shape, np.nan)
    ok = np.isfinite(omega)
    if ok.sum() >= 2:
        grad[ok] = np.gradient(omega[ok], sampler.ring_r[ok])
    return np.abs(grad) * sampler.mm_per_px_work / math.sqrt(12)


def _direction(setting: str, shift: np.ndarray) -> float:
    if setting == "ccw":
        return 1.0
    if setting == "cw":
        return -1.0
    total = np.nansum(shift)
    return -1.0 if total < 0 else 1.0
