"""How a trial starts and ends, as rcssserver's `HFORef` (src/referee.cpp) does it.

Start (`HFORef::resetField`): ball uniform in x in [0, 0.2] * half length, y in [-0.8, 0.8] *
half width; each attacker at the ball plus 10.5 m * (U(0, 1) + offset), offsets drawn without
replacement from ten fixed ones; the goalie on the goal line centre; the defender uniform in
x in [42, 52.5], |y| <= 27.2. End (`HFORef::analyse`), checked in this order: GOAL (the ball
crosses the goal line inside the mouth this cycle), OUT_OF_BOUNDS (the ball outside the
attacking half last cycle), CAPTURED_BY_DEFENSE (a defender within kickable distance of the ball
for 2 cycles while no attacker is, or the goalie at once), OUT_OF_TIME (no player within
kickable distance for more than `max_untouched` cycles, or the trial longer than `max_cycles`).
The goalie's catch (`goalie_catches`) brings it to the ball, where HFORef then finds it within
kickable distance, unless a kick of that cycle takes the ball away.
"""

import jax
import jax.numpy as jnp

from otlpp_jax import task
from surrogate import physics
from surrogate.features import AGENT, DEFENDER, GOALIE, TEAMMATE

BALL_X_RANGE = (0.0, 0.2 * task.PITCH_HALF_LENGTH)
BALL_Y_RANGE = (-0.8 * task.PITCH_HALF_WIDTH, 0.8 * task.PITCH_HALF_WIDTH)
START_OFFSETS = jnp.array(
    [[-1, -1], [-1, 1], [1, 1], [1, -1], [0, 2], [0, -2], [-2, -2], [-2, 2], [2, 2], [2, -2]],
    jnp.float32,
)
OFFSET_SCALE = 0.1 * 2 * task.PITCH_HALF_LENGTH
TURNOVER_CYCLES = 2
GOALIE_CATCH_AREA = 1.25  # agent2d catches inside catchable_area - 0.05
# rcssserver carries out a catch as the command arrives, and the players hear the referee's
# goalie_catch_ball before they decide if it arrives first: in the real dribbler cells (base
# and helios, 300 episodes each, 2026-12-24), the agent's command came after the goalie's
# catch in 188 of 259 catch cycles.
CATCH_HEARD = 188 / 259
GOAL_POST_RADIUS = 0.06
PENALTY_AREA_LENGTH = 16.5
PENALTY_AREA_HALF_WIDTH = 20.16


def initial_positions(key):
    """Ball and player positions at the start of a trial (agent, teammate, goalie, defender)."""
    ball_key, offset_key, jitter_key, defender_key = jax.random.split(key, 4)
    ball = jax.random.uniform(
        ball_key,
        (2,),
        minval=jnp.array([BALL_X_RANGE[0], BALL_Y_RANGE[0]]),
        maxval=jnp.array([BALL_X_RANGE[1], BALL_Y_RANGE[1]]),
    )
    offsets = START_OFFSETS[jax.random.permutation(offset_key, START_OFFSETS.shape[0])[:2]]
    attackers = ball + OFFSET_SCALE * (jax.random.uniform(jitter_key, (2, 2)) + offsets)
    attackers = jnp.stack(
        [
            jnp.clip(attackers[:, 0], -0.1, task.PITCH_HALF_LENGTH),
            jnp.clip(attackers[:, 1], -0.4 * task.PITCH_WIDTH, 0.4 * task.PITCH_WIDTH),
        ],
        axis=-1,
    )
    goalie = jnp.array([[task.PITCH_HALF_LENGTH, 0.0]])
    defender = jax.random.uniform(
        defender_key,
        (1, 2),
        minval=jnp.array([0.8 * task.PITCH_HALF_LENGTH, -0.4 * task.PITCH_WIDTH]),
        maxval=jnp.array([task.PITCH_HALF_LENGTH, 0.4 * task.PITCH_WIDTH]),
    )
    return ball, jnp.concatenate([attackers, goalie, defender], axis=0)


def in_penalty_area(point):
    """Inside the penalty box in front of the attacked goal."""
    return (point[..., 0] >= task.PITCH_HALF_LENGTH - PENALTY_AREA_LENGTH) & (
        jnp.abs(point[..., 1]) <= PENALTY_AREA_HALF_WIDTH
    )


