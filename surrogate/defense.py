"""The scripted defence: an agent2d-like goalie and defender.

The goalie guards the goal mouth on the ball's line and comes out for balls it can reach in
its penalty area; the defender holds a block between ball and goal and attacks any ball it
can reach within a few cycles, or a loose one it reaches about as soon as the attackers.
Neither kicks: a defender holding the ball ends the trial (CAPTURED_BY_DEFENSE, see `rules`).
Both tackle as agent2d's Bhv_BasicTackle does (`tackles`): a ball an attacker keeps within
reach of a defender's tackle is knocked away, to the touchline where it can.
"""

import functools

import jax
import jax.numpy as jnp
from flax import struct

from otlpp_jax import task
from surrogate import controllers, fitted, gating, physics, rules
from surrogate.features import AGENT, DEFENDER, GOALIE, TEAMMATE

GOALIE_MAX_Y = task.GOAL_HALF_WIDTH - 0.5
# Bhv_GoalieBasicMove's tolerances: on its line within 0.5 m of x; at its y within 0.5 m or 8%
# of the ball's distance; facing along the goal line within 7 degrees (it turns until within
# 5); it turns to the line first unless an attacker is within 7 m of a ball within 20 m and
# it is more than 1 m off its y or an attacker can kick the ball.
GOALIE_X_MARGIN = 0.5
# getBasicDashPower's zones (the attackers' frame): the ball short of x 30, on a wing beyond
# 20 m short of the penalty area line, or beyond 15 m on the goalie's side inside its depth.
GOALIE_FAR_BALL_X = task.PITCH_HALF_LENGTH - 22.5
GOALIE_WING_Y = 20.0
GOALIE_WIDE_BALL_Y = 15.0
GOALIE_Y_MARGIN_MIN = 0.5
GOALIE_Y_MARGIN_SHARE = 0.08
GOALIE_LINE_TOLERANCE = jnp.deg2rad(7.0)
GOALIE_TURN_TOLERANCE = jnp.deg2rad(5.0)
# doCorrectX: it steps to its line unless an attacker can kick the ball or reaches it within
# 4 cycles, while the ball is within 18 m.
GOALIE_CORRECT_X_CYCLES = 4
GOALIE_CORRECT_X_DISTANCE = 18.0
GOALIE_PRESSED_DISTANCE = 7.0
GOALIE_SETTLED_Y = 1.0
GOALIE_WATCH_DISTANCE = 20.0
# Bhv_GoalieBasicMove::getTargetPoint's places for a ball wide of the goal: seen from the
# near post at a sharp angle (beyond the post's side by 3 m, the line to it within 50 degrees
# of the goal line), a metre off the goal line at that post (RPole); near the goal line (8 m)
# and 2 m wide of the post, on the guard line just inside it (Pos(1)). Else on the guard line
# toward the ball's point 5 cycles on (fewer if an attacker reaches it sooner).
POLE_X = task.PITCH_HALF_LENGTH - 1.0
POLE_WIDE = task.GOAL_HALF_WIDTH + 3.0
POLE_ANGLE = jnp.deg2rad(50.0)
NEAR_LINE_DEPTH = 8.0
NEAR_LINE_WIDE = task.GOAL_HALF_WIDTH + 2.0
NEAR_LINE_Y = task.GOAL_HALF_WIDTH - 0.1
GOALIE_PREDICTION_CYCLES = 5
# doPrepareDeepCross: with its target this near a post and the ball over 60 degrees off the
# goal's axis, the goalie goes to its target (to within 0.5 m or 10% of the ball's distance),
# then faces the field 10 degrees off the axis.
DEEP_CROSS_MARGIN_SHARE = 0.1
DEEP_CROSS_Y = task.GOAL_HALF_WIDTH - 0.8
DEEP_CROSS_ANGLE = jnp.deg2rad(60.0)
CROSS_BODY_ANGLE = jnp.deg2rad(10.0)
# Bhv_GoalieChaseBall::is_ball_chase_situation: its danger area (CHASE_DANGER_DEPTH from the
# goal line, CHASE_DANGER_WIDE beyond the posts), where it gives way only to attackers
# CHASE_DANGER_CYCLES + 1 sooner within CHASE_DANGER_WITHIN; a ball nearer than
# CHASE_NEAR_DISTANCE it reaches within CHASE_NEAR_CYCLES; elsewhere its catch point inside the
# penalty area by 1 m + a tenth of the ball's distance, and no attacker CHASE_NEARER metres nearer.
CHASE_DANGER_DEPTH = 8.0
CHASE_DANGER_WIDE = 3.0
CHASE_DANGER_CYCLES = 3
CHASE_DANGER_WITHIN = 7
CHASE_NEAR_DISTANCE = 3.0
CHASE_NEAR_CYCLES = 3
CHASE_BOX_INSET = 1.0
CHASE_BOX_SHARE = 0.1
CHASE_NEARER = 2.0
SHOT_MIN_SPEED = 1.0  # m/cycle toward the goal line, and crossing it within the posts + 1 m
SHOT_POST_MARGIN = 1.0
# How far each defender (goalie, defender) reaches for the ball: catch area, kickable area.
REACH_RADII = jnp.array([rules.GOALIE_CATCH_AREA, task.KICKABLE_AREA])
FOUL_EXPONENT = 10.0  # a foul tackle, on a ball an attacker can kick (HFO never calls fouls)
TACKLE_POWER = 100.0 * 0.027  # max_tackle_power * tackle_power_rate, m/cycle
TACKLE_CYCLES = 10  # a tackler stands frozen this long, unless its foul tackle succeeded
MIN_TACKLE_PROBABILITY = 0.8  # agent2d's Bhv_BasicTackle(0.8, ...) in Bhv_BasicMove
# agent2d's TackleGenerator, coarser: 16 tackle directions relative to the body (it tries
# 40), ball paths looked at for 30 cycles (it looks 50; a tackled ball rolls 25-45 m, 80-95%
# of it in 30 cycles), and a free ball its opponents cannot reach counted as 1000 cycles away.
TACKLE_DIRECTIONS = jnp.linspace(-jnp.pi, jnp.pi, 16, endpoint=False)
TACKLE_HORIZON = 30
UNREACHED_CYCLES = 1000.0


