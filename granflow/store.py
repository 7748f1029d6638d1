"""Output files written as one: atomic HDF5 and PNG writing, result sets, folder locks.

A result appears under its final name only once it is complete: it is written to a hidden
temporary file beside it and renamed (os.replace is atomic on one file system), so Ctrl-C or
a crash leaves either the previous result or none, never a half-written one.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import logging
import os
import platform
import re
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path

import h5py

from granflow.errors import InputError
from granflow.io.hdf5 import Provenance, write_provenance

log = logging.getLogger(__name__)


# temporaries are named .STEM.HOST-PID.tmpSUFFIX: a later run can tell a dead run's from a
# live one's (same host, no such process) and remove them
_HOST = platform.node().replace(".", "_") or "host"
_TEMP = re.compile(r"^\.(?P<stem>.+)\.(?P<host>[^.]+)-(?P<pid>\d+)\.tmp(?P<suffix>.*)$")


def _process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def remove_dead_temporaries(directory: Path) -> list[Path]:
    """Remove the temporaries that runs on this host which are no longer alive left in
    `directory` (killed with SIGKILL, or a crashed machine); returns what was removed."""
    removed = []
    directory = Path(directory)
    if not directory.is_dir():
        return removed
    for path in sorted(directory.glob(".commit.*.tmp.json")):  # undo a killed commit first
        m = _TEMP.match(path.name)
        if m is not None and m["host"] == _HOST and not _process_alive(int(m["pid"])):
            _Journal.recover(path, m["host"], int(m["pid"]))
    for path in directory.iterdir():
        m = _TEMP.match(path.name)
        if m is None or m["host"] != _HOST or _process_alive(int(m["pid"])):
            continue
        with contextlib.suppress(FileNotFoundError):
            if path.is_dir():
                shutil.rmtree(path)
            else:
                path.unlink()
            removed.append(path)
    if removed:
        log.info("removed %d temporaries of earlier runs that were killed in %s",
                 len(removed), directory)
    return removed


def abandoned_temporary(path: str) -> bool:
    """Whether `path` is a temporary of this process that is gone (removed after a failed
    write)."""
    m = _TEMP.match(os.path.basename(path))
    return (m is not None and m["host"] == _HOST and int(m["pid"]) == os.getpid()
            and not os.path.exists(path))


def temporary_name(final: Path) -> Path:
    """The hidden temporary beside `final` that this process writes it to."""
    return final.with_name(f".{final.stem}.{_HOST}-{os.getpid()}.tmp{final.suffix}")


def fsync(path: Path, directory: bool = False) -> None:
    """Flush a file, or a folder's entries (directory=True), to the disk."""
    fd = os.open(path, os.O_RDONLY | (os.O_DIRECTORY if directory else 0))
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_path(final: Path, clean: bool = True) -> Iterator[Path]:
    """Yield a temporary path beside `final`; rename it to `final` only on success.

    The data reach the disk (fsync) before the rename and the rename before the return, so
    that a power cut leaves the old file or the new one, never an empty one under the name.
    With `clean`, dead runs' temporaries in the folder go first (a writer of many files in
    one folder cleans it once instead).
    """
    final = Path(final)
    final.parent.mkdir(parents=True, exist_ok=True)
    if clean:
        remove_dead_temporaries(final.parent)
    # the temporary keeps the real suffix: writers such as OpenCV's pick the format by it
    tmp = temporary_name(final)
    try:
        yield tmp
        if final.exists():
            log.warning("replacing the earlier %s", final)
        if tmp.is_file():
            fsync(tmp)
        os.replace(tmp, final)
        fsync(final.parent, directory=True)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()


def check_output_dir(out_dir: Path) -> None:
    """Refuse, before any work, an output folder that cannot be made or written into (a
    path through a file, a read-only place); creates nothing."""
    out_dir = Path(out_dir)
    probe = out_dir
    while not probe.exists():
        if probe.parent == probe:
            break
        probe = probe.parent
    if not probe.is_dir():
        what = "is a file" if probe == out_dir else f"lies under the file {probe}"
        raise InputError(f"cannot write results into {out_dir}: it {what}")
    try:
        fd, name = tempfile.mkstemp(prefix=".granflow-probe-", dir=probe)
    except OSError as exc:
        raise InputError(f"cannot write results into {out_dir}: {probe} is not writable "
                         f"({exc.strerror})") from None
    os.close(fd)
    os.unlink(name)


