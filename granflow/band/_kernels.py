"""Numba kernels of the fluctuating band model. Private: call them through granflow.band.

Every parameter and all random state arrive as arguments (numba freezes globals), and each
simulated point owns its xoshiro256+ stream, so a point's result depends on its seed only,
never on which thread ran it or how its slips were split into calls.
Nodes are numbered node = j * n_r + i (column i, row j); row 0 is the bottom plate.
Every band starts at the split, the bottom cell of column `source`, and ends on the top row
or, where the lattice reaches the axis (`axis`: no inner cylinder), on column 0 at any
height: below the surface that band is a dome (see granflow.band.lattice).
"""

import numpy as np
from numba import njit
from numba.cpython.unsafe.numbers import trailing_zeros


@njit(cache=True, nogil=True, inline="always")
def _uniform(state):
    """Next double in [0, 1) from a xoshiro256+ state (4 x uint64, updated in place)."""
    s0 = state[0]
    s1 = state[1]
    s2 = state[2]
    s3 = state[3]
    result = s0 + s3
    t = s1 << np.uint64(17)
    s2 ^= s0
    s3 ^= s1
    s1 ^= s2
    s0 ^= s3
    s2 ^= t
    s3 = (s3 << np.uint64(45)) | (s3 >> np.uint64(19))
    state[0] = s0
    state[1] = s1
    state[2] = s2
    state[3] = s3
    return np.float64(result >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True, nogil=True)
def draw_weights(weights, scale, rng_state):
    """Fresh strengths everywhere: weight = U[0, 1) * mu_max * r^2 (H - h)."""
    for q in range(weights.shape[0]):
        weights[q] = _uniform(rng_state) * scale[q]


# Dijkstra runs on the lattice padded by PAD cells of infinite weight on every side, so that
# every cell has all its steps at fixed offsets (no edge lists to load, no bounds to test):
# a step into the margin costs inf and never improves a distance. Padded cell numbering:
# (j + PAD) * (n_r + 2 PAD) + i + PAD.
PAD = 2


@njit(cache=True, nogil=True, inline="always")
def _unpadded(cell, n_r):
    width = n_r + 2 * PAD
    j = cell // width
    return (j - PAD) * n_r + cell - j * width - PAD


# The queue is an 8-ary min-heap of (distance, cell) that holds each cell at most once:
# heap_pos[cell] is its slot (-1 if not in the heap) and an improved distance sifts the
# entry up. Against a lazy-deletion heap (an entry per improvement, stale ones skipped when
# popped) it has a third fewer pops and a smaller heap; 8 children per node measured a few
# per cent faster than 4 (a shallower heap).


@njit(cache=True, nogil=True, inline="always")
def _sift_up(heap_d, heap_n, heap_pos, k, d, cell):
    """Put (d, cell) at slot k or above, moving larger parents down."""
    while k > 0:
        parent = (k - 1) >> 3
        parent_d = heap_d[parent]
        if parent_d <= d:
            break
        parent_n = heap_n[parent]
        heap_d[k] = parent_d
        heap_n[k] = parent_n
        heap_pos[parent_n] = k
        k = parent
    heap_d[k] = d
    heap_n[k] = cell
    heap_pos[cell] = k


@njit(cache=True, nogil=True, inline="always")
def _pop(heap_d, heap_n, heap_pos, size):
    """Remove the top entry (read it before calling); returns the new size. The removed
    cell keeps a stale heap_pos: it is settled, and a settled cell is never improved."""
    size -= 1
    d = heap_d[size]
    cell = heap_n[size]
    k = 0
    while True:
        first = 8 * k + 1
        if first >= size:
            break
        best = first
        best_d = heap_d[first]
        for c in range(first + 1, min(first + 8, size)):
            if heap_d[c] < best_d:
                best_d = heap_d[c]
                best = c
        if best_d >= d:
            break
        best_n = heap_n[best]
        heap_d[k] = best_d
        heap_n[k] = best_n
        heap_pos[best_n] = k
        k = best
    heap_d[k] = d
    heap_n[k] = cell
    heap_pos[cell] = k
    return size


@njit(cache=True, nogil=True, inline="always")
def improving_steps(cell, d, wa, grid, dist, step_delta, step_half):
    """Bit k set where step k out of `cell` (distance d, weight wa) improves its
    neighbour's distance: found without a branch, since a step improves about one time in
    eight and a branch on it mispredicts (8 or 16 steps: one word)."""
    better = 0
    for k in range(step_delta.shape[0]):
        nb = cell + step_delta[k]
        better |= np.int64((d + (wa + grid[nb]) * step_half[k]) < dist[nb]) << k
    return better


