"""Synthetic recordings for the PIV tests, rendered once per session."""

from pathlib import Path

from granflow import config
from granflow.context import RunContext
from granflow.frames import synth

QUIET = RunContext(command_line="granflow test", show_progress=False)


def render(out: Path, *overrides: str) -> Path:
    """frames.h5 of the default scene at 0.2 mm/px, with `overrides` (--set syntax)."""
    cfg = config.load(None, ("camera.mm_per_px=0.2", *overrides))
    return synth.run(cfg, out, QUIET)
