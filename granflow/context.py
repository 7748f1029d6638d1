"""What a stage needs to know about the run it is part of, set up by the CLI."""

from __future__ import annotations

import os
from dataclasses import dataclass

from granflow.errors import InputError
from granflow.progress import Progress


@dataclass
class RunContext:
    """How a stage is run: the command line its provenance records, whether it shows
    progress, and `force` (run a sweep estimated to exceed the time or memory limits)."""

    command_line: str = "granflow"
    show_progress: bool = True
    force: bool = False

    def progress(self, total: int | None, label: str, unit: str = "") -> Progress:
        return Progress(total, label, unit, enabled=self.show_progress)


def resolve_threads(requested: int) -> int:
    """run.threads = 0 means one worker per core this process may use."""
    return requested if requested > 0 else len(os.sched_getaffinity(0))


def physical_memory_bytes() -> int:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def duration(seconds: float) -> str:
    """A time in the unit that suits it, with three digits at most (an estimate of 1e300 s
    is no number of minutes to print in full)."""
    for unit, size in (("days", 86400.0), ("h", 3600.0), ("min", 60.0)):
        if seconds >= 2 * size:
            return f"{seconds / size:.3g} {unit}"
    return f"{seconds:.3g} s"


def check_memory(need: int, fraction: float, advice: str) -> None:
    """Refuse, before allocating, work estimated to need more than `fraction` of RAM."""
    avail = fraction * physical_memory_bytes()
    if need > avail:
        raise InputError(
            f"this run needs about {need / 2**30:.3g} GiB, more than run.memory_fraction = "
            f"{fraction:g} of this machine's memory ({avail / 2**30:.3g} GiB); {advice}")
