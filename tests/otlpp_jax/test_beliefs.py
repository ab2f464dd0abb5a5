import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.stats

from otlpp_jax import beliefs, task, team_model


def reference_update(behavior_distr, library_rows, s, s_next, eta, sigma):
    """Fig. 1 UpdateBeliefs as a plain loop, in float64, with a brute-force nearest neighbour."""

    def metres(state):
        return np.asarray(task.teammate_position(np.asarray(state, np.float64)), np.float64)

    out = list(behavior_distr)
    for m, (states, next_states) in enumerate(library_rows):
        nearest = int(np.argmin(np.linalg.norm(states.astype(np.float64) - s, axis=1)))
        delta = metres(s_next) - metres(next_states[nearest])
        prob = math.prod(1.0 - 2.0 * abs(scipy.stats.norm.cdf(d, scale=sigma) - 0.5) for d in delta)
        loss = 1.0 - prob
        out[m] = out[m] * (1.0 - eta * loss)
    total = sum(out)
    return [b / total for b in out]


def test_matches_the_pseudocode_loop(random_transitions, np_rng):
    rows = [
        random_transitions(np_rng, n, d) for n, d in ((40, (0.1, 0)), (55, (0, -0.1)), (30, (0, 0)))
    ]
    library = team_model.stack([team_model.fit(*r) for r in rows])
    got = beliefs.uniform(3)
    want = [1 / 3] * 3
    probe_states, probe_next = random_transitions(np_rng, 40, (0.05, -0.05))
    for s, s_next in zip(probe_states, probe_next, strict=True):
        got = beliefs.update_beliefs(got, library, s, s_next, eta=0.3, sigma=4.0)
        want = reference_update(want, rows, s, s_next, 0.3, 4.0)
        np.testing.assert_allclose(got, want, rtol=2e-4)
    assert abs(float(jnp.sum(got)) - 1.0) < 1e-5


def test_converges_to_the_generating_style(two_style_library, random_transitions, np_rng):
    drifts, library = two_style_library
    for true_style, drift in enumerate(drifts):
        b = beliefs.uniform(2)
        states, next_states = random_transitions(np_rng, 200, drift)
        for s, s_next in zip(states, next_states, strict=True):
            b = beliefs.update_beliefs(b, library, s, s_next)
        assert int(beliefs.select_policy(b)) == true_style
        assert float(b[true_style]) > 0.99


def test_long_runs_stay_finite_and_positive(two_style_library, random_transitions, np_rng):
    _, library = two_style_library
    s, _ = random_transitions(np_rng, 1, (0.0, 0.0))
    far = s[0].copy()
    far[list(task.TEAMMATE_XY_IN_STATE)] = [1.0, -1.0]  # metres away from any prediction

    def step(b, _):
        b = beliefs.update_beliefs(b, library, s[0], far, eta=1.0, sigma=0.5)
        return b, None

    out, _ = jax.lax.scan(step, jnp.asarray([0.999, 0.001]), None, length=5000)
    assert np.all(np.isfinite(out)) and np.all(out > 0)
    assert float(jnp.sum(out)) == pytest.approx(1.0, abs=1e-5)


def test_select_policy_is_argmax():
    assert int(beliefs.select_policy(jnp.asarray([0.1, 0.6, 0.3]))) == 1
    np.testing.assert_allclose(beliefs.uniform(4), [0.25] * 4)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"eta": 0.0}, r"eta=0.0 is outside \(0, 1\]"),
        ({"eta": 1.5}, r"eta=1.5 is outside \(0, 1\]"),
        ({"sigma": 0.0}, r"sigma=0.0 must be > 0"),
        ({"sigma": -4.0}, r"sigma=-4.0 must be > 0"),
    ],
)
def test_bad_parameters_raise(two_style_library, kwargs, match):
    _, library = two_style_library
    s = jnp.zeros(task.NUM_FEATURES)
    with pytest.raises(ValueError, match=match):
        beliefs.update_beliefs(beliefs.uniform(2), library, s, s, **kwargs)


def test_bad_shapes_raise(two_style_library, random_transitions, np_rng):
    _, library = two_style_library
    s = jnp.zeros(task.NUM_FEATURES)
    with pytest.raises(ValueError, match=r"state shape \(11,\)"):
        beliefs.update_beliefs(beliefs.uniform(2), library, s[:11], s)
    with pytest.raises(ValueError, match=r"next_state shape"):
        beliefs.update_beliefs(beliefs.uniform(2), library, s, s[None])
    with pytest.raises(ValueError, match=r"beliefs shape \(3,\)"):
        beliefs.update_beliefs(beliefs.uniform(3), library, s, s)
    single = team_model.fit(*random_transitions(np_rng, 5, (0.0, 0.0)))
    with pytest.raises(ValueError, match="stacked library"):
        beliefs.update_beliefs(beliefs.uniform(1), single, s, s)
    empty = jax.tree.map(lambda x: x[:0], library)
    with pytest.raises(ValueError, match="empty library"):
        beliefs.update_beliefs(jnp.zeros(0), empty, s, s)
    with pytest.raises(ValueError, match="num_models"):
        beliefs.uniform(0)
