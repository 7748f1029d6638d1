"""Finding the cell's axis and scale in a recording, from its walls.

The mean of the first frames washes the moving beads into a smooth annulus while the walls
stay sharp circles. OpenCV's Hough transform finds a first circle near the expected outer
radius; then, along 720 rays from that centre, the radial edge within +-12 % of each wall's
expected radius that is coherent over 5 degrees of rays (grains at rest beside a wall are
sharp in the mean frame too, but not along the circle) is located to sub-pixel precision on
the ray, and a circle is fitted to those edge points with outliers trimmed. Rays that leave
the frame are dropped, so a wall cut by the frame's edge is fitted over its visible arc.
Both walls share the centre; their fits are averaged with weights (points kept /
residual^2); its error includes how far apart the walls' edges put it.

The walls' radii in pixels against the cell's radii in mm measure the scale. A wall is a
band (a rim, a face, a glued layer) with two edges, and the strongest edge need not be the
one the grains touch; so each wall's radius is read from the mean frame averaged around the
axis: where, coming from the annulus, the level crosses half way to the first extreme beyond
it (a dark gap or face before a bright rim). That crossing lies inside the annulus by an
offset that depends on how the walls look; the sum of the two walls' radii cancels the part
common to both, and what remains, the difference between the walls, is estimated from how
differently their transitions look (AxisFit.walls_unlike). A wall alone takes 0.1 d off,
known to 0.1 d. A wall whose crossing is not found keeps its strongest edge, with an error
of half a bead.

Where the expected radii find no walls, the search is repeated over scales up to 4x either
way, and only a pair of walls whose ratio is the cell's is taken for the cell; each attempt
starts from the Hough circle and, failing that, from the frame's centre. Where the mean frame
shows no wall at all, the same search runs on the first frames' texture (texture_image): the
walls where the grains' texture ends. Walls that
are ellipses (a tilted camera, frames stretched by their writer) are measured as such, and
called so only where both walls are the same ellipse beyond their errors.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from granflow.errors import InputError

log = logging.getLogger(__name__)
SQRT2 = math.sqrt(2)


# the least error of the axis (px, AxisFit.surface_axis): the edges the light does not move
# (bright faces, rims, thin lines) put it 0.07-0.16 px off on the camera scenes
AXIS_SYSTEMATIC_PX = 0.15
# where the grains' half-level crossing sits from a wall, and how well it is known, in bead
# diameters (from touching the wall to twice the offset: how a wall looks moves it); a
# strongest edge that is not the grains' is known to half a bead
GRAIN_EDGE_OFFSET_D = 0.1
GRAIN_EDGE_SYSTEMATIC_D = 0.1
# the least difference between the grains' offsets at two walls whose transitions look
# alike (in d: a convex and a concave wall pack their grains slightly differently)
WALLS_ALIKE_D = 0.03
STRONGEST_EDGE_SYSTEMATIC_D = 0.5
# a wall's ellipticity is measured on interleaved subsets of its points for its error; the
# ellipticity (1 - minor/major) a round wall's appearance may put in one of its edges
SUBSETS = 4
ELLIPSE_FLOOR = 3e-4
ELLIPSE_AGREE = 0.5
# a wall's edge is sought in the radial gradient averaged over this arc either way of a ray
EDGE_ARC_DEG = 5.0
# beads lit from one side look shifted towards the light, and every edge the grains and
# glued beads make with them: the walls put the axis that far off the surface's. The shift
# in bead diameters per unit skewness of the frames' gradients (lit_shift_px), measured on
# the camera scenes (tests/camerascenes) lit from 150 and 330 degrees and from above: 0.66
# (0.54, 0.28 px per 0.18, 0.125 of skewness at 4.5 px per bead), over LIT_FRAMES frames;
# on 12 more (seeds 3, 4 lit from 60, 150, 240, 330 degrees at 60 elevation, 150 at 40, from
# above) the least-squares factor is 0.663, 0.16 px rms left; granflow's scenes, evenly
# lit (their truth 0), read 0.06 px (docs/piv.md)
LIT_SHIFT_D = 0.66
# how well the shift is known where an edge is taken back by it (AxisFit.surface_axis): the
# 0.16 px rms left by the fit above over shifts of 0.3-0.7 px
LIT_SHIFT_REL = 0.3
LIT_FRAMES = 4
LIT_BLUR_D = 0.15
# the grains' texture along circles (texture_edge_px): each frame less its blur along the
# circle at TEXTURE_BLUR_D of a bead, squared, over LIT_FRAMES frames, smoothed across radii
# at TEXTURE_SMOOTH_D. It ends where the grains end whether they move or rest; a round wall,
# its top seen in perspective, a bright face have none. Where it ends at the outer wall,
# measured at the truth's axis: beads of the camera scenes (26 looks) -0.23 to +0.05 d from
# R_o, granflow's scenes -0.20 to +0.15 d (round), photographs as grains +1.8 to +2.0 d (the
# glued beads, d_wall, as textured as they): R_o is known from it to TEXTURE_EDGE_D inside
# and d_wall outside, and taken at it where the walls' crossings lie beyond it
# (witnessed_scale)
TEXTURE_BLUR_D = 0.5
TEXTURE_SMOOTH_D = 0.25
TEXTURE_EDGE_D = 0.3
# a camera is set over the axis by eye: up to this far off it (mm; the camera scenes aim
# 5-11 mm off), so the walls' tops seen in perspective have their circles' centres up to
# h/D of it off the surface's (perspective_px)
CAMERA_OFFSET_MM = 8.0
# walls found where the texture ends (texture_image, where the mean frame shows none): the
# axis they give is known to a bead. Their centres missed the truth by 0.77 d (metal walls,
# seed 2), 0.45 d (grass on a metal top), 0.005 d (brick) on the camera scenes: a texture's
# end moves with a wall's highlights and shadows, which are not round about the axis
TEXTURE_AXIS_D = 1.0
# beside a wall, an extreme of the level counts as the wall band's if it departs from the
# annulus's level by this share of the largest departure there and the level turns back
FIRST_EXTREME = 0.3


@dataclass
class Edge:
    """One edge of a wall as a circle: its centre (px), the centre's standard error from
    the points' scatter, and for a strongest edge whether its bright side is the annulus's
    (None for the grains' crossing: lit beads against the wall, whichever is brighter)."""
    kind: str  # "inner" / "outer", "strongest" / "grains'"
    center_px: tuple[float, float]
    err_px: float
    lit_side: bool | None


@dataclass
class AxisFit:
    center_px: tuple[float, float]
    r_inner_px: float
    r_outer_px: float
    residual_px: float  # rms distance of the kept edge points from their circle
    r_inner_err_px: float = math.nan  # standard errors of the radii
    r_outer_err_px: float = math.nan
    grain_edges: tuple[bool, bool] = (False, False)  # each radius is the grains' crossing
    axis_ratio: float = math.nan  # the walls as ellipses: minor / major axis
    major_angle_deg: float = math.nan  # direction of the major axis, image x towards y
    tilt: bool = False  # every edge of the walls is the same ellipse, beyond its errors
    edge_profiles: tuple = ()  # each wall's transition (see _edge_profile)
    edges: tuple = ()  # each edge's circle as Edge
    axis_floor_px: float = AXIS_SYSTEMATIC_PX  # the least error of the axis they give

    def surface_axis(self, lit: tuple[float, float]) -> tuple[tuple[float, float], float]:
        """The axis of the grains' surface and its standard error (px, either coordinate),
        from the walls' edges and the grains' look's shift `lit` (lit_shift_px).

        A strongest edge whose bright side is the annulus's is made by lit beads (the
        glued beads' tops against a darker wall: their lit sides are what is bright there),
        so the light moves it with the grains' look: it is taken back by `lit`, known to
        LIT_SHIFT_REL of it. One whose bright side is the wall's (a face, a top, a rim) is
        where the paint is, whatever the light. A wall's grains' edge, lit beads against
        either, is taken as the light moved it or not, whichever agrees with its strongest
        edge: their distance is the wall's systematic error (a wall whose edges disagree, a
        textured top, a shadow, counts for less). The walls are averaged with weights from
        their errors, widened by their disagreement beyond them (the Birge ratio), and
        axis_floor_px (AXIS_SYSTEMATIC_PX unless the walls are the texture's) at least."""
        shift = np.array(lit if all(map(math.isfinite, lit)) else (0.0, 0.0))
        lit_err = LIT_SHIFT_REL * float(np.hypot(*shift))
        centres, errors, edges = [], [], []
        for wall in ("inner", "outer"):
            strongest = [e for e in self.edges if e.kind == f"{wall} strongest"]
            grains = [e for e in self.edges if e.kind == f"{wall} grains'"]
            if not strongest:  # no wall there (a crossing is sought only beside a wall)
                continue
            edge = strongest[0]
            centre = np.array(edge.center_px) - (shift if edge.lit_side else 0.0)
            err = math.hypot(edge.err_px, lit_err if edge.lit_side else 0.0)
            edges.append(centre)
            if grains:
                raw = np.array(grains[0].center_px)
                near = min((raw, raw - shift), key=lambda c: np.hypot(*(c - centre)))
                edges.append(near)
                err = math.hypot(err, grains[0].err_px, np.hypot(*(near - centre)) / SQRT2)
            centres.append(centre)
            errors.append(err)
        c, w = np.array(centres), 1 / np.square(errors)
        mean = (w[:, None] * c).sum(axis=0) / w.sum()
        err = 1 / math.sqrt(w.sum())
        if len(centres) > 1:
            birge = np.sum(w[:, None] * np.square(c - mean)) / (2 * (len(centres) - 1))
            err *= math.sqrt(max(1.0, float(birge)))
        # every edge taken as it is: how far apart they put the axis (shadows and a camera's
        # perspective move both edges of a wall, which agree then, but not the other wall's)
        apart = math.sqrt(np.mean(np.square(np.array(edges) - mean)))
        err = max(err, apart)
        return (float(mean[0]), float(mean[1])), max(float(err), self.axis_floor_px)

    def walls_unlike(self, d_px: float) -> float:
        """How differently the two walls' transitions look, in bead diameters: the area
        between their normalised levels from a quarter bead beyond the crossings (the wall
        bands' own widths left out) to a bead into the annulus; two alike steps a distance
        apart differ by that distance. inf where a wall's is missing."""
        if len(self.edge_profiles) != 2 or any(x.size < 2 for x, _ in self.edge_profiles):
            return math.inf
        grid = np.linspace(-0.25 * d_px, d_px, 81)
        (x_in, p_in), (x_out, p_out) = self.edge_profiles
        diff = np.abs(np.interp(grid, x_in, p_in) - np.interp(grid, x_out, p_out))
        return float(np.trapezoid(diff, grid) / d_px)

    def scale(self, r_inner: float, r_outer: float, d_bulk: float) -> tuple[float, float]:
        """mm per px and its standard error, from the walls found and the cell's radii.

        Where both walls show the grains' edge, the scale is (R_i + R_o) / (r_i + r_o): the
        grains' edge lies inside the annulus by some offset at each wall, which the sum of
        the radii cancels where it is the same at both (it is how walls look, the same
        cell's inner and outer wall alike), and the difference of the radii measures
        (logged). What it does not cancel is the offset's difference between the walls,
        taken from their appearance: the walls' transitions compared (walls_unlike), or
        twice the common offset's departure from GRAIN_EDGE_OFFSET_D, at least
        WALLS_ALIKE_D. One wall alone takes GRAIN_EDGE_OFFSET_D off and has
        GRAIN_EDGE_SYSTEMATIC_D of systematic error."""
        found = [(r_mm, r_px, err_px, grains, side) for r_mm, r_px, err_px, grains, side in (
            (r_inner, self.r_inner_px, self.r_inner_err_px, self.grain_edges[0], 1),
            (r_outer, self.r_outer_px, self.r_outer_err_px, self.grain_edges[1], -1))
            if math.isfinite(r_px)]
        if len(found) == 2 and all(grains for *_, grains, _ in found):
            (_, r_in, e_in, *_), (_, r_out, e_out, *_) = found
            value = (r_inner + r_outer) / (r_in + r_out)
            offset = ((r_outer - r_inner) - value * (r_out - r_in)) / 2
            unlike = self.walls_unlike(d_bulk / value)
            log.debug("walls: the grains' edge %.2f d inside the annulus (both walls); the "
                      "walls' transitions differ by %.3f d", offset / d_bulk, unlike)
            # grains end inside the walls, about GRAIN_EDGE_OFFSET_D: crossings that put
            # them elsewhere (outside: a wall's top seen in perspective, a bright face) are
            # not the grains' edge at one wall at least, by about twice that departure
            strange = 2 * abs(offset / d_bulk - GRAIN_EDGE_OFFSET_D)
            asymmetry = max(WALLS_ALIKE_D, unlike, strange) * d_bulk
            rel = math.hypot(math.hypot(e_in, e_out) / (r_in + r_out),
                             asymmetry / (r_inner + r_outer))
            return float(value), float(value * rel)
        values, errors = [], []
        for r_mm, r_px, err_px, grains, side in found:
            if grains:
                r_mm += side * GRAIN_EDGE_OFFSET_D * d_bulk
            systematic = (GRAIN_EDGE_SYSTEMATIC_D if grains
                          else STRONGEST_EDGE_SYSTEMATIC_D) * d_bulk / r_mm
            values.append(r_mm / r_px)
            errors.append(r_mm / r_px * math.hypot(err_px / r_px, systematic))
        w = 1 / np.square(errors)
        value = float(np.sum(w * np.array(values)) / w.sum())
        err = float(1 / math.sqrt(w.sum()))
        if len(values) == 2:  # walls that disagree widen the error to their spread
            err = max(err, abs(values[0] - values[1]) / 2)
        return value, err


def mean_frame(frames: Iterable[np.ndarray], n: int, kept: list | None = None) -> np.ndarray:
    """The mean of the first `n` frames; `kept`, if given, receives copies of the first
    LIT_FRAMES of them (for lit_shift_px)."""
    total, k = None, 0
    for frame in frames:
        if total is None:
            total = np.zeros(frame.shape, _sum_dtype(frame.dtype, n))
        np.add(total, frame, out=total)  # in place: a new 2830^2 sum per frame cost 30 ms
        if kept is not None and k < LIT_FRAMES:
            kept.append(np.array(frame, np.float32))
        k += 1
        if k >= n:
            break
    if total is None:
        raise InputError("the recording has no frames")
    return (total / k).astype(np.float32)


def lit_shift_px(frames: list[np.ndarray], centre: tuple[float, float], r_inner_px: float,
                 r_outer_px: float, d_px: float) -> tuple[float, float]:
    """How far (px, as x and y) the grains' look is shifted against the light: a bead lit
    from one side has a long gentle slope of brightness towards its shadowed side and a
    steep one at its lit edge, so the frames' gradients, smoothed to LIT_BLUR_D of a bead,
    are skewed along the light's direction; their skewness (third central moment over
    the second's 1.5th power, per image axis), over the middle of the annulus, times
    LIT_SHIFT_D bead diameters. Zero for an even light or flat drawn beads; NaN where the
    annulus is not in view."""
    import cv2

    if not frames or not all(map(math.isfinite, (r_inner_px, r_outer_px, d_px))):
        return math.nan, math.nan
    ny, nx = frames[0].shape
    yy, xx = np.ogrid[:ny, :nx]
    r = np.hypot(xx - centre[0], yy - centre[1])
    gap = r_outer_px - r_inner_px
    inside = (r > r_inner_px + 0.2 * gap) & (r < r_outer_px - 0.2 * gap)
    inside[:2], inside[-2:], inside[:, :2], inside[:, -2:] = False, False, False, False
    if inside.sum() < 1000:
        return math.nan, math.nan
    skew = []
    for dx, dy in ((1, 0), (0, 1)):
        g = np.concatenate([cv2.Sobel(cv2.GaussianBlur(f, (0, 0), LIT_BLUR_D * d_px),
                                      cv2.CV_32F, dx, dy)[inside] for f in frames])
        g = g.astype(np.float64) - g.mean()
        m2 = float(np.mean(g * g))
        skew.append(float(np.mean(g**3)) / m2**1.5 if m2 > 0 else 0.0)
    return (-LIT_SHIFT_D * d_px * skew[0], -LIT_SHIFT_D * d_px * skew[1])


def texture_edge_px(frames: list[np.ndarray], centre: tuple[float, float], r_wall_px: float,
                    gap_px: float, d_px: float, inward: bool) -> float:
    """Where the grains' texture ends at one wall (px from `centre`; `inward`: the inner
    wall, the grains beyond it). The texture is read along circles: each frame on a polar
    grid, less its blur along the circle at TEXTURE_BLUR_D of a bead, squared, averaged
    over the circle and the frames, smoothed across radii at TEXTURE_SMOOTH_D. A round
    wall (a face, a rim, a top seen in perspective, bright or dark) is the same all
    along its circle and has none, grains moving or at rest have it. Coming from the
    annulus (from a third of the gap in from `r_wall_px`, the wall's crossing: a crossing
    on a wall's top seen in perspective lies beads beyond the grains' end, further than a
    tenth of the gap for a close camera), the edge is the first radius where it falls half
    way from its level a tenth to a third of the gap in to its least level beyond three
    beads past `r_wall_px`. NaN where that is not in view or not found."""
    import cv2
    from scipy.ndimage import gaussian_filter1d

    if not frames or not all(map(math.isfinite, (r_wall_px, gap_px, d_px))):
        return math.nan
    side = 1 if inward else -1  # from the wall towards the annulus
    radii = np.arange(r_wall_px - side * max(0.15 * r_wall_px, 6 * d_px),
                      r_wall_px + side * 0.3 * gap_px, side * 0.25)
    # the circle sampled at a quarter bead (at the wall's radius)
    n_rays = int(2 * math.pi * r_wall_px / (0.25 * d_px))
    theta = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    mx, my = _ray_maps(centre[0], centre[1], radii, theta)
    total = np.zeros(radii.size)
    seen = np.zeros(radii.size)
    for frame in frames:
        polar = cv2.remap(np.asarray(frame, np.float32), mx, my, cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=np.nan)
        ok = np.isfinite(polar)
        filled = np.where(ok, polar, np.nanmean(polar, axis=0, keepdims=True))
        rough = np.square(filled - gaussian_filter1d(filled, TEXTURE_BLUR_D / 0.25, axis=0,
                                                     mode="wrap"))
        total += np.where(ok, rough, 0).sum(axis=0)
        seen += ok.sum(axis=0)
    level = np.full(radii.size, np.nan)
    np.divide(total, seen, out=level, where=seen >= 0.05 * n_rays * len(frames))
    level = _smooth_finite(level, TEXTURE_SMOOTH_D * d_px / 0.25)
    into = side * (radii - r_wall_px)  # px from the expected wall into the annulus
    beside = (into > 0.1 * gap_px) & (into < 0.3 * gap_px)
    beyond = into < -3 * d_px
    if not (np.isfinite(level[beside]).any() and np.isfinite(level[beyond]).any()):
        return math.nan
    half = 0.5 * (float(np.nanmedian(level[beside])) + float(np.nanmin(level[beyond])))
    start = int(np.flatnonzero(beside)[-1])  # the deepest radius beside the wall
    for k in range(start, 0, -1):  # radii run from beyond the wall into the annulus
        if not math.isfinite(level[k - 1]):
            return math.nan
        if level[k - 1] < half <= level[k]:
            f0, f1 = level[k] - half, level[k - 1] - half
            return float(radii[k] + f0 / (f0 - f1) * (radii[k - 1] - radii[k]))
    return math.nan


def tops_height_ratio(r_walls_px: float, r_texture_px: float, mm_per_px: float,
                      layer_mm: float) -> float:
    """h/D of the walls' tops seen in perspective, where the outer wall's crossing is its
    top: a top h above the surface, seen from D away, appears at r (1 + h/D), beyond where
    the grains' texture ends (texture_edge_px) by more than the wall's glued layer and face
    (`layer_mm`). 0 where the crossing is not that far out or either is unknown."""
    if not (math.isfinite(r_walls_px) and math.isfinite(r_texture_px)):
        return 0.0
    beyond = r_walls_px - r_texture_px - layer_mm / mm_per_px
    return max(beyond / r_texture_px, 0.0)


def perspective_px(r_walls_px: float, r_texture_px: float, mm_per_px: float,
                   layer_mm: float) -> float:
    """How far (px) the walls' axis may lie off the surface's where the outer wall's
    crossing is its top seen in perspective (tops_height_ratio h/D), with its circle's
    centre moved by h/D of the camera's offset from the axis (CAMERA_OFFSET_MM at most)."""
    return (tops_height_ratio(r_walls_px, r_texture_px, mm_per_px, layer_mm)
            * CAMERA_OFFSET_MM / mm_per_px)


def _smooth_finite(values: np.ndarray, sigma: float) -> np.ndarray:
    """A Gaussian smoothing of a 1-D array over its finite samples (NaN stays NaN)."""
    from scipy.ndimage import gaussian_filter1d

    ok = np.isfinite(values)
    num = gaussian_filter1d(np.where(ok, values, 0.0), sigma, mode="nearest")
    den = gaussian_filter1d(ok.astype(float), sigma, mode="nearest")
    out = np.full(values.shape, np.nan)
    np.divide(num, den, out=out, where=ok & (den > 0))
    return out


def witnessed_scale(value: float, err: float, r_outer: float, r_texture_px: float,
                    d_bulk: float, d_wall: float) -> tuple[float, float]:
    """The walls' scale and its error (mm per px) checked by their witness, the outer
    wall's texture edge (texture_edge_px). The texture ends where the grains end, or,
    where the wall is a layer of glued beads as textured as the grains (photographs as
    grains), up to d_wall and the layer's face in perspective beyond: R_o lies from
    TEXTURE_EDGE_D inside that edge to d_wall + TEXTURE_EDGE_D outside it.

    Where the R_o the walls' scale puts lies beyond the texture's end, the crossings are
    on the wall (its top seen in perspective, a bright face: grains are textured wherever
    they are, so none are out there): R_o is taken at the texture's end, known to
    TEXTURE_EDGE_D. Where it lies further inside than the glued layer explains, the
    walls' value stays and its error covers the difference from the texture's edge."""
    if not math.isfinite(r_texture_px):
        return value, err
    r_walls = r_outer / value  # where the walls' scale puts R_o, px
    margin = TEXTURE_EDGE_D * d_bulk / value
    if r_texture_px - margin - d_wall / value <= r_walls <= r_texture_px + margin:
        return value, err
    apart = abs(r_walls - r_texture_px) / r_walls
    if r_walls > r_texture_px:
        moved = r_outer / r_texture_px
        log.info("walls: their scale puts R_o at %.1f px, beyond where the grains' texture "
                 "ends (%.1f px, %.2f %% in): the crossings are on the wall; R_o taken at the "
                 "texture's end", r_walls, r_texture_px, 100 * apart)
        return moved, moved * TEXTURE_EDGE_D * d_bulk / r_outer
    log.info("walls: their scale puts R_o at %.1f px, the grains' texture ends at %.1f px "
             "(%.2f %% apart): the scale's error covers it", r_walls, r_texture_px, 100 * apart)
    return value, max(err, value * apart)


def _sum_dtype(dtype: np.dtype, n: int) -> type:
    """The sum of n frames of `dtype`: an integer type that holds it exactly where there is
    one (uint8 frames in uint16: a third of float64's memory traffic, the same mean to the
    bit, since float64 holds such integer sums exactly too), else float64."""
    for frames, total in ((np.uint8, np.uint16), (np.uint16, np.uint32)):
        if dtype == frames and n * np.iinfo(frames).max <= np.iinfo(total).max:
            return total
    return np.float64


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Algebraic (Kasa) least-squares circle."""
    a = np.column_stack([x, y, np.ones_like(x)])
    b = x * x + y * y
    (c0, c1, c2), *_ = np.linalg.lstsq(a, b, rcond=None)
    cx, cy = c0 / 2, c1 / 2
    return cx, cy, math.sqrt(max(c2 + cx * cx + cy * cy, 0.0))


def _ray_maps(cx: float, cy: float, radii: np.ndarray, theta: np.ndarray, chunk: int = 32):
    """float32 (x, y) of each radius along each ray (theta counter-clockwise as displayed),
    computed in float64 a few rays at a time: at 2830^2 px whole (rays, radii) temporaries
    of 100 MB made the maps cost 10x the remap that reads them."""
    mx = np.empty((theta.size, radii.size), np.float32)
    my = np.empty_like(mx)
    cos, sin = np.cos(theta), np.sin(theta)
    step = np.empty((chunk, radii.size))
    for i in range(0, theta.size, chunk):
        part = step[:cos[i:i + chunk].size]
        np.multiply(radii[None, :], cos[i:i + chunk, None], out=part)
        mx[i:i + chunk] = np.add(cx, part, out=part)
        np.multiply(radii[None, :], sin[i:i + chunk, None], out=part)
        my[i:i + chunk] = np.subtract(cy, part, out=part)
    return mx, my


def _edge_points(img: np.ndarray, cx: float, cy: float, r_expect: float):
    import cv2

    n_rays = 720
    theta = 2 * np.pi * np.arange(n_rays) / n_rays
    radii = np.arange(0.88 * r_expect, 1.12 * r_expect, 0.25)
    mx, my = _ray_maps(cx, cy, radii, theta)
    prof = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=np.nan)
    ok = np.all(np.isfinite(prof), axis=1)
    # the radial gradient averaged over neighbouring rays (EDGE_ARC_DEG either way): a
    # wall's edge keeps its radius and sign along the circle, the edges of grains at rest
    # beside it (sharp in the mean frame) do not
    signed = np.where(ok[:, None], np.gradient(np.nan_to_num(prof), axis=1), 0.0)
    half = int(round(EDGE_ARC_DEG / 360 * n_rays))
    kernel = np.ones(2 * half + 1)
    wrap = np.concatenate([signed[-half:], signed, signed[:half]])
    summed = np.apply_along_axis(np.convolve, 0, wrap, kernel, mode="valid")
    count = np.convolve(np.concatenate([ok[-half:], ok, ok[:half]]).astype(float), kernel,
                        mode="valid")
    coherent = np.abs(summed / np.maximum(count, 1)[:, None])
    own = np.abs(signed)
    reach = 8  # samples (2 px): the ray's own edge is sought this near the coherent one
    xs, ys, sign = [], [], 0.0
    for i in np.flatnonzero(ok):
        j0 = int(np.argmax(coherent[i, 1:-1])) + 1
        sign += summed[i, j0]
        lo, hi = max(1, j0 - reach), min(radii.size - 1, j0 + reach + 1)
        j = lo + int(np.argmax(own[i, lo:hi]))
        g0, g1, g2 = own[i, j - 1:j + 2]
        denom = g0 - 2 * g1 + g2
        frac = 0.5 * (g0 - g2) / denom if denom < 0 else 0.0
        r = radii[j] + 0.25 * frac
        xs.append(cx + r * math.cos(theta[i]))
        ys.append(cy - r * math.sin(theta[i]))
    return np.array(xs), np.array(ys), int(np.sign(sign))


def _robust_circle(x, y):
    keep = np.ones(x.size, bool)
    for _ in range(6):
        if keep.sum() < 30:
            return None
        cx, cy, r = _fit_circle(x[keep], y[keep])
        resid = np.hypot(x - cx, y - cy) - r
        scale = max(1.4826 * np.median(np.abs(resid[keep])), 0.1)
        keep = np.abs(resid) < 3 * scale
    cx, cy, r = _fit_circle(x[keep], y[keep])
    resid = np.hypot(x[keep] - cx, y[keep] - cy) - r
    rms = float(np.sqrt(np.mean(resid**2)))
    # the radius of a circle through n points of scatter rms is known to about rms/sqrt(n)
    # (doubled over a short arc, where centre and radius trade off)
    span = np.ptp(np.unwrap(np.sort(np.arctan2(y[keep] - cy, x[keep] - cx))))
    return cx, cy, r, rms, int(keep.sum()), rms / math.sqrt(keep.sum()) * (
        1.0 if span > 1.5 * math.pi else 2.0)


def _hough_start(mean: np.ndarray, r_outer_px: float) -> tuple[float, float]:
    import cv2

    ny, nx = mean.shape
    # on a copy reduced so that the wall is about 150 px in radius: a start needs no more
    # than a few pixels, and the transform's cost grows with the radius
    shrink = max(1, int(r_outer_px / 150))
    small = cv2.resize(mean, (max(1, nx // shrink), max(1, ny // shrink)),
                       interpolation=cv2.INTER_AREA) if shrink > 1 else mean
    lo, hi = float(np.percentile(small, 1)), float(np.percentile(small, 99))
    img8 = np.clip((small - lo) / max(hi - lo, 1e-9) * 255, 0, 255).astype(np.uint8)
    img8 = cv2.GaussianBlur(img8, (0, 0), 2.0)
    r_small = r_outer_px / shrink
    circles = cv2.HoughCircles(img8, cv2.HOUGH_GRADIENT, dp=2, minDist=max(img8.shape),
                               param1=60, param2=20, minRadius=int(0.9 * r_small),
                               maxRadius=int(1.1 * r_small) + 1)
    if circles is not None:
        return ((float(circles[0, 0, 0]) + 0.5) * shrink - 0.5,
                (float(circles[0, 0, 1]) + 0.5) * shrink - 0.5)
    log.debug("auto axis: no Hough circle near R_o = %.0f px; starting from the frame centre",
              r_outer_px)
    return (nx - 1) / 2, (ny - 1) / 2


def find_axis(mean: np.ndarray, r_inner_px: float, r_outer_px: float,
              start: tuple[float, float], smooth: np.ndarray) -> AxisFit:
    """The axis and both wall radii, in pixels, from the mean frame, the search starting at
    `start` (a given axis, a Hough circle, the frame's centre: _search_walls tries them).
    `smooth`: the mean frame _smoothed (a search over scales needs it once, not per scale)."""
    cx, cy = start
    fits: dict[str, tuple] = {}
    for _ in range(2):  # a second pass from the refined centre
        fits, signs = {}, {}
        for wall, r_expect in (("inner", r_inner_px), ("outer", r_outer_px)):
            if r_expect <= 0:  # no inner cylinder: the outer wall is the only one
                continue
            *points, outward = _edge_points(smooth, cx, cy, r_expect)
            fit = _robust_circle(*points)
            # a wall is a sharp circle: edges scattered over the search band are not one
            if (fit is not None and abs(fit[2] - r_expect) < 0.12 * r_expect
                    and fit[3] < max(2.0, 0.015 * r_expect)):
                fits[wall] = fit
                signs[wall] = outward
        if not fits:
            where = (f"radii ({r_inner_px:.0f} and {r_outer_px:.0f} px)" if r_inner_px > 0
                     else f"radius ({r_outer_px:.0f} px)")
            raise InputError(f"auto found no cell: no circular wall near the expected {where};"
                             " set camera.center_px, or check camera.mm_per_px and the cell "
                             "radii")
        kept = list(fits.values())
        weights = np.array([f[4] / max(f[3], 0.05) ** 2 for f in kept])
        cx = float(np.average([f[0] for f in kept], weights=weights))
        cy = float(np.average([f[1] for f in kept], weights=weights))
    nan = (math.nan,) * 6
    inner, outer = fits.get("inner", nan), fits.get("outer", nan)
    (r_in, in_ok, in_pts, in_profile), (r_out, out_ok, out_pts, out_profile) = _grain_edges(
        smooth, (cx, cy), inner[2], outer[2], r_inner_px, r_outer_px)
    ratio, angle, tilt = _ellipse([in_pts, out_pts])
    return AxisFit((cx, cy), r_in, r_out, float(np.mean([f[3] for f in fits.values()])),
                   inner[5], outer[5], (in_ok, out_ok), ratio, angle, tilt,
                   (in_profile, out_profile),
                   _edges(fits, signs, ((r_in, in_pts), (r_out, out_pts))))


def _edges(fits: dict, signs: dict, crossings) -> tuple[Edge, ...]:
    """The walls' edges as circles (Edge): the strongest edges told by which side is
    bright (the sign of their coherent radial gradient), the grains' crossings."""
    edges = []
    for wall, side in (("inner", 1), ("outer", -1)):  # side: from the wall to the annulus
        if wall in fits:
            x, y, _, rms, n, _ = fits[wall]
            edges.append(Edge(f"{wall} strongest", (float(x), float(y)), _centre_err(rms, n),
                              signs[wall] == side))
    for (r, pts), wall in zip(crossings, ("inner", "outer"), strict=True):
        if pts.shape[0] < 30 or not math.isfinite(r):
            continue
        fit = _robust_circle(pts[:, 0], pts[:, 1])
        if fit is None:
            continue
        x, y, _, rms, n, _ = fit
        edges.append(Edge(f"{wall} grains'", (float(x), float(y)), _centre_err(rms, n), None))
    return tuple(edges)


def _centre_err(rms: float, n: int) -> float:
    """A circle's centre from n points of scatter rms (0.05 px at least): rms sqrt(2 / n)
    in each coordinate."""
    return max(rms, 0.05) * math.sqrt(2 / n)


def _smoothed(mean: np.ndarray) -> np.ndarray:
    import cv2

    return cv2.GaussianBlur(mean, (0, 0), 1.0)


def _ellipticity(pts: np.ndarray) -> tuple[np.ndarray, float] | None:
    """A wall's ellipticity as a vector, (1 - minor/major) at twice the major axis's angle
    (image x towards y), from Fitzgibbon's direct fit of its points, and that vector's
    standard error (either component) from the scatter of the fits to SUBSETS interleaved
    subsets of the points, each all round; None for a wall not seen all round (an ellipse
    from an arc trades its axes against its centre)."""
    import cv2

    if pts.shape[0] < 30 * SUBSETS:
        return None
    centre = pts.mean(axis=0)
    order = np.argsort(np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0]))
    pts = pts[order].astype(np.float32)
    angles = np.arctan2(pts[:, 1] - centre[1], pts[:, 0] - centre[0])
    if np.max(np.diff(np.append(angles, angles[0] + 2 * np.pi))) > 0.1 * np.pi:
        return None

    def vector(p: np.ndarray) -> np.ndarray | None:
        _, (w, h), angle = cv2.fitEllipseDirect(p)
        if not (w > 0 and h > 0):
            return None
        # OpenCV's angle is that of the first axis (width); point it along the major one
        major = math.radians(angle if w >= h else angle + 90.0)
        e = 1 - min(w, h) / max(w, h)
        return e * np.array([math.cos(2 * major), math.sin(2 * major)])

    whole = vector(pts)
    parts = [vector(np.ascontiguousarray(pts[k::SUBSETS])) for k in range(SUBSETS)]
    if whole is None or any(v is None for v in parts):
        return None
    spread = float(np.sqrt(np.mean(np.var(np.array(parts), axis=0, ddof=1))))
    return whole, spread / math.sqrt(SUBSETS)


