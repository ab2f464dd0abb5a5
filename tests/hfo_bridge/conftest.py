"""Fixtures for the bridge tests: the recorded real-HFO trace, a tiny library, and the real
install when HFO_ROOT is set (the fakes for faults CI cannot stage are in `hfo_fakes.py`)."""

import os
from pathlib import Path

import numpy as np
import pytest
from hfo_fakes import untrained_library

from otlpp_jax import dqn

TRACE_PATH = Path(__file__).parent / "data" / "trace.npz"


@pytest.fixture(scope="session")
def trace():
    """The real-HFO trace (`python -m hfo_bridge.trace`): one row per agent step."""
    with np.load(TRACE_PATH) as data:
        return {name: data[name] for name in data.files}


@pytest.fixture(scope="session")
def hfo_root():
    """The real HFO install named by HFO_ROOT; the test is skipped without one."""
    root = os.environ.get("HFO_ROOT")
    if not root:
        pytest.skip("HFO_ROOT is not set: no real HFO install to test against")
    return root


@pytest.fixture(scope="session")
def small_library(tmp_path_factory):
    """A tiny (untrained) library of this task's dimensions."""
    config = dqn.DQNConfig(hidden_sizes=(16,), learning_starts=1, buffer_size=8)
    return untrained_library(tmp_path_factory.mktemp("lib") / "library", config, ["untrained"])
