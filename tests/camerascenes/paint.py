"""The compiled kernel: shaded spheres painted into an image, each through the local affine
map of the camera at its centre (so a tilted camera sees ellipses)."""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def paint_spheres(img, cx, cy, inv_jac, mm_per_px, radius, albedo, light, ambient,
                  specular, shininess):
    """Paint in order (later beads in front). img: float32 (Y, X), changed in place.
    cx, cy: image centres (px); inv_jac: (n, 2, 2) d(world x, y)/d(image px); mm_per_px: a
    pixel's size at each bead (for the anti-aliased edge); radius (mm); albedo; light: unit
    world vector towards the light."""
    ny, nx = img.shape
    # the half vector of the light and a camera straight above, for the highlight
    hx, hy, hz = light[0], light[1], light[2] + 1.0
    hn = np.sqrt(hx * hx + hy * hy + hz * hz)
    hx, hy, hz = hx / hn, hy / hn, hz / hn
    for b in range(cx.shape[0]):
        a = radius[b]
        reach = a / mm_per_px[b] * 1.6 + 2
        x0 = max(int(cx[b] - reach), 0)
        x1 = min(int(cx[b] + reach) + 1, nx - 1)
        y0 = max(int(cy[b] - reach), 0)
        y1 = min(int(cy[b] + reach) + 1, ny - 1)
        if x0 > x1 or y0 > y1:
            continue
        j = inv_jac[b]
        for y in range(y0, y1 + 1):
            for x in range(x0, x1 + 1):
                du = x - cx[b]
                dv = y - cy[b]
                qx = j[0, 0] * du + j[0, 1] * dv
                qy = j[1, 0] * du + j[1, 1] * dv
                dist = np.sqrt(qx * qx + qy * qy)
                cover = (a - dist) / mm_per_px[b] + 0.5
                if cover <= 0:
                    continue
                if cover > 1:
                    cover = 1.0
                rho = min(dist / a, 1.0)
                nxw, nyw = qx / a, qy / a
                nzw = np.sqrt(max(1 - rho * rho, 0.0))
                lam = max(nxw * light[0] + nyw * light[1] + nzw * light[2], 0.0)
                spec = max(nxw * hx + nyw * hy + nzw * hz, 0.0) ** shininess
                val = albedo[b] * (ambient + (1 - ambient) * lam) + specular * spec
                img[y, x] = img[y, x] * (1 - cover) + val * cover