@njit(cache=True, nogil=True, error_model="numpy")
def shortest_band(weights, n_r, n_h, source, axis, step_delta, step_half, grid, dist, pred,
                  heap_d, heap_n, heap_pos):
    """Dijkstra from the split (bottom cell of column `source`) to the nearest target: a
    top-row cell, or with `axis` a cell of column 0; returns it, padded.

    `grid` is the padded lattice (margin +inf), filled here from `weights`; step k moves by
    step_delta[k] padded cells and costs (w_a + w_b) * step_half[k]. dist and pred come
    out padded. Every target is an end, so the first one settled is the optimum and the
    search stops there.
    """
    width = n_r + 2 * PAD
    for j in range(n_h):
        row = (j + PAD) * width + PAD
        for i in range(n_r):
            grid[row + i] = weights[j * n_r + i]
    for q in range(dist.shape[0]):
        dist[q] = np.inf
        heap_pos[q] = -1
    start = PAD * width + PAD + source
    first_top = (n_h - 1 + PAD) * width
    dist[start] = 0.0
    pred[start] = -1
    heap_d[0] = 0.0
    heap_n[0] = start
    heap_pos[start] = 0
    size = 1
    while size > 0:
        d = heap_d[0]
        cell = heap_n[0]
        if cell >= first_top or (axis and cell % width == PAD):
            return cell
        size = _pop(heap_d, heap_n, heap_pos, size)
        wa = grid[cell]
        better = improving_steps(cell, d, wa, grid, dist, step_delta, step_half)
        while better:  # the improving steps, lowest bit first (the steps' order)
            k = trailing_zeros(better)
            better &= better - 1
            nb = cell + step_delta[k]
            nd = d + (wa + grid[nb]) * step_half[k]
            dist[nb] = nd
            pred[nb] = cell
            slot = heap_pos[nb]
            if slot < 0:
                slot = size
                size += 1
            _sift_up(heap_d, heap_n, heap_pos, slot, nd, nb)
    return -1


@njit(cache=True, nogil=True)
def trace_path(pred, end, n_r, path):
    """Write the band's nodes (unpadded), surface end first, into `path`, from the padded
    `pred` and `end`; returns their number."""
    n = 0
    cell = end
    while cell != -1:
        path[n] = _unpadded(cell, n_r)
        n += 1
        cell = pred[cell]
    return n


