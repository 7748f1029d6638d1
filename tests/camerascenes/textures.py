"""Static textures: band-limited random marks, and photographs shipped inside scikit-image's
wheel (loaded from its package data: no download)."""

from __future__ import annotations

import cv2
import numpy as np

PHOTOS = ("camera", "coins", "moon", "grass", "gravel", "brick")


def photo(name: str) -> np.ndarray:
    """A greyscale photograph of scikit-image's data, float32 in 0..1."""
    import skimage.data

    if name not in PHOTOS:
        raise ValueError(f"unknown photo {name!r}: one of {', '.join(PHOTOS)}")
    img = getattr(skimage.data, name)()
    return img.astype(np.float32) / 255.0


def marks(rng: np.random.Generator, size: int, feature_px: float, contrast: float,
          mean: float) -> np.ndarray:
    """Gaussian-filtered white noise, scaled to `contrast` rms about `mean` (float32)."""
    noise = rng.standard_normal((size, size)).astype(np.float32)
    smooth = cv2.GaussianBlur(noise, (0, 0), feature_px / 2)
    smooth *= contrast / max(float(smooth.std()), 1e-9)
    return np.clip(mean + smooth, 0.0, 1.0)


def antialias(tex: np.ndarray, tex_mm: float, img_mm: float) -> np.ndarray:
    """Blur a texture sampled at tex_mm per texel before it is seen at img_mm per pixel."""
    sigma = 0.5 * img_mm / tex_mm
    return cv2.GaussianBlur(tex, (0, 0), sigma) if sigma > 0.5 else tex


def lookup(tex: np.ndarray, x: np.ndarray, y: np.ndarray, tex_mm: float,
           border=cv2.BORDER_REFLECT_101) -> np.ndarray:
    """The texture laid on the world plane with its centre at x = y = 0, texels tex_mm
    wide, read at world points (x, y) (mm; y up)."""
    rows, cols = tex.shape
    mx = (x / tex_mm + (cols - 1) / 2).astype(np.float32)
    my = (-y / tex_mm + (rows - 1) / 2).astype(np.float32)
    return cv2.remap(tex, mx, my, cv2.INTER_LINEAR, borderMode=border)
