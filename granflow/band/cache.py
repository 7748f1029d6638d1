"""Band-model results computed once: a persistent, content-addressed cache.

Every band-model point a stage runs goes through ResultCache.run, which looks the point up
by its key before running it and keeps what it ran. The key is the canonical JSON text of
everything the result depends on: the model function, every field of the Lattice, every
argument of the function that changes its result (all but on_progress and chunk), the seed,
MODEL_VERSION and the entry format; the file is named by its SHA-256. The entries are those
of granflow.cache_entries: the key text and a checksum beside the arrays, both checked on
reading (a corrupt, truncated or foreign entry is computed again, never trusted), written
atomically, so that concurrent runs and Dask workers on one file system can share a cache.
The cache never makes a run fail: a folder that cannot be written (read-only, full) gives
one warning per process, and the points are computed as without a cache.

Where it lives (run.cache): "" the user's cache folder, $XDG_CACHE_HOME/granflow (by
default ~/.cache/granflow); a folder path; "off" for none. The entries are
<folder>/band/<2 hex>/<64 hex>.npz; `granflow cache --clear` removes those and nothing else.
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import json
import logging
from collections.abc import Callable
from pathlib import Path

import numpy as np

from granflow.band import MODEL_VERSION
from granflow.band.lattice import Lattice
from granflow.band.model import PointResult, simulate_point, simulate_to_precision
from granflow.cache_entries import Entries
from granflow.cachedir import OFF, folder_of

log = logging.getLogger(__name__)

# the layout of an entry file; part of the key, so that a new layout never reads an old one
ENTRY_FORMAT = 1
# the model functions whose results are cached, by the name their keys carry
COMPUTE = {fn.__name__: fn for fn in (simulate_point, simulate_to_precision)}
# arguments that never change a result (model.py says so): left out of the key
UNKEYED = ("lattice", "on_progress", "chunk")
# what an entry holds of a PointResult (the lattice is in the key, the flag is the reader's)
STORED = tuple(f.name for f in dataclasses.fields(PointResult)
               if f.name not in ("lattice", "from_cache"))
_DEFAULTS = {f.name: None if f.default is dataclasses.MISSING else f.default
             for f in dataclasses.fields(PointResult)}


def _plain(value):
    """A JSON-exact form of an argument: numpy scalars as Python numbers, floats kept to
    the last bit (json writes the shortest repr, which reads back to the same float)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        raise ValueError(f"cannot key a non-finite argument {value!r}")
    return value


@dataclasses.dataclass(frozen=True)
class ResultCache:
    """Band-model results kept in `folder` (None: the cache is off). Small and picklable:
    it travels with the tasks to Dask workers, which read and write the same folder."""

    folder: Path | None

    @classmethod
    def of(cls, setting: str) -> ResultCache:
        """The cache run.cache names: "" the user's cache folder, "off", or a folder."""
        return cls(folder_of(setting))

    @classmethod
    def from_config(cls, run_cfg) -> ResultCache:
        """The cache of a Config's [run] section."""
        return cls.of(run_cfg.cache)

    def describe(self) -> str:
        return OFF if self.folder is None else str(self.folder)

    def summary(self, cached: int, total: int) -> str:
        """What a stage logs of its points: how many came from the cache, and where."""
        if self.folder is None:
            return "result cache off"
        return f"{cached} of {total} from the result cache in {self.folder}"

    # the one place band-model points are run through
    def run(self, compute: Callable[..., PointResult], lattice: Lattice, *, seed: int,
            on_progress: Callable[[int], None] | None = None, **settings) -> PointResult:
        """compute(lattice, seed=seed, on_progress=on_progress, **settings), read from the
        cache when it holds the point, else run and kept. A result read back is marked
        from_cache and is bit for bit the one computed; on_progress is told its slips."""
        if self.folder is None:
            return compute(lattice, seed=seed, on_progress=on_progress, **settings)
        key = point_key(compute, lattice, seed=seed, **settings)
        path = self.path(key)
        found = self._read(path, key, lattice)
        if found is not None:
            if on_progress is not None:
                on_progress(found.slips)
            return found
        result = compute(lattice, seed=seed, on_progress=on_progress, **settings)
        self._write(path, key, result)
        return result

    def seeded(self, compute: Callable[..., PointResult], **settings) -> Callable:
        """The task form an executor maps over (lattice, seed) pairs (picklable)."""
        return functools.partial(_seeded, cache=self, compute=compute, **settings)

    @property
    def _entries(self) -> Entries:
        return Entries(self.folder, "band", log, "band-model results")

    def path(self, key: str) -> Path:
        return self._entries.path(key)

    def holds(self, compute: Callable[..., PointResult], lattice: Lattice, *, seed: int,
              **settings) -> bool:
        """Whether an entry for the point exists (not whether it is sound)."""
        if self.folder is None:
            return False
        return self.path(point_key(compute, lattice, seed=seed, **settings)).is_file()

    def _read(self, path: Path, key: str, lattice: Lattice) -> PointResult | None:
        data = self._entries.read(path, key)
        if data is None:
            return None
        try:
            return _result(data, lattice)
        except (KeyError, ValueError) as exc:
            log.debug("cache: entry %s is not sound (%s); computing it again", path.name, exc)
            return None

    def _write(self, path: Path, key: str, result: PointResult) -> None:
        self._entries.write(path, key, {name: np.asarray(getattr(result, name))
                                        for name in STORED if getattr(result, name) is not None})

    def entries(self) -> list[Path]:
        """The entry files in the cache (none when it is off or absent)."""
        return [] if self.folder is None else self._entries.entries()

    def key_of(self, path: Path) -> str:
        """The key text an entry file holds ("unreadable" if it cannot be read)."""
        return self._entries.key_of(path)

    def temporaries(self) -> list[Path]:
        """Entries being written, or left by a writer that was killed."""
        return [] if self.folder is None else self._entries.temporaries()

    def clear(self) -> tuple[int, int]:
        """Remove every entry (and temporary) of the cache, nothing else: (entries, bytes)."""
        return (0, 0) if self.folder is None else self._entries.clear()


