"""What a recording must pass before and after its frames are measured, and the warnings
it earns: a frame rate stated, a first frame that shows something, frames one interval
apart (granflow.piv.timebase's verdict), no static marks over the moving grains
(granflow.piv.marks), a profile whose expected error is within what a profile may be off."""

from __future__ import annotations

import logging

import numpy as np

from granflow.config import Config
from granflow.errors import InputError
from granflow.frames.readers import FrameInfo
from granflow.piv.marks import StaticSector
from granflow.piv.polar import PolarSampler
from granflow.piv.result import PivResult
from granflow.piv.timebase import Verdict, frame_list

log = logging.getLogger(__name__)

DARK = 0.02  # a first frame whose brightest pixel is below this share of full scale is blank
# a profile expected to be off by more than this (rms over its rings, in units of the drive)
# is not passed silently: beyond it a profile is wrong for the fit (issue 21)
EXPECTED_RMS_MAX = 0.005
# the accuracy a profile is aimed at (issue 21): beyond it, and within EXPECTED_RMS_MAX, an
# info line (not printed under -q) says by how much and what would lower it. The camera
# scenes at 4.1-4.6 px per bead (30 frames, axis and scale given) expected 0.0030-0.0035
# with 0.0018-0.0031 actual (radial nearly all of it); at 9 px per bead 0.0016-0.0017 with
# 0.0010-0.0017; conservative on granflow's steep zone at 0.4 mm/px, 0.0031 expected with
# 0.0007 actual (benchmarks/piv_floor.py, docs/piv.md)
EXPECTED_RMS_AIM = 0.002


def frame_rate(cfg: Config, info: FrameInfo) -> float:
    """camera.fps if given, else the recording's own; refused where neither says (a rate
    assumed is a profile silently scaled by its error)."""
    given = "camera.fps" in cfg.explicit
    if given:
        fps = cfg.camera.fps
        if info.fps is not None and abs(fps / info.fps - 1) > 0.005:
            log.warning("piv: camera.fps = %g overrides the %g fps %s records (right for a "
                        "high-speed camera whose file plays at another rate)", fps, info.fps,
                        info.description)
        return fps
    if info.fps is None:
        raise InputError(f"{info.description} records no frame rate; set camera.fps (frames "
                         "per second of the recording): omega is proportional to it")
    return info.fps


def check_not_blank(frame: np.ndarray | None, where: str) -> None:
    """Refuse a recording whose first frame shows nothing, before any wall or scale is
    sought in it."""
    if frame is None:
        raise InputError(f"{where}: no frame could be read")
    rms, top = float(frame.std()), float(frame.max())
    if frame.dtype.kind in "ui":  # in counts
        blank = rms < 1.0 or top < DARK * np.iinfo(frame.dtype).max
    else:
        blank = not rms > 1e-6 * abs(top)
    if blank:
        raise InputError(f"{where}: the first frame is blank (mean {float(frame.mean()):.3g}, "
                         f"rms {rms:.3g}, max {top:.3g}): no light, a "
                         "lens cap, or an exposure far too short; nothing to measure")


def check_time_base(v: Verdict, where: str) -> None:
    """Refuse a recording whose frames are not one interval apart (frames counted from 0),
    or warn that this could not be checked."""
    if v.not_checked:
        log.warning("piv: the time base (repeated, dropped or foreign frames) is not checked: "
                    "%s", v.not_checked)
        return
    if v.still:
        log.warning("piv: the time base is not checked over frame(s) %s: the rings fastest at "
                    "the start stand still there (the flow switched?), so repeated frames "
                    "cannot be told from it", frame_list(v.still))
    if v.collapsed or v.backwards:
        bad = sorted(v.collapsed + v.backwards)
        raise InputError(f"{where}: frame(s) {frame_list(bad)} do not follow from their "
                         "predecessors (their correlation collapses, or the flow runs "
                         "backwards from them): frames of another source (a second camera's, "
                         "mirrored?) or out of order; give one camera's frames in recording "
                         "order")
    if v.repeated:
        raise InputError(f"{where}: frame(s) {frame_list(v.repeated)} repeat their predecessors "
                         f"(no shift where the fastest rings move {v.shift:.2f} samples per "
                         "frame): duplicates of the camera or grabber, which would slow the "
                         "profile; remove them from the recording")
    if v.after_gap:
        frames = [t for t, _ in v.after_gap]
        spans = ", ".join(f"{a:.1f}" for _, a in v.after_gap[:8])
        raise InputError(f"{where}: frame(s) {frame_list(frames)} follow their predecessors "
                         f"after {spans} frame intervals: frames were dropped, which would "
                         "speed the profile; give a recording without gaps (or cut it at "
                         "them)")


def warn_static(sectors: list[StaticSector], sampler: PolarSampler) -> None:
    """One warning for the static marks found, with the piv.mask_sectors that hides them."""
    if not sectors:
        return
    where = "; ".join(f"{x.lo_deg:g}-{x.hi_deg:g} deg over r = "
                      f"{sampler.ring_edges[min(x.rings)]:.0f}-"
                      f"{sampler.ring_edges[max(x.rings) + 1]:.0f} mm" for x in sectors)
    keys = ", ".join(f"[{x.lo_deg:g}, {x.hi_deg:g}]" for x in sectors)
    log.warning("piv: static texture where the grains move (%s): marks over the surface (a "
                "sticker, a screw, a reflection) pull those rings towards zero; hide them with "
                "piv.mask_sectors = [%s] (counter-clockwise as displayed), or piv.mask",
                where, keys)


def warn_expected_error(res: PivResult, px_per_bead: float, radial_share: float) -> None:
    """Warn, naming what would lower it, where the profile's expected rms error
    (PivResult.expected_error, its radial part that share of the stated one) is beyond
    EXPECTED_RMS_MAX; say so at info level beyond EXPECTED_RMS_AIM. A warning, not a
    refusal: the expected error tells the actual only to a factor of about 2 either way, and
    each ring's error is stated for the fit to weight (docs/piv.md: both scene families
    measured against their truth)."""
    parts = res.expected_error(radial_share)
    if not parts["total"] > EXPECTED_RMS_AIM:
        return
    beyond = EXPECTED_RMS_MAX if parts["total"] > EXPECTED_RMS_MAX else EXPECTED_RMS_AIM
    worst = max(("random", "radial", "scale"), key=parts.get)
    remedy = {
        "random": f"more frames (this recording has {res.frames})",
        "radial": f"finer pixels where the gradient is steep (the frames give "
                  f"{px_per_bead:.1f} px per bead; 8 or more keep this part small)",
        "scale": "camera.mm_per_px set to within the walls' error",
    }[worst]
    log.log(logging.WARNING if beyond == EXPECTED_RMS_MAX else logging.INFO,
            "piv: the profile is expected to be off by %.4f Omega rms over its rings "
            "(random %.4f, radial %.4f, scale %.4f), more than %g; its rings' errors say "
            "where. Mostly %s: %s would lower it", parts["total"], parts["random"],
            parts["radial"], parts["scale"], beyond, worst, remedy)