def _ellipse(edges: list[np.ndarray]) -> tuple[float, float, bool]:
    """(minor / major axis, direction of the major axis in degrees, a tilt) from the two
    walls' grain-edge points: their ellipticity vectors averaged by precision. A tilted
    camera, or frames stretched by their writer, makes both walls the same ellipse; a
    wall's appearance (shadows cast by the walls, vignetting, a rim) bends one wall's edge
    and not the other's the same way. So a tilt is found only where both walls are seen
    all round, each agrees with their mean within 3 of its errors (its subset error and
    ELLIPSE_FLOOR, the ellipticity a round wall's appearance puts in its edge) or within
    ELLIPSE_AGREE of the mean's size (the perspective of a wide view), and the mean stands
    beyond 3 of its own error, which includes the walls' spread about it. (A wall's
    strongest edge is no witness: which side of a band it takes can change round it.)"""
    found = [m for m in map(_ellipticity, edges) if m is not None]
    if not found:
        return math.nan, math.nan, False
    vectors = np.array([v for v, _ in found])
    errors = np.hypot([e for _, e in found], ELLIPSE_FLOOR)
    w = 1 / errors**2
    mean = (w[:, None] * vectors).sum(axis=0) / w.sum()
    size = float(np.hypot(*mean))
    ratio = 1 - size
    angle = math.degrees(0.5 * math.atan2(mean[1], mean[0])) % 180
    if len(found) < 2:
        return ratio, angle, False
    off = np.hypot(*(vectors - mean).T)
    agree = bool(np.all(off < np.maximum(3 * errors, ELLIPSE_AGREE * size)))
    spread = float(np.sqrt(np.mean(off**2) / (len(found) - 1)))
    return ratio, angle, agree and size > 3 * math.hypot(1 / math.sqrt(w.sum()), spread)


