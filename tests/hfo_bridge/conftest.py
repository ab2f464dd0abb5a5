"""Shared pieces for the bridge tests: the recorded real-HFO trace, a fake HFOEnvironment for
faults CI cannot stage (a server dying mid-episode), and the real install when HFO_ROOT is set.
"""

import os
from pathlib import Path

import numpy as np
import pytest

TRACE_PATH = Path(__file__).parent / "data" / "trace.npz"
SERVER_DOWN = 5


@pytest.fixture(scope="session")
def trace():
    """The real-HFO trace (`python -m hfo_bridge.trace`): one row per agent step."""
    with np.load(TRACE_PATH) as data:
        return {name: data[name] for name in data.files}


class FakeHFO:
    """HFOEnvironment's API replaying recorded states and statuses (one per cycle); from
    cycle `down_at` on it answers SERVER_DOWN, as HFO does once its server is gone."""

    def __init__(self, features, statuses, down_at=None):
        self.states, self.statuses = features, statuses
        self.cycle, self.down_at = 0, down_at
        self.acts = []

    def getState(self):
        return self.states[self.cycle % len(self.states)]

    def act(self, command, *params):
        self.acts.append((command, params))

    def step(self):
        if self.down_at is not None and self.cycle >= self.down_at:
            return SERVER_DOWN
        status = int(self.statuses[self.cycle % len(self.statuses)])
        self.cycle += 1
        return status


class FakeServer:
    """What the validation loop needs of a `launcher.Server`."""

    def __init__(self, port):
        self.port, self.stopped = port, False

    def log_tail(self):
        return "fake server log"

    def stop(self):
        self.stopped = True


@pytest.fixture(scope="session")
def hfo_root():
    """The real HFO install named by HFO_ROOT; the test is skipped without one."""
    root = os.environ.get("HFO_ROOT")
    if not root:
        pytest.skip("HFO_ROOT is not set: no real HFO install to test against")
    return root
