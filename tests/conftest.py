import os

import numpy as np
import pytest

from granflow import config


@pytest.fixture(scope="session", autouse=True)
def hermetic_result_cache(tmp_path_factory):
    """The band-model result cache of the whole session in a temporary folder (CLI
    subprocesses inherit XDG_CACHE_HOME): the user's own cache is never read or written."""
    before = os.environ.get("XDG_CACHE_HOME")
    os.environ["XDG_CACHE_HOME"] = str(tmp_path_factory.mktemp("xdg-cache"))
    yield
    if before is None:
        del os.environ["XDG_CACHE_HOME"]
    else:
        os.environ["XDG_CACHE_HOME"] = before


@pytest.fixture
def cfg():
    """The validated default config (the paper's cell)."""
    return config.load()


@pytest.fixture
def rng():
    return np.random.default_rng(20131001)
