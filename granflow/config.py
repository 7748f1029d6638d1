"""Configuration: built-in defaults (the paper's cell), a TOML file over them, then --set.

Every key has one entry in SCHEMA with its type, default, unit and valid range, so that
validation, the documentation table and the resolved-config dump come from one place.
The resolved config is validated as a whole before any stage starts work.
"""

from __future__ import annotations

import copy
import dataclasses
import difflib
import math
import re
import tomllib
from pathlib import Path
from typing import Any

from granflow.errors import InputError

CONFIG_SCHEMA_VERSION = 1
# a Dask scheduler address: protocol://host:port or host:port
SCHEDULER_ADDRESS = re.compile(r"^([a-z][a-z0-9+]*://)?(\[[0-9a-fA-F:]+\]|[\w.\-]+):\d+$")


@dataclasses.dataclass(frozen=True)
class Key:
    kind: str  # "float", "int", "bool", "str", "float_list", "pairs", "center", "scale",
    # "cache" (a folder or "off")
    default: Any
    unit: str
    help: str
    low: float | None = None  # inclusive lower bound unless low_open
    high: float | None = None
    low_open: bool = False
    choices: tuple | None = None


def _pos(default, unit, help, high=None):
    return Key("float", default, unit, help, low=0.0, low_open=True, high=high)


