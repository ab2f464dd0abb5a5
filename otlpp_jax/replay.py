"""The DQN replay memory (paper, Fig. 1 line 9) as a ring buffer of pure functions.

flashbax's shape: `make_buffer(...)` returns `ReplayBuffer(init, add, sample, can_sample)`, all
jittable and vmappable over seeds. It stores (s, a, r, s', terminated) with the true next state
s' (not the reset observation) so that truncated transitions can bootstrap.
"""

from collections.abc import Callable
from typing import NamedTuple

import chex
import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One transition, or a batch of them along leading axes."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array


@struct.dataclass
class BufferState:
    """Ring storage with a leading capacity axis, the next write slot and the filled size."""

    data: Transition
    position: jax.Array
    size: jax.Array


class ReplayBuffer(NamedTuple):
    """The buffer's pure functions (flashbax's `TrajectoryBuffer` shape)."""

    init: Callable
    add: Callable
    sample: Callable
    can_sample: Callable


def example_transition(num_features):
    """A zero transition with the storage dtypes: float32 obs/reward, int32 action, bool flag."""
    obs = jnp.zeros((num_features,), jnp.float32)
    return Transition(
        obs=obs,
        action=jnp.zeros((), jnp.int32),
        reward=jnp.zeros((), jnp.float32),
        next_obs=obs,
        terminated=jnp.zeros((), bool),
    )


def make_buffer(capacity, sample_batch_size, min_size=1):
    """A uniform replay buffer holding the last `capacity` transitions.

    `sample` draws `sample_batch_size` stored transitions uniformly with replacement;
    `can_sample` is true once at least `min_size` (the DQN's `learning_starts`) are stored.
    """
    if capacity < 1 or sample_batch_size < 1 or min_size < 1:
        raise ValueError(
            "capacity, sample_batch_size and min_size must all be >= 1; got "
            f"{capacity}, {sample_batch_size}, {min_size}"
        )
    if min_size > capacity:
        raise ValueError(f"min_size={min_size} exceeds capacity={capacity}")

    def init(example):
        """Empty storage shaped like `example` (one unbatched transition)."""
        data = jax.tree.map(
            lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example
        )
        return BufferState(data=data, position=jnp.int32(0), size=jnp.int32(0))

    def add(state, transition):
        """Write one transition at the ring position, overwriting the oldest when full."""
        chex.assert_trees_all_equal_shapes(transition, jax.tree.map(lambda x: x[0], state.data))
        data = jax.tree.map(
            lambda store, x: store.at[state.position].set(x.astype(store.dtype)),
            state.data,
            transition,
        )
        return BufferState(
            data=data,
            position=(state.position + 1) % capacity,
            size=jnp.minimum(state.size + 1, capacity),
        )

    def sample(state, key):
        """A batch of stored transitions, uniform with replacement over the filled slots."""
        idx = jax.random.randint(key, (sample_batch_size,), 0, jnp.maximum(state.size, 1))
        return jax.tree.map(lambda store: store[idx], state.data)

    def can_sample(state):
        return state.size >= min_size

    return ReplayBuffer(init=init, add=add, sample=sample, can_sample=can_sample)
