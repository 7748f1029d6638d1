"""The geometry a recording is measured at: its scale (mm per px) and the cell's axis, as
the walls measure them and as the config or the recording claim them, and the rules that
take one, warn about the difference, or refuse the recording. Walls that are ellipses (a
tilted camera, frames stretched by their writer) are rectified. The walls themselves are
found by granflow.piv.calibration; the flow witnesses the tilt and the axis of the surface
the grains turn on (granflow.piv.tilt)."""

from __future__ import annotations

import dataclasses
import logging
import math

import numpy as np

from granflow.config import Config
from granflow.errors import InputError
from granflow.frames.readers import FrameInfo
from granflow.piv.calibration import (
    TEXTURE_EDGE_D,
    find_walls,
    lit_shift_px,
    mean_frame,
    perspective_px,
    rectify,
    stretch_matrix,
    stretch_ratio,
    texture_edge_px,
    tops_height_ratio,
    witnessed_scale,
)
from granflow.piv.polar import (
    Calibration,
    check_axis,
    read_mask,
    wall_guard_mm,
    working_scale,
)
from granflow.piv.tilt import FlowAxis, FlowWitness, flow_witness

log = logging.getLogger(__name__)

# walls more elliptic than this (1 - minor/major; a camera tilted by 2.6 degrees), every
# edge of both alike beyond its errors (AxisFit.tilt), are rectified if that makes them
# round. An affine map leaves the
# perspective of a tilt (0.0023 Omega rms at 6 degrees, 0.014 at 12 for a camera 5 cell
# diameters away): beyond MAX_TILT_DEG the recording is refused
ELLIPSE_MIN = 0.001
MAX_TILT_DEG = 10.0
# the flow's 2 phi harmonic (granflow.piv.tilt) beyond this many of its errors is a tilt.
# Over both families (benchmarks/tilt_flow.py: 30 camera variants x seeds 1-2 and granflow's
# 7 looks, 30 frames, about the true axis) round cells reached 3.0 (mixed greys; brick
# 2.0-2.3), the 5.5 degree tilts 5.8 and 8.5, granflow's 4 / 6 degree views 6.3 / 16.3;
# 3 degrees (eps 0.0014-0.0017) is within the noise (2.5-3.9; docs/piv.md)
FLOW_TILT_Z = 5.0
# a given scale is refused only where the walls put it further off than this: walls read
# from correct scales stayed within 0.3 % on granflow's scenes and their variants, but
# reached 3.7 % (bright walls) and 6.8 % (a camera 0.5 m above walls 30 mm high) on the
# independent camera scenes (tests/camerascenes); closer, a warning gives both values
GIVEN_SCALE_GROSS = 0.10
# the axis found from the walls is refused where it is known worse than this (mm; an axis
# 0.4 / 1 mm off costs 0.0031 / 0.0093 Omega rms on the default scene)
AXIS_ERR_MAX_MM = 0.25
# the flow's axis (granflow.piv.tilt) is taken over the walls' where they disagree beyond
# this many of their errors together (chi with 2 degrees of freedom: 3.4 is 0.3 %)
AXIS_DISAGREE_Z = 3.4
# the flow's axis moved by more than this (px) from where the rings were drawn is witnessed
# again about the new axis, in at most AXIS_PASSES passes: a ring's response to an offset
# is its grains' (granflow's beads, laid in rings, recovered 0.2-2.4 of a 1 px offset from
# ring to ring, 0.63 of it together, where the camera scenes' packed beads gave 0.9-1.0),
# and a 2 px offset's second-order terms doubled the flow's tilt significance (2.1 -> 4.4)
AXIS_ITERATE_PX = 0.3
AXIS_PASSES = 3
# a given axis is refused only where the walls put theirs further off than all of these (px,
# share of R_o, and the walls' stated errors; measured over both families, docs/piv.md)
GIVEN_AXIS_GROSS_PX = 5.0
GIVEN_AXIS_GROSS_R = 0.02
GIVEN_AXIS_GROSS_ERR = 5.0
# without an inner cylinder the rings start this many bead diameters from the axis: closer,
# the grains cross a small fraction of a pixel per frame, and rings of the rigidly turning
# disc read low by 0.002-0.006 Omega at 3-7 d (1-2.4 of their errors, granflow's scenes at
# 0.2 and 0.25 mm/px; from 8 d on within their errors and 3e-4: docs/classic-cell.md).
# On the camera scenes (classic_dark_walls, classic_bright_walls, seed 1, 40 frames, both
# given) every ring inside 6 d reads low, by 0.004-0.068 Omega (up to 4 of its errors),
# from 6 to 8 d by at most 0.007 (1.2 of its errors): 8 d holds on both (docs/piv.md)
AXIS_STOP_D = 8.0


