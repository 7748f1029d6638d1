"""Recordings as labs make them: containers and their calibration, framings that cut the
cell, masks, tilted cameras, lossy codecs. What is read wrong is refused (exit 2, one line),
never returned; what can be measured is measured as well as a clean recording."""

import math
import subprocess

import cv2
import h5py
import numpy as np
import pandas as pd
import pytest
import tifffile
from click.testing import CliRunner
from scenes import render, render_once, tilted_view

from granflow import store
from granflow.cli import main
from granflow.errors import InputError
from granflow.frames.readers import open_frames
from granflow.synthetic.truth import ring_truth

MM = 0.25
SMALL_MM = 0.5  # small_scene's
OMEGA = 0.15


@pytest.fixture(scope="module")
def scene(built_once):
    """frames.h5 of the default scene at 0.25 mm/px, 60 frames, with its truth."""
    return render_once(built_once, f"camera.mm_per_px={MM}", "synth.frames=60")


@pytest.fixture(scope="module")
def small_scene(built_once):
    """The default scene at 0.5 mm/px, 12 frames (test_campaign's and test_commit's too):
    for claims on what a run writes or refuses, not on how well it measures."""
    return render_once(built_once, f"camera.mm_per_px={SMALL_MM}", "synth.frames=12")


@pytest.fixture(scope="module")
def frames(scene):
    with h5py.File(scene) as f:
        return f["frames"][()], tuple(f["frames"].attrs["center_px"])


def piv(spec, out, *settings, code=0):
    result = CliRunner().invoke(main, ["piv", str(spec), "-o", str(out), "-q",
                                       *[a for s in settings for a in ("--set", s)]])
    assert result.exit_code == code, result.output
    if code == 2:  # one line says why (after any warnings)
        lines = result.output.strip().splitlines()
        assert lines[-1].startswith("granflow: error:") and "Traceback" not in result.output
        assert sum(line.startswith("granflow: error:") for line in lines) == 1
        assert not (out / "piv.h5").exists()
    return result.output


def rms(out, scene) -> float:
    """rms of (measured - true) omega / Omega over the rings, all of which must be measured."""
    with h5py.File(out / "piv.h5") as f, h5py.File(scene) as g:
        p, t = f["profile"], g["truth"]
        assert np.all(p["flag"][()] == 0)
        truth = ring_truth(t["r"][()], t["omega"][()], t["weight"][()],
                           np.append(p["r_lo"][()], p["r_hi"][()][-1]))
        return float(np.sqrt(np.mean(((p["omega"][()] - truth) / OMEGA) ** 2)))


def write_h5(path, frames, **attrs):
    with h5py.File(path, "w") as f:
        ds = f.create_dataset("frames", data=frames)
        for key, value in attrs.items():
            ds.attrs[key] = value
    return path


@pytest.fixture(scope="module")
def clean_piv(scene, built_once):
    """The folder of `granflow piv` of the scene with nothing set (the tests only read it)."""
    return built_once("recordings-clean", lambda out: piv(scene, out))


@pytest.fixture(scope="module")
def clean(scene, clean_piv):
    return rms(clean_piv, scene)


# ----------------------------------------------------------------------- containers


def test_numbered_frames_are_read_in_numeric_order(tmp_path):
    for k in range(12):
        cv2.imwrite(str(tmp_path / f"img{k}.png"), np.full((8, 8), 10 * k, np.uint8))
    for spec in (tmp_path, str(tmp_path / "img*.png")):
        assert [int(f[0, 0]) for f in open_frames(spec)] == [10 * k for k in range(12)]


def test_a_path_with_glob_characters_is_taken_as_it_is(tmp_path, frames):
    folder = tmp_path / "exp[1]"
    folder.mkdir()
    write_h5(folder / "rec.h5", frames[0][:4], fps=60.0)
    assert open_frames(folder / "rec.h5").info.count == 4


