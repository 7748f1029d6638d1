"""The automatic geometry on cells granflow has not drawn the same way (issue 21): variants
of granflow's scene (vignetting about the image centre, a bright rim, shadows cast by the
walls, the axis off the image centre) and of the independent camera scenes
(tests/camerascenes). No tilt on a round cell, a real one found; a correct given scale
kept, a grossly wrong one refused; auto geometry within its bound, or refused naming the
key to set."""

import json
import logging
import math

import h5py
import numpy as np
import pytest
from camerascenes import render as camera_render
from click.testing import CliRunner
from scenes import (
    bright_rim,
    camera_scene_once,
    camera_truth_settings,
    homography_ellipse,
    render_once,
    shadowed,
    tilt_homography,
    tilted_view,
    vignetted,
)

from granflow import config
from granflow.cli import main
from granflow.errors import InputError
from granflow.frames.readers import open_frames
from granflow.piv.calibration import (
    lit_shift_px,
    stretch_matrix,
    texture_edge_px,
    witnessed_scale,
)
from granflow.piv.geometry import AXIS_ERR_MAX_MM, FLOW_TILT_Z, _flow_witnessed, calibrate
from granflow.piv.polar import Calibration
from granflow.synthetic.truth import ring_truth

MM = 0.25
OMEGA = 0.15


@pytest.fixture(scope="module")
def scene(built_once):
    """granflow's scene at 0.25 mm/px, the axis off the image centre, 30 frames."""
    out = render_once(built_once, f"camera.mm_per_px={MM}", "synth.frames=30",
                      "synth.center_offset_px=[4.3,-3.1]")
    with h5py.File(out) as f:
        return out, f["frames"][()], tuple(f["frames"].attrs["center_px"])


@pytest.fixture(scope="module")
def looks(scene, tmp_path_factory):
    """The scene's frames as other cells look: {name: frames.h5}."""
    _, stack, centre = scene
    folder = tmp_path_factory.mktemp("looks")
    made = {"vignetted": vignetted(stack), "bright_rim": bright_rim(stack, centre, MM),
            "shadowed": shadowed(stack, centre, MM), "tilted": tilted_view(stack, centre, 4, MM)}
    paths = {}
    for name, frames in made.items():
        paths[name] = folder / f"{name}.h5"
        with h5py.File(paths[name], "w") as f:
            f.create_dataset("frames", data=frames).attrs["fps"] = 60.0
    return paths


def calibration(path, *settings):
    cfg = config.load(None, ("camera.fps=60", *settings))
    source = open_frames(str(path))
    return calibrate(cfg, source, source.info)


@pytest.mark.parametrize("look", ["vignetted", "bright_rim", "shadowed"])
def test_no_tilt_on_round_cells_and_the_correct_scale_kept(scene, looks, look):
    # shadows put the walls' grain edges out of round (0.98 minor/major before this check:
    # "a camera tilted by 11 degrees"); the walls' strongest edges stay round. The axis is
    # given (refined from the walls): the shadows shift the grains' edges apart, and the
    # walls alone put the axis only to 1.7 px there (refused, naming camera.center_px)
    axis = f"camera.center_px=[{scene[2][0]},{scene[2][1]}]"
    given = calibration(looks[look], f"camera.mm_per_px={MM}", axis)
    assert given.stretch is None and given.scale_method == "given" and given.mm_per_px == MM
    # the walls' own scale covers the truth within 3 of its stated errors
    assert abs(given.mm_per_px_walls - MM) < 3 * given.mm_per_px_walls_err
    cal = calibration(looks[look], 'camera.mm_per_px="auto"', axis)
    assert cal.stretch is None and abs(cal.mm_per_px_walls - MM) < 3 * cal.mm_per_px_walls_err


def test_a_real_tilt_is_found_and_rectified(scene, looks):
    cal = calibration(looks["tilted"], 'camera.mm_per_px="auto"')
    assert cal.stretch is not None
    q = np.linalg.det(np.array(cal.stretch)) / np.linalg.norm(np.array(cal.stretch), 2) ** 2
    assert math.degrees(math.acos(q)) == pytest.approx(4.0, abs=0.5)
    # the flow witnesses the same tilt, whatever the walls look like
    eps, phase = homography_ellipse(tilt_homography(scene[2], 4, MM), scene[2])
    assert abs(cal.flow_eps - eps) < 3 * cal.flow_eps_err
    assert abs((cal.flow_phase_deg - phase + 90) % 180 - 90) < 15