def first_ring_radius(cell) -> float:
    """Where the rings start (mm, before piv.margin): the inner wall, or without an inner
    cylinder AXIS_STOP_D beads from the axis."""
    return cell.r_inner if cell.r_inner > 0 else AXIS_STOP_D * cell.d_bulk


def _setting(cfg: Config, key: str, from_file):
    """An explicit config value wins; then what the recording says; then the default."""
    if key in cfg.explicit or from_file is None:
        return cfg.value(key)
    return from_file


def _scale_source(cfg: Config, info: FrameInfo) -> tuple[float | str, str]:
    """(camera.mm_per_px as claimed, who claims it): config, the recording, or nobody."""
    if "camera.mm_per_px" in cfg.explicit:
        return cfg.camera.mm_per_px, "camera.mm_per_px"
    if info.mm_per_px is not None:
        return info.mm_per_px, f"the recording's scale ({info.description})"
    return cfg.camera.mm_per_px, ""


def _rectified(walls, mean: np.ndarray, c: dict):
    """(walls, stretch): where the walls are ellipses, the walls found again in the frame
    seen square-on, and the map that does it (else None). A rectification is kept only if
    it makes the walls rounder (elliptic noise of coarse frames does not go away by it);
    it is repeated while it helps, for the perspective of wider tilts."""
    stretch = None
    if 1 - walls.axis_ratio > ELLIPSE_MIN and not walls.tilt:
        log.info("piv: the walls' edges look elliptic (minor / major axis %.4f) but not all "
                 "alike beyond their errors: a wall's appearance, not a tilt; left as is",
                 walls.axis_ratio)
    for _ in range(3):
        if not (walls.tilt and 1 - walls.axis_ratio > ELLIPSE_MIN):
            break
        trial = stretch_matrix(walls.axis_ratio, walls.major_angle_deg)
        if stretch is not None:
            trial = stretch @ trial
        scale_now = (c.r_outer / walls.r_outer_px if math.isfinite(walls.r_outer_px)
                     else c.r_inner / walls.r_inner_px)
        try:
            again = find_walls(rectify(mean, walls.center_px, trial), c.r_inner,
                               c.r_outer, scale_now, walls.center_px)
        except InputError:
            break
        if not 1 - again.axis_ratio < 0.5 * (1 - walls.axis_ratio):
            if stretch is None:
                log.info("piv: the walls look elliptic (minor / major axis %.4f) but "
                         "rectifying does not make them round: not a tilt, left as is",
                         walls.axis_ratio)
            break
        walls, stretch = again, trial
    if stretch is not None:
        q = stretch_ratio(stretch)
        tilt = math.degrees(math.acos(min(q, 1.0)))
        if tilt > MAX_TILT_DEG:
            raise InputError(f"the walls are ellipses of axis ratio {q:.3f}: a camera tilted "
                             f"by {tilt:.1f} degrees, more than the {MAX_TILT_DEG:g} an affine "
                             "rectification is good for; record square-on, or rectify the "
                             "frames first")
        log.warning("piv: the walls are ellipses (minor / major axis %.4f): a camera tilted by "
                    "%.1f degrees, or frames stretched by %.2f %%; the frames are rectified "
                    "(the walls then %.5f)", q, tilt, 100 * (1 / q - 1), walls.axis_ratio)
    return walls, stretch


