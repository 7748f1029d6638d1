"""Band-model results computed once: a persistent, content-addressed cache.

Every band-model point a stage runs goes through ResultCache.run, which looks the point up
by its key before running it and keeps what it ran. The key is the canonical JSON text of
everything the result depends on: the model function, every field of the Lattice, every
argument of the function that changes its result (all but on_progress and chunk), the seed,
MODEL_VERSION and the entry format; the file is named by its SHA-256. An entry holds that
text and a checksum of its arrays beside them, both checked on reading: a corrupt, truncated
or foreign entry is computed again, never trusted.

Entries are written to a temporary file in their own folder, fsynced and renamed into place
(os.replace), so concurrent runs and Dask workers on one file system can share a cache: two
writers of one entry leave one of their (identical) files whole. The cache never makes a
run fail: a folder that cannot be written (read-only, full) gives one warning per process,
and the points are computed as without a cache.

Where it lives (run.cache): "" the user's cache folder, $XDG_CACHE_HOME/granflow (by
default ~/.cache/granflow); a folder path; "off" for none. The entries are
<folder>/band/<2 hex>/<64 hex>.npz; `granflow cache --clear` removes those and nothing else.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import inspect
import json
import logging
import os
import re
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from granflow.band import MODEL_VERSION
from granflow.band.lattice import Lattice
from granflow.band.model import PointResult, simulate_point, simulate_to_precision
from granflow.cachedir import OFF, folder_of, warn_once
from granflow.store import fsync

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
_ENTRY = re.compile(r"^[0-9a-f]{64}\.npz$")
_TEMPORARY = re.compile(r"^\.[0-9a-f]{64}\..+\.tmp$")

def _plain(value):
    """A JSON-exact form of an argument: numpy scalars as Python numbers, floats kept to
    the last bit (json writes the shortest repr, which reads back to the same float)."""
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        raise ValueError(f"cannot key a non-finite argument {value!r}")
    return value


def _checksum(key: str, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256(key.encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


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

    def path(self, key: str) -> Path:
        digest = hashlib.sha256(key.encode()).hexdigest()
        return self.folder / "band" / digest[:2] / f"{digest}.npz"

    def holds(self, compute: Callable[..., PointResult], lattice: Lattice, *, seed: int,
              **settings) -> bool:
        """Whether an entry for the point exists (not whether it is sound)."""
        if self.folder is None:
            return False
        return self.path(point_key(compute, lattice, seed=seed, **settings)).is_file()

    def _read(self, path: Path, key: str, lattice: Lattice) -> PointResult | None:
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {name: z[name] for name in z.files}
        except FileNotFoundError:
            return None
        except Exception as exc:  # noqa: BLE001 - a damaged entry is computed again
            log.debug("cache: entry %s is unreadable (%s); computing it again", path.name,
                      str(exc) or type(exc).__name__)
            return None
        try:
            return _result(data, key, lattice)
        except (KeyError, ValueError) as exc:
            log.debug("cache: entry %s is not sound (%s); computing it again", path.name, exc)
            return None

    def _write(self, path: Path, key: str, result: PointResult) -> None:
        arrays = {name: np.asarray(getattr(result, name)) for name in STORED
                  if getattr(result, name) is not None}
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
            try:
                with os.fdopen(fd, "wb") as fh:
                    np.savez(fh, key=np.array(key), checksum=np.array(_checksum(key, arrays)),
                             **arrays)
                    fh.flush()
                    os.fsync(fh.fileno())
                os.chmod(tmp, 0o644)  # mkstemp's 0600 would hide it from a shared cache's users
                os.replace(tmp, path)
            finally:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
            fsync(path.parent, directory=True)
        except OSError as exc:
            warn_once(log, str(self.folder), f"cache: cannot write into {self.folder} "
                       f"({exc.strerror or exc}); band-model results are computed without "
                       "keeping them (run.cache)")

    def entries(self) -> list[Path]:
        """The entry files in the cache (none when it is off or absent)."""
        if self.folder is None or not (self.folder / "band").is_dir():
            return []
        return sorted(p for sub in (self.folder / "band").iterdir() if sub.is_dir()
                      for p in sub.iterdir() if _ENTRY.match(p.name) and p.is_file())

    def key_of(self, path: Path) -> str:
        """The key text an entry file holds ("unreadable" if it cannot be read)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                return str(z["key"])
        except Exception:  # noqa: BLE001 - a listing shows a damaged entry, never fails
            return "unreadable"

    def temporaries(self) -> list[Path]:
        """Entries being written, or left by a writer that was killed."""
        if self.folder is None or not (self.folder / "band").is_dir():
            return []
        return sorted(p for sub in (self.folder / "band").iterdir() if sub.is_dir()
                      for p in sub.iterdir() if _TEMPORARY.match(p.name))

    def clear(self) -> tuple[int, int]:
        """Remove every entry (and temporary) of the cache, nothing else: (entries, bytes)."""
        removed, size = 0, 0
        for path in self.entries() + self.temporaries():
            with contextlib.suppress(FileNotFoundError):
                bytes_ = path.stat().st_size
                path.unlink()
                removed += _ENTRY.match(path.name) is not None
                size += bytes_
        if self.folder is not None and (self.folder / "band").is_dir():
            for sub in (self.folder / "band").iterdir():
                with contextlib.suppress(OSError):
                    sub.rmdir()  # only the empty ones go
            with contextlib.suppress(OSError):
                (self.folder / "band").rmdir()
        return removed, size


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


def _result(data: dict[str, np.ndarray], key: str, lattice: Lattice) -> PointResult:
    """The PointResult an entry holds, once its key and checksum are checked."""
    stored_key, checksum = str(data.pop("key")), str(data.pop("checksum"))
    if stored_key != key:
        raise ValueError("it holds another point's key")
    if checksum != _checksum(key, data):
        raise ValueError("its checksum does not match its arrays")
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
