"""`granflow piv` and `granflow synth` from the command line: outputs and refusals."""

import h5py
import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from granflow.cli import main

SMALL = ["--set", "camera.mm_per_px=0.5", "--set", "synth.frames=12", "-q"]


@pytest.fixture(scope="module")
def small(built_once):
    def make(out):
        result = CliRunner().invoke(main, ["synth", "-o", str(out), *SMALL, "--set",
                                           "synth.video=true", "--set", "synth.png=true"])
        assert result.exit_code == 0, result.output

    return built_once("piv-cli-small", make)


def test_synth_writes_frames_video_and_pngs(small):
    with h5py.File(small / "frames.h5") as f:
        frames = f["frames"]
        assert frames.dtype == np.uint8 and frames.shape[0] == 12
        for key in ("fps", "mm_per_px", "center_px"):
            assert key in frames.attrs
        assert f["truth/omega"].attrs["units"] == "rad/s"
    assert (small / "frames.mkv").stat().st_size > 0
    assert len(list((small / "frames_png").glob("*.png"))) == 12


@pytest.mark.parametrize("source", ["frames.h5", "frames.mkv", "frames_png"])
def test_piv_reads_every_form_of_the_same_recording(small, tmp_path, source):
    # the PNGs carry no metadata, the video only its frame rate: give scale, axis, rate
    with h5py.File(small / "frames.h5") as f:
        cx, cy = f.attrs["center_px"]
    result = CliRunner().invoke(main, ["piv", str(small / source), "-o", str(tmp_path), "-q",
                                       "--set", "camera.mm_per_px=0.5", "--set",
                                       f"camera.center_px=[{cx},{cy}]", "--set",
                                       "camera.fps=60"])
    assert result.exit_code == 0, result.output
    table = pd.read_csv(tmp_path / "profile.csv")
    assert list(table.columns[:3]) == ["r_mm", "omega", "omega_err"]
    with h5py.File(tmp_path / "piv.h5") as f:
        np.testing.assert_allclose(f["profile/omega"][()], table["omega"], rtol=1e-6)
        assert f["profile"].attrs["NX_class"] == "NXdata"
        assert f["profile/r"].attrs["units"] == "mm"
    assert (tmp_path / "piv.png").stat().st_size > 0


def _bad(tmp_path, spec, *args):
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["piv", str(spec), "-o", str(out), "-q", *args])
    assert result.exit_code == 2, result.output
    assert result.output.startswith("granflow: error:") and "Traceback" not in result.output
    assert not (out / "piv.h5").exists()
    return result.output


def test_piv_refuses_bad_recordings(small, tmp_path, rng):
    junk = tmp_path / "junk.avi"
    junk.write_bytes(b"\x00garbage" * 1000)
    assert "cannot read video" in _bad(tmp_path, junk)
    (tmp_path / "empty").mkdir()
    assert "no images" in _bad(tmp_path, tmp_path / "empty")
    two = tmp_path / "two.h5"
    with h5py.File(small / "frames.h5") as f, h5py.File(two, "w") as g:
        g["frames"] = f["frames"][:2]
        g["frames"].attrs["mm_per_px"] = 0.5
        g["frames"].attrs["fps"] = 60.0
    assert "at least 3" in _bad(tmp_path, two)
    frames = small / "frames.h5"
    assert "outside" in _bad(tmp_path, frames, "--set", "camera.center_px=[5000,10]")
    assert "disagrees with the walls" in _bad(tmp_path, frames, "--set", "camera.mm_per_px=0.1")
    # noise: edges everywhere, so each of the search's 42 Hough transforms (21 scales, the
    # mean frame and the texture image) is costly: 4x the CPU at 420 px as at 240. 240 px
    # still holds the inner wall at 0.5 mm/px and keeps the search to one series of scales;
    # below 162 px a second series from the framing reaches walls of ~20 px, where noise
    # drew "walls" (then refused as "disagrees with the walls": another reason)
    noise = tmp_path / "noise.h5"
    with h5py.File(noise, "w") as g:
        g["frames"] = (rng.random((5, 240, 240)) * 255).astype(np.uint8)
    assert "found no cell" in _bad(tmp_path, noise, "--set", "camera.mm_per_px=0.5",
                                   "--set", "camera.fps=60")


def test_mixed_frame_sizes_are_refused_midway(small, tmp_path):
    import cv2

    folder = tmp_path / "mixed"
    folder.mkdir()
    with h5py.File(small / "frames.h5") as f:
        for k in range(6):
            cv2.imwrite(str(folder / f"{k}.png"), f["frames"][k] if k < 4 else f["frames"][k][:-8])
        cx, cy = f.attrs["center_px"]
    msg = _bad(tmp_path, folder, "--set", "camera.mm_per_px=0.5", "--set",
               f"camera.center_px=[{cx},{cy}]", "--set", "camera.fps=60")
    assert "frame 4" in msg


def test_synth_refuses_a_cell_that_does_not_fit(tmp_path):
    result = CliRunner().invoke(main, ["synth", "-o", str(tmp_path), "-q", "--set",
                                       "synth.size_px=100"])
    assert result.exit_code == 2 and "does not fit" in result.output


def _numeric_datasets(path):
    """Every numeric dataset of an HDF5 file, by name (the provenance's text left out: it
    names the run, its time and its run.threads)."""
    out = {}
    with h5py.File(path) as f:
        f.visititems(lambda name, obj: out.__setitem__(name, obj[()])
                     if isinstance(obj, h5py.Dataset) and obj.dtype.kind in "iufcb" else None)
    return out


def test_piv_gives_identical_results_on_1_2_and_3_threads(small, tmp_path):
    results = []
    for threads in (1, 2, 3):
        out = tmp_path / f"t{threads}"
        result = CliRunner().invoke(main, ["piv", str(small / "frames.h5"), "-o", str(out), "-q",
                                           "--set", f"run.threads={threads}"])
        assert result.exit_code == 0, result.output
        results.append(_numeric_datasets(out / "piv.h5"))
    assert {"entry/profile/omega", "entry/profile/omega_err"} <= results[0].keys()
    for other in results[1:]:
        assert other.keys() == results[0].keys()
        for name, value in results[0].items():
            np.testing.assert_array_equal(other[name], value, err_msg=name)


def test_synth_follows_a_simulated_or_measured_profile(tmp_path):
    runner = CliRunner()
    sim = tmp_path / "sim"
    assert runner.invoke(main, ["simulate", "-o", str(sim), "-q", "--set", "model.slips=2000",
                                "--set", "cell.fill_height=40"]).exit_code == 0
    with h5py.File(sim / "simulate.h5") as f:
        r, w = f["r"][()], f["omega_norm"][0, 0]
    for source in (sim / "simulate.h5", None):
        out = tmp_path / ("from-sim" if source else "from-csv")
        if source is None:  # a measured-style table in rad/s
            source = tmp_path / "table.csv"
            pd.DataFrame({"r_mm": r, "omega": 0.15 * w}).to_csv(source, index=False)
        result = runner.invoke(main, ["synth", "-o", str(out), *SMALL, "--set",
                                      f'synth.profile="{source}"', "--set",
                                      "cell.fill_height=40", "--set", "synth.frames=3"])
        assert result.exit_code == 0, result.output
        with h5py.File(out / "frames.h5") as f:
            grid, cont = f["truth/r"][()], f["truth/omega_continuum"][()]
        np.testing.assert_allclose(cont, 0.15 * np.interp(grid, r, w), rtol=1e-9, atol=1e-12)