@contextlib.contextmanager
def locked(directory: Path) -> Iterator[None]:
    """Hold `directory`'s lock (flock on its .lock file) for the block: a second run on the
    same folder is refused at once, naming the run that holds it. The lock dies with its
    process, so a killed run never leaves a stale one."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    path = directory / ".lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 200, 0).decode(errors="replace").strip() or "another run"
            raise InputError(f"{directory} is in use by another granflow run ({holder}); wait "
                             "for it to finish or use another --out") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} on {platform.node()}".encode(), 0)
        yield
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def folder_locked(directory: Path) -> Iterator[None]:
    """Hold the lock of output folder `directory` (flock on the folder itself, so that no
    file is added beside the results) for the block: a second run into the same folder is
    refused at once. Like `locked`, it dies with its process."""
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    fd = os.open(directory, os.O_RDONLY | os.O_DIRECTORY)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise InputError(f"{directory} is in use by another granflow run; wait for it to "
                             "finish or use another --out") from None
        yield
    finally:
        os.close(fd)  # releases the lock


class ResultSet:
    """The files of one result (HDF5, CSV, figures; a folder of frames too), each written to
    a temporary beside its final name and all put in place as one: an interrupted or failed
    run leaves the earlier set whole (or none), never new data beside an old figure. Members
    of the set this run does not write (`members`) are removed at the commit, so that no
    figure of an earlier run is left beside the new data.

    The commit is journalled: the earlier members are first renamed aside, then the new
    ones into place; a rename that fails puts the earlier ones back, and a run killed in
    the middle leaves its journal, from which the next run in the folder restores the
    earlier set (`remove_dead_temporaries`)."""

    def __init__(self, out_dir: Path, members: tuple[str, ...] = ()):
        self.dir = Path(out_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        remove_dead_temporaries(self.dir)
        self.members = members
        self.pending: dict[str, Path] = {}

    def path(self, name: str) -> Path:
        """The temporary to write member `name` to."""
        tmp = temporary_name(self.dir / name)
        self.pending[name] = tmp
        return tmp

    @contextlib.contextmanager
    def h5(self, name: str, stage: str, prov: Provenance) -> Iterator[h5py.File]:
        with h5py.File(self.path(name), "w") as f:
            write_provenance(f, stage, prov)
            yield f

    def csv(self, name: str, table) -> None:
        table.to_csv(self.path(name), index=False, float_format="%.8g")

    def figure(self, fig, name: str) -> None:
        _write_png(fig, self.path(name))

    def commit(self) -> None:
        for tmp in self.pending.values():
            fsync(tmp)
        names = list(dict.fromkeys([*self.pending, *self.members]))
        earlier = [n for n in names if (self.dir / n).exists()]
        replaced = [n for n in earlier if n in self.pending]
        journal = _Journal(self.dir, names, earlier, self.pending)
        journal.write("moving")
        moved: list[str] = []
        placed: list[str] = []
        try:
            for name in earlier:
                os.replace(self.dir / name, journal.aside(name))
                moved.append(name)
            for name, tmp in self.pending.items():
                os.replace(tmp, self.dir / name)
                placed.append(name)
            fsync(self.dir, directory=True)
        except OSError as exc:
            for name in placed:  # back where they were written, for discard() to remove them
                os.replace(self.dir / name, self.pending[name])
            for name in moved:
                os.replace(journal.aside(name), self.dir / name)
            fsync(self.dir, directory=True)
            journal.remove()
            self.discard()
            raise InputError(f"the results could not be put in place in {self.dir} "
                             f"({_describe(exc)}); the earlier ones are kept") from None
        journal.write("done")  # from here on the new set stands: the earlier one goes
        if replaced:  # said once it is so: a commit that fails replaces nothing
            log.warning("replaced the earlier %s in %s", ", ".join(replaced), self.dir)
        for name in earlier:
            if name not in self.pending:
                log.info("removing %s of the earlier result", self.dir / name)
            _remove(journal.aside(name))
        journal.remove()
        self.pending = {}

    def discard(self) -> None:
        for tmp in self.pending.values():
            _remove(tmp)
        self.pending = {}


def _remove(path: Path) -> None:
    """Remove a member's file or folder (a folder of frames), if it is there."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path, ignore_errors=True)
    else:
        path.unlink(missing_ok=True)


