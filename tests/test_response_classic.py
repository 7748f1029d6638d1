"""The PIV's radial response (granflow.fitting.response) in the classic cell: one wall, no
inner cylinder, the rings starting AXIS_STOP_D beads off the axis. Its rows against the
rows granflow.piv's sampler keeps, its reading against a bead-by-bead Monte Carlo, and a
linear profile read at the first ring's rows' centre (grains inside the rings' start, no
wall there)."""

import numpy as np
import pytest
from scipy.special import erf
from test_response import monte_carlo

from granflow.fitting.response import RadialResponse
from granflow.piv.geometry import AXIS_STOP_D
from granflow.piv.polar import Calibration, PolarSampler

D_BULK, R_OUTER = 2.0, 105.0
START = AXIS_STOP_D * D_BULK


def classic(footprint: float, **over) -> RadialResponse:
    edges = np.arange(START, R_OUTER + 0.5, 1.0)
    return RadialResponse(edges[:-1], edges[1:], 0.0, R_OUTER, **{
        "working_px": 0.25, "prefilter": 1.0, "d_bulk": D_BULK, "footprint": footprint,
        **over})


def zone(r):
    """A classic surface profile: the disc at 1 out to a deep, wide erf zone."""
    return 0.5 * (1.0 + erf((40.0 - r) / 15.0))


@pytest.mark.parametrize("r_inner, mm_per_px", [(0.0, 0.25), (0.0, 0.2), (57.0, 0.25)])
def test_the_response_keeps_the_rows_the_sampler_keeps(r_inner, mm_per_px):
    """Each ring read as the sampler reads it: the mean radius of its kept rows (a linear
    profile's reading), to within half a row (the response's rows are a continuum, the
    sampler's discrete). Without an inner cylinder the sampler keeps a wall's guard from
    the rings' start; a response guarding from the axis would put the first ring's rows
    1.5 rows further in."""
    start = r_inner if r_inner > 0 else START
    size = int(2 * (R_OUTER + 2) / mm_per_px)
    cal = Calibration((size / 2 - 0.5, size / 2 - 0.5), mm_per_px, "test")
    sampler = PolarSampler((size, size), cal, r_inner=start, r_outer=R_OUTER, ring_width=1.0,
                           margin=0.0, d_bulk=D_BULK, samples_per_grain=8.0, prefilter=1.0)
    edges = sampler.ring_edges
    resp = RadialResponse(edges[:-1], edges[1:], r_inner, R_OUTER, sampler.mm_per_px_work,
                          1.0, D_BULK)
    rows = np.array([sampler.row_r[a:b].mean() for a, b in
                     zip(sampler.ring_start[:-1], sampler.ring_start[1:], strict=True)])
    spacing = float(np.diff(sampler.row_r).min())
    fine = np.linspace(0.0, R_OUTER, 21001)
    read = resp.read(fine, fine)  # omega = r: the ring reads its rows' mean radius
    assert np.all(np.abs(read - rows) < 0.5 * spacing), np.abs(read - rows).max()


def test_the_one_wall_response_is_what_it_describes_drawn_bead_by_bead():
    rng = np.random.default_rng(5)
    fine = np.linspace(0.0, R_OUTER, 21001)
    for footprint in (0.0, 1.0):
        resp = classic(footprint)
        read = resp.read(fine, zone(fine))
        # the rings' start (beads inside it too), the zone's middle, the outer wall
        for ring in (0, 1, 24, 60, 87, 88):
            mc, err = monte_carlo(resp, zone, ring, 400_000, rng)
            assert abs(read[ring] - mc) < 4 * err + 2e-4, (footprint, ring, read[ring], mc)


def test_the_first_ring_reads_at_its_rows_centre_with_no_wall_there():
    """At the paper cell's inner wall the beads' centres stay a radius outside it and the
    wall ring reads further out; at the classic cell's rings' start there is no wall: grains
    lie on both sides, and a linear profile is read at the rows' centre, whole beads or
    not."""
    fine = np.linspace(0.0, R_OUTER, 21001)
    for footprint in (0.0, 1.0, 2.0):
        resp = classic(footprint)
        lo, hi = resp.rows()
        read = resp.read(fine, 3.0 - 0.02 * fine)
        assert lo[0] > START  # the sampler's guard from the rings' start
        assert read[0] == pytest.approx(3.0 - 0.02 * 0.5 * (lo[0] + hi[0]), abs=1e-6)
        if footprint:  # the outer wall still keeps the beads a radius inside
            assert read[-1] > 3.0 - 0.02 * 0.5 * (lo[-1] + hi[-1]) + 1e-3
