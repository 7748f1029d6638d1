"""Where granflow keeps results for later runs (run.cache), shared by the band-model result
cache (granflow.band.cache) and the stage cache (granflow.stage_cache): light to import, so
that a stage read back from the cache loads none of the code that computes it."""

from __future__ import annotations

import logging
import os
import threading
from pathlib import Path

OFF = "off"

_warned: set[str] = set()
_warned_lock = threading.Lock()


def default_folder() -> Path:
    """$XDG_CACHE_HOME/granflow, ~/.cache/granflow when that is unset or not absolute (as
    the XDG base-directory specification says)."""
    base = os.environ.get("XDG_CACHE_HOME", "")
    root = Path(base) if os.path.isabs(base) else Path.home() / ".cache"
    return root / "granflow"


def folder_of(setting: str) -> Path | None:
    """The folder run.cache names: "" the user's cache folder, "off" none, or a folder."""
    if setting == OFF:
        return None
    folder = Path(setting).expanduser() if setting else default_folder()
    return folder.absolute()


def warn_once(log: logging.Logger, where: str, message: str) -> None:
    """One warning per process and cache folder (a folder that cannot be written), on the
    caller's logger."""
    with _warned_lock:
        if where in _warned:
            return
        _warned.add(where)
    log.warning(message)
