"""Run independent tasks on worker threads; the compiled kernels release the GIL.

Each task owns its random stream, so results do not depend on the number of workers.
Ctrl-C sets `stop`; tasks poll it between batches and raise Cancelled.
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from typing import TypeVar

T = TypeVar("T")
R = TypeVar("R")


class Cancelled(Exception):
    """A task stopped early because the run was interrupted."""


def progress_callback(stop: threading.Event, advance: Callable[[int], None] | None = None
                      ) -> Callable[[int], None]:
    """The on_progress(n) a long task calls: raises Cancelled once `stop` is set, else
    passes n on to `advance` (a progress bar), if any."""

    def on_progress(n: int) -> None:
        if stop.is_set():
            raise Cancelled
        if advance is not None:
            advance(n)

    return on_progress


def map_threads(fn: Callable[[T, threading.Event], R], items: Sequence[T], threads: int,
                cost: Callable[[T], float] | None = None) -> list[R]:
    """[fn(item, stop) for item in items] on `threads` workers, in order of items.

    With `cost`, the dearest tasks start first, so that no worker is left with a long task
    at the end (longest-processing-time scheduling).
    """
    stop = threading.Event()
    results: list = [None] * len(items)
    order = range(len(items))
    if cost is not None:
        order = sorted(order, key=lambda k: -cost(items[k]))
    with ThreadPoolExecutor(max_workers=max(1, threads)) as pool:
        futures = {pool.submit(fn, items[k], stop): k for k in order}
        pending = set(futures)
        try:
            while pending:
                done, pending = wait(pending, return_when=FIRST_EXCEPTION)
                for fut in done:
                    results[futures[fut]] = fut.result()
        except BaseException:
            stop.set()
            for fut in pending:
                fut.cancel()
            raise
    return results
