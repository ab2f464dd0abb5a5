"""The scripted teammate's positioning rules (`surrogate.teammate`) against plain arithmetic:
where it waits (its formation) and when it goes for the ball (agent2d's Bhv_BasicMove)."""

import jax.numpy as jnp
import numpy as np
import pytest

from surrogate import styles, teammate
from surrogate.features import AGENT, DEFENDER, GOALIE, TEAMMATE

STYLE = styles.DESIGNED_STYLES["agent2d"].replace(
    support_depth=3.0,
    support_follow=0.5,
    support_offset=-2.0,
    support_drift=-0.2,
    support_spread=0.6,
    support_width=4.0,
    marking_response=0.0,
    intercept_margin=0.0,
    idle_margin=-3.0,
)


@pytest.mark.parametrize("ball", [(10.0, 8.0), (30.0, -12.0), (20.0, 0.5)])
def test_support_position_is_the_formation_plus_the_far_side_width(ball):
    pos = jnp.zeros((4, 2)).at[GOALIE].set([50.0, 0.0]).at[DEFENDER].set([45.0, 20.0])
    got = np.asarray(teammate.support_position(pos, jnp.asarray(ball), STYLE))
    side = -1.0 if ball[1] >= 0 else 1.0
    want = (3.0 + 0.5 * ball[0], -2.0 - 0.2 * ball[0] + 0.6 * ball[1] + side * 4.0)
    np.testing.assert_allclose(got, want, rtol=1e-6)


def _reach(agent, mate, goalie, defender):
    cycles = [0, 0, 0, 0]
    for index, value in ((AGENT, agent), (TEAMMATE, mate), (GOALIE, goalie), (DEFENDER, defender)):
        cycles[index] = value
    return jnp.asarray(cycles, jnp.int32)


@pytest.mark.parametrize(
    "agent_kickable, reach, chases",
    [
        (False, (9, 3, 20, 20), True),  # within CHASE_CYCLES: always
        (False, (9, 3, 20, 0), True),  # ... even with a defender at the ball
        (False, (9, 6, 20, 20), True),  # first, no defender sooner
        (False, (9, 6, 20, 3), False),  # first, but a defender 3 cycles sooner
        (False, (9, 6, 20, 4), True),  # ... only 2 cycles sooner
        (False, (5, 6, 20, 20), False),  # the agent is first
        (True, (0, 2, 20, 20), False),  # the agent holds the ball
    ],
)
def test_chases_the_ball_as_agent2d_bhv_basic_move(agent_kickable, reach, chases):
    got = teammate.chases_ball(
        jnp.asarray(agent_kickable), jnp.asarray(True), _reach(*reach), STYLE
    )
    assert bool(got) == chases


@pytest.mark.parametrize(
    "reach, agent_goes, chases",
    [
        ((5, 6, 20, 20), True, False),  # the agent is first and goes for the ball
        ((5, 6, 20, 20), False, True),  # ... standing: 1.05 m behind is inside idle_margin 3 m
        ((5, 8, 20, 20), False, False),  # ... 3.15 m behind is not
    ],
)
def test_an_idle_agent_is_left_less_of_the_ball(reach, agent_goes, chases):
    got = teammate.chases_ball(jnp.asarray(False), jnp.asarray(agent_goes), _reach(*reach), STYLE)
    assert bool(got) == chases
