"""Numba kernel that draws discs into a frame. Private: used by granflow.synthetic.scene."""

import numpy as np
from numba import njit


@njit(cache=True, nogil=True)
def draw_discs(image, xs, ys, radii, values, shaded, shade_depth):
    """Composite anti-aliased discs over `image` (float32, modified in place).

    A shaded disc is lit like a bead seen from above, darkening towards its rim by the
    fraction shade_depth; an unshaded one is flat. Coverage is the disc's overlap with each
    pixel to first order.
    """
    ny, nx = image.shape
    for g in range(xs.shape[0]):
        x0, y0, rad, val = xs[g], ys[g], radii[g], values[g]
        i_lo = max(int(np.floor(y0 - rad - 1.0)), 0)
        i_hi = min(int(np.ceil(y0 + rad + 1.0)), ny - 1)
        j_lo = max(int(np.floor(x0 - rad - 1.0)), 0)
        j_hi = min(int(np.ceil(x0 + rad + 1.0)), nx - 1)
        inv = 1.0 / (rad * rad)
        for i in range(i_lo, i_hi + 1):
            dy = i - y0
            for j in range(j_lo, j_hi + 1):
                dx = j - x0
                rho2 = dx * dx + dy * dy
                rho = np.sqrt(rho2)
                alpha = rad + 0.5 - rho
                if alpha <= 0.0:
                    continue
                if alpha > 1.0:
                    alpha = 1.0
                if shaded[g]:
                    q = 1.0 - rho2 * inv
                    level = val * (1.0 - shade_depth * (1.0 - np.sqrt(q if q > 0.0 else 0.0)))
                else:
                    level = val
                image[i, j] = image[i, j] * (1.0 - alpha) + alpha * level


@njit(cache=True, nogil=True)
def expose(image, illumination, scale, noise, normals, out):
    """The camera's 8-bit frame `out` of the scene's `image`: lit by `illumination`, times
    `scale` (float32 throughout, as numpy computed it), plus `noise` times `normals`
    (float64, rounded to float32 first; none when noise is 0), rounded half to even and
    clipped to 0..255."""
    ny, nx = image.shape
    for i in range(ny):
        for j in range(nx):
            v = image[i, j] * illumination[i, j]
            v = v * scale
            if noise != 0:
                v = v + noise * np.float32(normals[i, j])
            v = np.rint(v)
            if v < 0:
                v = np.float32(0)
            elif v > 255:
                v = np.float32(255)
            out[i, j] = np.uint8(v)
