"""Synthetic recordings for the PIV tests, rendered once per session."""

import hashlib
import math
from pathlib import Path

import numpy as np

from granflow import config
from granflow.context import RunContext
from granflow.stages import synth

QUIET = RunContext(command_line="granflow test", show_progress=False)


def render(out: Path, *overrides: str) -> Path:
    """frames.h5 of the default scene at 0.2 mm/px, with `overrides` (--set syntax)."""
    cfg = config.load(None, ("camera.mm_per_px=0.2", *overrides))
    return synth.run(cfg, (), out, QUIET)


def render_once(built_once, *overrides: str) -> Path:
    """render()'s frames.h5, rendered once per session for every test (on every worker)
    that asks for the same `overrides`: the tests only read it."""
    name = "scene-" + hashlib.sha1("\n".join(overrides).encode()).hexdigest()[:12]
    return built_once(name, lambda folder: render(folder, *overrides)) / "frames.h5"


def camera_scene_once(built_once, variant: str, seed: int, frames: int) -> Path:
    """tests/camerascenes' render(variant, seed, frames=frames) folder (frames.h5,
    truth.json), rendered once per session for every test that asks for the same scene."""
    from camerascenes import render as camera_render

    return built_once(f"camera-{variant}-{seed}-{frames}",
                      lambda out: camera_render(variant, seed, out, frames=frames))


def tilted_view(stack: np.ndarray, centre, degrees: float, mm_per_px: float,
                axis_deg: float = 30.0) -> np.ndarray:
    """The frames as a camera 1 m (5 cell diameters) away, tilted by `degrees` about an
    axis at `axis_deg`, sees them: a homography, the cell's axis kept at `centre`."""
    import cv2

    h = tilt_homography(centre, degrees, mm_per_px, axis_deg)
    rows, cols = stack.shape[1:]
    return np.stack([cv2.warpPerspective(im, h, (cols, rows)) for im in stack])


def tilt_homography(centre, degrees: float, mm_per_px: float, axis_deg: float = 30.0
                    ) -> np.ndarray:
    """tilted_view's 3 x 3 map from the square-on frame's pixels to the tilted one's."""
    f_px = 1000 / mm_per_px
    c = np.array([centre[0], centre[1], 1.0])
    k = np.array([[f_px, 0, c[0]], [0, f_px, c[1]], [0, 0, 1]])
    u = np.array([math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg)), 0])
    ux = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    t = math.radians(degrees)
    rot = np.eye(3) + math.sin(t) * ux + (1 - math.cos(t)) * ux @ ux
    h = k @ rot @ np.linalg.inv(k)
    q = h @ c
    return np.array([[1, 0, c[0] - q[0] / q[2]], [0, 1, c[1] - q[1] / q[2]], [0, 0, 1]]) @ h


def homography_ellipse(h: np.ndarray, centre) -> tuple[float, float]:
    """(1 - minor / major, the major axis's angle counter-clockwise as displayed, degrees)
    of the map `h` (3 x 3, image pixels, y down) near `centre`: the tilt a view made."""
    def at(x, y):
        q = h @ np.array([x, y, 1.0])
        return q[:2] / q[2]

    x, y, d = centre[0], centre[1], 0.5
    jac = np.stack([(at(x + d, y) - at(x - d, y)) / (2 * d),
                    (at(x, y + d) - at(x, y - d)) / (2 * d)], axis=1)
    u, sv, _ = np.linalg.svd(jac)
    return 1 - sv[1] / sv[0], math.degrees(math.atan2(-u[1, 0], u[0, 0])) % 180


def _polar(shape, centre, mm_per_px):
    """Each pixel's radius (mm) and angle (counter-clockwise as displayed) about `centre`."""
    yy, xx = np.mgrid[: shape[0], : shape[1]]
    return (np.hypot(xx - centre[0], yy - centre[1]) * mm_per_px,
            np.arctan2(centre[1] - yy, xx - centre[0]))


def relit(stack: np.ndarray, factor: np.ndarray) -> np.ndarray:
    return np.clip(stack * factor, 0, 255).astype(np.uint8)