def test_imagej_and_ome_tiff_calibration_is_read_and_used(tmp_path, small_scene):
    with h5py.File(small_scene) as f:
        stack = f["frames"][()]
    imagej = tmp_path / "imagej.tif"
    tifffile.imwrite(imagej, stack, imagej=True, resolution=(1 / SMALL_MM, 1 / SMALL_MM),
                     metadata={"axes": "TYX", "unit": "mm", "finterval": 1 / 60})
    ome = tmp_path / "ome.ome.tif"
    tifffile.imwrite(ome, stack, ome=True, compression="zlib",
                     metadata={"axes": "TYX", "PhysicalSizeX": SMALL_MM * 1000,
                               "PhysicalSizeXUnit": "\u00b5m", "TimeIncrement": 1 / 60})
    for path in (imagej, ome):
        info = open_frames(path).info
        assert info.fps == pytest.approx(60) and info.mm_per_px == pytest.approx(SMALL_MM)
        assert info.count == stack.shape[0]
    np.testing.assert_array_equal(np.array(list(open_frames(ome))), stack)
    # nothing given: the TIFF's own calibration, the axis from the walls, as for frames.h5
    piv(imagej, tmp_path / "tif")
    piv(small_scene, tmp_path / "h5", "camera.center_px=\"auto\"")
    with h5py.File(tmp_path / "tif" / "piv.h5") as a, h5py.File(tmp_path / "h5" / "piv.h5") as b:
        np.testing.assert_allclose(a["profile/omega"][()], b["profile/omega"][()], rtol=1e-6)


def test_tiff_time_units_are_read_or_the_interval_left_unused(tmp_path, frames):
    stack = frames[0][:4]
    for unit, fps in (("ms", 50.0), ("sec", 0.05), ("fortnight", None)):
        path = tmp_path / f"{unit}.tif"
        tifffile.imwrite(path, stack, imagej=True,
                         metadata={"axes": "TYX", "finterval": 20, "tunit": unit})
        assert open_frames(path).info.fps == (None if fps is None else pytest.approx(fps))


def test_frames_from_python_sequences(frames):
    source = open_frames(list(frames[0][:5]))
    assert source.info.count == 5
    np.testing.assert_array_equal(np.array(list(source)), frames[0][:5])


# ----------------------------------------------------------------------- calibration


def test_a_frame_rate_is_never_assumed(tmp_path, frames):
    folder = tmp_path / "png"
    folder.mkdir()
    for k, f in enumerate(frames[0][:6]):
        cv2.imwrite(str(folder / f"f{k}.png"), f)
    assert "set camera.fps" in piv(folder, tmp_path / "a", code=2)
    text = write_h5(tmp_path / "t.h5", frames[0][:6], fps="sixty")
    assert "fps attribute is not a number" in piv(text, tmp_path / "b", code=2)


def test_a_given_frame_rate_overrides_the_recordings_exactly(tmp_path, scene, clean_piv):
    piv(scene, tmp_path / "b", "camera.fps=30", "cell.omega=0.075")
    with h5py.File(clean_piv / "piv.h5") as a, h5py.File(tmp_path / "b" / "piv.h5") as b:
        np.testing.assert_allclose(b["profile/omega"][()], a["profile/omega"][()] / 2,
                                   rtol=1e-9)


def test_omega_beyond_the_drive_is_refused(tmp_path, small_scene):
    # a 60 fps recording read at 120, the drive's own rotation not looked at
    said = piv(small_scene, tmp_path / "a", "camera.fps=120", "piv.drive_check=false", code=2)
    assert "faster than the drive" in said and "frame rate" in said
    table = tmp_path / "norm.csv"  # a profile in omega/Omega where rad/s belong
    r = np.linspace(58, 98, 30)
    pd.DataFrame({"r_mm": r, "omega": 0.5 * (1 - np.tanh((r - 80) / 6))}).to_csv(table,
                                                                                index=False)
    result = CliRunner().invoke(main, ["fit", str(table), "-o", str(tmp_path / "f"), "-q",
                                       "--set", "fit.mu_rel=false"])
    assert result.exit_code == 2 and "in rad/s" in result.output, result.output


