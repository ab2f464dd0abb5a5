"""Going for the ball as agent2d does (`controllers.intercept_command`): wait for a ball that
comes to the player, meet it with one dash in any of HFO's eight dash directions, else run to
the intercept point; and rcssserver's dash at an angle off the body (`physics.dash_dir_rate`)."""

import jax
import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate import controllers, physics

SIDE_DASH_RATE, BACK_DASH_RATE = 0.4, 0.6  # HFO's server_param, as its game logs record it


def _rcssserver_dir_rate(direction_degrees):
    """Player::dash's dir_rate, written out from rcssserver's source."""
    d = abs(direction_degrees)
    if d > 90.0:
        rate = BACK_DASH_RATE - (BACK_DASH_RATE - SIDE_DASH_RATE) * (1.0 - (d - 90.0) / 90.0)
    else:
        rate = SIDE_DASH_RATE + (1.0 - SIDE_DASH_RATE) * (1.0 - d / 90.0)
    return min(max(rate, 0.0), 1.0)


def test_the_dash_rate_off_the_body_is_rcssserver_s():
    directions = np.linspace(-180.0, 180.0, 73)
    expected = [_rcssserver_dir_rate(d) for d in directions]
    np.testing.assert_allclose(
        physics.dash_dir_rate(jnp.deg2rad(directions)), expected, rtol=1e-5, atol=1e-6
    )


def test_a_side_dash_moves_a_standing_player_sideways_at_the_side_rate():
    """From rest, a full dash at 90 degrees moves the player 0.006 x 100 x 0.4 = 0.24 m to its
    left, give or take rcssserver's 10% velocity noise."""
    command = physics.Command(
        turn=jnp.zeros(1),
        dash=jnp.full(1, physics.MAX_POWER),
        kick=jnp.zeros((1, 2)),
        kicks=jnp.zeros(1, bool),
        dash_dir=jnp.full(1, jnp.pi / 2),
    )
    stamina = jnp.full(1, physics.STAMINA_MAX)
    moved = [
        physics.move_players(
            jax.random.key(seed),
            command,
            jnp.zeros((1, 2)),
            jnp.zeros((1, 2)),
            jnp.zeros(1),
            stamina,
        )[0][0]
        for seed in range(8)
    ]
    expected = physics.DASH_POWER_RATE * physics.MAX_POWER * SIDE_DASH_RATE
    for step in moved:
        assert float(jnp.linalg.norm(step - jnp.array([0.0, expected]))) <= 0.1 * expected + 1e-6


def _next_distance(pos, vel, body, ball_pos, ball_vel, dash, direction):
    """The ball's distance from the player next cycle after a dash, rcssserver without noise
    (a plain reference: acceleration, speed limit, both move)."""
    rate = physics.DASH_POWER_RATE * _rcssserver_dir_rate(np.degrees(direction))
    angle = body + direction
    accel = rate * dash * np.array([np.cos(angle), np.sin(angle)])
    new_vel = vel + accel
    speed = np.linalg.norm(new_vel)
    if speed > physics.PLAYER_SPEED_MAX:
        new_vel = new_vel * physics.PLAYER_SPEED_MAX / speed
    return np.linalg.norm((ball_pos + ball_vel) - (pos + new_vel))


def _scenes(count, seed):
    """Players moving slowly enough that no dash reaches rcssserver's speed limit."""
    rng = np.random.default_rng(seed)
    pos = rng.uniform([10.0, -20.0], [40.0, 20.0], (count, 2))
    vel = rng.uniform(-0.3, 0.3, (count, 2))
    body = rng.uniform(-np.pi, np.pi, count)
    ball_pos = pos + rng.uniform(-3.5, 3.5, (count, 2))
    ball_vel = rng.uniform(-1.6, 1.6, (count, 2))
    return pos, vel, body, ball_pos, ball_vel