SCHEMA: dict[str, dict[str, Key]] = {
    "cell": {
        "r_inner": Key("float", 57.0, "mm", "radius of the inner cylinder, which turns with the "
                       "bottom inside the split; 0: no inner cylinder", low=0.0),
        "r_outer": _pos(99.0, "mm", "radius of the outer cylinder, at rest with the bottom "
                        "outside the split"),
        "r_split": Key("float", 0.0, "mm", "radius where the bottom is split; 0 means "
                       "cell.r_outer (the paper's cell: the whole bottom turns)", low=0.0),
        "fill_height": _pos(60.0, "mm", "filling height H"),
        "d_bulk": _pos(2.0, "mm", "bead diameter in the bulk"),
        "d_wall": _pos(2.0, "mm", "diameter of the beads glued on the walls"),
        "omega": _pos(0.15, "rad/s", "drive: angular velocity of inner cylinder and bottom"),
    },
    "camera": {
        "fps": _pos(60.0, "1/s", "frames per second"),
        "mm_per_px": Key("scale", 0.07, "mm/px", 'image scale, or "auto" (from the walls and '
                         'the cell\'s radii); a given or recorded scale is checked against '
                         'the walls', low=1e-4, high=10.0),
        "center_px": Key("center", "auto", "px", 'rotation axis [x, y] in pixels, or "auto"'),
    },
    "model": {
        "mu_rel": _pos(0.8, "1", "wall/bulk friction ratio mu_wall/mu_bulk", high=100.0),
        "cell_size": Key(
            "float", 0.0, "mm", "lattice cell side l; 0 means l = cell.d_bulk", low=0.0
        ),
        "neighbours": Key("int", 16, "1", "lattice steps: 8 or 16 neighbours", choices=(8, 16)),
        "slips": Key("int", 20000, "1", "slips averaged per point (after the transient)", low=1),
        "transient": Key("int", 500, "1", "slips discarded before averaging (the mean band "
                         "end relaxes within about 150)", low=0),
        "batches": Key("int", 20, "1", "batches for the batch-means standard error", low=2),
        "seed": Key("int", 20130923, "1", "random seed (every point uses the same stream)", low=0),
        "field": Key("bool", False, "", "also accumulate the field omega(r, h)/Omega"),
        "deterministic": Key(
            "bool", False, "", "strengths at their mean, no renewal: the single minimum band"
        ),
    },
    "sweep": {
        "mu_rel": Key("float_list", [], "1", "mu_rel values swept (empty: model.mu_rel)", low=0.0,
                      low_open=True, high=100.0),
        "fill_height": Key("float_list", [], "mm", "H values swept (empty: cell.fill_height)",
                           low=0.0, low_open=True),
    },
    "synth": {
        "frames": Key("int", 100, "1", "frames to render", low=2, high=1_000_000),
        "size_px": Key("int", 0, "px", "square image side; 0 fits the cell and its rim", low=0,
                       high=20000),
        "center_offset_px": Key("float_list", [0.0, 0.0], "px",
                                "axis offset [dx, dy] from the image centre"),
        "profile": Key("str", "erf", "",
                       'omega(r): "erf", "eq3", or a simulate.h5 / profile CSV path; or a '
                   'dynamics.h5: the flow changes window by window as its series at '
                   'cell.omega does'),
        "r_w": _pos(80.0, "mm", 'centre of the "erf" profile\'s wide zone'),
        "xi": _pos(8.0, "mm", 'width of the "erf" profile\'s wide zone'),
        "eq3": Key("float_list", [0.05, 0.5, 0.02, 0.5, 0.6, 82.0, 8.0], "",
                   "[a_i, b_i, a_o, b_o, a_w, R_w, xi] of Eq. 3 in units of Omega and mm"),
        "packing": Key("float", 0.9, "1", "grain spacing along a ring, in diameters "
                       "(1 = touching)", low=0.0, low_open=True, high=3.0),
        "contrast": Key("float", 1.0, "1", "texture contrast of the beads (1: dark gaps, "
                        "shaded beads; 0: a uniform surface)", low=0.0, high=1.0),
        "jitter": Key("float", 0.0, "mm", "rms random displacement of each grain per frame",
                      low=0.0),
        "renew": Key("float", 0.0, "1", "fraction of beads replaced in place per frame", low=0.0,
                     high=1.0),
        "illumination": Key("float", 0.2, "1", "amplitude of the static illumination gradient",
                            low=0.0, high=0.9),
        "flicker": Key("float", 0.0, "1", "rms relative brightness change per frame", low=0.0,
                       high=0.5),
        "blur": Key("float", 0.0, "1", "exposure as a fraction of the frame interval",
                    low=0.0, high=1.0),
        "noise": Key("float", 2.0, "counts", "rms sensor noise in 8-bit counts", low=0.0,
                     high=100.0),
        "seed": Key("int", 1, "1", "random seed of the scene", low=0),
        "video": Key("bool", False, "", "also write frames.mkv (lossless FFV1)"),
        "png": Key("bool", False, "", "also write a PNG sequence in frames_png/"),
    },
    "piv": {
        "ring_width": _pos(1.0, "mm", "radial width of a ring"),
        "margin": Key("float", 0.0, "mm", "keep rings this far inside both walls", low=0.0),
        "samples_per_grain": Key("float", 8.0, "1", "working resolution: pixels per d_bulk "
                                 "after downscaling (the recording is never upsampled); a bead "
                                 "needs two to show texture", low=2.0, high=100.0),
        "prefilter": Key("float", 1.0, "px", "Gaussian anti-alias filter (working px) before "
                         "unwrapping; it removes the interpolation's pull towards zero shift",
                         low=0.0, high=5.0),
        "lags": Key("float_list", [1, 3, 9, 27], "frames",
                    "candidate frame lags, increasing (lags above a third of the recording "
                    "are skipped)", low=1.0),
        "target_shift": _pos(6.0, "px", "largest displacement (working px) a lag may give"),
        "max_shift": _pos(20.0, "px", "search range of the shortest lag (working px)"),
        "min_peak_ratio": Key("float", 1.5, "1", "primary / secondary correlation peak",
                              low=1.0),
        "min_contrast": Key("float", 0.01, "1", "ring texture rms / mean intensity below "
                            "which a ring has no texture", low=0.0),
        "subsets": Key("int", 8, "1", "independent subsets of frame pairs for the errors",
                       low=2, high=64),
        "series_window": Key("int", 0, "frames", "time-resolved profiles over windows of "
                             "this many frames, half overlapping; 0 = off", low=0),
        "direction": Key("str", "auto", "", 'sign of omega: "ccw" as displayed, "cw", or '
                         '"auto" (the inner cylinder turns forward)',
                         choices=("auto", "ccw", "cw")),
        "refine_center": Key("bool", True, "", "refine a given axis from the walls (by at "
                             "most 5 px); false uses it as it is"),
        "max_frames": Key("int", 0, "1", "use at most this many frames; 0 = all", low=0),
        "mask": Key("str", "", "", "image of the frame's size (PNG, TIFF), nonzero where the "
                    "view of the grains is blocked (a support arm, a cable, a ruler); "
                    '"" = none'),
        "mask_sectors": Key("pairs", [], "deg", "[[from, to], ...] angular sectors hidden at "
                            "every radius, counter-clockwise as displayed from +x (3 o'clock)",
                            low=-360.0, high=720.0),
        "background": Key("str", "none", "", '"median": take away the per-pixel median of '
                          "frames spread over the recording (static marks on a cover glass); "
                          "it takes grains at rest with it, whose rings are then flagged",
                          choices=("none", "median")),
        "drive_check": Key("bool", True, "", "check the frame rate and cell.omega against the "
                           "rotation of the inner cylinder's top, where it shows texture"),
        "min_visible": Key("float", 0.1, "1", "a ring is measured over its visible arc when "
                           "at least this share of its circle is in view (frame, masks)",
                           low=0.0, low_open=True, high=1.0),
    },
    "zones": {
        "criterion": Key("str", "bic", "", "model selection over the 7 subsets of Eq. 3 zones: "
                         '"bic" or "aic"', choices=("bic", "aic")),
        "min_weight": Key("float", 0.03, "1", "smallest drop in omega/Omega a zone must carry "
                          "to count as present", low=0.0, high=1.0),
        "error_floor": Key("float", 0.002, "1", "added in quadrature to every profile error "
                           "(omega/Omega): Eq. 3 is not trusted beyond it", low=0.0, high=0.5),
        "free_offset": Key("bool", False, "", "fit omega(R_i)/Omega instead of fixing it at 1 "
                           "(use when Omega is not known exactly)"),
        "route_fraction": Key("float", 0.03, "1", "band-model zones from the routes: a zone "
                              "is present where at least this share of the bands end next "
                              "to its wall (or between the walls, for the bulk zone)",
                              low=0.0, low_open=True, high=1.0),
    },
    "fit": {
        "form": Key("str", "integrated", "", 'Eq. 3 form that selects the zones: "integrated" '
                    '(omega) or "strain_rate" (-d omega/dr by differences)',
                    choices=("integrated", "strain_rate")),
        "mu_rel": Key("bool", True, "", "fit mu_rel with the band model"),
        "mu_rel_range": Key("float_list", [0.3, 1.6], "1", "[low, high] of the mu_rel table",
                            low=0.0, low_open=True, high=100.0),
        "mu_rel_points": Key("int", 14, "1", "mu_rel values in the table (the smoothing "
                              "splines need 5)", low=5, high=200),
        "mu_rel_step": Key("float", 0.08, "1", "refine the table: a mu_rel value is added "
                           "midway wherever the profile (omega/Omega, at any radius) changes "
                           "by more than this between neighbouring values, up to 3 times "
                           "(0: the grid as given)", low=0.0, high=1.0),
        "replicas": Key("int", 4, "1", "independent replicas of the table (pooled; their "
                        "batches give the band model's correlation along r)", low=1, high=32),
        "slips": Key("int", 20000, "1", "slips per replica and table point (at most: "
                     "see fit.table_noise)", low=100),
        "table_noise": Key("float", 0.0, "1", "size the table by the data: its runs take "
                           "half or a quarter of fit.slips where that keeps the pooled "
                           "table's error (omega/Omega, its largest over r) within this "
                           "share of the profiles' own (its 90th percentile over the "
                           "columns, of the most precise profile at that H); 0 (default): "
                           "always fit.slips (0.5 lowered coverage, docs/fit.md)", low=0.0,
                           high=10.0),
        "table_focus": Key("float", 0.0, "1", "run the table only where the profiles "
                           "need it: a locating pass (the first replica at the starting "
                           "grid) finds each H's 95 % intervals, and only the grid values "
                           "within this margin in mu_rel of them (and one beyond) get every "
                           "replica and the refinement; widened while a fit reaches its "
                           "end; 0 (default): the whole fit.mu_rel_range", low=0.0,
                           high=10.0),
        "grain_sampling": Key("float", 0.08, "1", "a measured (PIV) profile's error from "
                              "where its grains sit: this times d_bulk times |d omega/dr| "
                              "(0.077 measured on rendered scenes; 0 leaves it out)",
                              low=0.0, high=1.0),
        "radial_response": Key("bool", True, "", "compare a PIV profile with the model as "
                               "its rings read it (granflow.fitting.response: the ring, the "
                               "working frame's blur, a bead's footprint, the walls)"),
    },
    "phase": {
        "mu_rel_range": Key("float_list", [0.4, 1.2], "1", "[low, high] of mu_rel when "
                            "sweep.mu_rel is empty", low=0.0, low_open=True, high=100.0),
        "mu_rel_points": Key("int", 17, "1", "mu_rel values when sweep.mu_rel is empty", low=1,
                             high=10000),
        "fill_height_range": Key("float_list", [10.0, 130.0], "mm", "[low, high] of H when "
                                 "sweep.fill_height is empty", low=0.0, low_open=True),
        "fill_height_points": Key("int", 25, "1", "H values when sweep.fill_height is empty",
                                  low=1, high=10000),
        "precision": Key("float", 0.01, "1", "a point stops once the largest standard error of "
                         "its profile omega/Omega is below this", low=0.0, low_open=True,
                         high=0.5),
        "block": Key("int", 200, "1", "slips per block (the unit of the error estimate; the "
                     "band end decorrelates within 1-3 slips)",
                     low=10),
        "min_blocks": Key("int", 10, "1", "blocks before the precision is first tested", low=4),
        "max_slips": Key("int", 200000, "1", "slips at most per point", low=100),
        "max_seconds": Key("float", 3600.0, "s", "refuse (without --force) a sweep estimated "
                           "to take longer", low=0.0, low_open=True),
        "zones": Key("str", "routes", "", 'what /zones of phase.h5 holds: "routes" (where the '
                     'model\'s bands end, zones.route_fraction) or "eq3" (the Eq. 3 '
                     'selection a measured profile gets); the other is kept beside it',
                     choices=("routes", "eq3")),
    },
    "dynamics": {
        "omega": Key("float_list", [0.1, 0.01, 0.006, 0.004, 0.003, 0.002], "rad/s",
                     "drives run (granflow dynamics without INPUT)", low=0.0, low_open=True,
                     high=100.0),
        "mu_rel": _pos(0.3, "1", "mu_rel of the Fig. 5 material: zones at both walls and "
                       "next to none in the bulk", high=100.0),
        "fill_height": _pos(72.0, "mm", "H at which the plain model's two wall zones carry "
                            "equal drops for dynamics.mu_rel (the paper tuned its H to "
                            "about 80 mm for the same balance)"),
        "ageing_rate": Key("float", 0.1, "1", "beta: a cell's strength grows by beta per "
                           "e-fold of the time since it was last renewed; 0 is the plain "
                           "model", low=0.0, high=10.0),
        "ageing_time": _pos(600.0, "s", "tau: the age at which the strengthening sets in; "
                            "set from the paper's Omega_c = 5e-3 rad/s (docs/dynamics.md)"),
        "window": _pos(2.0, "rad", "a window spans this much drive rotation (about 100 "
                       "slips in the paper's cell), so that every drive's windows hold as "
                       "much shear"),
        "edge": _pos(3.0, "d_bulk", "a wall zone's drop is read this far from its wall"),
        "min_zone": Key("float", 0.2, "1", "share of the drop in omega/Omega a wall zone "
                        "must carry in a window to be active", low=0.0, low_open=True,
                        high=1.0),
        "persist": Key("int", 3, "1", "windows a new asymmetric state must hold to count "
                       "as a switch", low=1, high=1000),
        "switches": Key("int", 25, "1", "a drive stops once it has this many switches "
                        "(25: a 20 % error on the mean dwell time)", low=1),
        "turns": _pos(100.0, "1", "drive turns run at least per drive (and by the plain "
                      "model)"),
        "max_turns": _pos(1000.0, "1", "drive turns run at most per drive"),
        "seed": Key("int", 5, "1", "random seed (each drive its own stream from it)", low=0),
    },
    "run": {
        "threads": Key("int", 0, "1", "worker threads; 0 means one per core", low=0, high=256),
        "memory_fraction": Key(
            "float", 0.5, "1", "refuse work whose estimated memory exceeds this share of RAM",
            low=0.0, low_open=True, high=1.0,
        ),
        "scheduler": Key("str", "", "", 'where band-model points run: "" this machine\'s '
                         'threads, "local" a Dask LocalCluster of run.threads workers, or a '
                         'Dask scheduler address "tcp://host:8786"'),
        "connect_timeout": Key("float", 10.0, "s", "how long to wait for the Dask scheduler "
                               "and its first worker", low=0.0, low_open=True, high=3600.0),
        "cache": Key("cache", "", "", 'where band-model results are kept for later runs '
                     '(granflow.band.cache): "" the user\'s cache folder ($XDG_CACHE_HOME/'
                     'granflow, by default ~/.cache/granflow), a folder, or "off"'),
        "stage_cache": Key("bool", False, "", "also keep whole stage results (synth, piv, "
                           "simulate, fit, phase-diagram, dynamics) in run.cache, keyed by "
                           "the config, the inputs' contents and granflow's code, and read "
                           "them back instead of running the stage (granflow.stage_cache)"),
    },
}


