"""PIV on synthetic frames with known truth (docs/physics.md section 6; issue: accuracy)."""

import h5py
import numpy as np
import pytest
from scenes import QUIET, camera_truth_settings, render, render_once

from granflow import config
from granflow.errors import InputError
from granflow.stages import piv as stage
from granflow.synthetic.truth import ring_truth

OMEGA = 0.15


def measure(frames, out, *overrides):
    cfg = config.load(None, overrides)
    stage.run(cfg, [frames], out, QUIET)
    return measured(frames, out)


def measured(frames, out):
    """The profile in out/piv.h5 of `frames`, with the rings' truth."""
    with h5py.File(frames) as f:
        t = f["truth"]
        truth_args = (t["r"][()], t["omega"][()], t["weight"][()])
    with h5py.File(out / "piv.h5") as f:
        p = f["profile"]
        edges = np.append(p["r_lo"][()], p["r_hi"][()][-1])
        return {"omega": p["omega"][()], "err": p["omega_err"][()], "flag": p["flag"][()],
                "truth": ring_truth(*truth_args, edges), "file": f.filename}


def rms(m):
    return float(np.sqrt(np.mean(((m["omega"] - m["truth"]) / OMEGA) ** 2)))


@pytest.fixture(scope="module")
def default_scene(built_once):
    return render_once(built_once)


@pytest.fixture(scope="module")
def default_piv(default_scene, built_once):
    """The folder of the default scene's PIV with a time series (windows of 40 frames),
    measured once for the profile's test and the series': the profile is bit-identical to
    a run without the series (every dataset of /profile, checked)."""
    return built_once("piv-accuracy-default", lambda out: measure(
        default_scene, out, "piv.series_window=40"))


def test_default_scene_within_0_002_with_error_bars_that_cover_the_truth(default_scene,
                                                                          default_piv):
    m = measured(default_scene, default_piv)
    assert np.all(m["flag"] == 0)
    assert rms(m) <= 0.002  # every ring, both walls included
    inside = np.abs(m["omega"] - m["truth"]) <= 2 * m["err"]
    assert inside.mean() >= 0.85  # 2 standard errors: 95 % expected


@pytest.mark.slow
def test_rigid_rotation_is_measured_without_bias(tmp_path):
    frames = render(tmp_path / "rigid", 'synth.profile="eq3"', "synth.eq3=[0,1,0,1,0,80,5]",
                    "synth.frames=40")
    m = measure(frames, tmp_path)
    assert np.max(np.abs(m["omega"] / OMEGA - 1)) < 3e-4


# half the default scene's 100 frames: under these five conditions the rms (0.0011-0.0015
# over scene seeds 1-3) and the stated errors (rms 0.0020-0.0023) were those of 100 frames
# (0.0013-0.0015, 0.0020-0.0022); renewal (rms 0.0041 at 100 frames) keeps all 100
@pytest.mark.slow
@pytest.mark.parametrize(("condition", "n_frames"), [
    ("synth.noise=10", 50), ("synth.flicker=0.1", 50), ("synth.blur=0.5", 50),
    ("synth.contrast=0.2", 50), ("synth.jitter=0.05", 50), ("synth.renew=0.2", 100),
])
def test_stability_conditions_stay_within_0_005(tmp_path, condition, n_frames):
    frames = render(tmp_path / "scene", condition, f"synth.frames={n_frames}")
    m = measure(frames, tmp_path)
    assert np.all(m["flag"] == 0)
    assert rms(m) <= 0.005


def test_axis_given_3_px_off_is_refined_from_the_walls(default_scene, tmp_path):
    with h5py.File(default_scene) as f:
        cx, cy = f.attrs["center_px"]
    m = measure(default_scene, tmp_path, f"camera.center_px=[{cx + 3},{cy}]")
    assert rms(m) <= 0.005
    with h5py.File(m["file"]) as f:
        found = f["calibration"].attrs["center_px"]
    assert np.hypot(found[0] - cx, found[1] - cy) < 0.2


