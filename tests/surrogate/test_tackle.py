"""The defenders' tackle (`surrogate.defense`) against rcssserver's arithmetic written out by
hand: when a tackle succeeds, which defender tackles (agent2d's Bhv_BasicTackle), and where
its best tackle sends the ball (agent2d's TackleGenerator)."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import task
from surrogate import defense, physics
from surrogate.features import AGENT, DEFENDER, GOALIE, TEAMMATE


def _rcssserver_probability(pos, body, ball, exponent):
    """Player::tackle's success chance, as rcssserver writes it (one player, floats)."""
    dx, dy = ball[0] - pos[0], ball[1] - pos[1]
    ahead = dx * math.cos(body) + dy * math.sin(body)
    side = -dx * math.sin(body) + dy * math.cos(body)
    if ahead <= 0.0:  # tackle_back_dist 0: no tackle behind the body
        return 0.0
    fail = (ahead / 2.0) ** exponent + (abs(side) / 1.25) ** exponent
    return max(0.0, 1.0 - fail)


@pytest.mark.parametrize("exponent", [physics.TACKLE_EXPONENT, defense.FOUL_EXPONENT])
def test_tackle_probability_is_rcssservers(exponent):
    rng = np.random.default_rng(0)
    pos = rng.uniform(-3.0, 3.0, (64, 2))
    body = rng.uniform(-math.pi, math.pi, 64)
    ball = np.zeros(2)
    got = np.asarray(
        physics.tackle_probability(jnp.asarray(pos), jnp.asarray(body), ball, exponent)
    )
    want = [_rcssserver_probability(p, b, ball, exponent) for p, b in zip(pos, body, strict=True)]
    np.testing.assert_allclose(got, want, atol=1e-5)
    assert np.any(np.asarray(want) >= defense.MIN_TACKLE_PROBABILITY)  # the sample reaches it


def test_the_best_tackle_near_the_touchline_sends_the_ball_out():
    """A defender facing +x with the ball 1 m ahead, 2 m from the touchline, attackers beside
    the ball: the ball it sends rests beyond the touchline, not toward its own goal."""
    ball = jnp.array([30.0, 32.0])
    attackers = jnp.array([[29.0, 31.5], [20.0, 25.0]])
    accel = defense.tackle_push(jnp.array([29.0, 32.0]), 0.0, ball, jnp.zeros(2), attackers)
    rest = ball + physics.limit(accel, physics.BALL_SPEED_MAX) / (1.0 - physics.BALL_DECAY)
    assert float(rest[1]) > task.PITCH_HALF_WIDTH
    assert float(accel[0]) < 1.0  # not on toward the goal it defends


def _held_state(sim, defender, body, ball=(30.0, 0.0)):
    """The agent holds the ball at `ball`; the defender stands at `defender` facing `body`."""
    pos = np.array([(ball[0] - 0.5, ball[1]), (5.0, 30.0), (52.0, 0.0), defender])
    bodies = (0.0, 0.0, math.pi, body)
    return sim.make_state(ball, pos=pos, body=bodies)


@pytest.mark.parametrize(
    "defender, body, tackles",
    [
        ((31.4, 0.0), math.pi, True),  # 1.4 m in front of it, facing the ball
        ((31.4, 0.0), 0.0, False),  # the ball behind its back
        ((32.5, 0.0), math.pi, False),  # 2.5 m: out of tackle range
        ((30.8, 0.0), math.pi, False),  # within its own kickable area: it kicks, not tackles
    ],
)
def test_defender_tackles_a_held_ball_in_front_within_range(sim, defender, body, tackles):
    state = _held_state(sim, defender, body)
    reach = jnp.array([0, 10, 20, 1], jnp.int32)
    tackling, _, foul, _ = defense.tackles(jax.random.key(0), state, reach)
    assert bool(tackling[1]) == tackles  # [goalie, defender]
    assert not bool(tackling[0])
    assert bool(foul)  # the agent can kick it, outside the penalty area


def test_no_tackle_on_a_loose_ball_the_attackers_do_not_outrun(sim):
    state = _held_state(sim, (31.4, 0.0), math.pi)
    state = state.replace(pos=state.pos.at[AGENT].set([20.0, 0.0]))  # nobody holds it
    reach = jnp.zeros(4, jnp.int32).at[AGENT].set(5).at[TEAMMATE].set(9)
    reach = reach.at[GOALIE].set(20).at[DEFENDER].set(1)
    tackling, _, _, push = defense.tackles(jax.random.key(0), state, reach)
    assert not bool(jnp.any(tackling))
    np.testing.assert_array_equal(np.asarray(push), 0.0)


def test_a_successful_tackle_pushes_the_ball_a_foul_only_outside_the_penalty_area(sim):
    reach = jnp.array([0, 10, 20, 1], jnp.int32)
    for ball, is_foul in (((30.0, 0.0), True), ((45.0, 0.0), False)):
        state = _held_state(sim, (ball[0] + 1.2, 0.0), math.pi, ball)
        for seed in range(20):
            _, success, foul, push = defense.tackles(jax.random.key(seed), state, reach)
            if bool(success[1]):
                break
        assert bool(success[1]), "no success in 20 draws of a >= 0.8 chance"
        assert float(physics.norm(push)) > 1.0
        assert bool(foul) == is_foul


@pytest.mark.parametrize("ball, frozen", [((45.0, 0.0), True), ((30.0, 4.0), False)])
def test_a_plain_tackle_freezes_the_tackler_in_the_env(sim, ball, frozen):
    """In its penalty area the defender's tackle is plain and it stands TACKLE_CYCLES after
    it; far from goal it fouls, and a foul that succeeds leaves it free."""
    states = [_held_state(sim, (ball[0] + 1.2, ball[1]), math.pi, ball)] * 16
    keys = jax.random.split(jax.random.key(1), 16)
    _, after, *_ = sim.run_step(states, [task.Action.GO_TO_BALL] * 16, keys=keys)
    stands = after.frozen[:, 1] == defense.TACKLE_CYCLES  # [goalie, defender]
    if frozen:
        assert np.all(stands)
    else:
        assert not np.all(stands)  # most of the 16 fouls succeed
