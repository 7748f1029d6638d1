"""The truth's grain weights, computed once per bead layout. Private: used by
granflow.synthetic.scene.

A grain's weight along the grid depends on its image (radius, brightness, the texture's
contrast, the resolution sigma) and where its centre sits, not on how fast it turns: the
recordings of one scene rendered from different flows (make all's series: 12 flows, one
layout) have the same weights. They are kept in the result cache's folder (run.cache) as an
entry of granflow.cache_entries, keyed by the SHA-256 of every input of the kernel
(granflow.synthetic._weight), of the kernel's source and numba's version, and read back
instead of computed; the sums over the grains are the kernel's, in its order, so that a
truth from the cache is the computed one bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import logging
from pathlib import Path

import numpy as np

from granflow.cache_entries import Entries, checksum

log = logging.getLogger(__name__)

# the layout of an entry; part of the key, so that a new layout never reads an old one
ENTRY_FORMAT = 1
KERNEL = Path(__file__).with_name("_weight.py")


def entries_in(folder: Path) -> Entries:
    """The weight entries of the cache in `folder`."""
    return Entries(folder, "weights", log, "synth's truth weights")


def _key(arrays: dict[str, np.ndarray], scalars: dict[str, float]) -> str:
    """The entry's key: the kernel's inputs by their digest (the arrays are megabytes), its
    source and its compiler's version."""
    import numba  # here: `granflow cache` lists the entries without loading numba

    return json.dumps({"kind": "synth truth weights", "entry_format": ENTRY_FORMAT,
                       "kernel": hashlib.sha256(KERNEL.read_bytes()).hexdigest(),
                       "numba": numba.__version__, "grains": int(arrays["r"].size),
                       **scalars, "inputs": checksum("", arrays)},
                      sort_keys=True, separators=(",", ":"))


def grain_weights(grid, lo, hi, r, radius, squared_radius, value, sigma, gap, depth, taps,
                  folder: Path | None) -> np.ndarray:
    """Every grain's weight over grid[lo[g]:hi[g]], grain after grain in one flat array;
    from the cache in `folder` when it holds them (None: no cache)."""
    start = np.concatenate([[0], np.cumsum(hi - lo)])
    arrays = {"grid": grid, "lo": lo, "hi": hi, "r": r, "radius": radius,
              "squared_radius": squared_radius, "value": value, "taps": taps}
    entries = path = key = None
    if folder is not None:
        entries = entries_in(folder)
        key = _key(arrays, {"sigma": float(sigma), "gap": float(gap), "depth": float(depth)})
        path = entries.path(key)
        found = entries.read(path, key)
        w = None if found is None else found.get("weights")
        if w is not None and w.dtype == np.float64 and w.shape == (start[-1],):
            log.debug("synth: the truth's grain weights from the result cache (%s)", path.name)
            return w
    # here, not at the top: `granflow cache` lists the entries without loading numba
    from granflow.synthetic import _weight

    w = np.empty(start[-1])
    _weight.weights(grid, lo, hi, r, radius, squared_radius, value, sigma, gap, depth, taps,
                    start[:-1], w)
    if entries is not None:
        entries.write(path, key, {"weights": w})
    return w


def weighted_sums(grid_size: int, lo, hi, w, omega) -> tuple[np.ndarray, np.ndarray]:
    """(sum of weight times omega, sum of weight) on the grid, added grain after grain as
    the kernel did (np.add.at adds in the order of its indices)."""
    counts = hi - lo
    index = np.repeat(lo - np.concatenate([[0], np.cumsum(counts)[:-1]]), counts) + np.arange(
        w.size)
    num = np.zeros(grid_size)
    den = np.zeros(grid_size)
    np.add.at(num, index, w * np.repeat(omega, counts))
    np.add.at(den, index, w)
    return num, den
