"""rcssserver's rules for simultaneous kicks, for players running into each other, and its
noise on every moving object."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import task
from surrogate import physics


def _kicks(which, wanted):
    """A Command where the players in `which` kick toward `wanted` (one velocity each)."""
    kicks = jnp.zeros(4, bool).at[jnp.asarray(which)].set(True)
    return physics.Command(
        turn=jnp.zeros(4), dash=jnp.zeros(4), kick=jnp.asarray(wanted, jnp.float32), kicks=kicks
    )


def test_simultaneous_kicks_add_up():
    """Two players at the ball kick it: the ball gets the sum of both kicks (noise included,
    the same key draws the same noise), as rcssserver pushes every kick onto the ball."""
    pos = jnp.array([[0.0, 0.0], [0.5, 0.6], [30.0, 0.0], [30.0, 10.0]])
    body = jnp.array([0.0, -np.pi / 2, 0.0, 0.0])
    ball, ball_vel = jnp.array([0.5, 0.0]), jnp.array([0.1, 0.0])
    wanted = [[0.8, 0.0], [0.0, -0.6], [0.0, 0.0], [0.0, 0.0]]
    key = jax.random.key(0)
    first = physics.apply_kicks(key, _kicks([0], wanted), pos, body, ball, ball_vel)
    second = physics.apply_kicks(key, _kicks([1], wanted), pos, body, ball, ball_vel)
    both = physics.apply_kicks(key, _kicks([0, 1], wanted), pos, body, ball, ball_vel)
    np.testing.assert_allclose(both - ball_vel, (first - ball_vel) + (second - ball_vel), atol=1e-6)
    assert np.linalg.norm(first - ball_vel) > 0.3 and np.linalg.norm(second - ball_vel) > 0.3
    # A kicker out of reach does nothing; the sum is limited to the ball's acceleration.
    far = physics.apply_kicks(key, _kicks([2], wanted), pos, body, ball, ball_vel)
    np.testing.assert_array_equal(far, ball_vel)
    strong = [[3.0, 0.0], [3.0, 0.0], [0.0, 0.0], [0.0, 0.0]]
    pushed = physics.apply_kicks(key, _kicks([0, 1], strong), pos, body, ball, ball_vel)
    assert np.linalg.norm(pushed - ball_vel) <= physics.BALL_ACCEL_MAX + 1e-5


def test_players_that_overlap_are_separated_and_bounce():
    pos = jnp.array([[10.0, 0.0], [10.2, 0.0], [30.0, 0.0], [40.0, 5.0]])
    vel = jnp.array([[0.5, 0.0], [-0.4, 0.1], [0.3, 0.3], [0.0, 0.2]])
    new_pos, new_vel = physics.collide(pos, vel, jnp.full(4, task.PLAYER_SIZE))
    gap = np.linalg.norm(new_pos[1] - new_pos[0])
    np.testing.assert_allclose(gap, 2 * task.PLAYER_SIZE, atol=1e-5)
    np.testing.assert_allclose(new_pos[:2].mean(axis=0), pos[:2].mean(axis=0), atol=1e-6)
    np.testing.assert_allclose(new_vel[:2], -0.1 * vel[:2], atol=1e-7)
    np.testing.assert_array_equal(new_pos[2:], pos[2:])
    np.testing.assert_array_equal(new_vel[2:], vel[2:])


def test_a_ball_that_ends_inside_a_player_is_pushed_out_and_bounces():
    """rcssserver collides the ball with players too: a ball that ends a cycle overlapping a
    player is moved to touching and keeps -0.1 of its velocity, as does the player."""
    pos = jnp.array([[10.0, 0.0], [20.0, 0.0], [30.0, 0.0], [40.0, 5.0], [10.2, 0.1]])
    vel = jnp.array([[0.0, 0.0], [0.3, 0.0], [0.0, 0.0], [0.0, 0.0], [1.5, -0.2]])
    sizes = jnp.array([task.PLAYER_SIZE] * 4 + [task.BALL_SIZE])
    new_pos, new_vel = physics.collide(pos, vel, sizes)
    gap = np.linalg.norm(new_pos[4] - new_pos[0])
    np.testing.assert_allclose(gap, task.PLAYER_SIZE + task.BALL_SIZE, atol=1e-5)
    np.testing.assert_allclose(new_vel[jnp.array([0, 4])], -0.1 * vel[jnp.array([0, 4])], atol=1e-7)
    np.testing.assert_array_equal(new_pos[1:4], pos[1:4])


def test_dot_and_norm_agree_with_numpy_and_refuse_other_vectors():
    """The written-out 2-vector dot and norm match numpy's over broadcast batches, and a
    vector that is not 2-long on its last axis is refused, naming both shapes."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=(5, 1, 2)), rng.normal(size=(1, 7, 2))
    np.testing.assert_allclose(
        physics.dot(jnp.asarray(a), jnp.asarray(b)), np.sum(a * b, -1), rtol=1e-5
    )
    np.testing.assert_allclose(physics.norm(jnp.asarray(a)), np.linalg.norm(a, axis=-1), rtol=1e-5)
    with pytest.raises(ValueError, match=r"\(4, 3\)"):
        physics.norm(jnp.zeros((4, 3)))


