"""Behaviour primitives shared by the agent's actions and the scripted players.

Each returns one player's `Command` fields (turn, dash, kick velocity, kicks) for one cycle,
built from rcssserver's three basic commands, the way agent2d's behaviours are.
"""

import jax.numpy as jnp

from otlpp_jax import task
from surrogate import physics, rules

# A player turns before dashing when its target lies further off its body than this.
TURN_THRESHOLD = jnp.deg2rad(25.0)
ARRIVED_DISTANCE = 0.5
INTERCEPT_HORIZON = 30
DRIBBLE_ANGLES = jnp.deg2rad(jnp.array([0.0, 30.0, -30.0, 60.0, -60.0, 90.0, -90.0]))
FIELD_VALUE_RADIUS = 40.0  # agent2d's field evaluator counts goal distance inside this
DRIBBLE_PACE = 0.7  # metres per cycle the ball rolls ahead of a dribbler...
DRIBBLE_RUN_CYCLES = 3  # ...who runs after it this long before kicking again (agent2d's 2-4 dashes)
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
# agent2d's reach estimates (FieldAnalyzer, ShootGenerator): a player's top speed from full
# dashes (rcsc realSpeedMax: dash power rate x max power / (1 - decay)), the cycles it loses
# accelerating from rest to it, and how it turns.
REAL_SPEED_MAX = min(
    physics.DASH_POWER_RATE * physics.MAX_POWER / (1.0 - physics.PLAYER_DECAY),
    physics.PLAYER_SPEED_MAX,
)
DASH_LAG = physics.PLAYER_DECAY / (1.0 - physics.PLAYER_DECAY)
TURN_MARGIN = jnp.deg2rad(15.0)
BACK_DASH_DISTANCE = 5.0
MAX_TURNS = 3
GOALIE_CONTROL_SHARE = 0.9  # dashes end this share of the control area short of the ball
FIELD_CONTROL_SHARE = 0.8
CATCH_BUFFER = 0.15
SHOT_WATCH_MIN_X = task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH - 30.0
NO_DEFENDER_MARGIN = 100.0  # the margin of a course no defender is watched on


def go_to(pos, vel, body, target, power=physics.MAX_POWER):
    """Turn toward `target`, or dash to it when facing it (agent2d's Body_GoToPoint)."""
    offset = target - (pos + vel)
    distance = physics.norm(offset)
    turn = physics.wrap_angle(physics.heading(offset) - body)
    needs_turn = (jnp.abs(turn) > TURN_THRESHOLD) & (distance > 1.0)
    arrived = distance < ARRIVED_DISTANCE
    dash = jnp.where(needs_turn | arrived, 0.0, jnp.minimum(power, distance * 100.0))
    return jnp.where(needs_turn & ~arrived, turn, 0.0), dash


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


def _fastest_along(direction, ball_vel, max_accel):
    """`physics.reachable_speed`, 0 where the kick cannot put the ball on the line, capped at
    the ball's top speed."""
    speed, on_line = physics.reachable_speed(direction, ball_vel, max_accel)
    return jnp.clip(jnp.where(on_line, speed, 0.0), 0.0, physics.BALL_SPEED_MAX)