def crossed_goal_line(old_ball, new_ball):
    """Referee::crossGoalLine: the ball crossed the goal line (its x beyond the line by the
    ball's size) during this cycle, between the posts; not from behind the line wide of them."""
    line = task.PITCH_HALF_LENGTH + task.BALL_SIZE
    mouth = task.GOAL_HALF_WIDTH + GOAL_POST_RADIUS
    crosses = (old_ball[0] <= line) & (new_ball[0] > line)
    t = (line - old_ball[0]) / jnp.maximum(new_ball[0] - old_ball[0], 1e-6)
    y_at_line = old_ball[1] + t * (new_ball[1] - old_ball[1])
    behind_wide = (jnp.abs(old_ball[1]) > mouth) & (old_ball[0] > task.PITCH_HALF_LENGTH)
    return crosses & ~behind_wide & (jnp.abs(y_at_line) <= mouth)


def in_play_area(ball):
    """HFORef::inHFOArea: inside the attacking half, touchlines included."""
    return (
        (ball[0] >= 0.0)
        & (ball[0] <= task.PITCH_HALF_LENGTH)
        & (jnp.abs(ball[1]) <= task.PITCH_HALF_WIDTH)
    )


def goalie_catches(goalie, ball_pos):
    """Whether the goalie catches this cycle: agent2d's goalie catches a ball within
    GOALIE_CATCH_AREA in its penalty area (in real HFO, 127 of 146 cycles in play with the
    ball 1.085-1.25 m from it in the box had a catch, none beyond 1.25 m; 2026-12-24)."""
    return (physics.norm(ball_pos - goalie) <= GOALIE_CATCH_AREA) & in_penalty_area(ball_pos)


def catch_position(goalie, ball_pos):
    """(position, body) of a goalie that caught the ball: rcssserver's Player::goalieCatch
    moves it to the ball, the two touching, facing it, and stops it. In HFO mode the server
    stays in play on and the ball keeps its velocity: a kick of the same cycle, or a fast
    ball, leaves the goalie beyond kickable distance and the trial goes on."""
    offset = ball_pos - goalie
    distance = jnp.maximum(physics.norm(offset), 1e-6)
    reach = task.PLAYER_SIZE + task.BALL_SIZE
    return goalie + offset * (1.0 - reach / distance), physics.heading(offset)


def referee(old_ball, new_ball, pos, take_time, untouched, cycle, max_untouched, max_cycles):
    """This cycle's status and the referee's counters (take_time, untouched): `old_ball` is
    where the ball was last cycle, `take_time` and `untouched` the counters after it."""
    goal = crossed_goal_line(old_ball, new_ball)
    # HFORef::analyse judges the ball out where it was last cycle: a ball just over the goal
    # line between the posts (within the ball's size of it) scores the next cycle instead.
    out = ~in_play_area(old_ball)
    distances = physics.norm(new_ball - pos)
    near = distances <= task.KICKABLE_AREA
    # The defence's possession counts only while no attacker is within kickable distance
    # too. HFORef itself adds a cycle whenever a defender is there, attacker or not, and
    # checks the count a cycle later; with its rule the surrogate's captured fraction rises
    # .05-.14 in the passer and dribbler cells (its defenders stand at the ball an attacker
    # keeps more often than real ones do: 2 of 184 real two-cycle takes, 2026-12-24).
    attack_near = near[AGENT] | near[TEAMMATE]
    defense_near = near[GOALIE] | near[DEFENDER]
    take_time = jnp.where(attack_near, 0, jnp.where(defense_near, take_time + 1, take_time))
    untouched = jnp.where(jnp.any(near), 0, untouched + 1)
    # HFORef ends the trial as soon as the goalie is within kickable distance.
    captured = (take_time >= TURNOVER_CYCLES) | near[GOALIE]
    timed_out = (untouched > max_untouched) | (cycle >= max_cycles)
    status = jnp.select(
        [goal, out, captured, timed_out],
        [
            task.Status.GOAL,
            task.Status.OUT_OF_BOUNDS,
            task.Status.CAPTURED_BY_DEFENSE,
            task.Status.OUT_OF_TIME,
        ],
        task.Status.IN_GAME,
    ).astype(jnp.int32)
    return status, take_time, untouched