def _crossing(level: np.ndarray, radii: np.ndarray, r_fit: float, ref: float,
              inward: bool, first: bool = False) -> float:
    """Where `level` (over `radii`), coming from the annulus (level `ref`), crosses half
    way to the wall band: the level farthest from ref within 5 % of `r_fit`, or with
    `first` the first extreme met coming from the annulus (a dark gap or wall face before a
    bright rim: the rim's edge is not where the grains end); NaN if not."""
    near = np.flatnonzero(np.abs(radii - r_fit) < 0.05 * r_fit)
    if not np.isfinite(level[near]).any() or not math.isfinite(ref):
        return math.nan
    dev = level - ref
    k_wall = near[np.nanargmax(np.abs(dev[near]))]
    if first:
        least, best = FIRST_EXTREME * abs(dev[k_wall]), None
        for k in (near[::-1] if inward else near):  # from the annulus towards the wall
            if not math.isfinite(dev[k]):
                continue
            if best is None:
                best = k if abs(dev[k]) >= least else None
            elif dev[k] * np.sign(dev[best]) > abs(dev[best]):
                best = k
            elif (dev[best] - dev[k]) * np.sign(dev[best]) > least:
                k_wall = best  # the level turns back from this extreme
                break
    half = 0.5 * (ref + level[k_wall])
    above = (level - half) * np.sign(ref - half) > 0  # on the annulus's side of half
    # walk from the wall band towards the annulus to the first sample past half way
    path = range(k_wall, radii.size) if inward else range(k_wall, -1, -1)
    k_cross = next((k for k in path if np.isfinite(level[k]) and above[k]), None)
    if k_cross is None or k_cross == k_wall:
        return math.nan
    k_prev = k_cross - 1 if inward else k_cross + 1
    f0, f1 = level[k_prev] - half, level[k_cross] - half
    if not (math.isfinite(f0) and math.isfinite(f1)):
        return math.nan
    frac = f0 / (f0 - f1) if f0 != f1 else 0.5
    return float(radii[k_prev] + frac * (radii[k_cross] - radii[k_prev]))