@struct.dataclass
class DefenseParams:
    """How the defence plays (agent2d's RoleCenterBack and RoleGoalie, simplified)."""

    # Its block, a formation on the ball's position: x = block_depth + block_follow * ball x,
    # no deeper than block_max_x; y = block_offset + block_spread * ball y. As designed, 40%
    # of the way from the ball to the goal centre (x = 21 + 0.6 ball x, y = 0.6 ball y); real
    # HFO's base defender stands 2-3 m toward +y (`defense_view`).
    block_depth: float = 0.4 * task.PITCH_HALF_LENGTH
    block_follow: float = 0.6
    block_offset: float = 0.0
    block_spread: float = 0.6
    block_max_x: float = 47.5
    press_cycles: float = 3.0  # the defender attacks any ball it reaches within this many cycles
    chase_slack: float = 3.0  # ...or a loose ball it reaches at most this much after attackers
    goalie_line_x: float = 49.8  # the goalie guards on this line...
    goalie_pivot_x: float = 59.5  # ...where it meets the line from this point behind goal to ball
    goalie_slack: float = 2.0  # the goalie comes out unless attackers are this much faster


# The defence real HFO's base goalie and defender play: as designed, with the committed fit.
FITTED_DEFENSE = DefenseParams().replace(**fitted.values().get("defense", {}))
# Valid range of every DefenseParams field (the box the fit searches).
DEFENSE_BOUNDS = {
    "block_depth": (0.0, 40.0),
    "block_follow": (0.0, 1.0),
    "block_offset": (-8.0, 8.0),
    "block_spread": (0.0, 1.0),
    "block_max_x": (40.0, 52.0),
    "press_cycles": (0.0, 10.0),
    "chase_slack": (-3.0, 8.0),
    "goalie_line_x": (47.0, 52.0),
    "goalie_pivot_x": (53.0, 65.0),
    "goalie_slack": (-3.0, 6.0),
}


