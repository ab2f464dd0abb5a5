"""Behaviour primitives shared by the agent's actions and the scripted players.

Each returns one player's `Command` fields (turn, dash, kick velocity, kicks) for one cycle,
built from rcssserver's three basic commands, the way agent2d's behaviours are.
"""

import functools

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate import physics, rules

# A player turns before dashing when its target lies further off its body than this.
TURN_THRESHOLD = jnp.deg2rad(25.0)
ARRIVED_DISTANCE = 0.5
INTERCEPT_HORIZON = 30
DRIBBLE_ANGLES = jnp.deg2rad(jnp.array([0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0]))
# agent2d's ShortDribbleGenerator traps the ball after 2, 3 or 4 dashes: spots at these
# shares of the dribble distance (the longest).
DRIBBLE_DASH_SHARES = jnp.array([0.5, 0.75, 1.0])
FIELD_VALUE_RADIUS = 40.0  # agent2d's field evaluator counts goal distance inside this
DRIBBLE_PACE = 0.7  # metres per cycle the ball rolls ahead of a dribbler...
DRIBBLE_RUN_CYCLES = 3  # ...who runs after it this long before kicking again (agent2d's 2-4 dashes)
DRIBBLE_PITCH_MARGIN = 0.5  # IntentionNormalDribble ends for a ball next this near the line
# Where agent2d's kick table may park the ball between kicks (rcsc KickTable's near and far
# rings: 8 and 12 directions at 0.595 m and 0.875 m from the kicker).
KICK_STATES = jnp.concatenate(
    [
        radius * physics.unit(jnp.linspace(0.0, 2 * jnp.pi, count, endpoint=False))
        for radius, count in ((0.595, 8), (0.875, 12))
    ]
)
# Body_SmartKick's speed thresholds: the first kick speed a course needs, as a fraction of
# the speed wanted (HFO's SHOOT 0.99, agent2d's pass 0.96); dribbles kick once.
SHOT_SPEED_FRACTION = 0.99
PASS_SPEED_FRACTION = 0.96
PARK_GAIN = 0.15  # m/cycle a parking kick must add to the shot's speed
SPEED_TOLERANCE = 1e-4  # a kick sequence reaches its speed within this (float32)
# agent2d's reach estimates (FieldAnalyzer, ShootGenerator): a player's top speed from full
# dashes (rcsc realSpeedMax: dash power rate x max power / (1 - decay)), the cycles it loses
# accelerating from rest to it, and how it turns.
REAL_SPEED_MAX = min(
    physics.DASH_POWER_RATE * physics.MAX_POWER / (1.0 - physics.PLAYER_DECAY),
    physics.PLAYER_SPEED_MAX,
)
DASH_LAG = physics.PLAYER_DECAY / (1.0 - physics.PLAYER_DECAY)
TURN_MARGIN = jnp.deg2rad(15.0)
DRIBBLE_TURN_MARGIN = jnp.deg2rad(10.0)  # a dribbler turns until within 10 degrees
DRIBBLE_TRAP_AHEAD = 0.525  # agent2d's dribble traps the ball this far in front of the body
HOLD_WATCH_DISTANCE = 4.05  # Body_HoldBall minds opponents this near the ball
BACK_DASH_DISTANCE = 5.0
MAX_TURNS = 3
GOALIE_CONTROL_SHARE = 0.9  # dashes end this share of the control area short of the ball
FIELD_CONTROL_SHARE = 0.8
CATCH_BUFFER = 0.15
SEEN_DISTANCE_NOISE = 0.02  # maybeGoalieCatch: 2% of the goalie's distance from the shooter
SHOT_WATCH_MIN_X = task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH - 30.0
NO_DEFENDER_MARGIN = 100.0  # the margin of a course no defender is watched on
# ShootGenerator raises a course's first speed 0.3 m/cycle at a time up to full speed, from
# (distance + 5) x (1 - ball decay), the kicker's one-kick speed or 1.5, whichever is fastest
# (shoot_generator.cpp createShoot's loop), keeping every safe one until one no defender may
# reach; the last two speeds find a safe course wherever its whole search does on real base x
# noop's kicks near the goal (2026-12-24).
SHOT_SPEED_MIN = 1.5
SHOT_SPEED_STEP = 0.3
SHOT_SPEED_TOLERANCE = 0.001  # createShoot's: the ladder's top, a one-kick course
SHOT_ONE_KICK_BONUS = 50.0  # evaluateCourses: a course one kick reaches
SHOT_NEVER_REACH_BONUS = 100.0  # ...and one the goalie (or a field player) never reaches
# agent2d's strict pass check (StrictCheckPassGenerator), reduced: the direct pass; leading
# passes to 8 directions at 2.2 and 4.4 m from the receiver (it tries 24 x 4 at 1.1 m steps);
# through passes into the space 6-30 m from the receiver within 40 degrees of the x axis (it
# tries 15 directions x 13 distances 2 m apart; here every 10 degrees and 4 m). The ball speeds
# the receiver controls: kickable area + 1.8 (direct) or 1.5 (leading, through) of a dash, at
# most a full-speed kick after 3, 4 or 6 cycles. Opponents are watched for PASS_HORIZON cycles,
# a through pass's longest receive step.
PASS_LEAD_ANGLES = jnp.linspace(0.0, 2 * jnp.pi, 8, endpoint=False)
PASS_LEAD_DISTANCES = jnp.array([2.2, 4.4])
THROUGH_PASS_ANGLES = np.deg2rad(np.linspace(-40.0, 40.0, 9))
THROUGH_PASS_DISTANCES = np.arange(6.0, 30.5, 4.0)
DIRECT, LEADING, THROUGH = 0, 1, 2
PASS_KINDS = np.repeat(
    [DIRECT, LEADING, THROUGH],
    [
        1,
        PASS_LEAD_ANGLES.size * PASS_LEAD_DISTANCES.size,
        THROUGH_PASS_ANGLES.size * THROUGH_PASS_DISTANCES.size,
    ],
)
PASS_MAX_DISTANCE = 0.8 * physics.BALL_SPEED_MAX / (1.0 - physics.BALL_DECAY)
THROUGH_PASS_BALL_DISTANCE = (5.0, 0.9 * physics.BALL_SPEED_MAX / (1.0 - physics.BALL_DECAY))
# createPassCommon's limits by kind (direct, leading, through): the fewest ball steps, the
# slower passes tried after the fastest, the slowest first and arrival speeds, the fastest
# arrival speed, and how far inside the touch and goal lines the spot must lie.
PASS_MIN_STEPS = np.array([3.0, 4.0, 6.0])
PASS_EXTRA = np.array([2, 3, 3])
PASS_MIN_FIRST_SPEED = np.array([REAL_SPEED_MAX, REAL_SPEED_MAX, 1.4])
PASS_MIN_RECEIVE = np.array([REAL_SPEED_MAX, 0.001, 0.001])
PASS_MAX_RECEIVE = np.array(
    [
        min(physics.BALL_SPEED_MAX * physics.BALL_DECAY**cycles, task.KICKABLE_AREA + 0.6 * dash)
        for cycles, dash in ((3, 1.8), (4, 1.5), (6, 1.5))
    ]
)
PASS_EDGE = np.array([1.5, 3.0, 1.5])
# A receiver this fast (m/cycle) running within this angle of a through pass's way saves a step.
THROUGH_PASS_RUNNING_SPEED = 0.2
THROUGH_PASS_RUNNING_ANGLE = np.deg2rad(15.0)
PASS_RECEIVER_TURN_ANGLE = jnp.deg2rad(30.0)
PASS_HORIZON = 36
PASS_EXTRA_STEPS = int(PASS_EXTRA.max())


def dribble_runs_end(pos, vel, body, ball_pos, ball_vel):
    """Whether the agent's and the teammate's runs after their dribble kicks end this cycle
    (IntentionNormalDribble::finished): another player (a teammate or an opponent) has the
    ball in reach, or the ball's next position lies within 0.5 m of the pitch's edge or past
    it; or the runner's own next full dash along its body would run into the ball (its
    doDash's collision check clears the intention, so the runner kicks or intercepts instead:
    real base and helios do not collide with the ball they run onto). `pos`, `vel` and `body`
    are (agent, teammate, goalie, defender)'s."""
    kickable = physics.norm(ball_pos - pos) <= task.KICKABLE_AREA
    ball_next = ball_pos + ball_vel
    out = (jnp.abs(ball_next[0]) > task.PITCH_HALF_LENGTH - DRIBBLE_PITCH_MARGIN) | (
        jnp.abs(ball_next[1]) > task.PITCH_HALF_WIDTH - DRIBBLE_PITCH_MARGIN
    )
    opponent = jnp.any(kickable[2:])
    dashed = pos[:2] + vel[:2] + physics.full_dash_accel(body[:2])
    collides = physics.norm(ball_next - dashed) < task.PLAYER_SIZE + task.BALL_SIZE
    return out | opponent | jnp.stack([kickable[1], kickable[0]]) | collides


def go_to(
    pos, vel, body, target, power=physics.MAX_POWER, back_dash=False, arrived=ARRIVED_DISTANCE
):
    """Turn toward `target`, or dash to it when facing it, until within `arrived` metres
    (agent2d's Body_GoToPoint and its dist_thr); with `back_dash`, a target within 5 m behind
    the body is reached dashing backwards."""
    offset = target - (pos + vel)
    distance = physics.norm(offset)
    turn = physics.wrap_angle(physics.heading(offset) - body)
    backwards = (
        back_dash & (distance < BACK_DASH_DISTANCE) & (jnp.abs(turn) > jnp.pi - TURN_THRESHOLD)
    )
    needs_turn = (jnp.abs(turn) > TURN_THRESHOLD) & (distance > 1.0) & ~backwards
    there = distance < arrived
    dash = jnp.where(needs_turn | there, 0.0, jnp.minimum(power, distance * 100.0))
    return jnp.where(needs_turn & ~there, turn, 0.0), jnp.where(backwards, -dash, dash)


def kick_velocity(ball_pos, target, end_speed):
    """Ball velocity that sends the ball to `target`, arriving at `end_speed` m/cycle."""
    offset = target - ball_pos
    speed = physics.kick_speed_to_reach(physics.norm(offset), end_speed)
    return physics.unit(physics.heading(offset)) * speed[..., None]


def dribble_kick(ball_pos, target):
    """Ball velocity that rolls the ball to `target` at about a running player's pace, so the
    dribbler arrives with it (agent2d's dribble kicks for a trap point a few dashes ahead)."""
    offset = target - ball_pos
    distance = physics.norm(offset)
    cycles = jnp.maximum(distance / DRIBBLE_PACE, 1.0)
    speed = distance * (1.0 - physics.BALL_DECAY) / (1.0 - physics.BALL_DECAY**cycles)
    return (
        physics.unit(physics.heading(offset))
        * jnp.minimum(speed, physics.BALL_SPEED_MAX)[..., None]
    )


