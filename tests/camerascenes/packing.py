"""Beads densely packed in an annulus (a random close packing look): random centres at a
2-D packing fraction near jamming, relaxed by pushing overlapping pairs apart."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

# the packings made in this process, by the generator's state and the arguments: the
# variants of one cell and bead size share a packing per seed (render's promise), and
# relaxing one costs ~0.25 CPU-s, as much as the rest of a small scene
_PACKED: dict[tuple, tuple] = {}


def pack_annulus(rng: np.random.Generator, r_lo: float, r_hi: float, d_mean: float,
                 polydispersity: float, fraction: float = 0.80, sweeps: int = 40):
    """(x, y, radius) of beads whose discs lie within r_lo <= r <= r_hi (mm). A packing
    made before from the same generator state is returned again, and the generator left
    in the state its making left it in: the same numbers, the same draws after."""
    key = (repr(rng.bit_generator.state), r_lo, r_hi, d_mean, polydispersity, fraction,
           sweeps)
    if key not in _PACKED:
        beads = _relaxed(rng, r_lo, r_hi, d_mean, polydispersity, fraction, sweeps)
        _PACKED[key] = beads, rng.bit_generator.state
    beads, after = _PACKED[key]
    rng.bit_generator.state = after
    return tuple(v.copy() for v in beads)


def _relaxed(rng, r_lo, r_hi, d_mean, polydispersity, fraction, sweeps):
    mean_area = np.pi * (d_mean / 2) ** 2 * (1 + polydispersity**2)
    n = int(fraction * np.pi * (r_hi**2 - r_lo**2) / mean_area)
    a = d_mean / 2 * np.clip(1 + polydispersity * rng.standard_normal(n), 0.6, 1.4)
    r = np.sqrt(rng.uniform(r_lo**2, r_hi**2, n))
    t = rng.uniform(0, 2 * np.pi, n)
    p = np.stack([r * np.cos(t), r * np.sin(t)], axis=1)
    for _ in range(sweeps):
        i, j = cKDTree(p).query_pairs(2 * a.max(), output_type="ndarray").T
        gap = p[j] - p[i]
        dist = np.maximum(np.hypot(gap[:, 0], gap[:, 1]), 1e-9)
        overlap = a[i] + a[j] - dist
        keep = overlap > 0
        push = (0.5 * overlap[keep] / dist[keep])[:, None] * gap[keep]
        np.add.at(p, i[keep], -push)
        np.add.at(p, j[keep], push)
        rad = np.hypot(p[:, 0], p[:, 1])
        lim = np.clip(rad, r_lo + a, r_hi - a)
        p *= (lim / rad)[:, None]
    return p[:, 0], p[:, 1], a


def ring_of_beads(rng: np.random.Generator, radius: float, d: float, height: float,
                  jitter: float = 0.08):
    """(x, y, z, radius) of glued beads of diameter d whose centres sit on a circle of the
    given radius (mm), in layers from the surface up to `height` above it (hexagonal
    stagger, a little jitter)."""
    n = max(int(2 * np.pi * radius / d), 3)
    xs, ys, zs = [], [], []
    z = d / 2
    layer = 0
    while z <= max(height - d / 2, d / 2) + 1e-9:
        t = (np.arange(n) + 0.5 * (layer % 2)) * 2 * np.pi / n
        t = t + rng.normal(0, jitter * d / radius, n)
        rr = radius + rng.normal(0, jitter * d, n)
        xs.append(rr * np.cos(t))
        ys.append(rr * np.sin(t))
        zs.append(np.full(n, z) + rng.normal(0, jitter * d, n))
        z += 0.866 * d
        layer += 1
    a = d / 2 * np.clip(1 + 0.05 * rng.standard_normal(n * layer), 0.85, 1.15)
    return np.concatenate(xs), np.concatenate(ys), np.concatenate(zs), a
