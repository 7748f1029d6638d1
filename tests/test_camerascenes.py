"""The independent camera-scene generator (tests/camerascenes) checked against what a
camera must show: rigid rotation is a rotation of the image, rings of known radius land
where the stored axis and scale put them, the lens and tilt bend them as stated."""

import json

import cv2
import h5py
import numpy as np
import pytest
from camerascenes import CLASSIC_VARIANTS, VARIANTS, render

# a clean record: no sensor noise, even light, no shadows, a level undistorted camera
CLEAN = {**VARIANTS["beads_dark_walls"], "noise": 0.0, "vignetting": 0.0, "gradient": 0.0,
         "shadow": 0.0, "distortion": 0.0, "tilt_deg": 0.0}
CLEAN_CLASSIC = {**CLASSIC_VARIANTS["classic_dark_walls"], "noise": 0.0, "vignetting": 0.0,
                 "gradient": 0.0, "shadow": 0.0, "distortion": 0.0, "tilt_deg": 0.0}
RINGS = {**CLEAN, "grains": "rings", "ring_radii": [66.0, 80.0, 94.0], "ring_width": 1.5,
         "interstice": 0.1}


def _load(out):
    with h5py.File(out / "frames.h5") as f:
        frames, attrs = f["frames"][:], dict(f["frames"].attrs)
    return frames, attrs, json.loads((out / "truth.json").read_text())


@pytest.mark.parametrize("name", sorted({**VARIANTS, **CLASSIC_VARIANTS}))
def test_every_variant_renders(name, tmp_path):
    frames, attrs, truth = _load(render(name, 3, tmp_path, frames=2, size_px=160))
    p = {**VARIANTS, **CLASSIC_VARIANTS}[name]
    assert frames.shape == (2, 160, 160)
    assert frames.dtype == (np.uint8 if p["bits"] == 8 else np.uint16)
    assert set(attrs) == {"fps"}  # the scale and axis are what is measured
    assert truth["variant"] == name and truth["round"] == (p["tilt_deg"] == 0)
    assert 0 < truth["center_px"][0] < 160 and 0 < truth["center_px"][1] < 160
    prof = np.array(truth["profile"]["omega_norm"])
    assert np.all(np.isfinite(prof)) and prof.min() >= -1e-9 and prof.max() <= 1 + 1e-9
    assert frames.std() > 0.02 * frames.max()


def test_deterministic_per_seed(tmp_path):
    a, _, ta = _load(render("beads_noisy", 5, tmp_path / "a", frames=3, size_px=200))
    b, _, tb = _load(render("beads_noisy", 5, tmp_path / "b", frames=3, size_px=200))
    c, _, _ = _load(render("beads_noisy", 6, tmp_path / "c", frames=3, size_px=200))
    assert np.array_equal(a, b) and ta == tb
    assert not np.array_equal(a, c)


@pytest.mark.parametrize(("grains", "cell"), [("beads", CLEAN), ("gravel", CLEAN),
                                             ("beads", CLEAN_CLASSIC)])
def test_rigid_rotation_is_the_first_frame_rotated(grains, cell, tmp_path):
    """Everything inside the outer wall's glued beads turns at Ω: frame k is frame 0 turned
    counter-clockwise (as displayed) by Ω t about center_px, up to resampling (with and
    without an inner cylinder)."""
    p = {**cell, "grains": grains, "profile": {"kind": "rigid"}}
    frames, _, truth = _load(render(p, 1, tmp_path, frames=31, size_px=400))
    cx, cy = truth["center_px"]
    r_px = np.hypot(*np.mgrid[0:400, 0:400][::-1] - np.array([cx, cy])[:, None, None])
    band = (r_px > 20) & (r_px < (truth["r_outer"] - 3 * truth["d_bulk"]) / truth["mm_per_px"])
    first = frames[0].astype(np.float32)
    last = frames[-1].astype(np.float32)
    angle = np.degrees(truth["omega"] * 30 / truth["fps"])

    def misfit(deg):
        turned = cv2.warpAffine(first, cv2.getRotationMatrix2D((cx, cy), deg, 1.0),
                                (400, 400), flags=cv2.INTER_CUBIC)
        return np.sqrt(np.mean((turned - last)[band] ** 2))

    assert misfit(angle) < 0.25 * misfit(0.0)
    assert misfit(angle) < 0.5 * misfit(-angle) and misfit(angle) < misfit(1.1 * angle)