def test_walls_elliptic_where_the_flow_turns_round_are_not_rectified(scene, caplog):
    # the round scene as if its walls had read 0.99 minor / major (as shadows once made
    # them): the flow, read through that map, turns as in an elliptic view the other way
    # round, and the two together are round
    path, _, centre = scene
    cfg = config.load(None, ("camera.fps=60", f"camera.mm_per_px={MM}",
                             f"camera.center_px=[{centre[0]:.4f}, {centre[1]:.4f}]"))
    source = open_frames(str(path))
    wrong = Calibration(centre, MM, "config",
                        stretch=tuple(map(tuple, stretch_matrix(0.99, 30.0))))
    with caplog.at_level(logging.WARNING, logger="granflow"):
        cal = _flow_witnessed(wrong, cfg, source, source.info)
    assert cal.stretch is None and "not a tilt, not rectified" in caplog.text
    # the two together within the threshold of the flow's errors, not within 3 of them:
    # 0.0027 +- 0.0007 (the flow read 0.0073 of the map's 0.01; granflow's shear zone
    # answers a radial shift of the rings unevenly from ring to ring, docs/piv.md)
    assert cal.flow_eps < FLOW_TILT_Z * cal.flow_eps_err


@pytest.mark.slow
def test_a_camera_tilt_the_walls_miss_is_found_by_the_flow_and_rectified(tmp_path):
    """The camera scenes' 5.5 degree tilt: the walls' ellipticity is lost in how they look
    (exit 0 at 0.0086 Omega rms before); the flow's 2 phi harmonic finds it (7 of its
    errors), the frames are rectified, and the profile is within 0.005 (0.0046: an affine
    map leaves the tilt's perspective, 0.0046 with the true tilt as well)."""
    scene = camera_render("beads_tilt5", 1, tmp_path / "scene", frames=30)
    truth = json.loads((scene / "truth.json").read_text())
    sets = camera_truth_settings(truth, scale=True)
    out = tmp_path / "piv"
    result = CliRunner().invoke(main, ["piv", str(scene / "frames.h5"), "-o", str(out),
                                       *[a for s in sets for a in ("--set", s)]])
    assert result.exit_code == 0, result.output
    assert "the flow turns as in an elliptic view" in result.output
    with h5py.File(out / "piv.h5") as f:
        r, w = f["profile/r"][()], f["profile/omega_norm"][()]
        a = f["calibration"].attrs
        stretch, eps, err, phase = (a["stretch"], a["flow_eps"], a["flow_eps_err"],
                                    a["flow_phase_deg"])
    eps_true = 1 - truth["mm_per_px"] / truth["mm_per_px_minor"]
    assert abs(eps - eps_true) < 3 * err
    assert abs((phase - truth["camera"]["tilt_azimuth_deg"] + 90) % 180 - 90) < 15
    assert 1 - np.linalg.det(stretch) / np.linalg.norm(stretch, 2) ** 2 == pytest.approx(eps)
    prof = truth["profile"]
    seen = np.interp(r, prof["r_mm"], prof.get("omega_norm_seen", prof["omega_norm"]))
    assert np.sqrt(np.nanmean((w - seen) ** 2)) <= 0.005


def test_a_given_scale_is_warned_about_and_kept_or_refused_when_gross(scene, caplog):
    path = scene[0]
    with caplog.at_level(logging.WARNING, logger="granflow"):
        cal = calibration(path, f"camera.mm_per_px={MM * 1.01}")
    assert cal.mm_per_px == MM * 1.01 and cal.scale_method == "given"
    said = caplog.text
    assert "differ by" in said and f"{MM * 1.01:g}" in said  # both values, the given one used
    with pytest.raises(InputError, match="disagrees with the walls"):
        calibration(path, f"camera.mm_per_px={MM * 1.15}")


def test_a_given_scales_difference_from_the_walls_is_in_the_error_budget(scene, tmp_path):
    path = scene[0]
    for name, scale in (("right", MM), ("off", MM * 1.01)):
        result = CliRunner().invoke(main, ["piv", str(path), "-o", str(tmp_path / name), "-q",
                                           "--set", f"camera.mm_per_px={scale}"])
        assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "right" / "piv.h5") as f, \
            h5py.File(tmp_path / "off" / "piv.h5") as g:
        right, off = f["profile/omega_err_scale"][()], g["profile/omega_err_scale"][()]
        wrong = np.abs(g["profile/omega"][()] - f["profile/omega"][()])
        total = g["profile/omega_err"][()]
    assert np.nanmax(off) > 10 * np.nanmax(right)
    # the 1 % error the walls point at is what the profile is off by, and its bars say so
    assert np.nanmean(wrong <= 2 * total) > 0.9