def vignetted(stack: np.ndarray, amount: float = 0.35) -> np.ndarray:
    """Vignetting about the image's centre (not the cell's axis)."""
    rows, cols = stack.shape[1:]
    rho, _ = _polar((rows, cols), ((cols - 1) / 2, (rows - 1) / 2), 1.0)
    return relit(stack, 1 - amount * (rho / rho.max()) ** 2)


def bright_rim(stack: np.ndarray, centre, mm_per_px: float, r_outer: float = 99.0
               ) -> np.ndarray:
    """The outer wall's dark line and the rim beyond it drawn bright (a white rim)."""
    r, _ = _polar(stack.shape[1:], centre, mm_per_px)
    out = stack.copy()
    out[:, (r > r_outer) & (r < r_outer + 2.5)] = 235
    return out


def shadowed(stack: np.ndarray, centre, mm_per_px: float, width_mm: float = 2.0,
             r_inner: float = 57.0, r_outer: float = 99.0, light_deg: float = 35.0
             ) -> np.ndarray:
    """Shadows the walls cast on the grains under a light from `light_deg`: the outer wall's
    on the side towards the light, the inner cylinder's (1.5x as wide: it stands higher)
    away from it, each as wide as the cosine of the angle to the light says."""
    r, theta = _polar(stack.shape[1:], centre, mm_per_px)
    towards = np.cos(theta - math.radians(light_deg))
    w_out = width_mm * np.maximum(0, towards)
    w_in = 1.5 * width_mm * np.maximum(0, -towards)

    def dark(depth):  # 0.4 mm penumbra
        return np.clip(depth / 0.4 + 0.5, 0, 1)

    shade = np.maximum(dark(r - (r_outer - w_out)) * (r < r_outer),
                       dark(r_inner + w_in - r) * (r > r_inner))
    return relit(stack, 1 - 0.6 * shade)


def camera_truth_settings(truth: dict, *, scale: bool = False, axis: bool = False
                          ) -> list[str]:
    """granflow's settings for a scene of the camera family (tests/camerascenes) from its
    truth.json: its cell and frame rate, and its true scale and axis where asked for."""
    sets = [f"cell.r_inner={truth['r_inner']}", f"cell.r_outer={truth['r_outer']}",
            f"cell.d_bulk={truth['d_bulk']}", f"cell.d_wall={truth['d_wall']}",
            f"cell.omega={truth['omega']}", f"camera.fps={truth['fps']}"]
    if scale:
        sets.append(f"camera.mm_per_px={truth['mm_per_px']:.8g}")
    if axis:
        sets.append(f"camera.center_px=[{truth['center_px'][0]:.4f}, "
                    f"{truth['center_px'][1]:.4f}]")
    return sets


LOOKS_MM = 0.25  # granflow_looks' scale
LOOKS_CELL = {"r_inner": 57.0, "r_outer": 99.0, "d_bulk": 2.0, "d_wall": 2.0}  # its cell


def granflow_looks(work: Path, frames: int):
    """granflow's own scene at LOOKS_MM mm/px, the axis off the image centre, and its
    departures above as the benchmarks measure them (plain, vignetted, bright rim,
    shadowed, tilted by 3, 4 and 6 degrees): (name, frames, axis, tilt in degrees)."""
    import h5py

    base = render(work / "granflow", f"camera.mm_per_px={LOOKS_MM}", f"synth.frames={frames}",
                  "synth.center_offset_px=[4.3,-3.1]")
    with h5py.File(base) as f:
        stack, centre = f["frames"][()], tuple(f["frames"].attrs["center_px"])
    yield "plain", stack, centre, 0
    yield "vignetted", vignetted(stack), centre, 0
    yield "bright_rim", bright_rim(stack, centre, LOOKS_MM), centre, 0
    yield "shadowed", shadowed(stack, centre, LOOKS_MM), centre, 0
    for deg in (3, 4, 6):
        yield f"tilted{deg}", tilted_view(stack, centre, deg, LOOKS_MM), centre, deg