def _ring_points(frame, truth, radius_mm, halfwidth_mm=3.0):
    """(x, y, weight) of the pixels of the ring drawn at radius_mm (a band around where the
    truth puts it, background taken off)."""
    cx, cy = truth["center_px"]
    y, x = np.mgrid[0:frame.shape[0], 0:frame.shape[1]].astype(float)
    r_mm = np.hypot(x - cx, y - cy) * truth["mm_per_px"]
    sel = np.abs(r_mm - radius_mm) < halfwidth_mm
    w = np.maximum(frame[sel].astype(float) - np.median(frame[sel]), 0)
    return x[sel], y[sel], w


def _circle_fit(x, y, w):
    """Weighted algebraic (Kasa) circle fit: centre and radius."""
    a = np.stack([x, y, np.ones_like(x)], axis=1) * np.sqrt(w)[:, None]
    b = (x * x + y * y) * np.sqrt(w)
    (c0, c1, c2), *_ = np.linalg.lstsq(a, b, rcond=None)
    cx, cy = c0 / 2, c1 / 2
    return cx, cy, np.sqrt(c2 + cx * cx + cy * cy)


def test_rings_land_at_the_stored_axis_and_scale(tmp_path):
    frames, _, truth = _load(render(RINGS, 2, tmp_path, frames=1, size_px=500))
    for radius in RINGS["ring_radii"]:
        cx, cy, rad = _circle_fit(*_ring_points(frames[0], truth, radius))
        assert abs(cx - truth["center_px"][0]) < 0.05 and abs(cy - truth["center_px"][1]) < 0.05
        assert rad * truth["mm_per_px"] == pytest.approx(radius, rel=2e-4)


@pytest.mark.parametrize("distortion", [0.004, -0.004])
def test_lens_distortion_bends_rings_as_stated(distortion, tmp_path):
    """A ring at image radius rho from the principal point is moved outwards by
    distortion * (rho / corner)^2 of rho; the axis scale at the centre is unchanged."""
    p = {**RINGS, "distortion": distortion, "axis_offset_px": [0.0, 0.0], "aim_mm": [0.0, 0.0]}
    frames, _, truth = _load(render(p, 2, tmp_path, frames=1, size_px=500))
    corner = np.sqrt(2) * 250
    for radius in p["ring_radii"]:
        *_, rad = _circle_fit(*_ring_points(frames[0], truth, radius))
        rho = radius / truth["mm_per_px"]
        assert rad / rho - 1 == pytest.approx(distortion * (rho / corner) ** 2, abs=1e-4)


def test_tilt_makes_ellipses_of_the_stored_axis_ratio(tmp_path):
    p = {**RINGS, "tilt_deg": 5.0, "ring_radii": [94.0]}
    frames, _, truth = _load(render(p, 2, tmp_path, frames=1, size_px=500))
    assert not truth["round"]
    x, y, w = _ring_points(frames[0], truth, 94.0, halfwidth_mm=4.0)
    keep = w > 0.5 * w.max()
    (_, _), (d1, d2), _ = cv2.fitEllipse(np.stack([x[keep], y[keep]], 1).astype(np.float32))
    ratio = min(d1, d2) / max(d1, d2)
    assert ratio == pytest.approx(np.cos(np.radians(5.0)), abs=1e-3)
    assert ratio == pytest.approx(truth["mm_per_px"] / truth["mm_per_px_minor"], abs=1e-3)


def test_bead_average_follows_the_continuum_where_it_is_smooth(tmp_path):
    truth = _load(render("beads_dark_walls", 4, tmp_path, frames=1, size_px=200))[2]
    r = np.array(truth["profile"]["r_mm"])
    cont = np.array(truth["profile"]["omega_norm"])
    seen = np.array(truth["profile"]["omega_norm_seen"])
    d = truth["d_bulk"]
    curvature = np.abs(np.gradient(np.gradient(cont, r), r))
    # a chord average over a bead departs from the centre value by ~ curvature * d^2 / 20
    smooth = (r > r[0] + d) & (r < r[-1] - d) & (curvature * d**2 < 0.01)
    assert np.nanmax(np.abs(seen - cont)[smooth]) < 0.02
    assert np.nanmax(np.abs(seen - cont)) > 1e-3  # it is an average, not the continuum


