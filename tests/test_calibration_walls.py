"""The walls where their intensity makes no circle (issue 21): a cell found where the grains'
texture ends, or from the frame's centre where the Hough circle is not the walls', or
refused naming the keys to set, on frames drawn here (textured grains between walls of the
grains' own mean level, so that only the texture marks the walls) with a known axis and
radii; and the auto scale's cost refusal on a camera scene, saying how well to give it."""

import math

import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main
from granflow.errors import InputError
from granflow.piv.calibration import find_walls, mean_frame, texture_image

SIZE = 300
CENTRE = (152.3, 146.7)  # px, off the frame's centre
R_IN, R_OUT = 75.0, 135.0  # px
D_PX = 4.0  # a bead, px
MM = 0.5  # mm per px: the cell's radii 37.5 and 67.5 mm, beads of 2 mm


def textured_frames(n: int, seed: int, annulus_only: bool = True) -> list[np.ndarray]:
    """n frames (n even) of 0.5 +- 0.15 speckle of a bead's size inside the annulus (or
    everywhere), 0.5 flat elsewhere; each pair of frames a speckle and its negative, so
    that the grains wash out of the mean frame wholly and only each frame's texture ends
    at the walls; and a sensor's noise of 0.01 everywhere."""
    import cv2

    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:SIZE, :SIZE]
    r = np.hypot(xx - CENTRE[0], yy - CENTRE[1])
    inside = (r > R_IN) & (r < R_OUT) if annulus_only else np.ones(r.shape, bool)
    frames = []
    for _ in range(n // 2):
        speckle = cv2.GaussianBlur(rng.standard_normal((SIZE, SIZE)).astype(np.float32),
                                   (0, 0), D_PX / 4)
        speckle *= 0.15 / speckle.std()
        for sign in (1, -1):
            noise = 0.01 * rng.standard_normal((SIZE, SIZE))
            frames.append((np.where(inside, 0.5 + sign * speckle, 0.5) + noise
                           ).astype(np.float32))
    return frames


def test_the_texture_image_ends_where_the_grains_end():
    frames = textured_frames(4, 1)
    tex = texture_image(frames, D_PX)
    yy, xx = np.mgrid[:SIZE, :SIZE]
    r = np.hypot(xx - CENTRE[0], yy - CENTRE[1])
    grains = tex[(r > R_IN + 2 * D_PX) & (r < R_OUT - 2 * D_PX)]
    walls = tex[(r < R_IN - 2 * D_PX) | ((r > R_OUT + 2 * D_PX) & (r < R_OUT + 4 * D_PX))]
    assert np.median(grains) > 10 * np.median(walls)


def test_a_cell_whose_walls_only_the_texture_marks_is_found_there():
    frames = textured_frames(12, 2)
    kept: list = []
    mean = mean_frame(iter(frames), 12, kept)
    with pytest.raises(InputError, match="found no cell"):  # the mean frame shows no wall
        find_walls(mean, R_IN * MM, R_OUT * MM, MM)
    fit = find_walls(mean, R_IN * MM, R_OUT * MM, MM, None, kept, D_PX * MM)
    # the axis within 3 of its stated errors (either coordinate); the radii where the
    # texture ends, to the half bead a texture's end is stated to (0.5 d per wall)
    centre, centre_err = fit.surface_axis((0.0, 0.0))  # evenly lit: no shift of the look
    for got, true in zip(centre, CENTRE, strict=True):
        assert abs(got - true) < 3 * centre_err
    assert abs(fit.r_inner_px - R_IN) < 0.5 * D_PX
    assert abs(fit.r_outer_px - R_OUT) < 0.5 * D_PX
    assert fit.grain_edges == (False, False) and not fit.tilt
    assert centre_err >= D_PX  # a texture's end gives the axis to a bead
    scale, err = fit.scale(R_IN * MM, R_OUT * MM, D_PX * MM)
    assert abs(scale - MM) < 3 * err
    assert err / scale < 0.02  # a scale, not a guess


def test_no_cell_is_refused_in_one_line_naming_the_keys(tmp_path):
    import h5py

    frames = np.clip(np.stack(textured_frames(8, 4, annulus_only=False)) * 255, 0, 255)
    path = tmp_path / "frames.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("frames", data=frames.astype(np.uint8)).attrs["fps"] = 60.0
    result = CliRunner().invoke(main, [
        "piv", str(path), "-q", "-o", str(tmp_path / "out"), "--set", "cell.r_inner=37.5",
        "--set", "cell.r_outer=67.5", "--set", "cell.d_bulk=2", "--set", "cell.d_wall=2",
        "--set", 'camera.mm_per_px="auto"', "--set", 'camera.center_px="auto"'])
    assert result.exit_code == 2
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "found no cell" in lines[0] and "texture" in lines[0]
    assert "camera.center_px" in lines[0] and "camera.mm_per_px" in lines[0]
    assert not (tmp_path / "out" / "piv.h5").exists()


@pytest.mark.slow
def test_the_auto_scales_refusal_says_how_well_to_give_it(tmp_path, built_once):
    # bright walls (camera scenes): the walls' scale is right within its stated +-0.6 %,
    # which costs this scene's 6 mm zone about 0.016 Omega rms (measured on seed 1: the
    # profile's extra error with the walls' scale came out 1.00 times that cost at the
    # scale's actual error): refused, saying to what precision to give the scale
    import json

    from scenes import camera_scene_once

    scene = camera_scene_once(built_once, "beads_bright_walls", 2, 12)  # also test_calibration's
    truth = json.loads((scene / "truth.json").read_text())
    sets = [f"cell.{k}={truth[k]}" for k in ("r_inner", "r_outer", "d_bulk", "d_wall",
                                              "omega")]
    sets += [f"camera.fps={truth['fps']}", 'camera.mm_per_px="auto"',
             'camera.center_px="auto"']
    out = tmp_path / "out"
    result = CliRunner().invoke(main, ["piv", str(scene / "frames.h5"), "-q", "-o", str(out),
                                       *[a for s in sets for a in ("--set", s)]])
    assert result.exit_code == 2, result.output
    lines = result.output.strip().splitlines()
    assert len(lines) == 1 and "set camera.mm_per_px to within" in lines[0], result.output
    quoted = float(lines[0].split("measure the scale as ")[1].split(" mm/px")[0])
    stated = float(lines[0].split("only to +- ")[1].split(" %")[0]) / 100
    assert abs(quoted / truth["mm_per_px"] - 1) < 3 * stated  # the walls' value is right
    assert not (out / "piv.h5").exists()


def test_a_hough_circle_that_is_not_the_walls_is_left_for_the_frames_centre(monkeypatch):
    # a wall's shadow can draw a stronger circle than the wall (camera scenes' shadows: the
    # Hough circle 15 px off the axis, no wall found from it); here the Hough start is put
    # 40 px off, beyond the +-12 % band the rays search, and the frame's centre, 4 px from
    # the axis, finds the cell
    import granflow.piv.calibration as calibration

    frames = textured_frames(8, 5)
    yy, xx = np.mgrid[:SIZE, :SIZE]
    r = np.hypot(xx - CENTRE[0], yy - CENTRE[1])
    walls = (np.abs(r - R_IN + 1) < 1.5) | (np.abs(r - R_OUT - 1) < 1.5)  # dark wall lines
    frames = [np.where(walls, 0.1, f).astype(np.float32) for f in frames]
    mean = mean_frame(iter(frames), 8)
    monkeypatch.setattr(calibration, "_hough_start",
                        lambda mean, r_outer_px: (CENTRE[0] + 40.0, CENTRE[1] - 10.0))
    fit = find_walls(mean, R_IN * MM, R_OUT * MM, MM)
    centre, centre_err = fit.surface_axis((0.0, 0.0))
    assert math.dist(centre, CENTRE) < 3 * centre_err + 0.5
    assert abs(fit.r_inner_px - R_IN) < D_PX and abs(fit.r_outer_px - R_OUT) < D_PX
