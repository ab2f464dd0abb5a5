import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from otlpp_jax import task, team_model


class ProbFromNoiseTest(chex.TestCase):
    @chex.variants(with_jit=True, without_jit=True)
    def test_matches_scipy_definition(self):
        delta = np.linspace(-20.0, 20.0, 401)
        for sigma in (0.5, 4.0):
            expected = 1.0 - 2.0 * np.abs(scipy.stats.norm.cdf(delta, scale=sigma) - 0.5)
            got = self.variant(team_model.prob_from_noise)(jnp.asarray(delta), sigma)
            np.testing.assert_allclose(got, expected, rtol=1e-5, atol=1e-6)

    def test_is_one_at_zero_and_positive_far_out(self):
        np.testing.assert_allclose(team_model.prob_from_noise(0.0, 4.0), 1.0)
        far = team_model.prob_from_noise(40.0, 4.0)
        assert 0.0 < float(far) < 1e-20


def brute_force_nearest(states, query):
    return int(np.argmin(np.linalg.norm(states.astype(np.float64) - query, axis=1)))


def test_nearest_matches_brute_force(random_transitions, np_rng):
    states, next_states = random_transitions(np_rng, 2000, (0.0, 0.0))
    model = team_model.fit(states, next_states)
    nearest = jax.jit(team_model.nearest)
    for query in np_rng.uniform(-1, 1, (20, task.NUM_FEATURES)).astype(np.float32):
        got = int(nearest(model, query))
        want = brute_force_nearest(states, query)
        d_got = np.linalg.norm(states[got] - query)
        d_want = np.linalg.norm(states[want] - query)
        assert got == want or np.isclose(d_got, d_want, rtol=1e-5), (got, want)


def test_nearest_on_a_recorded_state_is_itself(random_transitions, np_rng):
    states, next_states = random_transitions(np_rng, 300, (0.0, 0.0))
    model = team_model.fit(states, next_states)
    for i in (0, 17, 299):
        assert int(team_model.nearest(model, states[i])) == i
        np.testing.assert_array_equal(team_model.predict(model, states[i]), next_states[i])


def test_nearest_among_equal_states_is_the_first_recorded(random_transitions, np_rng):
    """A state recorded several times (a teammate standing still) resolves to its first copy,
    as NumPy's argmin does, alone and vmapped over a stacked library."""
    states, next_states = random_transitions(np_rng, 50, (0.0, 0.0))
    states[[9, 23, 41]] = states[30]
    model = team_model.fit(states, next_states)
    assert int(team_model.nearest(model, states[30])) == 9
    library = team_model.stack([model, team_model.fit(states[::-1].copy(), next_states)])
    found = jax.vmap(team_model.nearest, in_axes=(0, None))(library, states[30])
    np.testing.assert_array_equal(found, [9, 49 - 41])


def test_transition_probability_uses_teammate_metres(random_transitions, np_rng):
    states, next_states = random_transitions(np_rng, 50, (0.05, -0.05))
    model = team_model.fit(states, next_states)
    s, s_next = states[3], next_states[3].copy()
    assert float(team_model.transition_probability(model, s, s_next, 4.0)) == pytest.approx(1.0)
    # Features other than the teammate's x, y do not matter.
    other = s_next.copy()
    other[0] += 0.5
    assert float(team_model.transition_probability(model, s, other, 4.0)) == pytest.approx(1.0)
    # A teammate-x offset of 0.1 normalised units is 0.1 * (x range) / 2 metres.
    s_next[task.TEAMMATE_XY_IN_STATE[0]] += 0.1
    metres = 0.1 * (task.X_RANGE[1] - task.X_RANGE[0]) / 2
    expected = 1.0 - 2.0 * abs(scipy.stats.norm.cdf(metres, scale=4.0) - 0.5)
    got = float(team_model.transition_probability(model, s, s_next, 4.0))
    assert got == pytest.approx(expected, rel=1e-4)


def test_fit_bounds_size_with_a_key(random_transitions, np_rng, key):
    states, next_states = random_transitions(np_rng, 100, (0.0, 0.0))
    model = team_model.fit(states, next_states, max_size=30, key=key)
    assert model.states.shape == (30, task.NUM_FEATURES)
    rows = {tuple(r) for r in states.tolist()}
    assert all(tuple(r) in rows for r in np.asarray(model.states).tolist())
    assert len({tuple(r) for r in np.asarray(model.states).tolist()}) == 30
    assert team_model.fit(states, next_states, max_size=100).states.shape[0] == 100
    with pytest.raises(ValueError, match="PRNG key"):
        team_model.fit(states, next_states, max_size=30)


def test_stack_pads_and_padding_is_never_nearest(random_transitions, np_rng):
    small = team_model.fit(*random_transitions(np_rng, 5, (0.0, 0.0)))
    big = team_model.fit(*random_transitions(np_rng, 12, (0.0, 0.0)))
    library = team_model.stack([small, big])
    chex.assert_shape(library.states_t, (2, task.NUM_FEATURES, 12))
    np.testing.assert_array_equal(library.size, [5, 12])
    # A query at the origin is closest to the zero-filled padding rows, which must be skipped.
    index = jax.vmap(team_model.nearest, in_axes=(0, None))(library, jnp.zeros(task.NUM_FEATURES))
    assert int(index[0]) < 5


def test_stack_pads_to_a_given_row_count_and_refuses_fewer(random_transitions, np_rng):
    small = team_model.fit(*random_transitions(np_rng, 5, (0.0, 0.0)))
    big = team_model.fit(*random_transitions(np_rng, 12, (0.0, 0.0)))
    library = team_model.stack([small, big], rows=20)
    chex.assert_shape(library.next_states, (2, 20, task.NUM_FEATURES))
    np.testing.assert_array_equal(library.size, [5, 12])
    state = np_rng.uniform(-1, 1, task.NUM_FEATURES).astype(np.float32)
    index = jax.vmap(team_model.nearest, in_axes=(0, None))(library, state)
    np.testing.assert_array_equal(index, [team_model.nearest(m, state) for m in (small, big)])
    with pytest.raises(ValueError, match="rows=11 is fewer than the largest model's 12"):
        team_model.stack([small, big], rows=11)


def test_bad_inputs_raise(random_transitions, np_rng):
    states, next_states = random_transitions(np_rng, 10, (0.0, 0.0))
    with pytest.raises(ValueError, match="shape"):
        team_model.fit(states, next_states[:, :5])
    with pytest.raises(ValueError, match="0 transitions"):
        team_model.fit(states[:0], next_states[:0])
    with pytest.raises(ValueError, match="max_size"):
        team_model.fit(states, next_states, max_size=0)
    with pytest.raises(ValueError, match="empty list"):
        team_model.stack([])
    with pytest.raises(ValueError, match="feature count"):
        team_model.stack(
            [team_model.fit(states, next_states), team_model.fit(states[:, :5], next_states[:, :5])]
        )
