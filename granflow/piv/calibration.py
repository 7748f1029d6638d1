"""Finding the cell's axis in a recording ("auto"), from its walls.

The mean of the first frames washes the moving beads into a smooth annulus while the walls
stay sharp circles. OpenCV's Hough transform finds a first circle near the expected outer
radius; then, along 720 rays from that centre, the strongest radial edge within +-12 % of
each wall's expected radius is located to sub-pixel precision, and a circle is fitted to
those edge points with outliers trimmed. Both walls share the centre; their fits are
averaged with weights (points kept / residual^2).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from granflow.errors import InputError

log = logging.getLogger(__name__)


@dataclass
class AxisFit:
    center_px: tuple[float, float]
    r_inner_px: float
    r_outer_px: float
    residual_px: float  # rms distance of the kept edge points from their circle


def mean_frame(frames: Iterable[np.ndarray], n: int) -> np.ndarray:
    total, k = None, 0
    for frame in frames:
        total = frame.astype(np.float64) if total is None else total + frame
        k += 1
        if k >= n:
            break
    if total is None:
        raise InputError("the recording has no frames")
    return (total / k).astype(np.float32)


def _fit_circle(x: np.ndarray, y: np.ndarray) -> tuple[float, float, float]:
    """Algebraic (Kasa) least-squares circle."""
    a = np.column_stack([x, y, np.ones_like(x)])
    b = x * x + y * y
    (c0, c1, c2), *_ = np.linalg.lstsq(a, b, rcond=None)
    cx, cy = c0 / 2, c1 / 2
    return cx, cy, math.sqrt(max(c2 + cx * cx + cy * cy, 0.0))


def _edge_points(img: np.ndarray, cx: float, cy: float, r_expect: float):
    import cv2

    n_rays = 720
    theta = 2 * np.pi * np.arange(n_rays) / n_rays
    radii = np.arange(0.88 * r_expect, 1.12 * r_expect, 0.25)
    mx = (cx + radii[None, :] * np.cos(theta)[:, None]).astype(np.float32)
    my = (cy - radii[None, :] * np.sin(theta)[:, None]).astype(np.float32)
    prof = cv2.remap(img, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=np.nan)
    grad = np.abs(np.gradient(prof, axis=1))
    ok = np.all(np.isfinite(prof), axis=1)
    xs, ys = [], []
    for i in np.flatnonzero(ok):
        j = int(np.argmax(grad[i, 1:-1])) + 1
        g0, g1, g2 = grad[i, j - 1:j + 2]
        denom = g0 - 2 * g1 + g2
        frac = 0.5 * (g0 - g2) / denom if denom < 0 else 0.0
        r = radii[j] + 0.25 * frac
        xs.append(cx + r * math.cos(theta[i]))
        ys.append(cy - r * math.sin(theta[i]))
    return np.array(xs), np.array(ys)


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
    return cx, cy, r, float(np.sqrt(np.mean(resid**2))), int(keep.sum())


def _hough_start(mean: np.ndarray, r_outer_px: float) -> tuple[float, float]:
    import cv2

    ny, nx = mean.shape
    lo, hi = float(np.percentile(mean, 1)), float(np.percentile(mean, 99))
    img8 = np.clip((mean - lo) / max(hi - lo, 1e-9) * 255, 0, 255).astype(np.uint8)
    img8 = cv2.GaussianBlur(img8, (0, 0), 2.0)
    circles = cv2.HoughCircles(img8, cv2.HOUGH_GRADIENT, dp=2, minDist=max(nx, ny),
                               param1=60, param2=20, minRadius=int(0.9 * r_outer_px),
                               maxRadius=int(1.1 * r_outer_px) + 1)
    if circles is not None:
        return float(circles[0, 0, 0]), float(circles[0, 0, 1])
    log.info("auto axis: no Hough circle near R_o = %.0f px; starting from the frame centre",
             r_outer_px)
    return (nx - 1) / 2, (ny - 1) / 2


def find_axis(mean: np.ndarray, r_inner_px: float, r_outer_px: float,
              start: tuple[float, float] | None = None) -> AxisFit:
    """The axis and both wall radii, in pixels, from the mean frame; the search starts at
    `start` if given, else at a Hough circle."""
    import cv2

    cx, cy = start if start is not None else _hough_start(mean, r_outer_px)
    smooth = cv2.GaussianBlur(mean, (0, 0), 1.0)
    fits: dict[str, tuple] = {}
    for _ in range(2):  # a second pass from the refined centre
        fits = {}
        for wall, r_expect in (("inner", r_inner_px), ("outer", r_outer_px)):
            fit = _robust_circle(*_edge_points(smooth, cx, cy, r_expect))
            # a wall is a sharp circle: edges scattered over the search band are not one
            if (fit is not None and abs(fit[2] - r_expect) < 0.12 * r_expect
                    and fit[3] < max(2.0, 0.015 * r_expect)):
                fits[wall] = fit
        if not fits:
            raise InputError("auto found no cell: no circular wall near the expected radii "
                             f"({r_inner_px:.0f} and {r_outer_px:.0f} px); set "
                             "camera.center_px, or check camera.mm_per_px and the cell radii")
        kept = list(fits.values())
        weights = np.array([f[4] / max(f[3], 0.05) ** 2 for f in kept])
        cx = float(np.average([f[0] for f in kept], weights=weights))
        cy = float(np.average([f[1] for f in kept], weights=weights))
    return AxisFit((cx, cy), fits["inner"][2] if "inner" in fits else math.nan,
                   fits["outer"][2] if "outer" in fits else math.nan,
                   float(np.mean([f[3] for f in fits.values()])))