@pytest.mark.slow
def test_auto_finds_an_off_centre_axis(tmp_path):
    frames = render(tmp_path / "off", "synth.center_offset_px=[3.2,-2.1]", "synth.frames=30")
    with h5py.File(frames) as f:
        cx, cy = f.attrs["center_px"]
    # "auto" given explicitly: the axis stored in the file is ignored
    m = measure(frames, tmp_path, 'camera.center_px="auto"')
    with h5py.File(m["file"]) as f:
        found = f["calibration"].attrs["center_px"]
        assert f["calibration"].attrs["method"] == "auto"
    assert np.hypot(found[0] - cx, found[1] - cy) < 0.2
    assert rms(m) <= 0.003


@pytest.mark.slow
def test_what_cannot_be_measured_is_flagged(tmp_path):
    # a refusal needs no fine pixels (0.5 mm/px: 1.6 CPU-s, 4.3 at the default 0.2)
    flat = render(tmp_path / "flat", "synth.contrast=0", "synth.frames=20",
                  "camera.mm_per_px=0.5")
    with pytest.raises(InputError, match="no ring could be measured"):  # never a NaN profile
        measure(flat, tmp_path / "a")
    # 2 frames/s: the inner rings move ~20 px between frames, beyond the search range
    fast = render(tmp_path / "fast", "camera.fps=2", "synth.frames=20")
    m = measure(fast, tmp_path / "b", "piv.max_shift=8")
    assert np.any(m["flag"][:5] & 2) and np.all(np.isnan(m["omega"][m["flag"] > 0]))
    good = m["flag"] == 0
    assert good.any() and np.all(np.abs(m["omega"] - m["truth"])[good] / OMEGA < 0.01)


def test_time_resolved_series(default_piv):
    with h5py.File(default_piv / "piv.h5") as f:
        t, series = f["series/t"][()], f["series/omega"][()]
        profile = f["profile/omega"][()]
    assert series.shape == (4, profile.size)  # windows of 40 frames, half overlapping
    assert np.all(np.diff(t) > 0)
    assert np.nanmax(np.abs(series - profile) / OMEGA) < 0.02


def sheared_omega_norm(r):
    """omega / OMEGA of sheared_texture at radius r (mm): rigid inside 57 mm, falling
    linearly to rest at 99."""
    return np.clip(1 - (r - 57) / 42, 0, 1)


def sheared_texture(size: int, mm: float, frames: int, seed: int):
    """Frames of a continuous texture (no grains) sheared about an axis off the image's
    centre: each point turns at omega(rho) = OMEGA (1 - (rho - 57) / 42) between the walls
    of 57 and 99 mm (rigid inside), so a ring measures omega at the mean radius of its
    rows exactly; drawn here with OpenCV, apart from both renderers. (frames, axis)."""
    import cv2

    rng = np.random.default_rng(seed)
    centre = ((size - 1) / 2 + 3.3, (size - 1) / 2 - 2.1)
    texture = cv2.GaussianBlur(rng.standard_normal((size, size)).astype(np.float32), (0, 0),
                               0.5 / mm)
    texture = 128 + 40 * texture / texture.std()
    y, x = np.mgrid[:size, :size].astype(np.float32)
    dx, dy = x - centre[0], centre[1] - y
    rho = np.hypot(dx, dy) * mm
    omega = OMEGA * sheared_omega_norm(rho)
    stack = []
    for k in range(frames):
        turn = -omega * k / 60.0  # where the texture now here was at t = 0
        xs = centre[0] + dx * np.cos(turn) - dy * np.sin(turn)
        ys = centre[1] - (dx * np.sin(turn) + dy * np.cos(turn))
        stack.append(np.clip(cv2.remap(texture, xs, ys, cv2.INTER_CUBIC), 0, 255)
                     .astype(np.uint8))
    return np.stack(stack), centre