def test_auto_geometry_within_its_bound(scene, tmp_path):
    path = scene[0]
    result = CliRunner().invoke(main, ["piv", str(path), "-o", str(tmp_path), "-q", "--set",
                                       'camera.mm_per_px="auto"'])
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "piv.h5") as f, h5py.File(path) as g:
        p, t = f["profile"], g["truth"]
        truth = ring_truth(t["r"][()], t["omega"][()], t["weight"][()],
                           np.append(p["r_lo"][()], p["r_hi"][()][-1]))
        err = (p["omega"][()] - truth) / OMEGA
    assert np.sqrt(np.nanmean(err**2)) <= 0.002


@pytest.mark.parametrize("variant, seed", [("beads_dark_walls", 1), ("beads_bright_walls", 2),
                                           ("beads_pincushion", 1)])
def test_camera_scenes_auto_axis_holds_the_truth_within_its_stated_error(variant, seed,
                                                                          tmp_path):
    """The glued beads' tops against a dark wall, lit like the grains, are taken back by
    the light's shift; a bright wall's edges, paint, are not: the axis within 3 of its
    stated errors of the truth in each coordinate, and known well enough not to be refused
    (the walls' axis was 0.66 px off dark walls at a stated 0.6, refused)."""
    scene = camera_render(variant, seed, tmp_path / "scene", frames=16)
    truth = json.loads((scene / "truth.json").read_text())
    cal = calibration(scene / "frames.h5", *camera_truth_settings(truth, scale=True),
                      'camera.center_px="auto"')
    off = np.subtract(cal.center_px, truth["center_px"])
    assert np.all(np.abs(off) <= 3 * cal.center_px_err), (off, cal.center_px_err)
    assert cal.center_px_err * cal.mm_per_px <= AXIS_ERR_MAX_MM


def test_walls_tops_seen_in_perspective_leave_the_auto_axis_to_the_flow(tmp_path):
    """A camera 0.5 m above walls 30 mm high, 7.8 mm off the axis: the walls' tops put the
    axis 1.2 px (0.5 mm) off the surface's, their edges agreeing; the outer wall's crossing
    lies 3.7 d beyond the grains' texture end, so the walls' axis's error carries the
    perspective, beyond AXIS_ERR_MAX_MM (refused naming camera.center_px before the flow's
    axis). The inner cylinder's top, as tall, hides the grains beside it: refused naming
    piv.margin; with it, the flow's axis, the surface's, within its errors of the truth."""
    scene = camera_render("beads_close_camera", 1, tmp_path / "scene", frames=16)
    truth = json.loads((scene / "truth.json").read_text())
    sets = (*camera_truth_settings(truth, scale=True), 'camera.center_px="auto"')
    with pytest.raises(InputError, match="set piv.margin"):
        calibration(scene / "frames.h5", *sets)
    cal = calibration(scene / "frames.h5", *sets, "piv.margin=5")
    assert cal.center_px_err * cal.mm_per_px > AXIS_ERR_MAX_MM  # the walls' alone
    assert cal.center_px_from == "flow"
    off = np.subtract(cal.center_px, truth["center_px"])
    assert np.all(np.abs(off) <= 3 * np.array(cal.center_px_flow_err)), off


def test_a_correct_given_axis_kept_and_a_grossly_wrong_one_refused_naming_the_key(scene,
                                                                               tmp_path):
    path, _, centre = scene
    cal = calibration(path, f"camera.mm_per_px={MM}",
                      f"camera.center_px=[{centre[0]:.4f}, {centre[1]:.4f}]")
    assert cal.method == "config+walls"
    assert np.all(np.abs(np.subtract(cal.center_px, centre)) <= 3 * cal.center_px_err)
    wrong = f"[{centre[0] + 12:.2f}, {centre[1] - 5:.2f}]"  # 13 px, 3.3 mm off
    result = CliRunner().invoke(main, ["piv", str(path), "-o", str(tmp_path), "-q", "--set",
                                       f"camera.mm_per_px={MM}", "--set",
                                       f"camera.center_px={wrong}"])
    lines = result.output.strip().splitlines()
    assert result.exit_code == 2 and len(lines) == 1, result.output
    assert "camera.center_px" in lines[0] and "from the axis the walls put" in lines[0]
    assert not (tmp_path / "piv.h5").exists()


