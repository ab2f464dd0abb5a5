"""`otlpp policy-fidelity` without a server: bad input refused before anything starts, real
records pooled into a cell, and a library entry measured in the surrogate the same way."""

import json

import jax
import numpy as np
import pytest

import surrogate
from hfo_bridge import policy_fidelity
from otlpp_jax import cli, dqn, library, task, team_model
from surrogate import calibration, fidelity


@pytest.fixture(scope="module")
def counterpart_library(tmp_path_factory):
    """A tiny untrained library with the two counterpart entries."""
    config = dqn.DQNConfig(hidden_sizes=(16,), learning_starts=1, buffer_size=8)
    states = jax.numpy.zeros((4, task.NUM_FEATURES))
    lib = library.make(
        [dqn.init_params(jax.random.key(i), config) for i in range(2)],
        [team_model.fit(states, states)] * 2,
        ["agent2d", "helios"],
    )
    path = tmp_path_factory.mktemp("lib") / "library"
    library.save(path, lib, config)
    return path, lib


@pytest.mark.parametrize(
    "extra, message",
    [
        (["--entries", "gliders"], "--entries \\['gliders'\\] are not in the library"),
        (["--teammates", "aut"], "unknown teammate 'aut'"),
        (["--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["--identify-runs", "-1"], "--identify-runs must be >= 0, got -1"),
        ([], "is not a directory"),
    ],
)
def test_bad_input_is_refused_before_anything_starts(counterpart_library, tmp_path, extra, message):
    out = tmp_path / "pf"
    argv = ["policy-fidelity", "--hfo-root", str(tmp_path / "nohfo"), "--out", str(out)]
    argv += ["--library", str(counterpart_library[0]), *extra]
    with pytest.raises(SystemExit, match=f"otlpp policy-fidelity: .*{message}"):
        cli.main(argv)
    assert not out.exists()


def test_real_records_pool_into_a_cell():
    records = [
        {"status": "GOAL", "cycles": 50, "actions": [2] + [0] * 10, "end_ball": [49.0, 1.0]},
        {"status": "GOAL", "cycles": 70, "actions": [1, 1] + [0] * 9, "end_ball": [45.0, 0.0]},
        {
            "status": "CAPTURED_BY_DEFENSE",
            "cycles": 30,
            "actions": [0] * 10 + [4],
            "end_ball": [20.0, 3.0],
        },
        {
            "status": "OUT_OF_BOUNDS",
            "cycles": 90,
            "actions": [0] * 3 + [4] + [0] * 7,
            "end_ball": [35.0, 34.5],
        },
    ]
    cell = policy_fidelity.real_cell(records)
    assert cell["episodes"] == 4 and cell["goal"] == 0.5 and cell["captured"] == 0.25
    assert cell["cycles"] == 60.0
    assert cell["actions"]["SHOOT"] == pytest.approx(3 / 12)
    assert cell["actions"]["GO_AWAY_FROM_OPPONENT"] == pytest.approx(4 / 12)
    # zones: x < 30, 30-40, 40-47, > 47
    assert cell["end_zones"]["goal"] == [0.0, 0.0, 0.25, 0.25]
    assert cell["end_zones"]["captured"] == [0.25, 0.0, 0.0, 0.0]
    assert cell["end_zones"]["out_of_bounds"] == [0.0, 0.25, 0.0, 0.0]
    assert cell["ci95"]["goal"][0] < 0.5 < cell["ci95"]["goal"][1]


def test_surrogate_cells_play_the_entry_greedily(counterpart_library):
    """Each entry plays its greedy action: every env's first decision is `dqn.greedy` of
    its first observation, and every episode is counted once."""
    _, lib = counterpart_library
    cells = policy_fidelity.surrogate_cells(lib, ["helios"], ["base", "helios"], 64, seed=0)
    assert set(cells) == {("helios", "base"), ("helios", "helios")}
    for cell in cells.values():
        assert cell["episodes"] == 64
        assert sum(cell[o] for o in fidelity.OUTCOMES) == pytest.approx(1.0)
        assert sum(cell["actions"].values()) == pytest.approx(1.0)
        assert sum(sum(z) for z in cell["end_zones"].values()) == pytest.approx(1.0)
    # One step of play per env: its only action is the greedy action of its first state.
    envs, key = 8, jax.random.key(0)
    params = calibration.broadcast(surrogate.make("agent2d")[1], envs)
    ids = jax.numpy.arange(envs)
    totals = calibration.play(
        key, fidelity.ENV, params, policy_fidelity.greedy_policy, ids, 1, 1, lib.policy(1)
    )
    reset_keys = jax.vmap(jax.random.fold_in, in_axes=(None, 0))(jax.random.split(key)[0], ids)
    first, _ = jax.vmap(fidelity.ENV.reset)(reset_keys, params)
    want = np.eye(task.NUM_ACTIONS, dtype=int)[np.asarray(dqn.greedy(lib.policy(1), first))]
    np.testing.assert_array_equal(totals["actions"], want)


def test_the_library_run_that_made_the_library_is_recorded_and_printed(tmp_path):
    """library_run reads the `otlpp reproduce` config.json beside the library (none without
    one), and the fidelity page says how the library was learned from it."""
    from otlpp_jax.experiments import config as config_lib

    run = tmp_path / "run"
    (run / "library").mkdir(parents=True)
    assert policy_fidelity.library_run(run / "library") is None
    config = config_lib.resolve("tiny")
    (run / "config.json").write_text(json.dumps(config.to_json()))
    recorded = policy_fidelity.library_run(run / "library")
    assert recorded == {
        "preset": "tiny",
        "seed": config.seed,
        "library_timesteps": config.library_timesteps,
        "team_model_size": config.team_model_size,
        "hidden_sizes": list(config.dqn.hidden_sizes),
    }
    line = " ".join(fidelity.library_lines(recorded))
    assert (
        "`otlpp reproduce --preset tiny`" in line and f"{config.library_timesteps:,} steps" in line
    )
    assert fidelity.library_lines(None) == []
