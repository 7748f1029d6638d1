"""fit.h5: the contract of `granflow fit` (README, docs/fit.md) written from a FitResult and
read back into one.

/eq3 and /mu_rel hold every profile's result as attributes (scalars for one profile, arrays
for a series), /mu_rel_joint the joint mu_rel of the first material (and one subgroup per
material when there are several), /profiles/NNN each profile's data, both Eq. 3 forms, the
selection and the mu_rel table, /series the table and laws of a series."""

from __future__ import annotations

from pathlib import Path

import h5py
import numpy as np

from granflow.band import Lattice
from granflow.fitting.analysis import LAWS_IN_H, materials_by_size
from granflow.fitting.classic import ClassicFitResult
from granflow.fitting.mu_rel import JointFit, ModelTable, MuRelFit
from granflow.fitting.profiles import Profile
from granflow.fitting.result import (
    SERIES_UNITS,
    Candidates,
    FitItem,
    FitResult,
    ProfileFit,
    SeriesFit,
    contract_value,
)
from granflow.fitting.series import Law
from granflow.fitting.zones import (
    CONTRACT_NAMES,
    PARAM_ZONE,
    SUBSETS,
    ZONES,
    Eq3,
    Eq3Fit,
    zone_weights,
)
from granflow.io.hdf5 import (
    mark_nxdata,
    open_hdf5,
    put,
    read_config,
    read_provenance,
    result_reader,
)

INTERVAL = ("68 % and 95 %: chi^2 with the residual's full covariance (measurement, "
            "realisation noise of profile and table with the band model's correlation along "
            "r, error floor) rising by 1 and 3.84, times max(1, chi^2/dof) (ci_data_*); with "
            "the table's noise in mu_rel beyond the covariance's, sqrt(table_err^2 - "
            "table_err_cov^2) (table_err: the replicas' fits' spread over sqrt(replicas); "
            "table_err_cov: the part the covariance carries), added in quadrature to each "
            "side, 1 and 1.96 times (ci_*)")
JOINT_TEST = ("the members' chi^2 curves summed, those at one H (one table) shifted together "
              "by their table's noise beyond the covariance's (member_table_err; ci_data_*: "
              "without); p_constant: chi^2 of the joint value above the sum of each "
              "profile's own minimum, with (profiles - 1) degrees of freedom")
MU_KEYS = ("value", "ci_low", "ci_high", "ci95_low", "ci95_high", "identifiable", "message",
           "table_err", "table_err_cov", "ci_data_low", "ci_data_high", "ci95_data_low",
           "ci95_data_high")
JOINT_KEYS = ("value", "ci_low", "ci_high", "ci95_low", "ci95_high", "p_constant",
              "chi2_min", "material", "message", "ci_data_low", "ci_data_high")


def pack(values: list):
    """An attribute over the profiles of a fit.h5: a scalar for one profile; an array
    (strings as HDF5 strings) for a series."""
    if len(values) == 1:
        return values[0]
    if isinstance(values[0], str):
        return np.array(values, dtype=h5py.string_dtype())
    return np.asarray(values)


def write(f: h5py.File, result: FitResult) -> None:
    """The result into `f` (open for writing, provenance already there)."""
    fits, cfg = result.profiles, result.config

    eq3 = f.create_group("eq3")
    eq3.attrs["form"] = cfg.fit.form
    eq3.attrs["criterion"] = cfg.zones.criterion
    eq3.attrs["min_weight"] = cfg.zones.min_weight
    eq3.attrs["zones"] = pack([",".join(r.best.zones) for r in fits])
    eq3.attrs["converged"] = pack([bool(r.best.converged) for r in fits])
    for name in CONTRACT_NAMES:
        values = [contract_value(r.best, name) for r in fits]
        eq3.attrs[name] = pack([v for v, _ in values])
        eq3.attrs[name + "_err"] = pack([e for _, e in values])
    for z in ZONES:
        eq3.attrs[f"weight_{z}"] = pack([r.best.weights[z] for r in fits])
    eq3.attrs["source"] = pack([r.item.profile.source for r in fits])
    eq3.attrs["fill_height"] = pack([r.item.fill_height for r in fits])

    write_mu_rel_summary(f, fits, cfg)
    f.attrs["seconds"] = result.seconds
    series = result.series
    if series is not None and series.joints:
        _write_joints(f.create_group("mu_rel_joint"), series.joints, fits)

    for k, res in enumerate(fits):
        _write_profile(f.create_group(f"profiles/{k:03d}"), res, cfg.cell)
    if series is not None:
        _write_series(f.create_group("series"), series)


