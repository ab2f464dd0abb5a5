import dataclasses
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import checkpoint, dqn, replay


@pytest.fixture(scope="module")
def config(small_config):
    """small_config with a target sync every 3 updates, so target and online params differ."""
    return dataclasses.replace(small_config, target_network_frequency=3)


def _batch(rng, config, shape=()):
    shape = (*shape, config.batch_size)
    return replay.Transition(
        obs=jnp.asarray(rng.normal(size=(*shape, config.num_features)), jnp.float32),
        action=jnp.asarray(rng.integers(0, config.num_actions, shape), jnp.int32),
        reward=jnp.asarray(rng.normal(size=shape), jnp.float32),
        next_obs=jnp.asarray(rng.normal(size=(*shape, config.num_features)), jnp.float32),
        terminated=jnp.asarray(rng.random(shape) < 0.2),
    )


def _train(state, config, batches, update=None):
    update = jax.jit(dqn.update, static_argnums=2) if update is None else update
    losses = []
    for batch in batches:
        state, loss = update(state, batch, config)
        losses.append(loss)
    return state, np.asarray(losses)


def _assert_identical(a, b):
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        assert x.dtype == y.dtype and x.shape == y.shape
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.fixture(scope="module")
def trained(config):
    rng = np.random.default_rng(3)
    state = dqn.init(jax.random.key(1), config)
    state, _ = _train(state, config, [_batch(rng, config) for _ in range(5)])
    return state


@pytest.fixture(scope="module")
def saved(tmp_path_factory, trained, config):
    directory = tmp_path_factory.mktemp("train_state")
    checkpoint.save(directory, trained, config, 5, extra_meta={"run": "test", "env_steps": 40})
    return directory


def test_reloaded_state_is_identical_and_trains_identically(saved, trained, config):
    loaded, meta = checkpoint.load(saved, config)
    assert isinstance(loaded, dqn.TrainState) and int(loaded.update_step) == 5
    _assert_identical(loaded, trained)
    # Training went past a target sync (every 3 updates), and online moved on after it.
    assert not np.array_equal(loaded.params[0]["kernel"], loaded.target_params[0]["kernel"])
    assert meta["step"] == 5 and meta["extra"] == {"run": "test", "env_steps": 40}
    assert meta["format_version"] == checkpoint.FORMAT_VERSION
    assert checkpoint.config_from_meta(meta) == config
    batches = [_batch(np.random.default_rng(4), config) for _ in range(4)]
    cont_loaded, losses_loaded = _train(loaded, config, batches)
    cont_original, losses_original = _train(trained, config, batches)
    np.testing.assert_array_equal(losses_loaded, losses_original)
    _assert_identical(cont_loaded, cont_original)


def test_latest_step_by_default_and_explicit_steps(tmp_path, trained, config):
    states = {
        step: trained.replace(update_step=jnp.int32(step)) for step in (1, 4, 2)
    }  # step 2 is written after 4: an older step is still saved, not skipped
    for step, state in states.items():
        checkpoint.save(tmp_path, state, config, step)
    loaded, meta = checkpoint.load(tmp_path, config)
    assert meta["step"] == 4 and int(loaded.update_step) == 4
    for step in states:
        loaded, meta = checkpoint.load(tmp_path, config, step=step)
        assert meta["step"] == step
        _assert_identical(loaded, states[step])


def test_existing_step_is_not_overwritten_unless_asked(tmp_path, trained, config):
    checkpoint.save(tmp_path, trained, config, 0)
    other = dqn.init(jax.random.key(9), config)
    with pytest.raises(
        ValueError, match="train state checkpoint 0 already exists under .*overwrite"
    ):
        checkpoint.save(tmp_path, other, config, 0)
    _assert_identical(checkpoint.load(tmp_path, config)[0], trained)
    checkpoint.save(tmp_path, other, config, 0, overwrite=True)
    _assert_identical(checkpoint.load(tmp_path, config)[0], other)


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        (
            "hidden_sizes",
            (64, 32),
            r"hidden_sizes=\(32, 32\) but the config has hidden_sizes=\(64, 32\)",
        ),
        ("num_actions", 5, "num_actions=11 but the config has num_actions=5"),
        ("num_features", 10, "num_features=12 but the config has num_features=10"),
        ("frozen_layers", 1, "frozen_layers=0 but the config has frozen_layers=1"),
    ],
)
def test_mismatched_config_raises(saved, config, field, value, message):
    other = dataclasses.replace(config, **{field: value})
    with pytest.raises(ValueError, match=f"train state at {saved} has {message}"):
        checkpoint.load(saved, other)


