import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import replay


def numbered(i):
    """A transition whose every field encodes the integer i."""
    return replay.Transition(
        obs=jnp.full((3,), i, jnp.float32),
        action=jnp.int32(i),
        reward=jnp.float32(i),
        next_obs=jnp.full((3,), i + 0.5, jnp.float32),
        terminated=jnp.bool_(i % 2),
    )


class RingBufferTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_ring_overwrites_oldest_and_samples_only_stored(self):
        buffer = replay.make_buffer(capacity=4, sample_batch_size=64, min_size=3)
        add = self.variant(buffer.add)
        state = buffer.init(replay.example_transition(3))
        for i in range(6):
            assert bool(buffer.can_sample(state)) == (i >= 3)
            state = add(state, numbered(i))
        assert int(state.size) == 4 and int(state.position) == 2
        np.testing.assert_array_equal(state.data.action, [4, 5, 2, 3])
        batch = self.variant(buffer.sample)(state, jax.random.key(0))
        chex.assert_shape(batch.obs, (64, 3))
        assert set(np.asarray(batch.action).tolist()) <= {2, 3, 4, 5}
        np.testing.assert_array_equal(batch.next_obs[:, 0], batch.action + 0.5)
        np.testing.assert_array_equal(batch.terminated, batch.action % 2 == 1)


def test_vmaps_over_seeds():
    buffer = replay.make_buffer(capacity=8, sample_batch_size=5)
    states = jax.vmap(lambda _: buffer.init(replay.example_transition(3)))(jnp.arange(2))
    add = jax.jit(jax.vmap(buffer.add))
    for i in range(3):
        states = add(states, jax.vmap(numbered)(jnp.asarray([i, 10 + i])))
    batch = jax.vmap(buffer.sample)(states, jax.random.split(jax.random.key(1), 2))
    assert set(np.asarray(batch.action[0]).tolist()) <= {0, 1, 2}
    assert set(np.asarray(batch.action[1]).tolist()) <= {10, 11, 12}


def test_bad_sizes_raise():
    with pytest.raises(ValueError, match="capacity"):
        replay.make_buffer(capacity=0, sample_batch_size=1)
    with pytest.raises(ValueError, match="min_size=10 exceeds capacity=4"):
        replay.make_buffer(capacity=4, sample_batch_size=1, min_size=10)