def _decide_scale(claimed, claimant: str, walls, stretch, c: dict, r_texture_px: float):
    """(mm_per_px, how, stretch, walls' value, its error): the walls' scale for "auto" or
    where none is given (loudly, if it differs from the default); a given one is the
    user's calibration: taken, with a warning giving both values where the walls disagree
    beyond max(3 sigma, 0.1 %), refused only beyond GIVEN_SCALE_GROSS (or 5 sigma), along
    the walls' major axis or, for frames stretched by their writer, their minor."""
    measured, err = walls.scale(c.r_inner, c.r_outer, c.d_bulk)
    if c.r_inner <= 0 and (claimed == "auto" or not claimant):
        # one wall has no second to take out where its crossing lies from the grains' edge,
        # which is how the wall looks: on the independent camera scenes the outer wall
        # alone put the scale 2-6 % off (bright walls, a rim, a close camera), 19-33 of its
        # errors; 0.25 % only for dark walls seen from afar (docs/classic-cell.md)
        what = ('camera.mm_per_px = "auto" needs two walls' if claimed == "auto"
                else "no scale is given, and none can be measured")
        raise InputError(f"{what}: without an inner cylinder the outer wall alone measures "
                         f"{measured:.5f} mm/px, but where the grains end beside one wall "
                         "depends on how it looks (2-6 % off on bright walls, a rim or a close"
                         " camera); set camera.mm_per_px (from a ruler in view, or the cell's "
                         "known size in the frame)")
    measured, err = witnessed_scale(measured, err, c.r_outer, r_texture_px, c.d_bulk,
                                    c.d_wall)
    agree = max(3 * err, 0.001 * measured)
    gross = max(5 * err, GIVEN_SCALE_GROSS * measured)
    if c.r_inner == 0:
        log.info("piv: the outer wall at %.1f px around (%.2f, %.2f) px: %.5f +- %.5f mm/px "
                 "for its %g mm", walls.r_outer_px, *walls.center_px, measured, err, c.r_outer)
    else:
        log.info("piv: walls at %.1f and %.1f px around (%.2f, %.2f) px: %.5f +- %.5f mm/px "
                 "for cell radii %g and %g mm", walls.r_inner_px, walls.r_outer_px,
                 *walls.center_px, measured, err, c.r_inner, c.r_outer)
    if claimed == "auto":
        return measured, "walls", stretch, measured, err
    if stretch is not None and claimant and abs(claimed - measured) > agree:
        q = stretch_ratio(stretch)
        if abs(claimed - measured / q) <= agree / q:
            log.warning("piv: %s matches the walls along their minor axis: frames stretched "
                        "by %.2f %% along the other (resized by their writer?)", claimant,
                        100 * (1 / q - 1))
            return float(claimed), "given", stretch / q, measured / q, err / q
    if abs(claimed - measured) <= agree:
        return float(claimed), "given" if claimant else "default", stretch, measured, err
    off = 100 * (claimed / measured - 1)
    if claimant and abs(claimed - measured) <= gross:
        log.warning("piv: %s = %g mm/px and the walls' %.5f +- %.5f mm/px differ by %+.2f %%; "
                    "the given scale is used, and the difference is in the profile's error "
                    "(omega_err_scale)", claimant, claimed, measured, err, off)
        return float(claimed), "given", stretch, measured, err
    if claimant:
        raise InputError(f"{claimant} = {claimed:g} mm/px disagrees with the walls, which "
                         f"measure {measured:.5f} +- {err:.5f} mm/px ({off:+.1f} %, more than "
                         f"the {100 * gross / measured:.0f} % the walls of correct scales "
                         f"stay within) for cell.r_inner, r_outer = {c.r_inner:g}, "
                         f'{c.r_outer:g} mm; set camera.mm_per_px = "auto" to use the walls\' '
                         "scale, or correct the cell's radii")
    log.warning("piv: no scale given; the walls measure %.5f mm/px, used instead of the "
                "default camera.mm_per_px = %g", measured, claimed)
    return measured, "walls", stretch, measured, err