def write_mu_rel_summary(f: h5py.File, fits, cfg) -> None:
    """/mu_rel: every profile's mu_rel (fits: anything with item, mu_rel and table)."""
    g = f.create_group("mu_rel")
    g.attrs["fill_height"] = pack([r.item.fill_height for r in fits])
    if cfg.fit.mu_rel:
        for key in (*MU_KEYS, "chi2_min", "dof", "birge"):
            g.attrs[key] = pack([getattr(r.mu_rel, key) for r in fits])
        g.attrs["interval"] = INTERVAL
        f_cfg = cfg.fit
        g.attrs["table_points"] = pack([r.table.mu_rel.size for r in fits])
        g.attrs["table_step"] = f_cfg.mu_rel_step
        g.attrs["replicas"] = f_cfg.replicas
        g.attrs["slips_per_run"] = pack([r.table.slips for r in fits])
        g.attrs["table_noise"] = f_cfg.table_noise
        # the part of fit.mu_rel_range each table ran (fit.table_focus; its values are in
        # /profiles/k/mu_rel/table/mu_rel)
        g.attrs["table_focus"] = f_cfg.table_focus
        g.attrs["table_low"] = pack([float(r.table.mu_rel[0]) for r in fits])
        g.attrs["table_high"] = pack([float(r.table.mu_rel[-1]) for r in fits])
    else:
        for key in ("value", "ci_low", "ci_high"):
            g.attrs[key] = pack([float("nan")] * len(fits))
        g.attrs["message"] = "not fitted (fit.mu_rel = false)"


def write_profile_data(g, p):
    """A fitted profile's /profiles/k/data group: r, omega_norm and its errors (the fit's
    curve goes beside them, then the group is marked NXdata)."""
    data = g.create_group("data")
    put(data, "r", p.r, "mm")
    put(data, "omega_norm", p.omega_norm, "1", long_name="measured omega/Omega")
    if p.omega_norm_err is not None:
        put(data, "omega_norm_err", p.omega_norm_err, "1")
    return data


def _write_profile(g, res: ProfileFit, cell) -> None:
    p, best = res.item.profile, res.best
    g.attrs["source"] = p.source
    g.attrs["fill_height"] = res.item.fill_height
    g.attrs["omega_drive"] = res.item.omega
    data = write_profile_data(g, p)
    if best.converged:
        put(data, "eq3", res.eq3_curve(p.r, cell.r_inner, cell.r_outer), "1",
            long_name=f"Eq. 3 fit ({best.form} form), zones {'+'.join(best.zones)}")
    mark_nxdata(data, "omega_norm", ["r"], title=p.source)
    for form_fit in (best, res.other_form):
        e = g.create_group(f"eq3_{form_fit.form}")
        e.attrs["zones"] = ",".join(form_fit.zones)
        e.attrs["converged"] = form_fit.converged
        e.attrs["message"] = form_fit.message
        e.attrs["chi2"] = form_fit.chi2
        e.attrs["n_points"] = form_fit.n_points
        e.attrs["at_bound"] = ",".join(form_fit.at_bound)
        e.attrs["omega_inner"] = form_fit.omega_inner
        for name in CONTRACT_NAMES:
            v, err = contract_value(form_fit, name)
            e.attrs[name] = v
            e.attrs[name + "_err"] = err
    sel, c = g.create_group("selection"), res.candidates
    names = ["+".join(s) for s in SUBSETS]
    put(sel, "subset", np.array(names, dtype="S"), "", long_name="zones of each candidate")
    put(sel, "criterion", c.scores, "1", long_name=c.criterion.upper())
    put(sel, "chi2", c.chi2, "1")
    put(sel, "n_params", c.n_params, "1")
    put(sel, "admissible", c.admissible, "1",
        long_name="converged and every zone above zones.min_weight")
    if res.mu_rel is not None:
        write_mu_rel(g.create_group("mu_rel"), res.mu_rel, res.table)