def slide_intercept(pos, vel, body, ball_pos, ball_vel, control=rules.GOALIE_CATCH_AREA):
    """(caught, along): whether the goalie reaches the ball's path in its penalty area (before
    the ball crosses the goal line) dashing
    only forwards or backwards along its body (rcsc's self intercept without a turn, which
    Body_Intercept takes when it is soonest), and the signed metres along the body to go: to
    the first such point, else to where it comes nearest the path (Bhv_GoalieChaseBall's
    slide move)."""
    cycles = jnp.arange(1, controllers.INTERCEPT_HORIZON + 1)
    path = controllers.ball_path(ball_pos, ball_vel)
    inertia = pos + vel * physics.travel(cycles, physics.PLAYER_DECAY)[:, None]
    offset = path - inertia
    direction = physics.unit(body)
    along = physics.dot(offset, direction)
    side = jnp.abs(offset[:, 0] * direction[1] - offset[:, 1] * direction[0])
    short = jnp.maximum(jnp.abs(along) - controllers.dash_reach(cycles), 0.0)
    in_play = rules.in_penalty_area(path) & jnp.cumprod(path[:, 0] <= task.PITCH_HALF_LENGTH)
    gap = jnp.where(in_play, side**2 + short**2, jnp.inf)
    caught = gap <= control**2
    target = jnp.where(jnp.any(caught), jnp.argmax(caught), jnp.argmin(gap))
    return jnp.any(caught), along[target]


def shot_on_goal(ball_pos, ball_vel):
    """Whether the ball rolls toward the goal mouth (Bhv_GoalieChaseBall's shoot moving)."""
    moving_in = ball_vel[0] > SHOT_MIN_SPEED
    crossing_y = ball_pos[1] + ball_vel[1] * (task.PITCH_HALF_LENGTH - ball_pos[0]) / jnp.where(
        moving_in, ball_vel[0], 1.0
    )
    return moving_in & (jnp.abs(crossing_y) < task.GOAL_HALF_WIDTH + SHOT_POST_MARGIN)


def goalie_target(ball_pos, ball_vel, params, reach_cycles, attacker_kicks):
    """Where the guarding goalie goes (Bhv_GoalieBasicMove::getTargetPoint): for the ball where
    the first player reaches it, the near post's danger point or goal-line point when the ball
    is wide of the goal, else its guard line (`goalie_line_x`) where it meets the line from
    `goalie_pivot_x` behind the goal to the ball's point a few cycles on."""
    attackers_reach = jnp.minimum(reach_cycles[AGENT], reach_cycles[TEAMMATE])
    first_reach = jnp.where(
        attacker_kicks, 0.0, jnp.minimum(attackers_reach, reach_cycles[DEFENDER])
    )
    base = ball_pos + ball_vel * physics.travel(first_reach)
    side = jnp.where(base[1] < 0.0, -1.0, 1.0)
    wide = jnp.abs(base[1])
    depth = task.PITCH_HALF_LENGTH - base[0]
    at_pole = (
        (wide > POLE_WIDE)
        & (depth > 0.0)
        & (depth < jnp.tan(POLE_ANGLE) * (wide - task.GOAL_HALF_WIDTH))
    )
    near_line = (depth < NEAR_LINE_DEPTH) & (wide > NEAR_LINE_WIDE)
    ahead = jnp.where(attacker_kicks, 0.0, jnp.minimum(GOALIE_PREDICTION_CYCLES, attackers_reach))
    point = base + ball_vel * physics.travel(ahead)
    share = (params.goalie_pivot_x - params.goalie_line_x) / jnp.maximum(
        params.goalie_pivot_x - point[0], 0.1
    )
    guard = jnp.stack(
        [params.goalie_line_x, jnp.clip(point[1] * share, -GOALIE_MAX_Y, GOALIE_MAX_Y)]
    )
    return jnp.select(
        [at_pole, near_line],
        [
            jnp.stack([POLE_X, side * (task.GOAL_HALF_WIDTH + 0.001)]),
            jnp.stack([params.goalie_line_x, side * NEAR_LINE_Y]),
        ],
        guard,
    )