def defaults() -> dict[str, dict[str, Any]]:
    return {sec: {k: copy.deepcopy(spec.default) for k, spec in keys.items()}
            for sec, keys in SCHEMA.items()}


def _did_you_mean(word: str, options) -> str:
    close = difflib.get_close_matches(word, list(options), n=1, cutoff=0.6)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _all_dotted() -> list[str]:
    return [f"{s}.{k}" for s, keys in SCHEMA.items() for k in keys]


def _lookup(section: str, key: str) -> Key:
    if section not in SCHEMA:
        raise InputError(f"unknown config section '{section}'{_did_you_mean(section, SCHEMA)}")
    if key not in SCHEMA[section]:
        dotted = f"{section}.{key}"
        raise InputError(f"unknown config key '{dotted}'{_did_you_mean(dotted, _all_dotted())}")
    return SCHEMA[section][key]


def _check_number(name: str, value: Any, spec: Key, integer: bool) -> float | int:
    if isinstance(value, bool) or not isinstance(value, int | float):
        want = "an integer" if integer else "a number"
        raise InputError(f"{name} must be {want}, got {value!r}")
    if integer and not isinstance(value, int):
        raise InputError(f"{name} must be an integer, got {value!r}")
    if not math.isfinite(value):
        raise InputError(f"{name} must be finite, got {value!r}")
    unit = f" {spec.unit}" if spec.unit not in ("", "1") else ""
    if spec.low is not None:
        if spec.low_open and value <= spec.low:
            raise InputError(f"{name} must be > {spec.low:g}{unit}, got {value!r}")
        if not spec.low_open and value < spec.low:
            raise InputError(f"{name} must be >= {spec.low:g}{unit}, got {value!r}")
    if spec.high is not None and value > spec.high:
        raise InputError(f"{name} must be <= {spec.high:g}{unit}, got {value!r}")
    if spec.choices is not None and value not in spec.choices:
        raise InputError(f"{name} must be one of {list(spec.choices)}, got {value!r}")
    return value if integer else float(value)


