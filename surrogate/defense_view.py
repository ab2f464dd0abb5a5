"""Where the defence stands, as statistics both simulators compute alike.

While a trial runs, the moments of the ball's, the goalie's and the defender's positions
(metres, from the 24 HFO features: the goalie is the opponent wearing number 1), which give
the least-squares fit of where each defender stands on where the ball is (`formation`). Like
`team_view` it is a sum of per-step terms, so episodes pool exactly: the surrogate sums them
inside its rollouts (`calibration.play`), the bridge per real episode
(`hfo_bridge.agents.RecordingAgent`). The fit needs it: without it, the search wins the fitted
cells by moving the defender to the goal line (2026-12-17, fit12).
"""

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate import team_view

GOALIE_NUMBER = 1.0  # the defence's goalie (HFO's base and helios defences)
PLAYERS = ("goalie", "defender")
VARIABLES = ("constant", "ball_x", "ball_y", "goalie_x", "goalie_y", "defender_x", "defender_y")
INPUTS = ("constant", "ball_x", "ball_y")
# Ball positions (metres) the fit compares the formations at: the formation's three
# coefficients per coordinate, read where play happens.
READ_AT = np.array([(25.0, 0.0), (40.0, -10.0), (40.0, 10.0)])
NUM_TERMS = len(VARIABLES) ** 2
F = task.FEATURE_INDEX


def _metres(hfo, name):
    x = task.unnormalize(hfo[..., F[f"{name}_x"]], *task.X_RANGE)
    y = task.unnormalize(hfo[..., F[f"{name}_y"]], *task.Y_RANGE)
    return jnp.stack([x, y], axis=-1)


def terms(hfo):
    """Per-step terms (..., NUM_TERMS) of the sums, for 24-feature observations: the outer
    product of (1, ball, goalie, defender) with itself."""
    ball, first, second = (_metres(hfo, n) for n in ("ball", "opponent1", "opponent2"))
    first_is_goalie = (hfo[..., F["opponent1_uniform_number"]] == GOALIE_NUMBER)[..., None]
    goalie = jnp.where(first_is_goalie, first, second)
    defender = jnp.where(first_is_goalie, second, first)
    z = jnp.concatenate([jnp.ones_like(ball[..., :1]), ball, goalie, defender], axis=-1)
    return (z[..., :, None] * z[..., None, :]).reshape(*hfo.shape[:-1], NUM_TERMS)


@jax.jit
def _jitted_sums(features, valid):
    return jnp.sum(jnp.where(valid[:, None], terms(features), 0.0), axis=0)


def episode_sums(features):
    """The sums of one episode's in-trial observations (NumPy in, a list out)."""
    features = np.asarray(features, np.float32).reshape(-1, task.NUM_HFO_FEATURES)
    return team_view.padded_sums(_jitted_sums, [features], NUM_TERMS)


def formation(sums):
    """Least squares of each defender's (x, y) on the ball's (INPUTS) from pooled sums:
    {player: (coefficients (2, INPUTS), residual sd of x and y)}, and the steps counted."""
    moments = np.asarray(sums, np.float64).reshape(len(VARIABLES), len(VARIABLES))
    count = moments[0, 0]
    k = len(INPUTS)
    if count < 2 * k:
        raise ValueError(f"{count:.0f} steps in the defence view; need {2 * k} for a fit")
    fits = {}
    for i, player in enumerate(PLAYERS):
        out = [k + 2 * i, k + 2 * i + 1]
        cross = moments[:k, out]
        coefficients = np.linalg.solve(moments[:k, :k], cross).T
        residual = np.diag(moments[np.ix_(out, out)] - coefficients @ cross) / count
        fits[player] = (coefficients, np.sqrt(np.maximum(residual, 0.0)))
    return fits, int(count)
