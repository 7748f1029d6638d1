"""The one exception type that means "the user's input is wrong" (exit code 2)."""


class InputError(ValueError):
    """Bad usage, bad input file or bad config: reported as one line, exit code 2 by the
    CLI; a ValueError for library callers."""