def smart_kick(pos, vel, body, ball_pos, ball_vel, wanted_vel, speed_fraction):
    """This cycle's kick of agent2d's Body_SmartKick (rcsc KickTable, at most three kicks):
    kick straight away when one kick reaches `speed_fraction` of the wanted speed; otherwise
    park the ball on the kick table's ring so that a second (or third) kick gets it there.
    Returns the ball velocity wanted from this kick; the kicker replans every cycle."""
    direction = wanted_vel / physics.norm(wanted_vel)[..., None]
    needed = speed_fraction * physics.norm(wanted_vel)

    def max_accel(player, ball):
        return physics.max_kick_accel(physics.kick_effectiveness(player, body, ball)[0])

    decay = physics.BALL_DECAY
    accel_now = max_accel(pos, ball_pos)
    one = _fastest_along(direction, ball_vel, accel_now)
    # Two kicks: park at a ring state s1 next cycle, then kick from there.
    next_pos = pos + vel
    states1 = next_pos + KICK_STATES
    park1 = states1 - ball_pos
    ok1 = (physics.norm(park1 - ball_vel) <= accel_now) & (
        physics.norm(park1) <= physics.BALL_SPEED_MAX
    )
    accel1 = max_accel(next_pos, states1)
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
    accel2 = max_accel(after_pos, states2)
    three = jnp.max(
        jnp.where(ok2, _fastest_along(direction, decay * park2, accel2[None]), 0.0), axis=1
    )
    # The fewest kicks that reach the threshold; failing that, the fastest sequence. Parking
    # must gain at least PARK_GAIN, so a kicker the noise leaves just short kicks anyway.
    best_two, best_three = jnp.argmax(two), jnp.argmax(three)
    reaches_in_two = two[best_two] >= needed
    fastest_two = two[best_two] >= three[best_three]
    use_two = reaches_in_two | fastest_two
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


def clamp_to_field(point, margin=1.0):
    """Keep a target inside HFO's attacking half."""
    x = jnp.clip(point[..., 0], margin, task.PITCH_HALF_LENGTH - margin)
    y = jnp.clip(point[..., 1], -task.PITCH_HALF_WIDTH + margin, task.PITCH_HALF_WIDTH - margin)
    return jnp.stack([x, y], axis=-1)


def reach_steps(pos, vel, body, point, cycle, control, dist_thr):
    """agent2d's estimate of the steps a player needs to reach `point` (ShootGenerator's
    maybeGoalieCatch and opponentCanReach): from where its own momentum takes it by `cycle`,
    dashes from rest to within `control` of the point (0.9 or 0.8 of its control area after
    the first cycle), plus its turns (FieldAnalyzer::predict_player_turn_cycle: while the
    point lies more than 15 degrees, or the angle `dist_thr` subtends, off its body, one
    turn each, backwards within 5 m) and one cycle more when it turns at all."""
    inertia = pos + vel * physics.travel(cycle, physics.PLAYER_DECAY)[..., None]
    offset = point - inertia
    distance = physics.norm(offset)
    dash_distance = jnp.maximum(distance - jnp.where(cycle > 1, control, 0.0), 0.0)
    dashes = jnp.where(dash_distance > 0.0, dash_distance / REAL_SPEED_MAX + DASH_LAG, 0.0)
    angle = jnp.abs(physics.wrap_angle(physics.heading(offset) - body))
    angle = jnp.where((distance < BACK_DASH_DISTANCE) & (angle > jnp.pi / 2), jnp.pi - angle, angle)
    margin = jnp.where(
        dist_thr < distance,
        jnp.maximum(TURN_MARGIN, jnp.arcsin(jnp.minimum(dist_thr / distance, 1.0))),
        jnp.pi,
    )
    speed = physics.norm(vel)
    turns = jnp.zeros_like(angle)
    for _ in range(MAX_TURNS):
        turning = angle > margin
        turns = turns + turning
        angle = angle - jnp.where(
            turning, physics.MAX_MOMENT / (1.0 + physics.INERTIA_MOMENT * speed), 0.0
        )
        speed = speed * physics.PLAYER_DECAY
    return dashes + turns + (turns > 0), distance


