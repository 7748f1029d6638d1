"""Where mu_rel can be fitted: the relative error a fit of mu_rel would have at each point of
a (mu_rel, H) grid of band-model profiles, from how the profile changes with mu_rel there."""

from __future__ import annotations

import numpy as np

# the PIV profile the prediction is for: rings of 1 mm measured to this share of Omega each
RING_NOISE = 0.003
# the smoothing splines along mu_rel need this many values
MIN_MU_REL = 5


def mu_rel_identifiability(mu_rel, fill_height, r, omega_norm, omega_norm_err, slips, *,
                           table_slips: int, noise: float = RING_NOISE) -> np.ndarray:
    """sigma(mu_rel)/mu_rel at each grid point, shape (mu_rel, H): sigma = 1 / sqrt(sum over
    columns of (dS/dmu)^2 / var_column), dS/dmu from smoothing splines along mu_rel per
    column. var_column: rings of 1 mm measured to `noise` each, averaged onto the lattice's
    columns, plus the noise of the fit's table (the grid's own error, omega_norm_err of
    shape (mu_rel, H, r) at `slips` per point, scaled to the table's `table_slips`). The
    errors are taken as independent along r (true for PIV rings, optimistic for the model's
    cumulative profile). Needs at least MIN_MU_REL values of mu_rel."""
    from granflow.fitting.smoothing import smoothing_spline

    mu, h, omega, err = mu_rel, fill_height, omega_norm, omega_norm_err
    if mu.size < MIN_MU_REL:
        raise ValueError(f"the sensitivity to mu_rel needs at least {MIN_MU_REL} values, got "
                         f"{mu.size}")
    model_var = err**2 * (np.asarray(slips) / table_slips)[..., None]
    meas_var = noise**2 / max(r[1] - r[0], 1.0)
    rel = np.zeros((mu.size, h.size))
    for b in range(h.size):
        slope = np.empty((mu.size, r.size))
        for j in range(r.size):
            w = 1.0 / np.maximum(err[:, b, j], 1e-3) ** 2
            slope[:, j] = smoothing_spline(mu, omega[:, b, j], w).derivative()(mu)
        sigma = 1.0 / np.sqrt(np.sum(slope**2 / (meas_var + model_var[:, b]), axis=1))
        rel[:, b] = sigma / mu
    return rel
