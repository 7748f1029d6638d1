import fcntl
import os
import shutil
import subprocess
import sys
from pathlib import Path

# one BLAS thread per test process (set before numpy is first imported; the CLI
# subprocesses and Dask workers the tests start inherit it): the xdist workers already keep
# every core busy, and OpenBLAS's idle threads spin, burning CPU the other worker needs (the
# slow references of test_variational took 3x the CPU with the default pool)
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest

from granflow import config


def session_folder(tmp_path_factory) -> Path:
    """The temporary folder all the xdist workers of this session share (the parent of
    each worker's own base folder, as pytest-xdist documents); without xdist, the base."""
    base = tmp_path_factory.getbasetemp()
    return base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base


def pytest_configure(config):
    """Under xdist, the controller compiles every numba kernel into the on-disk cache
    before the workers start (tests/warm_kernels.py): from a fresh clone, each worker and
    each CLI or Dask process the first tests start compiled them again (about 20 CPU-s a
    process). The band model's and the images' kernels in two processes side by side."""
    if hasattr(config, "workerinput") or getattr(config.option, "dist", "no") == "no":
        return
    script = str(Path(__file__).with_name("warm_kernels.py"))
    warming = [subprocess.Popen([sys.executable, script, part], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
               for part in ("band", "images")]
    for proc in warming:
        output = proc.communicate()[0]
        if proc.returncode:
            raise pytest.UsageError(f"tests/warm_kernels.py failed:\n{output}")


def pytest_collection_modifyitems(config, items):
    """The slow tests first, dealt in turn into one share per xdist worker: worksteal hands
    each worker a contiguous share of this list, so every worker starts on long tests and
    what is stolen at the end is short. Within a share, a module's slow tests, and then
    its others, keep their order."""
    workers = getattr(config, "workerinput", {}).get("workercount", 1)
    items.sort(key=lambda item: item.get_closest_marker("slow") is None)  # stable
    items[:] = [item for k in range(workers) for item in items[k::workers]]


@pytest.fixture(scope="session", autouse=True)
def hermetic_result_cache(tmp_path_factory):
    """The band-model result cache of the whole session in a temporary folder (CLI
    subprocesses inherit XDG_CACHE_HOME): the user's own cache is never read or written.
    One folder for all the workers: the cache is safe for concurrent runs, and a point one
    worker computed the other reads back (tests that count cache hits use their own)."""
    before = os.environ.get("XDG_CACHE_HOME")
    folder = session_folder(tmp_path_factory) / "xdg-cache"
    folder.mkdir(exist_ok=True)
    os.environ["XDG_CACHE_HOME"] = str(folder)
    yield
    if before is None:
        del os.environ["XDG_CACHE_HOME"]
    else:
        os.environ["XDG_CACHE_HOME"] = before


@pytest.fixture(scope="session")
def built_once(tmp_path_factory):
    """build(name, make) -> the folder `name`, filled by make(folder) once per session:
    the first worker to ask builds it under a lock, the others wait and read it. For the
    expensive inputs (rendered scenes, sweeps) that tests only read; a failed build is
    left unmarked, so the next asker builds it again (and fails the same way)."""
    root = session_folder(tmp_path_factory) / "built-once"
    root.mkdir(exist_ok=True)

    def build(name: str, make) -> Path:
        folder = root / name
        with open(root / f"{name}.lock", "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            if not (folder / ".built").exists():
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir()
                make(folder)
                (folder / ".built").touch()
        return folder

    return build


@pytest.fixture
def cfg():
    """The validated default config (the paper's cell)."""
    return config.load()


@pytest.fixture
def rng():
    return np.random.default_rng(20131001)


@pytest.fixture
def lean_stages():
    """The stages this test runs in-process draw no figures (figures.undrawn) and compute
    the continuum minimum and a point's zone readings once per process for each input
    (sweeps.solved_once): for the tests of what runs compute, resume, cache and refuse,
    whose figures and zones other tests check. A module's or the session's fixtures (the
    small sweep) are set up before it, with their figures."""
    from figures import undrawn
    from sweeps import solved_once

    with undrawn(), solved_once():
        yield
