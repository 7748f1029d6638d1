"""The PIV's measurement: a recording in, its surface profile omega(r) with errors out, in
memory (granflow.io.piv writes it). The frames are read once, reduced and unwrapped about
the axis, and their spectra accumulated for every lag (granflow.piv.correlation) while the
time base, the static marks and the inner cylinder's top are followed; then the checks
decide whether the profile stands."""

from __future__ import annotations

import itertools
import logging
import math
import queue
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from granflow.config import Config
from granflow.context import check_memory, resolve_threads
from granflow.errors import InputError
from granflow.fitting.profiles import check_drive
from granflow.frames.readers import open_frames
from granflow.piv.checks import (
    check_not_blank,
    check_time_base,
    frame_rate,
    warn_expected_error,
    warn_static,
)
from granflow.piv.correlation import (
    FLAG_NAMES,
    FLAG_STATIC,
    CorrelationAccumulator,
    PeakRules,
    estimate_all,
    estimate_rings,
)
from granflow.piv.drive import DriveCheck
from granflow.piv.drive import check as check_drive_rotation
from granflow.piv.geometry import calibrate, first_ring_radius
from granflow.piv.marks import StaticMarks
from granflow.piv.polar import Calibration, PolarSampler, read_mask
from granflow.piv.result import PivResult
from granflow.piv.timebase import TimeBase
from granflow.progress import Progress

log = logging.getLogger(__name__)

# the walls' scale is refused where its stated error costs the profile more than this (rms
# over the rings, in units of the drive): twice the error then stays below the profile's
# 0.005. The cost (_scale_error: the local slope times r times the relative error) is
# honest: on the camera scenes (seed 1, axis given, the walls' scale against the true one)
# the profile's extra error came out 0.8-1.2 times the cost at the scale's actual error
# (docs/piv.md)
SCALE_COST_MAX = 0.0025
# where a ring's grains count radially, rms in working px: the stated per-ring error takes
# 1/sqrt(12), a bound (granflow's default scene, 0.2 mm/px, has 85-95 % of its rings
# within 2 of its errors with it, 69 % with 0.12, about the mean measured below); what a
# profile is expected to be off by over its rings takes the largest measured, once each
# ring's rows lie symmetric about it, of (errors against the truth less their random part)
# / gradient: 0.05-0.16 on granflow's scenes (0.25 and 0.4 mm/px, two profiles, plain and
# shadowed, 30 and 120 frames), 0.08-0.18 on the camera scenes (22 round variants at
# 0.28-0.48 mm/px, seed 1)
RADIAL_PX = 1 / math.sqrt(12)
RADIAL_PX_EXPECTED = 0.18
# piv.background: frames spread over the recording for the median; a ring whose grains
# travel fewer beads than this over the recording is flagged (the median keeps some of
# their texture)
BACKGROUND_FRAMES = 48
MIN_TRAVEL_BEADS = 10.0