@pytest.mark.parametrize("mm", [0.44, 0.25])
def test_each_ring_measures_at_its_stated_radius(mm):
    # rows spread over the gap regardless of the rings sat up to half a row off a ring's
    # centre (2.3 working px a ring at 0.44 mm/px), and a wall ring stood at its centre
    # though it keeps only the rows away from the wall: errors of that offset times the
    # gradient. Measured over seeds 1-4, rms error / rms stated random error: 2.1-3.0
    # before, 1.0-1.15 now; the wall rings 0.004-0.0095 Omega off before, 0.0019 at most now.
    from granflow.piv import measure as piv_measure

    stack, centre = sheared_texture(round(512 * 0.44 / mm), mm, 30, seed=3)
    cfg = config.load(None, (f"camera.mm_per_px={mm}", "camera.fps=60",
                             f"camera.center_px=[{centre[0]}, {centre[1]}]",
                             "piv.refine_center=false", "piv.drive_check=false"))
    res = piv_measure(stack, cfg)
    error = res.omega_norm - sheared_omega_norm(res.r)
    assert np.all(np.isfinite(error))
    assert np.sqrt(np.mean(error**2)) <= 1.5 * np.sqrt(np.mean((res.omega_err_stat / OMEGA)**2))
    assert np.all(np.abs(error[[0, -1]]) <= 0.003)


@pytest.mark.slow
def test_a_steep_zone_on_coarse_pixels_of_both_families(tmp_path):
    # 2.3-2.5 working px to a 1 mm ring, the zone steep (both given, 30 frames): the rows'
    # offset from each ring's centre was the largest error. Before / after, Omega rms:
    # granflow's scene at 0.4 mm/px, a zone of 5 mm at 64 mm: 0.0055 / 0.0007; the camera
    # scenes' axis off the image centre (0.48 mm/px): 0.0057 / 0.0022
    import json

    from camerascenes import render as camera_render

    frames = render(tmp_path / "granflow", "camera.mm_per_px=0.4", "synth.frames=30",
                    "synth.r_w=64", "synth.xi=5", "synth.center_offset_px=[4.3,-3.1]")
    with h5py.File(frames) as f:
        centre = f["frames"].attrs["center_px"]
    m = measure(frames, tmp_path / "piv", "camera.mm_per_px=0.4",
                f"camera.center_px=[{centre[0]}, {centre[1]}]")
    assert rms(m) <= 0.003

    scene = camera_render("beads_off_centre", 1, tmp_path / "camera", frames=30)
    truth = json.loads((scene / "truth.json").read_text())
    cfg = config.load(None, camera_truth_settings(truth, scale=True, axis=True))
    stage.run(cfg, [scene / "frames.h5"], tmp_path / "camera_piv", QUIET)
    with h5py.File(tmp_path / "camera_piv" / "piv.h5") as f:
        r, w = f["profile/r"][()], f["profile/omega_norm"][()]
    prof = truth["profile"]
    seen = np.interp(r, prof["r_mm"], prof["omega_norm_seen"])
    assert np.sqrt(np.nanmean((w - seen) ** 2)) <= 0.003


@pytest.mark.parametrize("frames, noise, warned", [(30, 0, False), (12, 60, True)])
def test_a_profile_expected_beyond_0_005_is_not_passed_silently(frames, noise, warned,
                                                                caplog):
    # the sheared texture as above: clean over 30 frames (0.0015 rms, expected 0.0023), and
    # 12 noisy frames (0.017 rms, expected 0.024, nearly all of it random)
    from granflow.piv import measure as piv_measure
    from granflow.piv.checks import EXPECTED_RMS_MAX
    from granflow.piv.measurement import RADIAL_PX, RADIAL_PX_EXPECTED

    stack, centre = sheared_texture(512, 0.44, frames, seed=3)
    if noise:
        rng = np.random.default_rng(1)
        stack = np.clip(stack + rng.normal(0, noise, stack.shape), 0, 255).astype(np.uint8)
    cfg = config.load(None, ("camera.mm_per_px=0.44", "camera.fps=60",
                             f"camera.center_px=[{centre[0]}, {centre[1]}]",
                             "piv.refine_center=false", "piv.drive_check=false"))
    with caplog.at_level("WARNING", logger="granflow"):
        res = piv_measure(stack, cfg)
    actual = np.sqrt(np.nanmean((res.omega_norm - sheared_omega_norm(res.r))**2))
    said = [r.getMessage() for r in caplog.records if "expected to be off" in r.getMessage()]
    assert bool(said) == warned
    expected = res.expected_error(RADIAL_PX_EXPECTED / RADIAL_PX)["total"]
    assert (expected > EXPECTED_RMS_MAX) == warned
    assert (actual > EXPECTED_RMS_MAX) == warned  # what it warns of is so
    if warned:
        assert "more frames (this recording has 12)" in said[0]


