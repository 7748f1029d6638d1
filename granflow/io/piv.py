"""piv.h5, the PIV's result, and its profile.csv table: written from a PivResult and read
back into one. /profile (NXdata: omega over r, with every error part and per-ring
diagnostic), /calibration (attributes: axis, scale, how each was found, the drive's
reading, fps, the working resolution, the direction), /series (NXdata: omega over t and
r, with piv.series_window) and the root's input, frames, time_base, static_sectors_deg."""

from __future__ import annotations

import math
from pathlib import Path

import h5py
import numpy as np

from granflow.io.hdf5 import (
    mark_nxdata,
    open_hdf5,
    put,
    read_config,
    read_provenance,
    result_reader,
    units,
)
from granflow.piv.correlation import FLAG_NAMES
from granflow.piv.drive import DriveReading
from granflow.piv.polar import Calibration
from granflow.piv.result import PivResult


def write(f: h5py.File, res: PivResult) -> None:
    """The result into piv.h5 (open for writing, provenance already there)."""
    omega_drive = res.config.cell.omega
    g = f.create_group("profile")
    put(g, "r", res.r, "mm", long_name="ring radius (the mean of its rows)")
    put(g, "omega", res.omega, "rad/s", long_name="surface angular velocity")
    put(g, "omega_err", res.omega_err, "rad/s",
        long_name="standard error: omega_err_stat, omega_err_radius (and "
                  "omega_err_scale) in quadrature")
    put(g, "omega_err_stat", res.omega_err_stat, "rad/s",
        long_name="statistical error from independent subsets of frame pairs")
    put(g, "omega_err_radius", res.omega_err_radius, "rad/s",
        long_name="from the radius a ring stands for, known to 1/sqrt(12) working px, "
                  "times the local gradient")
    if res.omega_err_scale is not None:
        put(g, "omega_err_scale", res.omega_err_scale, "rad/s",
            long_name="from the scale's uncertainty: the walls' error "
                      "(mm_per_px_walls_err) where the scale is theirs, a given scale's "
                      "difference from the walls' where one was given; the radius error "
                      "r * that relative error, times the local gradient; the same for "
                      "every ring (a systematic)")
    put(g, "omega_norm", res.omega / omega_drive, "1", long_name="omega / cell.omega")
    put(g, "r_lo", res.r_lo, "mm")
    put(g, "r_hi", res.r_hi, "mm")
    put(g, "flag", res.flag, "1",
        meaning="; ".join(f"{k}: {v}" for k, v in FLAG_NAMES.items()) + " (bits)")
    put(g, "lag", res.lag, "frames", long_name="frame lag used for each ring")
    put(g, "peak_ratio", res.peak_ratio, "1")
    put(g, "correlation", res.correlation, "1", long_name="normalised correlation peak")
    put(g, "contrast", res.contrast, "1", long_name="texture rms / mean intensity")
    put(g, "visible", res.visible, "1",
        long_name="share of each ring's circle in view (frame edge, piv.mask, "
                  "piv.mask_sectors); a ring is measured over that arc")
    if res.omega_subsets is not None:
        put(g, "omega_subsets", res.omega_subsets, "rad/s",
            long_name="omega of each independent subset of frame pairs (subset, ring), "
                      "at the ring's lag: their spread is omega_err_stat, their "
                      "correlation across rings the measurement's")
    if res.omega_err_realisation is not None:
        put(g, "omega_err_realisation", res.omega_err_realisation, "rad/s",
            long_name="standard error of the finite realisation a synthetic recording "
                      "follows (frames.h5 /truth): noise in the flow drawn, which no "
                      "time subset shows")
    g["omega_errors"] = h5py.SoftLink("/profile/omega_err")  # the NeXus name
    mark_nxdata(g, "omega", ["r"], title="surface profile")
    cal = res.calibration
    cg = f.create_group("calibration")
    cg.attrs["center_px"] = np.array(cal.center_px)
    cg.attrs["method"] = cal.method
    cg.attrs["center_px_err"] = cal.center_px_err
    cg.attrs["mm_per_px"] = cal.mm_per_px
    cg.attrs["scale_method"] = cal.scale_method
    cg.attrs["mm_per_px_walls"] = cal.mm_per_px_walls
    cg.attrs["mm_per_px_walls_err"] = cal.mm_per_px_walls_err
    if res.drive is not None:
        cg.attrs["drive_omega_norm"] = res.drive.omega_norm
        cg.attrs["drive_omega_norm_err"] = res.drive.err
    if cal.stretch is not None:
        cg.attrs["stretch"] = np.array(cal.stretch)
    cg.attrs["flow_eps"] = cal.flow_eps
    cg.attrs["flow_eps_err"] = cal.flow_eps_err
    cg.attrs["flow_phase_deg"] = cal.flow_phase_deg
    cg.attrs["center_px_from"] = cal.center_px_from
    for key in ("center_px_walls", "center_px_flow", "center_px_flow_err"):
        cg.attrs[key] = np.array(getattr(cal, key))
    cg.attrs["fps"] = res.fps
    cg.attrs["working_scale"] = res.working_scale
    cg.attrs["n_theta"] = res.n_theta
    cg.attrs["direction_sign"] = res.direction_sign
    f.attrs["input"] = res.input
    f.attrs["frames"] = res.frames
    f.attrs["time_base"] = res.time_base
    if len(res.static_sectors_deg):
        f.attrs["static_sectors_deg"] = res.static_sectors_deg
    if res.series_t is not None:
        sg = f.create_group("series")
        put(sg, "t", res.series_t, "s", long_name="window centre")
        put(sg, "omega", res.series_omega, "rad/s", long_name="omega per window and ring")
        put(sg, "r", res.r, "mm")
        sg.attrs["window_frames"] = res.config.piv.series_window
        mark_nxdata(sg, "omega", ["t", "r"], title="time-resolved profile")