def test_profiles_meet_their_definitions():
    from camerascenes.profiles import HERE, omega_norm

    r = np.linspace(57, 99, 421)
    rest = {"kind": "rest", "center": 0.15, "width": 7.0, "rest": 0.3}
    f = omega_norm(rest, 57, 99, r)
    assert f[0] == pytest.approx(1) and np.all(f[r >= 99 - 0.3 * 42] == 0)
    assert np.all(np.diff(f) <= 1e-12) and np.all(f[r < 99 - 0.3 * 42 - 0.5] > 0)
    both = {"kind": "both", "center": 0.15, "width": 4.0, "plateau": 0.5, "center_outer": 0.8,
            "width_outer": 5.0}
    g = omega_norm(both, 57, 99, r)
    assert g[0] == pytest.approx(1, abs=1e-3) and g[-1] < 0.01  # the outer zone nearly done
    assert g[np.searchsorted(r, 57 + 0.5 * 42)] == pytest.approx(0.5, abs=0.01)  # the plateau
    table = np.loadtxt(HERE / "profile_table.csv", delimiter=",", skiprows=1)
    nodes = omega_norm({"kind": "table", "file": "profile_table.csv"}, 57, 99, table[:, 0])
    assert np.allclose(nodes, table[:, 1])


def test_wall_shadow_falls_on_the_side_of_the_light(tmp_path):
    """Light from azimuth phi: the outer wall shades the grains beside it at phi, the inner
    cylinder those beside it at phi + 180 degrees; the grains opposite stay lit."""
    p = {**CLEAN, "grains": "rings", "ring_radii": [], "ring_width": 1.0, "interstice": 0.5,
         "shadow": 0.6, "light_elevation_deg": 60.0, "light_azimuth_deg": 30.0,
         "h_outer": 20.0, "h_inner": 20.0}
    frames, _, truth = _load(render(p, 1, tmp_path, frames=1, size_px=400))
    cx, cy = truth["center_px"]
    y, x = np.mgrid[0:400, 0:400].astype(float)
    r = np.hypot(x - cx, y - cy) * truth["mm_per_px"]
    theta = np.degrees(np.arctan2(cy - y, x - cx))  # counter-clockwise as displayed

    def mean(r_lo, r_hi, azimuth):
        sel = (r > r_lo) & (r < r_hi) & (np.abs((theta - azimuth + 180) % 360 - 180) < 15)
        return frames[0][sel].mean()

    lit = mean(75, 80, 120)  # mid-gap, beyond both shadows
    assert mean(93, 97, 30) < 0.6 * lit and mean(93, 97, 210) == pytest.approx(lit, rel=0.05)
    assert mean(59, 63, 210) < 0.6 * lit and mean(59, 63, 30) == pytest.approx(lit, rel=0.05)


def test_a_packing_asked_for_again_is_the_one_made_and_draws_on_the_same():
    # pack_annulus keeps the packings a process made (the variants of a cell share one per
    # seed): asked again from the same generator state, the same beads, and the generator
    # left where making them leaves it
    from camerascenes import packing

    args = (20.0, 30.0, 2.0, 0.1, 0.8, 3)  # a cell no variant has: made here first
    made = packing._relaxed(np.random.default_rng(8), *args)
    rng = np.random.default_rng(8)
    packing._relaxed(rng, *args)
    draws = rng.random(4)
    for _ in range(2):  # made, then kept
        rng = np.random.default_rng(8)
        beads = packing.pack_annulus(rng, *args)
        for got, want in zip(beads, made, strict=True):
            np.testing.assert_array_equal(got, want)
        np.testing.assert_array_equal(rng.random(4), draws)
        beads[0][:] = 0  # the caller's copy, not the kept one
