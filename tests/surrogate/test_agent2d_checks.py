"""The turn count every reach estimate uses (`controllers.turn_steps`), the teammate's pass
check (`controllers.pass_courses`) and the dribble check (`controllers.dribble_courses`)
against plain-loop ports of agent2d's (predict_player_turn_cycle, StrictCheckPassGenerator,
ShortDribbleGenerator::checkOpponent; `agent2d_port`), course by course on random
situations, and the ball holding that replaces an unsafe dribble."""

import math

import jax
import jax.numpy as jnp
import numpy as np
from agent2d_port import dribble_is_safe, pass_is_safe, turns

from otlpp_jax import task
from surrogate import actions, controllers, physics

A = task.Action
STILL = jnp.zeros(2)


def _situations(count, seed):
    """A kicker with the ball, the agent up to 10 m ahead and 15 m aside, the goalie near its
    goal and the defender 2-20 m ahead of the ball (the agent mostly onside); everyone moving
    a little, facing anywhere."""
    rng = np.random.default_rng(seed)
    ball = np.stack([rng.uniform(5.0, 30.0, count), rng.uniform(-20.0, 20.0, count)], -1)
    agent = ball + np.stack([rng.uniform(-5.0, 10.0, count), rng.uniform(-15.0, 15.0, count)], -1)
    goalie = np.stack([rng.uniform(46.0, 52.0, count), rng.uniform(-7.0, 7.0, count)], -1)
    defender = ball + np.stack([rng.uniform(2.0, 20.0, count), rng.uniform(-12, 12, count)], -1)
    vel = rng.uniform(-0.3, 0.3, (count, 3, 2))
    body = rng.uniform(-np.pi, np.pi, (count, 3))
    return ball, agent, np.stack([goalie, defender], 1), vel, body


def test_turn_steps_count_the_turns_of_agent2d_predict_player_turn_cycle():
    """Worked with cosines, the count agrees with the port's angle loop (turning by less each
    time as the player slows), forwards or backing up, at pass and dribble margins."""
    rng = np.random.default_rng(5)
    count = 4000
    offset = rng.uniform(-12.0, 12.0, (count, 2))
    body = rng.uniform(-np.pi, np.pi, count)
    speed = rng.choice([0.0, 0.05, 0.2, 0.5, 1.0], count)
    dist_thr = rng.choice([0.0, 1.085, 2.0, 20.0], count)
    back_dash = rng.random(count) < 0.5
    margin = np.where(rng.random(count) < 0.5, 15.0, 10.0)
    counted = jax.jit(jax.vmap(controllers.turn_steps))(
        offset, body, dist_thr, speed, back_dash, jnp.deg2rad(margin)
    )
    expected = [
        turns(b, v, math.atan2(o[1], o[0]), float(np.hypot(*o)), d, bool(back), m)
        for o, b, v, d, back, m in zip(
            offset, body, speed, dist_thr, back_dash, margin, strict=True
        )
    ]
    assert np.mean(np.asarray(counted) == np.array(expected)) > 0.999
    assert len(set(expected)) >= 3


def test_a_pass_is_safe_where_agent2d_finds_no_opponent_reaching_it_first():
    ball, agent, defenders, vel, body = _situations(150, seed=1)
    accel = 2.0  # a kicker with the ball well placed: one kick of up to 2 m/cycle
    courses = jax.jit(jax.vmap(controllers.pass_courses, in_axes=(0, None, None, 0, 0)))
    points, _, safe = courses(
        jnp.asarray(ball),
        jnp.zeros(2),
        accel,
        (jnp.asarray(agent), jnp.asarray(vel[:, 0]), jnp.asarray(body[:, 0])),
        (jnp.asarray(defenders), jnp.asarray(vel[:, 1:]), jnp.asarray(body[:, 1:])),
    )
    points, safe = np.asarray(points), np.asarray(safe)
    kinds = np.array(["direct", "leading", "through"])[controllers.PASS_KINDS]
    agree = {kind: [] for kind in kinds}
    for i in range(len(ball)):
        receiver = (agent[i], vel[i, 0], body[i, 0])
        opponents = (defenders[i], vel[i, 1:], body[i, 1:])
        for j, point in enumerate(points[i]):
            port = pass_is_safe(ball[i], point, kinds[j], receiver, opponents, accel)
            agree[kinds[j]].append(port == bool(safe[i, j]))
    # Safe and unsafe passes of every kind occur, and the surrogate (dashes as a continuous
    # time) agrees with the port on nearly every course of each kind.
    for kind in agree:
        assert 0.05 < safe[:, kinds == kind].mean() < 0.9, kind
        assert np.mean(agree[kind]) >= 0.9, (kind, np.mean(agree[kind]))


