import dataclasses
import math

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import dqn, loop, replay, task


def random_batch(seed, config, terminated=False, lead=()):
    """A replay batch of NumPy noise (no PRNG kernels to compile), with optional seed axes."""
    rng = np.random.default_rng(seed)
    shape = (*lead, config.batch_size)
    return replay.Transition(
        obs=jnp.asarray(rng.normal(size=(*shape, config.num_features)), jnp.float32),
        action=jnp.asarray(rng.integers(0, config.num_actions, shape), jnp.int32),
        reward=jnp.asarray(rng.normal(size=shape), jnp.float32),
        next_obs=jnp.asarray(rng.normal(size=(*shape, config.num_features)), jnp.float32),
        terminated=jnp.full(shape, terminated),
    )


def test_paper_defaults():
    config = dqn.DQNConfig()
    assert config.layer_sizes == (task.NUM_FEATURES, 512, 512, 512, task.NUM_ACTIONS)
    assert (config.learning_rate, config.gamma, config.batch_size) == (2.5e-4, 0.995, 64)
    assert (config.buffer_size, config.learning_starts) == (250_000, 12_500)
    assert (config.start_e, config.end_e, config.exploration_steps) == (0.8, 0.05, 100_000)
    assert (config.target_network_frequency, config.train_frequency) == (500, 1)
    assert config.gradient_steps == 1
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.gamma = 0.9


def test_init_is_uniform_within_inverse_sqrt_fan_in(key):
    params = dqn.init_params(key, dqn.DQNConfig())
    for layer, fan_in in zip(params, dqn.DQNConfig().layer_sizes[:-1], strict=True):
        bound = 1 / math.sqrt(fan_in)
        for leaf in (layer["kernel"], layer["bias"]):
            assert float(jnp.max(jnp.abs(leaf))) <= bound
            # Uniform on [-b, b] has standard deviation b / sqrt(3).
            assert float(jnp.std(leaf)) == pytest.approx(bound / math.sqrt(3), rel=0.15)
    assert not np.array_equal(params[1]["kernel"], params[2]["kernel"])


class EpsilonTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_linear_schedule(self):
        config = dqn.DQNConfig()
        eps = self.variant(dqn.epsilon, static_argnums=1)
        for step, want in ((0, 0.8), (50_000, 0.425), (100_000, 0.05), (200_000, 0.05)):
            assert float(eps(step, config)) == pytest.approx(want, abs=1e-6)


def test_act_explores_at_the_epsilon_rate(small_config, key):
    params = dqn.init_params(key, small_config)
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(4000, small_config.num_features)))
    greedy = dqn.greedy(params, obs)
    assert greedy.shape == (4000,) and greedy.dtype == jnp.int32
    act = jax.jit(dqn.act)
    np.testing.assert_array_equal(act(key, params, obs, 0.0), greedy)
    explored = act(jax.random.fold_in(key, 1), params, obs, 0.5)
    # Random actions match the greedy one 1 time in 11: differ at rate 0.5 * 10 / 11.
    assert float(jnp.mean(explored != greedy)) == pytest.approx(0.5 * 10 / 11, abs=0.03)
    assert dqn.act(key, params, obs[0], 1.0).shape == ()


def test_terminal_does_not_bootstrap_truncated_does(small_config, key):
    params = dqn.init_params(key, small_config)
    target = dqn.init_params(jax.random.fold_in(key, 1), small_config)
    batch = random_batch(0, small_config, terminated=True)
    moved = batch.replace(next_obs=batch.next_obs + 3.0)
    loss = dqn.td_loss(params, target, batch, 0.9)
    assert float(dqn.td_loss(params, target, moved, 0.9)) == pytest.approx(float(loss))
    q = jnp.take_along_axis(dqn.q_values(params, batch.obs), batch.action[:, None], 1)[:, 0]
    assert float(loss) == pytest.approx(float(jnp.mean((batch.reward - q) ** 2)), rel=1e-5)
    truncated = batch.replace(terminated=jnp.zeros_like(batch.terminated))
    bootstrapped = dqn.td_loss(params, target, truncated, 0.9)
    assert float(bootstrapped) != pytest.approx(float(loss))
    assert float(dqn.td_loss(params, target, truncated.replace(next_obs=moved.next_obs), 0.9)) != (
        pytest.approx(float(bootstrapped))
    )