# the shadows scene, scale given, finds its inner wall alone, the axis 1.5 px off at a
# stated +- 0.5: 0.0053 Omega rms while each ring's rows sat off its centre (a strict xfail
# until then), 0.0043 since (issue 21 item 3; docs/piv.md)
@pytest.mark.slow
@pytest.mark.parametrize("variant", ["beads_shadows", "beads_dark_walls"])
def test_camera_scenes_round_cells_never_tilted_nor_silently_wrong(variant, tmp_path):
    scene = camera_render(variant, 1, tmp_path / "scene", frames=30)
    truth = json.loads((scene / "truth.json").read_text())
    sets = camera_truth_settings(truth)
    for mode, camera in (("auto", ['camera.mm_per_px="auto"']),
                         ("scale", [f"camera.mm_per_px={truth['mm_per_px']:.8g}"])):
        out = tmp_path / mode
        result = CliRunner().invoke(main, ["piv", str(scene / "frames.h5"), "-o", str(out),
                                           *[a for s in sets + camera for a in ("--set", s)]])
        said = result.output
        assert "walls are ellipses" not in said
        assert "flow turns as in an elliptic view" not in said  # nor the flow's
        if mode == "scale":  # a correct scale is never what is refused
            assert "disagrees with the walls" not in said
        if result.exit_code == 2:  # refused: one line naming the key to set
            last = said.strip().splitlines()[-1]
            assert "camera.center_px" in last or "camera.mm_per_px" in last, said
            continue
        assert result.exit_code == 0, said
        with h5py.File(out / "piv.h5") as f:
            r, w = f["profile/r"][()], f["profile/omega_norm"][()]
            a = f["calibration"].attrs
            assert "stretch" not in a and a["flow_eps"] < FLOW_TILT_Z * a["flow_eps_err"]
        prof = truth["profile"]
        seen = np.interp(r, prof["r_mm"], prof.get("omega_norm_seen", prof["omega_norm"]))
        assert np.sqrt(np.nanmean((w - seen) ** 2)) <= 0.005, said


def lambertian_beads(n_px, d_px, light, seed, inside=None, floor=0.05):
    """Spheres of diameter d_px at random over an n_px square (the later on top), lit by a
    distant light along the unit vector `light` (image x, image y, towards the camera);
    only those whose centre `inside(x, y)` accepts. Drawn here, apart from both renderers."""
    rng = np.random.default_rng(seed)
    img = np.full((n_px, n_px), floor, np.float32)
    yy, xx = np.mgrid[:n_px, :n_px]
    a = d_px / 2
    n = int(1.3 * n_px * n_px / (math.pi * a * a))
    for x0, y0, albedo in zip(rng.uniform(0, n_px, n), rng.uniform(0, n_px, n),
                              rng.uniform(0.4, 1.0, n), strict=True):
        if inside is not None and not inside(x0, y0):
            continue
        box = (slice(max(0, int(y0 - a - 1)), int(y0 + a + 2)),
               slice(max(0, int(x0 - a - 1)), int(x0 + a + 2)))
        dx, dy = (xx[box] - x0) / a, (yy[box] - y0) / a
        on = dx * dx + dy * dy < 1
        nz = np.sqrt(np.clip(1 - dx * dx - dy * dy, 0, 1))
        shade = np.clip(dx * light[0] + dy * light[1] + nz * light[2], 0, None)
        img[box][on] = (0.15 + 0.85 * albedo * shade)[on]
    return img