def _coerce(name: str, value: Any, spec: Key) -> Any:
    if spec.kind == "float":
        return _check_number(name, value, spec, integer=False)
    if spec.kind == "int":
        return _check_number(name, value, spec, integer=True)
    if spec.kind == "bool":
        if not isinstance(value, bool):
            raise InputError(f"{name} must be true or false, got {value!r}")
        return value
    if spec.kind == "str":
        if not isinstance(value, str):
            raise InputError(f"{name} must be a string, got {value!r}")
        if spec.choices is not None and value not in spec.choices:
            raise InputError(f"{name} must be one of {list(spec.choices)}, got {value!r}")
        return value
    if spec.kind == "cache":
        if not isinstance(value, str):
            shown = str(value).lower() if isinstance(value, bool) else repr(value)
            raise InputError(f'{name} must be "" (the user\'s cache folder), a folder path or '
                             f'"off", got {shown}')
        return value
    if spec.kind == "float_list":
        if isinstance(value, int | float) and not isinstance(value, bool):
            value = [value]
        if not isinstance(value, list):
            raise InputError(f"{name} must be a list of numbers, got {value!r}")
        return [_check_number(f"{name}[{i}]", v, spec, integer=False)
                for i, v in enumerate(value)]
    if spec.kind == "pairs":
        if not isinstance(value, list) or any(not isinstance(v, list) or len(v) != 2
                                              for v in value):
            raise InputError(f"{name} must be a list of [from, to] pairs, got {value!r}")
        return [[_check_number(f"{name}[{i}][{j}]", v, spec, integer=False)
                 for j, v in enumerate(pair)] for i, pair in enumerate(value)]
    if spec.kind == "scale":
        if value == "auto":
            return value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InputError(f'{name} must be "auto" or a number of mm per pixel, got '
                             f'{value!r}')
        return _check_number(name, value, spec, integer=False)
    if spec.kind == "center":
        if value == "auto":
            return value
        if (not isinstance(value, list) or len(value) != 2
                or any(isinstance(v, bool) or not isinstance(v, int | float) for v in value)):
            raise InputError(f'{name} must be "auto" or [x, y] in pixels, got {value!r}')
        return [float(v) for v in value]
    raise AssertionError(spec.kind)