def test_one_dash_is_taken_when_one_dash_meets_the_ball_and_it_does():
    """Against a brute-force search over HFO's eight dash directions at 201 powers each:
    where waiting will not do, the controller dashes once exactly when some dash brings the
    next cycle's ball within the kickable area less 0.075 m, and its dash does; else it
    turns to run to its point (here 30 m behind it)."""
    pos, vel, body, ball_pos, ball_vel = _scenes(400, seed=3)
    behind = pos - 30.0 * np.stack([np.cos(body), np.sin(body)], axis=1)

    def command(pos, vel, body, ball_pos, ball_vel, point):
        run = controllers.go_to(pos, vel, body, point)
        return controllers.intercept_command(pos, vel, body, ball_pos, ball_vel, run)

    turn, dash, direction = map(
        np.asarray, jax.jit(jax.vmap(command))(pos, vel, body, ball_pos, ball_vel, behind)
    )
    directions = np.radians([0.0, 45.0, -45.0, 180.0, 135.0, -135.0, 90.0, -90.0])
    powers = np.linspace(-physics.MAX_POWER, physics.MAX_POWER, 201)
    reach = task.KICKABLE_AREA - controllers.ONE_DASH_BUFFER
    counts = {"waits": 0, "dashes": 0, "runs": 0}
    for i in range(len(pos)):
        scene = (pos[i], vel[i], body[i], ball_pos[i], ball_vel[i])
        noise = np.linalg.norm(ball_vel[i]) * physics.BALL_RAND
        waits = any(
            np.linalg.norm(
                ball_pos[i]
                + ball_vel[i] * float(physics.travel(k))
                - (pos[i] + vel[i] * float(physics.travel(k, physics.PLAYER_DECAY)))
            )
            <= task.KICKABLE_AREA - controllers.WAIT_BUFFER - noise
            for k in (1, 2, 3)
        )
        nearest = min(_next_distance(*scene, p, d) for d in directions for p in powers)
        if waits:
            assert dash[i] == 0.0, i
            counts["waits"] += 1
        elif nearest <= reach - 1e-3:
            assert turn[i] == 0.0, i
            assert _next_distance(*scene, dash[i], direction[i]) <= reach + 1e-4, i
            counts["dashes"] += 1
        elif nearest > reach + 1e-2:
            assert turn[i] != 0.0 and dash[i] == 0.0, i
            counts["runs"] += 1
    assert min(counts.values()) >= 20, counts


def _approaches(count, seed):
    """Balls rolling at 1.2-2 m/cycle from 4-8 m away on a line that passes within 1.6 m of
    a player who moves slowly, facing anywhere."""
    rng = np.random.default_rng(seed)
    angle = rng.uniform(-np.pi, np.pi, count)
    along = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    across = np.stack([-along[:, 1], along[:, 0]], axis=1)
    pos = np.tile([25.0, 0.0], (count, 1))
    ball_pos = (
        pos
        - rng.uniform(4.0, 8.0, (count, 1)) * along
        + rng.uniform(-1.6, 1.6, (count, 1)) * across
    )
    ball_vel = rng.uniform(1.2, 2.0, (count, 1)) * along
    vel = rng.uniform(-0.3, 0.3, (count, 2))
    body = rng.uniform(-np.pi, np.pi, count)
    return pos, vel, body, ball_pos, ball_vel


def _gets_the_ball(key, pos, vel, body, ball_pos, ball_vel, intercepting, cycles=6):
    """Whether the player, going for the ball for `cycles` cycles of rcssserver's physics
    (noise included), has it within its kickable area at a cycle's end."""
    pos = jnp.stack([pos, jnp.array([60.0, 30.0])])  # a bystander far away
    vel, body = jnp.stack([vel, jnp.zeros(2)]), jnp.stack([body, 0.0])
    stamina = jnp.full(2, physics.STAMINA_MAX)
    got = jnp.zeros((), bool)
    for _ in range(cycles):
        point = controllers.intercepts(pos, ball_pos, ball_vel)[0][0]
        turn, dash = controllers.go_to(pos[0], vel[0], body[0], point)
        direction = jnp.zeros(())
        if intercepting:
            turn, dash, direction = controllers.intercept_command(
                pos[0], vel[0], body[0], ball_pos, ball_vel, (turn, dash)
            )
        command = physics.Command(
            turn=jnp.stack([turn, 0.0]),
            dash=jnp.stack([dash, 0.0]),
            kick=jnp.zeros((2, 2)),
            kicks=jnp.zeros(2, bool),
            dash_dir=jnp.stack([direction, 0.0]),
        )
        key, sub = jax.random.split(key)
        pos, vel, body, stamina, ball_pos, ball_vel = physics.move(
            sub, command, pos, vel, body, stamina, ball_pos, ball_vel
        )
        got = got | (physics.norm(ball_pos - pos[0]) <= task.KICKABLE_AREA)
    return got


def test_a_ball_rolling_at_or_across_a_player_is_met_not_stepped_past():
    """Running to the intercept point alone, a player closing on the ball steps past it
    between two cycles: in the surrogate before this controller, the teammate received 68% of
    the balls that came within 2 m of it in the agent2d passer cell, the real base teammate
    250 of 250. Going for it as Body_Intercept does, it meets at least 95% of these balls,
    and at least 5% more than running to the point."""
    scenes = tuple(map(jnp.asarray, _approaches(400, seed=0)))
    keys = jax.random.split(jax.random.key(0), 400)
    shares = {
        intercepting: float(
            jnp.mean(
                jax.jit(jax.vmap(lambda k, *s, i=intercepting: _gets_the_ball(k, *s, i)))(
                    keys, *scenes
                )
            )
        )
        for intercepting in (True, False)
    }
    assert shares[True] >= 0.95, shares
    assert shares[True] - shares[False] >= 0.05, shares
