"""Compile granflow's numba kernels into their on-disk cache (cache=True) before the xdist
workers start: `python tests/warm_kernels.py band|images`.

In a fresh clone the cache is empty, and every process that meets a kernel first compiles
it on its own: both workers, and the CLI, example and Dask worker processes the slow tests
start first (the synth kernels about 7 CPU-s a process, the band model's 5, PIV's 1.5).
Tiny runs of every kind the suite makes compile each kernel once; every later process only
loads it. What they compute is thrown away."""

import sys
import tempfile
from pathlib import Path

BAND_LATTICE = (57.0, 99.0, 40.0, 4.0, 0.8, 16)


def band() -> None:
    from granflow.band import Lattice, simulate_point, simulate_to_precision
    from granflow.band.ageing import Ageing, TimeRun

    lat = Lattice(*BAND_LATTICE)
    simulate_point(lat, slips=20, transient=5, batches=2, seed=1)
    simulate_to_precision(lat, precision=0.5, block=10, min_blocks=2, max_slips=40,
                          transient=5, seed=1)
    TimeRun(lat, omega=0.01, ageing=Ageing(0.1, 600.0), slip_angle=0.1, seed=1,
            transient=5).advance(20)


def images() -> None:
    """A small rendered scene (the synth kernels) measured by PIV (its kernels)."""
    from scenes import render

    from granflow import config
    from granflow.piv import measure

    with tempfile.TemporaryDirectory() as tmp:
        frames = render(Path(tmp), "camera.mm_per_px=0.5", "synth.frames=8")
        measure(frames, config.load(None, ("piv.drive_check=false",)))


if __name__ == "__main__":
    {"band": band, "images": images}[sys.argv[1]]()
