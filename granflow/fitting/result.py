"""What `granflow fit` finds, as objects: one ProfileFit per profile (its Eq. 3 zones and fit,
the model selection, mu_rel with its table), the series analysis (SeriesFit), and the whole
(FitResult) with the config it was made with. granflow.io.fit writes them to fit.h5 and
reads them back; to_xarray() gives them to a notebook with units and coordinates."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from granflow.band.cell import roughness_eta
from granflow.config import Config
from granflow.fitting.mu_rel import JointFit, ModelTable, MuRelFit
from granflow.fitting.profiles import Profile
from granflow.fitting.series import Law
from granflow.fitting.zones import (
    CONTRACT_NAMES,
    CONTRACT_UNITS,
    PARAM_ZONE,
    SUBSETS,
    ZONES,
    Eq3Fit,
    Selection,
)
from granflow.io.hdf5 import Provenance


def _xarray():
    try:
        import xarray
    except ImportError:
        raise ImportError("to_xarray() needs xarray: pip install 'granflow[xarray]'") from None
    return xarray


@dataclass(frozen=True)
class FitItem:
    """One profile to fit, with the cell parameters that hold for it (H, the drive, the
    bead sizes) and its material (a name; by default the pair of bead sizes)."""

    profile: Profile
    fill_height: float  # mm
    omega: float  # the drive, rad/s
    d_wall: float  # mm
    d_bulk: float  # mm
    material: str = ""

    def __post_init__(self):
        if not self.material:
            object.__setattr__(self, "material",
                               f"d_bulk={self.d_bulk:g}_d_wall={self.d_wall:g}")

    @property
    def eta(self) -> float:
        return roughness_eta(self.d_wall, self.d_bulk)


def contract_value(fit: Eq3Fit, name: str) -> tuple[float, float]:
    """A contract-named parameter (a_i, ..., R_w, xi) of a fit and its error; NaN for a zone
    the fit does not have, or a fit that did not converge."""
    field = CONTRACT_NAMES[name]
    if not fit.converged or PARAM_ZONE[field] not in fit.zones:
        return float("nan"), float("nan")
    return float(getattr(fit.params, field)), float(fit.errors[field])


@dataclass(frozen=True)
class Candidates:
    """The model selection as a result keeps it: each of the seven subsets of zones (in the
    order of zones.SUBSETS) with its criterion, chi^2, parameter count and admissibility."""

    criterion: str  # "bic" or "aic"
    scores: np.ndarray  # (7,)
    chi2: np.ndarray  # (7,)
    n_params: np.ndarray  # (7,)
    admissible: np.ndarray  # (7,) bool: converged and every zone above zones.min_weight

    @classmethod
    def of(cls, selection: Selection) -> Candidates:
        return cls(selection.criterion,
                   np.array([selection.scores[s] for s in SUBSETS]),
                   np.array([fit.chi2 for fit in selection.fits]),
                   np.array([fit.n_params for fit in selection.fits]),
                   np.array([selection.admissible[s] for s in SUBSETS]))


@dataclass(frozen=True)
class ProfileFit:
    """One profile's fit: the chosen zones' Eq. 3 fit (`best`, in fit.form), the same zones
    in the other form, the selection, and mu_rel from the band-model table at its H (None
    with fit.mu_rel = false)."""

    item: FitItem
    best: Eq3Fit
    other_form: Eq3Fit
    candidates: Candidates
    mu_rel: MuRelFit | None
    table: ModelTable | None

    @property
    def integrated(self) -> Eq3Fit:
        """The chosen zones' Eq. 3 fit in the integrated form (whichever form chose them)."""
        return self.best if self.best.form == "integrated" else self.other_form

    def eq3_curve(self, r, r_inner: float, r_outer: float) -> np.ndarray | None:
        """omega/Omega of the chosen Eq. 3 fit at `r` (None if it did not converge)."""
        b = self.best
        return b.params.omega(r, r_inner, r_outer, b.omega_inner) if b.converged else None

    def to_xarray(self, r_inner: float, r_outer: float):
        """The profile, its Eq. 3 fit and (with mu_rel) the band model and chi^2(mu_rel) as
        one Dataset: coordinates r (the profile's radii), r_model (the lattice columns
        compared) and mu_grid."""
        xr = _xarray()
        p, b = self.item.profile, self.best
        data = {"omega_norm": ("r", p.omega_norm, {"units": "1",
                                                   "long_name": "measured omega/Omega"})}
        if p.omega_norm_err is not None:
            data["omega_norm_err"] = ("r", p.omega_norm_err, {"units": "1"})
        curve = self.eq3_curve(p.r, r_inner, r_outer)
        if curve is not None:
            data["eq3"] = ("r", curve, {"units": "1", "long_name": f"Eq. 3 fit ({b.form} "
                                        f"form), zones {'+'.join(b.zones)}"})
        coords = {"r": ("r", p.r, {"units": "mm", "long_name": "radius"})}
        attrs = {"source": p.source, "fill_height": self.item.fill_height,
                 "omega_drive": self.item.omega, "material": self.item.material,
                 "zones": ",".join(b.zones), "form": b.form, "converged": int(b.converged)}
        for name in CONTRACT_NAMES:
            attrs[name], attrs[name + "_err"] = contract_value(b, name)
        mu = self.mu_rel
        if mu is not None:
            coords["r_model"] = ("r_model", mu.r, {"units": "mm",
                                                   "long_name": "radii compared"})
            coords["mu_grid"] = ("mu_grid", mu.mu_grid, {"units": "1", "long_name": "mu_rel"})
            data["data_on_columns"] = ("r_model", mu.data, {
                "units": "1", "long_name": "measured omega/Omega on the lattice columns"})
            data["model"] = ("r_model", mu.model, {"units": "1", "long_name":
                                                   "band model at the fitted mu_rel"})
            data["model_err"] = ("r_model", mu.model_err, {"units": "1"})
            data["chi2"] = ("mu_grid", mu.chi2_grid, {"units": "1", "long_name":
                                                      "misfit against the pooled table"})
            attrs.update(mu_rel=mu.value, mu_rel_ci_low=mu.ci_low, mu_rel_ci_high=mu.ci_high,
                         mu_rel_ci95_low=mu.ci95_low, mu_rel_ci95_high=mu.ci95_high,
                         mu_rel_table_err=mu.table_err,
                         mu_rel_identifiable=int(mu.identifiable))
        return xr.Dataset(data, coords=coords, attrs=attrs)