def write_mu_rel(mg, m: MuRelFit, t: ModelTable) -> None:
    """/profiles/k/mu_rel: one profile's chi^2(mu_rel), the compared columns and its table."""
    for key in MU_KEYS:
        mg.attrs[key] = getattr(m, key)
    put(mg, "mu_grid", m.mu_grid, "1")
    put(mg, "chi2", m.chi2_grid, "1", long_name="misfit against the pooled table")
    mark_nxdata(mg, "chi2", ["mu_grid"], title="misfit chi^2(mu_rel)")
    put(mg, "replica_values", m.replica_values, "1")
    put(mg, "r", m.r, "mm", long_name="radii compared")
    put(mg, "data", m.data, "1", long_name="measured omega/Omega on the lattice columns")
    put(mg, "model", m.model, "1", long_name="band model at the fitted mu_rel")
    put(mg, "model_err", m.model_err, "1")
    tg = mg.create_group("table")
    put(tg, "mu_rel", t.mu_rel, "1")
    put(tg, "r", t.r, "mm")
    put(tg, "omega_norm", t.omega_norm, "1", long_name="band model (replica, mu_rel, r)")
    put(tg, "omega_norm_err", t.omega_norm_err, "1")
    tg.attrs["slips"] = t.slips
    tg.attrs["seed"] = t.seed


def _write_joints(g, joints: list[JointFit], fits) -> None:
    """/mu_rel_joint: the first (largest) material's joint fit on the group itself; with
    several materials, one subgroup each as well."""

    def fill(group, j: JointFit) -> None:
        for key in JOINT_KEYS:
            group.attrs[key] = getattr(j, key)
        group.attrs["members"] = np.array(j.members, dtype=np.int64)
        group.attrs["member_sources"] = np.array(
            [fits[k].item.profile.source for k in j.members], dtype=h5py.string_dtype())
        group.attrs["member_fill_height"] = [fits[k].item.fill_height for k in j.members]
        group.attrs["member_pulls"] = j.pulls
        group.attrs["member_table_err"] = j.table_err
        group.attrs["test"] = JOINT_TEST

    fill(g, joints[0])
    if len(joints) > 1:
        for j in joints:
            fill(g.create_group(_group_name(j.material)), j)


def _group_name(material: str) -> str:
    return material.replace("/", "_")


def _write_series(g, series: SeriesFit) -> None:
    for key, values in series.table.items():
        put(g, key, values.astype("S") if values.dtype.kind in "US" else values,
            series.units[key])

    def write_law(parent, law: Law) -> None:
        lg = parent.create_group(f"law_{law.name}")
        lg.attrs["formula"] = law.formula
        lg.attrs["message"] = law.message
        lg.attrs["determined"] = law.determined
        lg.attrs["n_points"] = law.n_points
        if law.eta is not None:
            lg.attrs["eta"] = law.eta
        for k, v in law.params.items():
            lg.attrs[k] = v
            lg.attrs[k + "_err"] = law.errors[k]

    materials = list(series.laws)
    for law in [*series.laws[materials[0]], series.roughness]:  # the largest material's
        write_law(g, law)
    for name in materials:
        mg = g.create_group(f"materials/{_group_name(name)}")
        for law in series.laws[name]:
            write_law(mg, law)
    put(g, "in_H_laws", series.material, "1", long_name="profile of the material whose laws "
        "in H stand in /series/law_* (the one with the most profiles; every material's are "
        "in /series/materials)")
    s = g.create_group("mu_rel_summary")
    for k, v in series.mu_summary.items():
        s.attrs[k] = v


# ------------------------------------------------------------------------------ reading