def chases_ball(state, params, intercept_points, reach_cycles):
    """Whether the goalie comes out for the ball (Bhv_GoalieChaseBall::is_ball_chase_situation).
    With the ball's next position in the danger area (8 m from the goal line, within 3 m of
    the posts) it chases unless attackers reach it 4 cycles sooner, within 7; a ball within
    3 m it reaches in 3 always. Elsewhere it chases a shot it reaches first, or a ball it
    reaches inside its penalty area (by a tenth of the ball's distance + 1 m) that attackers
    do not reach `goalie_slack` cycles sooner, with no attacker 2 m nearer to where it
    catches it. (agent2d's cases of a defender with the ball are left out: that ends the
    trial.)"""
    ball = state.ball_pos
    me = state.pos[GOALIE]
    attackers = state.pos[jnp.array([AGENT, TEAMMATE])]
    own = reach_cycles[GOALIE]
    attackers_reach = jnp.minimum(reach_cycles[AGENT], reach_cycles[TEAMMATE])
    ball_distance = physics.norm(ball - me)
    following = ball + state.ball_vel
    in_danger = (following[0] > task.PITCH_HALF_LENGTH - CHASE_DANGER_DEPTH) & (
        jnp.abs(following[1]) < task.GOAL_HALF_WIDTH + CHASE_DANGER_WIDE
    )
    danger_chase = ((ball_distance < CHASE_NEAR_DISTANCE) & (own <= CHASE_NEAR_CYCLES)) | ~(
        (own > attackers_reach + CHASE_DANGER_CYCLES) & (attackers_reach < CHASE_DANGER_WITHIN)
    )
    catch_point = intercept_points[GOALIE]
    inset = CHASE_BOX_INSET + CHASE_BOX_SHARE * ball_distance
    in_box = (jnp.abs(catch_point[1]) <= rules.PENALTY_AREA_HALF_WIDTH - inset) & (
        catch_point[0] >= task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH + inset
    )
    nearest_attacker = jnp.min(physics.norm(attackers - catch_point))
    box_chase = (
        in_box
        & (attackers_reach > own - params.goalie_slack)
        & (nearest_attacker >= physics.norm(catch_point - me) - CHASE_NEARER)
    )
    shot = shot_on_goal(ball, state.ball_vel) & (own < attackers_reach)
    return jnp.where(in_danger, danger_chase, shot | box_chase)


def basic_dash_power(me, target, ball, ball_vel, stamina, attackers_reach):
    """Bhv_GoalieBasicMove::getBasicDashPower, the power the guarding goalie moves at: full
    more than 3 m off its target's x; else by the ball, in the attackers' frame: short of
    x 30 its recovery rate (half below 90% stamina); short of the penalty area line its rate
    on a wing beyond 20 m, half while the ball runs back, full with an attacker on it within
    3 cycles, else 0.6 (its rate x 0.7 below 70% stamina); in the penalty area's depth full
    unless the ball is wide on its own side (beyond 15 m), then its rate."""
    rate = physics.STAMINA_INC_MAX
    in_box_depth = jnp.where(
        (jnp.abs(ball[1]) < GOALIE_WIDE_BALL_Y) | (ball[1] * me[1] < 0.0), physics.MAX_POWER, rate
    )
    midfield = jnp.select(
        [
            jnp.abs(ball[1]) > GOALIE_WING_Y,
            ball_vel[0] < -1.0,
            attackers_reach <= 3,
            stamina < 0.7 * physics.STAMINA_MAX,
        ],
        [rate, 0.5 * rate, physics.MAX_POWER, 0.7 * rate],
        0.6 * physics.MAX_POWER,
    )
    far = jnp.where(stamina < 0.9 * physics.STAMINA_MAX, 0.5 * rate, rate)
    by_ball = jnp.select(
        [ball[0] < GOALIE_FAR_BALL_X, ball[0] < task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH],
        [far, midfield],
        in_box_depth,
    )
    return jnp.where(jnp.abs(me[0] - target[0]) > 3.0, physics.MAX_POWER, by_ball)


