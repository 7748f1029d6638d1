"""Whole stage results computed once: a content-addressed cache of a stage's files.

With run.stage_cache = true (make all sets it), a stage's result set (synth's frames.h5,
piv's piv.h5 with its table and figures, simulate's, fit's, phase-diagram's, dynamics')
is kept, after it is computed, in the folder run.cache names, and a later run with the same
key restores those files instead of computing them, without importing the stage's code.
The key is the canonical JSON text of everything the files depend on:

- the stage and the resolved config without [run] (threads, scheduler, cache and memory
  limit never change a result);
- every input as given (piv.h5 and fit.h5 record the text) and the SHA-256 of the file it
  names (FILE, FILE@H=60, FILE.h5:/dataset), and the same of every file a config key
  names (CONFIG_FILES: synth.profile, piv.mask);
- the SHA-256 of granflow's own source, every .py file of the package (any change of the
  code is a new key: there is no version to bump by hand, so none to forget), and the
  versions of Python and of granflow's dependencies.

An input's hash is of its bytes, provenance and all: a restored file is the computed one
byte for byte, so a chain whose first stage is restored finds the next one's key again,
and a chain whose upstream was computed anew (a new date in its provenance) computes the
rest again rather than trusting a near match. A restored result is the computed one byte
for byte, its provenance (date, command line, threads) that of the run that computed it.

An entry is FOLDER/stage/<2 hex>/<64 hex>/: the files and manifest.json (the key text,
every file's size and SHA-256). It is written into a temporary folder beside it, fsynced
and renamed into place, so concurrent writers leave one whole entry; on reading, the key
and every file's hash are checked while the files are copied out, and a damaged, truncated
or foreign entry is removed and the stage computed again, never trusted. A stage that
cannot be keyed (frames given from Python, a folder of images, a glob) or whose result
holds a folder (synth.png) runs as without the cache; one that fails stores nothing.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import logging
import os
import platform
import re
import shutil
import tempfile
from collections.abc import Callable, Sequence
from importlib import metadata
from pathlib import Path

from granflow.cachedir import folder_of, warn_once
from granflow.store import fsync, result_set

log = logging.getLogger(__name__)

# the layout of an entry; part of the key, so that a new layout never reads an old one
ENTRY_FORMAT = 1
# the stages whose results are kept (report gathers a folder: it always runs)
STAGES = ("synth", "piv", "simulate", "fit", "phase", "dynamics")
# the config keys whose value may name a file the stage reads (a test checks that every
# string key of the schema is here or in config_files' exceptions)
CONFIG_FILES = ("synth.profile", "piv.mask")
MANIFEST = "manifest.json"
PACKAGE = Path(__file__).resolve().parent
_ENTRY = re.compile(r"^[0-9a-f]{64}$")
_TEMPORARY = re.compile(r"^\.[0-9a-f]{64}\..+\.tmp$")
_CHUNK = 1 << 20


class _Damaged(Exception):
    """An entry whose files do not match its manifest."""


@functools.cache
def code_digest() -> str:
    """SHA-256 over granflow's source files (their paths in the package and bytes)."""
    h = hashlib.sha256()
    for path in sorted(PACKAGE.rglob("*.py")):
        h.update(path.relative_to(PACKAGE).as_posix().encode() + b"\0")
        h.update(path.read_bytes() + b"\0")
    return h.hexdigest()


@functools.cache
def dependency_versions() -> dict[str, str]:
    """Python's version and those of granflow's installed dependencies (not the extras)."""
    versions = {"python": platform.python_version()}
    for requirement in metadata.requires("granflow") or ():
        if "extra ==" in requirement:
            continue
        name = re.split(r"[\s<>=!~;\[]", requirement, maxsplit=1)[0]
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = "absent"
    return versions