def _merge(base: dict, layer: dict, origin: str) -> None:
    for section, table in layer.items():
        if section == "schema_version":
            if table != CONFIG_SCHEMA_VERSION:
                raise InputError(
                    f"{origin}: config schema_version {table!r} is not supported "
                    f"(this granflow reads version {CONFIG_SCHEMA_VERSION})")
            continue
        if not isinstance(table, dict):
            raise InputError(f"{origin}: '{section}' must be a [table]"
                             f"{_did_you_mean(section, SCHEMA)}")
        for key, value in table.items():
            _lookup(section, key)
            base[section][key] = value


def parse_set(item: str) -> tuple[str, str, Any]:
    """Parse one --set KEY=VALUE; VALUE is a TOML value, or a bare string if it is not one."""
    if "=" not in item:
        raise InputError(f"--set expects KEY=VALUE, got '{item}'")
    key, raw = item.split("=", 1)
    key = key.strip()
    if key.count(".") != 1:
        raise InputError(f"--set key must be SECTION.KEY, got '{key}'")
    section, name = key.split(".")
    _lookup(section, name)
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section, name, value


_FIELD_TYPES = {"float": float, "int": int, "bool": bool, "str": str, "cache": str,
                "float_list": tuple[float, ...], "pairs": tuple[tuple[float, float], ...],
                "center": str | tuple[float, float], "scale": str | float}


