"""Eq. 3 of the paper: the strain rate as two exponential wall zones and a Gaussian bulk zone.

    -d omega/dr = a_i exp[-b_i (r - R_i)] + a_o exp[-b_o (R_o - r)]
                  + a_w / (sqrt(pi) xi) exp[-(r - R_w)^2 / xi^2]

Integrated from the inner wall, each term is the drop in omega that one zone carries, so
omega(r) = omega(R_i) - (sum of the drops between R_i and r). Shared by synth, fit and
phase-diagram.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import erf

ZONES = ("inner", "outer", "bulk")


@dataclass(frozen=True)
class Eq3:
    """Eq. 3 parameters; a zone's amplitude 0 means the zone is absent."""

    a_i: float = 0.0
    b_i: float = 1.0
    a_o: float = 0.0
    b_o: float = 1.0
    a_w: float = 0.0
    r_w: float = 80.0
    xi: float = 5.0

    @classmethod
    def from_list(cls, values) -> Eq3:
        return cls(*[float(v) for v in values])

    def strain_rate(self, r, r_inner: float, r_outer: float) -> np.ndarray:
        """-d omega / dr."""
        r = np.asarray(r, dtype=float)
        return (self.a_i * np.exp(-self.b_i * (r - r_inner))
                + self.a_o * np.exp(-self.b_o * (r_outer - r))
                + self.a_w / (np.sqrt(np.pi) * self.xi) * np.exp(-((r - self.r_w) / self.xi) ** 2))

    def drop(self, r, r_inner: float, r_outer: float) -> np.ndarray:
        """omega(R_i) - omega(r): the integral of the strain rate from R_i to r."""
        r = np.asarray(r, dtype=float)
        inner = self.a_i / self.b_i * (1.0 - np.exp(-self.b_i * (r - r_inner)))
        outer = self.a_o / self.b_o * (np.exp(-self.b_o * (r_outer - r))
                                        - np.exp(-self.b_o * (r_outer - r_inner)))
        bulk = 0.5 * self.a_w * (erf((r - self.r_w) / self.xi)
                                 - erf((r_inner - self.r_w) / self.xi))
        return inner + outer + bulk

    def omega(self, r, r_inner: float, r_outer: float, omega_inner: float = 1.0) -> np.ndarray:
        """omega(r) given omega at the inner wall."""
        return omega_inner - self.drop(r, r_inner, r_outer)
