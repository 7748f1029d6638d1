"""The drive in the recording: the top of the inner cylinder turns rigidly with the drive Ω,
so where it shows texture (marks, screws, a pattern), its rotation measured by the same
correlation as the rings checks the frame rate and cell.omega together, in both
directions (a profile faster than the drive catches only a rate set too high).

A band of the top (0.4 R_i to R_i less a bead) is one ring, correlated over the first
DRIVE_FRAMES frames with the stage's lags. A top at rest (a cover that does not turn) or
without texture gives no check, and says so.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from granflow.errors import InputError
from granflow.piv.correlation import CorrelationAccumulator, PeakRules, estimate_all
from granflow.piv.polar import Calibration, PolarSampler

log = logging.getLogger(__name__)

DRIVE_FRAMES = 60  # rigid rotation of many marks: a few tens of frames give 1e-4
AT_REST = 0.2  # a top turning slower than this share of the drive is not the drive
# beyond 3 errors and this share the rate or the drive is wrong: the method itself reads a
# rigid rotation to 1e-4 on most scenes, but 0.8 % slow on one coarse scene (4 px per bead,
# the axis on the pixel grid's centre); between WARN and TOLERANCE a warning
TOLERANCE = 0.01
WARN = 0.002


@dataclass
class DriveReading:
    omega_norm: float  # the top's omega / cell.omega
    err: float


class DriveCheck:
    def __init__(self, frame_shape, cal: Calibration, cell, piv, lags: list[int],
                 n_frames: int | None, hidden: np.ndarray | None = None):
        r_lo, r_hi = 0.4 * cell.r_inner, cell.r_inner - max(3.0, 2 * cell.d_bulk)
        self.sampler = PolarSampler(frame_shape, cal, r_inner=r_lo, r_outer=r_hi,
                                    ring_width=r_hi - r_lo, margin=0.0, d_bulk=cell.d_bulk,
                                    samples_per_grain=piv.samples_per_grain,
                                    prefilter=piv.prefilter, hidden=hidden,
                                    hidden_sectors=piv.mask_sectors,
                                    min_visible=piv.min_visible)
        self.frames = min(DRIVE_FRAMES, n_frames) if n_frames else DRIVE_FRAMES
        self.lags = [lag for lag in lags if lag <= max(1, self.frames // 3)]
        self.acc = CorrelationAccumulator(self.sampler, self.lags, self.frames, 4, 0, 1)
        self.piv = piv

    def add_spectrum(self, spec: np.ndarray) -> None:
        """The next of the first `frames` frames, as its spectrum: self.sampler's, which has
        the stage sampler's working scale and prefilter (the same calibration, bead size
        and [piv] settings), so the frame reduced once serves both."""
        self.acc.add_spectrum(spec)

    def reading(self, fps: float, sign: float, drive: float) -> DriveReading | None:
        p = self.piv
        if self.acc.frames < 3:
            return None
        est = estimate_all(self.acc, PeakRules.from_config(p))
        if est.flag[0] or not math.isfinite(est.shift_err[0]):
            return None
        to_norm = sign * 2 * math.pi / self.sampler.n_theta * fps / drive
        return DriveReading(float(est.shift[0] * to_norm), float(est.shift_err[0] * abs(to_norm)))


def check(reading: DriveReading | None, fps: float, fps_from: str, drive: float,
          where: str) -> None:
    """Refuse a recording whose inner cylinder does not turn at cell.omega by its frame rate."""
    if reading is None:
        log.warning("piv: the inner cylinder's top shows no usable texture: the frame rate and "
                    "cell.omega are not checked against the drive (omega scales with both)")
        return
    w, err = reading.omega_norm, reading.err
    if abs(w) < AT_REST:
        # a cover at rest reads zero to its error; anything else is misread (a top the PIV
        # cannot follow, static marks over it)
        at_rest = abs(w) <= max(3 * err, 0.01)
        log.warning("piv: the inner cylinder's top turns at %.3f +- %.3f Omega: %s; the frame "
                    "rate and cell.omega are not checked against the drive", w, err,
                    "a cover at rest, not the drive" if at_rest else
                    "neither at rest nor at the drive, so misread (static marks over it need "
                    "piv.mask)")
        return
    if w < 0 and abs(w + 1) <= max(3 * err, TOLERANCE):
        raise InputError(f"{where}: the inner cylinder's top turns backwards, at {w:.4f} +- "
                         f"{err:.4f} Omega: the drive turns the other way than piv.direction "
                         'says; set piv.direction = "auto" (or the other of "ccw" and "cw")')
    if abs(w - 1) > max(3 * err, TOLERANCE):
        # a frame rate off by a factor of two or more is not a rate to suggest: frames out
        # of order or of two recordings give such readings
        fix = (f"camera.fps = {fps / w:.4g} would make it turn at Omega" if 0.5 < w < 2 else
               "far from any plausible rate: frames out of order or of two recordings?")
        raise InputError(f"{where}: the inner cylinder's top turns at {w:.4g} +- {err:.4g} "
                         f"Omega by {fps_from} {fps:g} fps, not at the drive: the frame rate "
                         f"or cell.omega = {drive:g} rad/s is off by {100 * (w - 1):+.3g} % "
                         f"({fix}), or the axis is, or something static over the top needs "
                         "piv.mask (piv.drive_check = false skips this check)")
    if abs(w - 1) > max(3 * err, WARN):
        log.warning("piv: the inner cylinder's top turns at %.4f +- %.4f Omega by %s %g fps: "
                    "%.1f %% off, within what the method's resolution allows (%g %%); check "
                    "the frame rate and cell.omega if they should be exact", w, err, fps_from,
                    fps, 100 * (w - 1), 100 * TOLERANCE)
        return
    log.info("piv: the inner cylinder's top turns at %.4f +- %.4f Omega: frame rate and drive "
             "agree", w, err)