def _grain_edges(img: np.ndarray, centre: tuple[float, float], r_in: float, r_out: float,
                 expect_in: float, expect_out: float):
    """Each wall where the grains meet it: the half-level crossing between the annulus and
    the wall band, approached from the annulus. Returns per wall (radius, found, points):
    the radius on the mean frame averaged around the axis (over what is in view; the
    fitted edge `r_in`/`r_out` stays where no crossing is found, NaN where no wall was),
    and the crossings of 2-degree sectors as (x, y) points, each sector against its own
    annulus level (illumination varies across a frame), for the walls' shape."""
    import cv2

    cx, cy = centre
    a_out = r_out if math.isfinite(r_out) else expect_out
    # without an inner cylinder the annulus's level is read as far from the outer wall as in
    # a cell whose inner wall is at half its radius (a tenth to a third of that gap)
    a_in = r_in if math.isfinite(r_in) else expect_in if expect_in > 0 else 0.5 * a_out
    radii = np.arange(0.85 * a_in, 1.15 * a_out, 0.1)
    n_rays, n_sectors = 1440, 180
    theta = np.linspace(0, 2 * np.pi, n_rays, endpoint=False)
    mx, my = _ray_maps(cx, cy, radii, theta)
    samples = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                        borderValue=np.nan)

    def mean_over(block: np.ndarray, need: int) -> np.ndarray:
        seen = np.isfinite(block).sum(axis=0)
        level = np.full(radii.size, np.nan)
        np.divide(np.nansum(block, axis=0), seen, out=level, where=seen >= need)
        return level

    gap = a_out - a_in
    level = mean_over(samples, 36)
    sectors = [mean_over(block, block.shape[0])
               for block in samples.reshape(n_sectors, n_rays // n_sectors, radii.size)]
    angles = (np.arange(n_sectors) + 0.5) * 2 * np.pi / n_sectors - np.pi / n_rays
    out = []
    for r_fit, inward in ((r_in, True), (r_out, False)):
        if not math.isfinite(r_fit):
            out.append((math.nan, False, np.empty((0, 2)), (np.empty(0), np.empty(0))))
            continue
        # the annulus's level beside this wall (a tenth to a third of the gap from it)
        offset = radii - a_in if inward else a_out - radii
        beside = (offset > 0.1 * gap) & (offset < 0.3 * gap)
        ref = float(np.nanmedian(level[beside])) if np.isfinite(level[beside]).any() \
            else math.nan
        r = _crossing(level, radii, r_fit, ref, inward, first=True)
        pts = []
        for phi, sector in zip(angles, sectors, strict=True):
            if not np.isfinite(sector[beside]).all():
                continue
            rs = _crossing(sector, radii, r_fit, float(np.median(sector[beside])), inward)
            if math.isfinite(rs):
                pts.append((cx + rs * math.cos(phi), cy - rs * math.sin(phi)))
        out.append((r if math.isfinite(r) else r_fit, math.isfinite(r),
                    np.array(pts).reshape(-1, 2), _edge_profile(level, radii, r, ref, inward)))
    return out[0], out[1]


def _edge_profile(level: np.ndarray, radii: np.ndarray, r_cross: float, ref: float,
                  inward: bool) -> tuple[np.ndarray, np.ndarray]:
    """A wall's transition as (px from its crossing into the annulus, level from 0 in the
    annulus to 1 in the wall band); empty where no crossing was found."""
    if not (math.isfinite(r_cross) and math.isfinite(ref)):
        return np.empty(0), np.empty(0)
    near = np.abs(radii - r_cross) < 0.05 * r_cross
    band = level[near][np.nanargmax(np.abs(level[near] - ref))]
    x = radii - r_cross if inward else r_cross - radii
    order = np.argsort(x)
    return x[order], ((level - ref) / (band - ref))[order]


def stretch_matrix(axis_ratio: float, major_angle_deg: float) -> np.ndarray:
    """The 2 x 2 map from the cell's plane (px along the major axis) to the image: a
    circle becomes the walls' ellipse. Affine: exact for frames stretched by their writer,
    and for a tilted camera to the extent that its view is not wide-angle."""
    phi = math.radians(major_angle_deg)
    rot = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])
    return rot @ np.diag([1.0, axis_ratio]) @ rot.T


