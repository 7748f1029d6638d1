"""The `granflow` command line: one click group, shared stage options, exit codes, logging.

Exit codes: 0 done; 2 bad usage, bad input or bad config, a full or read-only disk (one
line on stderr); 1 a Dask scheduler lost mid-run (one line), or any other failure; 130
interrupted (Ctrl-C), 143 terminated (SIGTERM). Stage modules are imported
inside the commands, so that `granflow --help` starts without loading numba or compiling
anything.
"""

from __future__ import annotations

import functools
import logging
import os
import shlex
import signal
import sys
import threading

import click

from granflow.errors import ClusterLost, InputError

log = logging.getLogger("granflow")


def _setup_logging(quiet: bool, verbose: int) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose else logging.INFO)
    if not verbose:  # FFmpeg's and OpenCV's own chatter would break the one-line errors
        os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")
        os.environ.setdefault("OPENCV_LOG_LEVEL", "ERROR")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("granflow: %(message)s"))
    root = logging.getLogger("granflow")
    root.handlers[:] = [handler]
    root.setLevel(level)
    root.propagate = False


def _exit_past_stuck_hdf5(code: int) -> None:
    """Exit at once if an HDF5 file could not be closed (its last write failed on a full
    disk): the HDF5 library would flush it again at exit and crash (SIGSEGV). Its
    temporary is already removed; nothing else is pending."""
    h5py = sys.modules.get("h5py")
    if h5py is None:
        return
    from granflow.store import abandoned_temporary

    if not any(abandoned_temporary(os.fsdecode(fid.name))
               for fid in h5py.h5f.get_obj_ids(types=h5py.h5f.OBJ_FILE)):
        return
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(code)


class Terminated(KeyboardInterrupt):
    """SIGTERM (a batch queue's time limit): ends the run as Ctrl-C does, with the same
    clean-up (finished points kept, no half-written result)."""


def _terminate(signum, frame):
    raise Terminated


def stage_command(help_short: str, name: str | None = None):
    """Decorator: a stage command with -c, -o, --set, -q, -v and the error handling. The
    decorated function is named after its stage module (granflow.stages.NAME) and returns
    the stage's inputs from its own arguments; the stage's run() does the work."""

    def wrap(fn):
        @click.option("-c", "--config", "config_path", type=click.Path(dir_okay=False),
                      help="TOML config file layered over the built-in defaults.")
        @click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False),
                      default="runs/latest", show_default=True,
                      help="Directory the outputs are written into.")
        @click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
                      help="Override one config key (dotted KEY, TOML VALUE); repeatable.")
        @click.option("-q", "--quiet", is_flag=True, help="Only warnings and errors; no progress.")
        @click.option("-v", "--verbose", count=True, help="More detail in the log.")
        @functools.wraps(fn)
        def command(config_path, out_dir, overrides, quiet, verbose, **kwargs):
            _setup_logging(quiet, verbose)
            from granflow import config
            from granflow.context import RunContext

            ctx = RunContext(command_line=shlex.join(["granflow", *sys.argv[1:]]),
                             show_progress=not quiet, force=kwargs.pop("force", False))
            # signals reach the main thread only (a CLI called from a thread keeps its own)
            main_thread = threading.current_thread() is threading.main_thread()
            before = signal.signal(signal.SIGTERM, _terminate) if main_thread else None
            try:
                cfg = config.load(config_path, overrides)
                from granflow.stages import run_stage

                run_stage(fn.__name__, cfg, fn(**kwargs), out_dir, ctx)
            except InputError as exc:
                click.echo(f"granflow: error: {exc}", err=True)
                _exit_past_stuck_hdf5(2)
                sys.exit(2)
            except OSError as exc:
                from granflow.store import write_failure

                if not write_failure(exc):
                    raise
                where = f": {exc.filename}" if exc.filename else ""
                click.echo(f"granflow: error: cannot write{where} ({exc.strerror or exc})",
                           err=True)
                sys.exit(2)
            except ClusterLost as exc:
                click.echo(f"granflow: error: {exc}", err=True)
                sys.exit(1)
            except Terminated:
                click.echo("\ngranflow: terminated (SIGTERM); no result was written", err=True)
                sys.exit(128 + signal.SIGTERM)
            except KeyboardInterrupt:
                click.echo("\ngranflow: interrupted; no result was written", err=True)
                sys.exit(130)
            finally:
                if main_thread:
                    signal.signal(signal.SIGTERM, before)

        command.__doc__ = fn.__doc__
        return main.command(name, short_help=help_short)(command)

    return wrap


