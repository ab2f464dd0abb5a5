"""PLASTIC-Policy's beliefs over the library (paper, Fig. 1 `UpdateBeliefs` and `SelectAction`).

For every team model m at once (one vmapped call over the stacked library):
loss = 1 - P(s' | m, s); belief(m) *= 1 - eta * loss; then normalise. The product is taken in
log space with a floor, so over long runs no belief becomes exactly 0 or NaN and a model that
was unlucky for a while can still recover.
"""

import jax
import jax.numpy as jnp

from otlpp_jax import team_model

ETA = 0.10
SIGMA = 4.0
# Smallest belief kept after normalising (well above float32's smallest normal, 1.2e-38).
MIN_BELIEF = 1e-30


def uniform(num_models):
    """The uniform prior over `num_models` library entries (Fig. 3 `BehaviorPrior`)."""
    if num_models < 1:
        raise ValueError(f"num_models must be >= 1; got {num_models}")
    return jnp.full((num_models,), 1.0 / num_models, jnp.float32)


def _is_concrete(x):
    return not isinstance(x, jax.core.Tracer)


def _validate(beliefs, team_models, state, next_state, eta, sigma):
    if _is_concrete(eta) and not 0.0 < float(eta) <= 1.0:
        raise ValueError(f"eta={eta} is outside (0, 1]")
    if _is_concrete(sigma) and not float(sigma) > 0.0:
        raise ValueError(f"sigma={sigma} must be > 0 (metres of teammate position noise)")
    if team_models.next_states.ndim != 3:
        raise ValueError(
            "team_models must be a stacked library with states of shape (num_models, "
            f"num_transitions, num_features); got {team_models.next_states.shape} (use "
            "team_model.stack)"
        )
    num_models, num_rows, num_features = team_models.next_states.shape
    if num_models == 0 or num_rows == 0:
        raise ValueError(
            f"empty library: shape {team_models.next_states.shape}; need >= 1 model and row"
        )
    if jnp.shape(beliefs) != (num_models,):
        raise ValueError(
            f"beliefs shape {jnp.shape(beliefs)} does not match the library's {num_models} models"
        )
    for name, x in (("state", state), ("next_state", next_state)):
        if jnp.shape(x) != (num_features,):
            raise ValueError(
                f"{name} shape {jnp.shape(x)} does not match the library's ({num_features},) states"
            )


def log_factors(team_models, state, next_state, eta=ETA, sigma=SIGMA):
    """log(1 - eta * loss) of one (s, s') for every model of the stacked library: what
    UpdateBeliefs adds to each log belief (Fig. 1 line 17), so a run's beliefs are its pairs'
    summed factors, normalised."""
    prob = jax.vmap(team_model.transition_probability, in_axes=(0, None, None, None))(
        team_models, state, next_state, sigma
    )
    # 1 - eta * (1 - P), written without cancellation; floored before the log.
    return jnp.log(jnp.maximum((1.0 - eta) + eta * prob, MIN_BELIEF))


@jax.jit
def _update(beliefs, team_models, state, next_state, eta, sigma):
    log_beliefs = jnp.log(jnp.maximum(beliefs, MIN_BELIEF)) + log_factors(
        team_models, state, next_state, eta, sigma
    )
    new = jnp.exp(log_beliefs - jax.nn.logsumexp(log_beliefs))
    new = jnp.maximum(new, MIN_BELIEF)
    return new / jnp.sum(new)


def update_beliefs(beliefs, team_models, state, next_state, *, eta=ETA, sigma=SIGMA):
    """UpdateBeliefs (Fig. 1 line 17) for the whole stacked library in one jitted call.

    `team_models` is a `team_model.stack` library; `state` and `next_state` are 12-feature
    states; sigma is in metres (see `team_model`). Shapes, eta and sigma are checked eagerly
    (values only when concrete, so this also runs inside a caller's jit).
    """
    _validate(beliefs, team_models, state, next_state, eta, sigma)
    return _update(
        jnp.asarray(beliefs, jnp.float32),
        team_models,
        jnp.asarray(state, jnp.float32),
        jnp.asarray(next_state, jnp.float32),
        jnp.asarray(eta, jnp.float32),
        jnp.asarray(sigma, jnp.float32),
    )


def select_policy(beliefs):
    """Index of the most likely library entry (Fig. 1 `SelectAction`'s argmax)."""
    return jnp.argmax(beliefs, axis=-1)
