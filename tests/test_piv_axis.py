"""The cell's axis witnessed by the flow (granflow.piv.tilt.combine_axis, flow_witness)
against exact truth: the harmonic estimator on per-sector displacements of a known axis
offset and noise, and the whole witness on a texture turning rigidly, or sheared, about a
known axis off the point the rings are drawn about."""

import math

import cv2
import numpy as np
import pytest
from scipy.special import erfc

from granflow import config
from granflow.frames.readers import open_frames
from granflow.piv.geometry import first_ring_radius
from granflow.piv.polar import Calibration
from granflow.piv.tilt import combine_axis, flow_witness, harmonic_fit


def synthetic_rings(rng, delta, noise, attenuation=0.99):
    """Per-sector displacements of rings r = 230-400 px turning at s(r) = 0.5 exp(-(r - 230)
    / 25) samples per frame, read about a point `delta` (px, x right and y up) off the
    axis: s + (delta . e_r(phi)) h, h = s / r + ds/dr, a 2 phi term (a tilt) and Gaussian
    noise of `noise` per sector."""
    r = np.arange(232.0, 400.0, 4.0)
    s = 0.5 * np.exp(-(r - 230) / 25)
    h = s / r - s / 25  # exactly
    phi = 2 * math.pi * (np.arange(16) + 0.5) / 16
    one = delta[0] * np.cos(phi) + delta[1] * np.sin(phi)
    values = (s[:, None] + attenuation * h[:, None] * one[None, :]
              + 1e-3 * np.cos(2 * phi[None, :] - 0.7)
              + noise * rng.standard_normal((r.size, 16)))
    fits = [harmonic_fit(phi, v, np.full(16, noise)) for v in values]
    return r, fits, s


@pytest.mark.parametrize("delta", [(0.0, 0.0), (0.3, -0.2), (-2.0, 1.5)])
def test_axis_estimator_recovers_the_offset_and_its_error(delta):
    rng = np.random.default_rng(7)
    # the correction to the centre, in the image (y down): -delta_x, +delta_y
    truth = np.array([-delta[0], delta[1]])
    pulls = []
    for _ in range(300):
        r, fits, s = synthetic_rings(rng, delta, noise=2e-3)
        axis = combine_axis(r, fits, s, 0.99)
        pulls.append((axis.offset - truth) / axis.err)
    pulls = np.array(pulls)
    # unbiased (np.gradient's slope stands in for the exact one) and the stated errors
    # cover the spread (each ring's widened by its own Birge ratio where above 1: a bit
    # more than the noise they already carry)
    assert np.all(np.abs(pulls.mean(axis=0)) < 3 / math.sqrt(len(pulls)) + 0.05)
    assert np.all((pulls.std(axis=0) > 0.8) & (pulls.std(axis=0) < 1.05))


def test_axis_estimator_maps_the_offset_through_the_planes_stretch():
    """Rings drawn in a rectified plane: the offset found there is taken to the image by
    the plane's map (a correction of the centre in image px)."""
    rng = np.random.default_rng(3)
    r, fits, s = synthetic_rings(rng, (1.0, 0.5), noise=1e-4)
    m = np.array([[1.01, 0.004], [0.004, 0.995]])
    plain = combine_axis(r, fits, s, 0.99)
    mapped = combine_axis(r, fits, s, 0.99, stretch=tuple(map(tuple, m)))
    np.testing.assert_allclose(mapped.offset, m @ plain.offset, rtol=1e-12)
    np.testing.assert_allclose(mapped.cov, m @ plain.cov @ m.T, rtol=1e-12)


MM = 0.25
SHAPE = (400, 400)
AXIS = (201.3, 198.6)  # the texture's true axis, px