def test_the_inner_cylinders_rotation_checks_the_frame_rate_both_ways(tmp_path, scene,
                                                                      clean_piv):
    with h5py.File(clean_piv / "piv.h5") as f:
        cal = f["calibration"].attrs
        assert abs(cal["drive_omega_norm"] - 1) < max(3 * cal["drive_omega_norm_err"], 1e-3)
    for fps in (58.2, 61.8):  # 3 % off either way; ω <= Ω alone catches neither
        said = piv(scene, tmp_path / f"{fps}", f"camera.fps={fps}", code=2)
        assert "inner cylinder's top turns at" in said and "camera.fps = 60 " in said
    piv(scene, tmp_path / "unchecked", "camera.fps=58.2", "piv.drive_check=false")


def test_the_scale_is_checked_against_the_walls(tmp_path, scene, frames):
    said = piv(scene, tmp_path / "a", f"camera.mm_per_px={MM * 1.15}", code=2)
    assert "disagrees with the walls" in said and "auto" in said
    claimed = write_h5(tmp_path / "c.h5", frames[0], fps=60.0, mm_per_px=MM * 0.85)
    assert "the recording's scale" in piv(claimed, tmp_path / "b", code=2)
    piv(scene, tmp_path / "auto", 'camera.mm_per_px="auto"')
    with h5py.File(tmp_path / "auto" / "piv.h5") as f:
        cal = f["calibration"].attrs
        assert cal["scale_method"] == "walls"
        assert abs(cal["mm_per_px"] - MM) <= 3 * cal["mm_per_px_walls_err"]
        assert cal["mm_per_px_walls_err"] < 0.003 * MM
        assert np.nanmax(f["profile/omega_err_scale"][()]) > 0  # the scale's error is carried
    # no scale anywhere: the walls', not the 0.07 mm/px default
    bare = write_h5(tmp_path / "bare.h5", frames[0], fps=60.0)
    piv(bare, tmp_path / "bare")
    with h5py.File(tmp_path / "bare" / "piv.h5") as f:
        assert f["calibration"].attrs["mm_per_px"] == pytest.approx(MM, rel=0.003)


def test_a_given_axis_the_walls_contradict_is_refused(tmp_path, scene, frames):
    cx, cy = frames[1]
    piv(scene, tmp_path / "near", f"camera.center_px=[{cx + 3},{cy}]")  # refined
    with h5py.File(tmp_path / "near" / "piv.h5") as f:
        assert abs(f["calibration"].attrs["center_px"][0] - cx) < 0.3
    said = piv(scene, tmp_path / "far", f"camera.center_px=[{cx + 15},{cy}]", code=2)
    assert "from the axis the walls put" in said
    # insisted on, the wrong axis shows: the inner rings outrun the drive
    said = piv(scene, tmp_path / "insist", f"camera.center_px=[{cx + 15},{cy}]",
               "piv.refine_center=false", code=2)
    assert "the axis" in said  # the inner top no longer turns at the drive about it


@pytest.mark.parametrize("setting", ["camera.mm_per_px=0", "camera.mm_per_px=nan",
                                     "camera.mm_per_px=100", "camera.mm_per_px=0.001",
                                     "camera.mm_per_px=5", 'camera.mm_per_px="fine"'])
def test_impossible_scales_get_one_line(tmp_path, scene, setting):
    piv(scene, tmp_path, setting, code=2)


def test_synth_refuses_scales_it_cannot_draw(tmp_path):
    for value in ("1e-6", "1e-3", '"auto"'):
        result = CliRunner().invoke(main, ["synth", "-o", str(tmp_path), "-q", "--set",
                                           f"camera.mm_per_px={value}"])
        assert result.exit_code == 2 and "Traceback" not in result.output, result.output


# ----------------------------------------------------------------------- framings


def test_rings_cut_by_the_frame_edge_are_measured_over_their_arc(tmp_path, scene, frames,
                                                                  clean):
    stack, (cx, cy) = frames
    x0, y0 = 90, 60  # the axis off-centre; the outer wall leaves the frame on two sides
    cut = write_h5(tmp_path / "cut.h5", stack[:, y0:, x0:-40], fps=60.0)
    piv(cut, tmp_path / "given", f"camera.mm_per_px={MM}")
    with h5py.File(tmp_path / "given" / "piv.h5") as f:
        found = f["calibration"].attrs["center_px"]
        visible = f["profile/visible"][()]
    assert visible.min() < 0.7 and visible.max() == 1.0
    # fewer grains seen, a larger statistical error: no more than that
    assert rms(tmp_path / "given", scene) < clean / math.sqrt(visible.mean()) + 0.0003
    assert math.hypot(found[0] - (cx - x0), found[1] - (cy - y0)) < 0.5


