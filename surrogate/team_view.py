"""What the team model sees of a teammate, as statistics both simulators compute alike.

The teammate's per-step displacement (metres) in four contexts of the 12-feature state (the
agent has the ball; else the teammate within 2 m of it, within 10 m, farther): how often each
occurs, how far the teammate moves toward the ball and toward the goal, and its speed; the
mean and spread of the 12 features; and, while the teammate is away from the ball, the
moments of the ball's, agent's and teammate's positions that give the least-squares fit of
where the teammate stands on where the ball and the agent are (its formation, `formation`).
It is a sum of per-transition terms, so episodes pool exactly: the surrogate sums them inside
its jitted rollouts (`calibration.play`), the bridge per real episode
(`hfo_bridge.agents.RecordingAgent`).
"""

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import task

CONTEXTS = ("agent_has_ball", "teammate_at_ball", "ball_near", "ball_far")
CONTEXT_EDGES = (2.0, 10.0)  # metres from the teammate to the ball
MOVES = ("toward_ball", "toward_goal", "speed")  # per-step displacement terms, metres
MAX_EPISODE_STEPS = 1024  # an episode's transitions are padded to this for one compilation
STATE = {name: i for i, name in enumerate(task.SELECTED_FEATURE_NAMES)}
# The formation regression: the teammate's (x, y) on these, while it is away from the ball.
FORMATION_INPUTS = ("constant", "ball_x", "ball_y", "agent_x", "agent_y")
FORMATION_VARIABLES = len(FORMATION_INPUTS) + 2  # ... and the teammate's x, y
# The formation on the ball's position alone: the agent's follows the ball's too closely to
# tell the two apart (the fit and the docs use this one).
BALL_FORMATION_INPUTS = ("constant", "ball_x", "ball_y")
NUM_TERMS = len(CONTEXTS) * (1 + 2 * len(MOVES)) + 2 * task.NUM_FEATURES + FORMATION_VARIABLES**2


def _metres(state, name):
    x = task.unnormalize(state[..., STATE[f"{name}_x"]], *task.X_RANGE)
    y = task.unnormalize(state[..., STATE[f"{name}_y"]], *task.Y_RANGE)
    return jnp.stack([x, y], axis=-1)


def terms(state, next_state):
    """Per-transition terms (..., NUM_TERMS) of the sums, for 12-feature states."""
    me, ball = _metres(state, "self"), _metres(state, "ball")
    mate, next_mate = _metres(state, "teammate"), _metres(next_state, "teammate")
    move = next_mate - mate
    to_ball = ball - mate
    ball_distance = jnp.linalg.norm(to_ball, axis=-1)
    toward_ball = jnp.sum(move * to_ball, axis=-1) / jnp.maximum(ball_distance, 1e-6)
    values = jnp.stack([toward_ball, move[..., 0], jnp.linalg.norm(move, axis=-1)], axis=-1)
    agent_has_ball = jnp.linalg.norm(ball - me, axis=-1) <= task.KICKABLE_AREA
    context = jnp.where(
        agent_has_ball, 0, 1 + jnp.searchsorted(jnp.asarray(CONTEXT_EDGES), ball_distance)
    )
    per_context = jnp.concatenate([jnp.ones_like(values[..., :1]), values, values**2], axis=-1)
    one_hot = jax.nn.one_hot(context, len(CONTEXTS), dtype=per_context.dtype)
    moves = (one_hot[..., :, None] * per_context[..., None, :]).reshape(*state.shape[:-1], -1)
    away = (ball_distance >= CONTEXT_EDGES[0]).astype(state.dtype)[..., None]
    z = jnp.concatenate([jnp.ones_like(me[..., :1]), ball, me, mate], axis=-1) * away
    moments = (z[..., :, None] * z[..., None, :]).reshape(*state.shape[:-1], -1)
    return jnp.concatenate([moves, state, state**2, moments], axis=-1)


def sums(states, next_states, valid):
    """Sums of `terms` over the valid transitions (leading axes), float64 on host."""
    per_transition = terms(jnp.asarray(states), jnp.asarray(next_states))
    masked = jnp.where(jnp.asarray(valid)[..., None], per_transition, 0.0)
    return masked.reshape(-1, NUM_TERMS).sum(axis=0)


_jitted_sums = jax.jit(sums)


