"""Teammate styles: the five named ones play measurably differently; random ones are valid."""

import itertools

import jax
import numpy as np

import surrogate
from otlpp_jax import task
from surrogate import fidelity, styles

SEPARATION = 3.0  # every pair of styles differs by this many standard errors of the difference
MIN_DISTANCE_M = 2.0
# agent2d and helios are fitted to real base and real helios (both agent2d's code), which play
# alike: how far apart those two are is real HFO's to say (test_fidelity), not this check's.
FITTED_PAIR = frozenset(fidelity.COUNTERPARTS.values())


def _descriptor(run, style_of_env, num_styles):
    """Per style, where the teammate goes (metres): its offset from the ball while the agent
    has the ball (support depth, width away from the ball's side), its offset from the ball
    over all play, and where it takes the ball when it has it (the medians of |y| and x: a
    style that now and then carries the ball to the byline moved the mean of x 4-5 m between
    seeds, aut's 21.6-26.9 over four)."""
    state = run["state"]
    live = ~(run["terminated"] | run["truncated"])  # state and features are the same world
    mate, ball = state.pos[:, :, 1], state.ball_pos
    side = np.where(ball[..., 1] >= 0, -1.0, 1.0)
    offset = np.stack([mate[..., 0] - ball[..., 0], (mate[..., 1] - ball[..., 1]) * side], -1)
    agent_has_ball = live & (run["hfo"][..., task.FEATURE_INDEX["able_to_kick"]] > 0)
    mate_has_ball = live & (np.linalg.norm(mate - ball, axis=-1) <= task.KICKABLE_AREA)
    rows = []
    for i in range(num_styles):
        mine = style_of_env == i
        support = offset[:, mine][agent_has_ball[:, mine]]
        anywhere = offset[:, mine][live[:, mine]]
        carried = ball[:, mine][mate_has_ball[:, mine]]
        assert len(support) > 200 and len(carried) > 200, (i, len(support), len(carried))
        rows.append(
            np.concatenate(
                [
                    support.mean(0),
                    anywhere.mean(0),
                    np.median(np.stack([np.abs(carried[:, 1]), carried[:, 0]], -1), axis=0),
                ]
            )
        )
    return np.array(rows)


SEEDS = (0, 1, 2)  # the descriptors' seeds; HELD_OUT_SEED tests the check's power
HELD_OUT_SEED = 3


def _descriptors(sim, seeds):
    """Each style's descriptor under each of `seeds`: (seeds, styles, fields)."""
    names = sim.STYLE_NAMES
    return np.stack(
        [_descriptor(sim.rollout(s, "scripted"), sim.style_of_env(), len(names)) for s in seeds]
    )


def _noise(per_seed):
    """Each style's seed-to-seed noise: the root mean square of its descriptor's distance
    between every two seeds (one pair alone varied 1.6-2.9 m for the same style)."""
    pairs = itertools.combinations(range(len(per_seed)), 2)
    squares = [np.sum((per_seed[a] - per_seed[b]) ** 2, axis=1) for a, b in pairs]
    return np.sqrt(np.mean(squares, axis=0))


def _standard_error(noise_a, noise_b, seeds_a, seeds_b):
    """Of the distance between two descriptors averaged over `seeds_a` and `seeds_b` seeds:
    a seed's descriptor varies by noise**2 / 2 in all (`_noise` is the RMS distance of two)."""
    return np.sqrt(noise_a**2 / (2 * seeds_a) + noise_b**2 / (2 * seeds_b))


def _close_pairs(sim):
    """Same agent policy (the scripted one), same batch shape, SEEDS. The pairs of styles whose
    mean descriptors over SEEDS differ by no more than SEPARATION standard errors of that
    difference (`_standard_error`), with (distance, threshold) in metres, and each style's
    `_noise`. (helios's support width varies 5.4-10.6 m between seeds, one env's mean -3 to
    19 m: three times one seed's noise put aut and gliders, 8 m from helios, inside it.)"""
    names = sim.STYLE_NAMES
    per_seed = _descriptors(sim, SEEDS)
    noise = _noise(per_seed)
    pooled = per_seed.mean(axis=0)
    close = {}
    for i, j in itertools.combinations(range(len(names)), 2):
        if {names[i], names[j]} == FITTED_PAIR:
            continue
        distance = float(np.linalg.norm(pooled[i] - pooled[j]))
        error = _standard_error(noise[i], noise[j], len(SEEDS), len(SEEDS))
        threshold = max(SEPARATION * error, MIN_DISTANCE_M)
        if distance <= threshold:
            close[names[i], names[j]] = (round(distance, 2), round(threshold, 2))
    return close, dict(zip(names, noise.round(2), strict=True))


def test_named_styles_play_measurably_differently(sim):
    """Every pair of styles but FITTED_PAIR differs, so two styles collapsing into one fails
    (gliders played within its noise of agent2d and helios until the trial reset kept the
    players' bodies, issue 13)."""
    close, noise_by_style = _close_pairs(sim)
    assert not close, (close, "(distance, threshold) in m", noise_by_style)


def test_a_collapsed_style_would_fail_the_check(sim):
    """The check's power: each style under a held-out seed lies within SEPARATION standard
    errors of its own descriptor over SEEDS, as `_standard_error` predicts from the noise,
    so a pair of styles that played alike would be flagged."""
    per_seed = _descriptors(sim, SEEDS)
    noise = _noise(per_seed)
    itself = np.linalg.norm(_descriptors(sim, (HELD_OUT_SEED,))[0] - per_seed.mean(axis=0), axis=1)
    error = _standard_error(noise, noise, 1, len(SEEDS))
    assert np.all(itself < np.maximum(SEPARATION * error, MIN_DISTANCE_M)), (itself, error)


def test_random_styles_stay_in_bounds_and_are_valid(sim):
    keys = jax.random.split(jax.random.key(0), 2000)
    sampled = jax.jit(jax.vmap(surrogate.random_style))(keys)
    styles.validate(sampled)
    for field, (low, high) in surrogate.STYLE_BOUNDS.items():
        values = np.asarray(getattr(sampled, field))
        assert values.shape == (2000,) and values.dtype == np.float32
        assert (values >= low).all() and (values <= high).all(), field
        # The samples cover the box, not a corner of it.
        assert values.min() < low + 0.05 * (high - low) and values.max() > high - 0.05 * (
            high - low
        )
    assert len(np.unique(np.asarray(sampled.shoot_range))) > 1900
    one = jax.tree.map(lambda x: x[0], sampled)
    env, params = surrogate.make(one)
    assert params.style is one
    # A batch of unseen styles steps through the same compiled step.
    batch = [
        surrogate.make(jax.tree.map(lambda x, i=i: x[i], sampled))[1] for i in range(sim.BATCH)
    ]
    _, states = sim.reset_batch()(
        jax.random.split(jax.random.key(1), sim.BATCH), sim.mixed_params()
    )
    out = sim.step_batch()(
        jax.random.split(jax.random.key(2), sim.BATCH),
        states,
        np.full(sim.BATCH, task.Action.NOOP, np.int32),
        sim.stack_params(batch),
    )
    assert np.isfinite(np.asarray(out[0])).all()
