"""The continuum minimum of Eq. 1: reference values, a slow independent minimiser, and the
families' consistency."""

import numpy as np
import pytest
from scipy.optimize import minimize

from granflow.band.cell import Cell
from granflow.band.variational import FAMILIES, Variational, band_from, bulk_band

CELL = Cell(57.0, 99.0)


@pytest.mark.parametrize(("fill_height", "r_c"), [(30, 94.2), (50, 84.2), (70, 59.1)])
def test_bulk_band_reproduces_the_reference_surface_positions(fill_height, r_c):
    assert bulk_band(CELL, fill_height).r_c == pytest.approx(r_c, abs=0.5)


def _checked(cost_and_gradient, x):
    """cost_and_gradient, after its gradient at x is checked against central differences
    (a wrong gradient would stop the minimiser short of the minimum)."""
    _, grad = cost_and_gradient(x)
    step = 1e-6 * np.maximum(1.0, np.abs(x))
    numeric = np.array([(cost_and_gradient(x + dx)[0] - cost_and_gradient(x - dx)[0])
                        / (2 * dx[k]) for k, dx in enumerate(np.diag(step))])
    assert np.allclose(grad, numeric, rtol=1e-5, atol=1e-6 * np.abs(numeric).max())
    return cost_and_gradient


def _slow_reference(cell, fill_height, r_start, h_start, n):
    """The same discretised Eq. 1 minimised by L-BFGS-B from several starts (its gradient
    written out, and checked against differences)."""
    h = np.linspace(h_start, fill_height, n + 1)
    g = fill_height - 0.5 * (h[:-1] + h[1:])
    dh = h[1] - h[0]

    def cost(free):
        r = np.concatenate(([r_start], free))
        d = np.diff(r)
        m = 0.5 * (r[:-1] + r[1:])
        length = np.hypot(d, dh)
        # each segment's m^2 g L, differentiated in its two ends
        along, across = m * g * length, m * m * g * d / length
        grad = np.zeros(n + 1)
        grad[:-1] += along - across
        grad[1:] += along + across
        return np.sum(m * m * g * length), grad[1:]

    best = None
    for r_end in np.linspace(cell.r_inner, cell.r_outer, 6):
        start = np.linspace(r_start, r_end, n + 1)[1:]
        res = minimize(_checked(cost, start), start, jac=True, method="L-BFGS-B",
                       bounds=[(cell.r_inner, cell.r_outer)] * n,
                       options={"maxiter": 50000, "ftol": 1e-15, "gtol": 1e-9})
        if best is None or res.fun < best.fun:
            best = res
    return best.fun, best.x[-1]


@pytest.mark.parametrize(("fill_height", "r_start", "h_start"),
                         [(40, 99.0, 0.0), (60, 99.0, 20.0), (90, 57.0, 30.0), (50, 80.0, 0.0)])
def test_newton_minimum_matches_a_slow_reference(fill_height, r_start, h_start):
    band = band_from(CELL, fill_height, r_start, h_start, n=40)
    cost, r_c = _slow_reference(CELL, fill_height, r_start, h_start, 40)
    assert band.cost <= cost * (1 + 1e-7)
    assert band.r_c == pytest.approx(r_c, abs=0.05)


def test_band_meets_the_surface_vertically():
    band = bulk_band(CELL, 50, n=400)
    slope = (band.r[-1] - band.r[-2]) / (band.h[-1] - band.h[-2])
    assert abs(slope) < 0.05


def test_wall_crossover_is_h_star():
    """Bisect the fill height where the cheapest family at small mu_rel changes from the
    outer wall to the inner route (mixed paths included)."""
    lo, hi = 60.0, 100.0
    assert Variational.at(CELL, lo, n=80).winner(0.5)[0] == "outer"
    assert Variational.at(CELL, hi, n=80).winner(0.5)[0] == "inner"
    while hi - lo > 0.05:
        mid = 0.5 * (lo + hi)
        if Variational.at(CELL, mid, n=80).winner(0.5)[0] == "outer":
            lo = mid
        else:
            hi = mid
    assert 0.5 * (lo + hi) == pytest.approx(79.9, abs=0.2)
    assert CELL.h_star == pytest.approx(79.9, abs=0.05)


@pytest.mark.parametrize("fill_height", [20, 50, 80, 120])
def test_mixed_families_are_bounded_by_the_pure_ones(fill_height):
    var = Variational.at(CELL, fill_height, n=100)
    for mu in (0.5, 0.8, 1.0, 1.3):
        costs = var.costs(mu)
        assert set(costs) == set(FAMILIES)
        # departing at once is the bulk band; departing at the top nearly the wall route
        assert costs["mixed_outer"] <= costs["bulk"] * (1 + 1e-9)
        assert costs["mixed_bottom"] <= costs["bulk"] * (1 + 1e-9)
        assert costs["mixed_outer"] <= costs["outer"] * 1.05
        assert costs["mixed_inner"] <= costs["inner"] * 1.05
        if mu >= 1.0:  # walls no cheaper than grains: following one never pays
            assert var.winner(mu)[0] == "bulk"


