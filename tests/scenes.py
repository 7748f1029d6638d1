"""Synthetic recordings for the PIV tests, rendered once per session."""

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


def tilted_view(stack: np.ndarray, centre, degrees: float, mm_per_px: float,
                axis_deg: float = 30.0) -> np.ndarray:
    """The frames as a camera 1 m (5 cell diameters) away, tilted by `degrees` about an
    axis at `axis_deg`, sees them: a homography, the cell's axis kept at `centre`."""
    import cv2

    f_px = 1000 / mm_per_px
    c = np.array([centre[0], centre[1], 1.0])
    k = np.array([[f_px, 0, c[0]], [0, f_px, c[1]], [0, 0, 1]])
    u = np.array([math.cos(math.radians(axis_deg)), math.sin(math.radians(axis_deg)), 0])
    ux = np.array([[0, -u[2], u[1]], [u[2], 0, -u[0]], [-u[1], u[0], 0]])
    t = math.radians(degrees)
    rot = np.eye(3) + math.sin(t) * ux + (1 - math.cos(t)) * ux @ ux
    h = k @ rot @ np.linalg.inv(k)
    q = h @ c
    h = np.array([[1, 0, c[0] - q[0] / q[2]], [0, 1, c[1] - q[1] / q[2]], [0, 0, 1]]) @ h
    rows, cols = stack.shape[1:]
    return np.stack([cv2.warpPerspective(im, h, (cols, rows)) for im in stack])
