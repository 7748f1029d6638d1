"""The stochastic model over fixed seeds; tolerances come from its own batch-means errors."""

import numpy as np
import pytest

from granflow.band import Lattice, profile_from_counts, simulate_point
from granflow.band.reference import reference_slips

Z = 4.0  # standard errors allowed before a difference counts as real


def _run(mu_rel, fill_height, slips=10_000, seed=11, cell_size=2.0, neighbours=16):
    lat = Lattice(57.0, 99.0, fill_height, cell_size, mu_rel, neighbours)
    return simulate_point(lat, slips=slips, transient=1000, batches=20, seed=seed)


def _at(res, r):
    k = int(np.argmin(abs(res.lattice.r - r)))
    return res.omega_norm[k], res.omega_norm_err[k]


def test_shallow_and_slippery_walls_the_outer_wall_carries_the_flow():
    res = _run(0.4, 20.0)
    inner, outer, bulk = res.zone_fraction
    assert outer - Z * res.zone_fraction_err[1] > 0.4
    assert np.argmax(res.end_distribution) == res.lattice.n_r - 1  # most bands end there
    w, err = _at(res, 85.0)  # all of the surface inside R_o - 14 mm turns
    assert w - Z * err > 0.95


def test_far_above_h_star_the_inner_route_wins():
    res = _run(0.4, 140.0)
    inner, outer, bulk = res.zone_fraction
    assert inner - Z * res.zone_fraction_err[0] > 0.5
    assert outer + Z * res.zone_fraction_err[1] < 0.01
    w, err = _at(res, 75.0)  # the surface beyond the inner wall zone is at rest
    assert w + Z * err < 0.05


def test_rough_walls_give_a_wide_bulk_zone_moving_inward_with_h():
    runs = {h: _run(1.0, h) for h in (30.0, 40.0, 50.0, 60.0)}
    res40 = runs[40.0]
    assert res40.zone_fraction[2] - Z * res40.zone_fraction_err[2] > 0.9
    # wide: the band ends spread over many columns, not one
    assert np.count_nonzero(res40.end_distribution > 0.02) >= 8
    centres = [(runs[h].bulk_centre, runs[h].bulk_centre_err) for h in sorted(runs)]
    for (c1, e1), (c2, e2) in zip(centres[:-1], centres[1:], strict=True):
        assert c1 - c2 > Z * np.hypot(e1, e2)


def test_batch_means_error_matches_the_spread_between_independent_seeds():
    runs = [_run(0.8, 60.0, slips=4000, seed=s) for s in range(12)]
    omega = np.array([r.omega_norm for r in runs])
    err = np.array([r.omega_norm_err for r in runs])
    keep = err.mean(axis=0) > 0.003  # columns that fluctuate at all
    z = (omega[:, keep] - omega[:, keep].mean(axis=0)) / err[:, keep]
    ratio = z.var() * len(runs) / (len(runs) - 1)
    # an honest error gives ratio ~ 1; its own scatter (19 dof per batch estimate, 12 seeds)
    # stays well inside [0.6, 1.6]
    assert 0.6 < ratio < 1.6


@pytest.mark.parametrize("neighbours", [8, 16])
def test_compiled_model_agrees_with_the_scipy_reference_in_distribution(neighbours):
    lat = Lattice(57.0, 99.0, 40.0, 4.0, 0.9, neighbours)
    fast = simulate_point(lat, slips=40_000, transient=500, batches=20, seed=5)
    ends = reference_slips(lat, 4500, seed=5)[500:]
    counts = np.zeros((20, lat.n_r))
    for b, chunk in enumerate(np.array_split(ends, 20)):
        counts[b] = np.bincount(chunk, minlength=lat.n_r)
    per_batch = profile_from_counts(counts)
    ref, ref_err = per_batch.mean(axis=0), per_batch.std(axis=0, ddof=1) / np.sqrt(20)
    tol = Z * np.hypot(fast.omega_norm_err, ref_err) + 1e-9
    assert np.all(abs(fast.omega_norm - ref) <= tol)


def test_chunking_the_slips_does_not_change_the_result():
    lat = Lattice(57.0, 99.0, 30.0, 3.0, 0.8)
    runs = [simulate_point(lat, slips=3000, transient=100, batches=4, seed=2, chunk=c)
            for c in (7, 2000)]
    np.testing.assert_array_equal(runs[0].omega_norm, runs[1].omega_norm)
    assert runs[0].dissipation == runs[1].dissipation