def walk_to(me, vel, body, target, power, dist_thr):
    """Bhv_GoToPointLookBall, reduced: no dash once the goalie's momentum alone leaves it
    within `dist_thr` of `target` (its inertia final point), else Body_GoToPoint at `power`
    (backwards to a point within 5 m behind it)."""
    there = physics.norm(physics.inertia_final_point(me, vel) - target) < dist_thr
    turn, dash = controllers.go_to(me, vel, body, target, power, back_dash=True, arrived=dist_thr)
    return jnp.where(there, 0.0, turn), jnp.where(there, 0.0, dash)


def goalie_command(state, params, intercept_points, reach_cycles):
    """The goalie's (turn, dash), agent2d's RoleGoalie reduced. It comes out for a ball it
    reaches first in its penalty area (Bhv_GoalieChaseBall), sliding along its body to the
    ball's path when it faces along the goal line; else it goes to its target
    (`goalie_target`), facing the field for a cross from wide (doPrepareDeepCross) and else
    along the goal line, moving sideways by dashing forwards or backwards
    (Bhv_GoalieBasicMove)."""
    ball = state.ball_pos
    me, vel, body = state.pos[GOALIE], state.vel[GOALIE], state.body[GOALIE]
    attackers = state.pos[jnp.array([AGENT, TEAMMATE])]
    attacker_distance = jnp.min(physics.norm(attackers - ball))
    attacker_kicks = attacker_distance <= task.KICKABLE_AREA
    target = goalie_target(ball, state.ball_vel, params, reach_cycles, attacker_kicks)
    attackers_reach = jnp.minimum(reach_cycles[AGENT], reach_cycles[TEAMMATE])
    comes_out = chases_ball(state, params, intercept_points, reach_cycles)
    along_line = jnp.abs(jnp.abs(physics.wrap_angle(body)) - jnp.pi / 2) < GOALIE_LINE_TOLERANCE
    caught, along = slide_intercept(me, vel, body, ball, state.ball_vel)
    slides = along_line & (caught | shot_on_goal(ball, state.ball_vel))
    along_power = jnp.clip(along / physics.DASH_POWER_RATE, -physics.MAX_POWER, physics.MAX_POWER)
    chase = controllers.go_to(me, vel, body, intercept_points[GOALIE], back_dash=True)

    # Guarding: doPrepareDeepCross, doCorrectX, doCorrectBodyDir, doGoToMovePoint,
    # doCorrectBodyDir (agent2d's doStopAtMovePoint and doMoveForDangerousState are left out).
    ball_distance = physics.norm(ball - me)
    near = jnp.maximum(GOALIE_Y_MARGIN_MIN, GOALIE_Y_MARGIN_SHARE * ball_distance)
    off_axis = jnp.abs(physics.heading(jnp.array(task.GOAL_CENTRE) - ball))  # from the goal's axis
    deep_cross = (jnp.abs(target[1]) >= DEEP_CROSS_Y) & (off_axis >= DEEP_CROSS_ANGLE)
    cross_margin = jnp.maximum(GOALIE_Y_MARGIN_MIN, DEEP_CROSS_MARGIN_SHARE * ball_distance)
    settled = physics.norm(physics.inertia_final_point(me, vel) - target) <= cross_margin
    cross_body = jnp.where(ball[1] < 0.0, jnp.pi - CROSS_BODY_ANGLE, CROSS_BODY_ANGLE - jnp.pi)
    y_gap = target[1] - me[1]
    at_y = jnp.abs(y_gap) < near
    # doCorrectBodyDir: along the goal line toward the ball's side, unless the ball is over
    # 60 degrees off the goal's axis; while an attacker near the ball presses, first only
    # within 1 m of its y with the ball loose, else after going to its y.
    line_angle = jnp.where(ball[1] + state.ball_vel[1] >= 0.0, jnp.pi / 2, -jnp.pi / 2)
    line_turn = physics.wrap_angle(line_angle - body)
    turns_to_line = (jnp.abs(line_turn) >= GOALIE_TURN_TOLERANCE) & (off_axis < DEEP_CROSS_ANGLE)
    pressed = (attacker_distance <= GOALIE_PRESSED_DISTANCE) & (
        ball_distance <= GOALIE_WATCH_DISTANCE
    )
    settled_y = (jnp.abs(y_gap) < GOALIE_SETTLED_Y) & ~attacker_kicks
    # Every guarding move at getBasicDashPower; doGoToMovePoint's sidestep no more than
    # reaches the target's y, its walk and doCorrectX's and doPrepareDeepCross's stop where
    # momentum takes the goalie within their thresholds (Bhv_GoToPointLookBall).
    power = basic_dash_power(
        me, target, ball, state.ball_vel, state.stamina[GOALIE], attackers_reach
    )
    sidestep = jnp.clip(y_gap * jnp.sign(jnp.sin(body)) / physics.DASH_POWER_RATE, -power, power)
    corrects_x = (jnp.abs(target[0] - me[0]) >= GOALIE_X_MARGIN) & (
        (~attacker_kicks & (attackers_reach >= GOALIE_CORRECT_X_CYCLES))
        | (ball_distance > GOALIE_CORRECT_X_DISTANCE)
    )
    # Each branch's (turn, dash), in agent2d's order; the first that applies is taken.
    conditions = [
        comes_out & slides,
        comes_out,
        deep_cross & ~settled,
        deep_cross,
        corrects_x,
        turns_to_line & (~pressed | settled_y),
        ~at_y & along_line,
        ~at_y,
        turns_to_line,
    ]
    commands = [
        (0.0, along_power),
        chase,
        walk_to(me, vel, body, target, power, cross_margin),
        (physics.wrap_angle(cross_body - body), 0.0),
        walk_to(me, vel, body, target, power, GOALIE_X_MARGIN),
        (line_turn, 0.0),
        (0.0, sidestep),
        walk_to(me, vel, body, target, power, near),
        (line_turn, 0.0),
    ]
    turn = jnp.select(conditions, [c[0] for c in commands], 0.0)
    dash = jnp.select(conditions, [c[1] for c in commands], 0.0)
    return turn, dash


