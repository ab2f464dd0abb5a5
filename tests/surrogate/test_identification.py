"""Offline identification (`surrogate.identification`): runs of games, the vmapped beliefs
against a plain loop of `beliefs.update_beliefs`, the surrogate's pairs, and a teammate the
surrogate itself played picked out of the five styles."""

import jax
import numpy as np
import pytest
import scipy.special

from hfo_bridge import calibrate
from otlpp_jax import beliefs, task, team_model
from surrogate import identification, styles
from surrogate.env import EnvParams

ENVS, STEPS = 8, 300  # small team models (about 2,300 pairs): one jit shape for the module


def test_runs_group_consecutive_episodes_and_drop_a_short_last_one():
    episodes = np.array([0, 0, 1, 2, 2, 2, 4, 5, 6])  # episode 3 had no in-trial pair
    np.testing.assert_array_equal(identification.runs(episodes, 3), [0, 0, 0, 0, 0, 0, 1, 1, -1])


def test_identify_matches_a_plain_loop_of_belief_updates():
    rng = np.random.default_rng(0)
    models = team_model.stack(
        [team_model.fit(*rng.uniform(-1, 1, (2, n, task.NUM_FEATURES))) for n in (30, 50, 40)]
    )
    states, next_states = rng.uniform(-1, 1, (2, 70, task.NUM_FEATURES)).astype(np.float32)
    episodes = np.repeat(np.arange(7), 10)
    final = identification.identify(models, states, next_states, episodes, games=3)
    assert final.shape == (2, 3)
    for run, rows in enumerate([range(0, 30), range(30, 60)]):
        want = beliefs.uniform(3)
        for i in rows:
            want = beliefs.update_beliefs(want, models, states[i], next_states[i])
        np.testing.assert_allclose(final[run], want, rtol=1e-4, atol=1e-7)


def test_run_margins_are_the_final_log_belief_ratios_of_a_plain_loop():
    """run_margins from `beliefs.log_factors` (the factors of `_log_factors`): each run's
    counterpart log belief minus its best rival's after a plain loop of update_beliefs from
    uniform beliefs (no belief near the floor here), over the run's pair count."""
    rng = np.random.default_rng(1)
    models = team_model.stack(
        [team_model.fit(*rng.uniform(-1, 1, (2, n, task.NUM_FEATURES))) for n in (30, 50, 40)]
    )
    states, next_states = rng.uniform(-1, 1, (2, 70, task.NUM_FEATURES)).astype(np.float32)
    episodes = np.repeat(np.arange(7), 10)
    factors = np.asarray(identification._log_factors(models, states, next_states), np.float64)
    margins = identification.run_margins(factors, 1, episodes, games=3)
    for run, rows in enumerate([range(0, 30), range(30, 60)]):
        final = beliefs.uniform(3)
        for i in rows:
            final = beliefs.update_beliefs(final, models, states[i], next_states[i])
        log_final = np.log(np.asarray(final, np.float64))
        want = (log_final[1] - max(log_final[0], log_final[2])) / len(rows)
        assert margins[run] == pytest.approx(want, abs=2e-6)


def test_prediction_errors_split_a_brute_force_nearest_neighbour():
    """`prediction_errors` against a plain loop: for each model and pair, the brute-force
    nearest recorded state, its teammate position's distance from the pair's and its
    recorded step's from the pair's step, in metres, averaged over the pairs."""
    rng = np.random.default_rng(2)
    recorded = [rng.uniform(-1, 1, (2, n, task.NUM_FEATURES)) for n in (30, 50, 40)]
    models = team_model.stack([team_model.fit(*pairs) for pairs in recorded])
    states, next_states = rng.uniform(-1, 1, (2, 70, task.NUM_FEATURES)).astype(np.float32)
    errors = identification.prediction_errors(models, states, next_states).mean(axis=0)
    position = np.asarray(task.teammate_position(states))
    step = np.asarray(task.teammate_position(next_states)) - position
    for m, (model_states, model_next) in enumerate(recorded):
        where, moves = [], []
        for i, state in enumerate(states):
            nearest = np.argmin(np.sum((model_states - state) ** 2, axis=1))
            there = np.asarray(task.teammate_position(model_states[nearest]))
            went = np.asarray(task.teammate_position(model_next[nearest])) - there
            where.append(np.linalg.norm(there - position[i]))
            moves.append(np.linalg.norm(went - step[i]))
        np.testing.assert_allclose(errors[m], [np.mean(where), np.mean(moves)], rtol=1e-4)


