"""The truth ω(r)/Ω of the surface grains, from a small parameter record.

kinds: "rigid" (1 everywhere), "inner" (½ erfc((r - R_c)/w), scaled to 1 at R_i), "outer"
(the same shape with R_c near the outer wall), "both" (an inner zone down to a plateau, then
an outer zone), "rest" (the inner shape shifted so that ω = 0 exactly over the outer
`rest` share of the gap), "table" (a CSV r_mm, omega/Omega, interpolated monotonically).
Positions are given as shares of the gap (0 at R_i, 1 at R_o), widths in mm.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.special import erfc

HERE = Path(__file__).parent


def _zone(r, rc, w):
    return 0.5 * erfc((r - rc) / w)


def omega_norm(spec: dict, r_inner: float, r_outer: float, r: np.ndarray) -> np.ndarray:
    """ω/Ω at radii r (mm) for the profile `spec`."""
    r = np.asarray(r, float)
    gap = r_outer - r_inner
    at = lambda share: r_inner + share * gap  # noqa: E731
    kind = spec["kind"]
    if kind == "rigid":
        return np.ones_like(r)
    if kind in ("inner", "outer"):
        rc, w = at(spec["center"]), spec["width"]
        return _zone(r, rc, w) / _zone(r_inner, rc, w)
    if kind == "both":
        lo = spec["plateau"]
        inner = _zone(r, at(spec["center"]), spec["width"]) / _zone(r_inner, at(spec["center"]),
                                                                     spec["width"])
        outer = _zone(r, at(spec["center_outer"]), spec["width_outer"])
        return (1 - lo) * inner + lo * outer
    if kind == "rest":
        rc, w, r0 = at(spec["center"]), spec["width"], at(1 - spec["rest"])
        f = (_zone(r, rc, w) - _zone(r0, rc, w)) / (_zone(r_inner, rc, w) - _zone(r0, rc, w))
        return np.where(r < r0, f, 0.0)
    if kind == "table":
        table = np.loadtxt(HERE / spec["file"], delimiter=",", skiprows=1)
        return PchipInterpolator(table[:, 0], table[:, 1], extrapolate=True)(r)
    raise ValueError(f"unknown profile kind {kind!r}")
