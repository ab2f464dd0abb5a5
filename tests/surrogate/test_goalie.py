"""The goalie as agent2d plays it (`surrogate.defense.goalie_command`): it guards facing along
the goal line (Bhv_GoalieBasicMove), so it meets a shot by dashing forwards or backwards at
once (Bhv_GoalieChaseBall), and backward dashes cost what rcssserver charges."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from agent2d_port import goalie_target_point

from otlpp_jax import task
from surrogate import controllers, defense, physics, rules
from surrogate.features import AGENT, DEFENDER, GOALIE, TEAMMATE


def _command(dash):
    players = 1
    return physics.Command(
        turn=jnp.zeros(players),
        dash=jnp.full(players, dash),
        kick=jnp.zeros((players, 2)),
        kicks=jnp.zeros(players, bool),
    )


def test_a_backward_dash_accelerates_at_the_full_rate_for_twice_the_stamina():
    """rcssserver's Player::dash with a negative power: full acceleration, reversed; stamina
    spent is twice the power."""
    pos, vel, body = jnp.zeros((1, 2)), jnp.zeros((1, 2)), jnp.array([math.pi / 2])
    stamina = jnp.full(1, physics.STAMINA_MAX)
    results = {
        power: physics.move_players(jax.random.key(0), _command(power), pos, vel, body, stamina)
        for power in (100.0, -100.0)
    }
    forward, backward = results[100.0], results[-100.0]
    noise = 0.6 * physics.PLAYER_RAND  # rcssserver's velocity noise, at most 10% of 0.6
    np.testing.assert_allclose(forward[1][0], [0.0, 0.6], atol=noise)
    np.testing.assert_allclose(backward[1][0], [0.0, -0.6], atol=noise)
    spent = physics.STAMINA_MAX + physics.STAMINA_INC_MAX - np.array([forward[3], backward[3]])
    np.testing.assert_allclose(spent.ravel(), [100.0, 200.0], atol=1e-3)


def test_go_to_backs_up_to_a_near_point_behind_and_turns_for_a_far_one():
    pos, vel, body = jnp.array([50.0, 0.0]), jnp.zeros(2), jnp.float32(math.pi / 2)
    near_behind, far_behind = jnp.array([50.0, -2.0]), jnp.array([50.0, -8.0])
    turn, dash = controllers.go_to(pos, vel, body, near_behind, back_dash=True)
    assert float(turn) == 0.0 and float(dash) < 0.0
    turn, dash = controllers.go_to(pos, vel, body, near_behind)
    assert abs(float(turn)) > 0.0 and float(dash) == 0.0
    turn, dash = controllers.go_to(pos, vel, body, far_behind, back_dash=True)
    assert abs(float(turn)) > 0.0 and float(dash) == 0.0


def _shots(n, seed):
    """Shots at the goal from 12-22 m; a goalie near its line facing along it, up to 9 m to
    either side of the ball's path."""
    rng = np.random.default_rng(seed)
    distance = rng.uniform(12.0, 22.0, n)
    angle = rng.uniform(-0.8, 0.8, n)
    ball = np.stack([52.5 - distance * np.cos(angle), distance * np.sin(angle)], 1)
    aim = np.stack([np.full(n, 52.5), rng.uniform(-6.5, 6.5, n)], 1)
    offset = aim - ball
    speed = rng.uniform(2.7, 3.0, n)[:, None]
    ball_vel = offset / np.linalg.norm(offset, axis=1, keepdims=True) * speed
    goalie_x = rng.uniform(49.3, 50.3, n)
    path_y = ball[:, 1] + ball_vel[:, 1] * (goalie_x - ball[:, 0]) / ball_vel[:, 0]
    goalie = np.stack([goalie_x, path_y + rng.uniform(-9.0, 9.0, n)], 1)
    body = rng.choice([math.pi / 2, -math.pi / 2], n) + rng.uniform(-0.1, 0.1, n)
    return ball, ball_vel, goalie, body


