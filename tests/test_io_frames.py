"""frames.h5 (granflow.io.frames): the synthetic recording's truth written and read back is
the same, the file is valid NeXus, and it opens as the recording it is."""

import h5py
import numpy as np
import pytest
from scenes import QUIET

import granflow
from granflow import config
from granflow.frames.readers import FrameSource, _frame_chunks
from granflow.io import frames as frames_io
from granflow.io.hdf5 import write_provenance
from granflow.stages._outputs import provenance
from granflow.synthetic.truth import Truth, ring_truth


def truth(realisation: bool) -> Truth:
    r = np.linspace(50.0, 100.0, 201)
    rng = np.random.default_rng(3)
    return Truth(r, 0.15 * np.exp(-(r - 57) / 10), rng.uniform(0, 2, r.size),
                 0.15 * np.exp(-(r - 57) / 9), rng.uniform(0, 1e-3, r.size)
                 if realisation else None)


@pytest.mark.parametrize("realisation", [False, True])
def test_truth_written_then_read_is_the_same(tmp_path, realisation):
    t = truth(realisation)
    path = tmp_path / "frames.h5"
    with h5py.File(path, "w") as f:
        write_provenance(f, "synth", provenance(config.load(), QUIET))
        frames = frames_io.create(f, 3, 16, fps=30.0, mm_per_px=0.5, center_px=(7.5, 8.0),
                                  r_inner=57.0, r_outer=99.0)
        frames[:] = np.arange(3 * 16 * 16).reshape(3, 16, 16) % 251
        frames_io.write_truth(f, t, "a profile")
    back = frames_io.read_truth(path)
    for name in ("r", "omega", "weight", "omega_continuum"):
        np.testing.assert_array_equal(getattr(back, name), getattr(t, name))
    if realisation:
        np.testing.assert_array_equal(back.omega_err_realisation, t.omega_err_realisation)
    else:
        assert back.omega_err_realisation is None
    assert frames_io.read_truth(f"{path}:/frames") is not None  # a dataset spec
    assert frames_io.read_truth(tmp_path / "movie.avi") is None
    assert frames_io.read_truth(np.zeros((3, 4, 4))) is None
    edges = np.linspace(55, 100, 10)
    np.testing.assert_array_equal(back.on_rings(edges),
                                  ring_truth(t.r, t.omega, t.weight, edges))
    source = granflow.open_result(path)
    assert isinstance(source, FrameSource)
    assert source.info.fps == 30.0 and source.info.mm_per_px == 0.5
    assert source.info.center_px == (7.5, 8.0) and source.info.count == 3
    # stored one unfiltered chunk per frame: read as the chunks' bytes, every frame as written
    np.testing.assert_array_equal(np.stack(list(source)),
                                  np.arange(3 * 16 * 16).reshape(3, 16, 16) % 251)
    with h5py.File(path) as f:
        assert _frame_chunks(f["frames"])
        assert f["truth/omega"].attrs["units"] == "rad/s" and f.attrs["r_outer_mm"] == 99.0
        from nexusformat.nexus import nxload
        from silx.io import nxdata

        assert nxdata.is_valid_nxdata(f["movie"])
        assert nxdata.get_default(f).signal.shape == (3, 16, 16)
    assert nxload(str(path))["entry"]["movie"].nxsignal.shape == (3, 16, 16)
