"""The GCV smoothing spline in closed form against scipy's make_smoothing_spline (the slow
reference it replaces)."""

import numpy as np
import pytest
import scipy.interpolate._bsplines as bsplines
from scipy.interpolate import make_smoothing_spline

from granflow.fitting.smoothing import Criterion, gcv_lambda, smoothing_spline


def table_columns(seed: int, count: int):
    """Columns like the mu_rel tables': a sigmoid in mu_rel on a refined grid of 13-25
    values, each value with its own error (0.001-0.03), and the fit's weights."""
    rng = np.random.default_rng(seed)
    for _ in range(count):
        n = int(rng.integers(13, 26))
        mu = np.sort(rng.choice(np.round(np.arange(0.3, 1.6001, 0.025), 3), n, replace=False))
        centre, width = rng.uniform(0.3, 1.2), rng.uniform(0.05, 0.5)
        err = rng.uniform(0.001, 0.03, n)
        omega = (1.0 / (1.0 + np.exp((mu - centre) / width)) * rng.uniform(0.2, 1.0)
                 + err * rng.standard_normal(n))
        yield mu, omega, 1.0 / np.hypot(err, 0.002) ** 2


@pytest.mark.parametrize("lam", [0.0, 1e-5, 1e-3, 0.1, 3.0, 20.0])
def test_closed_form_smooths_as_scipy_at_a_given_penalty(lam):
    """Reinsch's penalty with scipy's convention: A(lam) y is scipy's spline at the knots."""
    for mu, omega, w in table_columns(1, 20):
        reference = make_smoothing_spline(mu, omega, w=w, lam=lam)(mu)
        assert np.allclose(Criterion(mu, omega, w).smoothed(lam), reference,
                           rtol=1e-8, atol=1e-10)


def test_penalty_is_the_one_scipy_chooses(monkeypatch):
    """The same criterion minimised by the same search: the penalty agrees to rounding
    except where GCV is flat (there the search may stop elsewhere within its tolerance),
    and the splines agree far below any table's error (1e-3): on make all's 1 008 table
    columns at most 4.5e-8 (omega/Omega), lam's relative difference median 2e-10."""
    chosen = []
    original = bsplines._compute_optimal_gcv_parameter

    def recorded(*args):
        chosen.append(original(*args))
        return chosen[-1]

    monkeypatch.setattr(bsplines, "_compute_optimal_gcv_parameter", recorded)
    same_lam, worst = 0, 0.0
    columns = list(table_columns(2, 150))
    for mu, omega, w in columns:
        reference = make_smoothing_spline(mu, omega, w=w)
        lam = gcv_lambda(mu, omega, w)
        same_lam += abs(lam - chosen[-1]) <= 1e-6 * max(chosen[-1], 1e-3)
        fine = np.linspace(mu[0], mu[-1], 300)
        worst = max(worst, float(np.max(np.abs(smoothing_spline(mu, omega, w)(fine)
                                                - reference(fine)))))
    assert same_lam >= 0.9 * len(columns)
    assert worst < 1e-6


def test_what_scipy_refuses_is_refused_with_its_message():
    mu = np.linspace(0.3, 1.2, 8)
    with pytest.raises(ValueError, match="at least 5"):
        smoothing_spline(mu[:4], mu[:4], np.ones(4))
    with pytest.raises(ValueError, match="weights"):
        smoothing_spline(mu, mu, np.r_[np.ones(7), 0.0])