def measure(frames, cfg: Config, *, progress: bool | None = None) -> PivResult:
    """The surface profile of `frames`: a path or spec (video, image folder or glob, TIFF,
    FILE.h5[:/DATASET]), a (T, Y, X) numpy array, any sequence of 2-D frames, or a
    granflow.frames.readers.FrameSource; measured with `cfg` (a granflow Config). Frames
    from Python carry no frame rate or scale: camera.fps and camera.mm_per_px give them.
    `progress`: a bar on stderr. Nothing is written; bad input raises InputError."""
    if not isinstance(cfg, Config):
        raise TypeError(f"cfg must be a granflow Config (granflow.load_config), not "
                        f"{type(cfg).__name__}")
    threads = resolve_threads(cfg.run.threads)
    p, c = cfg.piv, cfg.cell
    source = open_frames(str(frames) if isinstance(frames, Path) else frames)
    info = source.info
    fps = frame_rate(cfg, info)
    n_frames = info.count
    if p.max_frames and (n_frames is None or n_frames > p.max_frames):
        n_frames = p.max_frames
    if n_frames is not None and n_frames < 3:
        raise InputError(f"{info.description} has {n_frames} frame(s); the shortest lag "
                         "needs at least 3")
    check_not_blank(next(iter(source), None), info.description)
    cal = calibrate(cfg, source, info)
    mm = cal.mm_per_px
    hidden = read_mask(p.mask, info.shape)
    sampler = PolarSampler.for_profile(info.shape, cal, c, p, first_ring_radius(c), hidden)
    partial = int(np.count_nonzero(sampler.visible < 1))
    if partial:
        log.info("piv: %d of %d rings are measured over their visible arc (%.0f-%.0f %% of "
                 "the circle in view)", partial, sampler.n_rings, 100 * sampler.visible.min(),
                 100 * sampler.visible.max())
    if p.background == "median":
        sampler.set_background(_spread(source, n_frames, BACKGROUND_FRAMES))
    lags = [lag for lag in p.lags if n_frames is None or lag <= max(1, n_frames // 3)]
    if not lags:
        raise InputError(f"{info.description} has {n_frames} frames: too few for the lags "
                         f"{p.lags} (a lag may be at most a third of the recording)")
    history = (max(lags) + 1 + 4 * threads) * sampler.n_rows * sampler.n_modes * 8
    sums = (p.subsets + 2) * len(lags) * sampler.n_rings * sampler.n_modes * 16
    check_memory(history + sums, cfg.run.memory_fraction,
                 "use shorter piv.lags, wider rings or fewer piv.samples_per_grain")
    log.info("piv: %s, %s frames of %d x %d px at %g fps, %g mm/px; working scale 1/%d, "
             "%d rings x %d angular samples", info.description, n_frames or "?",
             info.shape[1], info.shape[0], fps, mm, sampler.scale, sampler.n_rings,
             sampler.n_theta)

    rules = PeakRules.from_config(p)

    def window_shifts(acc: CorrelationAccumulator, cross: np.ndarray,
                      pairs: np.ndarray) -> np.ndarray:
        est = estimate_rings(acc, cross, pairs, rules, acc.contrast())
        return est.shift

    acc = CorrelationAccumulator(sampler, lags, n_frames, p.subsets, p.series_window,
                                 workers=threads, window_estimate=window_shifts)
    drive = None
    if p.drive_check and c.r_inner == 0:
        log.warning("piv: no inner cylinder (cell.r_inner = 0), so no top turning with the "
                    "drive: the frame rate (%g fps) and cell.omega are not checked, and omega "
                    "scales with both; only omega above the drive is caught", fps)
    elif p.drive_check:
        try:
            drive = DriveCheck(info.shape, cal, c, p, lags, n_frames, hidden)
        except InputError as exc:  # the top is not in view
            log.warning("piv: the frame rate is not checked against the drive: %s", exc)

    drive_frames = 0 if drive is None else drive.frames

    def spectra(k: int, frame: np.ndarray):
        """The frame's spectrum, and that of the inner cylinder's top over the first
        drive_frames frames: one reduction and prefilter for both."""
        work = sampler.working(frame)
        top = drive.sampler.working_spectrum(work, 1) if k < drive_frames else None
        return sampler.working_spectrum(work, 1), top

    timebase = TimeBase(sampler)
    marks = StaticMarks(sampler)
    bar = Progress(n_frames, "piv", "frames", enabled=bool(progress))
    for spec, top in _in_order(spectra, itertools.islice(iter(source), n_frames), threads):
        if top is not None:
            drive.add_spectrum(top)
        acc.add_spectrum(spec)
        timebase.add_spectrum(spec)
        marks.add_spectrum(spec)
        if timebase.choosing:  # the fastest rings of the frames so far
            early = estimate_rings(acc, acc.cross.sum(axis=0), acc.pairs.sum(axis=0), rules,
                                   acc.contrast())
            timebase.choose(early.shift, early.flag == 0)
        bar.advance()
    bar.close()
    if acc.frames < 3:
        raise InputError(f"{info.description}: only {acc.frames} frame(s) could be read")
    contrast = acc.contrast()
    est = estimate_all(acc, rules)
    if timebase.probes is None and not timebase.not_checked:  # fewer pairs than its buffer
        timebase.choose(est.shift, est.flag == 0)
    verdict = timebase.verdict()
    check_time_base(verdict, info.description)
    static_sectors = marks.sectors(est.shift, np.array([acc.band_power(k)
                                                        for k in range(sampler.n_rings)]))
    warn_static(static_sectors, sampler)
    if sampler.background is not None:
        # the median keeps the texture of grains that travel few beads over the recording,
        # and taking it away biases them: only rings whose grains travel far are kept
        travel = np.abs(est.shift) * acc.frames / sampler.grain_samples
        static = ~(travel >= MIN_TRAVEL_BEADS)
        est.flag[static] |= FLAG_STATIC
        est.shift[static] = np.nan
    to_omega = 2 * math.pi / sampler.n_theta * fps  # samples per frame -> rad/s
    sign = _direction(p.direction, est.shift)
    omega = sign * est.shift * to_omega
    for flag, name in FLAG_NAMES.items():
        n_bad = int(np.count_nonzero(est.flag & flag))
        if n_bad:
            log.warning("piv: %d of %d rings flagged: %s", n_bad, sampler.n_rings, name)
    if not np.isfinite(omega).any():
        raise InputError(f"{info.description}: no ring could be measured (see the flags "
                         "above); check camera.mm_per_px, camera.center_px and the cell's "
                         "radii against the recording")
    fps_from = "given" if "camera.fps" in cfg.explicit else "the recording's"
    reading = None if drive is None else drive.reading(fps, sign, c.omega)
    if c.r_inner > 0:  # without an inner cylinder, said above
        check_drive_rotation(reading, fps, fps_from, c.omega, info.description)
    omega_drive = c.omega
    check_drive(sampler.ring_r, omega / omega_drive,
                np.hypot(est.shift_err * to_omega, radius_error(sampler, omega)) / omega_drive,
                info.description,
                f"the frame rate ({fps_from} {fps:g} fps), the axis or cell.omega = "
                f"{omega_drive:g} rad/s is likely wrong, or the frames are out of order; no "
                "result was written")
    series = None
    if acc.series:
        series = (np.array([(start + p.series_window / 2) / fps for start, _ in acc.series]),
                  np.array([shift for _, shift in acc.series]) * sign * to_omega)
    elif p.series_window:
        log.warning("piv: the recording is shorter than one series window (%d frames)",
                    p.series_window)
    scale_err = _scale_error(cal, sampler, omega)
    if cal.scale_method == "walls" and scale_err is not None:
        cost = float(np.sqrt(np.nanmean(scale_err**2))) / abs(omega_drive)
        if cost > SCALE_COST_MAX:
            rel = cal.mm_per_px_walls_err / cal.mm_per_px
            raise InputError(f"the walls measure the scale as {cal.mm_per_px:.5f} mm/px only "
                             f"to +- {100 * rel:.2f} %, which costs this profile {cost:.4f} "
                             f"Omega rms (more than {SCALE_COST_MAX:g}); set "
                             f"camera.mm_per_px to within {100 * rel * SCALE_COST_MAX / cost:.2f}"
                             " % (from a ruler in view, or the cell's known size in the frame);"
                             " no result was written")
    omega_err_stat = est.shift_err * to_omega
    result = PivResult(
        r=sampler.ring_r, r_lo=sampler.ring_edges[:-1], r_hi=sampler.ring_edges[1:],
        omega=omega, omega_err_stat=omega_err_stat,
        omega_err_radius=radius_error(sampler, omega), omega_err_scale=scale_err,
        flag=est.flag, lag=est.lag, peak_ratio=est.ratio, correlation=est.strength,
        contrast=contrast, visible=sampler.visible,
        omega_subsets=(None if est.subset_shift is None
                       else sign * est.subset_shift * to_omega),
        calibration=cal, fps=fps, working_scale=sampler.scale, n_theta=sampler.n_theta,
        direction_sign=sign, drive=reading, frames=acc.frames,
        time_base=verdict.not_checked or "checked",
        static_sectors_deg=np.array([[x.lo_deg, x.hi_deg] for x in static_sectors],
                                    dtype=float).reshape(-1, 2),
        series_t=None if series is None else series[0],
        series_omega=None if series is None else series[1],
        input=info.description, config=cfg)
    warn_expected_error(result, c.d_bulk / sampler.mm_per_px_work,
                        RADIAL_PX_EXPECTED / RADIAL_PX)
    return result


def _spread(source, n_frames: int | None, count: int) -> list[np.ndarray]:
    """`count` frames spread evenly over the recording (the first ones where its length
    is not known); one pass through it."""
    stride = max(1, (n_frames or count) // count)
    picked = []
    for k, frame in enumerate(itertools.islice(iter(source), n_frames)):
        if k % stride == 0:
            picked.append(frame)
            if len(picked) == count:
                break
    return picked


def _in_order(work, frames, threads: int):
    """work(k, frame) for each frame, yielded in frame order. With more than one thread,
    a reader thread pulls the frames (the HDF5 or video read) and hands each to one of
    `threads` workers (OpenCV kept single-threaded inside each, which measured faster than
    sharing its pool; OpenCV, numba and scipy's FFT release the GIL), so that reading, the
    workers and the caller's accumulation overlap; the caller still receives the results in
    frame order and each frame's work is the same, so the result does not depend on the
    thread count. The look-ahead is bounded (memory flat); an error in the reader or in a
    worker is raised here, and closing the generator stops the reader."""
    import cv2

    if threads <= 1:
        for k, frame in enumerate(frames):
            yield work(k, frame)
        return
    cv_threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    pending: queue.Queue = queue.Queue(maxsize=2 * threads)
    stop = threading.Event()
    try:
        with ThreadPoolExecutor(max_workers=threads) as pool:
            reader = threading.Thread(target=_read_ahead, args=(work, frames, pool, pending, stop),
                                      name="piv-reader", daemon=True)
            reader.start()
            try:
                while (item := pending.get()) is not _DONE:
                    if isinstance(item, BaseException):
                        raise item
                    yield item.result()
            finally:
                stop.set()
                reader.join()
    finally:
        cv2.setNumThreads(cv_threads)


_DONE = object()  # the reader's last item


def _read_ahead(work, frames, pool: ThreadPoolExecutor, pending: queue.Queue,
                stop: threading.Event) -> None:
    """_in_order's reader: each frame submitted to `pool`, its future put on `pending` in
    frame order, then _DONE, or the exception that stopped the reading."""

    def put(item) -> bool:
        while not stop.is_set():
            try:
                pending.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    try:
        for k, frame in enumerate(frames):
            if stop.is_set() or not put(pool.submit(work, k, frame)):
                return
    except BaseException as exc:  # a frame that cannot be read: raised in the caller
        put(exc)
        return
    put(_DONE)


def _scale_error(cal: Calibration, sampler: PolarSampler, omega: np.ndarray
                 ) -> np.ndarray | None:
    """The cost in omega of the scale's uncertainty: a ring's radius is known as well as
    the scale, r * (relative error) times the local gradient. The walls' error where the
    scale is theirs; where one was given, its difference from the walls' (the two
    calibrations disagree by that much; one of them is off)."""
    if cal.scale_method == "walls":
        rel = cal.mm_per_px_walls_err / cal.mm_per_px
    elif cal.scale_method in ("given", "default") and math.isfinite(cal.mm_per_px_walls):
        rel = abs(cal.mm_per_px - cal.mm_per_px_walls) / cal.mm_per_px
    else:
        return None
    return _slope(sampler, omega) * sampler.ring_r * rel


def _slope(sampler: PolarSampler, omega: np.ndarray) -> np.ndarray:
    """|d omega / dr| over the measured rings (NaN elsewhere)."""
    grad = np.full(omega.shape, np.nan)
    ok = np.isfinite(omega)
    if ok.sum() >= 2:
        grad[ok] = np.gradient(omega[ok], sampler.ring_r[ok])
    return np.abs(grad)


def radius_error(sampler: PolarSampler, omega: np.ndarray) -> np.ndarray:
    """The error from where a ring's grains 'count' radially (which beads its rows see,
    and how the working frame weights them), RADIAL_PX working px rms: that position error
    times the local gradient."""
    return _slope(sampler, omega) * sampler.mm_per_px_work * RADIAL_PX


def _direction(setting: str, shift: np.ndarray) -> float:
    if setting == "ccw":
        return 1.0
    if setting == "cw":
        return -1.0
    total = np.nansum(shift)
    return -1.0 if total < 0 else 1.0