def test_inertia_final_point_is_where_a_coasting_player_stops():
    """rcssserver moves a player by its velocity, then decays the velocity by PLAYER_DECAY; a
    plain loop of that settles where inertia_final_point says."""
    pos, vel = np.array([[3.0, -2.0], [0.0, 0.0]]), np.array([[0.6, 0.3], [-0.2, 0.0]])
    stop, speed = pos.copy(), vel.copy()
    for _ in range(60):
        stop, speed = stop + speed, speed * physics.PLAYER_DECAY
    np.testing.assert_allclose(physics.inertia_final_point(pos, vel), stop, atol=1e-6)


def test_the_noise_is_a_uniform_length_in_a_uniform_direction():
    """MPObject::noise: length uniform in [0, rand |vel|], direction uniform."""
    vel = jnp.tile(jnp.array([2.0, 0.0]), (20000, 1))
    noise = np.asarray(physics.noise(jax.random.key(0), vel, physics.BALL_RAND))
    length = np.linalg.norm(noise, axis=1)
    bound = physics.BALL_RAND * 2.0
    assert length.max() <= bound + 1e-6
    np.testing.assert_allclose(length.mean(), bound / 2, rtol=0.02)
    np.testing.assert_allclose(noise.mean(axis=0), [0.0, 0.0], atol=0.003)
    np.testing.assert_allclose(np.abs(noise).mean(axis=0), 2 / np.pi * bound / 2, rtol=0.03)


def test_a_rolling_ball_drifts_as_rcssserver_moves_it():
    """The noise goes into the ball's velocity and carries on (MPObject::_inc: vel += noise,
    pos += vel, vel *= decay): a ball kicked at 2.5 m/cycle is off its line by a spread after
    8 cycles that a plain loop of that update gives (0.4 m; noise on the position alone would
    give 0.1 m)."""
    balls, cycles = 4000, 8

    @jax.jit
    def roll(key):
        def cycle(carry, k):
            pos, vel = carry
            still = physics.Command(
                turn=jnp.zeros(4),
                dash=jnp.zeros(4),
                kick=jnp.zeros((4, 2)),
                kicks=jnp.zeros(4, bool),
            )
            far = jnp.array([[0.0, 30.0], [5.0, 30.0], [10.0, 30.0], [15.0, 30.0]])
            out = physics.move(
                k, still, far, jnp.zeros((4, 2)), jnp.zeros(4), jnp.full(4, 8000.0), pos, vel
            )
            return (out[4], out[5]), None

        start = (jnp.array([10.0, 0.0]), jnp.array([2.5, 0.0]))
        keys = jax.random.split(key, cycles)
        return jax.lax.scan(cycle, start, keys)[0][0]

    lateral = np.asarray(jax.vmap(roll)(jax.random.split(jax.random.key(1), balls)))[:, 1]
    rng = np.random.default_rng(0)
    pos, vel = np.tile([10.0, 0.0], (balls, 1)), np.tile([2.5, 0.0], (balls, 1))
    for _ in range(cycles):
        length = rng.uniform(0.0, 1.0, balls) * physics.BALL_RAND * np.linalg.norm(vel, axis=1)
        angle = rng.uniform(-np.pi, np.pi, balls)
        vel = vel + length[:, None] * np.stack([np.cos(angle), np.sin(angle)], -1)
        pos, vel = pos + vel, vel * physics.BALL_DECAY
    np.testing.assert_allclose(lateral.std(), pos[:, 1].std(), rtol=0.08)
    assert lateral.std() > 0.3