def file_digest(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def _input_file(text: str) -> Path | None:
    """The file an input names: FILE itself, or the FILE of FILE@settings or FILE:/dataset."""
    for candidate in (text, text.partition("@")[0], text.rpartition(":")[0]):
        if candidate and Path(candidate).is_file():
            return Path(candidate)
    return None


def stage_key(stage: str, cfg, inputs: Sequence) -> str | None:
    """The key of a stage's result, or None when an input is not a file that can be hashed
    (frames held in Python, a folder or glob of images)."""
    named = []
    for item in inputs:
        path = _input_file(item) if isinstance(item, str | os.PathLike) else None
        if path is None:
            return None
        named.append([os.fspath(item), file_digest(path)])
    settings = {section: table for section, table in cfg.to_dict().items() if section != "run"}
    files = {}
    for dotted in CONFIG_FILES:
        value = cfg.value(dotted)
        if value and Path(value).is_file():
            files[dotted] = file_digest(Path(value))
    return json.dumps({"entry_format": ENTRY_FORMAT, "stage": stage, "config": settings,
                       "inputs": named, "config_files": files, "code": code_digest(),
                       "versions": dependency_versions()},
                      sort_keys=True, separators=(",", ":"))


class StageCache:
    """Stage results kept in `folder`/stage (None: off)."""

    def __init__(self, folder: Path | None):
        self.folder = folder
        self.root = None if folder is None else folder / "stage"

    @classmethod
    def of(cls, setting: str) -> StageCache:
        return cls(folder_of(setting))

    def path(self, key: str) -> Path:
        digest = hashlib.sha256(key.encode()).hexdigest()
        return self.root / digest[:2] / digest

    def run(self, stage: str, cfg, inputs: Sequence, out_dir: Path,
            compute: Callable[[], Path]) -> Path:
        """The stage's result in out_dir: restored from the cache when it holds its key,
        else compute() and kept."""
        key = stage_key(stage, cfg, inputs) if self.root is not None else None
        if key is None:
            return compute()
        restored = self.restore(key, out_dir)
        if restored is not None:
            log.info("%s: the result is read back from the stage cache (%s), not computed",
                     stage, self.path(key))
            return restored
        result = compute()
        from granflow.stages import stage_files

        members = stage_files(stage)
        present = [n for n in members if (out_dir / n).exists()]
        if not any((out_dir / n).is_dir() for n in present):  # a folder of frames: not kept
            self.keep(key, out_dir, present, members)
        return result

    def restore(self, key: str, out_dir: Path) -> Path | None:
        """Put the files of key's entry into out_dir as one result set (the members of the
        set it does not hold removed); the first member's path, or None when the cache does
        not hold the key soundly (a damaged entry is removed)."""
        if self.root is None:
            return None
        entry = self.path(key)
        try:
            manifest = json.loads((entry / MANIFEST).read_text())
            if manifest.get("key") != key:
                raise _Damaged("it holds another result's key")
            with result_set(out_dir, tuple(manifest["members"])) as rs:
                for name, (size, digest) in manifest["files"].items():
                    if _copy_checked(entry / name, rs.path(name)) != (size, digest):
                        raise _Damaged(f"{name} does not match its manifest")
        except FileNotFoundError:
            if entry.is_dir():  # a manifest or file gone: damaged
                self._drop(entry, "a file is missing")
            return None
        except (_Damaged, ValueError, KeyError, TypeError) as exc:
            self._drop(entry, str(exc))
            return None
        return out_dir / manifest["members"][0]

    def _drop(self, entry: Path, why: str) -> None:
        log.debug("stage cache: entry %s is not sound (%s); computing it again", entry.name,
                  why)
        shutil.rmtree(entry, ignore_errors=True)

    def keep(self, key: str, source: Path, files: Sequence[str],
             members: Sequence[str]) -> None:
        """Keep `files` of folder `source` (regular files) as key's entry; `members` are
        all the files of the result set, the result first. A cache that cannot be written
        warns once and keeps nothing."""
        if self.root is None:
            return
        entry = self.path(key)
        try:
            entry.parent.mkdir(parents=True, exist_ok=True)
            tmp = Path(tempfile.mkdtemp(prefix=f".{entry.name}.", suffix=".tmp",
                                        dir=entry.parent))
            try:
                copied = {n: _copy_checked(source / n, tmp / n) for n in files}
                (tmp / MANIFEST).write_text(json.dumps(
                    {"key": key, "members": list(members), "files": copied}))
                fsync(tmp / MANIFEST)
                os.chmod(tmp, 0o755)  # mkdtemp's 0700 would hide it from a shared cache's users
                fsync(tmp, directory=True)
                with contextlib.suppress(OSError):  # another writer put it there first
                    os.rename(tmp, entry)
            finally:
                shutil.rmtree(tmp, ignore_errors=True)
            fsync(entry.parent, directory=True)
        except OSError as exc:
            warn_once(log, str(self.folder), f"cache: cannot write into {self.folder} "
                      f"({exc.strerror or exc}); stage results are not kept (run.cache)")

    def entries(self) -> list[Path]:
        """The entry folders (none when the cache is off or empty)."""
        if self.root is None or not self.root.is_dir():
            return []
        return sorted(p for sub in self.root.iterdir() if sub.is_dir()
                      for p in sub.iterdir() if _ENTRY.match(p.name) and p.is_dir())

    def size(self, entry: Path) -> int:
        return sum(p.stat().st_size for p in entry.iterdir() if p.is_file())

    def key_of(self, entry: Path) -> str:
        try:
            return json.loads((entry / MANIFEST).read_text())["key"]
        except (OSError, ValueError, KeyError, TypeError):
            return "unreadable"

    def clear(self) -> tuple[int, int]:
        """Remove every entry (and temporary): (entries, bytes)."""
        if self.root is None or not self.root.is_dir():
            return 0, 0
        removed, size = 0, 0
        for sub in self.root.iterdir():
            if not sub.is_dir():
                continue
            for p in sub.iterdir():
                if p.is_dir() and (_ENTRY.match(p.name) or _TEMPORARY.match(p.name)):
                    removed += _ENTRY.match(p.name) is not None
                    size += self.size(p)
                    shutil.rmtree(p, ignore_errors=True)
            with contextlib.suppress(OSError):
                sub.rmdir()
        with contextlib.suppress(OSError):
            self.root.rmdir()
        return removed, size


def _copy_checked(source: Path, target: Path) -> tuple[int, str]:
    """Copy a file, fsynced, returning its size and SHA-256 as read."""
    h, size = hashlib.sha256(), 0
    with open(source, "rb") as src, open(target, "wb") as dst:
        while chunk := src.read(_CHUNK):
            h.update(chunk)
            dst.write(chunk)
            size += len(chunk)
        dst.flush()
        os.fsync(dst.fileno())
    return size, h.hexdigest()
