"""One 100 ms simulation cycle, close to rcssserver's defaults (player type 0, no wind).

Each player sends one command per cycle, as in rcssserver: a turn, a dash (along its body or
at an angle to it, slower off the body), or a kick. A `Command` holds all three; the
controllers fill in one and leave the others at zero. Kicks are given as the ball velocity
wanted; `apply_kicks` turns that into a power-limited acceleration with rcssserver's kick
effectiveness and noise.
"""

import jax
import jax.numpy as jnp
from flax import struct

from otlpp_jax import task

BALL_DECAY = 0.94
BALL_SPEED_MAX = 3.0
BALL_ACCEL_MAX = 2.7
BALL_RAND = 0.05
PLAYER_DECAY = 0.4
PLAYER_SPEED_MAX = 1.05
PLAYER_ACCEL_MAX = 1.0
PLAYER_RAND = 0.1
DASH_POWER_RATE = 0.006
MAX_POWER = 100.0
KICK_POWER_RATE = 0.027
KICK_RAND = 0.1
INERTIA_MOMENT = 5.0
MAX_MOMENT = jnp.pi
STAMINA_MAX = 8000.0
STAMINA_INC_MAX = 45.0
SIDE_DASH_RATE = 0.4  # HFO's server: dashes at 90 degrees off the body accelerate at 0.4...
BACK_DASH_RATE = 0.6  # ...and at 180 degrees at 0.6 of a forward dash's rate


@struct.dataclass
class Command:
    """One cycle's command per player (leading axis: players)."""

    turn: jax.Array  # wanted body turn, radians (limited by inertia)
    dash: jax.Array  # dash power in [-100, 100] (negative: backwards)
    kick: jax.Array  # (.., 2) wanted ball velocity after the kick, m/cycle
    kicks: jax.Array  # bool: this player kicks (only effective when kickable)
    dash_dir: jax.Array = 0.0  # the dash's direction off the body, radians


def travel(cycles, decay=BALL_DECAY):
    """How far a ball (or, with PLAYER_DECAY, a player) goes in `cycles` cycles per m/cycle
    of its first speed without being kicked or dashing (rcssserver's decay: (1 - d^n) / (1 - d))."""
    return (1.0 - decay**cycles) / (1.0 - decay)


def inertia_final_point(pos, vel):
    """Where a player coasting at `vel` stops (rcsc's inertiaFinalPoint: the limit of `travel`
    with PLAYER_DECAY)."""
    return pos + vel / (1.0 - PLAYER_DECAY)


def wrap_angle(angle):
    """Angle in [-pi, pi)."""
    return (angle + jnp.pi) % (2 * jnp.pi) - jnp.pi


def unit(angle):
    """Unit vector at `angle` (last axis of size 2)."""
    return jnp.stack([jnp.cos(angle), jnp.sin(angle)], axis=-1)


def heading(vector):
    """Direction of a vector (last axis of size 2), radians."""
    return jnp.arctan2(vector[..., 1], vector[..., 0])


def dot(a, b):
    """Dot product of 2-vectors (last axis), written out by component: XLA's CPU sums over a
    last axis of 2 are several times slower than the two products."""
    if a.shape[-1] != 2 or b.shape[-1] != 2:
        raise ValueError(
            f"dot takes 2-vectors on the last axis, got shapes {a.shape} and {b.shape}"
        )
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def norm(vector):
    """Euclidean length of 2-vectors (last axis)."""
    return jnp.sqrt(dot(vector, vector) + 1e-12)


def limit(vector, max_length):
    """Scale `vector` down to at most `max_length` (last axis)."""
    length = norm(vector)
    return vector * jnp.minimum(1.0, max_length / length)[..., None]


def kick_effectiveness(player_pos, player_body, ball_pos):
    """rcssserver's kick power reduction for the ball's distance and direction from the body."""
    offset = ball_pos - player_pos
    dir_diff = jnp.abs(wrap_angle(heading(offset) - player_body)) / jnp.pi
    dist_diff = jnp.maximum(0.0, norm(offset) - task.PLAYER_SIZE - task.BALL_SIZE)
    dist_diff = jnp.minimum(dist_diff / task.KICKABLE_MARGIN, 1.0)
    return 1.0 - 0.25 * dir_diff - 0.25 * dist_diff, dir_diff, dist_diff


def max_kick_accel(effectiveness):
    """The most a kick of this effectiveness can accelerate the ball (m/cycle)."""
    return jnp.minimum(KICK_POWER_RATE * MAX_POWER * effectiveness, BALL_ACCEL_MAX)


