"""Whole slips of the compiled model, one at a time, against scipy's Dijkstra and a numpy
renewal: the band of every slip and the cells it renews."""

import numpy as np
import pytest

from granflow.band import Lattice
from granflow.band.model import _Workspace
from granflow.band.reference import ReferenceBand


def _renewed_by(lat, nodes):
    """The band's cells and their 8 next neighbours (numpy, as reference_slips renews)."""
    j, i = np.divmod(nodes, lat.n_r)
    out = np.zeros((lat.n_h, lat.n_r), dtype=bool)
    for dj in (-1, 0, 1):
        for di in (-1, 0, 1):
            ok = (j + dj >= 0) & (j + dj < lat.n_h) & (i + di >= 0) & (i + di < lat.n_r)
            out[j[ok] + dj, i[ok] + di] = True
    return out.ravel()


@pytest.mark.parametrize(("neighbours", "fill_height", "cell_size", "mu_rel", "seed"), [
    (16, 80.0, 2.0, 0.8, 1),  # the paper cell of the speed benchmark
    (8, 80.0, 2.0, 0.8, 2),
    (16, 20.0, 3.0, 0.4, 3),  # shallow, slippery walls: the outer wall
    (16, 140.0, 4.0, 0.4, 4),  # deep: the inner route
    (8, 45.0, 1.5, 1.3, 5),
    (16, 9.0, 2.5, 1.0, 6),  # a lattice of few rows, most cells next to the margin
])
def test_every_slip_takes_scipys_band_and_renews_its_neighbourhood(
        neighbours, fill_height, cell_size, mu_rel, seed):
    lat = Lattice(57.0, 99.0, fill_height, cell_size, mu_rel, neighbours)
    ws = _Workspace.started(lat, seed, 50)
    ref = ReferenceBand(lat)
    counts, cost = np.zeros(lat.n_r, np.int64), np.zeros(1)
    for _ in range(60):
        before = ws.weights.copy()
        nodes, ref_cost = ref.shortest(before)
        counts[:], cost[:] = 0, 0.0
        ws.run(1, counts, cost, np.zeros(1), True, False)
        assert np.flatnonzero(counts).tolist() == [nodes[-1] % lat.n_r]
        assert cost[0] == pytest.approx(ref_cost, rel=1e-12)
        # fresh draws exactly on the reference band's neighbourhood, nothing else touched
        np.testing.assert_array_equal(ws.weights != before, _renewed_by(lat, nodes))