@pytest.mark.slow
def test_masked_sectors_and_mask_images(tmp_path, scene, frames, clean):
    stack, (cx, cy) = frames
    arm = np.zeros(stack.shape[1:], np.uint8)  # a static support arm with printed marks
    cv2.line(arm, (int(cx), int(cy)), (int(cx + 600 * math.cos(math.radians(45))),
                                       int(cy - 600 * math.sin(math.radians(45)))), 1, 24)
    marks = (np.random.default_rng(3).random(arm.shape) * 80 + 20).astype(np.uint8)
    hidden = write_h5(tmp_path / "arm.h5", np.where(arm > 0, marks, stack), fps=60.0,
                      mm_per_px=MM, center_px=[cx, cy])
    cv2.imwrite(str(tmp_path / "mask.png"), arm * 255)
    # unmasked, the arm stops the inner cylinder's top as the drive check sees it ...
    assert "needs piv.mask" in piv(hidden, tmp_path / "none", code=2)
    piv(hidden, tmp_path / "none", "piv.drive_check=false")
    assert rms(tmp_path / "none", scene) > 2 * clean  # ... and pulls the rings to rest
    piv(hidden, tmp_path / "sector", "piv.mask_sectors=[[30,60]]")  # the arm at 0.4 R_i too
    piv(hidden, tmp_path / "image", f"piv.mask=\"{tmp_path / 'mask.png'}\"")
    for out in ("sector", "image"):
        assert rms(tmp_path / out, scene) < 1.15 * clean
    # a rigid rotation read over half of the circle: the inner cylinder's top turns at Omega
    piv(scene, tmp_path / "half", "piv.mask_sectors=[[0,180]]")
    with h5py.File(tmp_path / "half" / "piv.h5") as f:
        assert abs(f["calibration"].attrs["drive_omega_norm"] - 1) < 0.002
    assert "no ring could be measured" in piv(hidden, tmp_path / "all",
                                              "piv.mask_sectors=[[0,350]]", code=2)
    cv2.imwrite(str(tmp_path / "small.png"), arm[:100, :100] * 255)
    assert "px, the frames" in piv(hidden, tmp_path / "bad",
                                   f"piv.mask=\"{tmp_path / 'small.png'}\"", code=2)


@pytest.mark.slow
def test_background_removal_keeps_only_rings_whose_grains_travel_far(tmp_path, scene):
    slow = render(tmp_path / "slow", "camera.mm_per_px=0.25", "camera.fps=6",
                  "synth.frames=60")  # 10 s: the fast rings' grains travel tens of beads
    piv(slow, tmp_path / "plain")
    piv(slow, tmp_path / "median", "piv.background=\"median\"")
    with h5py.File(tmp_path / "median" / "piv.h5") as f, h5py.File(slow) as g:
        p, t = f["profile"], g["truth"]
        truth = ring_truth(t["r"][()], t["omega"][()], t["weight"][()],
                           np.append(p["r_lo"][()], p["r_hi"][()][-1])) / OMEGA
        static = (p["flag"][()] & 16) > 0
        kept = np.isfinite(p["omega"][()])
        err = (p["omega"][()][kept] / OMEGA - truth[kept])
    assert static.any() and np.all(truth[static] < 0.15)  # the slow ones, flagged
    assert kept.sum() >= 20 and np.sqrt(np.mean(err**2)) < 0.003
    # over one second nothing travels ten beads: nothing is returned
    assert "no ring could be measured" in piv(scene, tmp_path / "short",
                                              "piv.background=\"median\"", code=2)