def stretch_ratio(stretch: np.ndarray) -> float:
    """minor / major axis of the ellipse a stretch matrix makes of a circle."""
    return float(np.linalg.det(stretch) / np.linalg.norm(stretch, 2) ** 2)


def rectify(mean: np.ndarray, centre: tuple[float, float], stretch: np.ndarray) -> np.ndarray:
    """The mean frame seen square-on: image = centre + stretch @ (plane - centre)."""
    import cv2

    c = np.asarray(centre, float)
    m = np.hstack([stretch, (c - stretch @ c)[:, None]]).astype(np.float64)
    return cv2.warpAffine(mean, m, (mean.shape[1], mean.shape[0]),
                          flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                          borderMode=cv2.BORDER_CONSTANT, borderValue=float("nan"))


def texture_image(frames: list[np.ndarray], d_px: float) -> np.ndarray:
    """How textured each place of the frames is: the frames less their blur at
    TEXTURE_BLUR_D of a bead, rms over the frames, over the local level (a wall's shadow
    dims the grains' texture, not their contrast), smoothed at TEXTURE_BLUR_D. Grains have
    it, moving or at rest; a wall's face, a metal top, a rim have little but along their
    edges. Where the walls' intensity makes no clean circle (a metal top's highlights, a
    texture of straight lines), the circle where it ends is the wall."""
    import cv2

    sigma = max(TEXTURE_BLUR_D * d_px, 0.5)
    rough = np.zeros(frames[0].shape, np.float64)
    level = np.zeros_like(rough)
    for frame in frames:
        f = np.asarray(frame, np.float32)
        rough += np.square(f - cv2.GaussianBlur(f, (0, 0), sigma))
        level += cv2.GaussianBlur(f, (0, 0), 4 * sigma)
    level /= len(frames)
    floor = 1e-3 * max(float(level.max()), 1e-12)
    contrast = np.sqrt(rough / len(frames)) / np.maximum(level, floor)
    return cv2.GaussianBlur(contrast.astype(np.float32), (0, 0), sigma)


