"""What a stage needs to know about the run it is part of, set up by the CLI."""

from __future__ import annotations

import os
from dataclasses import dataclass

from granflow.progress import Progress


@dataclass
class RunContext:
    command_line: str = "granflow"
    show_progress: bool = True

    def progress(self, total: int, label: str, unit: str = "") -> Progress:
        return Progress(total, label, unit, enabled=self.show_progress)


def resolve_threads(requested: int) -> int:
    """run.threads = 0 means one worker per core this process may use."""
    return requested if requested > 0 else len(os.sched_getaffinity(0))


def physical_memory_bytes() -> int:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