def block_position(ball_pos, params):
    """Where the defender waits when it does not attack: its formation on the ball."""
    x = params.block_depth + params.block_follow * ball_pos[..., 0]
    y = params.block_offset + params.block_spread * ball_pos[..., 1]
    return jnp.stack([jnp.minimum(x, params.block_max_x), y], axis=-1)


def defender_command(state, params, intercept_points, reach_cycles):
    """The defender's (turn, dash, dash direction): attack a ball it can reach soon
    (`controllers.intercept_command`), else hold its block."""
    ball = state.ball_pos
    attackers_reach = jnp.minimum(reach_cycles[AGENT], reach_cycles[TEAMMATE])
    attacks = (reach_cycles[DEFENDER] <= params.press_cycles) | (
        (reach_cycles[DEFENDER] <= reach_cycles[GOALIE])
        & (reach_cycles[DEFENDER] < attackers_reach + params.chase_slack)
    )
    target = jnp.where(attacks, intercept_points[DEFENDER], block_position(ball, params))
    me, vel, body = state.pos[DEFENDER], state.vel[DEFENDER], state.body[DEFENDER]
    turn, dash = controllers.go_to(me, vel, body, target)
    chase_turn, chase_dash, chase_dir = controllers.intercept_command(
        me, vel, body, ball, state.ball_vel, (turn, dash)
    )
    return (
        jnp.where(attacks, chase_turn, turn),
        jnp.where(attacks, chase_dash, dash),
        jnp.where(attacks, chase_dir, 0.0),
    )


