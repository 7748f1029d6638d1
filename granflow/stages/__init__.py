"""The stages of the pipeline, one module each, all called the same way:

    run(cfg, inputs, out_dir, ctx=None) -> Path of the stage's HDF5 result

`cfg` is a resolved `granflow.config.Config`, `inputs` the stage's input files (none for
synth, simulate; one recording for piv; profiles for fit; fit.h5 files to draw for phase;
an optional piv.h5 series for dynamics; the runs directory for report), `ctx` the
`RunContext` (command line for the provenance, progress, --force); `run_stage` runs one by
name, for the CLI and granflow.api alike. Each stage ends in the
same writing tail (`granflow.stages._outputs.publish`): provenance, then every result file
written beside its final name and renamed into place together.

    synth       granflow.synthetic's scene -> frames.h5 (+ frames.mkv, frames_png/)
    piv         a recording -> piv.h5, profile.csv, piv.png
    simulate    the band model over a sweep -> simulate.h5
    fit         Eq. 3 zones, mu_rel and the series laws of profiles -> fit.h5
    phase       the phase diagram over (mu_rel, H) -> phase.h5
    dynamics    slow driving and switching -> dynamics.h5
    report      the HTML page of a run directory -> index.html
"""


def is_classic_cell(cell) -> bool:
    """A config's [cell] is the classic split-bottom cell: the split inside the container,
    or no inner cylinder."""
    return cell.r_inner == 0 or 0 < cell.r_split < cell.r_outer


def run_stage(name: str, cfg, inputs, out_dir, ctx):
    """Run stage `name` (a module of this package) as the CLI and the library both do: the
    output folder checked before any work, the stage imported only now (nothing compiles
    before a stage is asked for), and with run.stage_cache its result read back from the
    stage cache (granflow.stage_cache) when it holds it, without importing the stage."""
    import importlib
    from pathlib import Path

    from granflow.store import check_output_dir, folder_locked

    out = Path(out_dir)
    check_output_dir(out)

    def compute():
        return importlib.import_module(f"granflow.stages.{name}").run(cfg, list(inputs), out,
                                                                      ctx)

    # one run per output folder: a second is refused at once rather than left to wait, as
    # it would only compute the same files to replace the first's
    with folder_locked(out):
        if cfg.run.stage_cache:
            from granflow.stage_cache import STAGES, StageCache

            if name in STAGES:
                return StageCache.of(cfg.run.cache).run(name, cfg, list(inputs), out, compute)
        return compute()


def stage_files(name: str) -> tuple[str, ...]:
    """The files of stage `name`'s result set, its HDF5 result first."""
    import importlib

    return importlib.import_module(f"granflow.stages.{name}").FILES
