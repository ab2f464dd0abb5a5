import json
import pathlib
import shutil

import jax
import numpy as np
import pytest

from otlpp_jax import beliefs, dqn, library, task, team_model


@pytest.fixture(scope="module")
def saved(tmp_path_factory, small_config, random_transitions):
    rng = np.random.default_rng(5)
    params = [dqn.init_params(jax.random.key(i), small_config) for i in range(2)]
    models = [team_model.fit(*random_transitions(rng, n, (0.1, 0.0))) for n in (20, 30)]
    lib = library.make(params, models, ["agent2d", "helios"])
    directory = tmp_path_factory.mktemp("library")
    library.save(directory, lib, small_config)
    return directory, lib


def test_reloaded_library_acts_identically(saved, small_config, np_rng):
    directory, lib = saved
    loaded, config = library.load(directory, small_config)
    assert config == small_config and loaded.names == ("agent2d", "helios")
    jax.tree.map(np.testing.assert_array_equal, loaded.params, lib.params)
    jax.tree.map(np.testing.assert_array_equal, loaded.team_models, lib.team_models)
    obs = np_rng.uniform(-1, 1, (50, task.NUM_FEATURES)).astype(np.float32)
    for i in range(len(lib)):
        np.testing.assert_array_equal(
            dqn.greedy(loaded.policy(i), obs), dqn.greedy(lib.policy(i), obs)
        )
    b_loaded = beliefs.update_beliefs(beliefs.uniform(2), loaded.team_models, obs[0], obs[1])
    b_saved = beliefs.update_beliefs(beliefs.uniform(2), lib.team_models, obs[0], obs[1])
    np.testing.assert_array_equal(b_loaded, b_saved)


def test_mismatched_config_raises(saved, small_config):
    directory, _ = saved
    other = dqn.DQNConfig(**{**small_config.__dict__, "num_actions": 5})
    with pytest.raises(ValueError, match="num_actions=11 but the config has num_actions=5"):
        library.load(directory, other)


def _copy(src, dst):
    shutil.copytree(src, dst)
    return dst


# A restore of truncated files fails while tensorstore's other reads are in flight; they then
# notify the event loop orbax has closed (its fault, not ours: the ValueError is raised first).
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_damaged_or_foreign_checkpoints_raise(saved, tmp_path):
    directory, _ = saved
    damaged = _copy(directory, tmp_path / "damaged")
    data_files = [f for f in (damaged / "0" / "state").rglob("d/*") if f.is_file()]
    assert data_files
    for f in data_files:
        f.write_bytes(f.read_bytes()[: f.stat().st_size // 2])
    with pytest.raises(ValueError, match="damaged or unreadable"):
        library.load(damaged)
    old = _copy(directory, tmp_path / "old")
    meta_file = old / "0" / "meta" / "metadata"
    meta = json.loads(meta_file.read_text())
    meta["format_version"] = 99
    meta_file.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="format version 99"):
        library.load(old)
    with pytest.raises(ValueError, match="no library checkpoint"):
        library.load(pathlib.Path(tmp_path / "missing"))


def test_make_checks_lengths(small_config):
    with pytest.raises(ValueError, match="same positive number"):
        library.make([dqn.init_params(jax.random.key(0), small_config)], [], ["a"])