def test_identify_needs_one_whole_run():
    models = team_model.stack([team_model.fit(np.zeros((2, 12)), np.zeros((2, 12)))])
    with pytest.raises(ValueError, match="2 episodes hold no run of 25 games"):
        identification.identify(
            models, np.zeros((4, 12)), np.zeros((4, 12)), np.array([0, 0, 1, 1])
        )


@pytest.fixture(scope="module")
def surrogate_pairs():
    return identification.surrogate_pairs(
        jax.random.key(0), "scripted", list(styles.STYLES), ENVS, STEPS
    )


def test_surrogate_pairs_are_in_trial_steps_of_each_style(surrogate_pairs):
    """Each style records most of its steps (all but those that end a trial), its s' one
    step on from s (the teammate moves at most a few metres), and the styles play apart."""
    for name, (states, next_states) in surrogate_pairs.items():
        assert 0.8 * ENVS * STEPS < len(states) < ENVS * STEPS, name
        moved = task.teammate_position(next_states) - task.teammate_position(states)
        assert np.quantile(np.linalg.norm(moved, axis=1), 0.99) < 5.0, name
    means = np.array([s.mean(axis=0) for s, _ in surrogate_pairs.values()])
    assert np.ptp(means, axis=0).max() > 0.05


def test_a_surrogate_teammate_is_picked_out_of_the_five(surrogate_pairs, tmp_path):
    """Pairs of a surrogate style, written and read back as the transitions file, identify
    that style among the five, on fresh pairs: for the unfitted styles, which play apart
    (the fitted agent2d and helios are near each other: telling them apart takes more than
    these small models, test_fidelity's identification of the real teammates asks it)."""
    names, models = identification.team_models(jax.random.key(1), "scripted", None, ENVS, STEPS)
    for name in ("aut", "gliders", "receptivity"):
        states, next_states = surrogate_pairs[name]
        records = [
            {"transitions": {"states": s.tolist(), "next_states": n.tolist()}}
            for s, n in zip(np.array_split(states, 6), np.array_split(next_states, 6), strict=True)
        ]
        arrays = calibrate.transitions_arrays({("base", "scripted"): records})
        path = tmp_path / "t.npz"
        np.savez_compressed(path, meta=np.array('{"command": "test"}'), **arrays)
        meta, cells = identification.load(path)
        assert meta == {"command": "test", "still_pairs_left_out": {"base/scripted": 0}}
        final = identification.identify(models, *cells[("base", "scripted")], games=6)
        assert names[int(np.argmax(final[0]))] == name, (name, final)


def test_equal_models_keep_the_smallest_count_of_each_styles_own_pairs():
    """Each model holds a subset, as large as the smallest style's pairs, of its own rows
    (s and s' kept together), the same subset for the same key and count."""
    rng = np.random.default_rng(4)
    pairs = {
        name: tuple(rng.uniform(-1, 1, (2, n, task.NUM_FEATURES)).astype(np.float32))
        for name, n in (("a", 40), ("b", 25), ("c", 60))
    }
    models = identification.equal_models(pairs, ["a", "b", "c"], jax.random.key(0))
    assert [int(m.size) for m in models] == [25, 25, 25]
    for name, model in zip("abc", models, strict=True):
        states, next_states = pairs[name]
        rows = [int(np.flatnonzero((states == s).all(axis=1))[0]) for s in np.asarray(model.states)]
        assert len(set(rows)) == 25
        np.testing.assert_array_equal(np.asarray(model.next_states), next_states[rows])
    again = identification.equal_models(pairs, ["a", "b", "c"], jax.random.key(0))
    np.testing.assert_array_equal(again[2].next_states, models[2].next_states)


