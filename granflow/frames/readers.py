"""Streaming readers for recordings: video files (any codec OpenCV reads), a folder or glob of
images (PNG, TIFF, BMP, JPEG; 8 or 16 bit; colour turned to grey), multi-page TIFF, and an
HDF5 dataset (`file.h5`, or `file.h5:/path/to/dataset`).

Frames are yielded one at a time as grey images in their own type (uint8, uint16 or
float32; converted once, later, where arithmetic needs it), so memory stays flat however
long the recording is. Every problem is an InputError naming the file.
"""

from __future__ import annotations

import glob as globmod
import logging
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granflow.errors import InputError

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = {".png", ".tif", ".tiff", ".bmp", ".jpg", ".jpeg"}
HDF5_SUFFIXES = {".h5", ".hdf5", ".hdf", ".nxs"}


@dataclass
class FrameInfo:
    shape: tuple[int, int]  # (rows, columns)
    count: int | None  # None when the container does not say
    fps: float | None = None  # what the file records, if anything
    mm_per_px: float | None = None
    center_px: tuple[float, float] | None = None
    description: str = ""


def _grey(img: np.ndarray, where: str) -> np.ndarray:
    import cv2

    if img is None:
        raise InputError(f"cannot decode {where}")
    if img.ndim == 3:
        if img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        elif img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        elif img.shape[2] == 1:
            img = img[:, :, 0]
    if img.ndim != 2:
        raise InputError(f"{where} is not a grey or colour image (shape {img.shape})")
    if img.dtype not in (np.uint8, np.uint16, np.float32):
        img = img.astype(np.float32)
    return img


class FrameSource:
    """Iterate to get frames; `info` says what is known before reading them all."""

    info: FrameInfo

    def __iter__(self) -> Iterator[np.ndarray]:
        shape = self.info.shape
        for k, frame in enumerate(self._frames()):
            if frame.shape != shape:
                raise InputError(f"{self.info.description}: frame {k} is {frame.shape[1]} x "
                                 f"{frame.shape[0]} px, the first was {shape[1]} x {shape[0]}")
            yield frame

    def _frames(self) -> Iterator[np.ndarray]:
        raise NotImplementedError


class VideoSource(FrameSource):
    def __init__(self, path: Path):
        import cv2

        self.path = path
        cap = cv2.VideoCapture(str(path))
        ok, first = cap.read() if cap.isOpened() else (False, None)
        if not ok:
            cap.release()
            raise InputError(f"cannot read video {path}: not a video OpenCV can decode, or "
                             "corrupt")
        count = int(cap.get(cv2.CAP_PROP_FRAME_COUNT))
        fps = cap.get(cv2.CAP_PROP_FPS)
        cap.release()
        grey = _grey(first, str(path))
        self.info = FrameInfo(grey.shape, count if count > 0 else None,
                              fps if fps and fps > 0 else None, description=str(path))

    def _frames(self):
        import cv2

        cap = cv2.VideoCapture(str(self.path))
        try:
            k = 0
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                yield _grey(img, f"{self.path} frame {k}")
                k += 1
            if self.info.count and k < self.info.count:
                log.warning("%s: the container announced %d frames, %d could be read",
                            self.path, self.info.count, k)
        finally:
            cap.release()


class ImageSequence(FrameSource):
    def __init__(self, files: list[Path], description: str):
        import cv2

        if not files:
            raise InputError(f"{description}: no images (looked for "
                             f"{', '.join(sorted(IMAGE_SUFFIXES))})")
        self.files = files
        first = _grey(cv2.imread(str(files[0]), cv2.IMREAD_UNCHANGED), str(files[0]))
        self.info = FrameInfo(first.shape, len(files), description=description)

    def _frames(self):
        import cv2

        for path in self.files:
            yield _grey(cv2.imread(str(path), cv2.IMREAD_UNCHANGED), str(path))


class MultiPageTiff(FrameSource):
    def __init__(self, path: Path, count: int):
        import cv2

        self.path = path
        ok, pages = cv2.imreadmulti(str(path), start=0, count=1, flags=cv2.IMREAD_UNCHANGED)
        if not ok or not pages:
            raise InputError(f"cannot read TIFF {path}")
        self.info = FrameInfo(_grey(pages[0], str(path)).shape, count, description=str(path))

    def _frames(self):
        import cv2

        for k in range(self.info.count):
            ok, pages = cv2.imreadmulti(str(self.path), start=k, count=1,
                                        flags=cv2.IMREAD_UNCHANGED)
            if not ok or not pages:
                raise InputError(f"cannot read page {k} of {self.path}")
            yield _grey(pages[0], f"{self.path} page {k}")


class HDF5Frames(FrameSource):
    def __init__(self, path: Path, dataset: str | None):
        import h5py

        self.path = path
        try:
            with h5py.File(path, "r") as f:
                name = dataset or self._find(f)
                if name not in f or not isinstance(f[name], h5py.Dataset):
                    raise InputError(f"{path} has no dataset '{name}'")
                ds = f[name]
                if ds.ndim != 3:
                    raise InputError(f"{path}:{name} must be (frames, rows, columns), "
                                     f"has shape {ds.shape}")
                attrs = {**f.attrs, **ds.attrs}
                centre = attrs.get("center_px")
                self.name = name
                self.info = FrameInfo(
                    (int(ds.shape[1]), int(ds.shape[2])), int(ds.shape[0]),
                    float(attrs["fps"]) if "fps" in attrs else None,
                    float(attrs["mm_per_px"]) if "mm_per_px" in attrs else None,
                    tuple(float(v) for v in centre) if centre is not None else None,
                    description=f"{path}:{name}")
        except OSError as exc:
            raise InputError(f"cannot read HDF5 file {path}: {exc}") from None

    @staticmethod
    def _find(f) -> str:
        import h5py

        if "frames" in f:
            return "frames"
        found = []
        f.visititems(lambda n, o: found.append(n) if isinstance(o, h5py.Dataset)
                     and o.ndim == 3 else None)
        if len(found) != 1:
            raise InputError(f"{f.filename}: name the frames dataset as FILE.h5:/DATASET "
                             f"(3-D datasets found: {found or 'none'})")
        return found[0]

    def _frames(self):
        import h5py

        with h5py.File(self.path, "r") as f:
            ds = f[self.name]
            for k in range(ds.shape[0]):
                yield _grey(ds[k], f"{self.path}:{self.name} frame {k}")


def open_frames(spec: str | Path) -> FrameSource:
    """The frame source named by `spec`: a video, an image folder or glob, a (multi-page)
    TIFF, or an HDF5 file (optionally FILE:/DATASET)."""
    import cv2

    text = str(spec)
    if any(ch in text for ch in "*?["):
        files = sorted(Path(p) for p in globmod.glob(text)
                       if Path(p).suffix.lower() in IMAGE_SUFFIXES)
        return ImageSequence(files, f"images matching {text}")
    dataset = None
    if ":" in text and Path(text.split(":", 1)[0]).suffix.lower() in HDF5_SUFFIXES:
        text, dataset = text.split(":", 1)
    path = Path(text)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        return ImageSequence(files, f"folder {path}")
    if not path.is_file():
        raise InputError(f"no such recording: {path}")
    suffix = path.suffix.lower()
    if suffix in HDF5_SUFFIXES:
        return HDF5Frames(path, dataset)
    if suffix in (".tif", ".tiff"):
        count = cv2.imcount(str(path))
        if count > 1:
            return MultiPageTiff(path, count)
    if suffix in IMAGE_SUFFIXES:
        return ImageSequence([path], str(path))
    return VideoSource(path)
