"""The PIV's radial response (granflow.fitting.response) against a Monte Carlo of what it
describes, its analytic limit, and the fit of mu_rel with the model passed through it."""

import dataclasses

import numpy as np

from granflow.fitting.mu_rel import DataNoise, ModelTable, fit_mu_rel
from granflow.fitting.response import RadialResponse

EDGES = np.linspace(57.0, 99.0, 43)


def rings(footprint: float, **over) -> RadialResponse:
    return RadialResponse(EDGES[:-1], EDGES[1:], 57.0, 99.0, **{
        "working_px": 0.25, "prefilter": 1.0, "d_bulk": 2.0, "footprint": footprint, **over})


def steep(r):
    """A profile with a steep zone at the outer wall and a kink inside."""
    return np.where(r < 90.0, 1.0 - 0.01 * (r - 57.0), 0.67 * np.exp(-(r - 90.0) / 3.0))


def monte_carlo(resp: RadialResponse, f, ring: int, n: int, rng) -> tuple[float, float]:
    """What the response means, drawn: a row uniform in the ring's rows, a point of a bead's
    disc at a uniform place (its radial offset chord-weighted), the working frame's blur;
    the bead's centre is where those put it, kept only inside the walls' reach (centres
    uniform over the gap). The mean of f at the kept centres, and its standard error."""
    lo, hi = (x[ring] for x in resp.rows())
    a = 0.5 * resp.footprint * resp.d_bulk
    row = rng.uniform(lo, hi, n)
    rad, ang = a * np.sqrt(rng.uniform(0, 1, n)), rng.uniform(0, 2 * np.pi, n)
    box = rng.uniform(-0.5, 0.5, n) * resp.working_px  # the block mean of one working px
    blur = box + rng.normal(0, resp.prefilter * resp.working_px, n)
    centre = row - rad * np.cos(ang) - blur
    keep = (centre >= resp.r_inner + a) & (centre <= resp.r_outer - a)
    values = f(centre[keep])
    return float(values.mean()), float(values.std() / np.sqrt(keep.sum()))


def test_the_response_is_what_it_describes_drawn_bead_by_bead():
    rng = np.random.default_rng(3)
    fine = np.linspace(57.0, 99.0, 8401)
    for footprint in (0.0, 1.0):
        resp = rings(footprint)
        read = resp.read(fine, steep(fine))
        for ring in (0, 20, 33, 39, 40, 41):  # the inner wall, the kink, the steep wall zone
            mc, err = monte_carlo(resp, steep, ring, 400_000, rng)
            assert abs(read[ring] - mc) < 4 * err + 2e-4, (footprint, ring, read[ring], mc)


def test_a_linear_profile_is_read_at_the_rings_rows_centre():
    fine = np.linspace(57.0, 99.0, 8401)
    resp = rings(1.0)
    lo, hi = resp.rows()
    read = resp.read(fine, 3.0 - 0.02 * fine)
    inside = slice(3, -3)  # beyond a bead and the blur from the walls
    assert np.allclose(read[inside], (3.0 - 0.02 * 0.5 * (lo + hi))[inside], atol=1e-6)
    # at the wall the beads' centres stay a bead's radius inside: the ring reads further in
    assert read[-1] > 3.0 - 0.02 * 0.5 * (lo[-1] + hi[-1]) + 1e-3
    assert hi[-1] < 99.0 and lo[0] > 57.0  # the rows by a wall's guard are not read


def test_the_matrix_reads_the_columns_profile_as_read_does():
    cols = np.arange(58.0, 99.0, 2.0)
    values = steep(cols)
    fine = np.linspace(57.0, 99.0, 8401)
    resp = rings(0.5)
    assert np.allclose(resp.matrix(cols) @ values,
                       resp.read(fine, np.interp(fine, cols, values)), atol=1e-9)
    assert np.allclose(resp.matrix(cols).sum(axis=1), 1.0)


def front_table(rng) -> ModelTable:
    """An analytic table: a steep zone at the outer wall whose width grows with mu_rel,
    noise of 1e-4 and batches of it (its correlation along r: none)."""
    mus = np.round(np.linspace(0.3, 1.6, 14), 6)
    r = np.arange(58.0, 99.0, 2.0)
    width = 2.0 + 4.0 * (mus - 0.3)
    omega = np.exp(-(99.0 - r[None, :]) / 30.0) - 0.9 * np.exp(
        -(99.0 - r[None, :]) / width[:, None])
    shape = (2, mus.size, r.size)
    batches = 1e-4 * rng.standard_normal((2, mus.size, 100, r.size))
    return ModelTable(50.0, mus, r, 2.0, np.broadcast_to(omega, shape).copy(),
                      np.full(shape, 1e-4), 20_000, 0, batches)


def test_a_profile_read_through_the_rings_gives_its_mu_rel_back_only_with_the_response():
    rng = np.random.default_rng(11)
    table = front_table(rng)
    truth = 0.7
    k = int(np.argmin(abs(table.mu_rel - truth)))
    assert table.mu_rel[k] == truth
    resp = rings(0.0)
    ring_r = 0.5 * (EDGES[:-1] + EDGES[1:])
    data = resp.matrix(table.r) @ table.omega_norm[0, k]  # what the PIV reads of it
    err = np.full(ring_r.size, 0.002)
    noise = DataNoise(measurement=err)
    kw = {"error_floor": 1e-3, "grain_sampling": 0.0}
    with_r = fit_mu_rel(ring_r, data, noise, table, response=resp, **kw)
    without = fit_mu_rel(ring_r, data, noise, table, **kw)
    assert with_r.ci_low <= truth <= with_r.ci_high
    assert abs(with_r.value - truth) < 0.1 * (with_r.ci_high - with_r.ci_low)
    assert with_r.chi2_min < 0.1 * without.chi2_min  # the response is what the data show
    # a response of wider beads reads the same data as another mu_rel
    wide = fit_mu_rel(ring_r, data, noise, table,
                      response=dataclasses.replace(resp, footprint=2.0), **kw)
    assert abs(wide.value - truth) > abs(with_r.value - truth)


def test_a_scale_error_common_to_all_rings_is_carried_as_one():
    """A PIV profile measured at a scale off by its stated error: every ring reads the flow
    at r (1 + eps). Carried as one error common to all rings (DataNoise.systematic), the
    interval holds the truth and is narrower than with the same error taken independently
    per ring, which the fit cannot tell from noise."""
    rng = np.random.default_rng(12)
    table = front_table(rng)
    truth, eps = 0.7, 0.004
    k = int(np.argmin(abs(table.mu_rel - truth)))
    resp = rings(0.0)
    ring_r = 0.5 * (EDGES[:-1] + EDGES[1:])
    fine = np.linspace(57.0, 99.0, 8401)
    flow = np.interp(fine, table.r, table.omega_norm[0, k])
    data = resp.read(fine, np.interp(fine * (1 + eps), fine, flow))
    stat = np.full(ring_r.size, 0.002)
    common = ring_r * eps * np.abs(np.gradient(resp.read(fine, flow), ring_r))
    kw = {"error_floor": 1e-3, "grain_sampling": 0.0, "response": resp}
    one = fit_mu_rel(ring_r, data, DataNoise(measurement=stat, systematic=common), table, **kw)
    each = fit_mu_rel(ring_r, data, DataNoise(measurement=np.hypot(stat, common)), table, **kw)
    assert one.ci95_low <= truth <= one.ci95_high
    assert one.chi2_min / one.dof < 1.0
    assert one.ci_high - one.ci_low < 0.8 * (each.ci_high - each.ci_low)