def find_walls(mean: np.ndarray, r_inner: float, r_outer: float, mm_per_px: float,
               start: tuple[float, float] | None = None,
               frames: list[np.ndarray] | None = None, d_bulk: float = math.nan) -> AxisFit:
    """Axis and walls, searched first at the scale `mm_per_px`. Unless that finds both
    walls in the cell's ratio of radii, the search goes on over scales up to 4x either way
    of it and of the scale at which the outer wall would fill 90 % of the frame, where only
    such a pair is taken for the cell; failing that, one wall at `mm_per_px`. Where the
    mean frame shows no wall at all and `frames` (a few, with the bead size `d_bulk`, mm)
    are given, the same search runs on their texture_image: the walls where the grains'
    texture ends, each radius then known to STRONGEST_EDGE_SYSTEMATIC_D (the texture's
    blur softens its end), the axis to TEXTURE_AXIS_D, and no tilt read from them."""
    try:
        return _search_walls(mean, r_inner, r_outer, mm_per_px, start)
    except InputError as exc:
        if not frames or not math.isfinite(d_bulk):
            raise
        told = str(exc)
    try:
        fit = _search_walls(texture_image(frames, d_bulk / mm_per_px), r_inner, r_outer,
                            mm_per_px, start)
    except InputError:
        raise InputError(told.replace("no circular wall", "no circular wall (nor an end of "
                                      "the grains' texture)")) from None
    log.info("walls: no wall's edge in the mean frame; the walls taken where the grains' "
             "texture ends (%.1f and %.1f px around (%.2f, %.2f) px)", fit.r_inner_px,
             fit.r_outer_px, *fit.center_px)
    found = (r_outer / fit.r_outer_px if math.isfinite(fit.r_outer_px)
             else r_inner / fit.r_inner_px)  # mm per px, as these walls put it
    # the texture's end is where the grains end, not an edge the light moves with their look
    edges = tuple(dataclasses.replace(e, lit_side=False) for e in fit.edges)
    return dataclasses.replace(fit, grain_edges=(False, False), tilt=False, edges=edges,
                               axis_floor_px=max(AXIS_SYSTEMATIC_PX,
                                                 TEXTURE_AXIS_D * d_bulk / found))