def test_a_pass_the_defender_stands_on_is_not_safe_and_one_it_cannot_reach_is():
    """A square pass 14 m across, the defender halfway along it or far off (onside both)."""
    ball, agent = jnp.array([20.0, 0.0]), (jnp.array([20.0, 14.0]), jnp.zeros(2), jnp.asarray(0.0))
    goalie = (jnp.array([51.0, 0.0]), jnp.zeros(2), jnp.asarray(np.pi))

    def safe_courses(defender):
        opponents = tuple(jnp.stack(pair) for pair in zip(goalie, defender, strict=True))
        return np.asarray(controllers.pass_courses(ball, jnp.zeros(2), 2.0, agent, opponents)[2])

    on_the_line = safe_courses((jnp.array([20.3, 7.0]), jnp.zeros(2), jnp.asarray(-np.pi / 2)))
    far_away = safe_courses((jnp.array([40.0, -30.0]), jnp.zeros(2), jnp.asarray(0.0)))
    assert not on_the_line[0]  # the direct pass runs through the defender
    assert far_away[0] and far_away.sum() >= 10


def test_no_pass_goes_to_an_agent_beyond_the_offside_line():
    """agent2d passes to no receiver beyond the second-deepest opponent (or the ball)."""
    ball = jnp.array([20.0, 0.0])
    opponents = (jnp.array([[51.0, 0.0], [30.0, 15.0]]), jnp.zeros((2, 2)), jnp.array([np.pi, 0.0]))

    def any_safe(agent_x):
        agent = (jnp.array([agent_x, -8.0]), jnp.zeros(2), jnp.asarray(0.0))
        return bool(controllers.pass_courses(ball, jnp.zeros(2), 2.0, agent, opponents)[2].any())

    assert any_safe(29.0) and not any_safe(31.0)


def test_through_passes_go_well_up_the_field_to_a_receiver_in_play():
    """createThroughPass: spots 6-30 m ahead of the receiver, none short of 10 m beyond the
    ball (or x 10), none at all for a receiver behind x 1; with the defence far off, the
    open ones are safe."""
    opponents = (jnp.array([[51.0, 0.0], [45.0, 30.0]]), jnp.zeros((2, 2)), jnp.array([np.pi, 0.0]))

    def through(ball_x, agent_x):
        agent = (jnp.array([agent_x, -5.0]), jnp.zeros(2), jnp.asarray(0.0))
        ball = jnp.array([ball_x, 0.0])
        points, _, safe = controllers.pass_courses(ball, jnp.zeros(2), 2.0, agent, opponents)
        kind = controllers.PASS_KINDS == controllers.THROUGH
        return np.asarray(points)[kind], np.asarray(safe)[kind]

    points, safe = through(5.0, 8.0)
    assert safe.sum() >= 10
    assert np.all(points[safe, 0] >= 15.0) and np.any(points[~safe, 0] < 15.0)
    assert not through(-10.0, 0.5)[1].any()
    assert through(-10.0, 2.0)[1].any()


