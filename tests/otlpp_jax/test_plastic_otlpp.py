"""LearnAboutPriorTeammate, PLASTIC-Policy, OTLPP and greedy evaluation on the surrogate.

Compiling a program with the env step takes ~10-30 s on 2 loaded cores, so this module
compiles few: one LearnAboutPriorTeammate train (the DQN loop with recording; env params are
an argument, so one compile serves both teammates), one PLASTIC-Policy run, OTLPP single-seed
and vmapped over 2 seeds, and one evaluation. Everything else reuses those.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import surrogate
from otlpp_jax import dqn, loop, otlpp, plastic, team_model
from otlpp_jax import library as library_lib

# aut (a passer trailing the play) and gliders (a wide dribbler) put the teammate in clearly
# different places: measured over 8 streams of 400 steps, the pair's beliefs reach 0.97-0.99
# for the true style. agent2d and the earlier helios (before it fed forward runs) were the
# closest pair (0.53-0.83 after 400 steps), too close to identify within a few hundred steps.
STYLES = ("aut", "gliders")
LAPT_STEPS = 600
PROBE_STEPS = 900  # agent2d's chase rule made aut and gliders alike: 600 left aut at a mean .66
LEARN_STEPS = 160


def tree_equal(a, b):
    return all(
        bool(jnp.array_equal(x, y))
        for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True)
    )


@pytest.fixture(scope="module")
def env():
    return surrogate.make(STYLES[0])[0]


@pytest.fixture(scope="module")
def env_params():
    return {name: surrogate.make(name)[1] for name in STYLES}


@pytest.fixture(scope="module")
def lapt_config(small_config):
    return plastic.PriorTeammateConfig(dqn=small_config, total_timesteps=LAPT_STEPS)


@pytest.fixture(scope="module")
def lapt_train(lapt_config, env, env_params):
    return jax.jit(plastic.make_learn_about_prior_teammate(lapt_config, env, env_params[STYLES[0]]))


@pytest.fixture(scope="module")
def entries(lapt_config, lapt_train, env, env_params):
    return [
        plastic.learn_about_prior_teammate(
            jax.random.key(10 + i), lapt_config, env, env_params[name], train=lapt_train
        )
        for i, name in enumerate(STYLES)
    ]


@pytest.fixture(scope="module")
def library(entries):
    return library_lib.make([e.params for e in entries], [e.team_model for e in entries], STYLES)


PROBE_SEEDS = 8
DATA_BATCHES = 2  # team-model data: DATA_BATCHES x PROBE_SEEDS x PROBE_STEPS transitions


@pytest.fixture(scope="module")
def fixed_policy_library(library):
    """Both entries act with one fixed policy (all-zero weights: Q = 0, argmax = SHOOT, which
    without the ball goes to the ball), so probing visits the same kind of states whichever
    entry leads and the test isolates identification from the entries' policies. The team
    models are placeholders shaped like the fitted ones (one compile serves both), replaced
    by models fitted on this policy's play with each style (`style_library`)."""
    rows = np.zeros((DATA_BATCHES * PROBE_SEEDS * PROBE_STEPS, 12))
    placeholder = team_model.stack([team_model.fit(rows, rows)] * 2)
    zero = jax.tree.map(jnp.zeros_like, library.params)
    return dataclasses.replace(library, params=zero, team_models=placeholder)


@pytest.fixture(scope="module")
def plastic_run(small_config, env, env_params, library):
    """PLASTIC-Policy over PROBE_SEEDS vmapped seeds, recording (s, s'); one compile."""
    config = plastic.PlasticConfig(dqn=small_config, total_timesteps=PROBE_STEPS)
    run = plastic.make_plastic(config, env, env_params[STYLES[0]], library, record=True)
    return jax.jit(jax.vmap(run, in_axes=(0, None, None)))