def calibrate(cfg: Config, source, info: FrameInfo) -> Calibration:
    """The scale and the axis. The scale: measured from the walls and the cell's radii with
    camera.mm_per_px = "auto"; a scale given (config or recording) is checked against the
    walls and refused when they disagree beyond their error; with none given, the walls'
    scale replaces the default, loudly. Walls that are ellipses are rectified. The axis:
    given (config or recording) and refined from the walls unless piv.refine_center is
    false (refused if they put it far from the given one), or found from them ("auto");
    then witnessed by the flow (_flow_axis), whose axis is taken where it is the better
    witness, and the tilt (_flow_witnessed)."""
    c = cfg.cell
    claimed, claimant = _scale_source(cfg, info)
    centre = _setting(cfg, "camera.center_px", info.center_px)
    given = None
    if centre != "auto":
        given = (float(centre[0]), float(centre[1]))
        check_axis(info.shape, given)
    # with no scale at all, the search starts where the outer wall fills 90 % of the frame
    search = (claimed if claimed != "auto" else info.mm_per_px
              or c.r_outer / (0.45 * min(info.shape)))
    first: list[np.ndarray] = []
    mean = mean_frame(iter(source), 50, first)
    try:
        walls = find_walls(mean, c.r_inner, c.r_outer, search, given, first, c.d_bulk)
    except InputError as exc:
        if claimed == "auto":
            raise InputError(f'camera.mm_per_px = "auto" needs the walls, and {exc}') from None
        if given is None:
            raise
        log.warning("piv: the walls could not be fitted; using the given axis (%.2f, %.2f) px "
                    "as it is, and the scale %g mm/px unchecked", *given, claimed)
        return Calibration(given, float(claimed), "config", center_px_from="given")
    walls, stretch = _rectified(walls, mean, c)
    if stretch is not None:
        first = [rectify(f, walls.center_px, stretch) for f in first]
    r_out = walls.r_outer_px if math.isfinite(walls.r_outer_px) else c.r_outer / search
    px_per_mm = r_out / c.r_outer
    r_texture = texture_edge_px(first, walls.center_px, r_out,
                                (c.r_outer - c.r_inner) * px_per_mm, c.d_bulk * px_per_mm,
                                inward=False)
    mm, how, stretch, measured, err = _decide_scale(claimed, claimant, walls, stretch, c,
                                                    r_texture)
    # the grains' look, lit from one side, moves the edges lit beads make (AxisFit.
    # surface_axis takes them back); what is left of it is in the axis's stated error
    lit = lit_shift_px(first, walls.center_px, c.r_inner / mm, c.r_outer / mm, c.d_bulk / mm)
    surface, surface_err = walls.surface_axis(lit)
    # the walls' tops seen in perspective carry the camera's offset from the axis
    layer = c.d_wall + TEXTURE_EDGE_D * c.d_bulk
    surface_err = math.hypot(surface_err,
                             perspective_px(walls.r_outer_px, r_texture, mm, layer))
    _check_inner_top(cfg, tops_height_ratio(walls.r_outer_px, r_texture, mm, layer), mm)
    if all(map(math.isfinite, lit)) and math.hypot(*lit) > surface_err:
        log.info("piv: the grains look lit from one side: the edges they and the glued beads "
                 "make are taken back by (%+.2f, %+.2f) px", *lit)
    axis, axis_method = surface, "auto"
    if given is not None:
        axis_method = "config" if "camera.center_px" in cfg.explicit else "file"
        moved = math.hypot(axis[0] - given[0], axis[1] - given[1])
        who = ("camera.center_px" if axis_method == "config"
               else f"the recording's center_px ({info.description})")
        if not cfg.piv.refine_center:
            axis = given
        elif surface_err * mm > AXIS_ERR_MAX_MM and moved <= GIVEN_AXIS_GROSS_ERR * surface_err:
            # walls that would have an auto axis refused refine nothing they agree with
            log.info("piv: the walls put the axis only to +- %.2f px, %.2f px from the given "
                     "one: the given axis is used as it is", surface_err, moved)
            axis = given
        elif moved > max(GIVEN_AXIS_GROSS_PX, GIVEN_AXIS_GROSS_R * c.r_outer / mm,
                         GIVEN_AXIS_GROSS_ERR * surface_err):
            raise InputError(f"{who} = ({given[0]:.2f}, {given[1]:.2f}) px is {moved:.1f} px "
                             f"from the axis the walls put at ({axis[0]:.2f}, {axis[1]:.2f}) "
                             f"+- {surface_err:.2f} px; set camera.center_px = \"auto\" to "
                             "take the walls' axis, or piv.refine_center = false to use the "
                             "given one as it is")
        else:
            axis_method += "+walls"
            if moved > 3 * surface_err:
                log.warning("piv: %s = (%.2f, %.2f) px is %.2f px from the walls' axis (%.2f, "
                            "%.2f) +- %.2f px; the walls' is used (piv.refine_center = false "
                            "keeps the given one)", who, *given, moved, *axis, surface_err)
    refusal = None
    if given is None and surface_err * mm > AXIS_ERR_MAX_MM:
        refusal = (f"the walls put the axis at ({axis[0]:.2f}, {axis[1]:.2f}) px only to +- "
                   f"{surface_err:.2f} px ({surface_err * mm:.2f} mm, more than "
                   f"{AXIS_ERR_MAX_MM:g})")
    elif axis is surface:
        log.info("piv: axis (%.2f, %.2f) +- %.2f px from the walls%s", *axis, surface_err,
                 "" if given is None else
                 f", {math.hypot(axis[0] - given[0], axis[1] - given[1]):.2f} px from the "
                 "given one")
    cal = Calibration(axis, mm, axis_method, scale_method=how, mm_per_px_walls=measured,
                      mm_per_px_walls_err=err,
                      center_px_err=surface_err,
                      stretch=None if stretch is None else tuple(map(tuple, stretch)),
                      center_px_from="walls" if axis is surface else "given",
                      center_px_walls=surface)
    return _flow_witnessed(cal, cfg, source, info, refusal, lit)


