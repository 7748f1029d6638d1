"""Stage runs with their figures built but not drawn: for the tests of what a run computes,
resumes or refuses, whose PNGs another test of the same result checks. Drawing was 1.1-1.8
of the 4.1-4.9 CPU-s a small phase diagram of stored points took (three PNGs), and 0.4-0.6
of the 0.6-0.8 of a one-profile fit without mu_rel (three rounds each, one process)."""

import contextlib

import pytest


@contextlib.contextmanager
def undrawn():
    """Within the block every stage's `Outputs.figure` writes nothing: the PNG is left out
    of the result set (as the members a run does not write are), its figure still built."""
    from granflow.stages._outputs import Outputs

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(Outputs, "figure", lambda self, fig, name: None)
        yield