def test_a_tilted_camera_is_measured_and_rectified_or_refused(tmp_path, scene, frames, clean):
    stack, centre = frames
    for degrees in (6, 12):
        path = write_h5(tmp_path / f"tilt{degrees}.h5", tilted_view(stack, centre, degrees, MM),
                        fps=60.0)
        out = tmp_path / f"t{degrees}"
        result = CliRunner().invoke(main, ["piv", str(path), "-o", str(out), "--set",
                                           'camera.mm_per_px="auto"'])
        said = result.output
        tilt = float(said.split("a camera tilted by ")[1].split()[0])
        assert tilt == pytest.approx(degrees, abs=0.5), said
        if degrees == 6:
            assert "rectified" in said
            if result.exit_code == 2:  # the walls' geometry too uncertain for this profile
                last = said.strip().splitlines()[-1]
                assert "set camera.mm_per_px" in last or "set camera.center_px" in last, said
                continue
            assert result.exit_code == 0
            assert rms(out, scene) < 0.004  # 0.0023 measured: the perspective affine leaves
        else:
            assert result.exit_code == 2 and "more than the 10" in said


@pytest.mark.slow
def test_lossy_codecs_and_a_resized_video(tmp_path, scene, frames, clean):
    import imageio_ffmpeg

    stack = frames[0]
    n, h, w = stack.shape

    def h264(name, crf, *filters):
        path = tmp_path / name
        subprocess.run([imageio_ffmpeg.get_ffmpeg_exe(), "-y", "-loglevel", "error", "-f",
                        "rawvideo", "-pix_fmt", "gray", "-s", f"{w}x{h}", "-r", "60", "-i", "-",
                        *filters, "-c:v", "libx264", "-crf", str(crf), "-pix_fmt", "yuv420p",
                        str(path)], input=stack.tobytes(), check=True)
        return path

    mjpeg = tmp_path / "mjpeg.avi"
    writer = cv2.VideoWriter(str(mjpeg), cv2.VideoWriter_fourcc(*"MJPG"), 60, (w, h),
                             isColor=False)
    for im in stack:
        writer.write(im)
    writer.release()
    for name, path in (("h264", h264("q23.mp4", 23)), ("mjpeg", mjpeg)):
        piv(path, tmp_path / name, f"camera.mm_per_px={MM}")  # the rate from the container
        assert rms(tmp_path / name, scene) < clean + 0.0005, name
    # a writer that made the frames 8 px wider: caught as a stretch, measured along the
    # camera's own scale
    wide = h264("wide.mp4", 18, "-vf", f"scale={w + 8}:{h}")
    result = CliRunner().invoke(main, ["piv", str(wide), "-o", str(tmp_path / "wide"),
                                       "--set", f"camera.mm_per_px={MM}"])
    assert result.exit_code == 0 and "minor axis" in result.output, result.output
    assert rms(tmp_path / "wide", scene) < clean + 0.0005


# ----------------------------------------------------------------------- outputs


def test_an_output_folder_that_cannot_be_written_is_refused_first(tmp_path, scene):
    (tmp_path / "file").write_text("")
    assert "lies under the file" in piv(scene, tmp_path / "file" / "out", code=2)


def test_a_result_set_is_replaced_whole_or_not_at_all(tmp_path, small_scene, monkeypatch):
    from granflow.plots import piv as plots

    out = tmp_path / "out"
    piv(small_scene, out, "piv.series_window=6")
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert set(before) == {"piv.h5", "profile.csv", "piv.png", "piv_series.png"}

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(plots, "profile_page", interrupted)
    result = CliRunner().invoke(main, ["piv", str(small_scene), "-o", str(out), "-q", "--set",
                                       "piv.lags=[1,2]"])
    assert result.exit_code == 130
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before  # no temporaries left
    monkeypatch.undo()
    (out / f".piv.{store._HOST}-999999999.tmp.h5").write_bytes(b"\0" * 100)  # a killed run's
    piv(small_scene, out)
    assert sorted(p.name for p in out.iterdir()) == ["piv.h5", "piv.png", "profile.csv"]


def test_every_frames_file_is_valid_nxdata(scene):
    from silx.io import nxdata

    with h5py.File(scene) as f:
        assert nxdata.get_default(f) is not None
        assert nxdata.is_valid_nxdata(f["movie"])


def test_library_callers_get_input_errors(frames):
    with pytest.raises(InputError, match="no frames"):
        open_frames([])