DRIBBLE_TO_DASHES = 2  # HFO's DRIBBLE_TO is Body_Dribble(target, 1.0, max power, 2 dashes)
# The dribbler dashes on while the ball stays this far inside its reach next cycle, and
# half the noise more (Body_Dribble2008's canKickAfterDash).
DRIBBLE_KEEP_MARGIN = 0.2
# rcssserver's catchable area (ServerParam::catchableArea).
CATCHABLE_AREA = float(np.hypot(0.5, 1.2))


def _dashed_velocity(vel, heading, power):
    """A player's velocity after a dash of `power` along `heading` (noiseless, full stamina)."""
    accel = physics.unit(heading) * (physics.DASH_POWER_RATE * jnp.asarray(power))[..., None]
    return physics.limit(vel + accel, physics.PLAYER_SPEED_MAX)


def close_dribble_kick(pos, vel, ball_pos, direction, ahead):
    """Ball velocity of Body_Dribble2008's doKickDashes, its kick when `keep_dribble_kick`
    finds none: the ball lies `ahead` metres in front of the dribbler after the kick cycle and
    DRIBBLE_TO_DASHES full dashes along `direction` (a heading)."""
    position, velocity = pos + vel, vel * physics.PLAYER_DECAY  # the kick cycle coasts
    for _ in range(DRIBBLE_TO_DASHES):
        velocity = _dashed_velocity(velocity, direction, physics.MAX_POWER)
        position, velocity = position + velocity, velocity * physics.PLAYER_DECAY
    trap = position + physics.unit(direction) * ahead
    return (trap - ball_pos) / physics.travel(DRIBBLE_TO_DASHES + 1)