def test_target_syncs_only_every_500_updates(key):
    config = dqn.DQNConfig(hidden_sizes=(8,), batch_size=4, learning_rate=1e-2)
    batch = random_batch(0, config)

    def step(state, _):
        new, _ = dqn.update(state, batch, config)
        changed = jax.tree.reduce(
            jnp.logical_or,
            jax.tree.map(lambda a, b: jnp.any(a != b), new.target_params, state.target_params),
        )
        synced = jax.tree.reduce(
            jnp.logical_and,
            jax.tree.map(lambda a, b: jnp.all(a == b), new.target_params, new.params),
        )
        return new, (changed, synced)

    state, (changed, synced) = jax.jit(lambda s: jax.lax.scan(step, s, None, length=1001))(
        dqn.init(key, config)
    )
    assert np.flatnonzero(np.asarray(changed)).tolist() == [499, 999]
    assert bool(synced[499]) and bool(synced[999]) and not bool(synced[1000])
    assert int(state.update_step) == 1001


def test_vmapped_target_sync_is_per_seed(key):
    config = dqn.DQNConfig(hidden_sizes=(8,), batch_size=4, learning_rate=1e-2)
    batch = random_batch(0, config, lead=(2,))
    init = jax.vmap(dqn.init, in_axes=(0, None))
    states = jax.jit(init, static_argnums=1)(jax.random.split(key, 2), config)
    states = states.replace(update_step=jnp.asarray([0, 200], jnp.int32))
    update = jax.vmap(dqn.update, in_axes=(0, 0, None))

    def step(state, _):
        new, _ = update(state, batch, config)
        synced = jax.tree.map(
            lambda a, b: jnp.all(a == b, axis=range(1, a.ndim)), new.target_params, new.params
        )
        return new, jax.tree.reduce(jnp.logical_and, synced)

    _, synced = jax.jit(lambda s: jax.lax.scan(step, s, None, length=500))(states)
    np.testing.assert_array_equal(np.flatnonzero(synced[:, 0]), [499])
    np.testing.assert_array_equal(np.flatnonzero(synced[:, 1]), [299])


# A tiny deterministic MDP (2 states one-hot, 2 actions, gamma 0.9):
# s0 --a0--> s1 (r 0); s0 --a1--> end (r 1); s1 --a0--> end (r 2); s1 --a1--> s0 (r 0).
# V(s1) = 2, Q(s0, a0) = 1.8 > 1 so V(s0) = 1.8, Q(s1, a1) = 1.62.
MDP_Q = np.asarray([[1.8, 1.0], [2.0, 1.62]])


def test_learns_a_small_mdp_within_0_05(key):
    config = dqn.DQNConfig(
        hidden_sizes=(32, 32),
        num_features=2,
        num_actions=2,
        gamma=0.9,
        learning_rate=1e-3,
        batch_size=32,
        target_network_frequency=50,
    )
    eye = jnp.eye(2)
    transitions = replay.Transition(
        obs=eye[jnp.asarray([0, 0, 1, 1])],
        action=jnp.asarray([0, 1, 0, 1], jnp.int32),
        reward=jnp.asarray([0.0, 1.0, 2.0, 0.0]),
        next_obs=eye[jnp.asarray([1, 0, 0, 0])],
        terminated=jnp.asarray([False, True, True, False]),
    )
    buffer = replay.make_buffer(capacity=4, sample_batch_size=config.batch_size, min_size=4)
    memory = buffer.init(replay.example_transition(2))
    for i in range(4):
        memory = buffer.add(memory, jax.tree.map(lambda x, i=i: x[i], transitions))
    assert bool(buffer.can_sample(memory))

    def step(state, k):
        state, loss = dqn.update(state, buffer.sample(memory, k), config)
        return state, loss

    train = jax.jit(lambda s, ks: jax.lax.scan(step, s, ks))
    state, _ = train(dqn.init(key, config), jax.random.split(jax.random.fold_in(key, 7), 3000))
    np.testing.assert_allclose(dqn.q_values(state.params, eye), MDP_Q, atol=0.05)
    np.testing.assert_array_equal(dqn.greedy(state.params, eye), [0, 0])