def _reaches_by_dashing_along(ball, ball_vel, goalie, body, control=rules.GOALIE_CATCH_AREA):
    """Plain-loop reference: does some constant dash power in [-100, 100] along the body
    (rcssserver's player motion, no noise) bring the goalie within `control` of the ball
    while the ball is in the penalty area, before it crosses the goal line?"""
    direction = np.array([math.cos(body), math.sin(body)])
    for power in np.linspace(-100.0, 100.0, 41):
        pos, vel = goalie.copy(), np.zeros(2)
        b, bv = ball.copy(), ball_vel.copy()
        for _ in range(controllers.INTERCEPT_HORIZON):
            vel = vel + physics.DASH_POWER_RATE * power * direction
            speed = np.linalg.norm(vel)
            if speed > physics.PLAYER_SPEED_MAX:
                vel = vel * physics.PLAYER_SPEED_MAX / speed
            pos = pos + vel
            vel = vel * physics.PLAYER_DECAY
            b = b + bv
            bv = bv * physics.BALL_DECAY
            if b[0] > task.PITCH_HALF_LENGTH:  # in the goal, or out
                break
            in_area = b[0] >= task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH and abs(b[1]) <= (
                rules.PENALTY_AREA_HALF_WIDTH
            )
            if in_area and np.linalg.norm(b - pos) <= control:
                return True
    return False


def test_the_slide_intercept_agrees_with_dashing_along_the_body():
    """`defense.slide_intercept` against stepping every constant dash along the body."""
    ball, ball_vel, goalie, body = _shots(200, seed=0)
    caught, _ = jax.vmap(defense.slide_intercept, in_axes=(0, None, 0, 0, 0))(
        *map(jnp.asarray, (goalie, np.zeros(2), body, ball, ball_vel))
    )
    cases = zip(ball, ball_vel, goalie, body, strict=True)
    want = np.array([_reaches_by_dashing_along(*case) for case in cases])
    assert 0.2 < want.mean() < 0.8  # both kinds of shot are in the sample
    assert np.mean(np.asarray(caught) == want) >= 0.9


def test_the_guarding_goalie_turns_to_face_along_the_goal_line(sim):
    """At its guard point facing the field, with the ball still 20 m out at y > 0, the goalie
    turns its body to +90 degrees (toward the ball's side), and to -90 for a ball at y < 0."""
    params = sim.style_params("agent2d").defense
    for ball_y, want in ((6.0, math.pi / 2), (-6.0, -math.pi / 2)):
        ball = jnp.array([30.0, ball_y])
        state = sim.make_state(ball, body=(0.0, 0.0, math.pi, 0.0))
        share = (params.goalie_pivot_x - params.goalie_line_x) / (params.goalie_pivot_x - 30.0)
        state = state.replace(pos=state.pos.at[GOALIE].set([params.goalie_line_x, ball_y * share]))
        points, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
        turn, dash = defense.goalie_command(state, params, points, cycles)
        assert float(dash) == 0.0
        np.testing.assert_allclose(float(physics.wrap_angle(math.pi + turn - want)), 0.0, atol=1e-5)


def _shot_outcomes(sim, body, side, seeds=8):
    """The statuses NOOP steps end in after a 2.95 m/cycle shot from 17 m that passes `side`
    metres from the goalie on its line (x 49.8), the goalie facing `body`; one a noise seed."""
    ball, aim = np.array([35.5, 3.0]), np.array([52.5, -1.0])
    ball_vel = (aim - ball) / np.linalg.norm(aim - ball) * 2.95
    path_y = ball[1] + ball_vel[1] * (49.8 - ball[0]) / ball_vel[0]
    state = sim.make_state(ball, ball_vel, body=(0.0, 0.0, body, 0.0))
    states = [state.replace(pos=state.pos.at[GOALIE].set([49.8, path_y - side]))] * seeds
    status = np.zeros(seeds, int)
    for step in range(3):
        _, after, *_, info = sim.run_step(states, [task.Action.NOOP] * seeds, seed=step)
        status = np.where(status == 0, info["status"], status)
        states = [jax.tree.map(lambda x, i=i: jnp.asarray(x[i]), after) for i in range(seeds)]
    return status


