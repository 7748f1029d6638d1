"""A granflow run in a child process that Ctrl-C can reach."""

import signal
import subprocess


def _default_sigint() -> None:
    # a shell without job control starts background jobs with SIGINT ignored, and Python
    # keeps an ignored SIGINT ignored: give the child the default, so it raises
    # KeyboardInterrupt as it would in a terminal
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def interruptible(cmd: list[str], **kwargs) -> subprocess.Popen:
    return subprocess.Popen(cmd, preexec_fn=_default_sigint, **kwargs)
