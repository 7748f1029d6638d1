import numpy as np
import pytest

from granflow import config


@pytest.fixture
def cfg():
    """The validated default config (the paper's cell)."""
    return config.load()


@pytest.fixture
def rng():
    return np.random.default_rng(20131001)