def padded_sums(jitted_sums, arrays, num_terms):
    """`jitted_sums(*chunks, valid)` over one episode's per-step `arrays` (NumPy, same length),
    in chunks padded to MAX_EPISODE_STEPS so every episode shares one compilation; a list."""
    total = np.zeros(num_terms)
    for start in range(0, len(arrays[0]), MAX_EPISODE_STEPS):
        chunks = [a[start : start + MAX_EPISODE_STEPS] for a in arrays]
        n = len(chunks[0])
        padded = [np.pad(c, ((0, MAX_EPISODE_STEPS - n), (0, 0))) for c in chunks]
        total += np.asarray(jitted_sums(*padded, np.arange(MAX_EPISODE_STEPS) < n), np.float64)
    return total.tolist()


def episode_sums(states, next_states):
    """The sums of one episode's in-trial transitions (NumPy in, a list out)."""
    states = np.asarray(states, np.float32).reshape(-1, task.NUM_FEATURES)
    next_states = np.asarray(next_states, np.float32).reshape(-1, task.NUM_FEATURES)
    return padded_sums(_jitted_sums, [states, next_states], NUM_TERMS)


def formation(sums, inputs=FORMATION_INPUTS):
    """Least squares of the teammate's (x, y) on `inputs` (of FORMATION_INPUTS) from pooled
    sums, while it is away from the ball: (coefficients (2, inputs), residual sd of x and y,
    transitions)."""
    k = len(FORMATION_INPUTS)
    moments = np.asarray(sums, np.float64)[-(FORMATION_VARIABLES**2) :]
    moments = moments.reshape(FORMATION_VARIABLES, FORMATION_VARIABLES)
    count = moments[0, 0]
    if count < 2 * k:
        raise ValueError(f"{count:.0f} transitions away from the ball; need {2 * k} for a fit")
    chosen = [FORMATION_INPUTS.index(name) for name in inputs]
    inputs_, cross = moments[np.ix_(chosen, chosen)], moments[chosen, k:]
    coefficients = np.linalg.solve(inputs_, cross).T
    residual = np.diag(moments[k:, k:] - coefficients @ cross) / count
    return coefficients, np.sqrt(np.maximum(residual, 0.0)), int(count)


def summarize(sums):
    """Readable statistics from pooled sums: per context its share of transitions and the
    mean and sd of each move term; per feature its mean and sd; the formation fit."""
    sums = np.asarray(sums, np.float64)
    width = 1 + 2 * len(MOVES)
    per_context = sums[: len(CONTEXTS) * width].reshape(len(CONTEXTS), width)
    total = max(per_context[:, 0].sum(), 1.0)
    contexts = {}
    for name, row in zip(CONTEXTS, per_context, strict=True):
        n = max(row[0], 1.0)
        mean = row[1 : 1 + len(MOVES)] / n
        sd = np.sqrt(np.maximum(row[1 + len(MOVES) :] / n - mean**2, 0.0))
        contexts[name] = {"share": row[0] / total} | {
            move: {"mean": float(m), "sd": float(s)}
            for move, m, s in zip(MOVES, mean, sd, strict=True)
        }
    features_end = len(CONTEXTS) * width + 2 * task.NUM_FEATURES
    feature_sums = sums[len(CONTEXTS) * width : features_end].reshape(2, task.NUM_FEATURES) / total
    feature_sd = np.sqrt(np.maximum(feature_sums[1] - feature_sums[0] ** 2, 0.0))
    features = {
        name: {"mean": float(m), "sd": float(s)}
        for name, m, s in zip(task.SELECTED_FEATURE_NAMES, feature_sums[0], feature_sd, strict=True)
    }
    summary = {"transitions": int(total), "contexts": contexts, "features": features}
    if sums[-(FORMATION_VARIABLES**2)] < 2 * len(FORMATION_INPUTS):
        return summary | {"formation": None}  # too few transitions away from the ball
    coefficients, residual_sd, count = formation(sums)
    return summary | {
        "formation": {
            axis: dict(zip(FORMATION_INPUTS, row.tolist(), strict=True)) | {"residual_sd": sd}
            for axis, row, sd in zip(("x", "y"), coefficients, residual_sd.tolist(), strict=True)
        }
        | {"transitions": count}
    }
