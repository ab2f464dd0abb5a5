"""Nearest-neighbour team models and P(s' | m, s) (Fig. 1 lines 13 and 19; "OTLPP Parameters").

A team model is the recorded (s, s') pairs of play with one teammate. P(s' | m, s) takes the
recorded state nearest to s, its recorded next state s'_hat, and multiplies ProbFromNoise over
the teammate's x and y: prod_c ProbFromNoise(s'_c - s'_hat_c).

Units: sigma = 4.0 applies to the teammate's coordinates in metres (`task.teammate_position`).
HFO's features are normalised to [-1, 1] (a span of 2), so sigma = 4 in those units would make
every difference look alike (ProbFromNoise near 1 everywhere) and no model could be told
apart; unnormalised to field metres (about 58 x 75 m), sigma = 4 m is a sensible noise scale.
"""

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from otlpp_jax import task


@struct.dataclass
class TeamModel:
    """Recorded transitions of one teammate, or a library of them along a leading axis.

    `states_t` holds the recorded states feature-major, (..., num_features, num_transitions),
    so the search streams each feature contiguously; `sq_norms` caches ||s||^2 per row.
    Padded rows (from `stack`) have `valid` False and `sq_norms` +inf: never the nearest.
    """

    states_t: jax.Array
    next_states: jax.Array
    sq_norms: jax.Array
    valid: jax.Array

    @property
    def states(self):
        """Recorded states, (..., num_transitions, num_features)."""
        return jnp.swapaxes(self.states_t, -1, -2)

    @property
    def size(self):
        """Number of valid recorded transitions (per model for a stacked library)."""
        return jnp.sum(self.valid, axis=-1)


def prob_from_noise(delta, sigma):
    """ProbFromNoise(d) = 1 - 2|Phi(d / sigma) - 1/2| ("OTLPP Parameters").

    Computed as erfc(|d| / (sigma sqrt 2)), the same value without the cancellation of
    1 - 2|Phi - 1/2| in float32, so large differences give tiny positives instead of 0.
    """
    return jax.scipy.special.erfc(jnp.abs(delta) / (sigma * jnp.sqrt(2.0)))


def fit(states, next_states, max_size=None, key=None):
    """A team model from recorded (s, s') pairs (Fig. 1 line 13), eagerly, outside jit.

    With more than `max_size` pairs, keeps a uniform random subset of `max_size` of them
    without replacement, drawn with `key` (required in that case).
    """
    states = jnp.asarray(states, jnp.float32)
    next_states = jnp.asarray(next_states, jnp.float32)
    if states.ndim != 2 or states.shape != next_states.shape:
        raise ValueError(
            "states and next_states must both have shape (num_transitions, num_features); got "
            f"{states.shape} and {next_states.shape}"
        )
    if states.shape[0] == 0:
        raise ValueError("cannot fit a team model on 0 transitions; need at least 1")
    if max_size is not None:
        if max_size < 1:
            raise ValueError(f"max_size must be >= 1 or None; got {max_size}")
        if states.shape[0] > max_size:
            if key is None:
                raise ValueError(
                    f"{states.shape[0]} transitions exceed max_size={max_size}: pass a PRNG "
                    "key to draw the subset"
                )
            keep = jax.random.choice(key, states.shape[0], (max_size,), replace=False)
            states, next_states = states[keep], next_states[keep]
    return TeamModel(
        states_t=states.T,
        next_states=next_states,
        sq_norms=jnp.sum(states**2, axis=-1),
        valid=jnp.ones(states.shape[0], bool),
    )


def stack(models, rows=None):
    """One library pytree with a leading model axis, padding smaller models to the largest,
    or to `rows` transitions (one shape, so one compile, for libraries of varying sizes)."""
    models = list(models)
    if not models:
        raise ValueError("cannot stack an empty list of team models; need at least 1")
    shapes = [m.next_states.shape for m in models]
    if len({shape[-1] for shape in shapes}) != 1 or any(len(shape) != 2 for shape in shapes):
        raise ValueError(
            "team models to stack must be unstacked, with one feature count; got next_states "
            f"shapes {shapes}"
        )
    largest = max(shape[0] for shape in shapes)
    if rows is None:
        rows = largest
    elif rows < largest:
        raise ValueError(f"rows={rows} is fewer than the largest model's {largest} transitions")

    def pad(x, fill, axis=0):
        x = np.asarray(x)
        widths = [(0, 0)] * x.ndim
        widths[axis] = (0, rows - x.shape[axis])
        return np.pad(x, widths, constant_values=fill)

    return TeamModel(
        states_t=jnp.asarray(np.stack([pad(m.states_t, 0.0, axis=1) for m in models])),
        next_states=jnp.asarray(np.stack([pad(m.next_states, 0.0) for m in models])),
        sq_norms=jnp.asarray(np.stack([pad(m.sq_norms, np.inf) for m in models])),
        valid=jnp.asarray(np.stack([pad(m.valid, False) for m in models])),
    )


def nearest(model, state):
    """Index of the recorded state nearest to `state` (Euclidean over all features).

    argmin ||x||^2 - 2 x.s (the ||s||^2 term is constant): one matvec over precomputed norms,
    written as a feature-major multiply-add that XLA fuses with the search into one pass
    (jnp.argmin, first index among ties: on jaxlib 0.10's CPU a min-then-compare search fused
    this way ran 3x slower for 32 models of 100,000 pairs, `nox -s bench`'s belief_update).
    """
    dots = sum(model.states_t[..., f, :] * state[..., f, None] for f in range(state.shape[-1]))
    return jnp.argmin(model.sq_norms - 2.0 * dots, axis=-1)


def predict(model, state):
    """The recorded next state s'_hat of the recorded state nearest to `state`."""
    return model.next_states[nearest(model, state)]


def transition_probability(model, state, next_state, sigma):
    """P(s' | m, s) for one (unstacked) model: ProbFromNoise over teammate x, y in metres."""
    delta = task.teammate_position(next_state) - task.teammate_position(predict(model, state))
    return jnp.prod(prob_from_noise(delta, sigma))