def test_a_goalie_facing_along_its_line_catches_a_shot_it_must_sidestep_for(sim):
    """Facing along the goal line, toward the ball's path (+90 degrees) or away from it (-90),
    the goalie dashes at once, forwards or backwards, and catches shots passing up to 5 m to
    its side; facing the shooter it must turn first and lets those at 5 m in (agent2d's goalie
    faces along the line: Bhv_GoalieBasicMove). Over 8 seeds of the ball's noise."""
    for body in (math.pi / 2, -math.pi / 2):
        for side in (2.0, 4.0, 5.0):
            caught = _shot_outcomes(sim, body, side) == task.Status.CAPTURED_BY_DEFENSE
            assert caught.mean() >= 7 / 8, (body, side)
    facing_shooter = _shot_outcomes(sim, math.pi, 5.0)
    assert (facing_shooter == task.Status.GOAL).mean() >= 6 / 8


def _targets(n, seed):
    """Balls over the attacked third (a quarter within 8 m of the goal line, wide of the
    posts), moving or still; reach cycles of the agent, the teammate and the defender 0-8
    (the goalie's 0: it is not its own teammate), the ball held or not."""
    rng = np.random.default_rng(seed)
    ball = np.stack([rng.uniform(30.0, 52.4, n), rng.uniform(-25.0, 25.0, n)], 1)
    corner = rng.random(n) < 0.25
    ball[corner, 0] = rng.uniform(44.5, 52.4, corner.sum())
    ball[corner, 1] = rng.choice([-1.0, 1.0], corner.sum()) * rng.uniform(7.0, 20.0, corner.sum())
    ball_vel = rng.normal(0.0, 0.6, (n, 2)) * (rng.random((n, 1)) < 0.7)
    cycles = np.zeros((n, 4), np.float32)
    for player in (AGENT, TEAMMATE, DEFENDER):
        cycles[:, player] = rng.integers(0, 9, n)
    kicks = rng.random(n) < 0.3
    return ball, ball_vel, cycles, kicks


@pytest.mark.parametrize("line_x, pivot_x", [(49.8, 59.5), (51.0, 62.0)])
def test_the_goalie_target_is_agent2ds_get_target_point(line_x, pivot_x):
    """`defense.goalie_target` against a plain-loop port of Bhv_GoalieBasicMove::getTargetPoint
    (`agent2d_port`), with agent2d's guard line and pivot (49.8, 59.5 m) and others: the near
    post's danger point, the goal-line point and the guard line, each for some of the cases."""
    params = defense.DefenseParams(goalie_line_x=line_x, goalie_pivot_x=pivot_x)
    ball, ball_vel, cycles, kicks = _targets(600, seed=3)
    got = jax.vmap(defense.goalie_target, in_axes=(0, 0, None, 0, 0))(
        *map(jnp.asarray, (ball, ball_vel)), params, jnp.asarray(cycles), jnp.asarray(kicks)
    )
    attackers = np.minimum(cycles[:, AGENT], cycles[:, TEAMMATE])
    want = np.array(
        [
            goalie_target_point(b, v, d, a, k, -line_x, pivot_x - 52.5)
            for b, v, d, a, k in zip(
                ball, ball_vel, cycles[:, DEFENDER], attackers, kicks, strict=True
            )
        ]
    )
    at_post = np.isclose(want[:, 0], 51.5) & np.isclose(np.abs(want[:, 1]), 7.011)
    kinds = np.select([at_post, np.abs(want[:, 1]) > 6.6], [0, 1], 2)
    assert np.bincount(kinds, minlength=3).min() >= 30  # each place is in the sample
    np.testing.assert_allclose(np.asarray(got), want, atol=1e-3)


def _goalie(sim, ball, goalie, body=math.pi / 2, goalie_vel=(0.0, 0.0), holder=True):
    """The goalie's (turn, dash) with the ball at `ball`, the agent 0.5 m behind it (kicking
    it when `holder`, else 6 m off), the goalie at `goalie` facing `body`."""
    params = sim.style_params("agent2d").defense
    state = sim.make_state(jnp.asarray(ball), body=(0.0, 0.0, body, 0.0))
    agent = jnp.asarray(ball) - jnp.array([0.5 if holder else 6.0, 0.0])
    state = state.replace(
        pos=state.pos.at[AGENT].set(agent).at[GOALIE].set(jnp.asarray(goalie)),
        vel=state.vel.at[GOALIE].set(jnp.asarray(goalie_vel)),
    )
    points, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
    return state, np.array(defense.goalie_command(state, params, points, cycles))


