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


def _kicks_until_released(ball, wanted, fraction, max_kicks=4, noise=True):
    """Kick with rcssserver's physics (its noise unless `noise` is False) until smart_kick
    stops parking; returns (kicks taken, the ball's speed along `wanted` after the last
    kick)."""
    ball_vel = STILL
    key = jax.random.key(0)
    direction = wanted / jnp.linalg.norm(wanted)
    for kicks in range(1, max_kicks + 1):
        aim = controllers.smart_kick(KICKER, STILL, BODY, ball, ball_vel, wanted, fraction)
        command = physics.Command(
            turn=jnp.zeros(1), dash=jnp.zeros(1), kick=aim[None], kicks=jnp.ones(1, bool)
        )
        key, sub = jax.random.split(key)
        if noise:
            ball_vel = physics.apply_kicks(sub, command, KICKER[None], BODY[None], ball, ball_vel)
        else:  # the park exactly, or the release as fast as one kick can, up to the wanted
            accel = physics.kick_accel(KICKER, BODY, ball)
            reachable = physics.reachable_speed(direction, ball_vel, accel)[0]
            release = jnp.minimum(reachable, jnp.linalg.norm(wanted)) * direction
            ball_vel = jnp.where(jnp.allclose(aim, wanted), release, aim)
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


def test_field_value_is_agent2d_sample_field_evaluator():
    """x plus max(0, 40 - distance to the goal centre), written out."""
    points = np.array([[0.0, 0.0], [10.0, -20.0], [40.0, -12.0], [50.0, 3.0]])
    goal = np.array(task.GOAL_CENTRE)
    want = points[:, 0] + np.maximum(0.0, 40.0 - np.linalg.norm(points - goal, axis=1))
    np.testing.assert_allclose(controllers.field_value(jnp.asarray(points)), want, rtol=1e-6)


FAR_OPPONENTS = (jnp.array([[50.0, 30.0], [50.0, 32.0]]), jnp.zeros((2, 2)), jnp.zeros(2))


def _dribbler(pos):
    return (pos, jnp.zeros(2), jnp.asarray(0.0))


def test_a_free_dribble_keeps_its_lane_and_a_dribble_to_goal_turns_in():
    """Far from the goal agent2d's dribble values forward progress only, so on the wing it
    runs straight ahead; DRIBBLE_TO the goal heads for the goal."""
    me = jnp.array([20.0, -15.0])
    ahead, safe = controllers.dribble_target(_dribbler(me), me, FAR_OPPONENTS, 5.0, 0.0, 1.0)
    to_goal, _ = controllers.dribble_target(
        _dribbler(me), me, FAR_OPPONENTS, 5.0, 0.0, 1.0, toward_goal=True
    )
    assert bool(safe)
    np.testing.assert_allclose(ahead, [25.0, -15.0], atol=1e-5)
    heading = np.arctan2(*(np.array(to_goal) - np.array(me))[::-1])
    goal_heading = np.arctan2(15.0, task.PITCH_HALF_LENGTH - 20.0)
    assert abs(heading - goal_heading) < np.deg2rad(1.0)


def test_a_dribble_goes_around_a_defender_in_its_way():
    """With a defender 6 m straight ahead, the chosen spot is a safe one off its line, and no
    step back."""
    me = jnp.array([20.0, -15.0])
    blocking = (
        jnp.array([[50.0, 30.0], [26.0, -15.0]]),
        jnp.zeros((2, 2)),
        jnp.array([0.0, np.pi]),
    )
    target, safe = controllers.dribble_target(_dribbler(me), me, blocking, 5.0, 0.0, 0.0)
    target = np.array(target)
    assert bool(safe)
    assert abs(target[1] + 15.0) > 2.0 and target[0] >= 20.0 - 1e-4


@pytest.mark.parametrize(
    "distance, ball_angle, kick_angle", [(0.607, -25.1, 167.8), (0.78, -1.2, -121.1)]
)
def test_a_shot_two_kicks_bring_only_near_full_speed_takes_three(distance, ball_angle, kick_angle):
    """KickTable::evaluate lets only a single kick stop short of the wanted speed (at 0.99 of
    it): from these spots two kicks bring a full-speed shot to 2.97-2.98 m/cycle and three to
    3.0, so the shot takes three."""
    ball = KICKER + distance * physics.unit(jnp.deg2rad(ball_angle))
    wanted = physics.BALL_SPEED_MAX * physics.unit(jnp.deg2rad(kick_angle))
    fraction = controllers.SHOT_SPEED_FRACTION
    # Two kicks bring the whole of 0.99 of full speed, so the old rule stopped at two...
    near_full = fraction * wanted
    assert _kicks_until_released(ball, near_full, fraction, noise=False)[0] == 2
    # ...where the whole speed takes three.
    kicks, speed = _kicks_until_released(ball, wanted, fraction, noise=False)
    assert kicks == 3
    assert speed >= physics.BALL_SPEED_MAX - 1e-3
