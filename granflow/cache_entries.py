"""Arrays computed once: the content-addressed .npz entries of the result cache's folder,
written, checked, listed and removed in one place for every kind that keeps them (the
band-model points, granflow.band.cache; synth's truth weights, granflow.synthetic.weights).

An entry is FOLDER/KIND/<2 hex>/<64 hex>.npz, named by the SHA-256 of its key: the canonical
text of everything its arrays depend on. It holds that text and a checksum of its arrays
beside them, both checked on reading: a corrupt, truncated or foreign entry reads as absent
(the caller computes it again), never trusted. Entries are written to a temporary file in
their own folder, fsynced and renamed into place (os.replace), so concurrent runs and Dask
workers on one file system share a cache: two writers of one entry leave one of their
(identical) files whole. A folder that cannot be written (read-only, full) gives one
warning per process and folder; nothing fails.
"""

from __future__ import annotations

import contextlib
import hashlib
import logging
import os
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from granflow.cachedir import warn_once
from granflow.store import fsync

_ENTRY = re.compile(r"^[0-9a-f]{64}\.npz$")
_TEMPORARY = re.compile(r"^\.[0-9a-f]{64}\..+\.tmp$")
_RESERVED = ("key", "checksum")


def checksum(key: str, arrays: dict[str, np.ndarray]) -> str:
    """SHA-256 of `key` and the arrays (each one's name, dtype, shape and bytes)."""
    h = hashlib.sha256(key.encode())
    for name in sorted(arrays):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{a.dtype.str}:{a.shape}".encode())
        h.update(a.tobytes())
    return h.hexdigest()


@dataclass(frozen=True)
class Entries:
    """The entries of one kind in cache folder `folder`, logged on the owner's `log`;
    `what` names them in the warning of a folder that cannot be written."""

    folder: Path
    kind: str
    log: logging.Logger
    what: str

    def path(self, key: str) -> Path:
        digest = hashlib.sha256(key.encode()).hexdigest()
        return self.folder / self.kind / digest[:2] / f"{digest}.npz"

    def read(self, path: Path, key: str) -> dict[str, np.ndarray] | None:
        """The arrays of the entry at `path` if it holds `key` and its checksum matches,
        else None (and a debug message saying why)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {name: z[name] for name in z.files}
        except FileNotFoundError:
            return None
        except Exception as exc:  # noqa: BLE001 - a damaged entry is computed again
            self.log.debug("cache: entry %s is unreadable (%s); computing it again", path.name,
                           str(exc) or type(exc).__name__)
            return None
        try:
            stored_key, stored_sum = str(data.pop("key")), str(data.pop("checksum"))
        except KeyError as exc:
            self.log.debug("cache: entry %s is not sound (no %s); computing it again",
                           path.name, exc)
            return None
        if stored_key != key:
            self.log.debug("cache: entry %s is not sound (it holds another key); computing "
                           "it again", path.name)
            return None
        if stored_sum != checksum(key, data):
            self.log.debug("cache: entry %s is not sound (its checksum does not match its "
                           "arrays); computing it again", path.name)
            return None
        return data

    def write(self, path: Path, key: str, arrays: dict[str, np.ndarray]) -> None:
        """Keep `arrays` under `key` at `path` (atomically); warn once if it cannot be."""
        if any(name in arrays for name in _RESERVED):
            raise ValueError(f"an entry's arrays cannot be named {_RESERVED}")
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".tmp", dir=path.parent)
            try:
                with os.fdopen(fd, "wb") as fh:
                    np.savez(fh, key=np.array(key), checksum=np.array(checksum(key, arrays)),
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
            warn_once(self.log, str(self.folder), f"cache: cannot write into {self.folder} "
                      f"({exc.strerror or exc}); {self.what} are computed without keeping "
                      "them (run.cache)")

    def _files(self, pattern: re.Pattern) -> list[Path]:
        root = self.folder / self.kind
        if not root.is_dir():
            return []
        return sorted(p for sub in root.iterdir() if sub.is_dir()
                      for p in sub.iterdir() if pattern.match(p.name) and p.is_file())

    def entries(self) -> list[Path]:
        """The entry files (none when the folder is absent)."""
        return self._files(_ENTRY)

    def temporaries(self) -> list[Path]:
        """Entries being written, or left by a writer that was killed."""
        return self._files(_TEMPORARY)

    def key_of(self, path: Path) -> str:
        """The key text an entry file holds ("unreadable" if it cannot be read)."""
        try:
            with np.load(path, allow_pickle=False) as z:
                return str(z["key"])
        except Exception:  # noqa: BLE001 - a listing shows a damaged entry, never fails
            return "unreadable"

    def clear(self) -> tuple[int, int]:
        """Remove every entry (and temporary) of this kind, nothing else: (entries, bytes)."""
        removed, size = 0, 0
        for path in self.entries() + self.temporaries():
            with contextlib.suppress(FileNotFoundError):
                bytes_ = path.stat().st_size
                path.unlink()
                removed += _ENTRY.match(path.name) is not None
                size += bytes_
        root = self.folder / self.kind
        if root.is_dir():
            for sub in root.iterdir():
                with contextlib.suppress(OSError):
                    sub.rmdir()  # only the empty ones go
            with contextlib.suppress(OSError):
                root.rmdir()
        return removed, size