@pytest.mark.parametrize("side", [1.0, -1.0])
def test_the_goalie_faces_the_field_at_its_post_for_a_ball_held_in_the_corner(sim, side):
    """A ball held at (50, 11) or (50, -11): the goalie goes to the near post's danger point
    (51.5, +-7.011), and there turns to face the field 10 degrees off the goal's axis, away
    from the ball's side (doPrepareDeepCross); still drifting away from it, it goes back."""
    ball, post = (50.0, side * 11.0), jnp.array([51.5, side * 7.011])
    state, got = _goalie(sim, ball, (49.0, side * 2.0))
    want = controllers.go_to(
        state.pos[GOALIE], state.vel[GOALIE], state.body[GOALIE], post, back_dash=True
    )
    np.testing.assert_allclose(got, np.array(want), atol=1e-5)
    _, (turn, dash) = _goalie(sim, ball, post)
    assert dash == 0.0
    facing = physics.wrap_angle(math.pi / 2 + turn)
    np.testing.assert_allclose(float(facing), -side * math.radians(170.0), atol=1e-5)
    state, got = _goalie(sim, ball, post, goalie_vel=(-0.6, 0.0))
    want = controllers.go_to(
        state.pos[GOALIE], state.vel[GOALIE], state.body[GOALIE], post, back_dash=True
    )
    np.testing.assert_allclose(got, np.array(want), atol=1e-5)


def test_the_goalie_steps_to_its_line_only_while_no_attacker_kicks_or_nears_the_ball(sim):
    """doCorrectX: 2 m in front of its line, the goalie walks back to it with the ball loose
    and the attackers 4+ cycles away, or the ball over 18 m away; not while an attacker
    kicks a ball within 18 m."""
    params = sim.style_params("agent2d").defense
    line_x = params.goalie_line_x
    for ball, holder, steps in (
        ((36.0, 0.0), False, True),
        ((36.0, 0.0), True, False),
        ((30.0, 0.0), True, True),
    ):
        state, (turn, dash) = _goalie(sim, ball, (line_x - 2.0, 0.0), body=0.0, holder=holder)
        _, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
        target = defense.goalie_target(state.ball_pos, state.ball_vel, params, cycles, holder)
        walk = controllers.go_to(
            state.pos[GOALIE], state.vel[GOALIE], state.body[GOALIE], target, back_dash=True
        )
        assert np.allclose([turn, dash], np.array(walk), atol=1e-5) == steps, (ball, holder)


def _agent2d_chases(ball, ball_vel, goalie, attackers, own, opponents_min, catch, shot, slack):
    """Bhv_GoalieChaseBall::is_ball_chase_situation, in the attackers' frame (the goalie's
    goal at +x), for a ball no defender holds."""
    following = ball + ball_vel
    ball_distance = float(np.linalg.norm(ball - goalie))
    if following[0] > task.PITCH_HALF_LENGTH - 8.0 and abs(following[1]) < task.GOAL_HALF_WIDTH + 3:
        if ball_distance < 3.0 and own <= 3:
            return True
        return not (own > opponents_min + 3 and opponents_min < 7)
    if shot and own < opponents_min:
        return True
    threshold = max(1.0, ball_distance * 0.1 + 1.0)
    if abs(catch[1]) > rules.PENALTY_AREA_HALF_WIDTH - threshold:
        return False
    if catch[0] < task.PITCH_HALF_LENGTH - rules.PENALTY_AREA_LENGTH + threshold:
        return False
    if opponents_min <= own - slack:
        return False
    nearest = min(float(np.linalg.norm(a - catch)) for a in attackers)
    return not nearest < float(np.linalg.norm(goalie - catch)) - 2.0