@njit(cache=True, nogil=True)
def _mark_band(path, n_path, n_r, side):
    """side = 1 on the band, with the cell a knight step jumps over, so that the band is an
    8-connected barrier that a 4-connected flood fill cannot cross."""
    for p in range(n_path):
        side[path[p]] = 1
    for p in range(n_path - 1):
        a = path[p]
        b = path[p + 1]
        ja = a // n_r
        ia = a - ja * n_r
        jb = b // n_r
        ib = b - jb * n_r
        if abs(jb - ja) == 2:
            side[(ja + (jb - ja) // 2) * n_r + ia] = 1
        elif abs(ib - ia) == 2:
            side[ja * n_r + ia + (ib - ia) // 2] = 1


@njit(cache=True, nogil=True)
def _rotating_side(path, n_path, n_r, n_h, source, axis, side, stack):
    """side[q]: 0 at rest, 1 on the band, 2 turning with the bottom inside the split and
    the inner cylinder (none on an axis lattice: the axis above a dome is at rest)."""
    for q in range(n_r * n_h):
        side[q] = 0
    _mark_band(path, n_path, n_r, side)
    top = 0
    for q in range(source + 1):  # the bottom inside the split, then the inner cylinder
        if side[q] == 0:
            side[q] = 2
            stack[top] = q
            top += 1
    for j in range(1, 0 if axis else n_h):
        q = j * n_r
        if side[q] == 0:
            side[q] = 2
            stack[top] = q
            top += 1
    while top > 0:
        top -= 1
        q = stack[top]
        j = q // n_r
        i = q - j * n_r
        for k in range(4):
            ii = i + (1 if k == 0 else (-1 if k == 1 else 0))
            jj = j + (1 if k == 2 else (-1 if k == 3 else 0))
            if ii < 0 or ii >= n_r or jj < 0 or jj >= n_h:
                continue
            nb = jj * n_r + ii
            if side[nb] == 0:
                side[nb] = 2
                stack[top] = nb
                top += 1


@njit(cache=True, nogil=True, inline="always")
def _renew(path, n_path, n_r, n_h, stamp, weights, scale, rng_state, born, now):
    """Fresh strengths on the band and its 8 next neighbours, each cell once (stamp's
    last entry is the slip counter); with a non-empty `born`, the slip `now` recorded as
    each renewed cell's birth."""
    counter = stamp[n_r * n_h] + 1
    stamp[n_r * n_h] = counter
    keep_births = born.shape[0] > 0
    for p in range(n_path):
        node = path[p]
        j = node // n_r
        i = node - j * n_r
        for jj in range(max(j - 1, 0), min(j + 2, n_h)):
            for ii in range(max(i - 1, 0), min(i + 2, n_r)):
                q = jj * n_r + ii
                if stamp[q] != counter:
                    stamp[q] = counter
                    weights[q] = _uniform(rng_state) * scale[q]
                    if keep_births:
                        born[q] = now


@njit(cache=True, nogil=True, inline="always")
def _end_index(node, n_r, n_h, axis):
    """The band's end: its surface column, or n_r for a dome (on the axis, below the top)."""
    if axis and node < (n_h - 1) * n_r:
        return n_r
    return node % n_r


@njit(cache=True, nogil=True, error_model="numpy")
def run_slips(n_slips, weights, scale, n_r, n_h, source, axis, step_delta, step_half,
              rng_state, stamp, grid, dist, pred, heap_d, heap_n, heap_pos, path, side, stack,
              end_counts, cost_sum, field_sum, record, with_field):
    """Advance the model by n_slips slips.

    Each slip: the least-cost band from the split to its end, then fresh strengths on the
    band and its 8 next neighbours. If `record`, the band's surface column is counted in
    end_counts (a dome, on an axis lattice, in end_counts[n_r]), its cost added to
    cost_sum[0], and (if with_field) each cell's side added to field_sum (1 turning, 1/2
    on the band, 0 at rest).
    `stamp` (n nodes + 1, last entry the slip counter) makes each cell renewed once per slip.
    """
    no_births = np.empty(0)  # the plain model keeps no renewal times
    for _ in range(n_slips):
        end = shortest_band(weights, n_r, n_h, source, axis, step_delta, step_half, grid,
                            dist, pred, heap_d, heap_n, heap_pos)
        n_path = trace_path(pred, end, n_r, path)
        if record:
            end_counts[_end_index(path[0], n_r, n_h, axis)] += 1
            cost_sum[0] += dist[end]
            if with_field:
                _rotating_side(path, n_path, n_r, n_h, source, axis, side, stack)
                for q in range(n_r * n_h):
                    if side[q] == 2:
                        field_sum[q] += 1.0
                    elif side[q] == 1:
                        field_sum[q] += 0.5
        _renew(path, n_path, n_r, n_h, stamp, weights, scale, rng_state, no_births, 0)


@njit(cache=True, nogil=True)
def run_blocks(n_blocks, first, block, weights, scale, n_r, n_h, source, axis, step_delta,
               step_half, rng_state, stamp, grid, dist, pred, heap_d, heap_n, heap_pos, path,
               side, stack, block_counts, block_costs, field_sum):
    """run_slips for blocks first .. first + n_blocks - 1 of `block` recorded slips each,
    every block into its own row of block_counts and block_costs: many blocks for one
    call from Python (each call needs the GIL, which the fits of other threads hold)."""
    for b in range(first, first + n_blocks):
        run_slips(block, weights, scale, n_r, n_h, source, axis, step_delta, step_half,
                  rng_state, stamp, grid, dist, pred, heap_d, heap_n, heap_pos, path, side,
                  stack, block_counts[b], block_costs[b], field_sum, True, False)


@njit(cache=True, nogil=True, error_model="numpy")
def run_aged_slips(n_slips, first_slip, base, scale, born, beta, tau_slips, weights,
                   n_r, n_h, source, axis, step_delta, step_half, rng_state,
                   stamp, grid, dist, pred, heap_d, heap_n, heap_pos, path, ends):
    """run_slips with ageing: a cell's strength grows as 1 + beta ln(1 + age / tau_slips)
    with its age, in slips, since it was last renewed (born). Slip s of this call is slip
    first_slip + s of the run; its band's surface column (n_r for a dome) goes to ends[s].
    With beta = 0 the weights are the drawn ones exactly and the slips are run_slips'."""
    n = n_r * n_h
    for s in range(n_slips):
        now = first_slip + s
        for q in range(n):
            weights[q] = base[q] * (1.0 + beta * np.log1p((now - born[q]) / tau_slips))
        end = shortest_band(weights, n_r, n_h, source, axis, step_delta, step_half, grid,
                            dist, pred, heap_d, heap_n, heap_pos)
        n_path = trace_path(pred, end, n_r, path)
        ends[s] = _end_index(path[0], n_r, n_h, axis)
        _renew(path, n_path, n_r, n_h, stamp, base, scale, rng_state, born, now)
