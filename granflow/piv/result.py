"""What the PIV measured: omega(r) with its errors, the calibration, the time series. Made
by granflow.piv.measure, written and read by granflow.io.piv (piv.h5)."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from granflow.config import Config
from granflow.piv.drive import DriveReading
from granflow.piv.polar import Calibration

if TYPE_CHECKING:  # the file's, defined by the io layer above this one
    from granflow.io.hdf5 import Provenance


@dataclass(frozen=True, eq=False)
class PivResult:
    """The surface profile of one recording. Per ring (arrays of the rings' length): r, its
    edges r_lo and r_hi (mm), omega and its error parts (rad/s), the flag bits
    (granflow.piv.correlation.FLAG_NAMES), the lag used (frames), the correlation peak's
    ratio to the next and its height, the texture's contrast and the share of the circle
    in view. None where a part does not apply (no scale error without the walls' scale, no
    series without piv.series_window)."""

    r: np.ndarray
    r_lo: np.ndarray
    r_hi: np.ndarray
    omega: np.ndarray
    omega_err_stat: np.ndarray  # from independent subsets of frame pairs
    omega_err_radius: np.ndarray  # the radius a ring stands for, times the local gradient
    omega_err_scale: np.ndarray | None  # the scale's uncertainty (a systematic)
    flag: np.ndarray
    lag: np.ndarray
    peak_ratio: np.ndarray
    correlation: np.ndarray
    contrast: np.ndarray
    visible: np.ndarray
    omega_subsets: np.ndarray | None  # (subset, ring), rad/s
    calibration: Calibration
    fps: float
    working_scale: int  # the frames are reduced by this before unwrapping
    n_theta: int  # angular samples per ring
    direction_sign: float  # +1: counter-clockwise as displayed is forward
    drive: DriveReading | None  # the inner cylinder's top, in units of the drive
    frames: int  # frames measured
    time_base: str  # "checked", or why it could not be
    static_sectors_deg: np.ndarray  # (n, 2): static marks found, [lo, hi] ccw as displayed
    series_t: np.ndarray | None  # window centres, s
    series_omega: np.ndarray | None  # (window, ring), rad/s
    input: str  # the recording's description
    config: Config
    # a synthetic recording's: the error of the finite realisation it follows, rad/s
    omega_err_realisation: np.ndarray | None = None
    provenance: Provenance | None = None  # known for a result read from its file

    @property
    def omega_err(self) -> np.ndarray:
        """The standard error: omega_err_stat, omega_err_radius (and omega_err_scale) in
        quadrature."""
        err = np.hypot(self.omega_err_stat, self.omega_err_radius)
        return err if self.omega_err_scale is None else np.hypot(err, self.omega_err_scale)

    def expected_error(self, radial_share: float = 1.0) -> dict[str, float]:
        """The rms error this profile is expected to have over its measured rings, in units
        of the drive, by part: "random" (omega_err_stat), "radial" (omega_err_radius times
        `radial_share`: the stated error is a bound, what is expected a measured share),
        "scale" (omega_err_scale where the scale is the walls': a given scale is the user's
        calibration, whose error granflow cannot know; its difference from the walls', in
        omega_err_scale, is warned about where it matters) and "total" (the three in
        quadrature)."""
        kept = np.isfinite(self.omega)
        scale = (self.omega_err_scale if self.omega_err_scale is not None
                 and self.calibration.scale_method == "walls" else np.zeros(self.omega.shape))
        parts = {"random": self.omega_err_stat, "radial": self.omega_err_radius * radial_share,
                 "scale": scale}
        drive = abs(self.config.cell.omega)
        out = {name: float(np.sqrt(np.mean(np.nan_to_num(err[kept]) ** 2))) / drive
               if kept.any() else math.nan for name, err in parts.items()}
        out["total"] = math.sqrt(sum(v**2 for v in out.values()))
        return out

    @property
    def ring_edges(self) -> np.ndarray:
        """The rings' edges, r_lo and the last r_hi (mm)."""
        return np.append(self.r_lo, self.r_hi[-1:])

    @property
    def omega_norm(self) -> np.ndarray:
        """omega in units of the drive (cell.omega)."""
        return self.omega / self.config.cell.omega

    def to_xarray(self):
        """The profile as an xarray.Dataset: per-ring variables over the coordinate r (mm),
        the series (if any) over (t, r), the calibration as attributes; units in each
        variable's `units`."""
        try:
            import xarray as xr
        except ImportError:
            raise ImportError("PivResult.to_xarray needs xarray: pip install "
                              "'granflow[xarray]'") from None

        def ring(values, units: str, long_name: str = "") -> tuple:
            attrs = {"units": units, **({"long_name": long_name} if long_name else {})}
            return ("r", values, attrs)

        data = {
            "omega": ring(self.omega, "rad/s", "surface angular velocity"),
            "omega_err": ring(self.omega_err, "rad/s", "standard error"),
            "omega_err_stat": ring(self.omega_err_stat, "rad/s"),
            "omega_err_radius": ring(self.omega_err_radius, "rad/s"),
            "omega_norm": ring(self.omega_norm, "1", "omega / cell.omega"),
            "r_lo": ring(self.r_lo, "mm"), "r_hi": ring(self.r_hi, "mm"),
            "flag": ring(self.flag, "1", "flag bits (0: measured)"),
            "lag": ring(self.lag, "frames", "frame lag used"),
            "peak_ratio": ring(self.peak_ratio, "1"),
            "correlation": ring(self.correlation, "1", "normalised correlation peak"),
            "contrast": ring(self.contrast, "1", "texture rms / mean intensity"),
            "visible": ring(self.visible, "1", "share of the ring's circle in view"),
        }
        for name, values in (("omega_err_scale", self.omega_err_scale),
                             ("omega_err_realisation", self.omega_err_realisation)):
            if values is not None:
                data[name] = ring(values, "rad/s")
        if self.omega_subsets is not None:
            data["omega_subsets"] = (("subset", "r"), self.omega_subsets, {"units": "rad/s"})
        coords = {"r": ("r", self.r, {"units": "mm",
                                      "long_name": "ring radius (the mean of its rows)"})}
        if self.series_t is not None:
            data["series_omega"] = (("t", "r"), self.series_omega,
                                    {"units": "rad/s", "long_name": "omega per window"})
            coords["t"] = ("t", self.series_t, {"units": "s", "long_name": "window centre"})
        cal = self.calibration
        attrs = {"input": self.input, "frames": self.frames, "fps": self.fps,
                 "time_base": self.time_base, "cell_omega": self.config.cell.omega,
                 "center_px": list(cal.center_px), "center_px_err": cal.center_px_err,
                 "center_method": cal.method, "mm_per_px": cal.mm_per_px,
                 "scale_method": cal.scale_method, "mm_per_px_walls": cal.mm_per_px_walls,
                 "mm_per_px_walls_err": cal.mm_per_px_walls_err,
                 "direction_sign": self.direction_sign}
        if self.drive is not None:
            attrs["drive_omega_norm"] = self.drive.omega_norm
            attrs["drive_omega_norm_err"] = self.drive.err
        return xr.Dataset(data, coords=coords, attrs=attrs)
