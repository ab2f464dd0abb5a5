"""Fixed agent policies for measuring the surrogate against real HFO (the README's table).

Each policy maps (key, hfo_features) to an action of `task.Action`; they are the closest
equivalents, in the paper's 11 actions, of the HFO-action policies the real figures came from.
`outcomes` plays one episode per env, vmapped, and returns outcome fractions and lengths.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate.env import observe

A = task.Action
F = task.FEATURE_INDEX
SHOOT_DISTANCE = 14.0  # metres from the goal centre
FORWARD_DEPTH = 3.0  # agent2d's centre forward waits this far ahead of the ball...
FORWARD_SPACING = 15.0  # ...and at least this far from its teammate,
FORWARD_MAX_X = 45.0  # ...but no nearer the goal line than this (agent2d's formation)

# Real HFO, --fullstate, base teammate and defenders (issue 2), the server's own counts.
HFO_REFERENCE = {
    "noop": dict(
        episodes=100, goal=0.26, captured=0.46, out_of_bounds=0.16, out_of_time=0.12, cycles=84
    ),
    "scripted": dict(
        episodes=500, goal=0.46, captured=0.45, out_of_bounds=0.08, out_of_time=0.01, cycles=90
    ),
    "random": dict(
        episodes=200, goal=0.26, captured=0.66, out_of_bounds=0.09, out_of_time=0.00, cycles=70
    ),
}
OUTCOMES = {
    "goal": task.Status.GOAL,
    "captured": task.Status.CAPTURED_BY_DEFENSE,
    "out_of_bounds": task.Status.OUT_OF_BOUNDS,
    "out_of_time": task.Status.OUT_OF_TIME,
}


def _positions(hfo):
    """Self, ball and teammate positions in metres from the 24 features."""

    def xy(i):
        return jnp.stack(
            [task.unnormalize(hfo[i], *task.X_RANGE), task.unnormalize(hfo[i + 1], *task.Y_RANGE)]
        )

    return xy(F["self_x"]), xy(F["ball_x"]), xy(F["teammate_x"])


def goal_distance(hfo):
    """Metres from the agent to the goal centre (feature 6 unnormalised)."""
    return task.unnormalize(hfo[F["goal_centre_proximity"]], 0.0, task.MAX_DISTANCE)


def has_ball(hfo):
    return hfo[F["able_to_kick"]] > 0


def move(hfo):
    """HFO's MOVE for the agent (agent2d's Bhv_BasicMove): intercept when it is nearer the
    ball than its teammate; otherwise take a forward's spot, ahead of the ball and apart from
    the teammate, and wait there."""
    me, ball, mate = _positions(hfo)
    nearer = jnp.linalg.norm(ball - me) < jnp.linalg.norm(ball - mate)
    behind = me[0] < jnp.minimum(ball[0] + FORWARD_DEPTH, FORWARD_MAX_X)
    crowded = jnp.linalg.norm(mate - me) < FORWARD_SPACING
    return jnp.select(
        [nearer, behind, crowded], [A.GO_TO_BALL, A.GO_TO_GOAL, A.GO_AWAY_FROM_TEAMMATE], A.NOOP
    )


def noop_policy(key, hfo):
    """NOOP every step: the teammate plays alone."""
    return jnp.int32(A.NOOP)


def scripted_policy(key, hfo):
    """With the ball: SHOOT within 14 m of goal, else DRIBBLE 4 times in 5 and PASS once;
    without it HFO's MOVE."""
    dribble = jnp.where(jax.random.uniform(key) < 0.8, A.SHORT_DRIBBLE, A.PASS)
    with_ball = jnp.where(goal_distance(hfo) < SHOOT_DISTANCE, A.SHOOT, dribble)
    return jnp.where(has_ball(hfo), with_ball, move(hfo)).astype(jnp.int32)