def table(res: PivResult):
    """profile.csv: r_mm, omega and omega_err (rad/s), flag per ring (a pandas DataFrame)."""
    import pandas as pd

    return pd.DataFrame({"r_mm": res.r, "omega": res.omega, "omega_err": res.omega_err,
                         "flag": res.flag})


def _array(g: h5py.Group, name: str, unit: str) -> np.ndarray | None:
    """A dataset of the file, checked to be in the units the result holds (None where the
    file has none of that name)."""
    from granflow.errors import InputError

    if name not in g:
        return None
    ds = g[name]
    if units(ds) != unit:
        raise InputError(f"{g.file.filename}: {ds.name} is in '{units(ds)}', expected "
                         f"'{unit}'")
    return ds[()]


@result_reader
def read(path: str | Path) -> PivResult:
    """A piv.h5 as the PivResult it was written from."""
    with open_hdf5(path, "piv") as f:
        g, cg = f["profile"], f["calibration"]
        a = cg.attrs
        stretch = a.get("stretch")
        cal = Calibration(
            tuple(float(x) for x in a["center_px"]), float(a["mm_per_px"]), str(a["method"]),
            scale_method=str(a["scale_method"]), mm_per_px_walls=float(a["mm_per_px_walls"]),
            mm_per_px_walls_err=float(a["mm_per_px_walls_err"]),
            center_px_err=float(a["center_px_err"]),
            stretch=None if stretch is None else tuple(tuple(map(float, row))
                                                       for row in stretch),
            # piv.h5 written before the flow's tilt witness have none
            **{k: float(a.get(k, math.nan)) for k in ("flow_eps", "flow_eps_err",
                                                       "flow_phase_deg")},
            # nor the flow's axis: their axis was the walls' or the given one
            center_px_from=str(a.get("center_px_from", "walls")),
            **{k: tuple(float(x) for x in a.get(k, (math.nan, math.nan)))
               for k in ("center_px_walls", "center_px_flow", "center_px_flow_err")})
        drive = (DriveReading(float(a["drive_omega_norm"]), float(a["drive_omega_norm_err"]))
                 if "drive_omega_norm" in a else None)
        sg = f.get("series")
        static = f.attrs.get("static_sectors_deg")
        return PivResult(
            r=_array(g, "r", "mm"), r_lo=_array(g, "r_lo", "mm"),
            r_hi=_array(g, "r_hi", "mm"), omega=_array(g, "omega", "rad/s"),
            omega_err_stat=_array(g, "omega_err_stat", "rad/s"),
            omega_err_radius=_array(g, "omega_err_radius", "rad/s"),
            omega_err_scale=_array(g, "omega_err_scale", "rad/s"),
            flag=_array(g, "flag", "1"), lag=_array(g, "lag", "frames"),
            peak_ratio=_array(g, "peak_ratio", "1"),
            correlation=_array(g, "correlation", "1"), contrast=_array(g, "contrast", "1"),
            visible=_array(g, "visible", "1"),
            omega_subsets=_array(g, "omega_subsets", "rad/s"),
            calibration=cal, fps=float(a["fps"]), working_scale=int(a["working_scale"]),
            n_theta=int(a["n_theta"]), direction_sign=float(a["direction_sign"]),
            drive=drive, frames=int(f.attrs["frames"]), time_base=str(f.attrs["time_base"]),
            static_sectors_deg=(np.zeros((0, 2)) if static is None
                                else np.asarray(static, dtype=float)),
            series_t=None if sg is None else _array(sg, "t", "s"),
            series_omega=None if sg is None else _array(sg, "omega", "rad/s"),
            input=str(f.attrs["input"]), config=read_config(f),
            omega_err_realisation=_array(g, "omega_err_realisation", "rad/s"),
            provenance=read_provenance(f))
