"""Fixtures for the bridge tests: the recorded real-HFO trace, and the real install when
HFO_ROOT is set (the fakes for faults CI cannot stage are in `hfo_fakes.py`)."""

import os
from pathlib import Path

import numpy as np
import pytest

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