@pytest.fixture(scope="module")
def style_library(plastic_run, env_params, fixed_policy_library):
    """Team models fitted on the fixed policy's play with each style (the library entries'
    data, recorded as LearnAboutPriorTeammate records it: s' is the true next state)."""
    models = []
    for i, name in enumerate(STYLES):
        keys = jax.random.split(jax.random.key(30 + i), DATA_BATCHES * PROBE_SEEDS)
        runs = [
            plastic_run(batch, env_params[name], fixed_policy_library).metrics
            for batch in keys.reshape(DATA_BATCHES, PROBE_SEEDS)
        ]
        states = np.concatenate([np.asarray(m.obs).reshape(-1, 12) for m in runs])
        next_states = np.concatenate([np.asarray(m.next_obs).reshape(-1, 12) for m in runs])
        models.append(team_model.fit(states, next_states))
    return dataclasses.replace(fixed_policy_library, team_models=team_model.stack(models))


@pytest.fixture(scope="module")
def otlpp_config(small_config):
    return otlpp.OTLPPConfig(
        dqn=small_config, total_timesteps=LEARN_STEPS, identify_games=2, frozen_layers=1
    )


@pytest.fixture(scope="module")
def otlpp_train(otlpp_config, env, env_params, library):
    return otlpp.make_train(otlpp_config, env, env_params[STYLES[0]], library)


@pytest.fixture(scope="module")
def otlpp_single(otlpp_train):
    return jax.jit(otlpp_train)


@pytest.fixture(scope="module")
def seed_keys():
    return jax.random.split(jax.random.key(7), 2)


@pytest.fixture(scope="module")
def otlpp_batch(otlpp_train, seed_keys, env_params, library):
    train = jax.jit(jax.vmap(otlpp_train, in_axes=(0, None, None)))
    return train(seed_keys, env_params[STYLES[0]], library)


# --- LearnAboutPriorTeammate ---------------------------------------------------------------


def test_learn_about_prior_teammate_records_true_next_states(lapt_train, env_params):
    out = lapt_train(jax.random.key(3), env_params[STYLES[0]])
    m = jax.tree.map(np.asarray, out.metrics)
    assert m.obs.shape == m.next_obs.shape == (LAPT_STEPS, 12)
    done = m.done[:-1]
    assert done.any() and (~done).any()
    # Within an episode s' is the next step's s; at its end s' is the final observation, not
    # the next episode's first.
    np.testing.assert_array_equal(m.next_obs[:-1][~done], m.obs[1:][~done])
    assert not np.any(np.all(m.next_obs[:-1][done] == m.obs[1:][done], axis=-1))
    # Learning starts at learning_starts (8) and happens every step after it.
    assert np.all(m.loss[:7] == 0.0) and np.all(m.loss[8:] > 0.0)
    assert int(out.train_state.update_step) == LAPT_STEPS - 7
    np.testing.assert_allclose(
        m.episode_return[m.done].sum(),
        m.reward.sum() - m.reward[np.arange(LAPT_STEPS) > np.flatnonzero(m.done)[-1]].sum(),
        rtol=1e-6,
    )


def test_learn_about_prior_teammate_fits_its_team_model(entries):
    for entry in entries:
        assert int(entry.team_model.size) == LAPT_STEPS
        assert entry.metrics.obs is None


# --- PLASTIC-Policy ----------------------------------------------------------------------


def test_plastic_converges_to_the_generating_style(plastic_run, env_params, style_library):
    for true_index, name in enumerate(STYLES):
        keys = jax.random.split(jax.random.key(40 + true_index), PROBE_SEEDS)
        out = plastic_run(keys, env_params[name], style_library)
        b = np.asarray(out.metrics.beliefs)  # (seeds, steps, entries)
        assert b.shape == (PROBE_SEEDS, PROBE_STEPS, 2)
        np.testing.assert_allclose(b.sum(axis=-1), 1.0, rtol=1e-5)
        # Within PROBE_STEPS steps (a few games) most seeds' beliefs pick the style (one
        # stream of a few games is noisy: the margin per step is small, see STYLES).
        final = b[:, -1, true_index]
        assert np.mean(final > 0.5) >= 0.75 and np.mean(final) > 0.75, (name, final)
        # The acting policy follows the beliefs: the argmax of the previous step's beliefs.
        policy = np.asarray(out.metrics.policy)
        np.testing.assert_array_equal(policy[:, 1:], np.argmax(b[:, :-1], axis=-1))


