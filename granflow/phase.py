"""The `granflow phase-diagram` stage: which shear zones form at which (mu_rel, H).

Band-model points over the grid, each slipping until its profile reaches phase.precision,
are stored one file per point as they finish (phase_points/ in the output directory), so an
interrupted sweep continues where it stopped; the zones of each point come from the same
Eq. 3 selection that `granflow fit` applies to measured profiles. Beside them, the
deterministic picture: every family of the variational minimum at each H.
"""

from __future__ import annotations

import logging
import math
import time
import tomllib
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np

from granflow import config as config_mod
from granflow import plots
from granflow.band import Lattice, PointResult, simulate_to_precision
from granflow.band.lattice import BYTES_PER_NODE
from granflow.cell import Cell
from granflow.context import RunContext, check_memory, resolve_threads
from granflow.errors import InputError
from granflow.parallel import map_threads, progress_callback
from granflow.store import (
    Provenance,
    atomic_path,
    linked_nxdata,
    open_result,
    put,
    save_figure,
    write_result,
)
from granflow.variational import FAMILIES, Variational, cheapest
from granflow.zones import ZONES, ZoneRules, select_zones

log = logging.getLogger(__name__)

POINTS_DIR = "phase_points"
# seconds per slip, per lattice node and per neighbour, on one core of the reference machine
# (15 000 slips/s at 21 x 40 nodes with 16 neighbours); used only to refuse huge sweeps
SECONDS_PER_NODE_STEP = 5.3e-9
# profile standard error of one slip's worth of band ends: SE ~ ERROR_PER_SLIP / sqrt(slips)
ERROR_PER_SLIP = 1.35
CLASSIFY_SECONDS = 0.1  # the Eq. 3 selection of one point's profile


@dataclass
class Grid:
    mu_rel: list[float]
    fill_height: list[float]

    @classmethod
    def from_config(cls, cfg: dict) -> Grid:
        s, p = cfg["sweep"], cfg["phase"]
        mu = s["mu_rel"] or np.linspace(*p["mu_rel_range"], p["mu_rel_points"]).tolist()
        h = s["fill_height"] or np.linspace(*p["fill_height_range"],
                                            p["fill_height_points"]).tolist()
        for name, values in (("mu_rel", mu), ("fill_height", h)):
            if sorted(values) != list(values):
                raise InputError(f"sweep.{name} must be increasing for a phase diagram, "
                                 f"got {values}")
        return cls([float(v) for v in mu], [float(v) for v in h])

    def points(self) -> list[tuple[float, float]]:
        return [(mu, h) for mu in self.mu_rel for h in self.fill_height]


def fingerprint(cfg: dict) -> dict:
    """What a stored point depends on: a stored sweep with another fingerprint is refused."""
    c, m, p = cfg["cell"], cfg["model"], cfg["phase"]
    return {"cell": {k: c[k] for k in ("r_inner", "r_outer")},
            "model": {k: m[k] for k in ("cell_size", "neighbours", "seed", "transient")},
            "phase": {k: p[k] for k in ("precision", "block", "min_blocks", "max_slips")}}


def _point_name(mu: float, h: float) -> str:
    return f"mu{mu:.10g}_H{h:.10g}.npz"