@result_reader
def read(path: str | Path) -> FitResult | ClassicFitResult:
    """A fit.h5 as the FitResult it was written from. What the file does not keep stays
    out: the six candidate fits not chosen (their criterion, chi^2 and parameter counts
    are in `candidates`), the table's batches, the data's errors on the lattice columns
    and the series laws' points and curves (their parameters, errors and verdicts are
    read). A classic cell's fit.h5 reads as its ClassicFitResult (granflow.io.fit_classic)."""
    with open_hdf5(path, "fit") as f:
        cfg = read_config(f)
        from granflow.io import fit_classic  # it writes mu_rel with this module's helpers

        if fit_classic.is_classic(f):
            return fit_classic.read(f, cfg, read_provenance(f))
        n = len(f["profiles"])
        series = _read_series(f) if "series" in f else None
        fits = tuple(_read_profile(f, k, n, cfg, series) for k in range(n))
        return FitResult(fits, series, cfg, float(f.attrs["seconds"]), read_provenance(f))


def _at(value, k: int, n: int):
    """Profile k's entry of a /eq3 or /mu_rel attribute (a scalar for one profile)."""
    return value if n == 1 else value[k]


def _str(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _read_eq3(a, form: str, weights: dict[str, float] | None, weighted: bool,
              free_offset: bool, cell) -> Eq3Fit:
    zones = tuple(_str(a["zones"]).split(","))
    fields = [field for field, zone in PARAM_ZONE.items() if zone in zones]
    converged = bool(a["converged"])
    values = {name: float(a[name]) for name in CONTRACT_NAMES}
    params = Eq3.from_contract(values) if converged else Eq3()
    errors = {CONTRACT_NAMES[name]: float(a[name + "_err"]) for name in CONTRACT_NAMES
              if CONTRACT_NAMES[name] in fields}
    if weights is None:  # the other form's: the file keeps its parameters
        weights = (zone_weights(params, zones, cell.r_inner, cell.r_outer) if converged
                   else dict.fromkeys(ZONES, float("nan")))
    at_bound = _str(a["at_bound"])
    return Eq3Fit(zones, form, params, errors, weights, float(a["chi2"]), int(a["n_points"]),
                  len(fields) + int(free_offset and form == "integrated"), converged,
                  _str(a["message"]), at_bound=tuple(at_bound.split(",")) if at_bound else (),
                  omega_inner=float(a["omega_inner"]), weighted=weighted)


def _read_profile(f, k: int, n: int, cfg, series: SeriesFit | None) -> ProfileFit:
    g, top, c = f[f"profiles/{k:03d}"], f["eq3"].attrs, cfg.cell
    d = g["data"]
    err = d["omega_norm_err"][()] if "omega_norm_err" in d else None
    profile = Profile(d["r"][()], d["omega_norm"][()], err, _str(g.attrs["source"]))
    if series is not None:  # the bead sizes and material are kept in the series table
        t = series.table
        item = FitItem(profile, float(g.attrs["fill_height"]), float(g.attrs["omega_drive"]),
                       float(t["d_wall_mm"][k]), float(t["d_bulk_mm"][k]),
                       _str(t["material"][k]))
    else:
        item = FitItem(profile, float(g.attrs["fill_height"]), float(g.attrs["omega_drive"]),
                       c.d_wall, c.d_bulk)
    form = cfg.fit.form
    other = next(name for name in g if name.startswith("eq3_") and name != f"eq3_{form}")
    weights = {z: float(_at(top[f"weight_{z}"], k, n)) for z in ZONES}
    free = cfg.zones.free_offset
    best = _read_eq3(g[f"eq3_{form}"].attrs, form, weights, err is not None, free, c)
    other_fit = _read_eq3(g[other].attrs, other[4:], None, err is not None, free, c)
    s = g["selection"]
    candidates = Candidates(_str(top["criterion"]),
                            s["criterion"][()], s["chi2"][()], s["n_params"][()],
                            s["admissible"][()])
    mu, table = read_mu_rel(f, g, k, n, cfg, item.fill_height)
    return ProfileFit(item, best, other_fit, candidates, mu, table)


def read_mu_rel(f, g, k: int, n: int, cfg, fill_height: float
                ) -> tuple[MuRelFit | None, ModelTable | None]:
    """Profile k's mu_rel and its table from /profiles/k/mu_rel and /mu_rel (None, None
    without)."""
    mu = table = None
    if "mu_rel" in g:
        mg, ma = g["mu_rel"], f["mu_rel"].attrs
        a = mg.attrs
        mu = MuRelFit(float(a["value"]), float(a["ci_low"]), float(a["ci_high"]),
                      float(a["ci95_low"]), float(a["ci95_high"]),
                      float(_at(ma["chi2_min"], k, n)), int(_at(ma["dof"], k, n)),
                      float(_at(ma["birge"], k, n)), mg["replica_values"][()],
                      bool(a["identifiable"]), _str(a["message"]), mg["mu_grid"][()],
                      mg["chi2"][()], mg["r"][()], mg["data"][()], None, mg["model"][()],
                      mg["model_err"][()], *_table_noise(a))
        tg = mg["table"]
        columns = Lattice.of(cfg, fill_height, cfg.model.mu_rel)  # the table's cells
        table = ModelTable(fill_height, tg["mu_rel"][()], tg["r"][()], columns.dr,
                           tg["omega_norm"][()], tg["omega_norm_err"][()],
                           int(tg.attrs["slips"]), int(tg.attrs["seed"]), None)
    return mu, table


def _read_law(name: str, a) -> Law:
    params = {k: float(a[k]) for k in a if f"{k}_err" in a}
    return Law(name, _str(a["formula"]), params, {k: float(a[f"{k}_err"]) for k in params},
               n_points=int(a["n_points"]), message=_str(a["message"]),
               eta=float(a["eta"]) if "eta" in a else None,
               determined=bool(a["determined"]))


def _table_noise(a) -> tuple[float, ...]:
    """table_err, table_err_cov and the intervals of chi^2 alone (68 %, 95 %) of a profile's
    /mu_rel attrs. A fit.h5 written before the table's noise entered the intervals has
    intervals of chi^2 alone and no table_err: those are read as its ci_data_*, and NaN."""
    if "table_err" not in a:
        return (float("nan"), float("nan"), float(a["ci_low"]), float(a["ci_high"]),
                float(a["ci95_low"]), float(a["ci95_high"]))
    return tuple(float(a[key]) for key in ("table_err", "table_err_cov", "ci_data_low",
                                           "ci_data_high", "ci95_data_low", "ci95_data_high"))


def _read_joint(a) -> JointFit:
    members = [int(k) for k in a["members"]]
    if "member_table_err" in a:  # see _table_noise: an older file's intervals are chi^2's
        data = (float(a["ci_data_low"]), float(a["ci_data_high"]), a["member_table_err"])
    else:
        data = (float(a["ci_low"]), float(a["ci_high"]), np.full(len(members), np.nan))
    return JointFit(_str(a["material"]), members, float(a["value"]),
                    float(a["ci_low"]), float(a["ci_high"]), float(a["ci95_low"]),
                    float(a["ci95_high"]), float(a["chi2_min"]), float(a["p_constant"]),
                    a["member_pulls"], _str(a["message"]), *data)


def _read_series(f) -> SeriesFit:
    g = f["series"]
    table, units = {}, {}
    for key in [k for k in SERIES_UNITS if k in g] + [k for k in g if k not in SERIES_UNITS]:
        ds = g[key]
        if isinstance(ds, h5py.Dataset) and key != "in_H_laws":
            values = ds[()]
            table[key] = values.astype(str) if values.dtype.kind == "S" else values
            units[key] = str(ds.attrs["units"])
    names = materials_by_size(table["material"])
    laws = {}
    for name in names:
        mg = g[f"materials/{_group_name(name)}"]
        laws[name] = [_read_law(law, mg[f"law_{law}"].attrs) for law in LAWS_IN_H]
    roughness = _read_law("mu_rel_eta", g["law_mu_rel_eta"].attrs)
    summary = {k: v.item() for k, v in g["mu_rel_summary"].attrs.items()}
    joints = []
    if "mu_rel_joint" in f:
        j = f["mu_rel_joint"]
        joints = [_read_joint(j[_group_name(n)].attrs) for n in names] if len(j) else \
            [_read_joint(j.attrs)]
    return SeriesFit(table, units, laws, roughness, summary, g["in_H_laws"][()], joints)