@functools.cache
def _signature(compute: Callable) -> inspect.Signature:
    """compute's signature, taken once (a phase-diagram estimate keys tens of thousands of
    points: inspect.signature was a quarter of its time)."""
    return inspect.signature(compute)


def point_key(compute: Callable[..., PointResult], lattice: Lattice, *, seed: int,
              **settings) -> str:
    """The canonical text of what compute(lattice, seed=seed, **settings) depends on: every
    argument the function takes (its defaults filled in) but UNKEYED ones, every field of
    the lattice (r_split only where it is not r_outer, so that the paper's cell keeps the
    keys it had before the field), MODEL_VERSION and ENTRY_FORMAT; sorted keys, no spaces."""
    name = compute.__name__
    if COMPUTE.get(name) is not compute:
        raise ValueError(f"{name} is not a band-model function the cache knows")
    bound = _signature(compute).bind(lattice, seed=seed, **settings)
    bound.apply_defaults()
    arguments = {k: _plain(v) for k, v in bound.arguments.items() if k not in UNKEYED}
    fields = {f.name: _plain(getattr(lattice, f.name)) for f in dataclasses.fields(lattice)}
    # a float field given as an int (57 for 57.0) is the same lattice: one key for both
    fields = {k: float(v) if isinstance(v, int) and k != "neighbours" else v
              for k, v in fields.items()}
    if fields["r_split"] in (None, fields["r_outer"]):  # the paper's cell: its keys predate
        del fields["r_split"]  # the field
    return json.dumps({"model_version": MODEL_VERSION, "entry_format": ENTRY_FORMAT,
                       "compute": name, "lattice": fields, "arguments": arguments},
                      sort_keys=True, separators=(",", ":"))


def _result(data: dict[str, np.ndarray], lattice: Lattice) -> PointResult:
    """The PointResult an entry's arrays (their key and checksum checked) hold."""
    n_r = lattice.n_r
    for name in ("omega_norm", "omega_norm_err", "end_distribution"):
        if data[name].shape != (n_r,):
            raise ValueError(f"'{name}' has shape {data[name].shape}, not ({n_r},)")
    values = {}
    for name in STORED:
        if name not in data:  # an optional field: an entry of a point without it
            values[name] = _DEFAULTS[name]
        elif data[name].ndim == 0:
            values[name] = data[name].item()
        else:
            values[name] = data[name]
    if values["slips"] is None or values["omega_norm"] is None:
        raise ValueError("it lacks the slips or the profile")
    return PointResult(lattice=lattice, from_cache=True, **values)


def _seeded(run: tuple[Lattice, int], on_progress: Callable[[int], None] | None = None, *,
            cache: ResultCache, compute: Callable[..., PointResult], **settings
            ) -> PointResult:
    lattice, seed = run
    return cache.run(compute, lattice, seed=seed, on_progress=on_progress, **settings)