class PointStore:
    """Finished points, one .npz each, written atomically; the sweep's fingerprint beside."""

    def __init__(self, directory: Path, cfg: dict):
        self.dir = directory
        self.fp = fingerprint(cfg)
        stamp = directory / "sweep.toml"
        if stamp.exists():
            try:
                stored = tomllib.loads(stamp.read_text())
                stored.pop("schema_version", None)
            except (OSError, tomllib.TOMLDecodeError) as exc:
                raise InputError(f"{stamp} is unreadable ({exc}); delete {directory} to "
                                 "start the sweep afresh") from None
            if stored != self.fp:
                diffs = [f"{sec}.{k}" for sec in self.fp for k in self.fp[sec]
                         if stored.get(sec, {}).get(k) != self.fp[sec][k]]
                raise InputError(
                    f"{directory} holds a sweep made with a different config (it differs in "
                    f"{', '.join(diffs) or 'its layout'}); use another --out or delete it")

    def open(self) -> None:
        self.dir.mkdir(parents=True, exist_ok=True)
        stamp = self.dir / "sweep.toml"
        if not stamp.exists():
            with atomic_path(stamp) as tmp:
                tmp.write_text(config_mod.to_toml(self.fp))

    def load(self, mu: float, h: float) -> dict | None:
        path = self.dir / _point_name(mu, h)
        if not path.exists():
            return None
        try:
            with np.load(path) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            log.warning("phase: stored point %s is unreadable (%s); running it again", path,
                        exc)
            return None

    def save(self, mu: float, h: float, res: PointResult, seconds: float) -> dict:
        point = {"r": res.lattice.r, "omega_norm": res.omega_norm,
                 "omega_norm_err": res.omega_norm_err, "end_fraction": res.end_distribution,
                 "zone_fraction": res.zone_fraction, "dissipation": res.dissipation,
                 "dissipation_err": res.dissipation_err, "slips": res.slips,
                 "seconds": seconds}
        with atomic_path(self.dir / _point_name(mu, h)) as tmp, open(tmp, "wb") as fh:
            np.savez(fh, **point)
        return point


