"""A dribbler runs after its dribble kick (agent2d's dribble intention: one kick, then dashes)
instead of kicking the ball again while it is still within reach; HFO's DRIBBLE_TO
(Body_Dribble2008) walks the ball to the goal at its feet."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from otlpp_jax import task
from surrogate import actions, controllers, physics, styles, teammate
from surrogate.features import AGENT, TEAMMATE

A = task.Action
# The ball 0.6 m ahead of the player it is next to; the other attacker and defenders far off.
BALL = (20.0, 0.0)
POSITIONS = ((19.4, 0.0), (5.0, 30.0), (52.0, 0.0), (45.0, 30.0))
MATE_POSITIONS = ((5.0, 30.0), (19.4, 0.0), (52.0, 0.0), (45.0, 30.0))
SHOT = (jnp.array([52.5, 0.0]), jnp.float32(3.0), jnp.float32(-5.0))  # no safe shot: no shooting
COURSE = jnp.array([*SHOT[0], SHOT[1]])  # where SHOOT would kick: target x, y, first speed
REACH = jnp.array([0, 20, 20, 20], jnp.int32)  # intercept cycles: the defenders far from the ball


def _state(sim, positions, dribbling, ball=BALL):
    state = sim.make_state(ball, pos=positions)
    return state.replace(dribbling=jnp.asarray(dribbling, jnp.int32))


def test_the_agent_kicks_then_runs_after_the_ball(sim):
    points = jnp.tile(jnp.asarray(BALL), (4, 1))
    params, action = actions.ActionParams(), A.SHORT_DRIBBLE
    fresh = actions.agent_command(
        action, _state(sim, POSITIONS, (0, 0)), points, REACH, COURSE, params
    )
    assert bool(fresh[3]) and bool(fresh[4])  # kicks, and it is a dribble kick
    running = actions.agent_command(
        action, _state(sim, POSITIONS, (2, 0)), points, REACH, COURSE, params
    )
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


def test_the_run_ends_when_the_agent_asks_for_something_else(sim):
    """IntentionNormalDribble is finished when it was not executed last cycle: after its
    dribble kick, an agent that asks for PASS (or any other action) has no run left, one that
    keeps asking for DRIBBLE runs on (the ball 1.05 m ahead, in reach: a dash does not run
    into it)."""
    ahead = (20.45, 0.0)
    _, after, *_ = sim.run_step(
        [_state(sim, POSITIONS, (2, 0), ahead), _state(sim, POSITIONS, (2, 0), ahead)],
        [A.PASS, A.SHORT_DRIBBLE],
    )
    assert after.dribbling[0, AGENT] == 0
    assert after.dribbling[1, AGENT] == 1


def _runs_end_reference(pos, vel, body, ball_pos, ball_vel, collisions=True):
    """IntentionNormalDribble::finished's world checks and (with `collisions`) doDash's
    collision check, written out: a kickable teammate or opponent, the next ball within 0.5 m
    of the pitch's edge, or the runner's full dash (power 100, dash power rate 0.006) along
    its body bringing it within player size + ball size (0.385 m) of the next ball."""
    kickable = [np.linalg.norm(ball_pos - p) <= task.KICKABLE_AREA for p in pos]
    nxt = ball_pos + ball_vel
    out = abs(nxt[0]) > task.PITCH_HALF_LENGTH - 0.5 or abs(nxt[1]) > task.PITCH_HALF_WIDTH - 0.5
    opponent = kickable[2] or kickable[3]
    ends = []
    for runner, other in ((0, 1), (1, 0)):
        dashed = (
            pos[runner] + vel[runner] + 0.6 * np.array([np.cos(body[runner]), np.sin(body[runner])])
        )
        collides = collisions and np.linalg.norm(nxt - dashed) < 0.385
        ends.append(out or opponent or kickable[other] or collides)
    return ends


def test_the_runs_end_as_intention_normal_dribble_says():
    rng = np.random.default_rng(5)
    ends = jax.jit(jax.vmap(controllers.dribble_runs_end))
    cases = 2000
    ball = rng.uniform([40.0, 25.0], [53.0, 34.5], (cases, 2))
    pos = ball[:, None] + rng.uniform(-2.0, 2.0, (cases, 4, 2))
    vel = rng.uniform(-0.6, 0.6, (cases, 4, 2))
    body = rng.uniform(-np.pi, np.pi, (cases, 4))
    ball_vel = rng.uniform(-1.0, 1.0, (cases, 2))
    got = np.asarray(ends(pos, vel, body, ball, ball_vel))
    inputs = list(zip(pos, vel, body, ball, ball_vel, strict=True))
    expected = np.array([_runs_end_reference(*case) for case in inputs])
    np.testing.assert_array_equal(got, expected)
    assert 0.1 < expected.mean() < 0.9
    # The collision check ends runs the world checks alone leave going.
    world_only = np.array([_runs_end_reference(*case, collisions=False) for case in inputs])
    assert np.sum(expected & ~world_only) >= 20


def test_hfo_dribble_dribbles_even_with_a_safe_shot(sim):
    """HFO's DRIBBLE: the action chain's dribble replaces the shot its doPreprocess may have
    kicked for (rcsc keeps the last body command); SHOOT shoots."""
    ball, positions = (40.0, 0.0), ((39.4, 0.0), (5.0, 30.0), (52.0, 0.0), (45.0, 30.0))
    state = sim.make_state(ball, pos=positions)
    points = jnp.tile(jnp.asarray(ball), (4, 1))
    safe_shot = jnp.array([52.5, 3.0, 3.0])  # a course: target x, y and first speed
    params = actions.ActionParams()
    dribble = actions.agent_command(A.SHORT_DRIBBLE, state, points, REACH, safe_shot, params)
    assert bool(dribble[4]) and float(jnp.linalg.norm(dribble[2])) < 1.5
    shoot = actions.agent_command(A.SHOOT, state, points, REACH, safe_shot, params)
    assert bool(shoot[3]) and not bool(shoot[4])  # a kick (or its parking kick), no dribble


def test_dribble_to_dashes_while_the_ball_stays_at_its_feet_and_kicks_when_it_would_not(sim):
    """Body_Dribble2008's canKickAfterDash: the ball 1.05 m ahead stays within reach, and
    clear of the body, after a dash, so DRIBBLE_TO dashes; 0.6 m ahead the dash would run
    into it, and 0.9 m to the side of a player running at it, it would be out of reach."""
    points = jnp.tile(jnp.asarray(BALL), (4, 1))
    params = actions.ActionParams()
    state = _state(sim, POSITIONS, (0, 0))
    ahead = actions.agent_command(
        A.LONG_DRIBBLE,
        state.replace(ball_pos=jnp.array([20.45, 0.0])),
        points,
        REACH,
        COURSE,
        params,
    )
    assert not bool(ahead[3]) and float(ahead[1]) > 0.0
    close = actions.agent_command(A.LONG_DRIBBLE, state, points, REACH, COURSE, params)
    assert bool(close[3])
    aside = _state(sim, POSITIONS, (0, 0)).replace(
        ball_pos=jnp.array([19.4, 0.9]), vel=jnp.zeros((4, 2)).at[AGENT].set(jnp.array([0.5, 0.0]))
    )
    kicked = actions.agent_command(A.LONG_DRIBBLE, aside, points, REACH, COURSE, params)
    assert bool(kicked[3]) and not bool(kicked[4])  # a kick, and no run counted down after it


def test_a_defender_threatens_the_ball_as_can_kick_after_dash_says():
    """canKickAfterDash's defender checks (`controllers.defence_threatens`), which keep
    DRIBBLE_TO from dashing: a defender that could tackle the ball next cycle, reach it in
    one dash, or reaches it within a cycle; a defender mid-tackle or 8 m away does not."""
    me, ball_next = jnp.array([19.4, 0.0]), jnp.array([20.45, 0.0])

    def threatens(defender, body, cycles=9, tackling=False):
        return bool(
            controllers.defence_threatens(
                me,
                ball_next,
                jnp.array([[45.0, 30.0], defender]),
                jnp.zeros((2, 2)),
                jnp.array([0.0, body]),
                jnp.array([True, False]),
                jnp.array([20, cycles]),
                jnp.array([False, tackling]),
            )
        )

    facing_ball = jnp.pi
    assert not threatens(jnp.array([29.5, 0.0]), facing_ball)  # 10 m away
    assert threatens(jnp.array([21.95, 0.0]), facing_ball)  # tackles with a chance of .82
    assert not threatens(jnp.array([21.95, 0.0]), facing_ball, tackling=True)
    assert threatens(jnp.array([21.95, 0.0]), 0.0)  # its back turned: one dash reaches
    assert not threatens(jnp.array([22.95, 3.0]), facing_ball)
    assert threatens(jnp.array([22.95, 3.0]), facing_ball, cycles=1)


@pytest.mark.parametrize("ahead", [0.3, 0.525, 0.9])
def test_the_close_dribble_kick_traps_the_ball_ahead_after_its_dashes(ahead):
    """The kick of `close_dribble_kick`, then rcssserver's noiseless moves (a plain loop: the
    kick cycle, then DRIBBLE_TO_DASHES full dashes along the heading), leave the ball `ahead`
    metres in front of the dribbler."""
    pos, vel, ball, heading = (
        np.array([30.0, 5.0]),
        np.array([0.3, 0.1]),
        np.array([30.6, 5.3]),
        -0.2,
    )
    ball_vel = np.asarray(
        controllers.close_dribble_kick(pos, vel, ball, heading, ahead), np.float64
    )
    direction = np.array([np.cos(heading), np.sin(heading)])
    for cycle in range(controllers.DRIBBLE_TO_DASHES + 1):
        if cycle:
            vel = vel + physics.DASH_POWER_RATE * physics.MAX_POWER * direction
            vel = vel * min(1.0, physics.PLAYER_SPEED_MAX / np.linalg.norm(vel))
        pos, vel = pos + vel, vel * physics.PLAYER_DECAY
        ball, ball_vel = ball + ball_vel, ball_vel * physics.BALL_DECAY
    np.testing.assert_allclose(ball - pos, ahead * direction, atol=1e-5)


def test_dribble_to_walks_the_ball_to_the_goal_at_its_feet(sim):
    """Real HFO's DRIBBLE_TO the goal (base x long_dribbler, 200 episodes, 2026-12-18): the
    ball within reach in 56% of steps, 0.61 m a step, 5 degrees (median) off the line to
    the goal. From the ball at its feet, with the defence far off, the surrogate's agent keeps
    it within reach in most of 30 steps and goes straight for the goal."""
    start = sim.make_state(BALL, pos=((19.4, 0.0), (5.0, 30.0), (52.0, 30.0), (45.0, -30.0)))
    states, kickable, path = [start], [], []
    for _ in range(30):
        state = states[-1]
        kickable.append(
            float(np.linalg.norm(state.ball_pos - state.pos[AGENT])) <= task.KICKABLE_AREA
        )
        path.append(np.asarray(state.pos[AGENT]))
        _, after, *_ = sim.run_step([state], [A.LONG_DRIBBLE])
        states.append(jax.tree.map(lambda x: jnp.asarray(x[0]), after))
    path = np.array(path)
    assert np.mean(kickable) >= 0.5, np.mean(kickable)
    assert path[-1, 0] - path[0, 0] >= 12.0, path[-1]  # about 0.6 m a step or more
    moves, to_goal = np.diff(path, axis=0), np.array(task.GOAL_CENTRE) - path[:-1]
    moving = np.linalg.norm(moves, axis=1) > 0.3
    cos = (
        np.sum(moves * to_goal, 1) / np.linalg.norm(moves, axis=1) / np.linalg.norm(to_goal, axis=1)
    )
    off_goal = np.degrees(np.arccos(np.clip(cos[moving], -1.0, 1.0)))
    assert np.median(off_goal) < 10.0, off_goal  # along the line to the goal centre