def random_policy(key, hfo):
    """With the ball: SHOOT .35, DRIBBLE .25, PASS .20, DRIBBLE_TO goal .20 (long dribble);
    without it GO_TO_BALL .50, MOVE .30, MOVE_TO .10 (a random move action), REORIENT and
    NOOP .10 (NOOP)."""
    ball_key, move_key, which_key = jax.random.split(key, 3)
    with_ball = jax.random.choice(
        ball_key,
        jnp.array([A.SHOOT, A.SHORT_DRIBBLE, A.PASS, A.LONG_DRIBBLE]),
        p=jnp.array([0.35, 0.25, 0.20, 0.20]),
    )
    move_to = jax.random.choice(
        which_key,
        jnp.array(
            [
                A.GO_TO_TEAMMATE,
                A.GO_AWAY_FROM_TEAMMATE,
                A.GO_TO_NEAREST_OPPONENT,
                A.GO_AWAY_FROM_OPPONENT,
            ]
        ),
    )
    without = jax.random.choice(move_key, jnp.arange(4), p=jnp.array([0.50, 0.30, 0.10, 0.10]))
    without_ball = jnp.select(
        [without == 0, without == 1, without == 2], [A.GO_TO_BALL, move(hfo), move_to], A.NOOP
    )
    return jnp.where(has_ball(hfo), with_ball, without_ball).astype(jnp.int32)


POLICIES = {"noop": noop_policy, "scripted": scripted_policy, "random": random_policy}


@functools.partial(jax.jit, static_argnames=("env", "policy", "num_episodes", "max_steps"))
def _play(key, env, params, policy, num_episodes, max_steps):
    """One episode per env: status and length (cycles, steps) of each. Steps until every env
    has finished (or `max_steps`), so the batch costs its longest episode, not `max_steps`."""
    reset_key, key = jax.random.split(key)
    _, states = jax.vmap(env.reset, in_axes=(0, None))(
        jax.random.split(reset_key, num_episodes), params
    )
    features = jax.vmap(lambda s: observe(s)[1])(states)

    def running(carry):
        step, _, _, _, status, _, _ = carry
        return (step < max_steps) & jnp.any(status == task.Status.IN_GAME)

    def body(carry):
        step, key, states, features, status, cycles, steps = carry
        key, step_key = jax.random.split(key)
        policy_keys, env_keys = jnp.split(jax.random.split(step_key, 2 * num_episodes), 2)
        actions = jax.vmap(policy)(policy_keys, features)
        _, states, _, _, _, info = jax.vmap(env.step, in_axes=(0, 0, 0, None))(
            env_keys, states, actions, params
        )
        first_end = (status == task.Status.IN_GAME) & (info["status"] != task.Status.IN_GAME)
        status = jnp.where(first_end, info["status"], status)
        cycles = jnp.where(first_end, info["episode_cycles"], cycles)
        steps = jnp.where(first_end, info["episode_steps"], steps)
        return step + 1, key, states, info["hfo_features"], status, cycles, steps

    zeros = jnp.zeros(num_episodes, jnp.int32)
    carry = (jnp.int32(0), key, states, features, zeros, zeros, zeros)
    *_, status, cycles, steps = jax.lax.while_loop(running, body, carry)
    return status, cycles, steps


def outcomes(env, params, policy_name, num_episodes=400, seed=0, max_steps=1000):
    """Outcome fractions and mean episode length (cycles and agent steps) for a named policy."""
    if policy_name not in POLICIES:
        raise ValueError(f"unknown policy {policy_name!r}; valid: {sorted(POLICIES)}")
    status, cycles, steps = _play(
        jax.random.key(seed), env, params, POLICIES[policy_name], num_episodes, max_steps
    )
    status, cycles, steps = np.asarray(status), np.asarray(cycles), np.asarray(steps)
    finished = status != task.Status.IN_GAME
    result = {name: float(np.mean(status[finished] == s)) for name, s in OUTCOMES.items()}
    result.update(
        episodes=int(finished.sum()),
        unfinished=int((~finished).sum()),
        cycles=float(cycles[finished].mean()),
        steps=float(steps[finished].mean()),
    )
    return result
