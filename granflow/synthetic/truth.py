"""The ground truth of a synthetic recording, averaged as a PIV ring sees it.

`granflow synth` stores, on a fine radial grid, the grain-weighted true omega and its weight
density (docs/piv.md); a ring's truth is their weighted average over the ring. Shared by
synth, the piv stage's figure, the tests and the benchmarks.
"""

import numpy as np


def ring_truth(truth_r, truth_omega, truth_weight, edges) -> np.ndarray:
    """The weighted true omega over each ring [edges[k], edges[k + 1])."""
    out = np.full(len(edges) - 1, np.nan)
    ok = truth_weight > 0
    for k in range(len(edges) - 1):
        sel = ok & (truth_r >= edges[k]) & (truth_r < edges[k + 1])
        if sel.any():
            out[k] = np.sum(truth_omega[sel] * truth_weight[sel]) / np.sum(truth_weight[sel])
    return out