def _frozen(value: Any) -> Any:
    """Lists become tuples, so that a section is immutable all the way down."""
    return tuple(_frozen(v) for v in value) if isinstance(value, list | tuple) else value


def _thawed(value: Any) -> Any:
    return [_thawed(v) for v in value] if isinstance(value, list | tuple) else value


def _section_class(section: str, keys: dict[str, Key]) -> type:
    """A frozen dataclass with one typed field per key of SCHEMA[section], each defaulting
    to the schema's value: the schema is the one source, the class is generated from it."""
    fields = [(name, _FIELD_TYPES[spec.kind],
               dataclasses.field(default=_frozen(spec.default),
                                 metadata={"unit": spec.unit, "help": spec.help}))
              for name, spec in keys.items()]
    doc = f"[{section}] of the config:\n\n" + "\n".join(
        f"    {name} ({spec.unit or '-'}): {spec.help}" for name, spec in keys.items())
    return dataclasses.make_dataclass(f"{section.title()}Section", fields, frozen=True,
                                      namespace={"__doc__": doc, "__module__": __name__})


SECTIONS: dict[str, type] = {sec: _section_class(sec, keys) for sec, keys in SCHEMA.items()}


@dataclasses.dataclass(frozen=True)
class _ConfigBase:
    explicit: frozenset = frozenset()

    def to_dict(self) -> dict[str, dict[str, Any]]:
        """The config as nested plain data (lists, not tuples): what TOML holds."""
        return {sec: {k: _thawed(v) for k, v in dataclasses.asdict(getattr(self, sec)).items()}
                for sec in SCHEMA}

    def value(self, dotted: str) -> Any:
        """One value by its dotted key, e.g. cfg.value("camera.fps")."""
        section, name = _split_dotted(dotted)
        return getattr(getattr(self, section), name)

    def updated(self, values: dict[str, Any]) -> Config:
        """A new, validated config with the dotted keys of `values` changed, e.g.
        `cfg.updated({"cell.fill_height": 60, "sweep.mu_rel": [0.5, 0.8]})`."""
        raw = self.to_dict()
        if "model.cell_size" not in self.explicit:  # it follows cell.d_bulk unless set
            raw["model"]["cell_size"] = SCHEMA["model"]["cell_size"].default
        if "cell.r_split" not in self.explicit:  # it follows cell.r_outer unless set
            raw["cell"]["r_split"] = SCHEMA["cell"]["r_split"].default
        for dotted, value in values.items():
            section, name = _split_dotted(dotted)
            raw[section][name] = value
        return _build(validate(raw), self.explicit | set(values))


Config = dataclasses.make_dataclass(
    "Config", [(sec, SECTIONS[sec], dataclasses.field(default_factory=SECTIONS[sec]))
               for sec in SCHEMA],
    bases=(_ConfigBase,), frozen=True,
    namespace={"__module__": __name__, "__doc__": (
        "The resolved config: one frozen section per [table] (cfg.cell.fill_height, "
        "cfg.piv.lags, ...); `explicit` holds the dotted keys the user set (file, --set or "
        "updated()), so that a stage can let metadata found in an input file win over a "
        "mere default.")})


