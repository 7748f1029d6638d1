"""PIV on synthetic frames with known truth (docs/physics.md section 6; issue: accuracy)."""

import h5py
import numpy as np
import pytest
from scenes import QUIET, render, render_once

from granflow import config
from granflow.errors import InputError
from granflow.stages import piv as stage
from granflow.synthetic.truth import ring_truth

OMEGA = 0.15


def measure(frames, out, *overrides):
    cfg = config.load(None, overrides)
    stage.run(cfg, [frames], out, QUIET)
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


def test_default_scene_within_0_002_with_error_bars_that_cover_the_truth(default_scene,
                                                                          tmp_path):
    m = measure(default_scene, tmp_path)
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
    flat = render(tmp_path / "flat", "synth.contrast=0", "synth.frames=20")
    with pytest.raises(InputError, match="no ring could be measured"):  # never a NaN profile
        measure(flat, tmp_path / "a")
    # 2 frames/s: the inner rings move ~20 px between frames, beyond the search range
    fast = render(tmp_path / "fast", "camera.fps=2", "synth.frames=20")
    m = measure(fast, tmp_path / "b", "piv.max_shift=8")
    assert np.any(m["flag"][:5] & 2) and np.all(np.isnan(m["omega"][m["flag"] > 0]))
    good = m["flag"] == 0
    assert good.any() and np.all(np.abs(m["omega"] - m["truth"])[good] / OMEGA < 0.01)


def test_time_resolved_series(default_scene, tmp_path):
    measure(default_scene, tmp_path, "piv.series_window=40")
    with h5py.File(tmp_path / "piv.h5") as f:
        t, series = f["series/t"][()], f["series/omega"][()]
        profile = f["profile/omega"][()]
    assert series.shape == (4, profile.size)  # windows of 40 frames, half overlapping
    assert np.all(np.diff(t) > 0)
    assert np.nanmax(np.abs(series - profile) / OMEGA) < 0.02
