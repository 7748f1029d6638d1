"""The band model in real time, with ageing: the one mechanism that ties the medium's memory
to the drive rate (docs/physics.md section 5; docs/dynamics.md).

The plain model has slips but no clock. Here each slip turns the rotating side by the same
angle, `slip_angle` = d_bulk / R_o (one bead of strain across the band at the split), so at a
drive Omega slips come every slip_angle / Omega seconds. Between renewals a cell ages: its
strength grows as mu (1 + beta ln(1 + age / tau)) (rate-and-state ageing, Dieterich 1979;
Ruina 1983), age in seconds since the cell was last on or next to a band. Fast driving
renews cells long before tau and the model is the plain one; slow driving lets the idle
wall zone harden while the active one stays young. The kernel sees the age in slips, so the
dynamics depends on Omega * tau / slip_angle only: tau sets the scale of the drive axis.
With beta = 0 the slips are the plain model's, bit for bit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from granflow.band import _kernels
from granflow.band.lattice import Lattice
from granflow.band.model import _Workspace, stream_state
from granflow.errors import InputError


def slip_angle(d_bulk: float, r_outer: float) -> float:
    """Drive rotation per slip, rad: one bead of shear across the band at the split."""
    return d_bulk / r_outer


@dataclass(frozen=True)
class Ageing:
    rate: float  # beta: strengthening per e-fold of age (0: the plain model)
    time: float  # tau, s: the age at which the logarithmic strengthening sets in

    def __post_init__(self):
        if not (math.isfinite(self.rate) and self.rate >= 0):
            raise InputError(f"ageing rate must be finite and >= 0, got {self.rate:g}")
        if not (math.isfinite(self.time) and self.time > 0):
            raise InputError(f"ageing time must be finite and > 0 s, got {self.time:g}")


class TimeRun:
    """One realisation of the model at one drive, advanced slip by slip in real time.

    advance(n) runs n slips and returns the surface column of each band; slip k happens at
    t = (k + 1) * slip_seconds after the transient. The result depends on the seed only.
    """

    def __init__(self, lattice: Lattice, *, omega: float, ageing: Ageing, slip_angle: float,
                 seed: int, transient: int):
        if not (math.isfinite(omega) and omega > 0):
            raise InputError(f"the drive must be a positive angular velocity, got {omega:g} rad/s")
        self.lattice = lattice
        self.omega = float(omega)
        self.slip_seconds = slip_angle / self.omega
        self.tau_slips = ageing.time / self.slip_seconds
        self.rate = ageing.rate
        self.ws = _Workspace(lattice, stream_state(seed))
        _kernels.draw_weights(self.ws.weights, self.ws.scale, self.ws.rng_state)
        self.base = self.ws.weights.copy()
        self.born = np.zeros(lattice.n_nodes)
        self.slip = 0
        if transient:
            self.advance(transient)
            self.slip = 0
            self.born -= transient  # ages carry over; the clock restarts

    def advance(self, n: int) -> np.ndarray:
        ws, lat = self.ws, self.lattice
        ends = np.empty(n, dtype=np.int64)
        _kernels.run_aged_slips(n, self.slip, self.base, ws.scale, self.born, self.rate,
                                self.tau_slips, ws.weights, lat.n_r, lat.n_h,
                                *ws.dijkstra_arrays(), ends)
        self.slip += n
        return ends
