"""Synthetic recordings: the scene of top-view frames whose true omega(r) is known.

The scene: polydisperse beads (d_bulk, 15 %) in rings across the gap, each carried rigidly
around the axis at omega of its centre radius; the top of the inner cylinder (with marks)
turning at Omega; the outer rim at rest. Without an inner cylinder (cell.r_inner = 0, the
classic split-bottom cell) the beads fill the disc up to the axis and the outer wall is the
only one drawn. Camera effects, each switchable in [synth]: grain
jitter, beads renewed at the surface (replaced in their seat by another of new brightness,
slightly moved), a static illumination gradient with vignetting, flicker, motion blur,
sensor noise, texture contrast, 8-bit quantisation, an axis off the image centre.

Ground truth. A grain moves rigidly, so what an ideal measurement sees at radius r is the
average of omega over the grains whose image covers r, weighted by what each adds to the
curvature of a correlation peak there: the gradient energy of its shaded image along the
circle of radius r, at the resolution of an ideal measurement. `/truth` stores that weight
density and the weighted omega on a fine radial grid; granflow.synthetic.truth.ring_truth()
averages them over any ring, the number a PIV ring should return. Near a steep gradient it
differs from the continuum omega(r), also stored.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from scipy.special import erfc

from granflow.cachedir import folder_of
from granflow.context import check_memory
from granflow.errors import InputError
from granflow.fitting.profiles import read_profile
from granflow.synthetic import _render, weights
from granflow.synthetic.truth import Truth

if TYPE_CHECKING:
    from granflow.config import Config

log = logging.getLogger(__name__)

BACKGROUND = {"annulus": 0.08, "inner_top": 0.55, "rim": 0.30, "wall": 0.04}
BEAD_LEVEL = 0.8  # mean bead brightness; synth.contrast scales every departure from it
MAX_SIZE_PX = 20000  # as synth.size_px


def _contrast_levels(contrast: float) -> tuple[float, float]:
    """(level of the gaps between beads, shading depth) at texture contrast `contrast`."""
    return (BEAD_LEVEL - contrast * (BEAD_LEVEL - BACKGROUND["annulus"]), 0.65 * contrast)


@dataclass(frozen=True)
class Schedule:
    """A flow that changes in time (a dynamics.h5 series): omega/Omega per window."""

    window_seconds: float
    r: np.ndarray  # mm
    omega_norm: np.ndarray  # (windows the recording covers, N_r)

    def mean(self) -> np.ndarray:
        return self.omega_norm.mean(axis=0)


def _is_dynamics(path: str) -> bool:
    from granflow.io.hdf5 import open_hdf5

    if not path.endswith(".h5") or not Path(path).is_file():
        return False
    with open_hdf5(path) as f:
        return f.attrs.get("stage") == "dynamics"


def schedule(cfg: Config) -> Schedule | None:
    """The time series a scene follows when [synth].profile is a dynamics.h5: the drive
    equal to cell.omega, over the windows the recording spans."""
    from granflow.io import dynamics

    s, c = cfg.synth, cfg.cell
    if s.profile in ("erf", "eq3") or not _is_dynamics(s.profile):
        return None
    result = dynamics.read(s.profile)
    drives = result.omega_drive
    match = np.flatnonzero(np.isclose(drives, c.omega, rtol=1e-6, atol=0))
    if match.size == 0:
        raise InputError(f"{s.profile} has no series at cell.omega = {c.omega:g} "
                         f"rad/s; its drives: {', '.join(f'{w:g}' for w in drives)}")
    series = result.drives[match[0]]
    t = series.t
    window = float(t[1] - t[0]) if t.size > 1 else 2.0 * float(t[0])
    fps = float(cfg.camera.fps)
    span = s.frames / fps
    if span > t.size * window:
        raise InputError(f"{s.frames} frames at {fps:g} fps span {span:.4g} s, "
                         f"longer than the series in {s.profile} ({t.size * window:.4g} s)")
    n = min(t.size, int(math.ceil(span / window)) + 1)
    return Schedule(window, result.r, series.omega_norm[:n])


def source_profile(cfg: Config):
    """The Profile a scene follows when [synth].profile names a file, else None."""
    s, c = cfg.synth, cfg.cell
    if s.profile in ("erf", "eq3") or _is_dynamics(s.profile):
        return None
    return read_profile(s.profile, c.omega, cfg.model.mu_rel, c.fill_height)


def scene_truth(scene: Scene, cfg: Config) -> tuple[Truth, str]:
    """The scene's ground truth, and the profile file it follows ("" for erf, eq3 and a
    dynamics series): where that profile is one finite realisation (a band-model profile of
    so many slips), its noise is in the recording but no time subset of it can show it, so
    the truth carries the realisation's standard error."""
    source = source_profile(cfg)
    realisation = None
    if source is not None and source.omega_norm_err is not None:
        order = np.argsort(source.r)
        realisation = np.interp(scene.truth_r, source.r[order],
                                source.omega_norm_err[order]) * cfg.cell.omega
    return (Truth(scene.truth_r, scene.truth_omega, scene.truth_weight,
                  scene.truth_omega_continuum, realisation),
            "" if source is None else source.source)


