"""A pinhole camera above the cell, with radial lens distortion.

World frame (mm): the cell's axis is the z axis, the granular surface the plane z = 0, x to
the right and y up as displayed (so that theta runs counter-clockwise on screen). Image
frame (px): x right, y down, pixel centres at integers. The camera looks down; its optical
axis meets the surface at `aim` (a few mm off the cell's axis) and may be tilted.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    """Rodrigues: the matrix turning by `angle` (rad) about the unit vector `axis`."""
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


@dataclass(frozen=True)
class Camera:
    distance: float  # mm from the camera's centre to `aim` along the optical axis
    focal_px: float
    principal: tuple[float, float]  # px
    aim: tuple[float, float] = (0.0, 0.0)  # mm, where the optical axis meets the surface
    tilt_deg: float = 0.0
    tilt_azimuth_deg: float = 0.0  # the horizontal axis the camera is turned about
    distortion: float = 0.0  # relative radial displacement at `corner_px` from the principal point
    corner_px: float = 1.0

    @property
    def basis(self) -> np.ndarray:
        """Rows: the camera's x (image right), y (image down) and z (viewing) axes in world."""
        level = np.array([[1.0, 0, 0], [0, -1.0, 0], [0, 0, -1.0]])
        if self.tilt_deg == 0:
            return level
        phi = np.radians(self.tilt_azimuth_deg)
        turn = _rotation(np.array([np.cos(phi), np.sin(phi), 0.0]), np.radians(self.tilt_deg))
        return (turn @ level.T).T

    @property
    def centre(self) -> np.ndarray:
        """The pinhole, in world mm."""
        return np.array([self.aim[0], self.aim[1], 0.0]) - self.distance * self.basis[2]

    def _k(self) -> float:
        return self.distortion / self.corner_px**2

    def project(self, xyz: np.ndarray) -> np.ndarray:
        """World points (..., 3) -> distorted image px (..., 2)."""
        p = (np.asarray(xyz, float) - self.centre) @ self.basis.T
        u = self.focal_px * p[..., 0] / p[..., 2]
        v = self.focal_px * p[..., 1] / p[..., 2]
        grow = 1 + self._k() * (u * u + v * v)
        return np.stack([self.principal[0] + u * grow, self.principal[1] + v * grow], axis=-1)

    def rays(self, px: np.ndarray) -> np.ndarray:
        """Image px (..., 2) -> unit world directions (..., 3) of the rays through them."""
        du = px[..., 0] - self.principal[0]
        dv = px[..., 1] - self.principal[1]
        u, v = du.copy(), dv.copy()
        k = self._k()
        for _ in range(20):  # invert u (1 + k |u|^2) = du by fixed point (k |u|^2 << 1)
            grow = 1 + k * (u * u + v * v)
            u, v = du / grow, dv / grow
        d = np.stack([u / self.focal_px, v / self.focal_px, np.ones_like(u)], axis=-1)
        d = d @ self.basis
        return d / np.linalg.norm(d, axis=-1, keepdims=True)

    def hit_plane(self, rays: np.ndarray, height: float) -> np.ndarray:
        """Where the rays meet the horizontal plane z = height: (..., 2) world mm."""
        c = self.centre
        s = (height - c[2]) / rays[..., 2]
        return c[:2] + s[..., None] * rays[..., :2]

    def jacobian(self, xyz: np.ndarray, step: float = 0.25) -> np.ndarray:
        """d(image px)/d(world x, y) at points (..., 3) in their horizontal plane: (..., 2, 2),
        by central differences (the map is smooth on this scale)."""
        xyz = np.asarray(xyz, float)
        ex = np.array([step, 0.0, 0.0])
        ey = np.array([0.0, step, 0.0])
        jx = (self.project(xyz + ex) - self.project(xyz - ex)) / (2 * step)
        jy = (self.project(xyz + ey) - self.project(xyz - ey)) / (2 * step)
        return np.stack([jx, jy], axis=-1)

    def surface_truth(self) -> tuple[list[float], float, float]:
        """(center_px, mm_per_px along the major axis, along the minor) at the cell's axis on
        the surface plane."""
        axis = np.zeros(3)
        centre = self.project(axis)
        sv = np.linalg.svd(self.jacobian(axis), compute_uv=False)  # px per mm
        return [float(centre[0]), float(centre[1])], float(1 / sv[0]), float(1 / sv[1])
