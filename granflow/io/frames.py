"""frames.h5, the synthetic recording `granflow synth` writes: /frames (frame, y, x) in
8-bit counts with the recording's fps, mm_per_px and center_px (on the dataset and the
root, with the cell's radii), an NXdata /movie of it, and /truth, the ground truth it
follows. As a recording it is read by granflow.frames.readers like any other HDF5 file."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from granflow.io.hdf5 import linked_nxdata, open_hdf5, put
from granflow.synthetic.truth import Truth

TRUTH_DEFINITION = ("omega averaged over the grains covering r, weighted by each grain's "
                    "gradient energy along the circle r; average over a ring with weight "
                    "(granflow.synthetic.truth.ring_truth)")


def create(f: h5py.File, n_frames: int, size: int, *, fps: float, mm_per_px: float,
           center_px: tuple[float, float], r_inner: float, r_outer: float) -> h5py.Dataset:
    """The empty /frames dataset (one chunk per frame, filled as they are rendered) and
    the recording's metadata. Not compressed: gzip kept 85 % of a rendered recording's bytes
    (its beads and sensor noise) for 17 CPU ms a frame of 840^2 px written and 4 read, and
    an unfiltered frame chunk is read as its bytes (granflow.frames.readers)."""
    frames = f.create_dataset("frames", shape=(n_frames, size, size), dtype=np.uint8,
                              chunks=(1, size, size))
    frames.attrs["units"] = "counts"
    for key, value in (("fps", fps), ("mm_per_px", mm_per_px),
                       ("center_px", np.array(center_px))):
        frames.attrs[key] = value
        f.attrs[key] = value
    f.attrs["r_inner_mm"] = r_inner
    f.attrs["r_outer_mm"] = r_outer
    return frames


def write_truth(f: h5py.File, truth: Truth, realisation_of: str = "") -> None:
    """/truth, and the NXdata /movie over the frames (written once they all are);
    `realisation_of` names the profile whose realisation error the truth carries."""
    # viewers open the recording as an image stack (frame, y, x)
    linked_nxdata(f, "movie", "frames", [".", ".", "."], title="rendered frames")
    g = f.create_group("truth")
    g.attrs["definition"] = TRUTH_DEFINITION
    put(g, "r", truth.r, "mm")
    put(g, "omega", truth.omega, "rad/s", long_name="grain-weighted true omega")
    put(g, "weight", truth.weight, "mm", long_name="grain weight density")
    put(g, "omega_continuum", truth.omega_continuum, "rad/s",
        long_name="the prescribed omega(r) at r itself")
    if truth.omega_err_realisation is not None:
        put(g, "omega_err_realisation", truth.omega_err_realisation, "rad/s",
            long_name=f"standard error of the realisation the recording follows "
                      f"({realisation_of})")


def read_truth(spec) -> Truth | None:
    """The ground truth of a recording named by `spec` (FILE.h5[:/DATASET]) when it is a
    synthetic one, else None (another kind of recording, frames from Python)."""
    if not isinstance(spec, str | Path):
        return None
    path = Path(str(spec).split(":", 1)[0])
    if path.suffix.lower() not in (".h5", ".hdf5"):
        return None
    with h5py.File(path, "r") as f:
        if "truth" not in f:
            return None
        t = f["truth"]
        return Truth(t["r"][()], t["omega"][()], t["weight"][()], t["omega_continuum"][()],
                     t["omega_err_realisation"][()] if "omega_err_realisation" in t else None)


def read(path):
    """A synth result as the recording it is (a FrameSource granflow.piv.measure takes)."""
    from granflow.frames.readers import open_frames

    open_hdf5(path, "synth").close()
    return open_frames(str(path))
