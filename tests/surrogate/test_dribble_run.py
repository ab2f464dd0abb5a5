"""A dribbler runs after its dribble kick (agent2d's dribble intention: one kick, then dashes)
instead of kicking the ball again while it is still within reach."""

import jax.numpy as jnp
import pytest

from otlpp_jax import task
from surrogate import actions, controllers, styles, teammate
from surrogate.features import AGENT, TEAMMATE

A = task.Action
# The ball 0.6 m ahead of the player it is next to; the other attacker and defenders far off.
BALL = (20.0, 0.0)
POSITIONS = ((19.4, 0.0), (5.0, 30.0), (52.0, 0.0), (45.0, 30.0))
MATE_POSITIONS = ((5.0, 30.0), (19.4, 0.0), (52.0, 0.0), (45.0, 30.0))
SHOT = (jnp.array([52.5, 0.0]), jnp.float32(-5.0))  # no safe shot: the dribble does not shoot


def _state(sim, positions, dribbling):
    state = sim.make_state(BALL, pos=positions)
    return state.replace(dribbling=jnp.asarray(dribbling, jnp.int32))


@pytest.mark.parametrize("action", [A.SHORT_DRIBBLE, A.LONG_DRIBBLE])
def test_the_agent_kicks_then_runs_after_the_ball(sim, action):
    points = jnp.tile(jnp.asarray(BALL), (4, 1))
    params = actions.ActionParams()
    fresh = actions.agent_command(action, _state(sim, POSITIONS, (0, 0)), points, SHOT[0], params)
    assert bool(fresh[3]) and bool(fresh[4])  # kicks, and it is a dribble kick
    running = actions.agent_command(action, _state(sim, POSITIONS, (2, 0)), points, SHOT[0], params)
    assert not bool(running[3]) and not bool(running[4])  # no kick while it runs
    assert float(running[1]) > 0.0  # it dashes after the ball instead


def test_the_teammate_kicks_then_runs_after_the_ball(sim):
    style = styles.DESIGNED_STYLES["agent2d"].replace(pass_tendency=0.0, shoot_range=0.0)
    points = jnp.tile(jnp.asarray(BALL), (4, 1))
    reach = jnp.array([20, 0, 20, 20], jnp.int32)
    fresh = teammate.teammate_command(
        _state(sim, MATE_POSITIONS, (0, 0)), style, points, reach, SHOT
    )
    assert bool(fresh[3]) and bool(fresh[5])  # kicks: a dribble
    running = teammate.teammate_command(
        _state(sim, MATE_POSITIONS, (0, 2)), style, points, reach, SHOT
    )
    assert not bool(running[3]) and float(running[1]) > 0.0


def test_a_dribble_kick_starts_the_run_in_the_env(sim):
    """After the agent's dribble kick the env counts DRIBBLE_RUN_CYCLES down."""
    _, after, *_ = sim.run_step([_state(sim, POSITIONS, (0, 0))], [A.SHORT_DRIBBLE])
    assert after.dribbling[0, AGENT] == controllers.DRIBBLE_RUN_CYCLES
    assert after.dribbling[0, TEAMMATE] == 0


def test_hfo_dribble_dribbles_even_with_a_safe_shot(sim):
    """HFO's DRIBBLE: the action chain's dribble replaces the shot its doPreprocess may have
    kicked for (rcsc keeps the last body command); SHOOT shoots."""
    ball, positions = (40.0, 0.0), ((39.4, 0.0), (5.0, 30.0), (52.0, 0.0), (45.0, 30.0))
    state = sim.make_state(ball, pos=positions)
    points = jnp.tile(jnp.asarray(ball), (4, 1))
    safe_shot = jnp.array([52.5, 3.0])
    params = actions.ActionParams()
    dribble = actions.agent_command(A.SHORT_DRIBBLE, state, points, safe_shot, params)
    assert bool(dribble[4]) and float(jnp.linalg.norm(dribble[2])) < 1.5
    shoot = actions.agent_command(A.SHOOT, state, points, safe_shot, params)
    assert bool(shoot[3]) and not bool(shoot[4])  # a kick (or its parking kick), no dribble