def defender_hold(state):
    """(kick velocity, whether it kicks) of the defender at the ball: agent2d's defender runs
    Bhv_ChainAction with it (role_center_back.cpp doKick), whose hold, dribble or pass to its
    goalie all keep the ball from the attackers; here `controllers.hold_kick`. A defender
    frozen by its tackle does not kick."""
    me = state.pos[DEFENDER]
    kicks = (physics.norm(state.ball_pos - me) <= task.KICKABLE_AREA) & (state.frozen[1] == 0)
    kick = controllers.hold_kick(
        me,
        state.vel[DEFENDER],
        state.body[DEFENDER],
        state.ball_pos,
        state.ball_vel,
        state.pos[jnp.array([AGENT, TEAMMATE])],
    )
    return kick, kicks


def _clip_to_pitch(start, end):
    """The point where the segment start -> end leaves the whole pitch, or `end` inside it."""
    bounds = jnp.array([task.PITCH_HALF_LENGTH, task.PITCH_HALF_WIDTH])
    step = end - start
    room = jnp.where(step > 0, bounds - start, -bounds - start)
    moving = jnp.abs(step) > 1e-6
    share = jnp.where(moving, room / jnp.where(moving, step, 1.0), jnp.inf)
    return start + jnp.clip(jnp.min(share, axis=-1), 0.0, 1.0)[..., None] * step


def tackle_push(pos, body, ball_pos, ball_vel, attackers):
    """The ball acceleration of agent2d's best tackle (TackleGenerator, the evaluation it
    uses): away from its own goal, to where the attackers reach the ball last, and to the
    touchline, where a ball that leaves the pitch before they reach it scores best."""
    ball_angle = physics.wrap_angle(physics.heading(ball_pos - pos) - body)
    power = TACKLE_POWER * (1.0 - 0.5 * jnp.abs(ball_angle) / jnp.pi)
    accels = (
        physics.unit(body + TACKLE_DIRECTIONS)
        * (power * (1.0 - jnp.abs(TACKLE_DIRECTIONS) / jnp.pi))[:, None]
    )
    vels = physics.limit(ball_vel + accels, physics.BALL_SPEED_MAX)
    cycles = jnp.arange(1, TACKLE_HORIZON + 1)
    travelled = physics.travel(cycles)
    # Paths as separate x and y planes (directions, cycles): XLA's CPU backend vectorises
    # these far better than a trailing axis of 2.
    path_x = ball_pos[0] + travelled[None] * vels[:, 0:1]
    path_y = ball_pos[1] + travelled[None] * vels[:, 1:2]
    outside = (jnp.abs(path_x) > task.PITCH_HALF_LENGTH) | (jnp.abs(path_y) > task.PITCH_HALF_WIDTH)
    # First cycles as minima over the cycle axis (cheaper than argmax on XLA's CPU backend).
    leaves = jnp.min(jnp.where(outside, cycles, UNREACHED_CYCLES), axis=1)
    reach = (physics.PLAYER_SPEED_MAX * cycles + task.KICKABLE_AREA + 0.5) ** 2
    reaches = functools.reduce(
        jnp.logical_or,
        [(path_x - x) ** 2 + (path_y - y) ** 2 <= reach for x, y in attackers],
    )
    first = jnp.min(jnp.where(reaches & (cycles < leaves[:, None]), cycles, UNREACHED_CYCLES), 1)
    reached = first < UNREACHED_CYCLES
    reach_travel = physics.travel(jnp.minimum(first, TACKLE_HORIZON))
    rest = ball_pos + vels / (1.0 - physics.BALL_DECAY)
    final = _clip_to_pitch(
        ball_pos, jnp.where(reached[:, None], ball_pos + reach_travel[:, None] * vels, rest)
    )
    goal = jnp.array(task.GOAL_CENTRE)
    off_goal = jnp.abs(physics.wrap_angle(physics.heading(goal - ball_pos) - physics.heading(vels)))
    goal_rate = 1.0 - jnp.exp(-(jnp.rad2deg(off_goal) ** 2) / (2.0 * 40.0**2))
    touchline = jnp.abs(final[:, 1])
    y_rate = jnp.where(
        touchline > task.PITCH_HALF_WIDTH - 0.1,
        1.0,
        jnp.exp(
            -((touchline - task.PITCH_HALF_WIDTH) ** 2) / (2.0 * (0.7 * task.PITCH_HALF_WIDTH) ** 2)
        ),
    )
    reach_rate = 1.0 - jnp.exp(-(first**2) / (2.0 * 30.0**2))
    across = jnp.where(
        jnp.abs(vels[:, 0]) > 1e-6, (task.PITCH_HALF_LENGTH - ball_pos[0]) / vels[:, 0], -1.0
    )
    own_goal = (rest[:, 0] > task.PITCH_HALF_LENGTH) & (
        jnp.abs(ball_pos[1] + across * vels[:, 1]) < task.GOAL_HALF_WIDTH + 1.0
    )
    score = jnp.where(own_goal, -1.0, goal_rate * y_rate * reach_rate)
    return accels[jnp.argmax(score)]