def test_a_dribble_is_safe_where_agent2d_finds_no_opponent_reaching_its_trap_point():
    ball, _, defenders, vel, body = _situations(200, seed=2)
    # The dribbler stands just behind the ball; the defender within a few metres of it.
    dribbler = ball - np.array([0.6, 0.0])
    rng = np.random.default_rng(3)
    defenders[:, 1] = ball + rng.uniform(-7.0, 7.0, (len(ball), 2))
    courses = jax.jit(
        jax.vmap(controllers.dribble_courses, in_axes=(0, 0, 0, None, None, None)),
        static_argnums=(3, 4, 5),
    )
    targets, ahead = courses(
        (jnp.asarray(dribbler), jnp.asarray(vel[:, 0]), jnp.asarray(body[:, 0])),
        jnp.asarray(ball),
        (jnp.asarray(defenders), jnp.asarray(vel[:, 1:]), jnp.asarray(body[:, 1:])),
        3.0,
        0.0,
        0.0,
    )
    targets, safe = np.asarray(targets), np.asarray(ahead) < 0.0
    agree = []
    for i in range(len(ball)):
        me = (dribbler[i], vel[i, 0], body[i, 0])
        opponents = (defenders[i], vel[i, 1:], body[i, 1:])
        for j, trap in enumerate(targets[i]):
            agree.append(dribble_is_safe(ball[i], trap, me, opponents) == bool(safe[i, j]))
    assert 0.2 < safe.mean() < 0.9
    assert np.mean(agree) >= 0.9


def test_safety_keeps_a_dribble_farther_from_the_defender():
    me = (jnp.array([20.0, 0.0]), jnp.zeros(2), jnp.asarray(0.0))
    opponents = (jnp.array([[51.0, 0.0], [26.5, 1.0]]), jnp.zeros((2, 2)), jnp.array([np.pi, 0.0]))
    ball = jnp.array([20.6, 0.0])
    _, bold = controllers.dribble_courses(me, ball, opponents, 3.0, 0.0, 0.0)
    _, careful = controllers.dribble_courses(me, ball, opponents, 3.0, 0.0, 3.0)
    assert int((bold < 0).sum()) > int((careful < 0).sum())


def test_the_hold_parks_the_ball_on_the_far_side_from_a_near_defender_and_stops_it_else():
    me, ball = jnp.array([30.0, 0.0]), jnp.array([30.7, 0.0])
    facing_ball = jnp.asarray(0.0)

    def parked(defender):
        opponents = jnp.array([defender, [50.0, 0.0]])
        return ball + controllers.hold_kick(me, jnp.zeros(2), facing_ball, ball, STILL, opponents)

    near = parked([33.0, 0.0])
    assert float(near[0]) < float(me[0])  # behind the holder, away from the defender
    assert float(physics.norm(near - me)) <= task.KICKABLE_AREA
    far = parked([40.0, 10.0])  # nobody within 4 m of the ball: the ball stays put
    np.testing.assert_allclose(far, ball, atol=1e-2)


def test_hfo_dribble_holds_the_ball_when_every_dribble_is_unsafe(sim):
    """HFO's DRIBBLE (agent2d's action chain) keeps the ball when no safe dribble is worth
    more than the ball where it is: the defender in front to the left, the goalie to the
    right, so the 16 directions' safe dribbles all lose ground."""
    ball, positions = (30.6, 0.0), ((30.0, 0.0), (5.0, 30.0), (31.2, -1.8), (32.0, 0.8))
    state = sim.make_state(ball, pos=positions)
    points = jnp.tile(jnp.asarray(ball), (4, 1))
    shot_course = jnp.array([52.5, 0.0, 3.0])
    reach = jnp.array([0, 20, 20, 20], jnp.int32)
    out = actions.agent_command(
        A.SHORT_DRIBBLE, state, points, reach, shot_course, actions.ActionParams()
    )
    assert bool(out[3]) and not bool(out[4])  # a kick, but not a dribble kick (no run after)
    parked = jnp.asarray(ball) + out[2]  # where the kick wants the ball next cycle
    assert float(parked[0]) < positions[0][0]  # behind the agent, away from the defence
    assert float(physics.norm(parked - jnp.asarray(positions[0]))) <= task.KICKABLE_AREA
