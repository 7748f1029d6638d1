"""Reading a surface profile omega(r) from any of the files granflow reads or writes:
piv.h5, a CSV table with columns r_mm,omega[,omega_err] (rad/s), or one point of a
simulate.h5 (omega/Omega). Returned normalised by the drive Omega."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granflow.config import SCHEMA
from granflow.errors import InputError
from granflow.fitting.response import RadialResponse
from granflow.io.hdf5 import open_hdf5


@dataclass
class Profile:
    r: np.ndarray  # mm, increasing
    omega_norm: np.ndarray  # omega / Omega
    omega_norm_err: np.ndarray | None
    source: str
    fill_height: float | None = None  # mm, when the file knows it (a simulate.h5 point)
    # what the errors are: "measurement" (independent from point to point unless `subsets`
    # show otherwise) or "realisation" (a band-model average: correlated as its bands are)
    err_kind: str = "measurement"
    subsets: np.ndarray | None = None  # (subsets, points) omega/Omega of independent parts
    realisation_err: np.ndarray | None = None  # noise of the flow a recording follows
    response: RadialResponse | None = None  # what a PIV profile's rings read of the flow
    # the part of omega_norm_err common to every ring (a PIV profile's scale error)
    scale_err: np.ndarray | None = None


# how far omega may exceed the drive beyond 3 of its standard errors before a profile is
# taken for misread: the grains are carried by the drive, never faster
DRIVE_TOLERANCE = 0.02


def check_drive(r: np.ndarray, omega_norm: np.ndarray, err: np.ndarray | None, where: str,
                causes: str) -> None:
    """Refuse a profile whose omega exceeds the drive Omega beyond its errors, naming the
    likely `causes`."""
    sigma = np.zeros_like(omega_norm) if err is None else np.nan_to_num(err, nan=0.0)
    excess = omega_norm - 1 - DRIVE_TOLERANCE - 3 * sigma
    if np.nanmax(excess, initial=-np.inf) > 0:
        k = int(np.nanargmax(excess))
        raise InputError(f"{where}: omega reaches {omega_norm[k]:.3f} Omega at r = {r[k]:.1f} "
                         f"mm, faster than the drive beyond its errors; {causes}")


# a profile is carried by the drive: the surface may rest (bands taking the inner route)
# but never turns backwards; below this share of -Omega beyond its errors it does
MAX_BACKWARDS = 0.1


def check_carried(p: Profile) -> None:
    """Refuse a profile that turns against the drive, which no Eq. 3 profile describes (its
    fit would 'converge' at an enormous chi^2), naming the likely causes."""
    sigma = np.zeros_like(p.omega_norm) if p.omega_norm_err is None else p.omega_norm_err
    low = int(np.argmin(p.omega_norm + 3 * sigma))
    if p.omega_norm[low] + 3 * sigma[low] < -MAX_BACKWARDS:
        raise InputError(
            f"{p.source}: omega turns against the drive (down to {p.omega_norm[low]:.3g} "
            f"Omega, at r = {p.r[low]:.4g} mm), which no split-bottom profile does: a drive "
            "turning clockwise as displayed read with the wrong sign (piv.direction, a "
            "mirrored camera), or cell.omega of the wrong sign")


def check_profile(p: Profile, r_inner: float, r_outer: float, min_points: int,
                  omega: float | None = None) -> None:
    """One clear error for a profile that cannot be fitted."""
    name = p.source
    if p.r.ndim != 1 or p.omega_norm.shape != p.r.shape:
        raise InputError(f"{name}: r and omega must be 1-d of equal length")
    if p.r.size < min_points:
        raise InputError(f"{name}: {p.r.size} points, fewer than the {min_points} "
                         f"parameters of the fit")
    for label, values in (("r", p.r), ("omega", p.omega_norm),
                          ("omega_err", p.omega_norm_err)):
        if values is not None and not np.all(np.isfinite(values)):
            bad = int(np.count_nonzero(~np.isfinite(values)))
            raise InputError(f"{name}: {bad} NaN or infinite value(s) in {label}")
    if np.any(np.diff(p.r) <= 0):
        raise InputError(f"{name}: radii must be strictly increasing")
    tol = 1e-9 * r_outer
    if p.r[0] < r_inner - tol or p.r[-1] > r_outer + tol:
        raise InputError(f"{name}: radii {p.r[0]:g}..{p.r[-1]:g} mm lie outside the gap "
                         f"[{r_inner:g}, {r_outer:g}] mm (cell.r_inner, cell.r_outer)")
    if p.omega_norm_err is not None and np.any(p.omega_norm_err < 0):
        raise InputError(f"{name}: negative values in omega_err")
    if omega is not None:
        check_carried(p)
        check_drive(p.r, p.omega_norm, p.omega_norm_err, name,
                    f"is cell.omega = {omega:g} rad/s this profile's drive, and is its omega "
                    "in rad/s (a table of omega/Omega read as rad/s looks like this)?")


def _from_csv(path: Path, omega: float) -> Profile:
    import pandas as pd

    try:
        table = pd.read_csv(path, comment="#")
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise InputError(f"cannot read profile table {path}: {exc}") from None
    columns = [c.strip() for c in table.columns]
    table.columns = columns
    for need in ("r_mm", "omega"):
        if need not in columns:
            raise InputError(f"{path}: missing column '{need}' (found {', '.join(columns)})")
    try:
        r = table["r_mm"].to_numpy(dtype=float)
        w = table["omega"].to_numpy(dtype=float)
        err = table["omega_err"].to_numpy(dtype=float) if "omega_err" in columns else None
    except ValueError as exc:
        raise InputError(f"{path}: non-numeric values ({exc})") from None
    if "flag" in columns:
        ok = table["flag"].to_numpy() == 0
        r, w, err = r[ok], w[ok], None if err is None else err[ok]
    return Profile(r, w / omega, None if err is None else err / omega, str(path))


def _from_simulate(res, path: Path, mu_rel: float, fill_height: float) -> Profile:
    a = int(np.argmin(abs(res.mu_rel - mu_rel)))
    b = int(np.argmin(abs(res.fill_height - fill_height)))
    return Profile(res.r, res.omega_norm[a, b], res.omega_norm_err[a, b],
                   f"{path} at mu_rel={res.mu_rel[a]:g}, H={res.fill_height[b]:g} mm",
                   fill_height=float(res.fill_height[b]), err_kind="realisation")


def _from_piv(res, path: Path, omega: float) -> Profile:
    # flagged rings (no texture, ambiguous peak, out of range) carry no measurement
    ok = res.flag == 0
    subsets = res.omega_subsets[:, ok] / omega if res.omega_subsets is not None else None
    real = (res.omega_err_realisation[ok] / omega
            if res.omega_err_realisation is not None else None)
    c = res.config.cell
    response = RadialResponse(res.r_lo[ok], res.r_hi[ok], c.r_inner, c.r_outer,
                              res.calibration.mm_per_px * res.working_scale,
                              res.config.piv.prefilter, c.d_bulk)
    scale = res.omega_err_scale[ok] / omega if res.omega_err_scale is not None else None
    return Profile(res.r[ok], res.omega[ok] / omega, res.omega_err[ok] / omega, str(path),
                   subsets=subsets, realisation_err=real, response=response, scale_err=scale)


def read_profile(path: str | Path, omega: float,
                 mu_rel: float = SCHEMA["model"]["mu_rel"].default,
                 fill_height: float = SCHEMA["cell"]["fill_height"].default) -> Profile:
    """The profile in `path`; for a simulate.h5, the point nearest (mu_rel, fill_height)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"no such profile file: {path}")
    if path.suffix.lower() in (".csv", ".txt", ".tsv"):
        return _from_csv(path, omega)
    # the readers are imported here: the piv package itself uses this module's drive check
    from granflow.io import piv as io_piv
    from granflow.io import simulate as io_simulate

    with open_hdf5(path) as f:
        stage = f.attrs.get("stage")
    if stage == "simulate":
        return _from_simulate(io_simulate.read(path), path, mu_rel, fill_height)
    if stage == "piv":
        return _from_piv(io_piv.read(path), path, omega)
    raise InputError(f"{path} is a '{stage}' result, not a profile (piv.h5, simulate.h5 or CSV)")