def _check_inner_top(cfg: Config, height_ratio: float, mm: float) -> None:
    """Walls' tops seen in perspective (h/D = `height_ratio`, from the outer wall's): an
    inner cylinder as tall hides the grains within r_inner h/D of it beneath its top,
    which turns with the drive. Beyond piv.margin and the rows the sampler drops beside a
    wall, the first rings would read the top (a camera 0.5 m above walls 30 mm high, the
    camera scenes' beads_close_camera: 3.6 mm hidden, its first rings 0.012-0.04 Omega
    high, 0.0073-0.0080 Omega rms, exit 0 once the flow put its axis): refused, naming a
    piv.margin 1 mm beyond the estimate (which takes the wall's glued layer off the top's
    reach, and so read 2.1 and 3.1 mm of the 3.6 on seeds 2 and 1). Measured only on the
    camera scenes, whose inner and outer walls are alike tall (docs/piv.md)."""
    c, p = cfg.cell, cfg.piv
    hidden = c.r_inner * height_ratio
    mm_w = mm * working_scale(c.d_bulk, p.samples_per_grain, mm)
    if c.r_inner > 0 and hidden > max(p.margin, wall_guard_mm(p.prefilter, mm_w)):
        raise InputError(f"the walls' tops are seen in perspective (h/D {height_ratio:.3f}: "
                         f"the outer wall's top {height_ratio * c.r_outer:.1f} mm beyond where "
                         f"the grains end): an inner cylinder as tall hides the grains within "
                         f"{hidden:.1f} mm of it under its top, which turns with the drive; "
                         f"set piv.margin = {math.ceil(hidden + 1):g} (mm), or record from "
                         "further away")


