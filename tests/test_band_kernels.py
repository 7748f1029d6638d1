"""The compiled kernels against slow references: scipy's Dijkstra and plain numpy."""

import numpy as np
import pytest

from granflow.band import Lattice, _kernels, minimum_band, profile_from_counts, stream_state
from granflow.band.reference import ReferenceBand
from granflow.errors import InputError


def _random_lattice(rng, neighbours):
    return Lattice(57.0, 99.0, rng.uniform(8, 120), rng.uniform(1.5, 9.0),
                   rng.uniform(0.2, 1.6), neighbours)


@pytest.mark.parametrize("neighbours", [8, 16])
def test_path_and_cost_match_scipy_dijkstra(rng, neighbours):
    for _ in range(40):
        lat = _random_lattice(rng, neighbours)
        weights = rng.random(lat.n_nodes) * lat.mu_max * lat.geometry
        band = minimum_band(lat, weights)
        nodes, cost = ReferenceBand(lat).shortest(weights)
        np.testing.assert_array_equal(band.rows * lat.n_r + band.columns, nodes)
        assert band.cost == pytest.approx(cost, rel=1e-12)


@pytest.mark.parametrize("neighbours", [8, 16])
def test_band_is_a_lattice_path_whose_steps_add_up_to_its_cost(rng, neighbours):
    lat = _random_lattice(rng, neighbours)
    weights = rng.random(lat.n_nodes) * lat.mu_max * lat.geometry
    band = minimum_band(lat, weights)
    assert (band.columns[0], band.rows[0]) == (lat.n_r - 1, 0)  # split corner
    assert band.rows[-1] == lat.n_h - 1  # ends at the surface
    di, dj = np.diff(band.columns), np.diff(band.rows)
    allowed = set(zip(*lat.steps[:2], strict=True))
    assert all((a, b) in allowed for a, b in zip(di, dj, strict=True))
    w = weights.reshape(lat.n_h, lat.n_r)[band.rows, band.columns]
    steps = np.hypot(di * lat.dr, dj * lat.dh)
    assert band.cost == pytest.approx(np.sum(0.5 * (w[:-1] + w[1:]) * steps), rel=1e-12)


def test_minimum_band_validates_weights():
    lat = Lattice(57.0, 99.0, 40.0, 4.0, 1.0)
    with pytest.raises(InputError, match="shape"):
        minimum_band(lat, np.ones(3))
    with pytest.raises(InputError, match="non-negative"):
        minimum_band(lat, -np.ones(lat.n_nodes))


def test_uniform_stream_has_the_moments_of_u01():
    n = 400_000
    out, scale = np.empty(n), np.ones(n)
    _kernels.draw_weights(out, scale, stream_state(7))
    assert out.min() >= 0.0 and out.max() < 1.0
    # mean 1/2 and variance 1/12, within 5 standard errors of each estimate
    assert abs(out.mean() - 0.5) < 5 * np.sqrt(1 / 12 / n)
    assert abs(out.var() - 1 / 12) < 5 * np.sqrt(1 / 180 / n)
    lag1 = np.corrcoef(out[:-1], out[1:])[0, 1]
    assert abs(lag1) < 5 / np.sqrt(n)


def test_different_seeds_give_different_streams():
    a, b = np.empty(100), np.empty(100)
    _kernels.draw_weights(a, np.ones(100), stream_state(1))
    _kernels.draw_weights(b, np.ones(100), stream_state(2))
    assert not np.array_equal(a, b)


def test_profile_from_counts_against_a_plain_loop(rng):
    counts = rng.integers(0, 50, size=17)
    naive = [(counts[k + 1:].sum() + 0.5 * counts[k]) / counts.sum() for k in range(17)]
    np.testing.assert_allclose(profile_from_counts(counts), naive, rtol=1e-14)