def _search_walls(mean: np.ndarray, r_inner: float, r_outer: float, mm_per_px: float,
                  start: tuple[float, float] | None) -> AxisFit:
    ratio = r_inner / r_outer
    one_wall = r_inner <= 0  # no inner cylinder
    reach = math.hypot(*mean.shape)
    smooth = _smoothed(mean)

    # where no start is given, the Hough circle first, then the frame's centre: a wall's
    # shadow, or straight lines of a texture, can draw a stronger circle than the wall
    middle = ((mean.shape[1] - 1) / 2, (mean.shape[0] - 1) / 2)

    def attempt(scale: float, centre=start) -> AxisFit | None:
        if r_inner / scale > reach or r_outer / scale < 8:  # the cell cannot be in view
            return None
        starts = [centre] if centre is not None else [_hough_start(mean, r_outer / scale)]
        if centre is None and math.dist(starts[0], middle) > 2:
            starts.append(middle)
        for where in starts:
            try:
                return find_axis(mean, r_inner / scale, r_outer / scale, where, smooth)
            except InputError:
                continue
        return None

    def paired(fit: AxisFit | None) -> bool:
        if one_wall:
            return fit is not None and math.isfinite(fit.r_outer_px)
        return (fit is not None and math.isfinite(fit.r_inner_px)
                and math.isfinite(fit.r_outer_px)
                and abs(fit.r_inner_px / fit.r_outer_px / ratio - 1) < 0.02)

    first = attempt(mm_per_px)
    if paired(first):
        return first
    centre = first.center_px if first is not None else start  # one wall found: the axis
    framing = r_outer / (0.45 * min(mean.shape))
    guesses = [mm_per_px] + ([framing] if abs(math.log(framing / mm_per_px)) > 1.0 else [])
    if one_wall:
        # a lone circle has no ratio of radii to confirm it is the cell's wall (at another
        # scale it may be a rim, the frame's vignetting): only the two starting scales
        fit = attempt(guesses[-1], centre) if len(guesses) > 1 else None
        if fit is not None:
            return fit
        guesses = []
    for guess in guesses:
        for k in (0, 1, -1, 2, -2, 3, -3, 4, -4, 5, -5, 6, -6, 7, -7, 8, -8, 9, -9, 10, -10):
            fit = attempt(guess * 1.15**k, centre) if (guess, k) != (mm_per_px, 0) else None
            if paired(fit):
                return fit
    if first is not None:
        return first
    if one_wall:
        raise InputError("found no cell: no circular wall near the outer wall's expected "
                         f"radius ({r_outer / mm_per_px:.0f} px at {mm_per_px:g} mm/px, nor "
                         f"where it would fill 90 % of the frame); set camera.center_px and "
                         "camera.mm_per_px (the axis and scale measured on a frame), or check "
                         "cell.r_outer")
    raise InputError("found no cell: no circular wall near the expected radii "
                     f"({r_inner / mm_per_px:.0f} and {r_outer / mm_per_px:.0f} px at "
                     f"{mm_per_px:g} mm/px, nor at scales up to 4x either way); set "
                     "camera.center_px and camera.mm_per_px (the axis and scale measured on "
                     "a frame), or check the cell's radii")
