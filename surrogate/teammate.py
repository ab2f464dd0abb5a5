"""The scripted teammate: one agent2d-like decision rule, shaped by a `TeammateStyle`.

With the ball it shoots, passes or dribbles; without it, it intercepts a loose ball it can
reach first, or takes up its support position relative to the ball.
"""

import jax.numpy as jnp

from otlpp_jax import task
from surrogate import controllers, features, gating, physics
from surrogate.features import AGENT, OPPONENTS, TEAMMATE

FIELD_MARGIN = 3.0
# agent2d chases any ball it reaches this soon, and none a defender reaches this much sooner
CHASE_CYCLES = 3
IDLE_SPEED = 0.2  # m/cycle: an agent closing on the ball slower than this is not going for it
# agent2d's Bhv_BasicMove: positioning dashes at `hold_power` while the agent holds a ball this
# near (Strategy::get_normal_dash_power), and stops within a tenth of the ball's distance of
# its position, at least 1 m (Body_GoToPoint's dist_thr).
HOLD_RANGE = 20.0
ARRIVED_SHARE = 0.1
ARRIVED_MIN = 1.0


def support_position(pos, ball_pos, style):
    """Where the teammate waits: its formation, a linear function of the ball's position
    (agent2d's formations interpolate positions over the ball's), off to the side the ball
    is not on by `support_width`, stepping `marking_response` metres away from the nearest
    defender."""
    side = jnp.where(ball_pos[1] >= 0.0, -1.0, 1.0)
    target = jnp.stack(
        [
            style.support_depth + style.support_follow * ball_pos[0],
            style.support_offset
            + style.support_drift * ball_pos[0]
            + style.support_spread * ball_pos[1]
            + side * style.support_width,
        ]
    )
    target = controllers.clamp_to_field(target, FIELD_MARGIN)
    defenders = pos[jnp.array(OPPONENTS)]
    offsets = target - defenders
    nearest = jnp.argmin(physics.norm(offsets))
    step_away = physics.unit(physics.heading(offsets[nearest])) * style.marking_response
    close = physics.norm(offsets[nearest]) < 10.0
    return controllers.clamp_to_field(target + jnp.where(close, step_away, 0.0), FIELD_MARGIN)


def chases_ball(agent_kickable, agent_goes, reach_cycles, style):
    """Whether the teammate goes for the ball (agent2d's Bhv_BasicMove): not while the agent
    holds it; always when it reaches the ball within CHASE_CYCLES; else when it reaches it
    `intercept_margin` metres sooner than the agent (`idle_margin` while the agent is not
    going for it, `agent_goes`) and no defender reaches it more than CHASE_CYCLES sooner.
    `reach_cycles` is per player (`controllers.intercepts`)."""
    margin = jnp.where(agent_goes, style.intercept_margin, style.idle_margin)
    reach_gap = (reach_cycles[AGENT] - reach_cycles[TEAMMATE]) * physics.PLAYER_SPEED_MAX
    defender_first = jnp.min(reach_cycles[jnp.array(OPPONENTS)])
    return ~agent_kickable & (
        (reach_cycles[TEAMMATE] <= CHASE_CYCLES)
        | ((reach_gap > margin) & (reach_cycles[TEAMMATE] < defender_first + CHASE_CYCLES))
    )


def _with_ball_command(state, style, shot, self_pass, dribbler, defence):
    """(kick velocity, shoots, passes, dribbles, the cycles it then runs after the ball) of
    the teammate with the ball: shoot, pass, dribble, self pass (`self_pass`, from
    `controllers.self_pass`) or hold (agent2d's action chain, reduced). `dribbler` and
    `defence` are the teammate's and the defenders' (pos, vel, body)."""
    pos, ball = state.pos, state.ball_pos
    me, agent = pos[TEAMMATE], pos[AGENT]
    opponents = defence[0]
    shot_target, shot_speed, shot_margin = shot
    goal_distance = physics.norm(jnp.array(task.GOAL_CENTRE) - me)
    shoots = state.mate_shooting | (
        (goal_distance < style.shoot_range) & (shot_margin >= style.shot_safety)
    )
    pass_open = features.pass_opening_angle(me, agent, [pos[i] for i in OPPONENTS])
    # A dribble, or agent2d's SelfPass: the ball kicked far ahead into space to run onto.
    short_target, short_safe = controllers.dribble_target(
        dribbler, ball, defence, style.dribble_distance, style.dribble_angle, style.dribble_safety
    )
    receive, self_pass_vel, self_pass_steps, long_safe = self_pass
    runs = long_safe & (
        ~short_safe | (controllers.field_value(receive) > controllers.field_value(short_target))
    )
    dribble_target = jnp.where(runs, receive, short_target)
    # agent2d's action chain keeps the best of: a safe dribble or self pass, or holding the
    # ball where it is.
    dribbles = (short_safe | long_safe) & (
        controllers.field_value(dribble_target) > controllers.field_value(ball)
    )
    keep_value = controllers.field_value(jnp.where(dribbles, dribble_target, ball))
    # agent2d's strict pass: of the passes no defender intercepts, the one to the spot its
    # field evaluator values most, chosen when worth `pass_lead` more than keeping the ball.
    kick_accel = physics.kick_accel(me, dribbler[2], ball)
    pass_target, pass_speed, pass_safe = controllers.best_pass(
        ball,
        state.ball_vel,
        kick_accel,
        (agent, state.vel[AGENT], state.body[AGENT]),
        defence,
    )
    passes = (
        pass_safe
        & (pass_open >= style.pass_opening)
        & (controllers.field_value(pass_target) > keep_value + style.pass_lead)
        & (state.mate_draw < style.pass_tendency)
    )
    wanted = jnp.select(
        [shoots, passes, dribbles],
        [
            physics.unit(physics.heading(shot_target - ball)) * shot_speed,
            physics.unit(physics.heading(pass_target - ball)) * pass_speed,
            jnp.where(runs, self_pass_vel, controllers.dribble_kick(ball, dribble_target)),
        ],
        controllers.hold_kick(*dribbler, ball, state.ball_vel, opponents),
    )
    speed_fraction = jnp.select(
        [shoots, passes], [controllers.SHOT_SPEED_FRACTION, controllers.PASS_SPEED_FRACTION], 0.0
    )
    kick = controllers.smart_kick(*dribbler, ball, state.ball_vel, wanted, speed_fraction)
    # It runs after a dribble a few dashes; after a self pass, all the way to the receive point.
    run_cycles = jnp.where(
        runs, self_pass_steps.astype(jnp.int32) - 1, controllers.DRIBBLE_RUN_CYCLES
    )
    return kick, shoots, passes, dribbles, run_cycles


