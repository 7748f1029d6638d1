"""The recording's time base, checked from the recording itself.

Every pair of consecutive frames (t - 1, t) is one frame interval apart only if the camera
and the grabber kept time: a repeated frame (a copy of its predecessor) is zero intervals
from it, a dropped frame makes its successor two intervals from its predecessor, and a
frame from another source (a second camera's, mirrored) does not follow at all. The fastest
rings tell these apart pair by pair: the pair's angular correlation of those rings,
normalised by the two frames' power, is evaluated at a * s_k, s_k the ring's ensemble shift
per frame, for a on a grid of intervals; its maximum says how many intervals the pair
spans (a), and how well the second frame follows from the first (its height).

The ensemble shift is not known while the frames stream: the pairs' cross-spectra of all
rings are kept for the first BUFFER_PAIRS pairs, the fastest rings chosen from the
estimate of the frames summed by then, and from there on only those rings' spectra of each
pair are formed (one ring's rows in a few, once per frame: a small share of what the
accumulator does for every lag).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import median_filter

from granflow.piv.polar import PolarSampler

BUFFER_PAIRS = 16
PROBES = 4  # fastest rings whose correlation is summed (those within half the fastest's)
INTERVALS = np.arange(-16, 17) / 4  # -4 to 4 frame intervals, refined by a parabola
# a pair is a repeat within half an interval of none, spans a dropped frame above one and a
# half, runs backwards below minus a half (the other camera's mirrored frames, frames out
# of order); it does not follow from its predecessor where its correlation is below this
# share of the recording's typical one
REPEAT_BELOW, DROP_ABOVE, COLLAPSE = 0.5, 1.5, 0.3
# the pairs tell zero and two intervals from one if their spans lie within this of whole
# intervals (robust std)
SCATTER = 0.15
LOCAL_PAIRS = 21  # the local time base: the median span of this many pairs around


@dataclass
class Verdict:
    """What the pairs say: the frames that repeat their predecessor, those after a gap (with
    the intervals it spans), those that do not follow, or why nothing could be said."""

    repeated: list[int]
    after_gap: list[tuple[int, float]]
    collapsed: list[int]
    backwards: list[int]
    not_checked: str = ""  # why the time base could not be checked
    shift: float = math.nan  # the fastest probe ring's shift per frame, samples
    still: list[int] | None = None  # frames where the fastest rings stood still: unchecked


class TimeBase:
    def __init__(self, sampler: PolarSampler):
        self.sampler = sampler
        self.previous: np.ndarray | None = None
        self.previous_power: np.ndarray | None = None
        self.buffer: list[tuple[np.ndarray, np.ndarray]] = []  # (cross, norm) per pair
        self.probes: np.ndarray | None = None
        self.basis: list[np.ndarray] = []
        self.curves: list[np.ndarray] = []  # per pair: summed correlation at INTERVALS
        self.not_checked = ""
        self.fastest = math.nan

    @property
    def choosing(self) -> bool:
        """True once the buffer is full and the probe rings are still to be chosen."""
        return self.probes is None and not self.not_checked and len(self.buffer) >= BUFFER_PAIRS

    def _band_power(self, spec: np.ndarray, rings) -> np.ndarray:
        """2 sum |spec|^2 over each ring's rows and band: its correlation at zero."""
        s = self.sampler
        out = np.empty(len(rings))
        for j, k in enumerate(rings):
            v = spec[s.ring_start[k]:s.ring_start[k + 1], s.mode_lo[k]:s.mode_hi[k] + 1]
            out[j] = 2 * float(np.vdot(v, v).real)
        return out

    def add_spectrum(self, spec: np.ndarray) -> None:
        """The next frame's angular spectrum (PolarSampler.working_spectrum)."""
        s = self.sampler
        if self.probes is None:
            if not self.not_checked:
                power = self._band_power(spec, range(s.n_rings))
                if self.previous is not None:
                    cross = np.add.reduceat(spec * np.conj(self.previous), s.ring_start[:-1],
                                            axis=0)
                    self.buffer.append((cross, np.sqrt(power * self.previous_power)))
                self.previous, self.previous_power = spec, power
            return
        power = self._band_power(spec, self.probes) if self.probes.size else None
        curve = np.zeros(INTERVALS.size)
        norm = 0.0
        for j, k in enumerate(self.probes):
            rows = slice(s.ring_start[k], s.ring_start[k + 1])
            band = slice(s.mode_lo[k], s.mode_hi[k] + 1)
            x = (spec[rows, band] * np.conj(self.previous[rows, band])).sum(axis=0)
            curve += 2 * _dot(self.basis[j], x).real
            norm += math.sqrt(power[j] * self.previous_power[j])
        self.curves.append(curve / norm if norm > 0 else curve)
        self.previous, self.previous_power = spec, power

    def choose(self, shift: np.ndarray, usable: np.ndarray) -> None:
        """The probe rings, from the ensemble shift per frame of the rings so far (NaN where
        none) and which of them can be trusted; the buffered pairs are then evaluated."""
        s = self.sampler
        ok = usable & np.isfinite(shift) & (s.visible >= 0.5)
        if not ok.any():
            self.not_checked = "no ring half in view could be measured"
            self.buffer.clear()
            return
        speed = np.where(ok, np.abs(shift), 0.0)
        order = np.argsort(-speed)
        fast = [k for k in order[:PROBES] if speed[k] >= 0.5 * speed[order[0]]]
        self.probes = np.array(fast, dtype=np.int64)
        self.fastest = float(speed[order[0]])
        for k in self.probes:
            modes = np.arange(s.mode_lo[k], s.mode_hi[k] + 1)
            phase = 2 * math.pi * np.outer(INTERVALS * shift[k], modes) / s.n_theta
            self.basis.append(np.exp(1j * phase).astype(np.complex64))
        for cross, norm in self.buffer:
            curve = sum(2 * _dot(b, cross[k, s.mode_lo[k]:s.mode_hi[k] + 1]).real
                        for b, k in zip(self.basis, self.probes, strict=True))
            total = norm[self.probes].sum()
            self.curves.append(curve / total if total > 0 else curve)
        self.buffer.clear()
        self.previous_power = self.previous_power[self.probes]

    def verdict(self) -> Verdict:
        if self.not_checked or not self.curves:
            return Verdict([], [], [], [], self.not_checked or "too few frames", self.fastest)
        curves = np.array(self.curves)
        best = curves.argmax(axis=1)
        height = curves[np.arange(len(best)), best]
        # the interval each pair spans, refined by a parabola through its grid's maximum
        span = INTERVALS[best].copy()
        inner = (best > 0) & (best < INTERVALS.size - 1)
        i = best[inner]
        y0, y1, y2 = curves[inner, i - 1], curves[inner, i], curves[inner, i + 1]
        den = y0 - 2 * y1 + y2
        step = np.where(den < 0, 0.5 * (y0 - y2) / np.where(den < 0, den, -1), 0.0)
        span[inner] += np.clip(step, -0.5, 0.5) * (INTERVALS[1] - INTERVALS[0])
        typical = float(np.median(height))
        if not typical > 0:
            return Verdict([], [], [], [], "the frames do not correlate in the fastest rings",
                           self.fastest)
        # in intervals of the local time base: a flow that speeds up or slows down over the
        # recording (a transient, a dynamics scene) moves the span of every pair alike; of
        # |span|, so that frames running backwards stay so. Where most pairs around stand
        # still, the fastest rings of the first pairs have stopped (the flow switched):
        # repeated frames cannot be told from that, and those pairs are not classified
        local = median_filter(np.abs(span), LOCAL_PAIRS, mode="reflect")
        still = local <= 0.5
        span = span / np.where(still, 1.0, local)
        # the pairs resolve the time base if their spans lie close to whole intervals
        # (robust std; spans that chance sets lie anywhere, 0.37 for a uniform residual)
        scatter = 1.4826 * float(np.median(np.abs(span - np.round(span))[~still])
                                 if not still.all() else np.inf)
        if not scatter < SCATTER:
            return Verdict([], [], [], [], f"the pairs' spans scatter by {scatter:.2f} frame "
                           f"intervals (the fastest rings move {self.fastest:.2f} samples per "
                           "frame), too much to tell a repeated or dropped frame", self.fastest)
        frame = np.arange(1, len(best) + 1)  # pair t - 1, t is named by its frame t
        collapsed = height < COLLAPSE * typical
        seen = ~collapsed & ~still
        repeated = seen & (np.abs(span) < REPEAT_BELOW)
        gap = seen & (span > DROP_ABOVE)
        backwards = seen & (span < -REPEAT_BELOW)
        return Verdict(frame[repeated].tolist(),
                       [(int(t), float(a)) for t, a in zip(frame[gap], span[gap], strict=True)],
                       frame[collapsed].tolist(), frame[backwards].tolist(), "", self.fastest,
                       frame[~collapsed & still].tolist())


def frame_list(frames: list[int], most: int = 8) -> str:
    """'3, 4, 5', runs of more than three as '30 to 59', at most `most` items (then the
    count of frames); frames counted from 0."""
    runs: list[list[int]] = []
    for t in frames:
        if runs and t == runs[-1][-1] + 1:
            runs[-1].append(t)
        else:
            runs.append([t])
    items = []
    for run in runs:
        items += [f"{run[0]} to {run[-1]}"] if len(run) > 3 else [str(t) for t in run]
    text = ", ".join(items[:most])
    return text if len(items) <= most else f"{text}, ... ({len(frames)} frames)"


def _dot(basis: np.ndarray, x: np.ndarray) -> np.ndarray:
    """basis @ x without BLAS: a matrix-vector product this small is quicker summed in
    numpy than through a BLAS whose threads wait on the frames' workers (45 ms a call
    measured, against 0.05)."""
    return (basis * x).sum(axis=1)