def _flow_axis(cal: Calibration, seen: FlowWitness | None, witness, refusal: str | None,
               refine: bool, lit: tuple[float, float], shape: tuple[int, int]
               ) -> tuple[Calibration, FlowWitness | None]:
    """The axis as the flow witnesses it (FlowAxis), against the walls' (`cal`: found by
    them, or given and refined by them, or given and kept where the walls are too imprecise
    to refine it; `refusal` where the walls' alone would be refused on camera.center_px).
    The flow's axis is taken where the walls' would be refused or kept a given one, where it
    is the more precise, or where the two disagree beyond their errors (with a warning
    giving both); never where the axis is not to be refined (`refine`: piv.refine_center
    for a given one). Where the flow moves the axis by more than AXIS_ITERATE_PX it is
    witnessed again about the new one (`witness(cal)`, up to AXIS_PASSES passes in all),
    whose tilt is then the one read. The grains' lit shift `lit` (lit_shift_px) is taken
    back from the flow's axis.
    Where too few rings move, the walls' decision stands."""
    if seen is None or seen.axis is None:
        if refusal:
            raise InputError(f"{refusal}, and too few rings move for the flow to witness it; "
                             "set camera.center_px")
        log.info("piv: too few rings move for the flow to witness the axis; the walls' "
                 "decision stands")
        return cal, seen
    base = np.array(cal.center_px)
    flow: FlowAxis = seen.axis
    for _ in range(AXIS_PASSES - 1):
        if not (refine and math.hypot(*flow.offset) > AXIS_ITERATE_PX):
            break
        # a ring's response to an offset is its grains' (beads in layers answer unevenly
        # from ring to ring), and second-order terms reach the 2 phi harmonic (a tilt):
        # read again about the axis found, where the offset left is small
        trial = dataclasses.replace(cal, center_px=tuple(map(float, base + flow.offset)))
        check_axis(shape, trial.center_px)
        again = witness(trial)
        if again is None or again.axis is None:
            break
        log.info("piv: the flow moves the axis by (%+.2f, %+.2f) px; witnessed again about "
                 "it", *flow.offset)
        seen, base, flow = again, np.array(trial.center_px), again.axis
    # the grains' look, lit from one side, turns with them: the flow's axis is the surface's
    # moved by their lit shift, which lies between none and what lit_shift_px reads (the
    # camera scenes' beads 0.55-0.78 of it; granflow's beads and the photographs none of its
    # 0.06-0.26 px): half of it is taken back, known to the other half
    shift = np.array(lit if all(map(math.isfinite, lit)) else (0.0, 0.0))
    found = base + flow.offset - 0.5 * shift
    cov = flow.cov + (0.5 * float(np.hypot(*shift))) ** 2 * np.eye(2)
    found_err = np.sqrt(np.diag(cov))
    cal = dataclasses.replace(cal, center_px_flow=tuple(map(float, found)),
                              center_px_flow_err=tuple(map(float, found_err)))
    if not refine:
        return cal, seen
    now = np.array(cal.center_px)
    kept_given = cal.center_px_from == "given"  # the walls too imprecise to refine it
    d = found - now
    # the walls' error is per coordinate and independent of the flow's; a given axis kept
    # has none, and is compared with the flow's alone
    walls_var = 0.0 if kept_given else cal.center_px_err**2
    apart = float(math.sqrt(d @ np.linalg.solve(cov + walls_var * np.eye(2), d)))
    sigma = float(np.max(found_err))
    precise = sigma * cal.mm_per_px <= AXIS_ERR_MAX_MM
    if kept_given:
        if not precise:
            log.info("piv: the flow puts the axis only to +- %.2f px: the given axis is used "
                     "as it is", sigma)
            return cal, seen
    elif not (refusal is not None or sigma < cal.center_px_err or apart > AXIS_DISAGREE_Z):
        log.info("piv: the flow puts the axis at (%.2f, %.2f) +- (%.2f, %.2f) px, within the "
                 "walls' errors; the walls' is used", *found, *found_err)
        return cal, seen
    elif not precise:
        raise InputError(f"{refusal or 'the walls and the flow disagree on the axis'}; the "
                         f"flow puts it at ({found[0]:.2f}, {found[1]:.2f}) px only to +- "
                         f"{sigma:.2f} px ({sigma * cal.mm_per_px:.2f} mm, more than "
                         f"{AXIS_ERR_MAX_MM:g}); set camera.center_px")
    what = "given" if kept_given else f"walls' +- {cal.center_px_err:.2f} px"
    if apart > AXIS_DISAGREE_Z:
        log.warning("piv: the %s axis (%.2f, %.2f) and the flow's (%.2f, %.2f) +- (%.2f, "
                    "%.2f) px are %.1f of their errors apart; the flow's is used: the axis "
                    "the grains turn about", what, *now, *found, *found_err, apart)
    else:
        log.info("piv: axis (%.2f, %.2f) +- (%.2f, %.2f) px from the flow (the %s axis "
                 "(%.2f, %.2f)%s)", *found, *found_err, what, *now,
                 "" if refusal is None else ", which alone would be refused")
    return dataclasses.replace(cal, center_px=tuple(map(float, found)),
                               center_px_from="flow"), seen


