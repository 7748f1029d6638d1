"""Stage runs with their figures built but not drawn: for the tests of what a run computes,
resumes or refuses, whose PNGs another test of the same result checks. Drawing is most of
what a stage spends beyond its computation: 2-3 of the ~6 CPU-s a small phase diagram
takes when its points are stored (three PNGs)."""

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