def tackles(key, state, reach_cycles):
    """(tackling, success, foul, push): which defender (goalie, defender) tackles this
    cycle, whether it succeeds, whether it is a foul tackle, and the ball acceleration. As
    agent2d's Bhv_BasicTackle: when the success chance is at least 0.8, the ball is beyond
    its own reach, and an attacker can kick it or the attackers reach it 3 cycles before
    both defenders; outside its penalty area on a ball an attacker can kick it tackles with
    a foul (the larger area, and no freeze after a success)."""
    defenders = jnp.array([GOALIE, DEFENDER])
    pos, body, ball = state.pos[defenders], state.body[defenders], state.ball_pos
    attackers = state.pos[jnp.array([AGENT, TEAMMATE])]
    attacker_kicks = jnp.any(physics.norm(attackers - ball) <= task.KICKABLE_AREA)
    foul = attacker_kicks & ~rules.in_penalty_area(ball)
    chance = physics.tackle_probability(
        pos, body, ball, jnp.where(foul, FOUL_EXPONENT, physics.TACKLE_EXPONENT)
    )
    attackers_reach = jnp.minimum(reach_cycles[AGENT], reach_cycles[TEAMMATE])
    outrun = jnp.all(attackers_reach < reach_cycles[defenders] - 3)
    out_of_reach = physics.norm(pos - ball) > REACH_RADII
    tackling = (
        (chance >= MIN_TACKLE_PROBABILITY)
        & out_of_reach
        & (attacker_kicks | outrun)
        & (state.frozen == 0)
    )
    # One tackle a cycle, by the likelier tackler (both in range of one ball is rare).
    tackler = jnp.argmax(jnp.where(tackling, chance, -1.0))
    tackling = tackling & (jnp.arange(2) == tackler)
    success = tackling & (jax.random.uniform(key, (2,)) < chance)
    # The push is searched only where a tackle succeeds (`gating.where_needed`: zero elsewhere).
    push = gating.where_needed(
        jnp.any(success), tackle_push, pos[tackler], body[tackler], ball, state.ball_vel, attackers
    )
    return tackling, success, foul, push