# --- OTLPP: the shared loop, vmapped over seeds -------------------------------------------


def test_otlpp_vmapped_seeds_equal_each_seed_alone(
    otlpp_single, otlpp_batch, seed_keys, library, env_params
):
    """Every action, reward, status, the chosen entry and the transfer are identical; the
    floats agree to float32 rounding (params, Adam moments, TD loss), because XLA's CPU
    kernels for a batched computation may round differently from the unbatched one. Beliefs
    get a wider bound: measured 1.2e-5 apart at the end of identification (a product over
    hundreds of steps; a near-tie in the nearest-neighbour search is the likely amplifier)."""
    for i in range(2):
        alone = otlpp_single(seed_keys[i], env_params[STYLES[0]], library)
        batched = jax.tree.map(lambda x, i=i: x[i], otlpp_batch)
        assert tree_equal(
            alone.identification.replace(beliefs=None),
            batched.identification.replace(beliefs=None),
        )
        np.testing.assert_allclose(
            alone.identification.beliefs, batched.identification.beliefs, rtol=0, atol=1e-4
        )
        assert tree_equal(alone.transferred_params, batched.transferred_params)
        assert tree_equal(alone.metrics.replace(loss=None), batched.metrics.replace(loss=None))
        for x, y in zip(
            jax.tree.leaves((alone.train_state, alone.metrics.loss)),
            jax.tree.leaves((batched.train_state, batched.metrics.loss)),
            strict=True,
        ):
            # atol: a parameter near zero drifts by up to 1.2e-6 of rounding over the
            # learning steps (measured with rcssserver collisions in the surrogate).
            np.testing.assert_allclose(x, y, rtol=1e-4, atol=5e-6)
    assert not tree_equal(otlpp_batch.metrics.reward[0], otlpp_batch.metrics.reward[1]), (
        "two seeds gave the same rewards"
    )


def test_otlpp_same_seed_same_result(otlpp_single, library, env_params):
    a = otlpp_single(jax.random.key(5), env_params[STYLES[0]], library)
    b = otlpp_single(jax.random.key(5), env_params[STYLES[0]], library)
    assert tree_equal(a, b)


def test_otlpp_identifies_then_transfers_then_learns(otlpp_batch, otlpp_config, library):
    ident = otlpp_batch.identification
    np.testing.assert_array_equal(ident.games, [2, 2])
    assert np.all(np.asarray(ident.steps) > 0)
    for seed in range(2):
        chosen = int(ident.policy[seed])
        assert chosen == int(np.argmax(ident.beliefs[seed]))
        transferred = jax.tree.map(lambda x, s=seed: x[s], otlpp_batch.transferred_params)
        # TransferKnowledge copies every layer of the chosen entry before learning starts...
        assert tree_equal(transferred, library.policy(chosen))
        final = jax.tree.map(lambda x, s=seed: x[s], otlpp_batch.train_state.params)
        # ...the frozen first layer stays bit-identical through learning, the others move.
        assert tree_equal(final[0], transferred[0])
        for layer in range(1, otlpp_config.dqn.num_layers):
            assert not bool(jnp.array_equal(final[layer]["kernel"], transferred[layer]["kernel"]))
    m = otlpp_batch.metrics
    assert m.reward.shape == (2, LEARN_STEPS)
    # The learning phase starts a fresh epsilon schedule and a fresh replay buffer.
    np.testing.assert_allclose(m.epsilon[:, 0], otlpp_config.dqn.start_e)
    assert np.all(m.loss[:, :7] == 0.0) and np.all(m.loss[:, 8:] > 0.0)
    assert np.all(np.asarray(m.policy) == -1)


# --- Greedy evaluation ---------------------------------------------------------------------


