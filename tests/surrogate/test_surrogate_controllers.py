"""agent2d's smart kick (`controllers.smart_kick`): one kick when one kick is enough, else the
ball parked on the kick table's ring and the speed reached within three kicks."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import task
from surrogate import controllers, physics

KICKER = jnp.array([30.0, 0.0])
STILL = jnp.zeros(2)
BODY = jnp.asarray(0.0)


def _kicks_until_released(ball, wanted, fraction, max_kicks=4):
    """Kick with rcssserver's physics (noise included) until smart_kick stops parking;
    returns (kicks taken, the ball's speed along `wanted` after the last kick)."""
    ball_vel = STILL
    key = jax.random.key(0)
    direction = wanted / jnp.linalg.norm(wanted)
    for kicks in range(1, max_kicks + 1):
        aim = controllers.smart_kick(KICKER, STILL, BODY, ball, ball_vel, wanted, fraction)
        command = physics.Command(
            turn=jnp.zeros(1), dash=jnp.zeros(1), kick=aim[None], kicks=jnp.ones(1, bool)
        )
        key, sub = jax.random.split(key)
        ball_vel = physics.apply_kicks(sub, command, KICKER[None], BODY[None], ball, ball_vel)
        released = bool(jnp.allclose(aim, wanted))
        if released:
            return kicks, float(ball_vel @ direction)
        ball = ball + ball_vel
        ball_vel = ball_vel * physics.BALL_DECAY
        assert float(jnp.linalg.norm(ball - KICKER)) <= task.KICKABLE_AREA, "parked out of reach"
    return max_kicks, float("nan")


def test_a_kick_one_kick_can_reach_is_kicked_at_once():
    ball = KICKER + jnp.array([0.5, 0.0])
    wanted = jnp.array([1.2, 0.3])
    aim = controllers.smart_kick(KICKER, STILL, BODY, ball, STILL, wanted, 0.96)
    np.testing.assert_allclose(aim, wanted)


@pytest.mark.parametrize("ball_offset", [(0.5, 0.0), (0.0, 0.6), (-0.6, 0.3)])
def test_a_full_speed_shot_from_a_still_ball_takes_two_or_three_kicks(ball_offset):
    """One kick accelerates the ball by at most 2.7 m/cycle, so a 3.0 m/cycle shot (HFO's
    SHOOT wants 0.99 of it) needs the ball parked first, as real HFO's shots take 2-3 cycles
    with the ball kickable (measured: 2.6 on average with the base teammate)."""
    ball = KICKER + jnp.array(ball_offset)
    wanted = jnp.array([physics.BALL_SPEED_MAX, 0.0])
    kicks, speed = _kicks_until_released(ball, wanted, controllers.SHOT_SPEED_FRACTION)
    assert kicks in (2, 3)
    assert speed >= 0.95 * physics.BALL_SPEED_MAX