def _split_dotted(dotted: str) -> tuple[str, str]:
    if dotted.count(".") != 1:
        raise InputError(f"config key must be SECTION.KEY, got '{dotted}'")
    section, name = dotted.split(".")
    _lookup(section, name)
    return section, name


def _build(raw: dict, explicit) -> Config:
    sections = {sec: SECTIONS[sec](**{k: _frozen(v) for k, v in raw[sec].items()})
                for sec in SCHEMA}
    return Config(explicit=frozenset(explicit), **sections)


def load(path: str | Path | None = None, overrides: tuple[str, ...] = ()) -> Config:
    """Defaults, then the TOML file, then --set overrides ("SECTION.KEY=VALUE"); validated."""
    cfg = defaults()
    explicit: set[str] = set()
    if path is not None:
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8")
        except FileNotFoundError:
            raise InputError(f"config file not found: {path}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read config file {path}: {exc}") from None
        try:
            layer = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"config file {path} is not valid TOML: {exc}") from None
        _merge(cfg, layer, str(path))
        explicit |= {f"{sec}.{k}" for sec, t in layer.items() if isinstance(t, dict) for k in t}
    for item in overrides:
        section, name, value = parse_set(item)
        cfg[section][name] = value
        explicit.add(f"{section}.{name}")
    return _build(validate(cfg), explicit)


# beyond about 0.7 r_outer the shear zone closes below the surface (a dome) and the top
# turns with the inner part; a few times r_outer is far past any fill worth sweeping
MAX_FILL_PER_RADIUS = 4.0


def _check_split(c: dict, ell: float) -> None:
    """The split inside the container and outside the inner cylinder (or the axis), with the
    two lattice cells inside it that a band needs to start from."""
    if c["r_split"] == 0.0:
        c["r_split"] = c["r_outer"]
    rs, ri, ro = c["r_split"], c["r_inner"], c["r_outer"]
    if rs > ro:
        raise InputError(f"cell.r_split = {rs:g} mm is outside the container "
                         f"(cell.r_outer = {ro:g} mm)")
    if rs <= ri:
        raise InputError(f"cell.r_split = {rs:g} mm is not outside the inner cylinder "
                         f"(cell.r_inner = {ri:g} mm)")
    if round((rs - ri) / ell) < 2:
        inside = f"the inner cylinder at {ri:g} mm" if ri > 0 else "the axis"
        raise InputError(f"cell.r_split = {rs:g} mm is less than two lattice cells of "
                         f"{ell:g} mm from {inside}")


def _check_piv_geometry(p: dict, c: dict) -> None:
    """Rings that fit between the walls, at least a working pixel wide; masks that leave
    some of the circle in view."""
    gap = c["r_outer"] - c["r_inner"] - 2 * p["margin"]
    if gap <= 0:
        raise InputError(f"piv.margin = {p['margin']:g} mm on both walls covers the whole gap "
                         f"of {c['r_outer'] - c['r_inner']:g} mm")
    if p["ring_width"] > gap:
        raise InputError(f"piv.ring_width = {p['ring_width']:g} mm is wider than the "
                         f"{gap:g} mm between the walls (less 2 x piv.margin)")
    finest = c["d_bulk"] / (2 * p["samples_per_grain"])  # a working pixel is at least this
    if p["ring_width"] < finest:
        raise InputError(f"piv.ring_width = {p['ring_width']:g} mm is narrower than any "
                         f"working pixel can be (cell.d_bulk / (2 piv.samples_per_grain) = "
                         f"{finest:.3g} mm)")
    seen = [k / 4 for k in range(4 * 360)]  # quarter degrees still in view
    for lo, hi in p["mask_sectors"]:
        if abs(hi - lo) >= 360:
            raise InputError(f"piv.mask_sectors: [{lo:g}, {hi:g}] spans a full turn or more; a "
                             "sector runs counter-clockwise from its first angle to its "
                             "second and hides less than the whole circle")
        if (hi - lo) % 360 == 0:
            raise InputError(f"piv.mask_sectors: [{lo:g}, {hi:g}] is a sector of no width")
        seen = [d for d in seen if (d - lo) % 360 > (hi - lo) % 360]  # as the sampler has it
    if not seen:
        raise InputError(f"piv.mask_sectors {p['mask_sectors']} hide the whole circle: "
                         "nothing is left to measure")