def test_threshold_falls_with_depth():
    stars = [Variational.at(CELL, h, n=100).mu_rel_star for h in (20, 40, 60, 80)]
    assert np.all(np.diff(stars) < 0)
    assert 0.7 < stars[2] < 1.0  # the paper: the bulk band needs mu_rel of about 0.8 or more


# the classic cell: the split inside, no inner cylinder (Fenistein and van Hecke's geometry)
CLASSIC = Cell(0.0, 99.0, r_split=70.0)


def _exact_segments(a, b, c, d, fill_height):
    """Eq. 1 along straight segments from (a = r, c = h) to (b, d), integrated exactly; and
    its derivatives in a, b, c and d, segment by segment."""
    dr, dh = b - a, d - c
    g0 = fill_height - c
    p, q = a * a + a * dr + dr * dr / 3, a * a / 2 + 2 * a * dr / 3 + dr * dr / 4
    integral = g0 * p - dh * q
    length = np.hypot(dr, dh)
    # the integral's partial derivatives in a (dr held), dr, g0 and dh
    i_a = g0 * (2 * a + dr) - dh * (a + 2 * dr / 3)
    i_dr = g0 * (a + 2 * dr / 3) - dh * (2 * a / 3 + dr / 2)
    d_dr = i_dr * length + integral * dr / length
    d_dh = -q * length + integral * dh / length
    return (np.sum(integral * length),
            (i_a * length - d_dr, d_dr, -p * length - d_dh, d_dh))


def _on_ends(n, first, second):
    """The derivatives in the free ends of n segments (the first start is fixed), from those
    in each segment's start and end."""
    grad = np.zeros(n + 1)
    grad[:-1] += first
    grad[1:] += second
    return grad[1:]


def _direct_classic(cell, fill_height, n=60):
    """An independent minimum of Eq. 1 from the split: (cost, R_c, dome height). Surface
    bands as r(h), domes as h(r), both integrated exactly along straight segments,
    L-BFGS-B with a numerical gradient from several starts."""
    rs, h_ = cell.split, fill_height
    heights = np.linspace(0.0, h_, n + 1)

    def surface(free):
        r = np.concatenate(([rs], free))
        cost, (d_a, d_b, _, _) = _exact_segments(r[:-1], r[1:], heights[:-1], heights[1:], h_)
        return cost, _on_ends(n, d_a, d_b)

    radii = np.linspace(rs, 0.0, n + 1)

    def dome(free):
        h = np.concatenate(([0.0], free))
        cost, (_, _, d_c, d_d) = _exact_segments(radii[:-1], radii[1:], h[:-1], h[1:], h_)
        return cost, _on_ends(n, d_c, d_d)

    def minimum(cost, start, bounds):
        return minimize(_checked(cost, start), start, jac=True, method="L-BFGS-B",
                        bounds=[bounds] * n,
                        options={"maxiter": 50000, "ftol": 1e-15, "gtol": 1e-9})

    best_surface = min((minimum(surface, np.linspace(rs, r_end, n + 1)[1:], (0.0, cell.r_outer))
                        for r_end in np.linspace(0.3, 0.9, 4) * rs), key=lambda res: res.fun)
    domes = [minimum(dome, top * (1 - radii[1:] / rs), (0.0, h_))
             for top in np.linspace(0.2, 0.8, 4) * h_]
    domes = [res for res in domes if res.x.max() < h_ * (1 - 1e-6)]
    best_dome = min(domes, key=lambda res: res.fun) if domes else None
    if best_dome is not None and best_dome.fun < best_surface.fun:
        return best_dome.fun, 0.0, best_dome.x[-1]
    return best_surface.fun, best_surface.x[-1], None


@pytest.mark.parametrize("fill_height", [20.0, 35.0, 55.0, 70.0])
def test_classic_cell_minimum_matches_a_direct_minimisation(fill_height):
    var = Variational.at(CLASSIC, fill_height)
    name, r_c = var.winner(1.0)
    cost = var.evaluate(1.0)[name][0]
    ref_cost, ref_r_c, ref_dome = _direct_classic(CLASSIC, fill_height)
    assert cost == pytest.approx(ref_cost, rel=2e-3)
    if ref_dome is None:  # the band reaches the surface
        assert name == "bulk" and r_c == pytest.approx(ref_r_c, abs=0.5)
    else:
        assert name == "dome" and var.dome.dome_height == pytest.approx(ref_dome, abs=1.0)


def test_the_classic_cell_closes_into_a_dome_between_shallow_and_deep_fills():
    shallow, deep = Variational.at(CLASSIC, 40.0), Variational.at(CLASSIC, 60.0)
    assert shallow.dome is None and shallow.winner(1.0)[0] == "bulk"
    assert deep.winner(1.0)[0] == "dome" and 0 < deep.dome.dome_height < 60.0
    # the dome is at most the surface band's cost, and the surface band there runs into
    # the axis: its cost, integrated exactly, is no cheaper than the resolved dome
    assert deep.dome.cost <= deep.bulk.cost


def test_split_at_the_outer_wall_is_the_paper_cell():
    paper = Cell(57.0, 99.0, r_split=99.0)
    for fill_height in (30.0, 90.0):
        a, b = Variational.at(CELL, fill_height), Variational.at(paper, fill_height)
        assert a.evaluate(0.8) == b.evaluate(0.8)
    assert paper.h_star == CELL.h_star