def test_the_goalie_comes_out_when_agent2ds_chase_situation_says_so(sim):
    """`defense.chases_ball` against a plain loop over agent2d's rule, on the same intercepts,
    in scenes around the penalty area (both answers occur, in and out of the danger area)."""
    rng = np.random.default_rng(3)
    count = 400
    ball = np.stack([rng.uniform(30.0, 52.0, count), rng.uniform(-18.0, 18.0, count)], -1)
    ball_vel = rng.uniform(-1.5, 1.5, (count, 2)) * (rng.uniform(size=(count, 1)) < 0.7)
    goalie = np.stack([rng.uniform(47.0, 52.0, count), rng.uniform(-7.0, 7.0, count)], -1)
    agent = ball + rng.uniform(-8.0, 8.0, (count, 2))
    mate = ball + rng.uniform(-8.0, 8.0, (count, 2))
    defender = ball + rng.uniform(-8.0, 8.0, (count, 2))
    params = defense.FITTED_DEFENSE.replace(goalie_slack=2.0)
    states = [
        sim.make_state(ball[i], ball_vel[i], pos=(agent[i], mate[i], goalie[i], defender[i]))
        for i in range(count)
    ]
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *states)
    points, cycles = jax.vmap(controllers.intercepts)(batch.pos, batch.ball_pos, batch.ball_vel)
    chases = jax.jit(jax.vmap(defense.chases_ball, in_axes=(0, None, 0, 0)))(
        batch, params, points, cycles
    )
    shots = jax.vmap(defense.shot_on_goal)(batch.ball_pos, batch.ball_vel)
    points, cycles, chases, shots = map(np.asarray, (points, cycles, chases, shots))
    expected = [
        _agent2d_chases(
            ball[i],
            ball_vel[i],
            goalie[i],
            (agent[i], mate[i]),
            cycles[i, GOALIE],
            min(cycles[i, AGENT], cycles[i, TEAMMATE]),
            points[i, GOALIE],
            bool(shots[i]),
            params.goalie_slack,
        )
        for i in range(count)
    ]
    danger = (ball[:, 0] + ball_vel[:, 0] > 44.5) & (np.abs(ball[:, 1] + ball_vel[:, 1]) < 10.01)
    assert 0.1 < np.mean(chases) < 0.9 and 0.05 < np.mean(danger) < 0.9
    np.testing.assert_array_equal(chases, np.array(expected))


def _agent2d_basic_dash_power(goalie, target, ball, ball_vel, stamina, opponent_min):
    """Bhv_GoalieBasicMove::getBasicDashPower in agent2d's own frame (its goal at x -52.5):
    the points are mirrored on the way in; stamina_inc_max 45, recovery 1."""
    goalie, target, ball, ball_vel = (
        np.array([-p[0], -p[1]]) for p in (goalie, target, ball, ball_vel)
    )
    inc = 45.0
    if abs(goalie[0] - target[0]) > 3.0:
        return 100.0
    if ball[0] > -30.0:
        return inc * 0.5 if stamina < 8000.0 * 0.9 else inc
    if ball[0] > -36.0:
        if abs(ball[1]) > 20.0:
            return inc
        if ball_vel[0] > 1.0:
            return inc * 0.5
        if opponent_min <= 3:
            return 100.0
        if stamina < 8000.0 * 0.7:
            return inc * 0.7
        return 60.0
    if abs(ball[1]) < 15.0 or ball[1] * goalie[1] < 0.0:
        return 100.0
    return inc


def test_the_guarding_goalie_moves_at_agent2ds_basic_dash_power():
    """`defense.basic_dash_power` against a plain loop over getBasicDashPower, in scenes
    covering each of its answers."""
    rng = np.random.default_rng(7)
    count = 400
    goalie = np.stack([rng.uniform(48.0, 52.0, count), rng.uniform(-7.0, 7.0, count)], -1)
    target = goalie + rng.uniform(-4.0, 4.0, (count, 2)) * np.array([1.0, 0.5])
    ball = np.stack([rng.uniform(20.0, 52.0, count), rng.uniform(-30.0, 30.0, count)], -1)
    ball_vel = rng.uniform(-2.0, 2.0, (count, 2))
    stamina = rng.choice([8000.0, 6000.0, 4000.0], count)
    reach = rng.integers(0, 8, count)
    got = jax.vmap(defense.basic_dash_power)(
        *map(jnp.asarray, (goalie, target, ball, ball_vel, stamina, reach))
    )
    want = [
        _agent2d_basic_dash_power(*row)
        for row in zip(goalie, target, ball, ball_vel, stamina, reach, strict=True)
    ]
    assert len(set(want)) == 5  # full, 0.6 of it, its rate, and its rate x 0.5 and 0.7
    np.testing.assert_allclose(np.asarray(got), want, rtol=1e-6)