def _stretch_vector(stretch) -> np.ndarray:
    """A stretch's tilt as the flow's components eps (cos 2 phi0, sin 2 phi0), phi0 its major
    axis counter-clockwise as displayed (0 without one)."""
    if stretch is None:
        return np.zeros(2)
    m = np.asarray(stretch, float)
    values, vectors = np.linalg.eigh(0.5 * (m + m.T))
    major = vectors[:, np.argmax(values)]  # image x towards y: clockwise as displayed
    phi = -math.atan2(major[1], major[0])
    return (1 - stretch_ratio(m)) * np.array([math.cos(2 * phi), math.sin(2 * phi)])


def _flow_witnessed(cal: Calibration, cfg: Config, source, info: FrameInfo,
                    refusal: str | None = None, lit: tuple[float, float] = (0.0, 0.0)
                    ) -> Calibration:
    """The calibration as the flow witnesses it (granflow.piv.tilt): the axis (_flow_axis),
    then the tilt. Read in the frames as the walls left them, the flow's 2 phi harmonic is
    what is left of a tilt. Within FLOW_TILT_Z of its errors the walls' decision stands (a
    tilt both saw, or none); beyond, the recording is rectified by the walls' map and the
    flow's together where that is a tilt beyond FLOW_TILT_Z, and not at all where it is not
    (the walls' ellipse, not in the flow, was their appearance)."""
    hidden = read_mask(cfg.piv.mask, info.shape)

    def witness(at: Calibration) -> FlowWitness | None:
        return flow_witness(source, at, cfg, first_ring_radius(cfg.cell), hidden)

    refine = cal.method == "auto" or cfg.piv.refine_center
    cal, seen = _flow_axis(cal, witness(cal), witness, refusal, refine, lit, info.shape)
    flow = None if seen is None else seen.tilt
    if flow is None:
        log.info("piv: too few rings move for the flow to witness a tilt; the walls' "
                 "decision stands")
        return cal
    walls = _stretch_vector(cal.stretch)
    total = walls + flow.vector
    eps = float(np.hypot(*total))
    phase = math.degrees(0.5 * math.atan2(total[1], total[0])) % 180.0
    z_total = float(math.sqrt(total @ np.linalg.solve(flow.cov, total)))
    cal = dataclasses.replace(cal, flow_eps=eps, flow_eps_err=flow.err, flow_phase_deg=phase)
    writer = cal.stretch is not None and abs(np.linalg.norm(cal.stretch, 2) - 1) > 1e-9
    if flow.significance <= FLOW_TILT_Z or writer:
        # frames stretched by their writer carry the scale along their minor axis: the
        # walls' map stays (a view and a writer's stretch look alike to the flow)
        log.info("piv: the flow sees the view %s (ellipticity %.4f +- %.4f at %.0f degrees)",
                 "round" if cal.stretch is None else "as rectified", eps, flow.err, phase)
        return cal
    if z_total <= FLOW_TILT_Z:
        log.warning("piv: the walls look elliptic (minor / major axis %.4f) but the flow turns "
                    "as in a round view (ellipticity %.4f +- %.4f): not a tilt, not rectified",
                    stretch_ratio(np.asarray(cal.stretch)), eps, flow.err)
        return dataclasses.replace(cal, stretch=None)
    tilt = math.degrees(math.acos(1 - eps))
    if tilt > MAX_TILT_DEG:
        raise InputError(f"the flow turns as in a view of axis ratio {1 - eps:.3f}: a camera "
                         f"tilted by {tilt:.1f} degrees, more than the {MAX_TILT_DEG:g} an "
                         "affine rectification is good for; record square-on, or rectify the "
                         "frames first")
    log.warning("piv: the flow turns as in an elliptic view (minor / major axis %.4f +- %.4f, "
                "major axis at %.0f degrees, %.1f of its errors): a camera tilted by %.1f "
                "degrees; the frames are rectified", 1 - eps, flow.err, phase, z_total, tilt)
    return dataclasses.replace(cal, stretch=tuple(map(tuple, stretch_matrix(1 - eps,
                                                                            -phase))))
