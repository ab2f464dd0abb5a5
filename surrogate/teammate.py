"""The scripted teammate: one agent2d-like decision rule, shaped by a `TeammateStyle`.

With the ball it shoots, passes or dribbles; without it, it intercepts a loose ball it can
reach first, or takes up its support position relative to the ball.
"""

import jax.numpy as jnp

from otlpp_jax import task
from surrogate import controllers, features, physics
from surrogate.features import AGENT, OPPONENTS, TEAMMATE

SHOT_SPEED = physics.BALL_SPEED_MAX
PASS_END_SPEED = 1.6  # agent2d direct passes arrive between realSpeedMax (1.05) and 2.17 m/cycle
FIELD_MARGIN = 3.0
CHASE_CYCLES = 3  # agent2d intercepts any ball it reaches this soon


def support_position(pos, ball_pos, style):
    """Where the teammate waits: ahead of the ball by `support_depth`, off to the far side by
    `support_width`, stepping `marking_response` metres away from the nearest defender."""
    side = jnp.where(ball_pos[1] >= 0.0, -1.0, 1.0)
    target = ball_pos + jnp.stack([style.support_depth, side * style.support_width])
    target = controllers.clamp_to_field(target, FIELD_MARGIN)
    defenders = pos[jnp.array(OPPONENTS)]
    offsets = target - defenders
    nearest = jnp.argmin(physics.norm(offsets))
    step_away = physics.unit(physics.heading(offsets[nearest])) * style.marking_response
    close = physics.norm(offsets[nearest]) < 10.0
    return controllers.clamp_to_field(target + jnp.where(close, step_away, 0.0), FIELD_MARGIN)


def teammate_command(state, style, intercept_points, reach_cycles, shot):
    """This cycle's (turn, dash, kick velocity, kicks, shoots) for the teammate; `shot` is
    this cycle's `controllers.best_shot` (target, margin). A shot once begun is finished
    (`state.mate_shooting`); it passes when `state.mate_draw`, one uniform draw per
    possession, is below the style's pass tendency."""
    pos, ball = state.pos, state.ball_pos
    me, agent = pos[TEAMMATE], pos[AGENT]
    opponents = pos[jnp.array(OPPONENTS)]
    distances = physics.norm(ball - pos)
    kickable = distances <= task.KICKABLE_AREA

    # With the ball: shoot, pass or dribble.
    shot_target, shot_margin = shot
    goal_distance = physics.norm(jnp.array(task.GOAL_CENTRE) - me)
    shoots = state.mate_shooting | (
        (goal_distance < style.shoot_range) & (shot_margin >= style.shot_safety)
    )
    pass_open = features.pass_opening_angle(me, agent, [pos[i] for i in OPPONENTS])
    agent_goal_distance = physics.norm(jnp.array(task.GOAL_CENTRE) - agent)
    passes = (
        (pass_open >= style.pass_opening)
        & (agent_goal_distance < goal_distance - style.pass_lead)
        & (state.mate_draw < style.pass_tendency)
    )
    dribble_target = controllers.dribble_target(
        me, ball, opponents, style.dribble_distance, style.dribble_angle, style.dribble_safety
    )
    wanted = jnp.where(
        shoots,
        physics.unit(physics.heading(shot_target - ball)) * SHOT_SPEED,
        jnp.where(
            passes,
            controllers.kick_velocity(ball, agent, PASS_END_SPEED),
            controllers.dribble_kick(ball, dribble_target),
        ),
    )
    speed_fraction = jnp.select(
        [shoots, passes], [controllers.SHOT_SPEED_FRACTION, controllers.PASS_SPEED_FRACTION], 0.0
    )
    kick = controllers.smart_kick(
        me, state.vel[TEAMMATE], state.body[TEAMMATE], ball, state.ball_vel, wanted, speed_fraction
    )

    # Without it: chase a loose ball it reaches first, else take up the support position.
    loose = ~jnp.any(kickable)
    reach_gap = (reach_cycles[AGENT] - reach_cycles[TEAMMATE]) * physics.PLAYER_SPEED_MAX
    chases = loose & (
        (reach_cycles[TEAMMATE] <= CHASE_CYCLES) | (reach_gap > style.intercept_margin)
    )
    target = jnp.where(chases, intercept_points[TEAMMATE], support_position(pos, ball, style))
    power = jnp.where(chases, physics.MAX_POWER, style.run_power)
    turn, dash = controllers.go_to(me, state.vel[TEAMMATE], state.body[TEAMMATE], target, power)
    has_ball = kickable[TEAMMATE]
    return (
        jnp.where(has_ball, 0.0, turn),
        jnp.where(has_ball, 0.0, dash),
        kick,
        has_ball,
        shoots,
    )