def test_the_goalie_stops_dashing_once_its_momentum_leaves_it_within_its_threshold():
    """Bhv_GoToPointLookBall: no dash once the inertia final point lies within the threshold,
    though the next position is still short of it (Body_GoToPoint alone would dash on)."""
    target = jnp.array([51.5, -7.011])
    body = jnp.float32(-math.pi / 2)
    coasting = (jnp.array([51.4, -5.9]), jnp.array([0.0, -0.4]))  # comes to rest 0.45 m short
    assert float(physics.norm(coasting[0] + coasting[1] - target)) > 0.5
    np.testing.assert_allclose(defense.walk_to(*coasting, body, target, 100.0, 0.5), (0.0, 0.0))
    assert float(controllers.go_to(*coasting, body, target, back_dash=True)[1]) > 0.0
    still = (jnp.array([51.4, -5.0]), jnp.zeros(2))
    np.testing.assert_allclose(
        defense.walk_to(*still, body, target, 45.0, 0.5),
        controllers.go_to(*still, body, target, 45.0, back_dash=True),
    )


def test_the_goalie_waits_short_of_its_post_for_a_ball_held_at_the_byline(sim):
    """Real base's goalie, while the teammate holds the ball at the byline 13-17 m wide,
    stands a median 0.45 m inside its post's danger point (y 6.56 of 7.01; 196 cycles of
    base x noop, 2026-12-24): it walks there at its basic dash power and stops where its
    momentum leaves it within its threshold, not on the point."""
    params = sim.style_params("agent2d").defense
    ball = jnp.array([49.0, -15.0])
    state = sim.make_state(ball, body=(0.0, 0.0, -math.pi / 2, 0.0))
    state = state.replace(
        pos=state.pos.at[AGENT]
        .set(ball - jnp.array([0.5, 0.0]))
        .at[GOALIE]
        .set(jnp.array([50.3, -3.5]))
    )
    for _ in range(40):
        points, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
        turn, dash = defense.goalie_command(state, params, points, cycles)
        command = physics.Command(
            turn=jnp.zeros(4).at[GOALIE].set(turn),
            dash=jnp.zeros(4).at[GOALIE].set(dash),
            kick=jnp.zeros((4, 2)),
            kicks=jnp.zeros(4, bool),
        )
        pos, vel, body, stamina = physics.move_players(
            jax.random.key(0),
            command,
            state.pos,
            state.vel,
            state.body,
            state.stamina,
        )
        vel = vel * physics.PLAYER_DECAY
        state = state.replace(
            pos=state.pos.at[GOALIE].set(pos[GOALIE]),
            vel=state.vel.at[GOALIE].set(vel[GOALIE]),
            body=state.body.at[GOALIE].set(body[GOALIE]),
        )
    _, cycles = controllers.intercepts(state.pos, state.ball_pos, state.ball_vel)
    post = defense.goalie_target(state.ball_pos, state.ball_vel, params, cycles, True)
    np.testing.assert_allclose(post, (51.5, -7.011), atol=1e-3)  # its near post's danger point
    gap = float(physics.norm(state.pos[GOALIE] - post))
    assert 0.3 < gap < 1.0, state.pos[GOALIE]
    assert abs(float(state.pos[GOALIE, 1])) < task.GOAL_HALF_WIDTH