class _Group(click.Group):
    """The command group, its usage errors one line on stderr (last, after any log) instead
    of click's block of usage, hint and error."""

    def main(self, args=None, prog_name=None, complete_var=None, standalone_mode=True,
             **extra):
        if not standalone_mode:
            return super().main(args, prog_name, complete_var, standalone_mode, **extra)
        try:
            with self.make_context(prog_name or "granflow",
                                   list(sys.argv[1:] if args is None else args),
                                   **extra) as ctx:
                self.invoke(ctx)
        except click.exceptions.NoArgsIsHelpError as exc:  # bare `granflow`: the help
            click.echo(exc.ctx.get_help(), err=True)
            sys.exit(exc.exit_code)
        except click.UsageError as exc:
            name = exc.ctx.command_path if exc.ctx is not None else "granflow"
            click.echo(f"granflow: error: {exc.format_message()} (see '{name} --help')",
                       err=True)
            sys.exit(exc.exit_code)
        except click.exceptions.Exit as exc:  # --help, --version
            sys.exit(exc.exit_code)
        except click.ClickException as exc:
            click.echo(f"granflow: error: {exc.format_message()}", err=True)
            sys.exit(exc.exit_code)
        except click.Abort:
            click.echo("granflow: aborted", err=True)
            sys.exit(1)
        sys.exit(0)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(version=None, prog_name="granflow", package_name="granflow")
def main():
    """granflow: slow granular flow in a split-bottom Couette cell.

    Top-view frames go through angular cross-correlation PIV to the surface profile ω(r);
    the fluctuating band model sweeps (μ_rel, H); fit and phase-diagram stages find the
    shear zones, μ_rel and the phase diagram. Every stage reads a TOML config (-c), takes
    --set KEY=VALUE overrides and writes HDF5 and PNG files into -o DIR.
    """


@stage_command("Band-model profiles over a (mu_rel, H) sweep -> simulate.h5")
def simulate():
    """Run the fluctuating band model (Török et al. 2007) at one point or over the sweep
    sweep.mu_rel x sweep.fill_height, on all cores, and write simulate.h5 and
    simulate.png (plus simulate_field.png with model.field = true).

    Per point: ω/Ω on the lattice columns with its batch-means standard error, the
    distribution of band ends (the strain rate), zone fractions and the mean dissipation.
    With model.deterministic = true: the single minimum band with mean strengths.
    """
    return ()


@stage_command("Synthetic top-view frames with a known omega(r) -> frames.h5")
def synth():
    """Render top-view frames of the cell (beads carried around the axis by a prescribed
    ω(r), set by [synth] profile: "erf", "eq3" or a simulate.h5 / profile CSV), with the
    camera effects of [synth], at camera.mm_per_px and camera.fps.

    Writes frames.h5 (/frames uint8 (T, Y, X) with attrs fps, mm_per_px, center_px, and
    /truth: the grain-weighted true ω(r)); frames.mkv (lossless FFV1) with synth.video =
    true; frames_png/ with synth.png = true.
    """
    return ()


@stage_command("Angular cross-correlation PIV of a recording -> piv.h5, profile.csv")
@click.argument("input_spec", metavar="INPUT")
def piv(input_spec):
    """Measure the surface profile ω(r) of INPUT: a video file, a folder or glob of images,
    a multi-page TIFF, or an HDF5 file (FILE.h5 or FILE.h5:/DATASET, e.g. from synth).

    Frames are unwrapped around the axis (camera.center_px, or "auto" from the walls),
    rings between the walls are cross-correlated along θ, averaged over frame pairs, with a
    lag per ring. Writes piv.h5, profile.csv (r_mm,omega,omega_err,flag) and piv.png.
    """
    return (input_spec,)


@stage_command("Shear zones (Eq. 3), mu_rel and scaling laws of profiles -> fit.h5")
@click.argument("profiles", nargs=-1, metavar="PROFILE...")
def fit(profiles):
    """Fit each PROFILE (piv.h5, a CSV with columns r_mm,omega[,omega_err] in rad/s, or a
    simulate.h5 point near model.mu_rel, cell.fill_height) with Eq. 3: all seven subsets
    of {inner, outer, bulk} zones, chosen by zones.criterion; and fit μ_rel with the band
    model at the profile's H (cell.fill_height, or FILE@H=60 per file; also omega,
    d_wall, d_bulk, e.g. FILE@H=60,d_wall=3).

    Writes fit.h5 (/eq3 and /mu_rel attributes, details per profile in /profiles) and
    fit.png; for several profiles also the scaling laws: /series, series.csv, series.png.
    """
    return profiles


@stage_command("Shear-zone phase diagram over (mu_rel, H) and the variational minimum "
               "-> phase.h5", name="phase-diagram")
@click.option("--fit", "fit_files", multiple=True, type=click.Path(dir_okay=False),
              help="fit.h5 whose measured profiles are drawn in the diagram; repeatable.")
@click.option("--force", is_flag=True,
              help="Run a sweep estimated to exceed phase.max_seconds or the memory limit.")
def phase(fit_files):
    """Run the band model over the grid sweep.mu_rel x sweep.fill_height (or the
    phase.*_range defaults, like the paper's Fig. 3), each point until its profile's
    standard error is below phase.precision, and read each point's zones from where its
    bands run (zones.route_fraction), beside the Eq. 3 selection that `granflow fit` gives
    its profile (phase.zones picks which one /zones holds). Beside it, the deterministic
    minimum of Eq. 1 for every family of paths.

    Finished points are kept in OUT/phase_points/: an interrupted sweep continues on rerun
    (a stored sweep from another config is refused). Writes phase.h5, phase.png (Fig. 3),
    dissipation.png (Fig. 2c) and zones_eq3_vs_routes.png.
    """
    return fit_files


