"""Where a slip of the band model goes (paper cell, l = 2 mm, H = 80 mm, mu_rel = 0.8):
what one slip's Dijkstra does (cells settled, steps relaxed, distances improved, heap
entries), and the CPU time of its parts, one thread: the lattice filled and reset, the
relaxations alone (replayed in the order the search settled the cells, without the heap),
the heap (the search less those two), the band traced and renewed (the slip less the search).

    python band_breakdown.py
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros

from granflow.band import Lattice
from granflow.band import _kernels as K
from granflow.band.model import _Workspace

SLIPS = 3000


@njit(cache=True)
def _record(n, weights, scale, n_r, n_h, source, axis, step_delta, step_half, rng_state, stamp,
            grid, dist, pred, heap_d, heap_n, heap_pos, path, grids, order, n_settled, counts):
    """n slips; each slip's padded lattice into grids[s], the cells it settled, in order,
    into order[s]; counts[0]: cells settled."""
    no_births = np.empty(0)
    for s in range(n):
        end = K.shortest_band(weights, n_r, n_h, source, axis, step_delta, step_half, grid,
                              dist, pred, heap_d, heap_n, heap_pos)
        grids[s] = grid
        # the settled cells are those with a distance below the end's, in distance order
        # (the same order as the heap's: distances are distinct)
        below = np.flatnonzero(dist < dist[end])
        settled = below[np.argsort(dist[below], kind="stable")]
        n_settled[s] = settled.size
        order[s, :settled.size] = settled
        counts[0] += settled.size
        n_path = K.trace_path(pred, end, n_r, path)
        K._renew(path, n_path, n_r, n_h, stamp, weights, scale, rng_state, no_births, 0)


@njit(cache=True)
def _fill(n, weights, n_r, n_h, grid, dist, heap_pos, with_grid):
    """The search's set-up alone: the padded lattice filled (if with_grid), distances and
    slots reset."""
    width = n_r + 2 * K.PAD
    for _ in range(n):
        for j in range(n_h if with_grid else 0):
            row = (j + K.PAD) * width + K.PAD
            for i in range(n_r):
                grid[row + i] = weights[j * n_r + i]
        for q in range(dist.shape[0]):
            dist[q] = np.inf
            heap_pos[q] = -1


@njit(cache=True)
def _relax(grids, order, n_settled, start, step_delta, step_half, dist, pred, counts):
    """The relaxations alone: each recorded slip's settled cells in their order, every step
    out of them tried and the improved distances written, no heap."""
    for s in range(grids.shape[0]):
        grid = grids[s]
        for q in range(dist.shape[0]):
            dist[q] = np.inf
        dist[start] = 0.0
        for p in range(n_settled[s]):
            cell = order[s, p]
            d = dist[cell]
            wa = grid[cell]
            better = K.improving_steps(cell, d, wa, grid, dist, step_delta, step_half)
            while better:
                k = trailing_zeros(better)
                better &= better - 1
                nb = cell + step_delta[k]
                dist[nb] = d + (wa + grid[nb]) * step_half[k]
                pred[nb] = cell
                counts[0] += 1


@njit(cache=True)
def _search(grids, source, n_r, n_h, axis, step_delta, step_half, grid, dist, pred, heap_d,
            heap_n, heap_pos, inner):
    """The whole search of each recorded slip."""
    for s in range(grids.shape[0]):
        _unpad(grids[s], n_r, n_h, inner)
        K.shortest_band(inner, n_r, n_h, source, axis, step_delta, step_half, grid, dist, pred,
                        heap_d, heap_n, heap_pos)


@njit(cache=True)
def _unpack(grids, n_r, n_h, out):
    """_search's copy of each recorded lattice out of its padding, alone."""
    for s in range(grids.shape[0]):
        _unpad(grids[s], n_r, n_h, out)


@njit(cache=True)
def _unpad(g, n_r, n_h, out):
    """One recorded lattice `g` copied out of its padding into `out` (n_h x n_r)."""
    width = n_r + 2 * K.PAD
    for j in range(n_h):
        for i in range(n_r):
            out[j * n_r + i] = g[(j + K.PAD) * width + i + K.PAD]


def cpu_us(fn, *args, repeats=5):
    """Fewest CPU microseconds per slip over `repeats` runs (after one that compiles)."""
    fn(*args)
    best = np.inf
    for _ in range(repeats):
        t = time.thread_time()
        fn(*args)
        best = min(best, time.thread_time() - t)
    return best / SLIPS * 1e6


def breakdown(neighbours: int) -> None:
    lat = Lattice(57.0, 99.0, 80.0, 2.0, 0.8, neighbours)
    ws = _Workspace.started(lat, 1, 1000)
    n_padded = ws.grid.size
    grids = np.empty((SLIPS, n_padded))
    order = np.zeros((SLIPS, lat.n_nodes), np.int64)
    n_settled = np.zeros(SLIPS, np.int64)
    counts = np.zeros(4, np.int64)
    arrays = ws.dijkstra_arrays()
    state = (ws.weights.copy(), ws.rng_state.copy(), ws.stamp.copy())
    _record(SLIPS, ws.weights, ws.scale, lat.n_r, lat.n_h, *arrays, grids, order, n_settled,
            counts)
    improved = np.zeros(1, np.int64)
    width = lat.n_r + 2 * K.PAD
    start = K.PAD * width + K.PAD + lat.source
    _relax(grids, order, n_settled, start, ws.step_delta, ws.step_half, ws.dist, ws.pred,
           improved)
    per_slip = counts[0] / SLIPS
    print(f"{neighbours} neighbours, {lat.n_nodes} cells: per slip {per_slip:.0f} settled, "
          f"{per_slip * ws.step_delta.size:.0f} steps relaxed, {improved[0] / SLIPS:.0f} "
          "distances improved")

    def slips():
        ws.weights[:], ws.rng_state[:], ws.stamp[:] = state
        ws.run(SLIPS, np.zeros(lat.n_ends, np.int64), np.zeros(1), np.zeros(1), True, False)

    inner = np.empty(lat.n_nodes)
    slip = cpu_us(slips)
    search = cpu_us(_search, grids, lat.source, lat.n_r, lat.n_h, lat.axis, ws.step_delta,
                    ws.step_half, ws.grid, ws.dist, ws.pred, ws.heap_d, ws.heap_n, ws.heap_pos,
                    inner) - cpu_us(_unpack, grids, lat.n_r, lat.n_h, inner)
    fill = cpu_us(_fill, SLIPS, ws.weights, lat.n_r, lat.n_h, ws.grid, ws.dist, ws.heap_pos,
                  True)
    reset = cpu_us(_fill, SLIPS, ws.weights, lat.n_r, lat.n_h, ws.grid, ws.dist, ws.heap_pos,
                   False)  # _relax's own reset
    relax = cpu_us(_relax, grids, order, n_settled, start, ws.step_delta, ws.step_half,
                   ws.dist, ws.pred, improved) - reset
    rows = (("slip", slip), ("  search", search), ("    fill and reset", fill),
            ("    relaxations", relax), ("    heap (search less the two)", search - fill - relax),
            ("  trace and renewal (slip less search)", slip - search))
    for label, us in rows:
        print(f"  {label:40s} {us:6.1f} us  {100 * us / slip:4.0f} %")


if __name__ == "__main__":
    for nb in (16, 8):
        breakdown(nb)