def _describe(exc: OSError) -> str:
    """An OSError as '<reason>: <file>', without Python's [Errno N] prefix."""
    text = str(exc)
    # h5py's errors hold the errno and the file in a long text of HDF5's: the gist only
    reason = os.strerror(exc.errno) if exc.errno else (exc.strerror or text
                                                        or type(exc).__name__)
    name = exc.filename or (m[1] if (m := re.search(r"filename = '([^']*)'", text)) else "")
    return f"{reason}: {name}" if name else reason


# errors that mean the output folder cannot take the results (a full or read-only disk,
# a quota): bad input to the run, reported as one line, not a crash
WRITE_ERRNOS = {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM,
                errno.EFBIG}


def write_failure(exc: BaseException) -> bool:
    """Whether `exc` is a failure to write into the output folder (h5py's errors carry
    the errno in their text only)."""
    if not isinstance(exc, OSError):
        return False
    if exc.errno in WRITE_ERRNOS:
        return True
    text = str(exc)
    return any(os.strerror(e) in text for e in WRITE_ERRNOS)


class _Journal:
    """The record of one commit in progress, .commit.HOST-PID.tmp.json in the folder: the
    set's members, which of them existed before (renamed aside to .NAME.HOST-PID.tmp.old)
    and the state, "moving" (the earlier set is still whole, aside or in place) or "done"
    (the new set is in place)."""

    def __init__(self, directory: Path, names, earlier, pending, pid: int | None = None,
                 host: str = _HOST):
        self.dir, self.names, self.earlier = directory, list(names), list(earlier)
        self.new = list(pending)
        self.pid, self.host = pid or os.getpid(), host
        self.path = directory / f".commit.{host}-{self.pid}.tmp.json"

    def aside(self, name: str) -> Path:
        return self.dir / f".{name}.{self.host}-{self.pid}.tmp.old"

    def write(self, state: str) -> None:
        tmp = temporary_name(self.path)
        tmp.write_text(json.dumps({"state": state, "names": self.names,
                                   "earlier": self.earlier, "new": self.new}))
        fsync(tmp)
        os.replace(tmp, self.path)
        fsync(self.dir, directory=True)

    def remove(self) -> None:
        self.path.unlink(missing_ok=True)
        fsync(self.dir, directory=True)

    @classmethod
    def recover(cls, path: Path, host: str, pid: int) -> None:
        """Finish or undo the commit a killed run left: "done", its new set stays and the
        earlier files aside go; "moving", the earlier set is put back and whatever of the
        new set was already in place goes."""
        try:
            rec = json.loads(path.read_text())
            journal = cls(path.parent, rec["names"], rec["earlier"], rec["new"], pid, host)
            state = rec["state"]
        except (OSError, ValueError, KeyError, TypeError):
            log.warning("%s is unreadable; the result set in %s may be mixed", path,
                        path.parent)
            path.unlink(missing_ok=True)
            return
        for name in journal.names:
            final, aside = journal.dir / name, journal.aside(name)
            if state == "done":
                _remove(aside)
            elif name in journal.earlier and aside.exists():
                os.replace(aside, final)
            elif name not in journal.earlier and name in journal.new:
                _remove(final)
        log.warning("%s: %s the result set that a killed run was committing", path.parent,
                    "completed" if state == "done" else "restored the earlier")
        journal.remove()


@contextlib.contextmanager
def result_set(out_dir: Path, members: tuple[str, ...] = ()) -> Iterator[ResultSet]:
    """A ResultSet committed when the block ends, discarded if it raises (Ctrl-C too); a
    block that cannot write into the folder (a full or read-only disk) is one InputError."""
    rs = ResultSet(out_dir, members)
    try:
        yield rs
    except BaseException as exc:
        rs.discard()
        if write_failure(exc):
            raise InputError(f"cannot write the results into {rs.dir} ({_describe(exc)}); "
                             "nothing was replaced") from None
        raise
    rs.commit()


def _write_png(fig, path: Path) -> None:
    """Write a matplotlib figure as PNG to `path` (a detached Figure: nothing to close)."""
    fig.savefig(path, format="png", dpi=120)


def save_figure(fig, path: Path) -> None:
    """Write a matplotlib figure as PNG, atomically."""
    with atomic_path(path) as tmp:
        _write_png(fig, tmp)