def validate(cfg: dict) -> dict:
    """Every key coerced and range-checked, then the checks across keys; plain data in and out."""
    out = defaults()
    for section, keys in SCHEMA.items():
        for key, spec in keys.items():
            out[section][key] = _coerce(f"{section}.{key}", cfg[section][key], spec)
    c = out["cell"]
    if c["r_inner"] >= c["r_outer"]:
        raise InputError(f"cell.r_inner ({c['r_inner']:g} mm) must be smaller than "
                         f"cell.r_outer ({c['r_outer']:g} mm)")
    m = out["model"]
    if m["cell_size"] == 0.0:
        m["cell_size"] = c["d_bulk"]
    ell = m["cell_size"]
    if (c["r_outer"] - c["r_inner"]) / ell < 3:
        raise InputError(f"the gap r_outer - r_inner = {c['r_outer'] - c['r_inner']:g} mm "
                         f"holds fewer than 3 lattice cells of {ell:g} mm")
    _check_split(c, ell)
    deepest = MAX_FILL_PER_RADIUS * c["r_outer"]
    for key, heights in (("cell.fill_height", [c["fill_height"]]),
                         ("sweep.fill_height", out["sweep"]["fill_height"]),
                         ("phase.fill_height_range", out["phase"]["fill_height_range"]),
                         ("dynamics.fill_height", [out["dynamics"]["fill_height"]])):
        for h in heights:
            if round(h / ell) < 2:
                raise InputError(f"{key}: fill height {h:g} mm is less than two lattice "
                                 f"cells of {ell:g} mm")
            if h > deepest:
                raise InputError(f"{key}: fill height {h:g} mm is more than "
                                 f"{MAX_FILL_PER_RADIUS:g} x cell.r_outer = {deepest:g} mm; "
                                 "far below the depth where the zone closes under the "
                                 "surface, the lattice grows with nothing new to see")
    _check_piv_geometry(out["piv"], c)
    if m["slips"] < m["batches"]:
        raise InputError(f"model.slips ({m['slips']}) must be at least model.batches "
                         f"({m['batches']})")
    if len(out["synth"]["center_offset_px"]) != 2:
        raise InputError("synth.center_offset_px must be [dx, dy]")
    if len(out["synth"]["eq3"]) != 7:
        raise InputError("synth.eq3 must list 7 numbers: a_i, b_i, a_o, b_o, a_w, R_w, xi")
    scheduler = out["run"]["scheduler"]
    if scheduler not in ("", "local") and not SCHEDULER_ADDRESS.match(scheduler):
        raise InputError(f'run.scheduler must be "" (this machine\'s threads), "local" (a '
                         f'Dask LocalCluster) or a scheduler address such as '
                         f'"tcp://host:8786", got {scheduler!r}')
    lags = out["piv"]["lags"]
    if not lags or any(lag != int(lag) for lag in lags) or sorted(set(lags)) != lags:
        raise InputError(f"piv.lags must be increasing whole numbers of frames, got {lags}")
    out["piv"]["lags"] = [int(lag) for lag in lags]
    for section, name in (("fit", "mu_rel_range"), ("phase", "mu_rel_range"),
                          ("phase", "fill_height_range")):
        pair = out[section][name]
        if len(pair) != 2 or not pair[0] < pair[1]:
            raise InputError(f"{section}.{name} must be [low, high] with low < high, "
                             f"got {pair}")
    if not out["dynamics"]["omega"]:
        raise InputError("dynamics.omega must list at least one drive (rad/s)")
    for name in ("mu_rel", "fill_height"):
        values = out["sweep"][name]
        if len(set(values)) != len(values):
            raise InputError(f"sweep.{name} lists a value twice: {values}")
    return out


def to_toml(cfg: Config | dict) -> str:
    """The resolved config (or tables of plain values) as TOML text, as every output's
    provenance stores it."""
    lines = [f"schema_version = {CONFIG_SCHEMA_VERSION}"]
    tables = cfg.to_dict() if isinstance(cfg, _ConfigBase) else cfg
    for section, table in tables.items():
        lines.append(f"\n[{section}]")
        for key, value in table.items():
            lines.append(f"{key} = {_toml_value(value)}")
    return "\n".join(lines) + "\n"


def _toml_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int | float):
        return repr(value)
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} as TOML")