def teammate_command(state, style, intercept_points, reach_cycles, shot):
    """This cycle's (turn, dash, kick velocity, kicks, shoots, the cycles it runs after a
    dribble kick made now (0 for none), dash direction) for the teammate; `shot` is this
    cycle's `controllers.best_shot` (target, speed, margin). A shot once begun is finished
    (`state.mate_shooting`); it passes when `state.mate_draw`, one uniform draw per
    possession, is below the style's pass tendency. The with-ball decision runs only for the
    envs of a batch whose teammate has the ball (`gating.where_needed`)."""
    pos, ball = state.pos, state.ball_pos
    me = pos[TEAMMATE]
    ball_distances = physics.norm(ball - pos)
    kickable = ball_distances <= task.KICKABLE_AREA
    # Without it, or running after its dribble kick: chase a ball it reaches first, else
    # take up the support position.
    running = state.dribbling[1] > 0
    has_ball = kickable[TEAMMATE] & ~running
    # The self pass search (330 courses) runs only for a style that self-passes.
    defenders = jnp.array(OPPONENTS)
    dribbler = (me, state.vel[TEAMMATE], state.body[TEAMMATE])
    defence = (pos[defenders], state.vel[defenders], state.body[defenders])
    self_pass = gating.where_needed(
        has_ball & (style.self_pass_distance > 0.0),
        controllers.self_pass,
        dribbler,
        ball,
        state.ball_vel,
        defence,
        style.self_pass_distance,
        style.self_pass_end_x,
    )
    kick, shoots, passes, dribbles, run_cycles = gating.where_needed(
        has_ball, _with_ball_command, state, style, shot, self_pass, dribbler, defence
    )
    toward_ball = physics.unit(physics.heading(ball - pos[AGENT]))
    agent_goes = physics.dot(state.vel[AGENT], toward_ball) > IDLE_SPEED
    chases = chases_ball(kickable[AGENT], agent_goes, reach_cycles, style) | running
    target = jnp.where(chases, intercept_points[TEAMMATE], support_position(pos, ball, style))
    ball_distance = ball_distances[TEAMMATE]
    held_near = kickable[AGENT] & (ball_distance < HOLD_RANGE)
    power = jnp.select([chases, held_near], [physics.MAX_POWER, style.hold_power], style.run_power)
    arrived = jnp.where(
        chases,
        controllers.ARRIVED_DISTANCE,
        jnp.maximum(ARRIVED_SHARE * ball_distance, ARRIVED_MIN),
    )
    turn, dash = controllers.go_to(*dribbler, target, power, arrived=arrived)
    chase_turn, chase_dash, chase_dir = controllers.intercept_command(
        *dribbler, ball, state.ball_vel, (turn, dash)
    )
    # After its dribble kick it runs after the ball its own way (agent2d's dribble intention).
    intercepts = chases & ~running
    turn = jnp.where(intercepts, chase_turn, turn)
    dash = jnp.where(intercepts, chase_dash, dash)
    return (
        jnp.where(has_ball, 0.0, turn),
        jnp.where(has_ball, 0.0, dash),
        kick,
        has_ball,
        shoots,
        jnp.where(has_ball & ~shoots & ~passes & dribbles, run_cycles, 0),
        jnp.where(intercepts, chase_dir, 0.0),
    )
