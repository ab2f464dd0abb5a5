"""The defender's block (a formation on the ball's position, fitted per field), and its
hold of a ball it reaches."""

import math

import jax.numpy as jnp
import numpy as np

from otlpp_jax import task
from surrogate import defense

BALLS = np.array([[0.0, 0.0], [10.0, -20.0], [30.0, 15.0], [45.0, -5.0], [52.0, 25.0]])


def test_the_designed_block_is_forty_percent_of_the_way_to_goal():
    """As designed, the block lies 0.4 of the way from the ball to the goal centre, no
    deeper than block_max_x."""
    params = defense.DefenseParams()
    want = BALLS + 0.4 * (np.array(task.GOAL_CENTRE) - BALLS)
    want[:, 0] = np.minimum(want[:, 0], params.block_max_x)
    np.testing.assert_allclose(defense.block_position(jnp.asarray(BALLS), params), want, atol=1e-5)


def test_each_block_field_moves_its_own_axis():
    """block_offset and block_spread set the block's y alone; block_depth and block_follow its
    x."""
    params = defense.DefenseParams(
        block_depth=25.0, block_follow=0.4, block_offset=2.5, block_spread=0.3
    )
    block = np.asarray(defense.block_position(jnp.asarray(BALLS), params))
    np.testing.assert_allclose(block[:, 1], 2.5 + 0.3 * BALLS[:, 1], atol=1e-5)
    np.testing.assert_allclose(block[:, 0], np.minimum(25.0 + 0.4 * BALLS[:, 0], 47.5), atol=1e-5)


def test_the_defender_keeps_a_ball_it_reaches_unless_frozen(sim):
    """A 2.7 m/cycle ball past the defender's feet, the attackers far: real agent2d's
    defender kicks to keep what it touches (Bhv_ChainAction), so the step ends captured;
    frozen by its tackle it cannot kick, and the ball rolls on."""
    pos = (*sim.FAR_POSITIONS[:2], (50.0, 0.0), (30.0, 0.0))
    state = sim.make_state(
        (30.3, -0.5), ball_vel=(0.0, 2.7), pos=pos, body=(0.0, 0.0, math.pi, 0.0)
    )
    frozen = state.replace(frozen=jnp.array([0, 5], jnp.int32))
    _, after, *_, info = sim.run_step([state, frozen], [task.Action.NOOP] * 2)
    assert info["status"][0] == task.Status.CAPTURED_BY_DEFENSE
    assert info["status"][1] == task.Status.IN_GAME
    assert np.linalg.norm(after.ball_vel[1]) > 2.0