def test_missing_directory_or_step_raises(saved, tmp_path, config):
    missing = tmp_path / "missing"
    with pytest.raises(ValueError, match=f"no train state checkpoint directory at {missing}"):
        checkpoint.load(missing, config)
    with pytest.raises(ValueError, match=f"no train state checkpoint under {tmp_path}"):
        checkpoint.load(tmp_path, config)
    with pytest.raises(
        ValueError, match=rf"no train state checkpoint 7 under {saved} \(steps \[5\]\)"
    ):
        checkpoint.load(saved, config, step=7)


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


# A restore of truncated files fails while tensorstore's other reads are in flight; they then
# notify the event loop orbax has closed (its fault, not ours: the ValueError is raised first).
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_damaged_checkpoints_raise_value_error(saved, tmp_path, config):
    truncated = _copy(saved, tmp_path / "truncated")
    data_files = [f for f in (truncated / "5" / "state").rglob("d/*") if f.is_file()]
    assert data_files
    for f in data_files:
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    no_state = _copy(saved, tmp_path / "no_state")
    shutil.rmtree(no_state / "5" / "state")
    bad_meta = _copy(saved, tmp_path / "bad_meta")
    meta_file = bad_meta / "5" / "meta" / "metadata"
    meta = json.loads(meta_file.read_text())
    del meta["batch_shape"]
    meta_file.write_text(json.dumps(meta))
    garbled_meta = _copy(saved, tmp_path / "garbled_meta")
    (garbled_meta / "5" / "meta" / "metadata").write_text("{not json")
    for damaged in (truncated, no_state, bad_meta, garbled_meta):
        with pytest.raises(
            ValueError, match=f"damaged or unreadable train state checkpoint at {damaged}"
        ):
            checkpoint.load(damaged, config)
    old = _copy(saved, tmp_path / "old")
    meta_file = old / "5" / "meta" / "metadata"
    meta = json.loads(meta_file.read_text())
    meta["format_version"] = 99
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="format version 99; this code reads 1"):
        checkpoint.load(old, config)


def test_save_checks_state_step_and_meta(tmp_path, trained, config):
    other = dataclasses.replace(config, hidden_sizes=(32, 16))
    with pytest.raises(
        ValueError, match=r"params\[1\]\['bias'\] is float32\[32\] but .* expects float32\[16\]"
    ):
        checkpoint.save(tmp_path, trained, other, 0)
    with pytest.raises(ValueError, match="structure does not match"):
        checkpoint.save(tmp_path, trained, dataclasses.replace(config, frozen_layers=1), 0)
    with pytest.raises(ValueError, match="non-negative int"):
        checkpoint.save(tmp_path, trained, config, -1)
    with pytest.raises(ValueError, match="extra_meta is not JSON"):
        checkpoint.save(tmp_path, trained, config, 0, extra_meta={"array": np.zeros(2)})
    assert not list(tmp_path.iterdir())


def test_seed_stacked_frozen_state_round_trips(tmp_path, config):
    config = dataclasses.replace(config, frozen_layers=1)
    states = jax.vmap(lambda k: dqn.init(k, config))(jax.random.split(jax.random.key(2), 3))
    update = jax.jit(jax.vmap(dqn.update, in_axes=(0, 0, None)), static_argnums=2)
    rng = np.random.default_rng(6)
    states, _ = _train(states, config, [_batch(rng, config, (3,)) for _ in range(2)], update)
    checkpoint.save(tmp_path, states, config, 2)
    loaded, meta = checkpoint.load(tmp_path, config)
    assert meta["batch_shape"] == [3]
    _assert_identical(loaded, states)