def test_vmapped_update_matches_per_seed_updates(small_config, key):
    seeds = jax.random.split(key, 3)
    init = jax.jit(dqn.init, static_argnums=1)
    states = jax.jit(jax.vmap(init, in_axes=(0, None)), static_argnums=1)(seeds, small_config)
    batches = random_batch(1, small_config, lead=(3,))
    stacked, losses = jax.jit(jax.vmap(dqn.update, in_axes=(0, 0, None)), static_argnums=2)(
        states, batches, small_config
    )
    update = jax.jit(dqn.update, static_argnums=2)
    for i in range(3):
        one, loss = update(
            init(seeds[i], small_config), jax.tree.map(lambda x, i=i: x[i], batches), small_config
        )
        chex.assert_trees_all_close(
            jax.tree.map(lambda x, i=i: x[i], stacked), one, rtol=1e-5, atol=1e-7
        )
        assert float(losses[i]) == pytest.approx(float(loss), rel=1e-5)


def test_vmapped_forward_lowers_to_batched_dots(small_config, key):
    params = jax.eval_shape(
        jax.vmap(lambda k: dqn.init_params(k, small_config)), jax.random.split(key, 4)
    )
    obs = jax.ShapeDtypeStruct((4, 8, small_config.num_features), jnp.float32)
    hlo = jax.jit(jax.vmap(dqn.q_values)).lower(params, obs).as_text()
    assert hlo.count("dot_general") == small_config.num_layers
    assert "batching_dims = [0] x [0]" in hlo


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("gamma", 1.5),
        ("learning_rate", 0.0),
        ("learning_starts", 0),
        ("start_e", -0.1),
        ("gradient_steps", 0),
    ],
)
def test_bad_config_raises(field, value):
    with pytest.raises(ValueError, match=f"{field}={value}"):
        dqn.DQNConfig(**{field: value})


def test_learn_takes_gradient_steps_updates_when_its_gate_opens(small_config, key):
    """`loop.learn` (the surrogate's and the bridge's learning step) against a plain loop of
    `dqn.update` on the same batches: `gradient_steps` updates at a step that ends a
    `train_frequency` block with `learning_starts` stored, none (loss 0) otherwise."""
    config = dataclasses.replace(small_config, train_frequency=3, gradient_steps=3)
    buffer = loop.make_buffer(config)
    buffer_state = buffer.init(replay.example_transition(config.num_features))
    data = random_batch(0, config)
    for i in range(config.batch_size):
        buffer_state = buffer.add(buffer_state, jax.tree.map(lambda x, i=i: x[i], data))
    start = dqn.init(key, config)
    learn = jax.jit(loop.learn, static_argnames="config")
    for step in (5, 7):  # ends a block; does not
        state, loss = learn(start, buffer_state, jax.random.key(1), step, config)
        if (step + 1) % config.train_frequency:
            assert int(state.update_step) == 0 and float(loss) == 0.0
            continue
        want, losses = start, []
        for update_key in jax.random.split(jax.random.key(1), config.gradient_steps):
            want, one = dqn.update(want, buffer.sample(buffer_state, update_key), config)
            losses.append(float(one))
        assert int(state.update_step) == config.gradient_steps
        np.testing.assert_allclose(float(loss), np.mean(losses), rtol=1e-5)
        chex.assert_trees_all_close(state.params, want.params, rtol=1e-5, atol=1e-6)
    empty = buffer.init(replay.example_transition(config.num_features))
    state, loss = learn(start, empty, jax.random.key(1), 5, config)  # below learning_starts
    assert int(state.update_step) == 0 and float(loss) == 0.0