# the columns of a series table that are not Eq. 3 parameters, and their units
SERIES_UNITS = {"source": "", "H_mm": "mm", "d_bulk_mm": "mm", "d_wall_mm": "mm", "eta": "1",
                "zones": "", **{k: u for name, unit in CONTRACT_UNITS.items()
                                for k, u in ((name, unit), (name + "_err", unit))},
                "mu_rel": "1", "mu_rel_low": "1", "mu_rel_high": "1", "mu_rel_err": "1",
                "material": ""}


@dataclass(frozen=True)
class SeriesFit:
    """The laws of a series: one row per profile in `table` (units in `units`), the laws in
    H of each material (the one with the most profiles first), mu_rel against the wall
    roughness over the materials, and each material's joint mu_rel."""

    table: dict[str, np.ndarray]
    units: dict[str, str]
    laws: dict[str, list[Law]]
    roughness: Law
    mu_summary: dict[str, float]  # of the largest material
    material: np.ndarray  # the profiles of the largest material
    joints: list[JointFit]  # one per material, in the order of `laws` (none without mu_rel)


@dataclass(frozen=True)
class FitResult:
    """Everything `granflow fit` finds, with the config it was made with (and, read from a
    file, the provenance)."""

    profiles: tuple[ProfileFit, ...]
    series: SeriesFit | None  # with more than one profile
    config: Config
    seconds: float  # wall time of the tables, the fits and the series
    provenance: Provenance | None = None

    def to_xarray(self):
        """One Dataset with a `profile` dimension: each profile's zones, Eq. 3 parameters
        with errors, zone weights and mu_rel (what /eq3 and /mu_rel hold). The profiles'
        curves lie on radii of their own: ProfileFit.to_xarray gives each."""
        xr = _xarray()
        fits = self.profiles
        data = {
            "source": ("profile", [f.item.profile.source for f in fits], {"units": ""}),
            "fill_height": ("profile", [f.item.fill_height for f in fits], {"units": "mm"}),
            "material": ("profile", [f.item.material for f in fits], {"units": ""}),
            "zones": ("profile", [",".join(f.best.zones) for f in fits], {"units": ""}),
            "converged": ("profile", [bool(f.best.converged) for f in fits], {"units": ""}),
        }
        for name, unit in CONTRACT_UNITS.items():
            values = [contract_value(f.best, name) for f in fits]
            data[name] = ("profile", [v for v, _ in values], {"units": unit})
            data[name + "_err"] = ("profile", [e for _, e in values], {"units": unit})
        for z in ZONES:
            data[f"weight_{z}"] = ("profile", [f.best.weights[z] for f in fits], {
                "units": "1", "long_name": f"drop in omega/Omega of the {z} zone"})
        if self.config.fit.mu_rel:
            for key in ("value", "ci_low", "ci_high", "ci95_low", "ci95_high", "table_err"):
                data[f"mu_rel_{key}" if key != "value" else "mu_rel"] = (
                    "profile", [getattr(f.mu_rel, key) for f in fits], {"units": "1"})
            data["mu_rel_identifiable"] = ("profile", [bool(f.mu_rel.identifiable)
                                                       for f in fits], {"units": ""})
        return xr.Dataset(data, coords={"profile": np.arange(len(fits))},
                          attrs={"form": self.config.fit.form,
                                 "criterion": self.config.zones.criterion,
                                 "seconds": self.seconds})