def _expected_error_said(caplog, stack, sets):
    """measure() of `stack` with `sets` and the log records that give its expected error."""
    from granflow.piv import measure as piv_measure

    with caplog.at_level("INFO", logger="granflow"):
        res = piv_measure(stack, config.load(None, sets))
    return res, [r for r in caplog.records if "expected to be off" in r.getMessage()]


@pytest.mark.parametrize("mm, said_at", [(0.25, None), (0.44, "INFO")])
def test_a_profile_expected_beyond_0_002_says_so_below_a_warning(mm, said_at, caplog):
    # the sheared texture over 30 frames: at 0.25 mm/px expected 0.0013 Omega rms (actual
    # 0.0006): nothing said; at 0.44 mm/px (4.5 px per bead) expected 0.0023, radial 0.0019
    # of it (actual 0.0015): an info line naming finer pixels, not a warning
    from granflow.piv.checks import EXPECTED_RMS_AIM, EXPECTED_RMS_MAX
    from granflow.piv.measurement import RADIAL_PX, RADIAL_PX_EXPECTED

    stack, centre = sheared_texture(round(512 * 0.44 / mm), mm, 30, seed=3)
    res, said = _expected_error_said(caplog, stack, (
        f"camera.mm_per_px={mm}", "camera.fps=60",
        f"camera.center_px=[{centre[0]}, {centre[1]}]", "piv.refine_center=false",
        "piv.drive_check=false"))
    parts = res.expected_error(RADIAL_PX_EXPECTED / RADIAL_PX)
    assert (parts["total"] > EXPECTED_RMS_AIM) == bool(said_at)
    assert [r.levelname for r in said] == ([said_at] if said_at else [])
    if said_at:
        text = said[0].getMessage()
        assert f"more than {EXPECTED_RMS_AIM:g}" in text and f"{EXPECTED_RMS_MAX:g}" not in text
        assert "Mostly radial: finer pixels" in text and "4.5 px per bead" in text
        actual = np.sqrt(np.nanmean((res.omega_norm - sheared_omega_norm(res.r))**2))
        assert actual <= parts["total"]


@pytest.mark.slow
def test_the_camera_scenes_steep_zone_on_coarse_pixels_is_said_to_need_finer(caplog,
                                                                            tmp_path):
    # the camera family's grains at rest (a steep zone against the inner wall, 4.6 px per
    # bead), true axis and scale: 0.0026 Omega rms, the random part 0.0003; expected 0.0031,
    # the radial part (at 9 px per bead, 1024 px: 0.0017, expected 0.0016; docs/piv.md)
    import json

    from camerascenes import render as camera_render

    from granflow.frames.readers import open_frames
    from granflow.piv.checks import EXPECTED_RMS_AIM
    from granflow.piv.measurement import RADIAL_PX, RADIAL_PX_EXPECTED

    scene = camera_render("beads_rest", 1, tmp_path / "camera", frames=30)
    truth = json.loads((scene / "truth.json").read_text())
    res, said = _expected_error_said(
        caplog, open_frames(str(scene / "frames.h5")),
        (*camera_truth_settings(truth, scale=True, axis=True), "piv.refine_center=false"))
    prof = truth["profile"]
    actual = np.sqrt(np.nanmean((res.omega_norm
                                 - np.interp(res.r, prof["r_mm"], prof["omega_norm_seen"]))**2))
    parts = res.expected_error(RADIAL_PX_EXPECTED / RADIAL_PX)
    assert [r.levelname for r in said] == ["INFO"]
    assert "Mostly radial: finer pixels" in said[0].getMessage()
    assert parts["radial"] > 3 * parts["random"]
    assert EXPECTED_RMS_AIM < actual <= parts["total"]  # what it says is so