# Body_Dribble2008's dodge (librcsc body_dribble2008.cpp, HFO's DRIBBLE_TO with 2 dashes).
DODGE_CONSIDER_DISTANCE = min(physics.PLAYER_SPEED_MAX * DRIBBLE_TO_DASHES * 1.5, 10.0)
DODGE_TARGET_DISTANCE = 6.0
AVOID_RADIUS = 4.4
AVOID_OPPONENT_DISTANCE = 5.0
AVOID_WATCH_DISTANCE = 20.0
AVOID_KICK_DISTANCE = 2.0
# getAvoidAngle's search: the target direction, then +-36, +-72, ... degrees, alternating
# from the side of the dribbler's y (10 divisions).
AVOID_TURNS = jnp.deg2rad(36.0 * ((jnp.arange(1, 10) + 1) // 2))
AVOID_SIGNS = jnp.where(jnp.arange(1, 10) % 2 == 1, 1.0, -1.0)
# The least crowded point's grid: offsets of up to 8 m (x from the first that is not behind
# x = 30 by more than 8 m), every metre.
CONGESTION_OFFSETS = jnp.arange(17.0)


def _angle_off(angle, reference):
    """|angle - reference| in [0, pi]."""
    return jnp.abs(physics.wrap_angle(angle - reference))


def _clear_of(sub_target, pos, angle, opponents, angle_margin, space):
    """No opponent within AVOID_WATCH_DISTANCE is both nearer than AVOID_OPPONENT_DISTANCE
    and within `angle_margin` (radians, or one per opponent) of `angle`, or within `space`
    metres of `sub_target`."""
    offset = opponents - pos
    distance = physics.norm(offset)
    watched = distance <= AVOID_WATCH_DISTANCE
    toward = (distance < AVOID_OPPONENT_DISTANCE) & (
        _angle_off(physics.heading(offset), angle) < angle_margin
    )
    crowded = physics.norm(opponents - sub_target) < space
    return ~jnp.any(watched & (toward | crowded))


def dodges(pos, target, opponents):
    """Body_Dribble2008::isDodgeSituation: an opponent 0.6 m to two dashes away within 20
    degrees of `target`'s direction, nearer than 1 m, nearer than 1.5 m within 120 degrees,
    or within DODGE_CONSIDER_DISTANCE and 60 degrees (more when it is over 3 m away)."""
    target_angle = physics.heading(target - pos)
    offset = opponents - pos
    distance = physics.norm(offset)
    off = jnp.rad2deg(_angle_off(physics.heading(offset), target_angle))
    in_sector = (distance >= 0.6) & (distance <= 2 * REAL_SPEED_MAX) & (off <= 20.0)
    buffer = jnp.where(
        (distance < DODGE_CONSIDER_DISTANCE) & (distance > 3.0), 30.0 / distance, 0.0
    )
    obstacle = (
        (distance < 1.0)
        | ((distance < 1.5) & (off < 120.0))
        | ((distance < DODGE_CONSIDER_DISTANCE) & (off < 60.0 + buffer))
    )
    return jnp.any(in_sector | obstacle)


def avoid_angle(pos, body, target_angle, opponents):
    """Body_Dribble2008::getAvoidAngle: with an opponent within 3 m, the body's line (ahead,
    then behind) if it is clear; else the first clear direction of AVOID_TURNS around
    `target_angle` that neither leaves the pitch nor goes back (before x = 30); else toward
    the least crowded point of an 8 m grid around the dribbler."""
    distance = physics.norm(opponents - pos)
    body_lines = body + jnp.array([0.0, jnp.pi])
    body_subs = pos + AVOID_RADIUS * physics.unit(body_lines)
    body_in = (jnp.abs(body_subs[:, 0]) <= task.PITCH_HALF_LENGTH - 1.8) & (
        jnp.abs(body_subs[:, 1]) <= task.PITCH_HALF_WIDTH - 1.8
    )
    body_clear = jax.vmap(
        lambda sub, angle: _clear_of(sub, pos, angle, opponents, jnp.deg2rad(30.0), 3.0)
    )(body_subs, body_lines)
    body_ok = (jnp.min(distance) < 3.0) & body_in & body_clear

    side = jnp.where(pos[1] < 0.0, -1.0, 1.0)
    angles = target_angle + side * AVOID_SIGNS * AVOID_TURNS
    subs = pos + AVOID_RADIUS * physics.unit(angles)
    edge = task.KICKABLE_AREA + 0.2
    in_pitch = (jnp.abs(subs[:, 0]) <= task.PITCH_HALF_LENGTH - edge) & (
        jnp.abs(subs[:, 1]) <= task.PITCH_HALF_WIDTH - edge
    )
    back = (subs[:, 0] < 30.0) & (subs[:, 0] < pos[0] - 2.0)
    margin = jnp.deg2rad(60.0 + jnp.minimum(120.0, 5.8 / jnp.maximum(distance, 1e-3)))
    clear = jax.vmap(
        lambda sub, angle: _clear_of(sub, pos, angle, opponents, margin, AVOID_RADIUS)
    )(subs, angles)
    ok = in_pitch & ~back & clear

    x_start = jnp.clip(30.0 - pos[0], -8.0, 0.0)
    xs = x_start + CONGESTION_OFFSETS
    ys = CONGESTION_OFFSETS - 8.0
    # The grid by x and y component, one opponent at a time (no minor axes of 2 to reduce).
    grid_x, grid_y = pos[0] + jnp.repeat(xs, len(ys)), pos[1] + jnp.tile(ys, len(xs))
    valid = (
        (jnp.repeat(xs, len(ys)) < 8.5)
        & (jnp.abs(grid_x) <= task.PITCH_HALF_LENGTH - 2.0)
        & (jnp.abs(grid_y) <= task.PITCH_HALF_WIDTH - 2.0)
    )
    crowding = 0.0
    for opponent_x, opponent_y in opponents:
        squared = (grid_x - opponent_x) ** 2 + (grid_y - opponent_y) ** 2
        crowding = crowding + jnp.where(squared <= 15.0**2, 1.0 / squared, 0.0)
    least = jnp.argmin(jnp.where(valid, crowding, jnp.inf))
    fallback = jnp.arctan2(grid_y[least] - pos[1], grid_x[least] - pos[0])
    return jnp.select(
        [body_ok[0], body_ok[1], jnp.any(ok)],
        [body_lines[0], body_lines[1], angles[jnp.argmax(ok)]],
        fallback,
    )


def dodge_target(pos, body, target, opponents):
    """(where DRIBBLE_TO dribbles this cycle, whether it kicks the ball away at once, the
    avoid direction), Body_Dribble2008::doDodge: with an opponent in the way (`dodges`), a
    point DODGE_TARGET_DISTANCE along `avoid_angle`, shortened to stay 1 m inside the pitch,
    and an avoid kick (`avoid_kick`) when an opponent within the kickable area + 0.3 m is
    less than 90 degrees off that direction; else `target` itself."""
    angle = avoid_angle(pos, body, physics.heading(target - pos), opponents)
    offset = DODGE_TARGET_DISTANCE * physics.unit(angle)
    # Shortened for x, then (as agent2d does, from the first shortening) for y.
    over_x = jnp.abs(pos[0] + offset[0]) - (task.PITCH_HALF_LENGTH - 1.0)
    rate = jnp.where(over_x > 0.0, 1.0 - over_x / jnp.maximum(jnp.abs(offset[0]), 1e-6), 1.0)
    over_y = jnp.abs(pos[1] + rate * offset[1]) - (task.PITCH_HALF_WIDTH - 1.0)
    rate = jnp.where(over_y > 0.0, 1.0 - over_y / jnp.maximum(jnp.abs(offset[1]), 1e-6), rate)
    dodge = dodges(pos, target, opponents)
    relative = opponents - pos
    emergency = jnp.any(
        (physics.norm(relative) < task.KICKABLE_AREA + 0.3)
        & (_angle_off(physics.heading(relative), angle) <= jnp.pi / 2)
    )
    return jnp.where(dodge, pos + offset * rate, target), dodge & emergency, angle


def avoid_kick(pos, vel, body, ball_pos, angle):
    """Body_Dribble2008::doAvoidKick: the ball toward the point AVOID_KICK_DISTANCE along
    `angle` at 0.7 m/cycle when the dribbler dashes that way next, 0.5 after one turn, 0.3
    after more."""
    spot = pos + AVOID_KICK_DISTANCE * physics.unit(angle)
    off = _angle_off(physics.heading(spot - physics.inertia_final_point(pos, vel)), body)
    margin = jnp.maximum(
        jnp.deg2rad(12.0), jnp.arctan2(task.KICKABLE_AREA * 0.8, AVOID_KICK_DISTANCE)
    )
    turnable = physics.MAX_MOMENT / (
        1.0 + physics.INERTIA_MOMENT * physics.norm(vel) * physics.PLAYER_DECAY
    )
    speed = jnp.select(
        [(off < margin) | (off > jnp.pi - margin), (off < turnable) | (off > jnp.pi - turnable)],
        [0.7, 0.5],
        0.3,
    )
    return physics.unit(physics.heading(spot - ball_pos)) * speed


def keeps_ball(pos, vel, body, dash, ball_pos, ball_vel):
    """Body_Dribble2008's doTurn and canKickAfterDash, without the defenders
    (`defence_threatens`): this cycle's `dash` (0 for a turn) leaves the ball within reach
    next cycle, by 0.2 m and the noise's half, clear of the body and the lines by 0.2 m,
    and for a dash less than 150 degrees off it, so the dribbler moves instead of kicking."""
    velocity = _dashed_velocity(vel, body, dash)
    mine, ball_next = pos + velocity, ball_pos + ball_vel
    gap = physics.norm(ball_next - mine)
    noise = 0.5 * (
        physics.norm(velocity) * physics.PLAYER_RAND + physics.norm(ball_vel) * physics.BALL_RAND
    )
    accel_angle = jnp.where(dash < 0.0, body + jnp.pi, body)
    ahead = _angle_off(physics.heading(ball_next - mine), accel_angle) < jnp.deg2rad(150.0)
    on_pitch = (jnp.abs(ball_next[0]) <= task.PITCH_HALF_LENGTH - 0.2) & (
        jnp.abs(ball_next[1]) <= task.PITCH_HALF_WIDTH - 0.2
    )
    return (
        (gap < task.KICKABLE_AREA - noise - DRIBBLE_KEEP_MARGIN)
        & (gap - noise > task.PLAYER_SIZE + task.BALL_SIZE)
        & ((dash == 0.0) | ahead)
        & on_pitch
    )


def defence_threatens(pos, ball_next, opp_pos, opp_vel, opp_body, goalie, cycles, tackling):
    """canKickAfterDash's defender checks, for the ball's next position `ball_next`: one
    reaches the ball within a cycle, or one
    within 8 m, not mid-tackle, could tackle `ball_next` with a chance over 0.6, or reach
    it within one dash (its control area: the catchable area for the goalie with both in
    the penalty area)."""
    opp_next = opp_pos + opp_vel
    offset = ball_next - opp_next
    cos, sin = jnp.cos(opp_body), jnp.sin(opp_body)
    ahead = offset[..., 0] * cos + offset[..., 1] * sin  # the ball in each defender's axes
    side = -offset[..., 0] * sin + offset[..., 1] * cos
    tackles = physics.tackle_probability(opp_next, opp_body, ball_next, physics.TACKLE_EXPONENT)
    tackles = tackles > 0.6
    in_box = rules.in_penalty_area(opp_pos) & rules.in_penalty_area(ball_next)
    control = jnp.where(goalie & in_box, CATCHABLE_AREA, task.KICKABLE_AREA) + 0.1
    accel = physics.MAX_POWER * physics.DASH_POWER_RATE
    reaches = (jnp.abs(side) < control) & (
        (jnp.abs(ahead) < accel)
        | (jnp.hypot(ahead + accel, side) < control)
        | (jnp.hypot(ahead - accel, side) < control)
    )
    closes = (
        (jnp.abs(side) < physics.TACKLE_WIDTH)
        & (ahead > 0.0)
        & (ahead - accel < physics.TACKLE_DIST + 0.1)
    )
    near = (physics.norm(opp_pos - pos) <= 8.0) & ~tackling
    return jnp.any(cycles <= 1) | jnp.any(near & (tackles | reaches | closes))


# Body_Dribble2008::doKickDashesWithBall's search: where the kick puts the ball next cycle, on
# rings around the dribbler (10 distances from touching to beyond reach, arcs 0.1 m apart,
# 240 degrees around the dash inside reach, 160 beyond), each rolled on over KEEP_DASHES dashes.
KEEP_DASHES = 12  # createSelfCache(max(12, dash_count))
KEEP_DISTANCES = np.linspace(task.PLAYER_SIZE + task.BALL_SIZE + 0.15, task.KICKABLE_AREA + 0.2, 10)


def _keep_offsets():
    """(angle offsets from the dash, radians, (distances, most angles); which are searched)."""
    steps = 0.1 / KEEP_DISTANCES
    ranges = np.deg2rad(np.where(KEEP_DISTANCES < task.KICKABLE_AREA - 0.1, 240.0, 160.0))
    counts = np.ceil(ranges / steps).astype(int) + 1
    index = np.arange(counts.max())
    offsets = (index[None] - counts[:, None] // 2) * steps[:, None]
    return offsets, index[None] < counts[:, None]


KEEP_OFFSETS, KEEP_SEARCHED = _keep_offsets()
KEEP_PITCH = (task.PITCH_HALF_LENGTH - 0.2, task.PITCH_HALF_WIDTH - 0.2)
OPPONENT_KICKABLE = task.KICKABLE_AREA + 0.2  # existKickableOpponent's reach


def _on_keep_pitch(x, y):
    return (jnp.abs(x) <= KEEP_PITCH[0]) & (jnp.abs(y) <= KEEP_PITCH[1])


def _opponent_reach(x, y, opp_pos, goalie):
    """existKickableOpponent for ball positions (`x`, `y`) (same shapes): (an opponent can
    kick it or the goalie catch it, how far the nearest is beyond its reach or the goalie's).
    One opponent at a time: XLA's CPU reduces over a minor axis of 2 slowly."""
    in_area = (x >= task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH) & (
        jnp.abs(y) <= rules.PENALTY_AREA_HALF_WIDTH
    )
    reaches, beyond = False, jnp.inf
    for (opp_x, opp_y), is_goalie in zip(opp_pos, goalie, strict=True):
        distance = jnp.sqrt((x - opp_x) ** 2 + (y - opp_y) ** 2 + 1e-12)
        catches = is_goalie & in_area
        reaches = reaches | (distance < OPPONENT_KICKABLE) | (catches & (distance < CATCHABLE_AREA))
        beyond = jnp.minimum(
            beyond, jnp.minimum(distance, jnp.where(catches, distance - CATCHABLE_AREA, jnp.inf))
        )
    return reaches, beyond


def keep_dribble_kick(pos, vel, body, ball_pos, ball_vel, opp_pos, goalie):
    """(whether a kick was found, its ball velocity) of Body_Dribble2008::doKickDashesWithBall
    (DRIBBLE_TO with the ball out of reach after a dash): of the kicks that keep the ball in
    reach, clear of the body and of every opponent for the most dashes on (simulateKickDashes),
    the one rolling it furthest forward when opponents are over 5 m away, else the one
    keeping it furthest from them. Opponents over 30 m away are not minded.

    The dashes are a scan, as agent2d's loop is, over all kicks at once by x and y component:
    this is the surrogate's largest search, and XLA's CPU fusion of one (kicks, dashes) array
    recomputed every kick's sines in each of its loops (3x slower)."""
    start = pos + vel  # the kick cycle coasts
    position, velocity, path = start, vel * physics.PLAYER_DECAY, []
    for _ in range(KEEP_DASHES):
        velocity = _dashed_velocity(velocity, body, physics.MAX_POWER)
        position = position + velocity
        path.append(position)
        velocity = velocity * physics.PLAYER_DECAY
    path = jnp.stack(path)  # the dribbler after each dash
    minded = physics.norm(opp_pos - pos) <= 30.0
    opp_pos = jnp.where(minded[:, None], opp_pos, jnp.inf)

    cos, sin = jnp.cos(body), jnp.sin(body)
    # Each kick's first ball position, its angle off the body by the sum formulas: the
    # offsets' sines are constants, so no loop that reads a kick recomputes one.
    offsets = KEEP_OFFSETS.reshape(-1)
    distances = np.repeat(KEEP_DISTANCES, KEEP_OFFSETS.shape[1])
    along = jnp.asarray(distances * np.cos(offsets), jnp.float32)
    across = jnp.asarray(distances * np.sin(offsets), jnp.float32)
    first_x = start[0] + along * cos - across * sin
    first_y = start[1] + along * sin + across * cos
    kick_x, kick_y = first_x - ball_pos[0], first_y - ball_pos[1]
    accel = jnp.sqrt((kick_x - ball_vel[0]) ** 2 + (kick_y - ball_vel[1]) ** 2 + 1e-12)
    kickable, first_gap = _opponent_reach(first_x, first_y, opp_pos, goalie)
    feasible = (
        jnp.asarray(KEEP_SEARCHED).reshape(-1)
        & _on_keep_pitch(first_x, first_y)
        & (jnp.sqrt(kick_x**2 + kick_y**2 + 1e-12) <= physics.BALL_SPEED_MAX)
        & (accel <= physics.kick_accel(pos, body, ball_pos))
        & ~kickable
    )
    collide = task.PLAYER_SIZE + task.BALL_SIZE

    def dash(carry, at):
        """One dash on: the ball rolled on from `first` at the kick's speed, decayed."""
        holding, dashes, nearest, last_x, last_y = carry
        rolled, dribbler, my_travel, second = at
        ball_x, ball_y = first_x + rolled * kick_x, first_y + rolled * kick_y
        offset_x, offset_y = ball_x - dribbler[0], ball_y - dribbler[1]
        ahead = offset_x * cos + offset_y * sin  # the ball in the dash's axes
        side = -offset_x * sin + offset_y * cos
        gap = jnp.hypot(ahead, side)
        ball_travel = jnp.sqrt((ball_x - ball_pos[0]) ** 2 + (ball_y - ball_pos[1]) ** 2 + 1e-12)
        opponent_reaches, opponent_gap = _opponent_reach(ball_x, ball_y, opp_pos, goalie)
        kept = (
            _on_keep_pitch(ball_x, ball_y)
            & (gap >= collide - jnp.minimum(0.02 * ball_travel + 0.03 * my_travel, 0.1) + 0.2)
            & ~(second & (ahead > 0.0) & (gap > task.KICKABLE_AREA - 0.25))
            & (gap <= task.KICKABLE_AREA - 0.2)
            & (
                ahead
                <= task.KICKABLE_AREA
                - jnp.minimum(0.02 * ball_travel + 0.04 * my_travel, 0.2)
                - 0.2
            )
            # agent2d adds (not multiplies) the dribbler's travel here: after a dash, 0.35.
            & (
                jnp.abs(side)
                <= task.KICKABLE_AREA
                - jnp.minimum(0.02 * ball_travel + 0.055 + my_travel, 0.35)
                - 0.15
            )
            & ~opponent_reaches
        )
        holding = holding & kept
        return (
            holding,
            dashes + holding,
            jnp.where(holding, jnp.minimum(nearest, opponent_gap), nearest),
            jnp.where(holding, ball_x, last_x),
            jnp.where(holding, ball_y, last_y),
        ), None

    rolled = physics.BALL_DECAY * physics.travel(jnp.arange(1, KEEP_DASHES + 1))
    second = jnp.arange(KEEP_DASHES) == DRIBBLE_TO_DASHES - 1
    holding = jnp.ones(first_x.shape, bool)
    (_, dashes, nearest, last_x, last_y), _ = jax.lax.scan(
        dash,
        (holding, jnp.zeros(first_x.shape, jnp.int32), first_gap, first_x, first_y),
        (rolled, path, physics.norm(path - pos), second),
    )
    forward = (last_x - ball_pos[0]) * cos + (last_y - ball_pos[1]) * sin
    valid = feasible & (dashes > 0)
    # KeepDribbleCmp: most dashes; then over 5 m from opponents beats nearer, and among the
    # far the furthest forward, among the near the furthest from them.
    score = dashes * 1e4 + jnp.where(nearest > 5.0, 2e3 + forward, nearest)
    best = jnp.argmax(jnp.where(valid, score, -jnp.inf))
    return jnp.any(valid), jnp.stack([kick_x[best], kick_y[best]])


def _fastest_along(direction, ball_vel, max_accel):
    """`physics.reachable_speed`, 0 where the kick cannot put the ball on the line, capped at
    the ball's top speed."""
    speed, on_line = physics.reachable_speed(direction, ball_vel, max_accel)
    return jnp.clip(jnp.where(on_line, speed, 0.0), 0.0, physics.BALL_SPEED_MAX)


def smart_kick(pos, vel, body, ball_pos, ball_vel, wanted_vel, speed_fraction):
    """This cycle's kick of agent2d's Body_SmartKick (rcsc KickTable, at most three kicks):
    kick straight away when one kick reaches `speed_fraction` of the wanted speed; otherwise
    park the ball on the kick table's ring so that a second (or third) kick reaches the whole
    wanted speed (rcsc kick_table.cpp, KickTable::evaluate).
    Returns the ball velocity wanted from this kick; the kicker replans every cycle."""
    direction = wanted_vel / physics.norm(wanted_vel)[..., None]
    needed = speed_fraction * physics.norm(wanted_vel)
    needed_in_sequence = physics.norm(wanted_vel) - SPEED_TOLERANCE
    decay = physics.BALL_DECAY
    accel_now = physics.kick_accel(pos, body, ball_pos)
    one = _fastest_along(direction, ball_vel, accel_now)
    # Two kicks: park at a ring state s1 next cycle, then kick from there.
    next_pos = pos + vel
    states1 = next_pos + KICK_STATES
    park1 = states1 - ball_pos
    ok1 = (physics.norm(park1 - ball_vel) <= accel_now) & (
        physics.norm(park1) <= physics.BALL_SPEED_MAX
    )
    accel1 = physics.kick_accel(next_pos, body, states1)
    two = jnp.where(ok1, _fastest_along(direction, decay * park1, accel1), 0.0)
    # Three kicks: s1, then s2 the cycle after, then the kick.
    after_pos = next_pos + vel * physics.PLAYER_DECAY
    states2 = after_pos + KICK_STATES
    park2 = states2[None] - states1[:, None]
    ok2 = (
        ok1[:, None]
        & (physics.norm(park2 - decay * park1[:, None]) <= accel1[:, None])
        & (physics.norm(park2) <= physics.BALL_SPEED_MAX)
    )
    accel2 = physics.kick_accel(after_pos, body, states2)
    three = jnp.max(
        jnp.where(ok2, _fastest_along(direction, decay * park2, accel2[None]), 0.0), axis=1
    )
    # One kick that reaches the threshold; else the fewest kicks that reach the whole speed
    # (KickTable::evaluate scores a sequence short of it at -10000); failing that, the fastest
    # sequence. Parking must gain at least PARK_GAIN, so a kicker the noise leaves just short
    # kicks anyway.
    best_two, best_three = jnp.argmax(two), jnp.argmax(three)
    three_reaches = three[best_three] >= needed_in_sequence
    use_two = (two[best_two] >= needed_in_sequence) | (
        ~three_reaches & (two[best_two] >= three[best_three])
    )
    park = jnp.where(use_two, park1[best_two], park1[best_three])
    parked_speed = jnp.where(use_two, two[best_two], three[best_three])
    kick_now = (one >= needed) | (parked_speed < one + PARK_GAIN)
    return jnp.where(kick_now, wanted_vel, park)


def ball_path(ball_pos, ball_vel, horizon=INTERCEPT_HORIZON):
    """Ball positions for the next `horizon` cycles without kicks (rcssserver decay)."""
    travelled = physics.travel(jnp.arange(1, horizon + 1))
    return ball_pos + travelled[:, None] * ball_vel


def intercepts(pos, ball_pos, ball_vel, speed=0.95 * physics.PLAYER_SPEED_MAX):
    """Earliest point on the ball's path each player can reach (agent2d's intercept, simplified).

    `pos` is (players, 2); returns the points (players, 2) and the cycles to reach them.
    One ball path serves every player, so the scripted players and the agent share the cost.
    """
    path = ball_path(ball_pos, ball_vel)
    cycles = jnp.arange(1, INTERCEPT_HORIZON + 1)
    gap = physics.norm(path[None] - pos[:, None]) - task.KICKABLE_AREA
    reachable = gap <= speed * cycles
    first = jnp.where(
        jnp.any(reachable, axis=1), jnp.argmax(reachable, axis=1), INTERCEPT_HORIZON - 1
    )
    return path[first], cycles[first]


# SelfInterceptV13's buffers: a ball is waited for when it comes within the kickable area
# less 0.15 m and its noise, and met by one dash when within the area less 0.075 m.
WAIT_BUFFER = 0.15
ONE_DASH_BUFFER = 0.075
WAIT_CYCLES = 3
FACE_POINT_X = 50.5  # Body_Intercept faces (50.5, 0.75 y) while it waits
# HFO's dash_angle_step is 45 degrees; the directions in order of their rates.
ONE_DASH_DIRECTIONS = jnp.deg2rad(jnp.array([0.0, 45.0, -45.0, 180.0, 135.0, -135.0, 90.0, -90.0]))


def intercept_command(pos, vel, body, ball_pos, ball_vel, run):
    """(turn, dash, dash direction) of a player going for the ball, agent2d's Body_Intercept
    reduced: wait, turning toward the goal, for a ball its inertia meets within WAIT_CYCLES
    (predictNoDash, a turn-only solution); else one dash that puts the next cycle's ball in
    its kickable area (predictOneDash: any of the eight dash directions, the one nearest the
    body that does, with the power that brings the ball nearest); else `run`, the caller's
    (turn, dash) to its intercept point (`go_to` to `intercepts`' point). Running to the point
    alone, a player closing on a ball that rolls at it, or across it, steps past it between
    cycles."""
    path = ball_path(ball_pos, ball_vel, WAIT_CYCLES)
    cycles = jnp.arange(1, WAIT_CYCLES + 1)
    inertia = pos + vel * physics.travel(cycles, physics.PLAYER_DECAY)[:, None]
    noise = physics.norm(ball_vel) * physics.BALL_RAND
    waits = jnp.any(physics.norm(path - inertia) <= task.KICKABLE_AREA - WAIT_BUFFER - noise)
    # One dash: the accelerations in a direction lie on a segment; take its point nearest the
    # ball's next position.
    headings = physics.unit(body + ONE_DASH_DIRECTIONS)
    rates = physics.DASH_POWER_RATE * physics.dash_dir_rate(ONE_DASH_DIRECTIONS)
    offset = path[0] - (pos + vel)
    reach = rates * physics.MAX_POWER
    along = jnp.clip(physics.dot(offset, headings), -reach, reach)
    misses = physics.norm(offset - along[:, None] * headings)
    meets = misses <= task.KICKABLE_AREA - ONE_DASH_BUFFER
    best = jnp.argmax(meets)
    face_point = jnp.stack([jnp.asarray(FACE_POINT_X), 0.75 * pos[1]])
    face = physics.wrap_angle(physics.heading(face_point - pos) - body)
    run_turn, run_dash = run
    one_dash = jnp.any(meets) & ~waits
    turn = jnp.where(waits, face, jnp.where(one_dash, 0.0, run_turn))
    dash = jnp.where(waits, 0.0, jnp.where(one_dash, along[best] / rates[best], run_dash))
    return turn, dash, jnp.where(one_dash, ONE_DASH_DIRECTIONS[best], 0.0)


def clamp_to_field(point, margin=1.0):
    """Keep a target inside HFO's attacking half."""
    x = jnp.clip(point[..., 0], margin, task.PITCH_HALF_LENGTH - margin)
    y = jnp.clip(point[..., 1], -task.PITCH_HALF_WIDTH + margin, task.PITCH_HALF_WIDTH - margin)
    return jnp.stack([x, y], axis=-1)


def dash_reach(cycles):
    """Metres full dashes from rest cover in `cycles` (the inverse of `dash_steps`)."""
    return jnp.maximum(cycles - DASH_LAG, 0.0) * REAL_SPEED_MAX


def dash_steps(distance):
    """Cycles of full dashes from rest a player needs to cover `distance` metres (rcsc's
    PlayerType::cyclesToReachDistance, as a continuous time)."""
    return jnp.where(distance > 0.0, distance / REAL_SPEED_MAX + DASH_LAG, 0.0)


def turn_steps(
    offset, body, dist_thr, speed, back_dash=True, min_margin=TURN_MARGIN, seen_noise=0.0
):
    """Turns before a player with body angle `body` faces a point `offset` away
    (FieldAnalyzer::predict_player_turn_cycle): while the point lies more than `min_margin`
    (15 degrees), or the angle `dist_thr` subtends, off its body, one turn each (slower when
    it moves), backwards within 5 m when `back_dash`; the distance is taken `seen_noise`
    metres short, as the caller saw it. Worked with cosines: turn k happens when the angle
    exceeds the margin plus the first k turns, so no arctangent is needed."""
    true_distance = physics.norm(offset)
    cos_angle = physics.dot(offset, physics.unit(body)) / true_distance
    distance = true_distance - seen_noise
    back = back_dash & (distance < BACK_DASH_DISTANCE) & (cos_angle < 0.0)
    cos_angle = jnp.where(back, -cos_angle, cos_angle)
    # The margin lies in [min_margin, pi/2) when dist_thr < distance; else no turn is needed.
    sin_margin = jnp.maximum(jnp.sin(min_margin), jnp.minimum(dist_thr / distance, 1.0))
    cos_margin = jnp.sqrt(jnp.maximum(1.0 - sin_margin**2, 0.0))
    needed = dist_thr < distance
    # Turn k: the angle exceeds the margin plus the angle the first k turns cover (each slower
    # than the last), while that sum stays below pi (angles lie in [0, pi]). One turn at a
    # time: a trailing axis of MAX_TURNS would leave XLA's CPU loops unvectorised.
    turns, covered = jnp.zeros_like(cos_angle), jnp.zeros_like(speed)
    for k in range(MAX_TURNS):
        cos_covered, sin_covered = jnp.cos(covered), jnp.sin(covered)
        below_pi = (covered <= jnp.pi / 2) | ((covered < jnp.pi) & (sin_margin < sin_covered))
        threshold = cos_margin * cos_covered - sin_margin * sin_covered
        turns = turns + (needed & below_pi & (cos_angle < threshold))
        covered = covered + physics.MAX_MOMENT / (
            1.0 + physics.INERTIA_MOMENT * speed * physics.PLAYER_DECAY**k
        )
    return turns


def reach_steps(pos, vel, body, point, cycle, control, dist_thr, seen_noise=0.0):
    """agent2d's estimate of the steps an opponent needs to reach `point` (ShootGenerator's
    opponentCanReach and maybeGoalieCatch, StrictCheckPassGenerator's
    predictOpponentReachStep): from where its own momentum takes it by `cycle`, dashes from
    rest to within `control` metres of the point, plus its turns (`turn_steps`) and one cycle
    more when it turns at all; with the distance seen `seen_noise` metres short (returned
    so)."""
    inertia = pos + vel * physics.travel(cycle, physics.PLAYER_DECAY)[..., None]
    offset = point - inertia
    distance = physics.norm(offset) - seen_noise
    dashes = dash_steps(jnp.maximum(distance - control, 0.0))
    turns = turn_steps(offset, body, dist_thr, physics.norm(vel), seen_noise=seen_noise)
    return dashes + turns + (turns > 0), distance


def shot_speeds(distance, one_kick_speed):
    """The last two first speeds of ShootGenerator's ladder for a course `distance` metres
    long (shoot_generator.cpp createShoot's loop; `SHOT_SPEED_MIN`, `SHOT_SPEED_STEP`): the
    last below full speed, and full speed (full speed twice where the ladder starts there).
    Only the last two are searched, so a course at the one-kick speed is kept (and scores
    its bonus) only when that speed is within a step of full. Shape (..., 2)."""
    full = physics.BALL_SPEED_MAX
    start = jnp.maximum(
        jnp.maximum((distance + 5.0) * (1.0 - physics.BALL_DECAY), one_kick_speed),
        SHOT_SPEED_MIN,
    )
    top = full - SHOT_SPEED_TOLERANCE
    below = start + SHOT_SPEED_STEP * jnp.floor((top - start) / SHOT_SPEED_STEP)
    return jnp.stack([jnp.where(start <= top, below, full), jnp.full_like(start, full)], -1)


def shot_courses(
    ball_pos, ball_vel, kicker_accel, pos, vel, body, control_areas, num_targets=9, horizon=16
):
    """agent2d's ShootGenerator courses: `num_targets` targets on the goal line from its
    lowest y up, between the posts each inset by 0.6 m + 4.2% of its distance (at most
    1.5 m), each kicked at its two `shot_speeds` (courses by target, then speed; the one-kick
    speed from the ball's velocity and the kicker's `kicker_accel`, `physics.kick_accel`);
    each course's margin and score. The margin: the fewest steps (`reach_steps`) any defender
    has to spare reaching the ball's path, tick by tick, before it crosses the line; positive
    when neither reaches it, as agent2d requires of a shot. `pos`, `vel`, `body` and
    `control_areas` (catch area, kickable area) are the goalie's and the defender's, in that
    order: the goalie must reach the path in time (at once within its catch area + 0.15 m), a
    field player a cycle early; defenders behind the course, wider than the penalty area or
    more than 30 m before it are not counted. The score: `course_scores`, or -inf for a
    course agent2d does not list (a faster one past a safe course no defender may reach);
    agent2d tries 25 targets, nine agree with it on every real shot of base x noop
    (2026-12-24). Returns (targets, speeds, margins, scores), a row per course."""
    posts = jnp.array(
        [
            [task.PITCH_HALF_LENGTH, -task.GOAL_HALF_WIDTH],
            [task.PITCH_HALF_LENGTH, task.GOAL_HALF_WIDTH],
        ]
    )
    inset = jnp.minimum(1.5, 0.6 + 0.042 * physics.norm(posts - ball_pos))
    low, high = posts[0, 1] + inset[0], posts[1, 1] - inset[1]
    ys = low + jnp.linspace(0.0, 1.0, num_targets) * (high - low)
    targets = jnp.stack([jnp.full_like(ys, task.PITCH_HALF_LENGTH), ys], axis=-1)
    offsets = targets - ball_pos
    line_distance = physics.norm(offsets)[:, None]  # (targets, speeds)
    cycles = jnp.arange(1, horizon + 1)
    directions = offsets / line_distance
    one_kick = _fastest_along(directions, ball_vel, kicker_accel)
    speeds = shot_speeds(line_distance[:, 0], one_kick)  # (targets, speeds)
    travelled = speeds[..., None] * physics.travel(cycles)  # (targets, speeds, cycles)
    # (targets, speeds, cycles, 2)
    path = ball_pos + directions[:, None, None] * travelled[..., None]
    before_line = travelled < line_distance[..., None]
    is_goalie = jnp.array([True, False])
    share = jnp.where(is_goalie, GOALIE_CONTROL_SHARE, FIELD_CONTROL_SHARE)
    # maybeGoalieCatch: the goalie's catchable area where the path is in the penalty area (its
    # distance there less 2% of its distance from the shooter, agent2d's seen-distance noise).
    boxed = is_goalie & rules.in_penalty_area(path)[..., None]  # (targets, speeds, cycles, 2)
    areas = jnp.where(boxed, CATCHABLE_AREA, control_areas)
    seen_noise = jnp.where(boxed, SEEN_DISTANCE_NOISE * physics.norm(pos - ball_pos), 0.0)
    control = jnp.where(cycles[:, None] > 1, share * areas, 0.0)
    steps, distance = reach_steps(
        pos,
        vel,
        body,
        path[..., None, :],
        cycles[:, None],
        control,
        areas + jnp.where(is_goalie, 0.1, 0.0),
        seen_noise,
    )
    caught = distance - areas - jnp.where(is_goalie, CATCH_BUFFER, 0.0) < 0.001
    spare = jnp.where(caught, -1.0, steps) - cycles[:, None] + jnp.where(is_goalie, 0.0, 1.0)
    ahead = physics.dot((pos - ball_pos)[None], directions[:, None]) > 0.0  # (targets, 2)
    watched = (pos[:, 0] >= SHOT_WATCH_MIN_X) & (
        jnp.abs(pos[:, 1]) <= rules.PENALTY_AREA_HALF_WIDTH
    )
    counted = before_line[..., None] & (ahead & watched)[:, None, None, :]
    margins = jnp.min(jnp.where(counted, spare, jnp.inf), axis=(2, 3))  # (targets, speeds)
    # agent2d's "may reach": its dashes in time and its steps at most one late (the goalie's
    # only where the path is in the penalty area).
    dashes = dash_steps(jnp.maximum(distance - control, 0.0))
    may_reach = (
        counted
        & (boxed | ~is_goalie)
        & (dashes <= cycles[:, None])
        & (steps <= cycles[:, None] + 1)
    )
    never_reach = ~jnp.any(may_reach, axis=2)  # (targets, speeds, 2)
    # agent2d raises each target's speed 0.3 at a time and lists every safe one, until a course
    # neither defender ever reaches (SEARCH_UNTIL_MAX_SPEED_AT_SAME_POINT); a course past that
    # one is not listed (no score). Courses in its order: by target, then speed.
    safe = margins > 0.0
    clear = safe & jnp.all(never_reach, axis=-1)
    listed = jnp.concatenate(
        [jnp.ones_like(clear[:, :1]), ~jnp.cumsum(clear, axis=1)[:, :-1].astype(bool)], axis=1
    )
    course_targets = jnp.repeat(targets, speeds.shape[1], axis=0)
    one_kick_reaches = speeds <= one_kick[:, None] + SHOT_SPEED_TOLERANCE
    scores = course_scores(
        ball_pos,
        course_targets,
        pos[0],
        never_reach.reshape(-1, 2),
        one_kick_reaches.reshape(-1),
    )
    return (
        course_targets,
        speeds.reshape(-1),
        margins.reshape(-1),
        jnp.where(listed.reshape(-1), scores, -jnp.inf),
    )


def course_scores(ball_pos, targets, goalie_pos, never_reach, one_kick):
    """ShootGenerator::evaluateCourses: 1, plus 50 for a course one kick reaches
    (`one_kick`), 100 when the goalie never reaches the course and 100 when no field player
    does (`never_reach`: (courses, 2)), times how far the course passes from the goalie's
    direction (a normal bell of 1 degree when it never reaches, else 10) and, from beyond
    8 m, how near the target lies to 4 m of the goal's centre."""
    score = (
        1.0
        + SHOT_ONE_KICK_BONUS * one_kick
        + SHOT_NEVER_REACH_BONUS * jnp.sum(never_reach, axis=-1)
    )
    course_angle = physics.heading(targets - ball_pos)
    goalie_angle = physics.heading(goalie_pos - ball_pos)
    off_goalie = jnp.rad2deg(jnp.abs(physics.wrap_angle(course_angle - goalie_angle)))
    spread = jnp.where(never_reach[:, 0], 1.0, 10.0)
    goalie_rate = 1.0 - jnp.exp(-(off_goalie**2) / (2.0 * spread**2))
    y_off = jnp.maximum(0.0, jnp.abs(targets[:, 1]) - 4.0)
    y_rate = jnp.where(
        physics.norm(targets - ball_pos) > 8.0,
        jnp.exp(-(y_off**2) / (2.0 * (task.GOAL_HALF_WIDTH - 1.5) ** 2)),
        1.0,
    )
    return score * goalie_rate * y_rate


def best_course(targets, speeds, margins, scores):
    """Of `shot_courses`, the one agent2d shoots for: the safe course it scores highest, or
    with none safe the one with the largest margin: (target, speed, margin)."""
    safe = margins > 0.0
    best = jnp.where(
        jnp.any(safe), jnp.argmax(jnp.where(safe, scores, -jnp.inf)), jnp.argmax(margins)
    )
    return targets[best], speeds[best], jnp.minimum(margins[best], NO_DEFENDER_MARGIN)


def first_safe_course(targets, speeds, margins):
    """Of `shot_courses`, the first safe one from the lowest y up (agent2d's ShootGenerator
    keeps its safe courses in that order): (target, speed, whether there is one)."""
    safe = margins > 0.0
    first = jnp.argmax(safe)
    return targets[first], speeds[first], jnp.any(safe)


def best_shot(ball_pos, ball_vel, kicker_accel, pos, vel, body, control_areas, num_targets=9):
    """The course agent2d shoots for (`best_course`) of the ball's `shot_courses`: (target,
    speed, margin)."""
    return best_course(
        *shot_courses(ball_pos, ball_vel, kicker_accel, pos, vel, body, control_areas, num_targets)
    )


def _pass_step(distance, min_step, extra_steps, min_first, min_receive, max_receive):
    """(ball steps, first speed, valid) of agent2d's pass over `distance` metres
    (createPassCommon): the fewest steps from `min_step` on, at most `extra_steps` more, whose
    first speed (at least `min_first`) a kick gives and whose arrival speed the receiver
    controls."""
    extra = jnp.arange(PASS_EXTRA_STEPS + 1)
    steps = jnp.ceil(min_step)[..., None] + extra
    decay = physics.BALL_DECAY
    first = distance[..., None] * (1.0 - decay) / (1.0 - decay**steps)
    received = first * decay**steps
    # Slower passes only arrive slower: agent2d stops at the first too slow to kick or receive.
    fast_enough = (first >= min_first[..., None]) & (received >= min_receive[..., None])
    valid = fast_enough & (first <= physics.BALL_SPEED_MAX) & (received <= max_receive[..., None])
    valid = valid & (extra <= extra_steps[..., None])
    chosen = jnp.argmax(valid, axis=-1)
    pick = functools.partial(jnp.take_along_axis, indices=chosen[..., None], axis=-1)
    return pick(steps)[..., 0], pick(first)[..., 0], jnp.any(valid, axis=-1)


def _receiver_steps(pos, vel, body, points, ball_pos, kind):
    """Steps the receiver needs to each pass's spot (predictReceiverReachStep): its turns, its
    dashes, a step more when it turns; for a leading pass ('L') 5% longer dashes, a turn
    more for a spot behind it or 30 degrees off its body, and a step per 3.3 m it stands off
    the ball's line (createLeadingPass); for a through pass a step more unless it already
    runs that way (createThroughPass). `kind` is each spot's of PASS_KINDS."""
    leading, through = kind == LEADING, kind == THROUGH
    inertia = physics.inertia_final_point(pos, vel)
    offset = points - inertia
    distance = physics.norm(offset)
    turns = turn_steps(offset, body, task.KICKABLE_AREA, physics.norm(vel), False)
    dash_angle = physics.heading(points - pos)
    turns = turns + leading * (
        (jnp.abs(dash_angle) > jnp.pi / 2)
        | (jnp.abs(physics.wrap_angle(dash_angle - body)) > PASS_RECEIVER_TURN_ANGLE)
    )
    line = physics.unit(physics.heading(points - ball_pos))
    off_line = jnp.abs(line[..., 0] * (pos - ball_pos)[1] - line[..., 1] * (pos - ball_pos)[0])
    running = (physics.norm(vel) > THROUGH_PASS_RUNNING_SPEED) & (
        jnp.abs(physics.wrap_angle(physics.heading(vel) - physics.heading(offset)))
        < THROUGH_PASS_RUNNING_ANGLE
    )
    return (
        dash_steps(jnp.where(leading, 1.05, 1.0) * distance)
        + turns
        + (turns > 0)
        + leading * jnp.floor(0.3 * off_line)
        + (through & ~running)
    )


def control_areas_at(points):
    """The defenders' (goalie, defender) control areas at `points` (..., 2) as agent2d's
    checks count them: the goalie's catch area inside the penalty area, else the kickable
    area. Returns (..., 2)."""
    goalie = jnp.array([True, False])
    return jnp.where(
        goalie & rules.in_penalty_area(points)[..., None],
        rules.GOALIE_CATCH_AREA,
        task.KICKABLE_AREA,
    )


def pass_courses(ball_pos, ball_vel, kicker_accel, receiver, opponents):
    """agent2d's passes to the agent (StrictCheckPassGenerator, reduced): the direct pass to
    its feet, leading passes to 16 spots around it and through passes to 63 spots ahead of it
    (PASS_KINDS), each at the fastest speed it can receive; a pass is safe when no opponent
    reaches the ball's path before the receiver does (`reach_steps`, a pass's margins: the
    opponent's control area plus 0.5 m, 0.2 m past x 25, none for a fast through pass beyond
    the offside line or x 30). `receiver` and `opponents` are (pos, vel, body), the
    opponents (goalie, defender) in that order; `kicker_accel` is the most a kick adds to the
    ball now. No pass goes to an agent beyond the offside line, no through pass to one behind
    x 1 or to a spot short of x 10 (10 m ahead of the ball, at most 10 m short of the
    offside line and x 31). Returns (spots, first speeds, safe), one row per pass."""
    pos, vel, body = receiver
    kind = jnp.asarray(PASS_KINDS)
    direct, through = kind == DIRECT, kind == THROUGH
    inertia = physics.inertia_final_point(pos, vel)
    angles = physics.heading(pos - ball_pos) + PASS_LEAD_ANGLES
    ring = (inertia + PASS_LEAD_DISTANCES[:, None, None] * physics.unit(angles)[None]).reshape(
        -1, 2
    )
    ahead = (
        inertia
        + THROUGH_PASS_DISTANCES[None, :, None]
        * physics.unit(jnp.asarray(THROUGH_PASS_ANGLES))[:, None, :]
    ).reshape(-1, 2)
    points = jnp.concatenate([inertia[None], ring, ahead])
    distance = physics.norm(points - ball_pos)
    min_ball_step = jnp.log1p(
        -jnp.minimum(distance * (1.0 - physics.BALL_DECAY) / physics.BALL_SPEED_MAX, 0.999)
    ) / jnp.log(physics.BALL_DECAY)
    receiver_steps = jnp.where(direct, 0.0, _receiver_steps(pos, vel, body, points, ball_pos, kind))
    step, first, valid = _pass_step(
        distance,
        jnp.maximum(PASS_MIN_STEPS[PASS_KINDS], jnp.maximum(min_ball_step, receiver_steps)),
        PASS_EXTRA[PASS_KINDS],
        PASS_MIN_FIRST_SPEED[PASS_KINDS],
        PASS_MIN_RECEIVE[PASS_KINDS],
        PASS_MAX_RECEIVE[PASS_KINDS],
    )
    edge = PASS_EDGE[PASS_KINDS]
    on_field = (points[:, 0] <= task.PITCH_HALF_LENGTH - edge) & (
        jnp.abs(points[:, 1]) <= task.PITCH_HALF_WIDTH - edge
    )
    low, high = THROUGH_PASS_BALL_DISTANCE
    far_enough = jnp.where(
        through,
        (low <= distance) & (distance <= high),
        (distance >= jnp.where(direct, 2.2 * task.KICKABLE_AREA, 3.0))
        & (distance <= PASS_MAX_DISTANCE),
    )
    valid = valid & on_field & far_enough
    # agent2d passes to no one beyond the offside line (updateReceiver): the second-deepest
    # opponent's x, or the ball's next x, never below the halfway line (WorldModel's).
    opponent_pos = opponents[0]
    offside_x = jnp.maximum(
        jnp.maximum(jnp.sort(opponent_pos[:, 0])[-2], 0.0), ball_pos[0] + ball_vel[0]
    )
    valid = valid & (pos[0] <= offside_x)
    # Through passes only to a receiver in play ahead, to a spot well up the field.
    min_receive_x = jnp.minimum(
        jnp.minimum(jnp.maximum(10.0, ball_pos[0] + 10.0), offside_x - 10.0),
        task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH - 5.0,
    )
    valid = valid & ~(
        through
        & ((points[:, 0] < min_receive_x) | (pos[0] < 1.0) | (pos[0] < min_receive_x - 30.0))
    )
    # Kicks before the ball leaves (FieldAnalyzer::predict_kick_count): one when a kick gets
    # the speed now, else by the speed.
    directions = (points - ball_pos) / jnp.maximum(distance, 1e-6)[:, None]
    one_kick = first <= _fastest_along(directions, ball_vel, kicker_accel)
    kicks = jnp.where(one_kick, 1, jnp.where(first > 2.5, 3, jnp.where(first > 1.5, 2, 1)))
    # The ball's path (points, cycles), and each opponent's reach (points, cycles, opponents).
    cycles = jnp.arange(1, PASS_HORIZON + 1)
    path = ball_pos + directions[:, None] * (first[:, None] * physics.travel(cycles))[..., None]
    _, opponent_vel, opponent_body = opponents
    control = control_areas_at(path)
    fast_through = (
        through
        & (directions[:, 0] * first > 2.0)
        & ((points[:, 0] > offside_x) | (points[:, 0] > 30.0))
    )
    buffer = jnp.where(fast_through, 0.0, jnp.where(points[:, 0] < 25.0, 0.5, 0.2))
    steps, gap = reach_steps(
        opponent_pos[None, None],
        opponent_vel[None, None],
        opponent_body[None, None],
        path[:, :, None],
        cycles[None, :, None],
        control + buffer[:, None, None],
        control,
    )
    reaches = (gap - control - CATCH_BUFFER < 0.001) | (steps <= cycles[None, :, None])
    # A through pass fails on an opponent there by the receive step, the others a step
    # earlier per extra kick.
    watched = cycles[None, :] <= (step + jnp.where(through, 0, kicks - 1))[:, None]
    intercepted = jnp.any(reaches & watched[..., None], axis=(1, 2))
    return points, first, valid & ~intercepted


def best_pass(ball_pos, ball_vel, kicker_accel, receiver, opponents):
    """Of `pass_courses`, the safe pass whose spot `field_value` rates highest (agent2d's
    chain evaluates where the ball ends): (spot, first speed, safe)."""
    points, first, safe = pass_courses(ball_pos, ball_vel, kicker_accel, receiver, opponents)
    best = jnp.argmax(jnp.where(safe, field_value(points), -jnp.inf))
    return points[best], first[best], safe[best]


def field_value(point):
    """agent2d's value of the ball at `point` (SampleFieldEvaluator): its x, plus how far it
    is inside 40 m of the goal centre; far from the goal only forward progress counts."""
    goal_distance = physics.norm(point - jnp.array(task.GOAL_CENTRE))
    return point[..., 0] + jnp.maximum(0.0, FIELD_VALUE_RADIUS - goal_distance)


def trap_deficit(dribbler, ball_pos, targets, my_steps, opponents, safety):
    """ShortDribbleGenerator::checkOpponent for trap points `targets` (..., 2) the dribbler
    reaches in `my_steps`: the steps the nearest opponent is ahead of it there, the spot safe
    when that is negative: no opponent within 20 m and not 4 m behind the ball reaches it,
    counting `reach_steps` to half its control area + 0.2 m + `safety` metres (and a step
    sooner short of x 30), before the dribbler. `dribbler` and `opponents` are (pos, vel,
    body); the opponents (goalie, defender) in that order."""
    pos = dribbler[0]
    opponent_pos, opponent_vel, opponent_body = opponents
    area = control_areas_at(targets)
    steps, gap = reach_steps(
        opponent_pos,
        opponent_vel,
        opponent_body,
        targets[..., None, :],
        my_steps[..., None],
        0.5 * area + 0.2 + safety,
        area,
    )
    bonus = (targets[..., 0] < 30.0).astype(jnp.float32) + (targets[..., 0] < 0.0)
    directions = physics.unit(physics.heading(targets - ball_pos))
    behind = physics.dot(opponent_pos - ball_pos, directions[..., None, :]) < -4.0
    watched = ~behind & (physics.norm(opponent_pos - pos) <= 20.0)
    deficit = jnp.where(
        gap - area < 0.001, jnp.inf, my_steps[..., None] - (steps - bonus[..., None])
    )
    return jnp.max(jnp.where(watched, deficit, -jnp.inf), axis=-1)


def dribble_courses(dribbler, ball_pos, opponents, distance, wing_angle, safety, toward_goal=False):
    """Where the teammate's dribble may push the ball, seven directions (agent2d's dribble
    search, reduced) at three distances (its 2-4 dashes; with `toward_goal` the longest
    only), and for each the steps the nearest opponent is ahead of the dribbler there
    (`trap_deficit`). The directions are straight ahead, turned `wing_angle` toward the
    player's wing; with `toward_goal` around the goal's direction. Returns (spots, steps
    ahead)."""
    pos, vel, body = dribbler
    wing = jnp.where(pos[1] >= 0.0, 1.0, -1.0)
    forward = physics.heading(jnp.array(task.GOAL_CENTRE) - pos) if toward_goal else 0.0
    shares = jnp.where(toward_goal, 1.0, DRIBBLE_DASH_SHARES)
    angles = jnp.repeat(forward + wing * wing_angle + DRIBBLE_ANGLES, len(DRIBBLE_DASH_SHARES))
    distances = jnp.tile(shares * distance, len(DRIBBLE_ANGLES))
    targets = clamp_to_field(ball_pos + physics.unit(angles) * distances[:, None], 2.0)
    offsets = targets - (pos + vel)  # the kick cycle carries the dribbler on
    turns = turn_steps(
        offsets,
        body,
        0.0,
        physics.norm(vel) * physics.PLAYER_DECAY,
        False,
        DRIBBLE_TURN_MARGIN,
    )
    # It dashes until the ball lies DRIBBLE_TRAP_AHEAD in front of it (createSelfCache).
    run = jnp.maximum(physics.norm(offsets) - DRIBBLE_TRAP_AHEAD, 0.0)
    my_steps = 1.0 + turns + dash_steps(run)  # (spots,)
    return targets, trap_deficit(dribbler, ball_pos, targets, my_steps, opponents, safety)


# HFO's DRIBBLE: agent2d's ShortDribbleGenerator, 16 directions around the body, each after
# the turns to within 10 degrees of it (at most 2), then 4, 3 or 2 full dashes.
SHORT_DRIBBLE_DIRECTIONS = np.deg2rad(22.5 * np.arange(16))
SHORT_DRIBBLE_DASHES = np.array([4, 3, 2])
SHORT_DRIBBLE_MAX_TURNS = 2
SHORT_DRIBBLE_TRAP_LIMIT = (task.PITCH_HALF_LENGTH - 1.0, task.PITCH_HALF_WIDTH - 1.0)


def short_dribble_courses(pos, vel, body, ball_pos, ball_vel):
    """ShortDribbleGenerator::createCourses and simulateKickTurnsDashes: (trap points (16, 3,
    2), first ball velocities (16, 3, 2), the dribbler's steps to each: kick, turns, dashes,
    which the dribbler can kick for): the trap DRIBBLE_TRAP_AHEAD in front of the dribbler
    after its dashes, on the pitch by 1 m, within one kick, the ball clear of its body after
    the kick; short of x 16 none more than 100 degrees off the x axis."""
    relative = jnp.asarray(SHORT_DRIBBLE_DIRECTIONS)
    speed = physics.norm(vel) * physics.PLAYER_DECAY  # the first cycle is the kick
    remaining = jnp.abs(physics.wrap_angle(relative))
    turns = jnp.zeros(relative.shape, jnp.int32)
    for _ in range(SHORT_DRIBBLE_MAX_TURNS + 1):
        turning = remaining > jnp.deg2rad(10.0)
        moment = physics.MAX_MOMENT / (1.0 + physics.INERTIA_MOMENT * speed)
        remaining = jnp.where(turning, jnp.maximum(remaining - moment, 0.0), remaining)
        turns = turns + turning
        speed = jnp.where(turning, speed * physics.PLAYER_DECAY, speed)
    # The dash goes where the turns leave the body, short of the direction by what is left.
    dash_angle = body + relative + jnp.where(relative < jnp.pi, -remaining, remaining)
    forward_only = (pos[0] < 16.0) & (_angle_off(body + relative, 0.0) > jnp.deg2rad(100.0))
    accel = physics.full_dash_accel(dash_angle)
    position, velocity, cache = pos + vel, vel * physics.PLAYER_DECAY, []
    for step in range(1, SHORT_DRIBBLE_MAX_TURNS + SHORT_DRIBBLE_DASHES.max() + 1):
        velocity = velocity + jnp.where((step > turns)[:, None], accel, 0.0)
        position = position + velocity
        cache.append(position)
        velocity = velocity * physics.PLAYER_DECAY
    cache = jnp.stack(cache, axis=1)  # (16, steps, 2): the dribbler after each cycle
    arrival = turns[:, None] + jnp.asarray(SHORT_DRIBBLE_DASHES)[None]  # (16, 3)
    last = jnp.minimum(arrival, cache.shape[1]) - 1  # three turns: no course, in range
    mine = jnp.take_along_axis(cache, last[..., None], axis=1)
    traps = mine + DRIBBLE_TRAP_AHEAD * physics.unit(dash_angle)[:, None]
    steps = 1 + arrival
    first_vel = (traps - ball_pos) / physics.travel(steps)[..., None]
    feasible = (
        (turns <= SHORT_DRIBBLE_MAX_TURNS)[:, None]
        & ~forward_only[:, None]
        & (jnp.abs(traps[..., 0]) <= SHORT_DRIBBLE_TRAP_LIMIT[0])
        & (jnp.abs(traps[..., 1]) <= SHORT_DRIBBLE_TRAP_LIMIT[1])
        & (physics.norm(first_vel - ball_vel) <= physics.kick_accel(pos, body, ball_pos))
        & (physics.norm(first_vel) <= physics.BALL_SPEED_MAX)
        & (
            physics.norm(ball_pos + first_vel - (pos + vel))
            >= task.PLAYER_SIZE + task.BALL_SIZE + 0.1
        )
    )
    return traps, first_vel, steps.astype(jnp.float32), feasible


# FieldAnalyzer::can_shoot_from: goal posts 0.5 m inside, shot lines 20 degrees clear of every
# opponent's reach, from within 17 m of the goal centre.
SHOOT_FROM_DISTANCE = 17.0
SHOOT_FROM_ANGLE = jnp.deg2rad(20.0)
SHOOT_FROM_POST = task.GOAL_HALF_WIDTH - 0.5
SHOOT_FROM_WATCH = 20.0
GOALIE_CATCH_LENGTH = 1.2  # ServerParam::catchAreaLength
# SampleFieldEvaluator adds 1.5e6 to a state whose holder can shoot from there: more than any
# field_value (under 100), here kept small enough for float32 to tell field values apart.
SHOOT_FROM_BONUS = 1000.0


def can_shoot_from(point, opp_pos, opp_vel, goalie):
    """FieldAnalyzer::can_shoot_from for the holder itself at `point` (..., 2): within 17 m of
    the goal, one of 11 lines to the goal mouth (2 degrees apart at least) passes 20 degrees
    or more clear of the angle every opponent within 20 m hides (its reach, seen from `point`,
    from where its momentum stops it)."""
    minus = jnp.array([task.PITCH_HALF_LENGTH, -SHOOT_FROM_POST])
    plus = jnp.array([task.PITCH_HALF_LENGTH, SHOOT_FROM_POST])
    minus_angle = physics.heading(minus - point)
    width = jnp.abs(physics.wrap_angle(physics.heading(plus - point) - minus_angle))
    step = jnp.maximum(jnp.deg2rad(2.0), width / 10.0)
    offsets = jnp.arange(11.0) * step[..., None]
    shots = minus_angle[..., None] + offsets  # (..., 11)
    searched = offsets < width[..., None] + 1e-5
    stop = physics.inertia_final_point(opp_pos, opp_vel)
    seen = stop - point[..., None, :]  # (..., opponents, 2)
    control = jnp.where(goalie, GOALIE_CATCH_LENGTH, task.KICKABLE_AREA)
    hide = jnp.arcsin(jnp.minimum(control / physics.norm(seen), 1.0))
    watched = physics.norm(opp_pos - point[..., None, :]) <= SHOOT_FROM_WATCH
    clear = _angle_off(physics.heading(seen)[..., None, :], shots[..., None]) - hide[..., None, :]
    clearest = jnp.min(jnp.where(watched[..., None, :], clear, jnp.pi), axis=-1)
    best = jnp.max(jnp.where(searched, clearest, -jnp.inf), axis=-1)
    near = physics.norm(point - jnp.array(task.GOAL_CENTRE)) <= SHOOT_FROM_DISTANCE
    return near & (best >= SHOOT_FROM_ANGLE)


def dribble_value(point, holder, opponents, goalie):
    """SampleFieldEvaluator's value of a state with the ball at `point` and its holder (the
    dribbler) at `holder`: `field_value`, outranked by whether it can shoot from there."""
    opp_pos, opp_vel, _ = opponents
    shoots = can_shoot_from(holder, opp_pos, opp_vel, goalie)
    return field_value(point) + SHOOT_FROM_BONUS * shoots


def short_dribble(dribbler, ball_pos, ball_vel, opponents, safety):
    """HFO's DRIBBLE (agent2d's action chain with ShortDribbleGenerator only): (the kick's
    ball velocity, whether it dribbles). Of the safe `short_dribble_courses`
    (`trap_deficit`, `safety` metres more room), the one whose trap `dribble_value` rates
    highest, when that beats the ball where it is; else the chain holds the ball."""
    pos, vel, body = dribbler
    traps, first_vel, steps, feasible = short_dribble_courses(pos, vel, body, ball_pos, ball_vel)
    safe = feasible & (trap_deficit(dribbler, ball_pos, traps, steps, opponents, safety) < 0.0)
    goalie = jnp.array([True, False])
    value = dribble_value(traps, traps, opponents, goalie)
    best = jnp.argmax(jnp.where(safe, value, -jnp.inf))
    now = dribble_value(ball_pos, pos, opponents, goalie)
    dribbles = safe.reshape(-1)[best] & (value.reshape(-1)[best] > now)
    return first_vel.reshape(-1, 2)[best], dribbles


# agent2d's SelfPassGenerator ("long dribble"): the ball kicked once into space the holder
# runs onto, receiving it where its own full dashes take it. agent2d tries 60 directions 6
# degrees apart round the body (those off it one turn away; short of x 41 none more than 85
# degrees off the x axis), then max_dash down to 5 full dashes, every second one above 10;
# max_dash by the ball's x (SELF_PASS_MAX_DASHES: below x -20, 0, 10, 20, and beyond).
# Reduced to the body's direction and every 6 degrees within 84 of the x axis (30 courses
# where agent2d has up to 60: the backward ones it may try near the goal are left out), and
# to 5-10 then 12-20 even dashes.
SELF_PASS_HEADINGS = np.deg2rad(np.arange(-84.0, 85.0, 6.0))
SELF_PASS_DASHES = np.array([5, 6, 7, 8, 9, 10, 12, 14, 16, 18, 20])
SELF_PASS_MAX_DASHES = ((-20.0, 6), (0.0, 7), (10.0, 13), (20.0, 15))
SELF_PASS_LONGEST = 20
# Short of their penalty area line + 5 m it dashes within 85 degrees of the x axis.
SELF_PASS_FORWARD_X = task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH + 5.0
SELF_PASS_FORWARD_ANGLE = np.deg2rad(85.0)
# Its run stops 2.5 m short of the goal line and 3 m inside a touch line it runs toward.
SELF_PASS_LIMIT = (task.PITCH_HALF_LENGTH - 2.5, task.PITCH_HALF_WIDTH - 3.0)


def self_pass_max_dashes(ball_x):
    """SelfPassGenerator's max_dash: the longest run it tries from a ball at `ball_x`."""
    longest = jnp.asarray(SELF_PASS_LONGEST)
    for bound, dashes in reversed(SELF_PASS_MAX_DASHES):
        longest = jnp.where(ball_x < bound, dashes, longest)
    return longest


def self_pass_courses(dribbler, ball_pos, ball_vel, opponents):
    """SelfPassGenerator::createCourses, canKick and checkOpponent: (receive points (30, 11,
    2), first ball velocities, the holder's steps to each (the kick, a turn, the dashes),
    safe): on a course one kick makes with the ball clear of the holder and of every
    opponent's next reach, and no opponent (not 4 m behind the ball) reaching the point by
    the holder's step, counting its turns and dashes to its control area + 0.2 m, a step
    less for one ahead of the ball (two short of x 27). `opponents` are (pos, vel, body) of
    the goalie and the defender."""
    pos, vel, body = dribbler
    opp_pos, opp_vel, opp_body = opponents
    dash_angle = jnp.concatenate([body[None], jnp.asarray(SELF_PASS_HEADINGS)])
    turns = jnp.arange(dash_angle.shape[0]) > 0  # one turn, but along the body
    max_turn = physics.MAX_MOMENT / (
        1.0 + physics.INERTIA_MOMENT * physics.norm(vel) * physics.PLAYER_DECAY
    )
    allowed = (_angle_off(dash_angle, body) <= max_turn) & ~(
        (ball_pos[0] < SELF_PASS_FORWARD_X)
        & (_angle_off(dash_angle, 0.0) > SELF_PASS_FORWARD_ANGLE)
    )
    accel = physics.full_dash_accel(dash_angle)
    outward = jnp.sign(physics.unit(dash_angle)[:, 1])
    position, velocity, cache, inside = pos + vel, vel * physics.PLAYER_DECAY, [], []
    for step in range(1, 2 + SELF_PASS_LONGEST):
        dashing = step > turns
        velocity = physics.limit(
            velocity + jnp.where(dashing[:, None], accel, 0.0), physics.PLAYER_SPEED_MAX
        )
        position = position + velocity
        cache.append(position)
        inside.append(
            ~dashing
            | (
                (position[:, 0] <= SELF_PASS_LIMIT[0])
                & ~(
                    (jnp.abs(position[:, 1]) > SELF_PASS_LIMIT[1])
                    & (position[:, 1] * outward > 0.0)
                )
            )
        )
        velocity = velocity * physics.PLAYER_DECAY
    cache = jnp.stack(cache, axis=1)  # (30, 21, 2): the holder after each cycle
    ran = jnp.cumprod(jnp.stack(inside, axis=1), axis=1).astype(bool)  # its run not stopped
    dashes = jnp.asarray(SELF_PASS_DASHES)
    last = turns[:, None] + dashes[None] - 1  # (30, 11)
    receive = jnp.take_along_axis(cache, last[..., None], axis=1)
    steps = (1 + turns[:, None] + dashes[None]).astype(jnp.float32)
    first_vel = (receive - ball_pos) / physics.travel(steps)[..., None]
    # canKick: one kick, no collision with the holder, no opponent's reach next cycle.
    ball_next = ball_pos + first_vel
    opp_next = opp_pos + opp_vel
    opp_dashed = opp_next + physics.full_dash_accel(opp_body)
    control_next = control_areas_at(ball_next)
    kickable = (
        (physics.norm(first_vel - ball_vel) <= physics.kick_accel(pos, body, ball_pos))
        & (physics.norm(first_vel) <= physics.BALL_SPEED_MAX)
        & (physics.norm(ball_next - (pos + vel)) >= task.PLAYER_SIZE + task.BALL_SIZE + 0.1)
        & jnp.all(physics.norm(ball_next[..., None, :] - opp_next) >= control_next + 0.1, -1)
        & jnp.all(physics.norm(ball_next[..., None, :] - opp_dashed) >= control_next, -1)
    )
    # checkOpponent.
    direction = physics.unit(physics.heading(receive - ball_pos))
    ahead = physics.dot(opp_pos - ball_pos, direction[..., None, :])  # (30, 11, 2)
    control = control_areas_at(receive)
    inertia = opp_pos + opp_vel * physics.travel(steps, physics.PLAYER_DECAY)[..., None, None]
    offset = receive[..., None, :] - inertia
    target_dist = physics.norm(offset)
    dash_dist = target_dist - control - 0.2 - 0.01 * physics.norm(opp_pos - pos)
    opp_turns = turn_steps(offset, opp_body, control, physics.norm(opp_vel), back_dash=False)
    opp_steps = dash_steps(jnp.maximum(dash_dist, 0.0)) + opp_turns + (opp_turns > 0)
    bonus = jnp.where(ahead > 0.8, 1.0 + (receive[..., 0] < 27.0)[..., None], 0.0)
    watched = (ahead >= -4.0) & (target_dist <= REAL_SPEED_MAX * steps[..., None] + control)
    reaches = (target_dist - control < 0.001) | (opp_steps - bonus <= steps[..., None])
    clear = ~jnp.any(watched & reaches, axis=-1)
    available = (dashes <= self_pass_max_dashes(ball_pos[0]))[None] & jnp.take_along_axis(
        ran, last, axis=1
    )
    safe = allowed[:, None] & available & kickable & clear
    return receive, first_vel, steps, safe


def self_pass(dribbler, ball_pos, ball_vel, opponents, longest, end_x):
    """agent2d's SelfPass: (receive point, first ball velocity, the holder's steps, safe): of
    the safe `self_pass_courses` no more than `longest` metres from the ball and short of x
    `end_x`, the one whose receive point `dribble_value` rates highest (the holder is there
    with the ball)."""
    receive, first_vel, steps, safe = self_pass_courses(dribbler, ball_pos, ball_vel, opponents)
    safe = safe & (physics.norm(receive - ball_pos) <= longest) & (receive[..., 0] <= end_x)
    value = dribble_value(receive, receive, opponents, jnp.array([True, False]))
    best = jnp.argmax(jnp.where(safe, value, -jnp.inf).reshape(-1))
    return (
        receive.reshape(-1, 2)[best],
        first_vel.reshape(-1, 2)[best],
        steps.reshape(-1)[best],
        safe.reshape(-1)[best],
    )


def dribble_target(dribbler, ball_pos, opponents, distance, wing_angle, safety, toward_goal=False):
    """(spot, safe): of `dribble_courses`, the safe spot agent2d's dribbles and HFO's DRIBBLE
    value most (`field_value`), or with `toward_goal` the one nearest the goal; failing a
    safe one, the one an opponent is least ahead at."""
    targets, ahead = dribble_courses(
        dribbler, ball_pos, opponents, distance, wing_angle, safety, toward_goal
    )
    safe = ahead < 0.0
    goal = jnp.array(task.GOAL_CENTRE)
    value = -physics.norm(targets - goal) if toward_goal else field_value(targets)
    best = jnp.argmax(jnp.where(safe, value, value - 1e3 - 10.0 * jnp.minimum(ahead, 100.0)))
    return targets[best], safe[best]


def hold_kick(pos, vel, body, ball_pos, ball_vel, opponents):
    """agent2d's Body_HoldBall, reduced: with no opponent within 4 m of the ball, stop the
    ball where it is (it would turn, the ball at its feet); else kick it to the spot of the
    kick table's rings (`KICK_STATES`) around the holder farthest from those opponents, among
    the spots on the pitch one kick reaches and the next kick can stop the ball at."""
    spots = pos + vel + KICK_STATES
    near = physics.norm(opponents - ball_pos) <= HOLD_WATCH_DISTANCE
    room = jnp.min(
        jnp.where(near[None], physics.norm(spots[:, None] - opponents[None]), jnp.inf), axis=1
    )
    move = spots - ball_pos
    accel = physics.kick_accel(pos, body, ball_pos)
    on_pitch = (
        jnp.abs(spots[:, 0] - task.PITCH_HALF_LENGTH / 2) < task.PITCH_HALF_LENGTH / 2 - 0.2
    ) & (jnp.abs(spots[:, 1]) < task.PITCH_HALF_WIDTH - 0.2)
    feasible = (
        (physics.norm(move - ball_vel) <= accel)
        & (physics.BALL_DECAY * physics.norm(move) <= accel)
        & on_pitch
    )
    best = jnp.argmax(jnp.where(feasible, room, -1.0))
    wanted = jnp.where(jnp.any(near) & feasible[best], move[best], 0.0)
    # A ball to stop (a zero velocity has no direction to aim at: a nudge toward the holder).
    still = physics.norm(wanted) < 1e-3
    return jnp.where(still, 1e-3 * physics.unit(physics.heading(pos - ball_pos)), wanted)


def away_from(pos, other, distance=10.0):
    """A point `distance` metres from `pos`, straight away from `other`, kept on the field."""
    return clamp_to_field(pos + physics.unit(physics.heading(pos - other)) * distance)
