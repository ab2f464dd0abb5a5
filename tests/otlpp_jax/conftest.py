"""Shared fixtures for the algorithm-core tests: small configs keep jit shapes few and fast."""

import jax
import numpy as np
import pytest

from otlpp_jax import dqn, task, team_model


@pytest.fixture(scope="session")
def small_config():
    """The paper's DQN with 2 x 32 hidden units and batch 8 (same rules, small shapes)."""
    return dqn.DQNConfig(hidden_sizes=(32, 32), batch_size=8, buffer_size=64, learning_starts=8)


@pytest.fixture
def np_rng():
    return np.random.default_rng(0)


def _random_transitions(rng, num, drift):
    """(s, s') pairs whose teammate x, y (spread over [-0.9, 0.9]) move by `drift`.

    The other features vary little, so the nearest recorded state is found by the teammate's
    position, as when a model has seen play like the probe's.
    """
    states = rng.uniform(-0.05, 0.05, (num, task.NUM_FEATURES)).astype(np.float32)
    xy = list(task.TEAMMATE_XY_IN_STATE)
    states[:, xy] = rng.uniform(-0.9, 0.9, (num, 2))
    next_states = states + rng.normal(0.0, 0.01, states.shape).astype(np.float32)
    next_states[:, xy] += np.asarray(drift, np.float32)
    return states, next_states


@pytest.fixture(scope="session")
def random_transitions():
    """`random_transitions(rng, num, drift)`: synthetic (s, s') pairs of a drifting teammate."""
    return _random_transitions


@pytest.fixture(scope="session")
def two_style_library():
    """Team models of two synthetic teammates: one drifts towards +x, the other towards -y."""
    rng = np.random.default_rng(1)
    drifts = [(0.1, 0.0), (0.0, -0.1)]
    models = [
        team_model.fit(*_random_transitions(rng, 500 + 100 * i, d)) for i, d in enumerate(drifts)
    ]
    return drifts, team_model.stack(models)


@pytest.fixture(scope="session")
def key():
    return jax.random.key(0)