def test_the_goalie_catches_a_ball_in_its_area_inside_its_box_and_comes_to_it():
    """`rules.goalie_catches` against a plain loop (within GOALIE_CATCH_AREA, the ball in the
    penalty box); `rules.catch_position`: rcssserver's goalieCatch leaves the goalie touching
    the ball on the line it caught along, facing it."""
    rng = np.random.default_rng(0)
    goalies = rng.uniform([30.0, -25.0], [52.5, 25.0], (500, 2)).astype(np.float32)
    balls = (goalies + rng.uniform(-1.6, 1.6, (500, 2))).astype(np.float32)
    got = np.asarray(jax.vmap(rules.goalie_catches)(goalies, balls))
    for goalie, ball, catches in zip(goalies, balls, got, strict=True):
        in_box = ball[0] >= 52.5 - 16.5 and abs(ball[1]) <= 20.16
        assert catches == (in_box and math.dist(goalie, ball) <= 1.25), (goalie, ball)
    assert 50 < got.sum() < 450
    pos, body = jax.vmap(rules.catch_position)(goalies, balls)
    pos, body = np.asarray(pos), np.asarray(body)
    reach = task.PLAYER_SIZE + task.BALL_SIZE
    np.testing.assert_allclose(np.linalg.norm(balls - pos, axis=1), reach, atol=1e-4)
    offset, moved = balls - goalies, pos - goalies
    np.testing.assert_allclose(
        offset[:, 0] * moved[:, 1] - offset[:, 1] * moved[:, 0], 0.0, atol=1e-3
    )
    np.testing.assert_allclose(
        np.cos(body), offset[:, 0] / np.linalg.norm(offset, axis=1), atol=1e-4
    )


def _goalie_beside(sim, ball, angle, distance=1.15, agent=None, ball_vel=(0.0, 0.0)):
    goalie = (ball[0] + distance * math.cos(angle), ball[1] + distance * math.sin(angle))
    agent = agent or (5.0, -30.0)
    return sim.make_state(ball, ball_vel, pos=(agent, (5.0, 30.0), goalie, (20.0, 30.0)))


def test_a_catch_ends_the_trial_unless_the_ball_leaves_the_goalie(sim):
    """The goalie within its catch area of a ball in its box catches: it comes to the ball and
    HFORef finds it within kickable distance. A ball outside the box, or one moving away fast
    (HFO leaves it its velocity), goes on."""
    S = task.Status
    cases = [
        (_goalie_beside(sim, (48.0, 2.0), 1.0), S.CAPTURED_BY_DEFENSE),
        (_goalie_beside(sim, (48.0, 2.0), -2.5, distance=1.24), S.CAPTURED_BY_DEFENSE),
        (_goalie_beside(sim, (34.0, 2.0), 1.0), S.IN_GAME),
        (_goalie_beside(sim, (48.0, 2.0), 0.0, ball_vel=(-1.6, 0.0)), S.IN_GAME),
    ]
    states, want = zip(*cases, strict=True)
    for seed in range(3):
        out = sim.run_step(list(states), [int(task.Action.NOOP)] * len(states), seed=seed)
        np.testing.assert_array_equal(out[5]["status"], want)


def test_an_agent_that_hears_the_catch_first_shoots_out_of_its_dribble(sim):
    """In the cycle the goalie catches, the agent heard it first in CATCH_HEARD of cycles:
    its DRIBBLE is then doPreprocess's one full kick at goal, which takes the ball from the
    goalie (the trial goes on); otherwise its action chain holds the ball and the catch
    ends the trial (`actions.in_stopped_play`)."""
    state = _goalie_beside(sim, (48.0, 2.0), 1.0, agent=(47.4, 2.0))
    out = sim.run_step([state] * sim.BATCH, [int(task.Action.SHORT_DRIBBLE)] * sim.BATCH, seed=1)
    speed = np.linalg.norm(out[1].ball_vel, axis=1) / physics.BALL_DECAY
    shot = speed > 1.5
    share = rules.CATCH_HEARD
    assert abs(shot.mean() - share) < 4 * math.sqrt(share * (1 - share) / sim.BATCH), shot.mean()
    assert np.all(out[1].ball_vel[shot, 0] > 0.0)  # towards the goal
    np.testing.assert_array_equal(out[5]["status"][shot], task.Status.IN_GAME)
    np.testing.assert_array_equal(out[5]["status"][~shot], task.Status.CAPTURED_BY_DEFENSE)
