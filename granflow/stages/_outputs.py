"""The tail every stage ends with: its provenance, then its files written as one set."""

from __future__ import annotations

import contextlib
import logging
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import h5py

from granflow.config import Config, to_toml
from granflow.context import RunContext
from granflow.errors import InputError
from granflow.executor import Executor
from granflow.io.hdf5 import Provenance
from granflow.store import ResultSet, result_set

if TYPE_CHECKING:  # the band model is imported by the stages that run it, not by every stage
    from granflow.band.cache import ResultCache

log = logging.getLogger("granflow")


def provenance(cfg: Config, ctx: RunContext, *, executor: Executor | None = None,
               threads: int = 1, seeds: Sequence[int] = (), cache: ResultCache | None = None,
               cached: int = 0, computed: int = 0) -> Provenance:
    """What made this result: the command, the resolved config, seeds, where the work ran
    (an executor's kind, address and workers, or `threads` of this process) and, for the
    stages that run band-model points, the result cache and how many of the points came
    from it (`cached`) or were run (`computed`)."""
    where = {"cache": cache.describe(), "cached_results": cached,
             "computed_results": computed} if cache is not None else {}
    if executor is None:
        return Provenance(command_line=ctx.command_line, config_toml=to_toml(cfg),
                          threads=threads, seeds=list(seeds), **where)
    return Provenance(command_line=ctx.command_line, config_toml=to_toml(cfg),
                      threads=executor.workers, seeds=list(seeds), executor=executor.kind,
                      scheduler=executor.address, **where)


class Outputs:
    """A stage's result set: `h5()` opens its HDF5 file (the first of `files`) with the
    provenance written; figures and tables go beside it; all are renamed into place
    together when the `publish` block ends."""

    def __init__(self, rs: ResultSet, stage: str, files: tuple[str, ...], prov: Provenance):
        self.rs, self.stage, self.files, self.prov = rs, stage, files, prov
        self.path = rs.dir / files[0]

    def h5(self) -> contextlib.AbstractContextManager[h5py.File]:
        return self.rs.h5(self.files[0], self.stage, self.prov)

    def figure(self, fig, name: str) -> None:
        self.rs.figure(fig, name)

    def csv(self, name: str, table) -> None:
        self.rs.csv(name, table)

    def temporary(self, name: str) -> Path:
        """The temporary a member written by other means (a video) goes to."""
        return self.rs.path(name)


@contextlib.contextmanager
def publish(out_dir: str | Path, stage: str, files: tuple[str, ...],
            prov: Provenance) -> Iterator[Outputs]:
    """The stage's files as one set; members of `files` this run does not write are removed
    (no figure of an earlier run left beside new data); nothing is replaced on failure."""
    with result_set(Path(out_dir), files) as rs:
        out = Outputs(rs, stage, files, prov)
        yield out
    log.info("wrote %s", out.path)


def inputs_count(stage: str, inputs: Sequence, low: int, high: int | None, what: str) -> None:
    """The stage takes between `low` and `high` inputs (`what` names them)."""
    n = len(inputs)
    if n < low or (high is not None and n > high):
        raise InputError(f"{stage} takes {what}, got {n} input{'s' if n != 1 else ''}")