def omega_norm_function(cfg: Config, sched: Schedule | None):
    """omega/Omega as a function of r (mm), from [synth].profile (`sched`: its schedule(),
    read once by the caller)."""
    s, c = cfg.synth, cfg.cell
    ri, ro = c.r_inner, c.r_outer
    if s.profile == "erf":
        return lambda r: 0.5 * erfc((np.asarray(r) - s.r_w) / s.xi)
    if s.profile == "eq3":
        # only here: the fit's module imports scipy.optimize, 0.4 CPU-s every synth process
        # would pay for a profile it rarely draws
        from granflow.fitting.zones import Eq3

        eq = Eq3.from_list(s.eq3)
        return lambda r: eq.omega(r, ri, ro)
    if sched is not None:  # the truth of a changing flow: its mean over the recording
        mean = sched.mean()
        return lambda r: np.interp(r, sched.r, mean)
    prof = source_profile(cfg)
    order = np.argsort(prof.r)
    r_tab, w_tab = prof.r[order], prof.omega_norm[order]
    if not np.all(np.isfinite(w_tab)):
        raise InputError(f"profile {prof.source} has NaN values; it cannot drive a scene")
    return lambda r: np.interp(r, r_tab, w_tab)


@dataclass
class Scene:
    """Everything needed to draw any frame: discs moving on circles, a static background."""

    size: int
    centre: tuple[float, float]  # axis (x, y) in pixels
    mm_per_px: float
    fps: float
    r: np.ndarray  # disc centre radius, mm
    theta0: np.ndarray  # angle at t = 0, counter-clockwise as displayed
    omega: np.ndarray  # rad/s
    radius: np.ndarray  # mm
    value: np.ndarray  # brightness
    shaded: np.ndarray  # bool: a bead (shaded) or a flat mark
    is_grain: np.ndarray  # bool: a bead of the flowing surface
    background: np.ndarray  # float32 (size, size)
    illumination: np.ndarray  # float32 (size, size), multiplies the scene
    truth_r: np.ndarray
    truth_omega: np.ndarray  # rad/s, grain-weighted
    truth_weight: np.ndarray
    truth_omega_continuum: np.ndarray
    # a flow changing in time: window length (s), each disc's rate per window (rad/s) and
    # its angle turned by the start of each window
    window_seconds: float = 0.0
    window_omega: np.ndarray | None = None
    window_start_angle: np.ndarray | None = None

    def turned(self, t: float) -> np.ndarray:
        """Angle each disc has turned by time t."""
        if self.window_omega is None:
            return self.omega * t
        j = min(int(t // self.window_seconds), self.window_omega.shape[0] - 1)
        return self.window_start_angle[j] + self.window_omega[j] * (t - j * self.window_seconds)


def _grain_rings(cfg, rng, omega_norm):
    c, s = cfg.cell, cfg.synth
    d = c.d_bulk
    spacing = d * s.packing
    radial = 0.87 * spacing
    n_rings = max(1, int((c.r_outer - c.r_inner - d) / radial) + 1)
    span = (c.r_outer - c.r_inner - d)
    ring_r = c.r_inner + d / 2 + (np.arange(n_rings) * (span / max(n_rings - 1, 1)))
    rs, thetas = [], []
    for rr in ring_r:
        n = max(1, int(2 * np.pi * rr / spacing))
        base = rng.uniform(0, 2 * np.pi) + 2 * np.pi * np.arange(n) / n
        thetas.append(base + rng.uniform(-0.12, 0.12, n) * (2 * np.pi / n))
        rs.append(rr + rng.uniform(-0.06, 0.06, n) * d)
    r = np.concatenate(rs)
    theta = np.concatenate(thetas)
    diam = d * np.clip(1.0 + 0.15 * rng.standard_normal(r.size), 0.6, 1.4)
    # a bead never pokes through a wall
    r = np.clip(r, c.r_inner + diam / 2, c.r_outer - diam / 2)
    value = BEAD_LEVEL + s.contrast * (rng.uniform(0.6, 1.0, r.size) - BEAD_LEVEL)
    return r, theta, diam / 2, value, omega_norm(r) * c.omega


def _marks(rng, n, r_lo, r_hi, size_lo, size_hi, value_lo, value_hi, omega):
    r = np.sqrt(rng.uniform(r_lo**2, r_hi**2, n))
    return (r, rng.uniform(0, 2 * np.pi, n), np.full(n, omega), rng.uniform(size_lo, size_hi, n),
            rng.uniform(value_lo, value_hi, n))


def _truth(cfg, r, radius, value, omega, omega_norm):
    """The grain-weighted true omega on a fine radial grid, its weight density, and the
    prescribed omega there. A grain's weight at radial offset x from its centre is the
    gradient energy along the circle of its image (shaded bead on the gaps' level, seen at
    the resolution sigma of an ideal measurement): what it adds to a correlation peak's
    curvature there (granflow.synthetic._weight computes it, once per bead layout:
    granflow.synthetic.weights)."""
    from scipy.ndimage._filters import _gaussian_kernel1d

    c = cfg.cell
    d = c.d_bulk
    step = d / 40
    grid = np.arange(c.r_inner, c.r_outer + step / 2, step)
    # the resolution of an ideal measurement: wavelengths down to a third of a bead, the
    # PIV's shortest (a Gaussian of sigma d/18 halves the amplitude at d/3.4), and the pixels
    sigma = math.hypot(d / 18, 0.5 * cfg.camera.mm_per_px)
    reach = radius + 4 * sigma
    lo = np.searchsorted(grid, r - reach)
    hi = np.searchsorted(grid, r + reach)
    gap, depth = _contrast_levels(cfg.synth.contrast)
    # the bead's image is sampled at sigma / 4 and blurred by a Gaussian of 4 samples:
    # scipy.ndimage.gaussian_filter's taps (truncated at 4 sigma)
    taps = np.ascontiguousarray(_gaussian_kernel1d(4.0, 0, 16)[::-1])
    # libm's pow, as these weights were first computed with (x * x differs from it in the
    # last bit for about one radius in a thousand)
    squared = np.array([a ** 2 for a in radius.tolist()])
    w = weights.grain_weights(grid, lo, hi, r, radius, squared, value, sigma, gap, depth, taps,
                              folder_of(cfg.run.cache))
    num, den = weights.weighted_sums(grid.size, lo, hi, w, omega)
    with np.errstate(invalid="ignore", divide="ignore"):
        truth = np.where(den > 0, num / den, np.nan)
    return grid, truth, den, omega_norm(grid) * c.omega


def build_scene(cfg: Config) -> Scene:
    c, s, cam = cfg.cell, cfg.synth, cfg.camera
    mm = cam.mm_per_px
    if mm == "auto":
        raise InputError('synth draws at a scale it is given: camera.mm_per_px = "auto" is '
                         "for measuring recordings")
    offset = s.center_offset_px
    rim = 6.0  # mm of the outer rim shown
    size = s.size_px or int(math.ceil(2 * (c.r_outer + rim) / mm + 2 * max(map(abs, offset))))
    if size > MAX_SIZE_PX:
        raise InputError(f"at camera.mm_per_px = {mm:g} the cell is {size} px across, more than "
                         f"the {MAX_SIZE_PX} px synth draws; use a larger scale")
    # a frame's working arrays: background, illumination, radius, coordinates, the image
    check_memory(12 * 4 * size * size, cfg.run.memory_fraction,
                 "use a larger camera.mm_per_px or a smaller synth.size_px")
    centre = ((size - 1) / 2 + offset[0], (size - 1) / 2 + offset[1])
    if (c.r_outer / mm > min(centre[0], centre[1], size - 1 - centre[0], size - 1 - centre[1])):
        raise InputError(f"the cell (R_o = {c.r_outer / mm:.0f} px) does not fit into a "
                         f"{size} px frame with the axis at ({centre[0]:.1f}, {centre[1]:.1f})")
    if c.d_bulk / mm < 2.0:
        log.warning("beads are only %.1f px across at %g mm/px: the texture is undersampled",
                    c.d_bulk / mm, mm)
    rng = np.random.default_rng(s.seed)
    sched = schedule(cfg)
    omega_norm = omega_norm_function(cfg, sched)
    g_r, g_t, g_rad, g_val, g_om = _grain_rings(cfg, rng, omega_norm)
    truth = _truth(cfg, g_r, g_rad, g_val, g_om, omega_norm)
    n_inner = int(c.r_inner ** 2 / 40)  # none without an inner cylinder
    i_r, i_t, i_om, i_rad, i_val = _marks(rng, n_inner, 2.0, c.r_inner - 3.0, 0.4, 2.0,
                                          0.05, 0.3, c.omega)
    far = math.hypot(size, size) * mm
    n_rim = int((far**2 - c.r_outer ** 2) / 30)
    o_r, o_t, o_om, o_rad, o_val = _marks(rng, n_rim, c.r_outer + 2.5, far, 0.4, 1.6, 0.12,
                                          0.5, 0.0)
    yy, xx = np.mgrid[0:size, 0:size].astype(np.float32)
    rho = np.hypot(xx - centre[0], yy - centre[1]) * mm
    background = np.full((size, size), BACKGROUND["rim"], np.float32)
    background[rho < c.r_outer] = _contrast_levels(s.contrast)[0]
    background[rho < c.r_inner] = BACKGROUND["inner_top"]
    wall = ((rho >= c.r_inner - 1.0) & (rho < c.r_inner)) | (
        (rho >= c.r_outer) & (rho < c.r_outer + 1.5))
    background[wall] = BACKGROUND["wall"]
    a = s.illumination
    illumination = ((1 + a * (xx - centre[0]) * mm / c.r_outer)
                    * (1 - 0.3 * a * (rho / c.r_outer) ** 2)).astype(np.float32)
    n_g = g_r.size
    cat = np.concatenate
    timing = {}
    if sched is not None:
        n_w = sched.omega_norm.shape[0]
        check_memory(2 * 8 * n_w * (g_r.size + i_r.size + o_r.size),
                     cfg.run.memory_fraction, "render fewer frames")
        rates = np.concatenate([np.array([np.interp(g_r, sched.r, row) for row in
                                          sched.omega_norm]) * c.omega,
                                np.broadcast_to(cat([i_om, o_om]), (n_w, i_r.size + o_r.size))],
                               axis=1)
        start = np.zeros_like(rates)
        start[1:] = np.cumsum(rates[:-1] * sched.window_seconds, axis=0)
        timing = {"window_seconds": sched.window_seconds, "window_omega": rates,
                  "window_start_angle": start}
    return Scene(
        size=size, centre=centre, mm_per_px=mm, fps=cam.fps,
        r=cat([g_r, i_r, o_r]), theta0=cat([g_t, i_t, o_t]), omega=cat([g_om, i_om, o_om]),
        radius=cat([g_rad, i_rad, o_rad]), value=cat([g_val, i_val, o_val]),
        shaded=cat([np.ones(n_g, bool), np.zeros(i_r.size + o_r.size, bool)]),
        is_grain=cat([np.ones(n_g, bool), np.zeros(i_r.size + o_r.size, bool)]),
        background=background, illumination=np.clip(illumination, 0.1, None),
        truth_r=truth[0], truth_omega=truth[1], truth_weight=truth[2],
        truth_omega_continuum=truth[3], **timing)


class Renderer:
    """Draws frame after frame of a scene, with the camera effects of [synth]."""

    def __init__(self, scene: Scene, cfg: Config):
        self.scene = scene
        self.s = cfg.synth
        self.rng = np.random.default_rng([self.s.seed, 1])
        self.theta0 = scene.theta0.copy()
        self.value = scene.value.copy()
        self.d_bulk = cfg.cell.d_bulk
        self.grains = np.flatnonzero(scene.is_grain)
        rates = scene.omega if scene.window_omega is None else scene.window_omega
        max_px = np.max(np.abs(rates) * scene.r) / scene.mm_per_px / scene.fps
        self.substeps = 1 if self.s.blur == 0 else int(np.clip(
            np.ceil(self.s.blur * max_px / 0.5), 2, 16))
        self.radius_px = (scene.radius / scene.mm_per_px).astype(np.float64)
        self.shade_depth = _contrast_levels(self.s.contrast)[1]

    def _draw(self, t: float, jitter_x, jitter_y) -> np.ndarray:
        sc = self.scene
        theta = self.theta0 + sc.turned(t)
        x = sc.centre[0] + sc.r * np.cos(theta) / sc.mm_per_px + jitter_x
        y = sc.centre[1] - sc.r * np.sin(theta) / sc.mm_per_px + jitter_y
        img = sc.background.copy()
        _render.draw_discs(img, x, y, self.radius_px, self.value, sc.shaded, self.shade_depth)
        return img

    def frame(self, k: int) -> np.ndarray:
        sc, s = self.scene, self.s
        t = k / sc.fps
        if s.renew > 0 and k > 0:
            # a bead sinks and another surfaces in its place: new brightness, a slightly
            # different seat; the slot's radius, and so its omega, stays
            hit = self.grains[self.rng.random(self.grains.size) < s.renew]
            self.value[hit] = BEAD_LEVEL + s.contrast * (
                self.rng.uniform(0.6, 1.0, hit.size) - BEAD_LEVEL)
            self.theta0[hit] += 0.1 * self.d_bulk * self.rng.standard_normal(hit.size) / sc.r[hit]
        jx = np.zeros(sc.r.size)
        jy = np.zeros(sc.r.size)
        if s.jitter > 0:
            sigma = s.jitter / sc.mm_per_px
            jx[self.grains] = sigma * self.rng.standard_normal(self.grains.size)
            jy[self.grains] = sigma * self.rng.standard_normal(self.grains.size)
        if self.substeps == 1:
            img = self._draw(t, jx, jy)
        else:
            exposure = s.blur / sc.fps
            times = t + exposure * ((np.arange(self.substeps) + 0.5) / self.substeps - 0.5)
            img = sum(self._draw(tt, jx, jy) for tt in times) / self.substeps
        gain = 1.0 + s.flicker * self.rng.standard_normal()
        normals = self.rng.standard_normal(img.shape) if s.noise > 0 else img  # unread
        out = np.empty(img.shape, np.uint8)
        _render.expose(img, sc.illumination, np.float32(230.0 * gain), np.float32(s.noise),
                       normals, out)
        return out
