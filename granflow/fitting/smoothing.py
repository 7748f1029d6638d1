"""Smoothing splines with the penalty chosen by generalised cross-validation, as scipy's
`make_smoothing_spline(x, y, w)` chooses it, with the criterion evaluated in closed form.

scipy evaluates GCV(lam) = |y - f_lam|^2 / n / (1 - tr A(lam) / n)^2 by a banded solve and
the three central bands of a banded inverse (Hutchinson & de Hoog), element by element in
Python: ~1 ms an evaluation, ~20 evaluations a spline, ~10 ms a spline (make all's fit
builds 525). Here the natural cubic spline's penalty is written as Reinsch's matrix K (Green &
Silverman 1994, 2.1): the smoothed values are A y with A = (W + lam K)^-1 W, and with the
eigendecomposition W^-1/2 K W^-1/2 = U diag(s) U^T, once per spline,
tr A = sum 1 / (1 + lam s) and A y = W^-1/2 U [U^T W^1/2 y / (1 + lam s)]: a few
microseconds an evaluation. The same criterion is minimised by the same bounded search
over the same interval (0, n); the spline is then scipy's at that lam. The criterion agrees
with scipy's to rounding, so lam does to the search's tolerance (tests/test_smoothing.py).
"""

from __future__ import annotations

import numpy as np
from scipy.interpolate import BSpline, make_smoothing_spline
from scipy.optimize import minimize_scalar


def reinsch_penalty(x: np.ndarray) -> np.ndarray:
    """K (n x n) with integral f''^2 = g^T K g for the natural cubic spline through the
    values g at the knots x."""
    h = np.diff(x)
    n = x.size
    q = np.zeros((n, n - 2))
    j = np.arange(n - 2)
    q[j, j] = 1.0 / h[:-1]
    q[j + 1, j] = -1.0 / h[:-1] - 1.0 / h[1:]
    q[j + 2, j] = 1.0 / h[1:]
    r = np.diag((h[:-1] + h[1:]) / 3.0) + np.diag(h[1:-1] / 6.0, 1) + np.diag(h[1:-1] / 6.0, -1)
    return q @ np.linalg.solve(r, q.T)


class Criterion:
    """GCV(lam) of one data set, from one eigendecomposition."""

    def __init__(self, x, y, w):
        x, self.y, w = (np.asarray(a, float) for a in (x, y, w))
        self.n = x.size
        root_w = np.sqrt(w)
        self.s, u = np.linalg.eigh(reinsch_penalty(x) / np.outer(root_w, root_w))
        self.back = u / root_w[:, None]
        self.z = u.T @ (root_w * self.y)

    def smoothed(self, lam: float) -> np.ndarray:
        """A(lam) y: the spline's values at the knots."""
        return self.back @ (self.z / (1.0 + lam * self.s))

    def __call__(self, lam: float) -> float:
        residual = self.y - self.smoothed(lam)
        trace = np.sum(1.0 / (1.0 + lam * self.s))
        return (residual @ residual / self.n) / (1.0 - trace / self.n) ** 2


def gcv_lambda(x, y, w) -> float:
    """The penalty scipy's make_smoothing_spline(x, y, w) chooses (lam=None): the same
    bounded search over (0, n)."""
    gcv = Criterion(x, y, w)
    est = minimize_scalar(gcv, bounds=(0, gcv.n), method="Bounded")
    if not est.success:
        raise ValueError(f"Unable to find minimum of the GCV function: {est.message}")
    return float(est.x)


def smoothing_spline(x, y, w) -> BSpline:
    """make_smoothing_spline(x, y, w=w), its penalty found by gcv_lambda."""
    if np.size(x) < 5 or np.any(np.diff(x) <= 0) or np.any(np.asarray(w) <= 0):
        return make_smoothing_spline(x, y, w=w)  # what scipy refuses, with scipy's message
    return make_smoothing_spline(x, y, w=w, lam=gcv_lambda(x, y, w))
