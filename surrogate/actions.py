"""The agent's 11 actions (`task.Action`) as one-cycle controllers over kick, dash and turn.

Kick actions without the ball were already replaced by `task.resolve_action`; NOOP idles (the
env holds it for `task.NOOP_HOLD_STEPS` cycles).
"""

import jax.numpy as jnp

from otlpp_jax import task
from surrogate import controllers, defense, physics
from surrogate.features import AGENT, OPPONENTS, TEAMMATE

A = task.Action
SHORT_DRIBBLE_DISTANCE = 3.0
LONG_DRIBBLE_DISTANCE = 8.0
PASS_END_SPEED = 1.5  # HFO's PASS: agent2d's forced pass arrives at 1.5 m/cycle
MOVE_DISTANCE = 10.0


def agent_command(action, state, intercept_points):
    """(turn, dash, kick velocity, kicks) of the agent for a resolved `action` (traced int)."""
    pos, ball = state.pos, state.ball_pos
    me, mate = pos[AGENT], pos[TEAMMATE]
    opponents = pos[jnp.array(OPPONENTS)]
    nearest_opponent = opponents[jnp.argmin(physics.norm(opponents - me))]

    shot_target, _ = controllers.best_shot(ball, opponents, defense.REACH_RADII)
    short_target, long_target = (
        controllers.dribble_target(me, ball, opponents, d, 0.0)
        for d in (SHORT_DRIBBLE_DISTANCE, LONG_DRIBBLE_DISTANCE)
    )
    kicks = jnp.stack(
        [
            physics.unit(physics.heading(shot_target - ball)) * physics.BALL_SPEED_MAX,
            controllers.dribble_kick(ball, short_target),
            controllers.dribble_kick(ball, long_target),
            controllers.kick_velocity(ball, mate, PASS_END_SPEED),
        ]
    )
    is_kick = action <= A.PASS
    kick = kicks[jnp.minimum(action, A.PASS)]

    # Movement targets, indexed by action; kick actions and NOOP keep the agent where it is.
    targets = jnp.stack(
        [
            me,
            me,
            me,
            me,
            me,
            intercept_points[AGENT],
            jnp.array(task.GOAL_CENTRE),
            mate,
            controllers.away_from(me, mate, MOVE_DISTANCE),
            nearest_opponent,
            controllers.away_from(me, nearest_opponent, MOVE_DISTANCE),
        ]
    )
    moves = action >= A.GO_TO_BALL
    turn, dash = controllers.go_to(me, state.vel[AGENT], state.body[AGENT], targets[action])
    return jnp.where(moves, turn, 0.0), jnp.where(moves, dash, 0.0), kick, is_kick