@pytest.mark.parametrize("elevation", [60, 45, 30])
def test_lit_beads_shift_is_stated_towards_the_light_and_covers_the_patterns_shift(elevation):
    import cv2

    d = 8.0
    light = (math.cos(math.radians(elevation)), 0.0, math.sin(math.radians(elevation)))
    lit, above = (lambertian_beads(300, d, ray, seed=9) for ray in (light, (0, 0, 1)))
    # the same beads lit from above and from +x: how far the lit pattern looks shifted
    # (what the walls' edges and the PIV see), by phase correlation
    (shift_x, shift_y), _ = cv2.phaseCorrelate(above.astype(np.float64), lit.astype(np.float64))
    stated = lit_shift_px([lit], (150, 150), 40, 140, d)
    assert shift_x > 0.5 and abs(shift_y) < 0.1
    # towards the light, at least the pattern's shift and not grossly more: LIT_SHIFT_D
    # was measured on the camera scenes' shading (ambient and specular); on pure
    # Lambertian beads it states 2-3x the shift
    assert shift_x <= stated[0] <= 4 * shift_x and abs(stated[1]) < 0.2
    assert np.hypot(*lit_shift_px([above], (150, 150), 40, 140, d)) < 0.15


@pytest.mark.parametrize("face", [0.95, 0.02])
def test_the_grains_texture_ends_where_the_grains_end_whatever_the_wall_looks_like(face):
    # beads inside r < R; beyond, a wall face 4 px wide, bright or dark, then a plain top
    # (grey): the half-level crossing of the intensity lands on the face for the bright
    # one, the texture's end stays at the grains
    n, d, r_wall = 420, 6.0, 180.0
    c = (n - 1) / 2
    frames = []
    for seed in range(2):
        img = lambertian_beads(n, d, (0, 0, 1), seed,
                               inside=lambda x, y: math.hypot(x - c, y - c) < r_wall - d / 2)
        r = np.hypot(*np.mgrid[:n, :n] - c)
        img[r >= r_wall] = face
        img[r >= r_wall + 4] = 0.5
        frames.append(img)
    edge = texture_edge_px(frames, (c, c), r_wall, 80.0, d, inward=False)
    assert abs(edge - r_wall) < 0.3 * d


def test_walls_scale_moved_or_widened_by_its_witness_only_where_they_disagree():
    # R_o = 99 mm, d = d_wall = 2 mm, at 0.2 mm/px: R_o at 495 px. The texture ending at
    # 494.5 px (0.05 d inside: beads) or 504 px (at the glued layer's far side) is no reason;
    # ending 3 % inside where the walls put R_o, the walls' crossings are on the wall and R_o
    # is taken at the texture's end, to 0.3 d; ending 3 % beyond (more than the glued layer
    # explains), the walls' value stays and its error covers the difference
    for edge in (494.5, 504.0):
        assert witnessed_scale(0.2, 0.0002, 99.0, edge, 2.0, 2.0) == (0.2, 0.0002)
    value, err = witnessed_scale(0.2, 0.0002, 99.0, 495 / 1.03, 2.0, 2.0)
    assert value == pytest.approx(0.2 * 1.03, rel=1e-9)
    assert err == pytest.approx(value * 0.3 * 2.0 / 99.0, rel=1e-9)
    value, err = witnessed_scale(0.2, 0.0002, 99.0, 495 * 1.03, 2.0, 2.0)
    assert value == 0.2 and err == pytest.approx(0.2 * 0.03, rel=1e-6)
    assert witnessed_scale(0.2, 0.0002, 99.0, math.nan, 2.0, 2.0) == (0.2, 0.0002)


def test_camera_scene_bright_walls_scale_taken_where_the_grains_texture_ends(built_once):
    # bright walls put the walls' crossings on the walls' tops seen in perspective (2-3.6 %
    # off); their grains' texture ends inside them, so R_o is taken there, to 0.3 d (0.6 %
    # of R_o): the value within 1 % and its error covering the truth; auto's cost rule
    # (piv.measurement) then refuses naming camera.mm_per_px, and the correct scale given is
    # kept (the scene rendered once: test_calibration_walls reads it too)
    scene = camera_scene_once(built_once, "beads_bright_walls", 2, 12)
    truth = json.loads((scene / "truth.json").read_text())
    sets = camera_truth_settings(truth) + ['camera.center_px="auto"']
    auto = calibration(scene / "frames.h5", *sets, 'camera.mm_per_px="auto"')
    assert abs(auto.mm_per_px_walls / truth["mm_per_px"] - 1) < 0.01
    assert abs(auto.mm_per_px_walls - truth["mm_per_px"]) < 1.5 * auto.mm_per_px_walls_err
    cal = calibration(scene / "frames.h5", *sets, f"camera.mm_per_px={truth['mm_per_px']}")
    assert cal.scale_method == "given" and cal.stretch is None
