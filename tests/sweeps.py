"""Band-model runs that tests in more than one file read, run once per session; and the
phase diagram's pure functions of a sweep's inputs computed once per test process."""

import contextlib
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from granflow.cli import main

# a phase diagram on a coarse lattice at a loose precision: seconds, not minutes; every
# point computed (run.cache=off: resuming, threads and executors are tested on it, the
# result cache in test_cache.py)
SMALL_PHASE = ["--set", "model.cell_size=4", "--set", "sweep.mu_rel=[0.5, 0.8, 1.1]",
               "--set", "sweep.fill_height=[20, 40, 60]", "--set", "phase.precision=0.04",
               "--set", "phase.block=50", "--set", "run.cache=off", "-q"]


def small_phase(built_once) -> Path:
    """The folder of `granflow phase-diagram` with SMALL_PHASE (the tests only read it)."""

    def make(out):
        result = CliRunner().invoke(main, ["phase-diagram", "-o", str(out), *SMALL_PHASE])
        assert result.exit_code == 0, result.output

    return built_once("phase-small", make)


# what solved_once has computed in this process: {(function, its inputs): result}
_SOLVED: dict = {}


@contextlib.contextmanager
def solved_once():
    """Within the block, the continuum minimum at each H (Variational.at) and a point's
    two zone readings (classify_point), both pure functions of their inputs, are computed
    once per test process for each input and handed back after: the tests of a sweep's
    resuming and refusals run the same small grid again and again, and these two were 2.8
    (1.8 and 0.9) of the 3.0-3.4 CPU-s a small diagram of stored points took undrawn
    (SMALL_PHASE: nine points, three heights). Each result is the first call's, unchanged
    (test_phase_cli checks a rerun's whole phase.h5); test_variational and test_zones test
    the functions themselves."""
    from granflow.band import phase
    from granflow.band.variational import Variational

    at, classify = Variational.at.__func__, phase.classify_point

    def minimum(cls, cell, fill_height, *args, **kwargs):
        key = ("at", cell, float(fill_height), args, tuple(sorted(kwargs.items())))
        if key not in _SOLVED:
            _SOLVED[key] = at(cls, cell, fill_height, *args, **kwargs)
        return _SOLVED[key]

    def zones(point, cell, rules):
        arrays = [np.asarray(point[k]) for k in ("r", "omega_norm", "omega_norm_err",
                                                  "zone_fraction")]
        key = ("classify", cell, rules, *((a.dtype.str, a.shape, a.tobytes()) for a in arrays))
        if key not in _SOLVED:
            _SOLVED[key] = classify(point, cell, rules)
        return _SOLVED[key]

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(Variational, "at", classmethod(minimum))
        patch.setattr(phase, "classify_point", zones)
        yield