def test_load_leaves_out_the_pairs_in_which_nothing_moved(tmp_path):
    """A frozen step (s' equal to s in every feature, real HFO's DRIBBLE holding the ball with
    every player still) is left out and counted; a step that moved one feature is kept."""
    rng = np.random.default_rng(3)
    states = rng.uniform(-1, 1, (6, task.NUM_FEATURES)).astype(np.float32)
    next_states = states.copy()
    next_states[[0, 3], 4] += 0.01
    arrays = {"base/scripted/states": states, "base/scripted/next_states": next_states}
    arrays["base/scripted/episodes"] = np.array([0, 0, 0, 1, 1, 1], np.int32)
    path = tmp_path / "t.npz"
    np.savez_compressed(path, meta=np.array('{"command": "test"}'), **arrays)
    meta, cells = identification.load(path)
    assert meta["still_pairs_left_out"] == {"base/scripted": 4}
    kept_states, kept_next, episodes = cells[("base", "scripted")]
    np.testing.assert_array_equal(kept_states, states[[0, 3]])
    np.testing.assert_array_equal(kept_next, next_states[[0, 3]])
    np.testing.assert_array_equal(episodes, [0, 1])


def test_a_missing_transitions_file_names_the_command(tmp_path):
    with pytest.raises(FileNotFoundError, match="otlpp calibrate --transitions"):
        identification.load(tmp_path / "none.npz")


def test_surrogate_pairs_of_explicit_worlds_equal_the_default(surrogate_pairs):
    """`worlds` naming each style's default EnvParams plays the same episodes as the default
    (a fit's candidate goes through the same rollout)."""
    worlds = {n: EnvParams(style=styles.STYLES[n]) for n in styles.STYLES}
    again = identification.surrogate_pairs(
        jax.random.key(0), "scripted", list(styles.STYLES), ENVS, STEPS, worlds
    )
    for name, (states, next_states) in surrogate_pairs.items():
        np.testing.assert_array_equal(again[name][0], states, err_msg=name)
        np.testing.assert_array_equal(again[name][1], next_states, err_msg=name)


def test_counterpart_shares_pool_every_policy_of_a_teammate():
    result = {
        ("base", "scripted"): {"identified": ["agent2d", "helios"]},
        ("base", "passer"): {"identified": ["agent2d", "agent2d"]},
        ("helios", "scripted"): {"identified": ["aut", "helios", "helios", "helios"]},
    }
    assert identification.counterpart_shares(result) == {"base": 0.75, "helios": 0.75}


def test_margins_of_the_default_worlds_are_the_default_team_models(surrogate_pairs):
    """margins for one candidate playing the default styles: the run margins of the five
    default team models on `key`, padded to one shape, on fresh agent2d pairs standing in
    for real base's, and positive exactly where `measure` picks the counterpart."""
    episodes = np.arange(240) // 10
    cells = {("base", "scripted"): (*(a[:240] for a in surrogate_pairs["agent2d"]), episodes)}
    worlds = {n: EnvParams(style=styles.STYLES[n]) for n in styles.STYLES}
    key = jax.random.key(1)
    margins = identification.margins(cells, key, [worlds], ENVS, STEPS, games=4)
    names, models = identification.team_models(key, "scripted", None, ENVS, STEPS)
    factors = identification._log_factors(models, *cells[("base", "scripted")][:2])
    want = identification.run_margins(np.asarray(factors, np.float64), 0, episodes, games=4)
    assert names[0] == "agent2d" and want.shape == (6,)
    np.testing.assert_allclose(margins[("base", "scripted")], want[None], rtol=1e-5, atol=1e-7)
    picked = identification.measure(cells, key, 4, ENVS, STEPS, draws=1)[("base", "scripted")]
    np.testing.assert_array_equal(want > 0, np.array(picked["identified"]) == "agent2d")


def test_measure_pools_its_draws_of_the_team_models(surrogate_pairs):
    """measure with 2 draws: the picks of draw 0 (on `key`) then of draw 1 (on `key` folded
    with 1), each as one draw on its own key, and the share over all of them."""
    episodes = np.arange(240) // 10
    cells = {("base", "scripted"): (*(a[:240] for a in surrogate_pairs["aut"]), episodes)}
    key = jax.random.key(1)
    both = identification.measure(cells, key, 4, ENVS, STEPS, draws=2)[("base", "scripted")]
    alone = [
        identification.measure(cells, k, 4, ENVS, STEPS, draws=1)[("base", "scripted")]
        for k in (key, jax.random.fold_in(key, 1))
    ]
    assert both["identified"] == alone[0]["identified"] + alone[1]["identified"]
    np.testing.assert_allclose(both["beliefs"], alone[0]["beliefs"] + alone[1]["beliefs"])
    assert both["draws"] == 2 and len(both["identified"]) == 12
    assert both["counterpart_share"] == np.mean(np.array(both["identified"]) == "agent2d")