def estimate(cfg: dict, grid: Grid, threads: int) -> tuple[float, int]:
    """Estimates of the sweep's wall time (s; every point at the slips the precision needs
    where the profile is least certain) and of its memory (bytes)."""
    c, m, p = cfg["cell"], cfg["model"], cfg["phase"]
    need = min(p["max_slips"], max(p["block"] * p["min_blocks"],
                                   math.ceil((ERROR_PER_SLIP / p["precision"]) ** 2)))
    seconds, biggest = 0.0, 0
    for mu, h in grid.points():
        lat = Lattice(c["r_inner"], c["r_outer"], h, m["cell_size"], mu, m["neighbours"])
        seconds += ((need + m["transient"]) * lat.n_nodes * m["neighbours"]
                    * SECONDS_PER_NODE_STEP + CLASSIFY_SECONDS)
        biggest = max(biggest, lat.n_nodes)
    n_r = round((c["r_outer"] - c["r_inner"]) / m["cell_size"])
    memory = (threads * biggest * BYTES_PER_NODE
              + len(grid.points()) * (n_r * 8 * 4 + 8 * (p["max_slips"] // p["block"]) * n_r))
    return seconds / max(threads, 1), memory


def _classify(point: dict, cell: Cell, rules: ZoneRules) -> tuple[np.ndarray, np.ndarray]:
    sel = select_zones(point["r"], point["omega_norm"], point["omega_norm_err"],
                       cell.r_inner, cell.r_outer, rules)
    best = sel.best
    present = np.array([z in best.zones for z in ZONES]) if best.converged else np.zeros(3, bool)
    weight = np.array([best.weights[z] for z in ZONES]) if best.converged else np.full(3, np.nan)
    return present, weight


def _measured(paths: list[str]) -> list[dict]:
    """(mu_rel, H, zones, source) of every profile in the given fit.h5 files."""
    out = []
    for path in paths:
        with open_result(path, stage="fit") as f:
            mu = np.atleast_1d(f["mu_rel"].attrs["value"])
            lo = np.atleast_1d(f["mu_rel"].attrs["ci_low"])
            hi = np.atleast_1d(f["mu_rel"].attrs["ci_high"])
            h = np.atleast_1d(f["mu_rel"].attrs["fill_height"])
            zones = np.atleast_1d(f["eq3"].attrs["zones"])
            for k in range(mu.size):
                z = zones[k].decode() if isinstance(zones[k], bytes) else str(zones[k])
                out.append({"mu_rel": float(mu[k]), "ci_low": float(lo[k]),
                            "ci_high": float(hi[k]), "fill_height": float(h[k]),
                            "zones": z, "source": str(path)})
    if any(not math.isfinite(p["mu_rel"]) for p in out):
        log.warning("phase: measured profiles without a fitted mu_rel are not drawn")
    return [p for p in out if math.isfinite(p["mu_rel"])]


def run(cfg: dict, out_dir: Path, ctx: RunContext, fit_files: list[str],
        force: bool = False) -> Path:
    grid = Grid.from_config(cfg)
    c, m, p = cfg["cell"], cfg["model"], cfg["phase"]
    cell = Cell.from_config(cfg)
    rules = ZoneRules.from_config(cfg)
    measured = _measured(fit_files)
    threads = resolve_threads(cfg["run"]["threads"])
    seconds_est, memory_est = estimate(cfg, grid, threads)
    if not force:
        if seconds_est > p["max_seconds"]:
            raise InputError(
                f"this sweep of {len(grid.points())} points is estimated to take about "
                f"{seconds_est / 60:.0f} min on {threads} threads, more than phase.max_seconds "
                f"= {p['max_seconds']:g} s; coarsen the grid or phase.precision, or pass --force")
        check_memory(memory_est, cfg["run"]["memory_fraction"],
                     "coarsen the grid, or pass --force")
    out_dir = Path(out_dir)
    store = PointStore(out_dir / POINTS_DIR, cfg)
    store.open()

    todo, points = [], {}
    for mu, h in grid.points():
        stored = store.load(mu, h)
        if stored is None:
            todo.append((mu, h))
        else:
            points[(mu, h)] = stored
    log.info("phase: %d x %d grid, %d points stored, %d to run, about %.0f s on %d threads",
             len(grid.mu_rel), len(grid.fill_height), len(points), len(todo),
             seconds_est * len(todo) / max(len(grid.points()), 1), threads)

    start = time.monotonic()
    with ThreadPoolExecutor(max_workers=1) as side:
        # the continuum minimum is plain numpy: it runs beside the compiled band model
        variational = side.submit(lambda: [Variational.at(cell, h) for h in grid.fill_height])
        bar = ctx.progress(len(todo), "phase", "points")
        classified = {}

        def one(point, stop):
            mu, h = point
            lat = Lattice(c["r_inner"], c["r_outer"], h, m["cell_size"], mu, m["neighbours"])
            t0 = time.monotonic()
            res = simulate_to_precision(lat, precision=p["precision"], block=p["block"],
                                        min_blocks=p["min_blocks"], max_slips=p["max_slips"],
                                        transient=m["transient"], seed=m["seed"],
                                        on_progress=progress_callback(stop))
            saved = store.save(mu, h, res, time.monotonic() - t0)
            classified[point] = _classify(saved, cell, rules)
            bar.advance(1)
            return saved

        try:
            done = map_threads(one, todo, threads,
                               cost=lambda pt: pt[1])  # deeper layers are dearer
        except KeyboardInterrupt:
            log.warning("phase: interrupted; the finished points are kept in %s and a rerun "
                        "continues from them", store.dir)
            raise
        bar.close()
        points.update(zip(todo, done, strict=True))
        for key in points.keys() - classified.keys():
            classified[key] = _classify(points[key], cell, rules)
        families = variational.result()
    seconds = time.monotonic() - start
    log.info("phase: %d points in %.1f s", len(todo), seconds)

    prov = Provenance(command_line=ctx.command_line, config_toml=config_mod.to_toml(cfg),
                      threads=threads, seeds=[m["seed"]])
    path = out_dir / "phase.h5"
    result = PhaseResult(grid, points, classified, families, measured, cell)
    with write_result(path, "phase", prov) as f:
        _write(f, cfg, result, seconds)
    save_figure(plots.phase_diagram(result), out_dir / "phase.png")
    save_figure(plots.dissipation(result), out_dir / "dissipation.png")
    log.info("wrote %s", path)
    return path


@dataclass
class PhaseResult:
    grid: Grid
    points: dict[tuple[float, float], dict]
    classified: dict[tuple[float, float], tuple[np.ndarray, np.ndarray]]
    families: list[Variational]  # one per fill height
    measured: list[dict]
    cell: Cell

    def array(self, key: str) -> np.ndarray:
        return np.array([[self.points[(mu, h)][key] for h in self.grid.fill_height]
                         for mu in self.grid.mu_rel])

    @property
    def zones(self) -> np.ndarray:
        return np.array([[self.classified[(mu, h)][0] for h in self.grid.fill_height]
                         for mu in self.grid.mu_rel])

    @property
    def zone_weight(self) -> np.ndarray:
        return np.array([[self.classified[(mu, h)][1] for h in self.grid.fill_height]
                         for mu in self.grid.mu_rel])

    @cached_property
    def winners(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per grid point: index of the cheapest family, its R_c, all families' costs."""
        shape = (len(self.grid.mu_rel), len(self.grid.fill_height))
        index = np.zeros(shape, int)
        r_c = np.zeros(shape)
        costs = np.zeros(shape + (len(FAMILIES),))
        for a, mu in enumerate(self.grid.mu_rel):
            for b, var in enumerate(self.families):
                evaluation = var.evaluate(mu)
                name, r_c[a, b] = cheapest(evaluation)
                index[a, b] = FAMILIES.index(name)
                costs[a, b] = [evaluation[k][0] for k in FAMILIES]
        return index, r_c, costs


def _write(f, cfg: dict, res: PhaseResult, seconds: float) -> None:
    order = ",".join(ZONES)
    put(f, "mu_rel", res.grid.mu_rel, "1", long_name="wall/bulk friction ratio mu_rel")
    put(f, "fill_height", res.grid.fill_height, "mm", long_name="filling height H")
    put(f, "zones", res.zones, "1", order=order,
        long_name="zones present (Eq. 3 selection, zones.* rules)")
    put(f, "zone_weight", res.zone_weight, "1", order=order,
        long_name="drop in omega/Omega carried by each zone of the selected Eq. 3 fit")
    first = next(iter(res.points.values()))
    put(f, "r", first["r"], "mm", long_name="lattice column centres")
    put(f, "omega_norm", res.array("omega_norm"), "1", long_name="band-model omega/Omega")
    put(f, "omega_norm_err", res.array("omega_norm_err"), "1",
        long_name="batch-means standard error over blocks of phase.block slips")
    put(f, "zone_fraction", res.array("zone_fraction"), "1", order=order,
        long_name="fraction of slips ending next to the inner wall, the outer wall, between")
    put(f, "slips", res.array("slips"), "1", long_name="slips recorded until the precision")
    put(f, "point_seconds", res.array("seconds"), "s", long_name="wall time of each point")
    put(f, "dissipation", res.array("dissipation"), "mu_bulk*mm^4",
        long_name="mean band cost per slip")
    f.attrs["precision"] = cfg["phase"]["precision"]
    f.attrs["seconds"] = seconds
    f.attrs["criterion"] = cfg["zones"]["criterion"]
    f.attrs["min_weight"] = cfg["zones"]["min_weight"]
    linked_nxdata(f, "zone_map", "zone_weight", ["mu_rel", "fill_height"],
                  title="zone weights over (mu_rel, H)")

    v = f.create_group("variational")
    v.attrs["H_star"] = res.cell.h_star
    v.attrs["order"] = ",".join(FAMILIES)
    put(v, "fill_height", res.grid.fill_height, "mm")
    put(v, "R_c", [var.bulk.r_c for var in res.families], "mm",
        long_name="surface end of the bulk band from the split point")
    put(v, "mu_rel_star", [var.mu_rel_star for var in res.families], "1",
        long_name="mu_rel above which the bulk band beats the outer wall")
    put(v, "bulk_cost", [var.bulk.cost for var in res.families], "mu_bulk*mm^4")
    put(v, "band_r", np.array([var.bulk.r for var in res.families]), "mm",
        long_name="the bulk band's radius at heights band_h")
    put(v, "band_h", np.array([var.bulk.h for var in res.families]), "mm")
    index, r_c, costs = res.winners
    put(v, "winner", index, "1", long_name="cheapest family at each (mu_rel, H), index "
        "into attr order")
    put(v, "winner_R_c", r_c, "mm", long_name="where the cheapest band meets the surface")
    put(v, "cost", costs, "mu_bulk*mm^4", long_name="Eq. 1 of each family (attr order)")

    if res.measured:
        g = f.create_group("measured")
        put(g, "mu_rel", [p["mu_rel"] for p in res.measured], "1")
        put(g, "mu_rel_ci", [[p["ci_low"], p["ci_high"]] for p in res.measured], "1")
        put(g, "fill_height", [p["fill_height"] for p in res.measured], "mm")
        put(g, "zones", np.array([p["zones"] for p in res.measured], dtype="S"), "")
        put(g, "source", np.array([p["source"] for p in res.measured], dtype="S"), "")
