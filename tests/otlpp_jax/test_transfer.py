import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import dqn, replay, transfer


def assert_layers_equal(a, b):
    jax.tree.map(np.testing.assert_array_equal, a, b)


@pytest.mark.parametrize("num_layers", [None, 1, 2])
def test_copies_exactly_the_chosen_layers(small_config, key, num_layers):
    source = dqn.init_params(jax.random.fold_in(key, 1), small_config)
    target = dqn.init_params(jax.random.fold_in(key, 2), small_config)
    out = transfer.transfer_knowledge(source, target, num_layers)
    k = small_config.num_layers if num_layers is None else num_layers
    assert len(out) == small_config.num_layers
    for i in range(small_config.num_layers):
        assert_layers_equal(out[i], source[i] if i < k else target[i])
        if i >= k:
            assert not np.array_equal(out[i]["kernel"], source[i]["kernel"])


def test_bad_num_layers_raise(small_config, key):
    params = dqn.init_params(key, small_config)
    with pytest.raises(ValueError, match=r"num_layers=4 is outside \[1, 3\]"):
        transfer.transfer_knowledge(params, params, 4)
    with pytest.raises(ValueError, match=r"num_layers=0 is outside \[1, 3\]"):
        transfer.transfer_knowledge(params, params, 0)
    with pytest.raises(ValueError, match=r"num_frozen=5 is outside"):
        transfer.freeze_mask(params, 5)
    bigger = dqn.init_params(key, dqn.DQNConfig(hidden_sizes=(32, 64), batch_size=8))
    with pytest.raises(ValueError, match="layer 1 shapes differ"):
        transfer.transfer_knowledge(bigger, params)
    with pytest.raises(ValueError, match="frozen_layers=4"):
        dqn.DQNConfig(hidden_sizes=(32, 32), frozen_layers=4)


def test_freeze_mask_marks_the_first_layers(small_config, key):
    mask = transfer.freeze_mask(dqn.init_params(key, small_config), 2)
    assert [layer["kernel"] for layer in mask] == [True, True, False]
    assert [layer["bias"] for layer in mask] == [True, True, False]


def test_frozen_layers_stay_bit_identical_while_others_move(small_config, key):
    config = dqn.DQNConfig(**{**small_config.__dict__, "frozen_layers": 2})
    source = dqn.init_params(jax.random.fold_in(key, 1), config)
    params = transfer.transfer_knowledge(source, dqn.init_params(key, config))
    state = dqn.init(key, config, params=params)
    rng = np.random.default_rng(3)
    batch = replay.Transition(
        obs=jnp.asarray(rng.normal(size=(8, config.num_features)), jnp.float32),
        action=jnp.asarray(rng.integers(0, config.num_actions, 8), jnp.int32),
        reward=jnp.asarray(rng.normal(size=8), jnp.float32),
        next_obs=jnp.asarray(rng.normal(size=(8, config.num_features)), jnp.float32),
        terminated=jnp.zeros(8, bool),
    )
    update = jax.jit(dqn.update, static_argnums=2)
    for _ in range(5):
        state, _ = update(state, batch, config)
    for i in range(2):
        assert_layers_equal(state.params[i], source[i])
    assert not np.array_equal(state.params[2]["kernel"], source[2]["kernel"])
    assert not np.array_equal(state.params[2]["bias"], source[2]["bias"])
