"""The agent's 11 actions (`task.Action`) as one-cycle controllers over kick, dash and turn.

Kick actions without the ball were already replaced by `task.resolve_action`; NOOP idles (the
env holds it for `task.NOOP_HOLD_STEPS` cycles).
"""

import jax.numpy as jnp

from otlpp_jax import task
from surrogate import controllers, physics
from surrogate.features import AGENT, OPPONENTS, TEAMMATE

A = task.Action
SHORT_DRIBBLE_DISTANCE = 3.0
LONG_DRIBBLE_DISTANCE = 8.0
PASS_END_SPEED = 1.5  # HFO's PASS: agent2d's forced pass arrives at 1.5 m/cycle
MOVE_DISTANCE = 10.0
DRIBBLE_SHOT_RANGE = 30.0
DRIBBLE_SAFETY = 3.0  # metres of room HFO's dribble search keeps from defenders


def agent_command(action, state, intercept_points, shot):
    """(turn, dash, kick velocity, kicks) of the agent for a resolved `action` (traced int);
    `shot` is this cycle's `controllers.best_shot` (target, margin)."""
    pos, ball = state.pos, state.ball_pos
    me, mate = pos[AGENT], pos[TEAMMATE]
    opponents = pos[jnp.array(OPPONENTS)]
    nearest_opponent = opponents[jnp.argmin(physics.norm(opponents - me))]

    shot_target, shot_margin = shot
    shot = physics.unit(physics.heading(shot_target - ball)) * physics.BALL_SPEED_MAX
    # HFO's DRIBBLE shoots first when a safe shot exists within 30 m (agent2d's doPreprocess).
    # It also blasts the ball at the goal when a defender can kick it too (its force kick).
    contested = jnp.any(physics.norm(opponents - ball) <= task.KICKABLE_AREA)
    dribble_shoots = contested | (
        (physics.norm(jnp.array(task.GOAL_CENTRE) - me) < DRIBBLE_SHOT_RANGE) & (shot_margin >= 0.0)
    )
    short_target, long_target = (
        controllers.dribble_target(me, ball, opponents, d, 0.0, DRIBBLE_SAFETY)
        for d in (SHORT_DRIBBLE_DISTANCE, LONG_DRIBBLE_DISTANCE)
    )
    kicks = jnp.stack(
        [
            shot,
            jnp.where(dribble_shoots, shot, controllers.dribble_kick(ball, short_target)),
            jnp.where(dribble_shoots, shot, controllers.dribble_kick(ball, long_target)),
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