def test_evaluate_plays_exactly_the_requested_games(env, env_params, entries):
    evaluate = loop.make_evaluate(env, env_params[STYLES[0]], num_games=10, num_envs=4)
    result = evaluate(jax.random.key(0), entries[0].params)
    assert int(result.games) == 10
    assert 0 <= int(result.goals) <= 10
    assert float(result.goal_fraction) == pytest.approx(int(result.goals) / 10)
    assert int(result.steps) >= 10
    again = evaluate(jax.random.key(0), entries[0].params)
    assert tree_equal(result, again)


# --- Bad input -----------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("factory", "kwargs", "match"),
    [
        (otlpp.OTLPPConfig, {"identify_games": 0}, "identify_games"),
        (otlpp.OTLPPConfig, {"identify_games": 2.5}, "identify_games"),
        (otlpp.OTLPPConfig, {"eta": 0.0}, "eta"),
        (otlpp.OTLPPConfig, {"eta": 1.5}, "eta"),
        (otlpp.OTLPPConfig, {"sigma": 0.0}, "sigma"),
        (otlpp.OTLPPConfig, {"belief_threshold": 1.5}, "belief_threshold"),
        (otlpp.OTLPPConfig, {"num_layers": 5}, "num_layers"),
        (otlpp.OTLPPConfig, {"num_layers": 0}, "num_layers"),
        (otlpp.OTLPPConfig, {"num_layers": 2, "frozen_layers": 3}, "frozen_layers"),
        (otlpp.OTLPPConfig, {"dqn": dqn.DQNConfig(frozen_layers=1)}, "frozen_layers"),
        (otlpp.OTLPPConfig, {"total_timesteps": 0}, "total_timesteps"),
        (otlpp.OTLPPConfig, {"identify_max_steps": 0}, "identify_max_steps"),
        (otlpp.ScratchConfig, {"total_timesteps": -1}, "total_timesteps"),
        (otlpp.ScratchConfig, {"dqn": {"hidden_sizes": (8,)}}, "DQNConfig"),
        (plastic.PlasticConfig, {"eta": -0.1}, "eta"),
        (plastic.PlasticConfig, {"sigma": -4.0}, "sigma"),
        (plastic.PriorTeammateConfig, {"team_model_size": 0}, "team_model_size"),
    ],
)
def test_invalid_configs_raise(factory, kwargs, match):
    with pytest.raises(ValueError, match=match):
        factory(**kwargs)


def test_library_mismatches_raise_before_tracing(small_config, env, env_params, library):
    params = env_params[STYLES[0]]
    config = otlpp.OTLPPConfig(dqn=small_config, total_timesteps=10)
    rng = np.random.default_rng(0)
    wide = team_model.fit(rng.normal(size=(5, 13)), rng.normal(size=(5, 13)))
    wrong_features = dataclasses.replace(library, team_models=team_model.stack([wide, wide]))
    with pytest.raises(ValueError, match="13 features"):
        otlpp.make_train(config, env, params, wrong_features)
    empty = library_lib.Library(
        params=jax.tree.map(lambda x: x[:0], library.params),
        team_models=jax.tree.map(lambda x: x[:0], library.team_models),
        names=(),
    )
    with pytest.raises(ValueError, match="empty library"):
        otlpp.make_train(config, env, params, empty)
    with pytest.raises(ValueError, match="empty library"):
        plastic.make_plastic(plastic.PlasticConfig(dqn=small_config), env, params, empty)
    bigger = otlpp.OTLPPConfig(dqn=dataclasses.replace(small_config, hidden_sizes=(64, 32)))
    with pytest.raises(ValueError, match="layer 0"):
        otlpp.make_train(bigger, env, params, library)
    with pytest.raises(ValueError, match="prior"):
        otlpp.make_train(config, env, params, library, prior=jnp.ones(3) / 3)
    with pytest.raises(ValueError, match="library.Library"):
        plastic.make_plastic(plastic.PlasticConfig(dqn=small_config), env, params, {"x": 1})