def best_shot(ball_pos, pos, vel, body, control_areas, num_targets=9, horizon=16):
    """The shot course (target on the goal line, at full speed) agent2d's ShootGenerator
    rates safest, and its margin: the fewest steps (`reach_steps`) any defender has to spare
    reaching the ball's path before it crosses the line; positive when neither reaches it, as
    agent2d requires of a shot. `pos`, `vel`, `body` and `control_areas` (catch area, kickable
    area) are the goalie's and the defender's, in that order: the goalie must reach the path
    in time (at once within its catch area + 0.15 m), a field player a cycle early; defenders
    behind the course, wider than the penalty area or more than 30 m before it are not
    counted (nine courses; agent2d tries 25 speeds and courses, the surrogate full speed only)."""
    inset = jnp.minimum(1.5, 0.6 + 0.042 * physics.norm(jnp.array(task.GOAL_CENTRE) - ball_pos))
    ys = jnp.linspace(-1.0, 1.0, num_targets) * (task.GOAL_HALF_WIDTH - inset)
    targets = jnp.stack([jnp.full_like(ys, task.PITCH_HALF_LENGTH), ys], axis=-1)
    offsets = targets - ball_pos
    line_distance = physics.norm(offsets)
    cycles = jnp.arange(1, horizon + 1)
    travelled = physics.BALL_SPEED_MAX * physics.travel(cycles)
    directions = offsets / line_distance[:, None]
    path = ball_pos + directions[:, None] * travelled[None, :, None]  # (targets, cycles, 2)
    before_line = travelled[None, :] < line_distance[:, None]
    is_goalie = jnp.array([True, False])
    share = jnp.where(is_goalie, GOALIE_CONTROL_SHARE, FIELD_CONTROL_SHARE)
    steps, distance = reach_steps(
        pos[None, None],
        vel[None, None],
        body[None, None],
        path[:, :, None],
        cycles[None, :, None],
        share * control_areas,
        control_areas + jnp.where(is_goalie, 0.1, 0.0),
    )
    caught = distance - control_areas - jnp.where(is_goalie, CATCH_BUFFER, 0.0) < 0.001
    spare = jnp.where(caught, -1.0, steps) - cycles[None, :, None] + jnp.where(is_goalie, 0.0, 1.0)
    ahead = physics.dot((pos - ball_pos)[None], directions[:, None]) > 0.0  # (targets, 2)
    watched = (pos[:, 0] >= SHOT_WATCH_MIN_X) & (
        jnp.abs(pos[:, 1]) <= rules.PENALTY_AREA_HALF_WIDTH
    )
    counted = before_line[..., None] & (ahead & watched)[:, None, :]
    margin = jnp.min(jnp.where(counted, spare, jnp.inf), axis=(1, 2))
    best = jnp.argmax(margin)
    return targets[best], jnp.minimum(margin[best], NO_DEFENDER_MARGIN)


def field_value(point):
    """agent2d's value of the ball at `point` (SampleFieldEvaluator): its x, plus how far it
    is inside 40 m of the goal centre; far from the goal only forward progress counts."""
    goal_distance = physics.norm(point - jnp.array(task.GOAL_CENTRE))
    return point[..., 0] + jnp.maximum(0.0, FIELD_VALUE_RADIUS - goal_distance)


def dribble_target(pos, ball_pos, opponents, distance, wing_angle, safety, toward_goal=False):
    """Where to push the ball: of seven directions (agent2d's dribble search, reduced), the best
    spot while every opponent is `safety` metres farther from it than the dribbler. agent2d's
    own dribbles and HFO's DRIBBLE (its short-dribble generator) look around straight ahead,
    turned `wing_angle` toward the player's wing, for the most `field_value`; with
    `toward_goal` (HFO's DRIBBLE_TO the goal, Body_Dribble) around the goal's direction, for
    the spot nearest the goal."""
    goal = jnp.array(task.GOAL_CENTRE)
    wing = jnp.where(pos[1] >= 0.0, 1.0, -1.0)
    ahead = physics.heading(goal - pos) if toward_goal else 0.0
    angles = ahead + wing * wing_angle + DRIBBLE_ANGLES
    targets = clamp_to_field(ball_pos + physics.unit(angles) * distance, 2.0)
    my_time = physics.norm(targets - pos)
    opponent_time = jnp.min(physics.norm(targets[:, None] - opponents[None]), axis=1)
    safe = opponent_time > my_time + safety
    value = -physics.norm(targets - goal) if toward_goal else field_value(targets)
    score = jnp.where(safe, value, value - 1e3 - 10.0 * (my_time - opponent_time))
    return targets[jnp.argmax(score)]


def away_from(pos, other, distance=10.0):
    """A point `distance` metres from `pos`, straight away from `other`, kept on the field."""
    return clamp_to_field(pos + physics.unit(physics.heading(pos - other)) * distance)