def test_ceiling_identifies_each_run_with_models_that_never_saw_it():
    """`ceiling` on two made-up teammates that see the same states every run and whose
    teammate drifts +x and -x: every run is picked by the models of the other half's runs,
    and each model's mean log factor equals a brute-force nearest neighbour over that half's
    pairs (every pair kept: size >= a half's). The same pairs under a second policy give the
    same answers for the real teammates' models."""
    rng = np.random.default_rng(5)
    episodes = np.repeat(np.arange(12), 6)  # 4 runs of 3 games, 18 pairs a run
    seen = rng.uniform(-0.8, 0.8, (18, task.NUM_FEATURES)).astype(np.float32)
    cells = {}
    for mate, drift in (("base", 0.02), ("helios", -0.02)):
        states = np.tile(seen, (4, 1))
        next_states = states.copy()
        next_states[:, task.TEAMMATE_XY_IN_STATE[0]] += drift
        cells[(mate, "scripted")] = cells[(mate, "passer")] = (states, next_states, episodes)
    models = identification.style_models(jax.random.key(0), ["scripted", "passer"], 1, ENVS, STEPS)
    result = identification.ceiling(cells, jax.random.key(0), 10_000, 3, models=models)
    names, styled = models["scripted"][0]
    run = identification.runs(episodes, 3)
    for mate in ("base", "helios"):
        row = result[(mate, "scripted")]
        assert row["identified"] == [mate] * 4
        other = result[(mate, "passer")]
        assert other["identified"] == [mate] * 4
        for model in ("real base", "real helios"):
            assert other["factors"][model] == pytest.approx(row["factors"][model], abs=1e-6)
        assert row["model_pairs"] == 36  # every pair of a half's two runs
        states, next_states, _ = cells[(mate, "scripted")]
        want = {}
        for model in ("base", "helios"):
            total = 0.0
            for half in (0, 1):
                train_s, train_next = (a[run % 2 == half] for a in cells[(model, "scripted")][:2])
                for s, s_next in zip(
                    states[run % 2 != half], next_states[run % 2 != half], strict=True
                ):
                    nearest = np.argmin(np.sum((train_s - s) ** 2, axis=1))
                    d = np.asarray(
                        task.teammate_position(s_next) - task.teammate_position(train_next[nearest])
                    )
                    prob = np.prod(scipy.special.erfc(np.abs(d) / (beliefs.SIGMA * np.sqrt(2))))
                    total += np.log((1 - beliefs.ETA) + beliefs.ETA * prob)
            want["real " + model] = total / len(states)
        for model, value in want.items():
            assert row["factors"][model] == pytest.approx(value, abs=1e-5), (mate, model)
        assert row["factors"]["real " + mate] > max(
            v for k, v in want.items() if k != "real " + mate
        )
        factors = np.asarray(identification._log_factors(styled, states, next_states))
        for i, name in enumerate(names):
            assert row["factors"][name] == pytest.approx(factors[:, i].mean(), abs=1e-5)
        # Every state recurs in the other half's runs: the nearest recorded teammate stands
        # where the pair's does, and only the other teammate's drift (0.04 of x's span of 2,
        # in metres) is an error of its step.
        drift = 0.04 * (task.X_RANGE[1] - task.X_RANGE[0]) / 2
        other = "real " + ("helios" if mate == "base" else "base")
        np.testing.assert_allclose(row["errors"]["real " + mate], [0.0, 0.0], atol=1e-4)
        np.testing.assert_allclose(row["errors"][other], [0.0, drift], atol=1e-3)
        errors = identification.prediction_errors(styled, states, next_states).mean(axis=0)
        for i, name in enumerate(names):
            np.testing.assert_allclose(row["errors"][name], errors[i], rtol=1e-5)
