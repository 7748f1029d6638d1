"""The one exception type that means "the user's input is wrong" (exit code 2)."""


class InputError(ValueError):
    """Bad usage, bad input file or bad config: reported as one line, exit code 2 by the
    CLI; a ValueError for library callers."""


class ClusterLost(RuntimeError):
    """The Dask scheduler went away mid-run: one line, exit code 1 by the CLI (the finished
    points a stage keeps are kept)."""