def kick_accel(player_pos, player_body, ball_pos):
    """The most this player's kick can accelerate the ball where it lies (m/cycle):
    rcssserver's kick power rate x max power x `kick_effectiveness`, capped at
    ball_accel_max (Player::kick)."""
    return max_kick_accel(kick_effectiveness(player_pos, player_body, ball_pos)[0])


def reachable_speed(direction, ball_vel, max_accel):
    """(fastest speed along the unit `direction` one kick of `max_accel` gives a ball moving
    at `ball_vel`, whether the kick can put the ball on that line at all)."""
    along = dot(direction, ball_vel)
    discriminant = along**2 - dot(ball_vel, ball_vel) + max_accel**2
    return along + jnp.sqrt(jnp.maximum(discriminant, 0.0)), discriminant >= 0.0


def _accel_keeping_direction(wanted_vel, ball_vel, max_accel):
    """Kick acceleration that sends the ball along `wanted_vel`'s direction, as fast as that
    speed or the kick's power allows (agent2d's smart kick aims before it accelerates)."""
    direction = wanted_vel / norm(wanted_vel)[..., None]
    reachable, on_line = reachable_speed(direction, ball_vel, max_accel)
    speed = jnp.minimum(norm(wanted_vel), reachable)
    accel = direction * speed[..., None] - ball_vel
    fallback = limit(wanted_vel - ball_vel, max_accel)
    return jnp.where(on_line[..., None], limit(accel, max_accel), fallback)


def full_dash_accel(angle):
    """The acceleration of one dash at MAX_POWER along `angle` (effort 1)."""
    return DASH_POWER_RATE * MAX_POWER * unit(angle)


def kicking(kicks, player_pos, ball_pos):
    """Which of the players asking to kick (`kicks`) have the ball within kickable distance:
    the kicks rcssserver carries out."""
    return kicks & (norm(ball_pos - player_pos) <= task.KICKABLE_AREA)


def apply_kicks(key, command, player_pos, player_body, ball_pos, ball_vel, push=None):
    """Ball velocity after this cycle's kicks and `push` (the defenders' tackles). As in
    rcssserver (`Stadium::kickTaken` and `tackleTaken` push each acceleration, noise included,
    onto the ball; `MPObject::_inc` limits the sum), the kicks of every kickable kicker add
    up: each aims as if it kicked alone, so two players kicking the same ball send it
    somewhere neither wanted."""
    kicks = kicking(command.kicks, player_pos, ball_pos)
    effectiveness, dir_diff, dist_diff = kick_effectiveness(player_pos, player_body, ball_pos)
    max_accel = max_kick_accel(effectiveness)
    accel = _accel_keeping_direction(command.kick, ball_vel, max_accel)
    power = norm(accel) / (KICK_POWER_RATE * effectiveness)
    position_rate = 0.5 + 0.25 * (dir_diff + dist_diff)
    speed_rate = 0.5 + 0.5 * norm(ball_vel) / (BALL_SPEED_MAX * BALL_DECAY)
    noise_radius = KICK_RAND * power / MAX_POWER * (position_rate + speed_rate)
    angle_key, radius_key = jax.random.split(key)
    noise_angle = jax.random.uniform(angle_key, kicks.shape, minval=-jnp.pi, maxval=jnp.pi)
    noise = (
        unit(noise_angle) * (noise_radius * jax.random.uniform(radius_key, kicks.shape))[..., None]
    )
    push = jnp.zeros(2) if push is None else push
    pushed = jnp.any(kicks) | jnp.any(push != 0.0)
    total = jnp.sum(jnp.where(kicks[:, None], accel + noise, 0.0), axis=0) + push
    return jnp.where(
        pushed, limit(ball_vel + limit(total, BALL_ACCEL_MAX), BALL_SPEED_MAX), ball_vel
    )


def noise(key, vel, rand):
    """rcssserver's MPObject::noise, added to every moving object's velocity each cycle (so
    it carries on in later cycles): a vector of length uniform in [0, `rand` |vel|], its
    direction uniform."""
    length_key, angle_key = jax.random.split(key)
    length = jax.random.uniform(length_key, vel.shape[:-1]) * rand * norm(vel)
    angle = jax.random.uniform(angle_key, vel.shape[:-1], minval=-jnp.pi, maxval=jnp.pi)
    return length[..., None] * unit(angle)


def dash_dir_rate(direction):
    """The share of a dash's acceleration at `direction` off the body (rcssserver's
    Player::dash: 1 ahead, SIDE_DASH_RATE at 90 degrees, BACK_DASH_RATE behind, linear
    between)."""
    off = jnp.abs(wrap_angle(direction)) / (jnp.pi / 2)
    return jnp.where(
        off > 1.0,
        BACK_DASH_RATE - (BACK_DASH_RATE - SIDE_DASH_RATE) * (2.0 - off),
        SIDE_DASH_RATE + (1.0 - SIDE_DASH_RATE) * (1.0 - off),
    )


