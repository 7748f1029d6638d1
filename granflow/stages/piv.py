"""The `granflow piv` stage: a recording in (granflow.piv.measure), piv.h5, profile.csv,
piv.png (and piv_series.png) out."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from pathlib import Path

from granflow.config import Config
from granflow.context import RunContext, resolve_threads
from granflow.io import frames as frames_io
from granflow.io import piv as piv_io
from granflow.piv.measurement import measure
from granflow.plots import piv as plots
from granflow.stages._outputs import inputs_count, provenance, publish

FILES = ("piv.h5", "profile.csv", "piv.png", "piv_series.png")


def run(cfg: Config, inputs: Sequence, out_dir: str | Path = "runs/latest",
        ctx: RunContext | None = None) -> Path:
    """The surface profile of one recording (`inputs` = [INPUT]: a path or spec, or frames
    held in Python, measured as they are) -> piv.h5, replaced as one set with its table
    and figures."""
    inputs_count("piv", inputs, 1, 1, "one recording")
    ctx = ctx or RunContext()
    recording = inputs[0]
    result = measure(recording, cfg, progress=ctx.show_progress)
    # a synthetic recording's truth: drawn in the figure; its realisation error stored
    truth = frames_io.read_truth(recording)
    ring_truth = None
    if truth is not None:
        ring_truth = truth.on_rings(result.ring_edges)
        result = dataclasses.replace(result,
                                     omega_err_realisation=truth.realisation_on(result.r))
    prov = provenance(cfg, ctx, threads=resolve_threads(cfg.run.threads))
    with publish(out_dir, "piv", FILES, prov) as out:
        with out.h5() as f:
            piv_io.write(f, result)
        out.csv("profile.csv", piv_io.table(result))
        out.figure(plots.profile_page(result, truth=ring_truth), "piv.png")
        if result.series_t is not None:
            out.figure(plots.series_page(result), "piv_series.png")
    return out.path