@stage_command("Slow driving: states, switching and dwell times (Fig. 5) -> dynamics.h5")
@click.argument("input_path", metavar="[INPUT]", required=False,
                type=click.Path(dir_okay=False))
def dynamics(input_path):
    """Run the band model with ageing in real time at each drive of dynamics.omega (and
    the plain, rate-independent model beside it), cut it into windows of dynamics.window
    radians of drive rotation and classify each window: zones at both walls, inner only,
    outer only. Per drive: the switches between the asymmetric states, the mean dwell time
    with its error and a test against an exponential, the share of time asymmetric and the
    long-time average profile; over the drives an estimate of Omega_c.

    With INPUT, a piv.h5 holding a time series (granflow piv with piv.series_window > 0):
    its measured windows are classified the same way. Writes dynamics.h5 and dynamics.png.
    """
    return (input_path,) if input_path else ()


@stage_command("An HTML report of a run directory of the chain -> index.html")
@click.argument("runs_dir", metavar="RUNS", default="runs")
def report(runs_dir):
    """Gather the figures of RUNS (the directory `make all` writes: piv-*, fit, phase,
    simulate) into OUT/index.html: the analogues of the paper's Fig. 1c, 2a-c, 3 and 4, with
    a caption saying what was run, a table of the fitted μ_rel against the μ_rel each
    synthetic recording was rendered with, the identifiability map of μ_rel, and the
    speed-against-accuracy and stability charts: those of `make bench` where they exist,
    else the quick ones `make all` draws into RUNS/bench-quick.
    """
    return (runs_dir,)


@main.command("cache", short_help="Where the result cache is, its size; --clear")
@click.option("-c", "--config", "config_path", type=click.Path(dir_okay=False),
              help="TOML config file whose run.cache names the cache.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE",
              help="Override one config key (e.g. run.cache=/scratch/cache); repeatable.")
@click.option("--clear", is_flag=True, help="Remove every entry of the cache.")
@click.option("-v", "--verbose", count=True, help="Also list each entry and its key.")
def cache(config_path, overrides, clear, verbose):
    """Show where the result cache is (run.cache: "" is $XDG_CACHE_HOME/granflow, by
    default ~/.cache/granflow; "off" is none), how many entries it holds and their size;
    with -v each entry's file and what it holds.

    Every band-model point that simulate, fit (its mu_rel tables) and phase-diagram run is
    kept there under a hash of everything its result depends on, and read back instead of
    run again; with run.stage_cache, whole stage results too (stage entries); synth keeps
    its truth's grain weights there, one entry per bead layout (weight entries). --clear
    removes the entries (granflow's files only, nothing else in the folder).
    """
    _setup_logging(False, verbose)
    from granflow import config
    from granflow.band.cache import ResultCache
    from granflow.stage_cache import StageCache
    from granflow.synthetic.weights import entries_in

    try:
        cfg = config.load(config_path, overrides)
    except InputError as exc:
        click.echo(f"granflow: error: {exc}", err=True)
        sys.exit(2)
    store = ResultCache.from_config(cfg.run)
    stages = StageCache.of(cfg.run.cache)
    if store.folder is None:
        click.echo('cache: off (run.cache = "off"): no results are kept')
        return
    entries = store.entries()
    size = sum(p.stat().st_size for p in entries)
    stage_entries = stages.entries()
    stage_size = sum(stages.size(p) for p in stage_entries)
    weights = entries_in(store.folder)
    weight_entries = weights.entries()
    weight_size = sum(p.stat().st_size for p in weight_entries)
    if clear:
        removed, freed = store.clear()
        stage_removed, stage_freed = stages.clear()
        weight_removed, weight_freed = weights.clear()
        click.echo(f"cache: {store.folder}: removed {removed} entries ({_size(freed)}), "
                   f"{stage_removed} stage entries ({_size(stage_freed)}) and "
                   f"{weight_removed} weight entries ({_size(weight_freed)})")
        return
    click.echo(f"cache: {store.folder}")
    click.echo(f"entries: {len(entries)} ({_size(size)})")
    click.echo(f"stage entries: {len(stage_entries)} ({_size(stage_size)})")
    click.echo(f"weight entries: {len(weight_entries)} ({_size(weight_size)})")
    if verbose:
        for path in entries:
            click.echo(f"{path.name}  {store.key_of(path)}")
        for path in stage_entries:
            click.echo(f"{path.name}  {stages.key_of(path)}")
        for path in weight_entries:
            click.echo(f"{path.name}  {weights.key_of(path)}")


def _size(n: int) -> str:
    for unit in ("bytes", "kB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n} {unit}" if unit == "bytes" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError


if __name__ == "__main__":
    main()