def move_players(key, command, pos, vel, body, stamina):
    """Turn, dash and move every player one cycle (rcssserver's inertia and noise); returns
    the velocities before decay, which `collide` needs."""
    speed = norm(vel)
    max_turn = MAX_MOMENT / (1.0 + INERTIA_MOMENT * speed)
    body = wrap_angle(body + jnp.clip(command.turn, -max_turn, max_turn))
    # rcssserver's Player::dash: a backward dash (negative power) accelerates at the full
    # rate but costs twice its power in stamina.
    backward = command.dash < 0.0
    stamina_used = jnp.minimum(jnp.where(backward, -2.0, 1.0) * command.dash, stamina)
    power = jnp.where(backward, -0.5, 1.0) * stamina_used
    rate = DASH_POWER_RATE * dash_dir_rate(command.dash_dir)
    accel = limit(unit(body + command.dash_dir) * (rate * power)[:, None], PLAYER_ACCEL_MAX)
    vel = limit(vel + accel, PLAYER_SPEED_MAX)
    vel = vel + noise(key, vel, PLAYER_RAND)
    stamina = jnp.clip(stamina - stamina_used + STAMINA_INC_MAX, 0.0, STAMINA_MAX)
    return pos + vel, vel, body, stamina


def move_ball(key, pos, vel):
    """Move the ball one cycle with rcssserver's noise; returns its new position and its
    velocity before decay."""
    vel = vel + noise(key, vel, BALL_RAND)
    return pos + vel, vel


def collide(pos, vel, sizes):
    """rcssserver's collisions in play-on (`Stadium::collisions`, one pass): any two objects
    (players, the ball) closer than their summed sizes are moved apart to touching, each half
    the way along the line between them, and every object that collided keeps -0.1 of its
    velocity (`updateCollisionVel`). A player that runs into the ball knocks it away."""
    offsets = pos[:, None, :] - pos[None, :, :]
    distance = norm(offsets)
    reach = sizes[:, None] + sizes[None, :]
    overlap = ~jnp.eye(pos.shape[0], dtype=bool) & (distance < reach)
    depth = jnp.where(overlap, (reach - distance) / 2, 0.0)
    push = jnp.sum(offsets / distance[..., None] * depth[..., None], axis=1)
    collided = jnp.any(overlap, axis=1)
    return pos + push, jnp.where(collided[:, None], -0.1 * vel, vel)


def move(key, command, pos, vel, body, stamina, ball_pos, ball_vel):
    """Players and ball one cycle: move, collide, decay (rcssserver's order). Returns
    (pos, vel, body, stamina, ball_pos, ball_vel)."""
    player_key, ball_key = jax.random.split(key)
    pos, vel, body, stamina = move_players(player_key, command, pos, vel, body, stamina)
    ball_pos, ball_vel = move_ball(ball_key, ball_pos, ball_vel)
    sizes = jnp.append(jnp.full(pos.shape[0], task.PLAYER_SIZE), task.BALL_SIZE)
    objects, velocities = collide(
        jnp.concatenate([pos, ball_pos[None]]), jnp.concatenate([vel, ball_vel[None]]), sizes
    )
    return (
        objects[:-1],
        velocities[:-1] * PLAYER_DECAY,
        body,
        stamina,
        objects[-1],
        velocities[-1] * BALL_DECAY,
    )


def kick_speed_to_reach(distance, end_speed):
    """Initial ball speed that covers `distance` and still moves at `end_speed` on arrival."""
    return jnp.minimum(distance * (1.0 - BALL_DECAY) + end_speed, BALL_SPEED_MAX)


# rcssserver's tackle (Player::tackle, protocol >= 12): the ball must lie in front of the body
# (tackle_back_dist 0), and fails with probability (x / 2)^e + (|y| / 1.25)^e in body axes.
TACKLE_DIST = 2.0
TACKLE_WIDTH = 1.25
TACKLE_EXPONENT = 6.0


def tackle_probability(pos, body, ball, exponent):
    """rcssserver's tackle success probability for players at `pos` facing `body` (radians)."""
    offset = ball - pos
    cos, sin = jnp.cos(body), jnp.sin(body)
    ahead = offset[..., 0] * cos + offset[..., 1] * sin
    side = -offset[..., 0] * sin + offset[..., 1] * cos
    fail = (jnp.maximum(ahead, 0.0) / TACKLE_DIST) ** exponent + (
        jnp.abs(side) / TACKLE_WIDTH
    ) ** exponent
    return jnp.where(ahead > 0.0, jnp.clip(1.0 - fail, 0.0, 1.0), 0.0)