def turning_texture(omega, frames, seed, d_px=8.0):
    """A random texture of features about an eighth of a bead (d_px) turning about AXIS
    at omega(rho) rad per frame (rho in px), drawn exactly by resampling one texture
    (bicubic) along each pixel's circle: frames (frames, ny, nx) uint8."""
    rng = np.random.default_rng(seed)
    ny, nx = SHAPE
    tex = cv2.GaussianBlur(rng.standard_normal(SHAPE).astype(np.float32), (0, 0), d_px / 8)
    tex = (tex - tex.mean()) / tex.std()
    y, x = np.mgrid[0:ny, 0:nx].astype(np.float64)
    rho = np.hypot(x - AXIS[0], y - AXIS[1])
    psi = np.arctan2(-(y - AXIS[1]), x - AXIS[0])  # counter-clockwise as displayed
    rate = omega(rho)
    out = np.empty((frames, ny, nx), np.uint8)
    for t in range(frames):
        a = psi - rate * t
        mx = (AXIS[0] + rho * np.cos(a)).astype(np.float32)
        my = (AXIS[1] - rho * np.sin(a)).astype(np.float32)
        img = cv2.remap(tex, mx, my, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
        out[t] = np.clip(128 + 40 * img, 0, 255).astype(np.uint8)
    return out


FLOWS = {"rigid": lambda rho: np.full_like(rho, 0.004),
         "sheared": lambda rho: 0.003 * erfc((rho * MM - 30) / 5)}


@pytest.mark.parametrize("flow", ["rigid", "sheared"])
def test_the_flow_finds_a_known_axis_off_the_rings_centre_within_its_errors(flow):
    """Rings drawn 0-3 px off the texture's axis: the axis found (the centre plus the
    offset) holds the truth within its stated errors, over 3 textures and 4 offsets."""
    cfg = config.load(None, ("cell.r_inner=20", "cell.r_outer=45", "cell.d_bulk=2",
                             "cell.d_wall=2", f"camera.mm_per_px={MM}", "camera.fps=60"))
    pulls = []
    for seed in (1, 2, 3):
        stack = turning_texture(FLOWS[flow], 30, seed)
        for off in ((0.0, 0.0), (0.7, -0.4), (-1.5, 0.0), (2.1, 2.1)):
            centre = (AXIS[0] + off[0], AXIS[1] + off[1])
            seen = flow_witness(open_frames(stack), Calibration(centre, MM, "config"), cfg,
                                first_ring_radius(cfg.cell))
            found = np.add(centre, seen.axis.offset)
            assert seen.axis.err.max() < 0.25  # a texture turning well pins the axis
            pulls.append((found - AXIS) / seen.axis.err)
    pulls = np.array(pulls)
    assert np.all(np.abs(pulls) < 3.5), pulls
    assert 0.4 < np.sqrt(np.mean(pulls**2)) < 1.5, pulls


def test_a_camera_scene_the_walls_refused_on_the_axis_passes_with_the_flows(tmp_path):
    """A camera 0.5 m above walls 30 mm high, 7.8 mm off the axis: the walls' tops in
    perspective put the axis only to +- 1.1 px (refused, naming camera.center_px, before
    the flow's axis). The inner cylinder's top, as tall, hides the grains within 3.6 mm of
    it: refused with the piv.margin that clears it (its rings read the top: 0.0073 Omega
    rms, exit 0, once the axis was the flow's). With that margin, the flow's axis holds the
    truth within its stated errors, and the profile is within the issue's line."""
    import json

    import h5py
    from camerascenes import render
    from click.testing import CliRunner
    from scenes import camera_truth_settings

    from granflow.cli import main

    scene = render("beads_close_camera", 1, tmp_path / "scene", frames=16)
    truth = json.loads((scene / "truth.json").read_text())
    sets = camera_truth_settings(truth, scale=True) + ['camera.center_px="auto"']

    def run(*more):
        args = [a for s in sets + list(more) for a in ("--set", s)]
        return CliRunner().invoke(main, ["piv", str(scene / "frames.h5"), "-o",
                                         str(tmp_path / "out"), "-q", *args])

    refused = run()
    lines = refused.output.strip().splitlines()
    assert refused.exit_code == 2 and len(lines) == 1, refused.output
    assert "set piv.margin = 5" in lines[0] and not (tmp_path / "out" / "piv.h5").exists()
    result = run("piv.margin=5")
    assert result.exit_code == 0, result.output
    with h5py.File(tmp_path / "out" / "piv.h5") as f:
        a = f["calibration"].attrs
        assert a["center_px_from"] == "flow"
        assert a["center_px_err"] * truth["mm_per_px"] > 0.25  # the walls' alone: refused
        off = np.subtract(a["center_px"], truth["center_px"])
        assert np.all(np.abs(off) <= 3 * a["center_px_flow_err"]), (off,
                                                                    a["center_px_flow_err"])
        # known to within the limit, and better than the walls by half: the lit shift's
        # half (0.32 px) dominates its error
        assert a["center_px_flow_err"].max() * truth["mm_per_px"] <= 0.25
        assert a["center_px_flow_err"].max() < 0.5 * a["center_px_err"]
        r, w = f["profile/r"][()], f["profile/omega_norm"][()]
    prof = truth["profile"]
    seen = np.interp(r, prof["r_mm"], prof.get("omega_norm_seen", prof["omega_norm"]))
    kept = np.isfinite(w)
    assert kept.sum() > 20 and np.sqrt(np.mean((w - seen)[kept] ** 2)) <= 0.005
